//! The controller's side of a TRC/TRD jets line (`jets_format = "trc"`), sans-IO: each jet
//! command becomes three IEC 61162-1 TRC demands (jets A, B, C in that order, status C, the
//! shaft speed in rpm by the inverse of the jets' thrust curve, the azimuth as the direction
//! of thrust clockwise from the bow; see `protocol::trc`), and the drives' TRD responses read
//! back are counted and kept as what each jet last said it achieved. With `[trc] feedback`
//! each response is compared with the demand last written, and a jet that stays off it for
//! `feedback_alarm_s` raises an alarm (a warning, counted): a jet lost, stuck or overridden
//! at the drive.

use platform::{JetParams, PumpJet};
use protocol::nmea::thruster::{RpmMode, Trc, TrcStatus, write_trc};
use protocol::nmea::{LineFramer, NmeaError, Sentence, parse_sentence};
use protocol::trc::{ShaftCurve, TrcConfig, jet_azimuth_rad, trc_azimuth_deg};

/// What the controller counts on its TRC line.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TrcLineCounters {
    /// TRC demands written (three a command).
    pub demands: u64,
    /// TRD responses read for a thruster of `[trc] thrusters`.
    pub responses: u64,
    /// TRD for a thruster number `[trc] thrusters` does not list.
    pub unknown_thruster: u64,
    /// Lines with a wrong or missing checksum.
    pub bad_checksum: u64,
    /// Lines that are no sentence, too long, or a TRD with a malformed field; lines cut short.
    pub malformed: u64,
    /// Well-formed sentences that are not TRD.
    pub other_sentences: u64,
    /// With `[trc] feedback`: times a jet stayed off its demand for `feedback_alarm_s`.
    pub feedback_alarms: u64,
    /// The same per jet A, B, C: which jets alarmed.
    pub feedback_alarms_by_jet: [u64; 3],
}

impl TrcLineCounters {
    /// Everything read back that is not a TRD response of one of the jets.
    pub fn unexpected(&self) -> u64 {
        self.unknown_thruster + self.bad_checksum + self.malformed + self.other_sentences
    }
}

/// What one jet's drive last said it achieved.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Achieved {
    /// The bollard thrust of the shaft speed it reported, N (by the controller's own curve).
    pub thrust_n: f64,
    /// The shaft speed it reported, rpm.
    pub rpm: f64,
    /// The azimuth it reported as the paper's φ, rad; None when the field was empty.
    pub azimuth_rad: Option<f64>,
    /// When it was read, the controller's monotonic time, s.
    pub at_s: f64,
}

/// The TRC/TRD line's state.
#[derive(Debug)]
pub struct TrcLine {
    cfg: TrcConfig,
    curve: ShaftCurve,
    framer: LineFramer,
    /// Per jet A, B, C: the last TRD response.
    pub achieved: [Option<Achieved>; 3],
    /// Per jet: the demand last written (rpm, φ rad).
    demanded: [Option<(f64, f64)>; 3],
    /// Per jet: since when its responses have been off its demand, and whether that alarmed.
    off_since: [Option<(f64, bool)>; 3],
    /// Per jet: since when its azimuth has been off its demand (response time).
    azimuth_off_since: [Option<f64>; 3],
    /// What the line counted.
    pub counters: TrcLineCounters,
    /// With `[trc] feedback`: when the first demand after the last response was written, and
    /// the demand sets written since (the drives' silence, judged as the ADAM-4024 modules'
    /// is: see [`Self::unanswered_for_s`]).
    unanswered_since: Option<f64>,
    unanswered_sets: u64,
}

impl TrcLine {
    /// The line for `cfg`'s thruster numbers and talker, speeds from the controller's model of
    /// its jets (`jets`: n_min, n_max and the bollard thrust at n_max).
    pub fn new(cfg: &TrcConfig, jets: &JetParams) -> Self {
        let pump = PumpJet::new(jets);
        let rpm = |radps: f64| radps * 60.0 / std::f64::consts::TAU;
        Self {
            cfg: cfg.clone(),
            curve: ShaftCurve {
                min_rpm: rpm(pump.min_shaft_speed_radps),
                max_rpm: rpm(pump.max_shaft_speed_radps),
                max_thrust_n: pump.max_thrust_n,
            },
            framer: LineFramer::new(),
            achieved: [None; 3],
            demanded: [None; 3],
            off_since: [None; 3],
            azimuth_off_since: [None; 3],
            counters: TrcLineCounters::default(),
            unanswered_since: None,
            unanswered_sets: 0,
        }
    }

    /// Per jet A, B, C: whether it is off its demand and has alarmed (`[trc] feedback`),
    /// until it follows its demand again.
    pub fn feedback_alarmed(&self) -> [bool; 3] {
        self.off_since
            .map(|o| o.is_some_and(|(_, alarmed)| alarmed))
    }

    /// Per jet: its azimuth has been off its demand for `feedback_alarm_s` on end (a drive
    /// stuck or slewing wrong; a jet whose shaft alone is off, or whose azimuth is off only
    /// while it turns, still points where it is told).
    pub fn azimuth_fault_alarmed(&self) -> [bool; 3] {
        std::array::from_fn(|j| match (self.azimuth_off_since[j], self.achieved[j]) {
            (Some(since), Some(last)) => last.at_s - since > self.cfg.feedback_alarm_s,
            _ => false,
        })
    }

    /// The curve demands are written by.
    pub fn curve(&self) -> ShaftCurve {
        self.curve
    }

    /// With `[trc] feedback` (the drives answer every demand with TRD): how long the demands
    /// have gone unanswered at `now_s`, from the first written after the last response; None
    /// while they are answered, and without feedback (drives that never answer are not
    /// silent). The loop escalates it as the ADAM-4024 modules' silence (alarm 404, safe state
    /// `JetsUnanswered` after the fix timeout): a cut jets line, or drives gone dead.
    pub fn unanswered_for_s(&self, now_s: f64) -> Option<f64> {
        self.unanswered_since.map(|since| (now_s - since).max(0.0))
    }

    /// Demand sets written since the last response (with `[trc] feedback`).
    pub fn unanswered_in_a_row(&self) -> u64 {
        self.unanswered_sets
    }

    /// Three TRC demands, jets A, B, C, appended to `out`, written at `now_s`.
    pub fn write(
        &mut self,
        thrust_n: &[f64; 3],
        azimuth_rad: &[f64; 3],
        now_s: f64,
        out: &mut Vec<u8>,
    ) {
        if self.cfg.feedback {
            self.unanswered_since.get_or_insert(now_s);
            self.unanswered_sets += 1;
        }
        for jet in 0..3 {
            let rpm = self.curve.rpm_for_thrust(thrust_n[jet]);
            let phi = if azimuth_rad[jet].is_finite() {
                azimuth_rad[jet]
            } else {
                0.0
            };
            self.demanded[jet] = Some((rpm, phi));
            let trc = Trc {
                thruster: self.cfg.thrusters[jet],
                rpm: Some((rpm, RpmMode::Rpm)),
                // Pump-jets have no pitch: the field is there, marked invalid.
                pitch: None,
                azimuth_deg: Some(trc_azimuth_deg(phi)),
                location: Some(self.cfg.location),
                status: TrcStatus::Command,
            };
            out.extend_from_slice(write_trc(&self.cfg.talker, &trc).as_bytes());
            self.counters.demands += 1;
        }
    }

    /// Bytes read back from the line at monotonic time `now_s`.
    pub fn on_bytes(&mut self, bytes: &[u8], now_s: f64) {
        let mut framer = std::mem::take(&mut self.framer);
        let before = framer.stats.overlong + framer.stats.truncated;
        framer.push(bytes, |line| self.on_line(line, now_s));
        self.counters.malformed += framer.stats.overlong + framer.stats.truncated - before;
        self.framer = framer;
    }

    fn on_line(&mut self, line: &[u8], now_s: f64) {
        let c = &mut self.counters;
        let trd = match parse_sentence(line) {
            Ok(Sentence::Trd { trd, .. }) => trd,
            Ok(_) => {
                c.other_sentences += 1;
                return;
            }
            Err(NmeaError::ChecksumMismatch { .. } | NmeaError::MissingChecksum) => {
                c.bad_checksum += 1;
                return;
            }
            Err(_) => {
                c.malformed += 1;
                return;
            }
        };
        let Some(jet) = self.cfg.jet_of(trd.thruster) else {
            c.unknown_thruster += 1;
            return;
        };
        c.responses += 1;
        let rpm = trd
            .rpm
            .map(|(v, m)| self.curve.rpm_of_demand(v, m).0)
            .unwrap_or(self.curve.min_rpm);
        let achieved = Achieved {
            thrust_n: self.curve.thrust_for_rpm(rpm),
            rpm,
            azimuth_rad: trd.azimuth_deg.map(jet_azimuth_rad),
            at_s: now_s,
        };
        self.achieved[jet] = Some(achieved);
        self.unanswered_since = None;
        self.unanswered_sets = 0;
        if self.cfg.feedback {
            self.judge(jet, &achieved);
        }
    }

    /// Compares a jet's response with its demand: off for `feedback_alarm_s` alarms, once
    /// until it follows again.
    fn judge(&mut self, jet: usize, a: &Achieved) {
        let Some((rpm, phi)) = self.demanded[jet] else {
            return;
        };
        let az_off_deg = a
            .azimuth_rad
            .map_or(0.0, |ach| platform::wrap_pi(phi - ach).abs().to_degrees());
        let rpm_off = (rpm - a.rpm).abs();
        let azimuth_off = az_off_deg > self.cfg.feedback_azimuth_deg;
        self.azimuth_off_since[jet] = if azimuth_off {
            Some(self.azimuth_off_since[jet].unwrap_or(a.at_s))
        } else {
            None
        };
        let off = azimuth_off || rpm_off > self.cfg.feedback_rpm;
        let name = ["A", "B", "C"][jet];
        match (off, self.off_since[jet]) {
            (false, Some((_, alarmed))) => {
                if alarmed {
                    tracing::info!("jet {name} follows its demand again");
                }
                self.off_since[jet] = None;
            }
            (false, None) => {}
            (true, None) => self.off_since[jet] = Some((a.at_s, false)),
            (true, Some((since, false))) if a.at_s - since > self.cfg.feedback_alarm_s => {
                self.off_since[jet] = Some((since, true));
                self.counters.feedback_alarms += 1;
                self.counters.feedback_alarms_by_jet[jet] += 1;
                tracing::warn!(
                    "jet {name} (thruster {}) has been off its demand for {:.1} s: it reports {:.0} rpm and {:.1}° against {:.0} rpm and {:.1}° demanded (a jet lost, stuck or overridden at the drive?)",
                    self.cfg.thrusters[jet],
                    a.at_s - since,
                    a.rpm,
                    a.azimuth_rad.map_or(f64::NAN, trc_azimuth_deg),
                    rpm,
                    trc_azimuth_deg(phi)
                );
            }
            (true, Some(_)) => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::nmea::sentence;

    #[test]
    fn a_command_is_three_demands_in_rpm_by_the_inverse_of_the_thrust_curve() {
        let mut line = TrcLine::new(&TrcConfig::default(), &JetParams::default());
        let mut out = Vec::new();
        line.write(
            &[5000.0, 20_000.0, 0.0],
            &[std::f64::consts::FRAC_PI_2, 0.0, std::f64::consts::PI],
            0.0,
            &mut out,
        );
        let text = String::from_utf8(out).unwrap();
        let want: String = [
            "RCTRC,1,800,R,,V,0.0,B,C",
            "RCTRC,2,1600,R,,V,90.0,B,C",
            "RCTRC,3,400,R,,V,270.0,B,C",
        ]
        .map(sentence)
        .concat();
        assert_eq!(text, want);
        assert_eq!(line.counters.demands, 3);
    }

    #[test]
    fn responses_are_kept_per_jet_and_anything_else_is_counted() {
        let mut line = TrcLine::new(&TrcConfig::default(), &JetParams::default());
        let mut bytes = sentence("RCTRD,2,800,R,,V,90.0").into_bytes();
        bytes.extend(sentence("RCTRD,9,800,R,,V,90.0").into_bytes());
        bytes.extend(b"$RCTRD,1,800,R,,V,90.0*00\r\n");
        bytes.extend(sentence("RCTRD,1,800,R,,V,400.0").into_bytes());
        bytes.extend(sentence("RCTRC,1,800,R,,V,90.0,B,C").into_bytes());
        line.on_bytes(&bytes, 7.0);
        let c = line.counters;
        assert_eq!(
            (
                c.responses,
                c.unknown_thruster,
                c.bad_checksum,
                c.malformed,
                c.other_sentences
            ),
            (1, 1, 1, 1, 1)
        );
        assert_eq!(c.unexpected(), 4);
        let a = line.achieved[1].unwrap();
        assert!((a.thrust_n - 5000.0).abs() < 1e-9 && a.rpm == 800.0 && a.at_s == 7.0);
        assert!(a.azimuth_rad.unwrap().abs() < 1e-12, "90° is φ = 0");
        assert_eq!((line.achieved[0], line.achieved[2]), (None, None));
    }

    #[test]
    fn a_jet_that_stays_off_its_demand_alarms_once_and_one_that_follows_never() {
        let cfg = TrcConfig {
            feedback: true,
            ..Default::default()
        };
        let mut line = TrcLine::new(&cfg, &JetParams::default());
        let mut out = Vec::new();
        // Jet A demanded 800 rpm ahead; B and C idle to starboard.
        line.write(
            &[5000.0, 0.0, 0.0],
            &[std::f64::consts::FRAC_PI_2, 0.0, 0.0],
            0.0,
            &mut out,
        );
        let mut t = 0.0;
        for _ in 0..100 {
            let mut b = sentence("RCTRD,1,800,R,,V,5.0").into_bytes();
            // B still turning (30° off), then there; C stuck at idle but 120° off.
            let b_az = if t < 4.0 { "120.0" } else { "90.0" };
            b.extend(sentence(&format!("RCTRD,2,400,R,,V,{b_az}")).into_bytes());
            b.extend(sentence("RCTRD,3,400,R,,V,210.0").into_bytes());
            line.on_bytes(&b, t);
            t += 0.2;
        }
        assert_eq!(line.counters.feedback_alarms, 1, "jet C only, once");
        assert_eq!(line.counters.feedback_alarms_by_jet, [0, 0, 1]);
        assert!(line.off_since[2].is_some_and(|(_, alarmed)| alarmed));
        assert_eq!(line.off_since[0], None, "5° is within 15°");
        assert_eq!(line.off_since[1], None);
        // Off by default: the same responses raise nothing.
        let mut quiet = TrcLine::new(&TrcConfig::default(), &JetParams::default());
        quiet.write(&[5000.0, 0.0, 0.0], &[0.0; 3], 0.0, &mut Vec::new());
        for i in 0..100 {
            quiet.on_bytes(
                &sentence("RCTRD,3,1600,R,,V,210.0").into_bytes(),
                f64::from(i),
            );
        }
        assert_eq!(quiet.counters.feedback_alarms, 0);
    }

    #[test]
    fn with_feedback_demands_nobody_answers_are_silence_from_the_first_unanswered_one() {
        let cfg = TrcConfig {
            feedback: true,
            ..Default::default()
        };
        let mut line = TrcLine::new(&cfg, &JetParams::default());
        let mut out = Vec::new();
        assert_eq!(line.unanswered_for_s(5.0), None, "nothing demanded yet");
        line.write(&[5000.0; 3], &[0.0; 3], 10.0, &mut out);
        line.write(&[5000.0; 3], &[0.0; 3], 10.2, &mut out);
        assert_eq!(line.unanswered_for_s(11.0), Some(1.0));
        assert_eq!(line.unanswered_in_a_row(), 2);
        // One response from any drive answers them.
        line.on_bytes(&sentence("RCTRD,2,800,R,,V,90.0").into_bytes(), 11.1);
        assert_eq!(line.unanswered_for_s(20.0), None);
        assert_eq!(line.unanswered_in_a_row(), 0);
        // Without feedback drives are not expected to answer: never silent.
        let mut quiet = TrcLine::new(&TrcConfig::default(), &JetParams::default());
        quiet.write(&[5000.0; 3], &[0.0; 3], 0.0, &mut out);
        assert_eq!(quiet.unanswered_for_s(100.0), None);
    }
}
