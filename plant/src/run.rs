//! A whole plant run as a sans-IO core: the physics, the emulated receivers, the command
//! intake, the truth record and the metrics. The process shell (or an in-process rig) calls
//! [`PlantRun::publish`] at each fix time, feeds command bytes to [`PlantRun::on_command_bytes`],
//! and steps the physics with [`PlantRun::step`].

use std::io::Write;

use serde::Serialize;

use crate::actuator::JetCommand;
use crate::commands::{CommandCounters, CommandIntake};
use crate::gps::{Epoch, GpsEmulator};
use crate::metrics::{MetricSummary, Metrics};
use crate::scenario::Scenario;
use crate::simulation::{Plant, PlantError};
use crate::trc_intake::{TrcCounters, TrcIntake};
use crate::truth::TruthRecorder;
use protocol::adam4024::{Adam4024Bus, BusCounters, BusEvent, ChannelRef};
use protocol::jets::JetsFormat;
use protocol::modbus::{ModbusServer, ServerCounters, ServerEvent};

/// Counts per bin of [`TimingHistograms::BIN_MS`] from 0, the last bin holding everything
/// beyond.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct TimingHistograms {
    /// Width of each bin, ms ([`TimingHistograms::BIN_MS`]).
    pub bin_ms: f64,
    /// Publications by how late they went out after their due time (real-time pacing's jitter).
    pub publish_jitter: Vec<u64>,
    /// Fixes by their latency from publication to the command answering them being applied.
    pub command_latency: Vec<u64>,
}

impl TimingHistograms {
    /// 20 µs bins up to 2 ms: the aims are 0.2 ms of jitter and 1 ms of latency at p99.
    pub const BIN_MS: f64 = 0.02;
    /// Bins before the overflow bin (each histogram holds `BINS + 1` counts).
    pub const BINS: usize = 100;

    /// The histograms of jitter and latency samples, ms; negative samples count in bin 0.
    pub fn of(jitter_ms: &[f64], latency_ms: &[f64]) -> Self {
        let count = |v: &[f64]| {
            let mut h = vec![0u64; Self::BINS + 1];
            for &x in v {
                let i = ((x.max(0.0) / Self::BIN_MS) as usize).min(Self::BINS);
                h[i] += 1;
            }
            h
        };
        Self {
            bin_ms: Self::BIN_MS,
            publish_jitter: count(jitter_ms),
            command_latency: count(latency_ms),
        }
    }
}

/// The end-of-run summary, printed by the plant (and by `hil`). Units: SI, Ē in kJ.
#[derive(Debug, Clone, Serialize, serde::Deserialize)]
pub struct Summary {
    /// The scenario's name.
    pub scenario: String,
    /// The plant's clock: "lockstep" or "realtime".
    pub clock: String,
    /// The scenario's seed.
    pub seed: u64,
    /// Simulated time at the end, s.
    pub sim_s: f64,
    /// Wall-clock time the run took, s (0 when the caller does not measure it).
    pub wall_s: f64,
    /// Epochs of sentences published.
    pub fixes_sent: u64,
    /// Command frames (or ADAM-4024 commands) applied to the jets.
    pub commands_applied: u64,
    /// Command frames refused ([`CommandCounters::rejected`]).
    pub commands_rejected: u64,
    /// Ē, ē, PI, settling and the errors after it, as top-level keys.
    #[serde(flatten)]
    pub metrics: MetricSummary,
    /// SHA-256 of the truth record (header and every row's bits): equal hashes, equal
    /// trajectories.
    pub trajectory_sha256: String,
    /// Stopped by a signal (Ctrl-C, SIGTERM) before the scenario's end.
    #[serde(default)]
    pub interrupted: bool,
    /// Every counter of the command intake.
    pub commands: CommandCounters,
    /// Applied frames that had a thrust or azimuth out of range (see [`CommandCounters`]).
    pub commands_clamped: u64,
    /// Published fixes no command answered before the next publication or the end.
    pub fixes_unanswered: u64,
    /// Publication jitter in real time, ms (p50, p99); absent in lockstep.
    pub publish_jitter_p50_ms: Option<f64>,
    /// p99 of the publication jitter, ms (with p50 above).
    pub publish_jitter_p99_ms: Option<f64>,
    /// Real time: from a fix's publication to the plant applying the command answering it, ms.
    #[serde(default)]
    pub command_latency_p50_ms: Option<f64>,
    /// p99 of the command latency, ms (with p50 above).
    #[serde(default)]
    pub command_latency_p99_ms: Option<f64>,
    /// Real time: both as histograms, for the report.
    #[serde(default)]
    pub timing: Option<TimingHistograms>,
    /// The plant process's peak resident memory, MB (filled by its shell).
    #[serde(default)]
    pub peak_rss_mb: Option<f64>,
    /// With `--commands-format adam4024`: what the emulated modules counted.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub adam4024: Option<BusCounters>,
    /// With it: the fraction of the line's time its traffic took (commands and replies, 10
    /// bits a character, at `[adam4024] baud`), measured over the run's simulated time.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub adam4024_line_load: Option<f64>,
    /// With `--commands-format trc`: what the thruster drives counted.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trc: Option<TrcCounters>,
    /// With `--commands-format modbus`: what the jets' Modbus server counted.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub modbus: Option<ServerCounters>,
    /// The first write to the plant's logs (the truth CSV, its MCAP part) that failed, a full
    /// disk say: that log stops there, the run goes on, and the program exits non-zero after
    /// its summary.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub log_error: Option<String>,
    /// Why the run ended before the scenario's end with an error (lockstep: no answer to a
    /// fix); the summary is the run as far as it went, and the program exits non-zero.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub failed: Option<String>,
    /// The jet failures that happened (`[failure]`, `[[jet_failures]]`, `--jet-failure`):
    /// each with when it began and, if it was restored, ended; absent with none.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub jet_failures: Vec<crate::jet_failures::JetFailureEvent>,
}

impl Summary {
    /// Station keeping in words: when it settled for good and how close it stayed.
    pub fn settled(&self) -> String {
        let m = &self.metrics;
        match (
            m.settle_s,
            m.max_pos_error_after_settle_m,
            m.max_heading_error_after_settle_deg,
        ) {
            (Some(t), Some(p), Some(h)) => {
                format!("settled for good at {t:.1} s, then within {p:.2} m and {h:.1}°")
            }
            _ => "never settled for good (ends outside 5 m or ±10°)".into(),
        }
    }

    /// The plant's figures in a few lines, rounded to what they mean (0.1 s, 0.01 m, 0.1°,
    /// three significant digits of kJ and N); `hil` adds its own lines around these.
    pub fn human(&self) -> String {
        use crate::metrics::significant3;
        let m = &self.metrics;
        let speed = if self.wall_s > 0.0 {
            format!(" ({}× real time)", significant3(self.sim_s / self.wall_s))
        } else {
            String::new()
        };
        let jitter = match (self.publish_jitter_p50_ms, self.publish_jitter_p99_ms) {
            (Some(a), Some(b)) => format!("; publication jitter p50 {a:.2} ms, p99 {b:.2} ms"),
            _ => String::new(),
        };
        let latency = match (self.command_latency_p50_ms, self.command_latency_p99_ms) {
            (Some(a), Some(b)) => format!("; fix to applied command p50 {a:.2} ms, p99 {b:.2} ms"),
            _ => String::new(),
        };
        let settled = self.settled();
        let adam = match (&self.adam4024, self.adam4024_line_load) {
            (Some(c), Some(load)) => format!(
                "\nADAM-4024 modules: {} channel writes, {} refused, {} unanswered (bad checksum {}, unknown address {}, garbage {}), {} watchdog trips; the line {:.0} % busy",
                c.writes,
                c.out_of_range + c.invalid,
                c.bad_checksum + c.unknown_address + c.garbage,
                c.bad_checksum,
                c.unknown_address,
                c.garbage,
                c.watchdog_trips,
                load * 100.0
            ),
            _ => String::new(),
        };
        let trc = match &self.trc {
            Some(c) => format!(
                "\nTRC drives: {} demands in {} complete sets, {} reports ignored, {} refused (checksum {}, malformed {}, unknown thruster {}, talker {}, incomplete {}), {} clamped, {} watchdog trips, {} TRD responses",
                c.demands,
                c.sets,
                c.reports,
                c.bad_checksum + c.malformed + c.unknown_thruster + c.refused_talker + c.incomplete,
                c.bad_checksum,
                c.malformed,
                c.unknown_thruster,
                c.refused_talker,
                c.incomplete,
                c.clamped,
                c.watchdog_trips,
                c.responses
            ),
            None => String::new(),
        };
        let modbus = match &self.modbus {
            Some(c) => format!(
                "\nModbus server: {} requests, {} writes ({} with the heartbeat), {} reads, {} exceptions (function {}, address {}, value {}), {} not answered (other unit {}, bad CRC {}, bad MBAP header {}), {} watchdog trips",
                c.requests,
                c.writes,
                c.heartbeats,
                c.reads,
                c.illegal_function + c.illegal_address + c.illegal_value,
                c.illegal_function,
                c.illegal_address,
                c.illegal_value,
                c.other_unit + c.bad_crc + c.bad_headers,
                c.other_unit,
                c.bad_crc,
                c.bad_headers,
                c.watchdog_trips
            ),
            None => String::new(),
        };
        let stopped = if self.interrupted {
            ", INTERRUPTED before the scenario's end"
        } else if self.failed.is_some() {
            ", FAILED before the scenario's end"
        } else {
            ""
        };
        let mut trouble = String::new();
        if self.commands.unauthenticated > 0 {
            trouble += &format!(
                "\n{} command frames failed authentication (a wrong or missing tag)",
                self.commands.unauthenticated
            );
        }
        for e in &self.jet_failures {
            let ended = e
                .ended_s
                .map_or(String::from(" to the end"), |t| format!(" to {t:.1} s"));
            trouble += &format!(
                "\njet failure {}: jet {} {} from {:.1} s{ended}",
                e.failure,
                e.jet.name(),
                e.mode,
                e.began_s
            );
        }
        for e in [&self.failed, &self.log_error].into_iter().flatten() {
            trouble += &format!("\n{e}");
        }
        format!(
            "{} ({}), seed {}{stopped}\n\
             {:.1} s simulated in {:.2} s{speed}; {} fixes, {} commands applied, {} rejected, {} clamped{jitter}{latency}\n\
             Ē {} kJ, ē {:.2} m, PI {:.3}; jets' thrust σ {} N in the second half; azimuths {}°/h, {} reversals/h\n\
             {settled}; second half within {:.2} m and {:.1}°{adam}{trc}{modbus}\n\
             trajectory sha256 {}{trouble}",
            self.scenario,
            self.clock,
            self.seed,
            self.sim_s,
            self.wall_s,
            self.fixes_sent,
            self.commands_applied,
            self.commands_rejected,
            self.commands_clamped,
            significant3(m.energy_avg_kj),
            m.pos_error_avg_m,
            m.pi,
            significant3(m.jet_thrust_std_n),
            significant3(m.azimuth_travel_deg_per_h),
            significant3(m.azimuth_reversals_per_h),
            m.max_pos_error_second_half_m,
            m.max_heading_error_second_half_deg,
            self.trajectory_sha256
        )
    }
}

/// What a lockstep run asks for next. This is the one schedule of the rig: the plant's shell
/// (over links), `hil sim` and the sweep (in one process, through [`PlantRun::run_lockstep`])
/// and the tests all follow it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Next {
    /// Now is a fix time: publish its epoch ([`PlantRun::publish`]).
    Publish,
    /// The published fix `fix_time_ms` awaits its command ([`PlantRun::on_command_bytes`]),
    /// or the driver gives up on it ([`PlantRun::give_up`]: the last command holds).
    AwaitCommand {
        /// UTC time of day of that fix, ms: what the answering frame echoes.
        fix_time_ms: u32,
    },
    /// Integrate one step ([`PlantRun::step`]).
    Step,
    /// The run has reached its duration.
    Done,
}

/// The emulated ADAM-4024 modules, their replies not yet sent, and the channel whose write
/// completes a command.
struct AdamIntake {
    bus: Adam4024Bus,
    replies: Vec<u8>,
    last_channel: ChannelRef,
}

/// The jets' Modbus server and its responses not yet sent.
struct ModbusIntake {
    server: ModbusServer,
    replies: Vec<u8>,
}

/// A whole plant run, sans-IO: the [`Plant`], the emulated receivers, the command intake
/// (frames or the ADAM-4024 modules), the truth record and the metrics, and the lockstep
/// schedule of [`Next`]. Driven by the plant process's shell, `hil sim`, the sweep and the
/// tests alike, so all of them give the same trajectory for one scenario and seed.
pub struct PlantRun {
    /// The scenario being run (read by the shells for its name, `[adam4024]` table…).
    pub scenario: Scenario,
    plant: Plant,
    gps: GpsEmulator,
    intake: CommandIntake,
    adam: Option<AdamIntake>,
    /// The TRC/TRD drives and their responses not yet sent.
    trc: Option<(TrcIntake, Vec<u8>)>,
    /// The jets' Modbus server and its responses not yet sent.
    modbus: Option<ModbusIntake>,
    recorder: TruthRecorder,
    metrics: Metrics,
    steps_per_fix: u64,
    steps: u64,
    total_steps: u64,
    pending_fix_ms: Option<u32>,
    /// The step at which the last epoch was published, and whether its wait was given up.
    published_at_step: Option<u64>,
    gave_up: bool,
    /// Epochs published so far.
    pub fixes_sent: u64,
    /// Published fixes superseded by the next publication with no command answering them
    /// (the one still pending at the end is added by [`PlantRun::finish`]).
    pub fixes_unanswered: u64,
}

impl PlantRun {
    /// Builds the run at the scenario's start; `truth_csv` receives the truth record's CSV when
    /// given (it is hashed in any case).
    pub fn new(
        scenario: &Scenario,
        truth_csv: Option<Box<dyn Write + Send>>,
    ) -> Result<Self, PlantError> {
        let plant = Plant::new(scenario)?;
        let h = plant.step_s();
        let recorder = TruthRecorder::new(truth_csv).map_err(PlantError::Io)?;
        Ok(Self {
            gps: GpsEmulator::new(&scenario.gps, &scenario.site),
            intake: CommandIntake::new(plant.model().jet.pump.max_thrust_n),
            adam: None,
            trc: None,
            modbus: None,
            metrics: Metrics::new(
                scenario.target.x_m,
                scenario.target.y_m,
                scenario.target.psi_deg.to_radians(),
                h,
                scenario.duration_s,
            ),
            steps_per_fix: scenario.steps_per_fix(),
            total_steps: (scenario.duration_s / h).round() as u64,
            steps: 0,
            pending_fix_ms: None,
            published_at_step: None,
            gave_up: false,
            fixes_sent: 0,
            fixes_unanswered: 0,
            recorder,
            plant,
            scenario: scenario.clone(),
        })
    }

    /// The plant being run (its state, command, model).
    pub fn plant(&self) -> &Plant {
        &self.plant
    }

    /// UTC nanoseconds of simulated time t, on the receivers' calendar (for logs).
    pub fn utc_ns(&self, t_s: f64) -> u64 {
        self.gps.utc_ns(t_s)
    }

    /// Simulated time, s.
    pub fn time(&self) -> f64 {
        self.plant.time()
    }

    /// True once the scenario's duration has been integrated.
    pub fn done(&self) -> bool {
        self.steps >= self.total_steps
    }

    /// True when the current time is a fix time (every 1/rate s).
    pub fn is_fix_time(&self) -> bool {
        self.steps.is_multiple_of(self.steps_per_fix)
    }

    /// Plant steps between fixes (e.g. 4 for 0.05 s steps and 5 Hz fixes).
    pub fn steps_per_fix(&self) -> u64 {
        self.steps_per_fix
    }

    /// What the schedule asks for now.
    pub fn next(&self) -> Next {
        if self.done() {
            return Next::Done;
        }
        let published_now = self.published_at_step == Some(self.steps);
        if self.is_fix_time() && !published_now {
            return Next::Publish;
        }
        match self.pending_fix_ms {
            Some(fix_time_ms) if published_now && !self.gave_up => {
                Next::AwaitCommand { fix_time_ms }
            }
            _ => Next::Step,
        }
    }

    /// Stops waiting for the pending fix's command (a lossy path): the last command holds,
    /// and the fix counts as unanswered unless its command still comes before the next one.
    pub fn give_up(&mut self) {
        self.gave_up = true;
    }

    /// Runs to the end in lockstep with a controller side in the same process: at each fix,
    /// `at_fix(t, epoch, out)` appends to `out` the command bytes sent back (0x00-terminated
    /// frames, fed one at a time as datagrams arrive; `out` is reused from fix to fix); a fix
    /// they do not answer is given up on.
    /// `on_step` sees each step's row and whether the step began at a fix.
    pub fn run_lockstep(
        &mut self,
        at_fix: impl FnMut(f64, &Epoch, &mut Vec<u8>),
        on_step: impl FnMut(&crate::truth::TruthRow, bool),
    ) -> std::io::Result<()> {
        self.run_lockstep_replying(at_fix, |_, _| {}, on_step)
    }

    /// [`PlantRun::run_lockstep`], giving the emulated modules' replies to `on_replies(t,
    /// bytes)` as soon as the commands they answer are in (ADAM-4024).
    pub fn run_lockstep_replying(
        &mut self,
        mut at_fix: impl FnMut(f64, &Epoch, &mut Vec<u8>),
        mut on_replies: impl FnMut(f64, &[u8]),
        mut on_step: impl FnMut(&crate::truth::TruthRow, bool),
    ) -> std::io::Result<()> {
        let mut bytes = Vec::new();
        let mut replies = Vec::new();
        loop {
            match self.next() {
                Next::Done => return Ok(()),
                Next::Publish => {
                    let t = self.time();
                    let epoch = self.publish();
                    bytes.clear();
                    at_fix(t, &epoch, &mut bytes);
                    if self.adam.is_some() || self.modbus.is_some() {
                        self.on_command_bytes(&bytes);
                        self.take_replies(&mut replies);
                        if !replies.is_empty() {
                            on_replies(t, &replies);
                            replies.clear();
                        }
                    } else {
                        for frame in bytes.split_inclusive(|&b| b == 0) {
                            self.on_command_bytes(frame);
                        }
                    }
                }
                Next::AwaitCommand { .. } => self.give_up(),
                Next::Step => {
                    let at_fix = self.published_at_step == Some(self.steps);
                    let row = self.step()?;
                    on_step(&row, at_fix);
                }
            }
        }
    }

    /// Follows the schedule to the next fix and publishes it (giving up on an unanswered
    /// one); None at the end. For drivers that answer, or not, one fix at a time.
    pub fn next_fix(&mut self) -> std::io::Result<Option<Epoch>> {
        loop {
            match self.next() {
                Next::Done => return Ok(None),
                Next::Publish => return Ok(Some(self.publish())),
                Next::AwaitCommand { .. } => self.give_up(),
                Next::Step => {
                    self.step()?;
                }
            }
        }
    }

    /// The sentences for now; the run then expects the command answering this fix.
    pub fn publish(&mut self) -> Epoch {
        let e = self.gps.epoch(self.plant.time(), self.plant.state());
        if self.pending_fix_ms.is_some() {
            self.fixes_unanswered += 1;
        }
        self.pending_fix_ms = Some(e.fix_time_ms);
        self.published_at_step = Some(self.steps);
        self.gave_up = false;
        self.intake.published(e.fix_time_ms);
        if let Some((t, _)) = self.trc.as_mut() {
            t.published();
        }
        self.fixes_sent += 1;
        e
    }

    /// Decodes command bytes and applies what is accepted; returns true when one of them
    /// answered the pending fix.
    /// The fix published last and not answered yet (UTC ms of day).
    pub fn pending_fix_ms(&self) -> Option<u32> {
        self.pending_fix_ms
    }

    /// The fix the last applied command answered (UTC ms of day).
    pub fn last_applied_fix_ms(&self) -> Option<u32> {
        self.intake.last_applied_fix_ms()
    }

    /// Applies only command frames tagged under `key` (see `protocol::frame::FrameKey`).
    pub fn set_frame_key(&mut self, key: Option<protocol::frame::FrameKey>) {
        self.intake.set_key(key);
    }

    /// Decodes command bytes of a stream and applies what is accepted; returns true when one of
    /// them answered the pending fix (see [`PlantRun::on_commands`]).
    pub fn on_command_bytes(&mut self, bytes: &[u8]) -> bool {
        self.on_commands(bytes, false)
    }

    /// Takes commands in `format` from now on. With `adam4024` the scenario's `[adam4024]`
    /// modules are emulated on the command link: each channel write changes that output at
    /// once, as the module's DAC does, and **in lockstep the write to the last channel of the
    /// table (jet C's azimuth) answers the fix published last**: the controller writes the
    /// channels in the table's order once per fix, and nothing on the ADAM line says which fix
    /// a write is for. With `trc` the scenario's `[trc]` thruster drives read TRC demands (see
    /// [`crate::trc_intake`]: **in lockstep the first complete set of demands after a fix,
    /// every jet's at least once, answers it**) and answer each set with TRD.
    ///
    /// With `modbus` the plant is the jets' Modbus server of the scenario's `[modbus]` (its
    /// `framing` set by the shell from the link): the demands apply as they are written, and
    /// **in lockstep a write that includes the heartbeat register answers the fix published
    /// last** (the controller writes the demands and the heartbeat in one write-multiple a
    /// command).
    pub fn set_commands_format(&mut self, format: JetsFormat) -> Result<(), PlantError> {
        self.trc = None;
        if format == JetsFormat::Trc {
            let cfg = &self.scenario.trc;
            cfg.validate()?;
            let p = &self.scenario.jets;
            let curve = protocol::trc::ShaftCurve {
                min_rpm: p.min_shaft_speed_rpm,
                max_rpm: p.max_shaft_speed_rpm,
                max_thrust_n: p.bollard_thrust_at_max_speed_n,
            };
            let c = self.plant.command();
            self.trc = Some((
                TrcIntake::new(cfg, curve, c.thrust_n, c.azimuth_rad),
                Vec::new(),
            ));
        }
        self.modbus = None;
        if format == JetsFormat::Modbus {
            let cfg = &self.scenario.modbus;
            cfg.validate()?;
            self.modbus = Some(ModbusIntake {
                server: ModbusServer::new(cfg, self.plant.model().jet.pump.max_thrust_n),
                replies: Vec::new(),
            });
        }
        self.adam = match format {
            JetsFormat::Frame | JetsFormat::Trc | JetsFormat::Modbus => None,
            JetsFormat::Adam4024 => {
                let cfg = &self.scenario.adam4024;
                cfg.validate()?;
                Some(AdamIntake {
                    bus: Adam4024Bus::new(cfg),
                    replies: Vec::new(),
                    last_channel: *cfg.channels().last().expect("a table has channels"),
                })
            }
        };
        Ok(())
    }

    /// Replies of the emulated modules not yet sent back (ADAM-4024 only), appended to `out`.
    pub fn take_replies(&mut self, out: &mut Vec<u8>) {
        if let Some(a) = self.adam.as_mut() {
            out.append(&mut a.replies);
        }
        if let Some((_, r)) = self.trc.as_mut() {
            out.append(r);
        }
        if let Some(m) = self.modbus.as_mut() {
            out.append(&mut m.replies);
        }
    }

    /// The thruster drives' counters (TRC only).
    pub fn trc_counters(&self) -> Option<TrcCounters> {
        self.trc.as_ref().map(|t| t.0.counters)
    }

    fn on_trc(&mut self, bytes: &[u8]) -> bool {
        let Some((t, replies)) = self.trc.as_mut() else {
            return false;
        };
        let fed = t.feed(bytes, self.plant.time());
        if fed.changed {
            let (thrust_n, azimuth_rad) = t.command();
            self.plant.set_command(JetCommand {
                thrust_n,
                azimuth_rad,
            });
        }
        if fed.sets == 0 {
            return false;
        }
        let (shaft_radps, azimuth_rad) = self.plant.drive_feedback();
        for _ in 0..fed.sets {
            t.respond(shaft_radps, azimuth_rad, replies);
        }
        self.completed(fed.sets)
    }

    /// `sets` whole commands came on a line that says not which fix they are for (ADAM-4024,
    /// TRC, Modbus): counted as applied, and the first answers the fix pending, if one is.
    fn completed(&mut self, sets: u64) -> bool {
        self.intake.counters.applied += sets;
        match self.pending_fix_ms.take() {
            Some(ms) => {
                self.intake.note_applied(ms);
                true
            }
            None => false,
        }
    }

    /// The jets' Modbus server's counters (Modbus only).
    pub fn modbus_counters(&self) -> Option<ServerCounters> {
        self.modbus.as_ref().map(|m| m.server.counters)
    }

    /// The jets' Modbus server (Modbus only): its registers as a client would read them.
    pub fn modbus_server(&self) -> Option<&ModbusServer> {
        self.modbus.as_ref().map(|m| &m.server)
    }

    /// As [`PlantRun::on_command_bytes`], for a link with several clients (a Modbus TCP
    /// server's connections): `peer` tells apart their byte streams, so one client's partial
    /// request is never joined to another's. Other formats ignore it.
    pub fn on_commands_from(&mut self, bytes: &[u8], datagram: bool, peer: u64) -> bool {
        if self.modbus.is_some() {
            return self.on_modbus(bytes, peer);
        }
        self.on_commands(bytes, datagram)
    }

    fn on_modbus(&mut self, bytes: &[u8], peer: u64) -> bool {
        let Some(m) = self.modbus.as_mut() else {
            return false;
        };
        let now = self.plant.time();
        let (mut changed, mut completed) = (false, false);
        m.server.feed(peer, bytes, now, &mut m.replies, |e| {
            if let ServerEvent::Written { heartbeat } = e {
                changed = true;
                completed |= heartbeat;
            }
        });
        if changed {
            self.apply_modbus_demands();
        }
        if !completed {
            return false;
        }
        self.completed(1)
    }

    /// The Modbus demands onto the jets, or zero thrust on the held azimuths while the
    /// server's watchdog has tripped.
    fn apply_modbus_demands(&mut self) {
        let Some(m) = self.modbus.as_ref() else {
            return;
        };
        if m.server.tripped() {
            self.idle_jets();
            return;
        }
        let (thrust_n, azimuth_rad) = m.server.demands();
        self.plant.set_command(JetCommand {
            thrust_n,
            azimuth_rad,
        });
    }

    /// The emulated modules' counters (ADAM-4024 only).
    pub fn adam_counters(&self) -> Option<BusCounters> {
        self.adam.as_ref().map(|a| a.bus.counters)
    }

    fn on_adam(&mut self, bytes: &[u8]) -> bool {
        let Some(a) = self.adam.as_mut() else {
            return false;
        };
        let now = self.plant.time();
        let (mut changed, mut completed) = (false, false);
        let last = a.last_channel;
        a.bus.feed(bytes, now, &mut a.replies, |e| {
            if let BusEvent::Written(c) = e {
                changed = true;
                completed |= c == last;
            }
        });
        if changed {
            let j = a.bus.jets();
            self.plant.set_command(JetCommand {
                thrust_n: j.thrust_n,
                azimuth_rad: j.azimuth_rad,
            });
        }
        if !completed {
            return false;
        }
        self.completed(1)
    }

    /// As [`PlantRun::on_command_bytes`], for bytes of a link of either kind: a datagram
    /// (`datagram`: decoded on its own, nothing carried to the next; see
    /// `protocol::FrameDecoder::push_datagram`) or a stream's next bytes.
    pub fn on_commands(&mut self, bytes: &[u8], datagram: bool) -> bool {
        if self.adam.is_some() {
            // The ADAM line is a byte stream whatever carries it.
            return self.on_adam(bytes);
        }
        if self.trc.is_some() {
            // So is the TRC line: sentences split across datagrams are joined.
            return self.on_trc(bytes);
        }
        if self.modbus.is_some() {
            return self.on_modbus(bytes, 0);
        }
        let mut answered = false;
        let (plant, pending) = (&mut self.plant, &mut self.pending_fix_ms);
        let on_accepted = |a: crate::commands::Accepted| {
            plant.set_command(a.command);
            if *pending == Some(a.fix_time_ms) && !a.safe_state {
                *pending = None;
                answered = true;
            }
        };
        if datagram {
            self.intake.push_datagram(bytes, on_accepted);
        } else {
            self.intake.push(bytes, on_accepted);
        }
        answered
    }

    /// The jets' watchdog: command every jet to idle (keeping azimuths).
    pub fn idle_jets(&mut self) {
        let c = *self.plant.command();
        self.plant.set_command(JetCommand {
            thrust_n: [0.0; 3],
            azimuth_rad: c.azimuth_rad,
        });
    }

    /// One physics step, recorded; returns the row recorded (the state the step started from).
    pub fn step(&mut self) -> std::io::Result<crate::truth::TruthRow> {
        if let Some(a) = self.adam.as_mut() {
            let mut tripped = false;
            a.bus.tick(self.plant.time(), |_| tripped = true);
            if tripped {
                tracing::warn!(
                    "t = {:.1} s: an ADAM-4024 watchdog fired (no command for {} s): its channels at their emergency-stop values",
                    self.plant.time(),
                    a.bus.config().watchdog_s
                );
                let j = a.bus.jets();
                self.plant.set_command(JetCommand {
                    thrust_n: j.thrust_n,
                    azimuth_rad: j.azimuth_rad,
                });
            }
        }
        if let Some((t, _)) = self.trc.as_mut()
            && t.tick(self.plant.time())
        {
            tracing::warn!(
                "t = {:.1} s: the thruster drives' watchdog fired (no TRC demand for {} s): every jet to idle, azimuths held",
                self.plant.time(),
                t.config().watchdog_s
            );
            let (thrust_n, azimuth_rad) = t.command();
            self.plant.set_command(JetCommand {
                thrust_n,
                azimuth_rad,
            });
        }
        let now = self.plant.time();
        if let Some(m) = self.modbus.as_mut() {
            let mut tripped = false;
            m.server.tick(now, |_| tripped = true);
            let mut written = false;
            m.server.poll(now, &mut m.replies, |e| {
                written |= matches!(e, ServerEvent::Written { .. })
            });
            if tripped {
                tracing::warn!(
                    "t = {now:.1} s: the Modbus heartbeat has not changed for the watchdog's {} s: jets to zero thrust, azimuths held",
                    f64::from(m.server.holding(protocol::modbus::hr::WATCHDOG)) / 10.0
                );
            }
            if tripped || written {
                self.apply_modbus_demands();
            }
        }
        let row = self.plant.step();
        if let Some(m) = self.modbus.as_mut() {
            let offset = self.plant.encoder_offset_rad();
            m.server.set_feedback(
                row.jets.map(|j| j.shaft_speed_rpm),
                std::array::from_fn(|i| {
                    crate::simulation::encoder_reading(row.jets[i].azimuth_rad, offset[i])
                }),
                row.jets.map(|j| j.thrust_n),
            );
        }
        self.metrics.record(&row);
        if self.plant.has_jet_failures() {
            let t = &self.scenario.target;
            let pos = (t.x_m - row.x_m).hypot(t.y_m - row.y_m);
            let head = platform::wrap_pi(t.psi_deg.to_radians() - row.psi_rad)
                .to_degrees()
                .abs();
            self.plant.observe_station_error(pos, head);
        }
        self.recorder.record(&row)?;
        self.steps += 1;
        Ok(row)
    }

    /// The metrics (25)–(26) and station-keeping figures so far.
    pub fn metrics(&self) -> MetricSummary {
        self.metrics.summary()
    }

    /// What the command intake has counted so far.
    pub fn command_counters(&self) -> CommandCounters {
        self.intake.counters
    }

    /// Closes the truth record (its last row at the final time) and builds the summary.
    pub fn finish(mut self, clock: &str, wall_s: f64) -> std::io::Result<Summary> {
        self.recorder.record(&self.plant.truth_row())?;
        let m = self.metrics.summary();
        let c = self.intake.counters;
        let (hash, truth_error) = self.recorder.finish();
        Ok(Summary {
            scenario: self.scenario.name.clone(),
            clock: clock.into(),
            seed: self.scenario.seed,
            sim_s: self.plant.time(),
            wall_s,
            fixes_sent: self.fixes_sent,
            commands_applied: c.applied,
            commands_rejected: c.rejected(),
            metrics: m,
            trajectory_sha256: hash,
            interrupted: false,
            commands: c,
            commands_clamped: c.clamped,
            fixes_unanswered: self.fixes_unanswered + u64::from(self.pending_fix_ms.is_some()),
            publish_jitter_p50_ms: None,
            publish_jitter_p99_ms: None,
            command_latency_p50_ms: None,
            command_latency_p99_ms: None,
            timing: None,
            peak_rss_mb: None,
            adam4024: self.adam.as_ref().map(|a| a.bus.counters),
            adam4024_line_load: self.adam.as_ref().map(|a| {
                let c = a.bus.counters;
                let bits = (c.bytes_in + c.bytes_out) as f64 * 10.0;
                bits / f64::from(a.bus.config().baud) / self.plant.time().max(1e-9)
            }),
            trc: self.trc.as_ref().map(|t| t.0.counters),
            modbus: self.modbus.as_ref().map(|m| m.server.counters),
            log_error: truth_error.map(|e| format!("the truth log: {e}: it stops there")),
            failed: None,
            jet_failures: self.plant.jet_failure_events(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::JetCommandFrame;
    use protocol::frame::FRAME_VERSION;

    fn answer(fix_time_ms: u32) -> Vec<u8> {
        let mut out = vec![];
        JetCommandFrame {
            version: FRAME_VERSION,
            seq: 0,
            fix_time_ms,
            flags: 0,
            thrust_n: [2000.0; 3],
            azimuth_rad: [0.0; 3],
        }
        .encode_into(&mut out);
        out
    }

    #[test]
    fn the_schedule_publishes_awaits_steps_and_ends() {
        let mut s = Scenario::load(std::path::Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../fixtures/scenarios/calm-short.toml"
        )))
        .unwrap();
        s.duration_s = 0.4;
        let mut run = PlantRun::new(&s, None).unwrap();
        assert_eq!(run.next(), Next::Publish);
        let e = run.publish();
        assert_eq!(
            run.next(),
            Next::AwaitCommand {
                fix_time_ms: e.fix_time_ms
            }
        );
        // A frame answering some other fix does not release the wait.
        run.on_command_bytes(&answer(e.fix_time_ms + 1));
        assert!(matches!(run.next(), Next::AwaitCommand { .. }));
        assert!(run.on_command_bytes(&answer(e.fix_time_ms)));
        for _ in 0..run.steps_per_fix() {
            assert_eq!(run.next(), Next::Step);
            run.step().unwrap();
        }
        // The second fix goes unanswered: giving up lets the run go on, and it is counted.
        assert_eq!(run.next(), Next::Publish);
        run.publish();
        run.give_up();
        assert_eq!(run.next(), Next::Step);
        while run.next() == Next::Step {
            run.step().unwrap();
        }
        assert_eq!(run.next(), Next::Done);
        assert_eq!(run.next_fix().unwrap().map(|e| e.fix_time_ms), None);
        let summary = run.finish("lockstep", 0.0).unwrap();
        assert_eq!((summary.fixes_sent, summary.fixes_unanswered), (2, 1));
    }

    /// calm-short for `duration_s`, its commands in `format`.
    fn run_taking(format: JetsFormat, duration_s: f64) -> PlantRun {
        let mut s = Scenario::load(std::path::Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../fixtures/scenarios/calm-short.toml"
        )))
        .unwrap();
        s.duration_s = duration_s;
        let mut run = PlantRun::new(&s, None).unwrap();
        run.set_commands_format(format).unwrap();
        run
    }

    fn adam_run(duration_s: f64) -> PlantRun {
        run_taking(JetsFormat::Adam4024, duration_s)
    }

    fn adam_command(run: &PlantRun, thrust_n: f64, azimuth_rad: f64) -> Vec<u8> {
        use protocol::adam4024::{Adam4024Host, JetSignals};
        let mut host = Adam4024Host::new(&run.scenario.adam4024);
        let mut out = Vec::new();
        host.write(
            &JetSignals {
                thrust_n: [thrust_n; 3],
                azimuth_rad: [azimuth_rad; 3],
            },
            0.0,
            &mut out,
        );
        out
    }

    #[test]
    fn over_adam4024_the_last_channel_written_answers_the_fix() {
        let mut run = adam_run(1.0);
        let e = run.publish();
        let bytes = adam_command(&run, 6000.0, 1.0);
        // Everything but the last write (jet C's azimuth): each output changes, the fix waits.
        let last_cr = bytes[..bytes.len() - 1]
            .iter()
            .rposition(|&b| b == b'\r')
            .unwrap();
        assert!(!run.on_command_bytes(&bytes[..=last_cr]));
        assert_eq!(
            run.next(),
            Next::AwaitCommand {
                fix_time_ms: e.fix_time_ms
            }
        );
        assert!((run.plant().command().thrust_n[2] - 6000.0).abs() < 5.0);
        assert!(run.on_command_bytes(&bytes[last_cr + 1..]));
        assert_eq!(run.next(), Next::Step);
        assert_eq!(run.last_applied_fix_ms(), Some(e.fix_time_ms));
        let c = run.plant().command();
        for i in 0..3 {
            // 12 bits over 0-20 kN and 0-360°.
            assert!((c.thrust_n[i] - 6000.0).abs() <= 20_000.0 / 4095.0 / 2.0 + 1e-9);
            assert!((c.azimuth_rad[i] - 1.0).abs() <= std::f64::consts::TAU / 4095.0 / 2.0 + 1e-9);
        }
        let mut replies = Vec::new();
        run.take_replies(&mut replies);
        assert_eq!(replies, b">\r".repeat(6), "one '>' a write");
    }

    #[test]
    fn the_modules_watchdog_idles_the_jets_when_the_commands_stop() {
        use protocol::adam4024::{Adam4024Host, JetSignals};
        let mut run = adam_run(6.0);
        let cfg = run.scenario.adam4024.clone();
        let mut host = Adam4024Host::new(&cfg);
        let idle = JetSignals {
            thrust_n: [300.0; 3],
            azimuth_rad: [0.5, 2.5, -1.5],
        };
        let mut out = Vec::new();
        host.setup(&idle, 0.0, &mut out);
        let e = run.next_fix().unwrap().unwrap();
        assert_eq!(e.fix_time_ms, run.pending_fix_ms().unwrap());
        run.on_command_bytes(&out);
        run.on_command_bytes(&adam_command(&run, 9000.0, 0.0));
        // No command after t = 0: the watchdog (3 s) fires after t = 3 s, not before.
        let mut tripped_at = None;
        while run.next_fix().unwrap().is_some() {
            if tripped_at.is_none() && run.adam_counters().unwrap().watchdog_trips > 0 {
                tripped_at = Some(run.time());
            }
        }
        let t = tripped_at.expect("the watchdog fired");
        assert!(
            t > cfg.watchdog_s && t <= cfg.watchdog_s + 0.25,
            "tripped at {t}"
        );
        assert_eq!(
            run.adam_counters().unwrap().watchdog_trips,
            2,
            "both modules"
        );
        let c = run.plant().command();
        for i in 0..3 {
            assert!((c.thrust_n[i] - 300.0).abs() < 5.0, "{c:?}");
            assert!(
                (c.azimuth_rad[i] - idle.azimuth_rad[i]).abs() < 0.002,
                "{c:?}"
            );
        }
    }

    fn modbus_run(duration_s: f64) -> PlantRun {
        run_taking(JetsFormat::Modbus, duration_s)
    }

    fn modbus_write(address: u16, values: &[u16]) -> Vec<u8> {
        use protocol::modbus::{Framing, Request, encode_adu};
        let mut pdu = vec![];
        Request::WriteMultiple {
            address,
            values: values.to_vec(),
        }
        .encode_into(&mut pdu);
        let mut out = vec![];
        encode_adu(Framing::Tcp, 1, 1, &pdu, &mut out);
        out
    }

    #[test]
    fn over_modbus_the_write_with_the_heartbeat_answers_the_fix() {
        let mut run = modbus_run(1.0);
        let e = run.publish();
        // Demands without the heartbeat apply, but do not answer the fix.
        assert!(!run.on_command_bytes(&modbus_write(0, &[600, 9000])));
        assert_eq!(run.plant().command().thrust_n[0], 6000.0);
        assert!(matches!(run.next(), Next::AwaitCommand { .. }));
        assert!(run.on_command_bytes(&modbus_write(0, &[700, 9000, 10, 0, 20, 18000, 1])));
        assert_eq!(run.next(), Next::Step);
        assert_eq!(run.last_applied_fix_ms(), Some(e.fix_time_ms));
        let c = run.plant().command();
        assert_eq!(c.thrust_n, [7000.0, 100.0, 200.0]);
        assert!((c.azimuth_rad[0] - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert!((c.azimuth_rad[2] - std::f64::consts::PI).abs() < 1e-12);
        let mut replies = vec![];
        run.take_replies(&mut replies);
        assert_eq!(replies.len(), 2 * 12, "two write responses");
        // Over the rated thrust: exception 0x03, nothing applied, counted.
        assert!(!run.on_command_bytes(&modbus_write(0, &[2001, 0, 0, 0, 0, 0, 2])));
        assert_eq!(run.plant().command().thrust_n[0], 7000.0);
        assert_eq!(run.modbus_counters().unwrap().illegal_value, 1);
        replies.clear();
        run.take_replies(&mut replies);
        assert_eq!(&replies[7..], [0x90, 3]);
    }

    #[test]
    fn the_modbus_watchdog_idles_the_jets_when_the_heartbeat_stops() {
        let mut run = modbus_run(6.0);
        run.next_fix().unwrap();
        run.on_command_bytes(&modbus_write(0, &[900, 4500, 900, 4500, 900, 4500, 1]));
        let mut tripped_at = None;
        while run.next_fix().unwrap().is_some() {
            if tripped_at.is_none() && run.modbus_counters().unwrap().watchdog_trips > 0 {
                tripped_at = Some(run.time());
            }
        }
        // 3 s by default, on plant time.
        let t = tripped_at.expect("the watchdog fired");
        assert!(t > 3.0 && t <= 3.25, "tripped at {t}");
        let c = run.plant().command();
        assert_eq!(c.thrust_n, [0.0; 3]);
        assert!(
            (c.azimuth_rad[0] - std::f64::consts::FRAC_PI_4).abs() < 1e-12,
            "held"
        );
        let s = run.modbus_server().unwrap();
        assert_eq!(s.input(protocol::modbus::ir::WATCHDOG_TRIPS), 1);
        // The feedback is the plant's: jet A's azimuth turned to the 45° demanded.
        let a = f64::from(s.input(protocol::modbus::ir::azimuth(0))) / 100.0;
        assert!((a - 45.0).abs() < 1.0, "{a}°");
    }

    #[test]
    fn over_trc_the_first_complete_set_after_a_fix_answers_it_with_three_responses() {
        use protocol::nmea::thruster::{RpmMode, Trc, TrcStatus, write_trc};
        let mut run = run_taking(JetsFormat::Trc, 1.0);
        let demand = |thruster| {
            write_trc(
                "RC",
                &Trc {
                    thruster,
                    rpm: Some((1131.0, RpmMode::Rpm)),
                    pitch: None,
                    azimuth_deg: Some(0.0),
                    location: Some('B'),
                    status: TrcStatus::Command,
                },
            )
            .into_bytes()
        };
        let e = run.publish();
        assert!(!run.on_command_bytes(&demand(1)));
        assert!(!run.on_command_bytes(&demand(3)));
        assert!(matches!(run.next(), Next::AwaitCommand { .. }));
        assert!(run.on_command_bytes(&demand(2)));
        assert_eq!(run.next(), Next::Step);
        assert_eq!(run.last_applied_fix_ms(), Some(e.fix_time_ms));
        let c = run.plant().command();
        for i in 0..3 {
            assert!((c.thrust_n[i] - 20_000.0 * (1131.0f64 / 1600.0).powi(2)).abs() < 1e-6);
            assert!((c.azimuth_rad[i] - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        }
        let mut replies = Vec::new();
        run.take_replies(&mut replies);
        let text = String::from_utf8(replies).unwrap();
        let numbers: Vec<_> = text
            .lines()
            .map(|l| l.split(',').nth(1).unwrap().to_string())
            .collect();
        assert_eq!(numbers, ["1", "2", "3"], "{text}");
        assert!(text.lines().all(|l| l.starts_with("$RCTRD,")), "{text}");
        let summary = run.finish("lockstep", 0.0).unwrap();
        let t = summary.trc.unwrap();
        assert_eq!((t.demands, t.sets, t.responses), (3, 1, 3));
        assert_eq!(summary.commands_applied, 1);
    }
}
