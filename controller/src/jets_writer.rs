//! What goes on the jets line for each command: the rig's postcard frame, the ADAM-4024
//! modules' channel writes with the host's reply bookkeeping, three TRC thruster demands with
//! the drives' TRD responses read back ([`crate::trc_line`]), or a Modbus write of the demands
//! and the heartbeat with the client's; one [`JetsLine`] variant per format.
//!
//! A format to come (an NMEA TRC thruster-control sentence, Modbus registers) is one more
//! [`JetsLine`] variant here, its arm in each `match` below, and its case in [`JetsWriter::new`]:
//! the loop hands every format the same [`JetCommandFrame`] and reads the same counters.

use platform::Geometry;
use protocol::JetCommandFrame;
use protocol::adam4024::{Adam4024Host, JetSignals};
use protocol::frame::FrameKey;
use protocol::modbus::ModbusClient;

use crate::config::{ControllerConfig, JetsFormat};
use crate::control_loop::Counters;
use crate::trc_line::TrcLine;

/// The jets line's format and its state.
pub enum JetsLine {
    /// One postcard + CRC frame per command, tagged with the key when there is one (frame
    /// version 2).
    Frame {
        /// The key every frame is tagged with, if any.
        key: Option<FrameKey>,
    },
    /// The paper's bench: ADAM-4024 analog outputs on RS-485, one write per channel.
    Adam4024 {
        /// The modules' host side: the writes in flight and how they were answered.
        host: Box<Adam4024Host>,
        /// Idle thrust on each jet's emergency azimuth: the modules' emergency-stop values,
        /// written in their set-up before the first command.
        idle: JetSignals,
    },
    /// IEC 61162-1 TRC demands, one per jet per command, and the drives' TRD read back.
    Trc(Box<TrcLine>),
    /// A Modbus server (a PLC or drive, or the plant): one write-multiple of the demands and
    /// the heartbeat a command, then a read of the feedback.
    Modbus {
        /// The client: the requests in flight and how they were answered.
        client: Box<ModbusClient>,
    },
}

/// Turns each jet command into the bytes of the configured format, kept until taken.
pub struct JetsWriter {
    /// The format in use.
    pub line: JetsLine,
    out: Vec<u8>,
}

impl JetsWriter {
    /// The writer `cfg.jets_format` asks for; `idle_thrust_n` and `geometry` give the ADAM
    /// modules' emergency values.
    pub fn new(cfg: &ControllerConfig, geometry: &Geometry, idle_thrust_n: f64) -> Self {
        let line = match cfg.jets_format {
            JetsFormat::Frame => JetsLine::Frame { key: None },
            JetsFormat::Trc => JetsLine::Trc(Box::new(TrcLine::new(&cfg.trc, &cfg.jets))),
            JetsFormat::Modbus => JetsLine::Modbus {
                client: Box::new(ModbusClient::new(&cfg.modbus)),
            },
            JetsFormat::Adam4024 => {
                // Out from the point the cylinders are seen 120° apart from: three equal pushes
                // whose directions sum to zero and whose lines meet there, so three idle jets
                // cancel, force and moment (see `[adam4024]`). The triangle is isosceles
                // (45, 45, 35 m): pushes out from G or the centroid would leave 300 N. A jet at
                // azimuth φ pushes (sin φ, −cos φ) (7c), so the push along bearing θ takes
                // φ = θ + π/2 (θ itself pushes sideways: the three would turn the platform).
                let s = &geometry.cylinder_positions;
                let f = fermat_point(s);
                let outward: [f64; 3] = std::array::from_fn(|i| {
                    let d = s[i] - f;
                    platform::wrap_pi(d.y.atan2(d.x) + std::f64::consts::FRAC_PI_2)
                });
                JetsLine::Adam4024 {
                    host: Box::new(Adam4024Host::new(&cfg.adam4024)),
                    idle: JetSignals {
                        thrust_n: [idle_thrust_n; 3],
                        azimuth_rad: cfg
                            .adam4024
                            .emergency_azimuth_deg
                            .map_or(outward, |d| d.map(f64::to_radians)),
                    },
                }
            }
        };
        Self {
            line,
            out: Vec::with_capacity(256),
        }
    }

    /// Tags every frame from now on with `key`, or not (`None`). Formats without frames
    /// ignore it.
    pub fn set_frame_key(&mut self, new_key: Option<FrameKey>) {
        if let JetsLine::Frame { key } = &mut self.line {
            *key = new_key;
        }
    }

    /// Writes one command at monotonic time `now_s` (the ADAM modules' set-up first, while
    /// nothing has been written to them), and brings the jets counters up to date.
    pub fn write(&mut self, frame: &JetCommandFrame, now_s: f64, counters: &mut Counters) {
        match &mut self.line {
            JetsLine::Frame { key } => frame.encode_keyed_into(key.as_ref(), &mut self.out),
            JetsLine::Adam4024 { host, idle } => {
                if host.counters.commands == 0 {
                    host.setup(idle, now_s, &mut self.out);
                }
                let jets = JetSignals {
                    thrust_n: frame.thrust_n,
                    azimuth_rad: frame.azimuth_rad,
                };
                host.write(&jets, now_s, &mut self.out);
                self.sync_counters(counters);
            }
            JetsLine::Trc(line) => {
                line.write(&frame.thrust_n, &frame.azimuth_rad, now_s, &mut self.out);
                self.sync_counters(counters);
            }
            JetsLine::Modbus { client } => {
                client.write_demands(frame.thrust_n, frame.azimuth_rad, now_s, &mut self.out);
                self.sync_counters(counters);
            }
        }
    }

    /// Replies read back from the jets line at `now_s`; returns the commands refused, each
    /// with its reply. A format that is not answered returns none. The caller counts the
    /// refusals, then [`Self::sync_counters`]. TRD responses are dated by `fix_s`, the last
    /// fix's time on the fixes' clock, when there is one: the feedback alarm's
    /// `feedback_alarm_s` is a time of the platform's, which in lockstep the wall clock does
    /// not keep (a run over processes then judges a stuck drive as one process does).
    pub fn on_replies(
        &mut self,
        bytes: &[u8],
        now_s: f64,
        fix_s: Option<f64>,
    ) -> Vec<(String, String)> {
        match &mut self.line {
            JetsLine::Frame { .. } => Vec::new(),
            JetsLine::Adam4024 { host, .. } => host.on_replies(bytes, now_s),
            JetsLine::Trc(line) => {
                line.on_bytes(bytes, fix_s.unwrap_or(now_s));
                Vec::new()
            }
            // An RTU line's next request goes out as the last is answered.
            JetsLine::Modbus { client } => client.on_bytes(bytes, now_s, &mut self.out),
        }
    }

    /// Counts the commands left unanswered past their reply timeout at `now_s`.
    pub fn expire(&mut self, now_s: f64, counters: &mut Counters) {
        let expired = match &mut self.line {
            JetsLine::Frame { .. } | JetsLine::Trc(_) => 0,
            JetsLine::Adam4024 { host, .. } => host.expire(now_s),
            JetsLine::Modbus { client } => client.expire(now_s, &mut self.out),
        };
        if expired > 0 {
            self.sync_counters(counters);
        }
    }

    /// How long the line's modules have answered nothing while commands to them timed out, s
    /// (see [`Adam4024Host::unanswered_for_s`]); None for a line that is not answered.
    pub fn unanswered_for_s(&self, now_s: f64) -> Option<f64> {
        match &self.line {
            JetsLine::Frame { .. } => None,
            JetsLine::Trc(line) => line.unanswered_for_s(now_s),
            JetsLine::Adam4024 { host, .. } => host.unanswered_for_s(now_s),
            JetsLine::Modbus { client } => client.unanswered_for_s(now_s),
        }
    }

    /// Commands timed out since the last one answered (0 for a line that is not answered).
    pub fn unanswered_in_a_row(&self) -> u64 {
        match &self.line {
            JetsLine::Frame { .. } => 0,
            JetsLine::Trc(line) => line.unanswered_in_a_row(),
            JetsLine::Adam4024 { host, .. } => host.unanswered_in_a_row(),
            JetsLine::Modbus { client } => client.unanswered_in_a_row(),
        }
    }

    /// Whether the line answers (its replies are to be read and fed to [`Self::on_replies`]).
    pub fn answers(&self) -> bool {
        matches!(
            self.line,
            JetsLine::Adam4024 { .. } | JetsLine::Trc(_) | JetsLine::Modbus { .. }
        )
    }

    /// The bytes written and not yet taken, without taking them.
    pub fn pending(&self) -> &[u8] {
        &self.out
    }

    /// Per jet A, B, C: its drive's feedback is off its demand and has alarmed (TRC/TRD with
    /// `[trc] feedback`; never with the other formats, which have no such alarm).
    pub fn feedback_alarmed(&self) -> [bool; 3] {
        match &self.line {
            JetsLine::Trc(line) => line.feedback_alarmed(),
            _ => [false; 3],
        }
    }

    /// Per jet: its feedback alarm raised by its azimuth (see
    /// [`crate::trc_line::TrcLine::azimuth_fault_alarmed`]).
    pub fn azimuth_fault_alarmed(&self) -> [bool; 3] {
        match &self.line {
            JetsLine::Trc(line) => line.azimuth_fault_alarmed(),
            _ => [false; 3],
        }
    }

    /// The bytes written and not yet taken.
    pub fn take(&mut self) -> Vec<u8> {
        std::mem::take(&mut self.out)
    }

    /// Appends the bytes written to `buf` and clears them (no allocation on the hot path).
    pub fn drain_into(&mut self, buf: &mut Vec<u8>) {
        buf.extend_from_slice(&self.out);
        self.out.clear();
    }

    /// The line's counters into the loop's (theirs are the count), warning as the unanswered
    /// ones double.
    pub fn sync_counters(&self, counters: &mut Counters) {
        let answered = match &self.line {
            JetsLine::Frame { .. } => None,
            JetsLine::Trc(line) => {
                let c = line.counters;
                counters.jets_commands = c.demands;
                counters.jets_acknowledged = c.responses;
                counters.jets_unexpected_replies = c.unexpected();
                counters.jets_feedback_alarms = c.feedback_alarms;
                counters.jets_feedback_alarms_by_jet = c.feedback_alarms_by_jet;
                None
            }
            JetsLine::Adam4024 { host, .. } => {
                let c = host.counters;
                Some((
                    AnsweredCounts {
                        commands: c.commands,
                        acknowledged: c.acknowledged,
                        refused: c.refused,
                        timeouts: c.timeouts,
                        unexpected: c.unexpected,
                    },
                    host.config().reply_timeout_s,
                    "command(s) to the jets' modules",
                    "a wrong checksum, a dead module or a cut line",
                ))
            }
            JetsLine::Modbus { client } => {
                let c = client.counters;
                counters.jets_feedback_reads = c.feedback_reads;
                Some((
                    AnsweredCounts {
                        commands: c.requests,
                        acknowledged: c.acknowledged,
                        refused: c.refused,
                        timeouts: c.timeouts,
                        unexpected: c.unexpected,
                    },
                    client.config().reply_timeout_s,
                    "Modbus request(s) to the jets",
                    "a dead server, a cut line, a wrong unit id or baud",
                ))
            }
        };
        if let Some((c, reply_timeout_s, what, why)) = answered {
            let timed_out = c.timeouts > counters.jets_timeouts;
            counters.jets_commands = c.commands;
            counters.jets_acknowledged = c.acknowledged;
            counters.jets_refused = c.refused;
            counters.jets_timeouts = c.timeouts;
            counters.jets_unexpected_replies = c.unexpected;
            if timed_out && c.timeouts.is_power_of_two() {
                tracing::warn!(
                    "{} {what} unanswered within {reply_timeout_s} s ({why})",
                    c.timeouts
                );
            }
        }
    }
}

/// What a line whose far end answers each command (ADAM-4024 modules, a Modbus server) counted.
struct AnsweredCounts {
    commands: u64,
    acknowledged: u64,
    refused: u64,
    timeouts: u64,
    unexpected: u64,
}

/// The Fermat point of a triangle with no angle of 120° or more: where the three vertices are
/// seen 120° apart, the point of least total distance to them, found by Weiszfeld's iteration
/// from the centroid (it converges linearly; 200 steps leave nanometres on a 45 m platform).
fn fermat_point(v: &[nalgebra::Vector2<f64>; 3]) -> nalgebra::Vector2<f64> {
    let mut p = (v[0] + v[1] + v[2]) / 3.0;
    for _ in 0..200 {
        let (mut num, mut den) = (nalgebra::Vector2::zeros(), 0.0);
        for q in v {
            let d = (q - p).norm();
            if d < 1e-12 {
                return p;
            }
            num += q / d;
            den += 1.0 / d;
        }
        p = num / den;
    }
    p
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_modules_emergency_values_leave_the_platform_at_rest() {
        let cfg = ControllerConfig {
            jets_format: JetsFormat::Adam4024,
            ..Default::default()
        };
        let geometry = Geometry::new(&cfg.model).unwrap();
        let w = JetsWriter::new(&cfg, &geometry, 1250.0);
        let JetsLine::Adam4024 { idle, .. } = &w.line else {
            panic!("an ADAM-4024 line")
        };
        let (mut force, mut moment) = (nalgebra::Vector2::zeros(), 0.0);
        let p = &geometry.cylinder_positions;
        let centroid = (p[0] + p[1] + p[2]) / 3.0;
        for i in 0..3 {
            let f = platform::jet_force_body(idle.thrust_n[i], idle.azimuth_rad[i]);
            let s = p[i];
            // Each pushes away from the middle of the platform, within a few degrees of its
            // bearing from the centroid.
            let out = s - centroid;
            assert!(f.dot(&out) > 0.98 * f.norm() * out.norm(), "jet {i}: {f}");
            force += f;
            moment += s.x * f.y - s.y * f.x;
        }
        assert!(force.norm() < 1e-6, "net force {force} N");
        assert!(moment.abs() < 1e-6, "net moment {moment} N m");
    }
}
