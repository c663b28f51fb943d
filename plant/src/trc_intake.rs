//! The plant's thruster drives on a TRC/TRD line (`--commands-format trc`), sans-IO: TRC
//! demands in (framed, checksummed and parsed by `protocol::nmea`, refusals counted by kind),
//! each jet's thrust and azimuth demand, the complete set of demands that answers a fix, the
//! drives' watchdog, and the TRD responses out. Fed bytes and plant times; no clock, no socket.
//!
//! Rules (README "Standard jet interfaces: TRC/TRD"): a status-C TRC for a configured thruster
//! with both an RPM demand and an azimuth changes that jet's demand at once (as a drive takes
//! a new setpoint); status R (a report, "not in use") is ignored and counted. **In lockstep,
//! after a fix is published, the first complete set of demands (every jet's thruster number
//! seen at least once since the fix) answers it**: nothing in TRC says which fix it is for, and
//! a DP system writes every thruster every cycle. Each complete set is answered with one TRD
//! per jet (thruster number order A, B, C): the shaft speed and azimuth the jet has achieved,
//! so the drives answer at the rate they are commanded (once a fix). With no demand for
//! `watchdog_s` (counted from the first one: a drive no DP system has commanded yet is left
//! at idle where it is) every jet goes to idle, azimuths held.

use protocol::nmea::thruster::{PitchMode, RpmMode, TrcStatus, Trd, write_trd};
use protocol::nmea::{LineFramer, NmeaError, Sentence, parse_sentence};
use protocol::trc::{ShaftCurve, TrcConfig, jet_azimuth_rad, trc_azimuth_deg};
use serde::{Deserialize, Serialize};

/// What the plant's drives count on the TRC line.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default)]
pub struct TrcCounters {
    /// TRC sentences that parsed (of any status, any thruster number).
    pub sentences: u64,
    /// Status-C demands applied to a jet.
    pub demands: u64,
    /// Complete sets (every jet's demand at least once): what `commands_applied` counts.
    pub sets: u64,
    /// Status-R sentences: reports, not demands, ignored.
    pub reports: u64,
    /// Demands whose shaft speed was outside idle..full speed (held to it; astern is idle).
    pub clamped: u64,
    /// Lines with a wrong or missing checksum.
    pub bad_checksum: u64,
    /// Lines that are no sentence, too long, or a TRC with a malformed field.
    pub malformed: u64,
    /// Lines cut short by the next `$` or longer than the framer holds.
    pub framing: u64,
    /// TRC for a thruster number `[trc] thrusters` does not list.
    pub unknown_thruster: u64,
    /// TRC from a talker `[trc] accepted_talkers` does not list.
    pub refused_talker: u64,
    /// Status-C TRC without an RPM demand or an azimuth (both are needed to steer a jet).
    pub incomplete: u64,
    /// Well-formed sentences of another type (TRD echoed back, GGA…), passed over.
    pub other_sentences: u64,
    /// Watchdog trips: every jet to idle, azimuths held.
    pub watchdog_trips: u64,
    /// TRD responses written.
    pub responses: u64,
    /// Bytes read from the line.
    pub bytes_in: u64,
    /// Bytes written back: the TRD responses.
    pub bytes_out: u64,
}

/// What one feed did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Fed {
    /// A jet's demand changed: the plant takes [`TrcIntake::command`].
    pub changed: bool,
    /// Complete sets finished in these bytes.
    pub sets: u64,
}

/// The drives of three jets on one TRC/TRD line.
#[derive(Debug)]
pub struct TrcIntake {
    cfg: TrcConfig,
    curve: ShaftCurve,
    framer: LineFramer,
    thrust_n: [f64; 3],
    azimuth_rad: [f64; 3],
    /// Jets demanded since the last fix (or the last complete set), a bit each.
    seen: u8,
    /// When the last demand was applied (None before the first: the watchdog is not armed).
    last_demand_s: Option<f64>,
    tripped: bool,
    /// What the drives have counted.
    pub counters: TrcCounters,
}

impl TrcIntake {
    /// Drives holding `thrust_n`, `azimuth_rad` (the plant's command now), reading `cfg`'s
    /// thruster numbers and mapping demands through `curve`.
    pub fn new(
        cfg: &TrcConfig,
        curve: ShaftCurve,
        thrust_n: [f64; 3],
        azimuth_rad: [f64; 3],
    ) -> Self {
        Self {
            cfg: cfg.clone(),
            curve,
            framer: LineFramer::new(),
            thrust_n,
            azimuth_rad,
            seen: 0,
            last_demand_s: None,
            tripped: false,
            counters: TrcCounters::default(),
        }
    }

    /// The `[trc]` table in force.
    pub fn config(&self) -> &TrcConfig {
        &self.cfg
    }

    /// The demand now: thrust (N) and the paper's azimuth φ (rad) per jet A, B, C.
    pub fn command(&self) -> ([f64; 3], [f64; 3]) {
        (self.thrust_n, self.azimuth_rad)
    }

    /// A fix was published: the set answering it starts afresh.
    pub fn published(&mut self) {
        self.seen = 0;
    }

    /// Feeds line bytes at plant time `now_s`.
    pub fn feed(&mut self, bytes: &[u8], now_s: f64) -> Fed {
        self.counters.bytes_in += bytes.len() as u64;
        let mut fed = Fed::default();
        let mut framer = std::mem::take(&mut self.framer);
        let before = framer.stats.overlong + framer.stats.truncated;
        framer.push(bytes, |line| self.on_line(line, now_s, &mut fed));
        self.counters.framing += framer.stats.overlong + framer.stats.truncated - before;
        self.framer = framer;
        fed
    }

    fn on_line(&mut self, line: &[u8], now_s: f64, fed: &mut Fed) {
        let c = &mut self.counters;
        let (talker, trc) = match parse_sentence(line) {
            Ok(Sentence::Trc { talker, trc }) => (talker, trc),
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
        c.sentences += 1;
        if !self.cfg.accepts_talker(talker) {
            c.refused_talker += 1;
            return;
        }
        let Some(jet) = self.cfg.jet_of(trc.thruster) else {
            c.unknown_thruster += 1;
            return;
        };
        if trc.status == TrcStatus::Report {
            c.reports += 1;
            return;
        }
        let (Some((value, mode)), Some(alpha)) = (trc.rpm, trc.azimuth_deg) else {
            c.incomplete += 1;
            return;
        };
        let (rpm, outside) = self.curve.rpm_of_demand(value, mode);
        c.clamped += u64::from(outside);
        c.demands += 1;
        self.thrust_n[jet] = self.curve.thrust_for_rpm(rpm);
        self.azimuth_rad[jet] = jet_azimuth_rad(alpha);
        self.last_demand_s = Some(now_s);
        self.tripped = false;
        fed.changed = true;
        self.seen |= 1 << jet;
        if self.seen == 0b111 {
            self.seen = 0;
            c.sets += 1;
            fed.sets += 1;
        }
    }

    /// Runs the watchdog at plant time `now_s`; true when it trips now (every jet's demand is
    /// then idle on its azimuth: take [`TrcIntake::command`]).
    pub fn tick(&mut self, now_s: f64) -> bool {
        match self.last_demand_s {
            Some(t) if !self.tripped && now_s - t > self.cfg.watchdog_s => {
                self.tripped = true;
                self.counters.watchdog_trips += 1;
                self.thrust_n = [self.curve.thrust_for_rpm(self.curve.min_rpm); 3];
                true
            }
            _ => false,
        }
    }

    /// One TRD per jet, in A, B, C order, appended to `out`: the shaft speeds (rad/s) and the
    /// paper's azimuths φ (rad) the jets have achieved.
    pub fn respond(&mut self, shaft_radps: [f64; 3], azimuth_rad: [f64; 3], out: &mut Vec<u8>) {
        let before = out.len();
        for jet in 0..3 {
            let trd = Trd {
                thruster: self.cfg.thrusters[jet],
                rpm: Some((
                    shaft_radps[jet] * 60.0 / std::f64::consts::TAU,
                    RpmMode::Rpm,
                )),
                // A pump-jet has no pitch; the field is there, marked invalid.
                pitch: None::<(f64, PitchMode)>,
                azimuth_deg: Some(trc_azimuth_deg(azimuth_rad[jet])),
            };
            out.extend_from_slice(write_trd(&self.cfg.response_talker, &trd).as_bytes());
        }
        self.counters.responses += 3;
        self.counters.bytes_out += (out.len() - before) as u64;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::nmea::sentence;
    use protocol::nmea::thruster::{Trc, write_trc};

    const CURVE: ShaftCurve = ShaftCurve {
        min_rpm: 400.0,
        max_rpm: 1600.0,
        max_thrust_n: 20_000.0,
    };

    fn intake() -> TrcIntake {
        TrcIntake::new(&TrcConfig::default(), CURVE, [0.0; 3], [0.0; 3])
    }

    fn demand(thruster: u8, rpm: f64, azimuth_deg: f64) -> Vec<u8> {
        write_trc(
            "RC",
            &Trc {
                thruster,
                rpm: Some((rpm, RpmMode::Rpm)),
                pitch: None,
                azimuth_deg: Some(azimuth_deg),
                location: Some('B'),
                status: TrcStatus::Command,
            },
        )
        .into_bytes()
    }

    #[test]
    fn each_demand_steers_its_jet_and_the_third_completes_the_set() {
        let mut t = intake();
        t.published();
        let f = t.feed(&demand(1, 800.0, 0.0), 0.0);
        assert_eq!(
            f,
            Fed {
                changed: true,
                sets: 0
            }
        );
        let (thrust, az) = t.command();
        assert!(
            (thrust[0] - 5000.0).abs() < 1e-9,
            "800 rpm is a quarter of full thrust"
        );
        assert!(
            (az[0] - std::f64::consts::FRAC_PI_2).abs() < 1e-12,
            "0° pushes ahead"
        );
        // Jet A again does not complete the set; B then C do.
        assert_eq!(t.feed(&demand(1, 800.0, 0.0), 0.0).sets, 0);
        assert_eq!(t.feed(&demand(2, 1600.0, 90.0), 0.0).sets, 0);
        assert_eq!(t.feed(&demand(3, 400.0, 270.0), 0.0).sets, 1);
        let (thrust, az) = t.command();
        assert_eq!(thrust, [5000.0, 20_000.0, 1250.0]);
        // 90° pushes to starboard (−y_b), 270° to port, as jet_force_body has it.
        let f = platform::jet_force_body(1.0, az[1]);
        assert!((f.y + 1.0).abs() < 1e-12 && f.x.abs() < 1e-12, "{f}");
        let f = platform::jet_force_body(1.0, az[2]);
        assert!((f.y - 1.0).abs() < 1e-12 && f.x.abs() < 1e-12, "{f}");
        // A set split across a publication: the demands before it do not count for the fix.
        t.feed(&demand(1, 800.0, 0.0), 0.2);
        t.feed(&demand(2, 800.0, 0.0), 0.2);
        t.published();
        assert_eq!(t.feed(&demand(3, 800.0, 0.0), 0.2).sets, 0);
        assert_eq!(t.counters.sets, 1);
    }

    #[test]
    fn percent_demands_are_of_full_speed_and_out_of_range_speeds_are_held_and_counted() {
        let mut t = intake();
        let p = |thruster: u8, pct: f64| {
            sentence(&format!("RCTRC,{thruster},{pct:.1},P,,V,45.0,B,C")).into_bytes()
        };
        t.feed(&p(1, 50.0), 0.0);
        t.feed(&p(2, -30.0), 0.0);
        t.feed(&demand(3, 2500.0, 45.0), 0.0);
        assert_eq!(t.command().0, [5000.0, 1250.0, 20_000.0], "astern is idle");
        assert_eq!((t.counters.clamped, t.counters.demands), (2, 3));
    }

    #[test]
    fn reports_refusals_and_garbage_are_counted_and_change_nothing() {
        let cfg = TrcConfig {
            accepted_talkers: vec!["RC".into()],
            ..Default::default()
        };
        let mut t = TrcIntake::new(&cfg, CURVE, [0.0; 3], [0.0; 3]);
        let good = demand(1, 800.0, 10.0);
        let mut bad_sum = good.clone();
        let star = bad_sum.iter().position(|&b| b == b'*').unwrap();
        bad_sum[star + 1] = if bad_sum[star + 1] == b'0' {
            b'1'
        } else {
            b'0'
        };
        let lines: Vec<Vec<u8>> = vec![
            sentence("RCTRC,1,800,R,,V,10.0,B,R").into_bytes(),
            bad_sum,
            b"$RCTRC,1,800,R,,V,10.0,B,C\r\n".to_vec(),
            sentence("RCTRC,1,800,R,,V,360.0,B,C").into_bytes(),
            sentence("RCTRC,7,800,R,,V,10.0,B,C").into_bytes(),
            sentence("DPTRC,1,800,R,,V,10.0,B,C").into_bytes(),
            sentence("RCTRC,1,,V,,V,10.0,B,C").into_bytes(),
            sentence("RCTRC,1,800,R,,V,,B,C").into_bytes(),
            sentence("RCTRD,1,800,R,,V,10.0").into_bytes(),
            b"\x00\xffnoise$RCTRC,1,8".to_vec(),
            vec![b'A'; 10_000],
            b"\r\n".to_vec(),
        ];
        for l in &lines {
            assert_eq!(
                t.feed(l, 0.0),
                Fed::default(),
                "{}",
                String::from_utf8_lossy(l)
            );
        }
        let c = t.counters;
        assert_eq!(c.reports, 1, "{c:?}");
        assert_eq!(c.bad_checksum, 2, "{c:?}");
        assert_eq!(c.malformed, 1, "{c:?}");
        assert_eq!(c.unknown_thruster, 1, "{c:?}");
        assert_eq!(c.refused_talker, 1, "{c:?}");
        assert_eq!(c.incomplete, 2, "{c:?}");
        assert_eq!(c.other_sentences, 1, "{c:?}");
        assert_eq!((c.demands, c.sets), (0, 0), "{c:?}");
        assert!(c.framing >= 1, "{c:?}");
        assert_eq!(t.command(), ([0.0; 3], [0.0; 3]));
        // The line is good again after all that.
        assert!(t.feed(&good, 0.0).changed);
    }

    #[test]
    fn the_watchdog_idles_every_jet_on_its_azimuth_once_demands_stop() {
        let mut t = intake();
        assert!(!t.tick(100.0), "not armed before the first demand");
        for n in 1..=3 {
            t.feed(&demand(n, 1200.0, 30.0), 1.0);
        }
        assert!(!t.tick(4.0), "3 s is not yet more than 3 s");
        assert!(t.tick(4.05));
        assert!(!t.tick(9.0), "one trip per silence");
        let (thrust, az) = t.command();
        assert_eq!(thrust, [1250.0; 3]);
        assert!(az.iter().all(|a| (a - jet_azimuth_rad(30.0)).abs() < 1e-12));
        assert_eq!(t.counters.watchdog_trips, 1);
        t.feed(&demand(1, 1200.0, 30.0), 9.5);
        assert!(t.tick(12.6), "a demand re-arms it");
    }

    #[test]
    fn responses_give_each_jets_achieved_speed_and_azimuth_in_thruster_order() {
        let cfg = TrcConfig {
            thrusters: [11, 12, 13],
            ..Default::default()
        };
        let mut t = TrcIntake::new(&cfg, CURVE, [0.0; 3], [0.0; 3]);
        let rpm = |n: f64| n * std::f64::consts::TAU / 60.0;
        let mut out = Vec::new();
        t.respond(
            [rpm(400.0), rpm(1000.4), rpm(1600.0)],
            [
                std::f64::consts::FRAC_PI_2,
                0.0,
                -2.0 * std::f64::consts::PI,
            ],
            &mut out,
        );
        let text = String::from_utf8(out).unwrap();
        let lines: Vec<_> = text.lines().collect();
        assert_eq!(
            lines,
            [
                sentence("RCTRD,11,400,R,,V,0.0").trim_end(),
                sentence("RCTRD,12,1000,R,,V,90.0").trim_end(),
                sentence("RCTRD,13,1600,R,,V,90.0").trim_end(),
            ]
        );
        assert_eq!(t.counters.responses, 3);
        assert_eq!(t.counters.bytes_out, text.len() as u64);
    }
}
