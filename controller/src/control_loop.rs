//! The controller as a sans-IO state machine, its four stages in order: the intake (bytes
//! from the position and heading links to believed fixes, [`crate::intake`]), the estimate and
//! the law and the allocation (one [`ControlStep`], the composition the loop analysis
//! linearises), and the jets line's output ([`crate::jets_writer`]; ADAM-4024 replies back in).
//! Control time comes only from the fixes' UTC time; the shell's monotonic clock (`now_s`) is
//! used for two things: the fix watchdog that starts the safe state when fixes stop arriving
//! at all, and the modules' reply timeout.

use nalgebra::Vector3;

use links::address::Carries;
use protocol::JetCommandFrame;
use protocol::frame::{FLAG_SAFE_STATE, FLAG_SATURATED, FRAME_VERSION};

pub use crate::alarms::{AlarmId, AlarmMonitor, AlarmsRaised, FixObservation, TickObservation};
use crate::allocation::{Allocation, Allocator};
use crate::allocation_stage::AllocationStage;
use crate::config::{ConfigError, ControllerConfig};
use crate::control_step::{ControlStep, StepInput};
use crate::intake::{Intake, Measurement, MeasurementSink, ReceiverTime, Start};
use crate::jets_writer::JetsWriter;
use crate::law::LawState;
use crate::pose_estimator::{self, PoseEstimator};
use crate::refusals::Refusal;

/// Which input a chunk of bytes came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Input {
    /// The position link (GGA or RMC, or gpsd's TPV); it may carry the headings too.
    Position,
    /// The heading link (HDT, THS or `$PTNL,AVR`, or gpsd's ATT), when the heading has its own.
    Heading,
}

fn no_alarms(by_jet: &[u64; 3]) -> bool {
    by_jet.iter().all(|&n| n == 0)
}

/// Why sentences and fixes were refused; every refusal is counted, none is fatal.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct Counters {
    /// Sentences (and gpsd reports) read, whatever became of them.
    pub sentences: u64,
    /// Sentences with a wrong or missing checksum.
    pub bad_checksum: u64,
    /// Sentences longer than `max_sentence_chars` (82 with `strict_nmea`).
    pub too_long: u64,
    /// Taken, but longer than NMEA 0183's 82 characters (high-precision receivers).
    pub longer_than_82: u64,
    /// GGAs whose fix quality is not in `accepted_gga_qualities` (6, 7, 8 by default).
    pub refused_quality: u64,
    /// `$PTNL,AVR` headings whose quality is not in `accepted_avr_qualities` (RTK fixed alone
    /// by default).
    pub refused_heading_quality: u64,
    /// HDG and HDM sentences: a magnetic heading (a compass's, before deviation and
    /// variation), never steered by.
    pub magnetic_heading: u64,
    /// Fixes that came with no heading, or one older than `fix_timeout_s` (by the monotonic
    /// clock, or by the receivers' own time: see [`crate::intake`]).
    pub no_heading: u64,
    /// Sentences (or gpsd reports) that could not be parsed.
    pub malformed: u64,
    /// Well-formed sentences the controller does not steer by (GSV, VTG…).
    pub other_sentences: u64,
    /// Position reports saying there is no fix, and heading sentences with no valid heading.
    pub no_fix: u64,
    /// Fixes at the time of the last one or before it.
    pub duplicate_or_old_fix: u64,
    /// Fixes dated too far after the last one (`plausibility.max_fix_lead_s`).
    pub future_fix: u64,
    /// Fixes farther than `plausibility.site_radius_m` from the site.
    pub outside_site: u64,
    /// Fixes outside the gate around the estimator's prediction.
    pub implausible_position: u64,
    /// Headings that moved faster than the platform can turn (a 180° dual-antenna flip).
    pub implausible_heading: u64,
    /// Times a run of such refusals was ended by believing the receiver again: the time base,
    /// the position or the heading re-anchored and the estimator restarted.
    pub resyncs: u64,
    /// Position reports with a new time that arrived sooner than half a fix interval after
    /// the last (at the pace believed fixes arrive): a receiver does not report faster than its
    /// rate, a burst or a second writer does (see [`crate::reacceptance`]). Counted, not
    /// refused: a stalled reader's backlog is early too.
    pub early_reports: u64,
    /// Episodes of two position streams on one input: runs of refusals that agree among
    /// themselves, cut again and again by believed fixes (a second writer interleaved with the
    /// receiver; see [`crate::reacceptance::Interleaving`]). Warned once an episode.
    pub interleaved_streams: u64,
    /// Fix intervals longer than the gap (`gap_s`, or 2.5 measured fix intervals): the
    /// estimator reset.
    pub gaps: u64,
    /// Fixes believed: each answered with one command.
    pub fixes: u64,
    /// Of them, a further position reference's taken while the own receiver was silent
    /// (`[voting] changeover`).
    pub substitute_fixes: u64,
    /// Headings taken.
    pub headings: u64,
    /// Of them, the gyro's, steered by while the compass was isolated (`[voting]
    /// heading_changeover`).
    pub gyro_headings: u64,
    /// The compass's headings judged and not taken while the gyro was steered by.
    pub compass_headings_passed_over: u64,
    /// Times the gyro took the compass's place.
    pub heading_changeovers: u64,
    /// Commands written (the active ones and the safe state's).
    pub frames: u64,
    /// Times the safe state was entered (no fix or no heading for `fix_timeout_s`).
    pub safe_state_entries: u64,
    /// Fixes whose demand was scaled down to the jets' maximum.
    pub saturated: u64,
    /// Bytes outside any sentence line (binary protocols, line noise).
    pub bytes_skipped: u64,
    /// With `jets_format = "adam4024"` (or `"modbus"`, its requests): commands written to the
    /// modules, and how they were
    /// answered (`>`/`!`, `?AA`, nothing within `reply_timeout_s`, a reply matching nothing).
    pub jets_commands: u64,
    /// Commands the modules acknowledged.
    pub jets_acknowledged: u64,
    /// Commands the modules refused (`?AA`).
    pub jets_refused: u64,
    /// Commands not answered within `reply_timeout_s`.
    pub jets_timeouts: u64,
    /// Replies that matched no command, or failed their checksum.
    pub jets_unexpected_replies: u64,
    /// With `jets_format = "modbus"`: reads of the server's input registers (the jets'
    /// achieved speed, azimuth and thrust) answered.
    pub jets_feedback_reads: u64,
    /// The controller process's peak resident memory, MB (filled by its shell at the end).
    pub peak_rss_mb: Option<f64>,
    /// The site taken from the first believed fix (`[site] capture = "first-fix"`):
    /// latitude and longitude, degrees; None when the configured site is kept.
    pub site_captured: Option<[f64; 2]>,
    /// The receivers' fix rate as measured (from the shortest recurring of the last 25
    /// intervals between believed fixes, on their own clock; see [`crate::fix_rate`]), Hz;
    /// None before three.
    pub fix_rate_hz_measured: Option<f64>,
    /// Lines, fixes and commands left out of `--log` and `--mcap` because [`MAX_EVENTS`] were
    /// already waiting to be written (a shell that did not drain them after a read); 0 in a
    /// complete log.
    pub log_events_dropped: u64,
    /// Writes to `--log` or `--mcap` that failed (a full disk): the first stops that log, with
    /// an error; control goes on, and the program exits non-zero after its summary.
    pub log_write_failures: u64,
    /// Writes to the jets' link that missed their deadline (a line nobody drains): each
    /// leaves the link alone for a second; the program exits non-zero after its summary.
    pub jets_write_stalls: u64,
    /// Writes for the jets dropped: those that missed their deadline, and those that came
    /// while the link was left alone.
    pub jets_writes_dropped: u64,
    /// Times the ADAM-4024 modules answered nothing for the safe state's timeout while
    /// commands timed out ([`SafeReason::JetsUnanswered`]): each entered the safe state, with
    /// an error; the program exits non-zero after its summary.
    pub jets_unanswered_escalations: u64,
    /// With `[trc] feedback`: times a jet's TRD stayed off its demand for `feedback_alarm_s`
    /// (see [`crate::trc_line`]).
    pub jets_feedback_alarms: u64,
    /// The same per jet A, B, C (which jets' feedback alarmed); absent when none did.
    #[serde(skip_serializing_if = "no_alarms")]
    pub jets_feedback_alarms_by_jet: [u64; 3],
    /// Episodes of a second writer on an input link: a `tcp-server://` connection, or a
    /// `udp://` sender without `?from=`, sending while another was live (filled by the shell
    /// from its links; see `links::live_input::WriterWatch`).
    pub second_writers: u64,
    /// Lines a live TCP input dropped because the controller was behind (busy or stopped):
    /// more than two epochs unread, the older ones go, as a pty's (filled by the shell).
    pub input_backlog_dropped_lines: u64,
    /// Times an alarm was raised (normal → active, any alarm; see [`crate::alarms`]).
    pub alarms_raised: u64,
    /// ALR sentences not sent: more were waiting than the bound, or the `--alerts` link was
    /// behind (its queue full).
    pub alerts_dropped: u64,
    /// Each alarm raised: its number, name, first time (the receivers' UTC time of day and
    /// seconds after the first fix) and how often; only those raised, in number order.
    pub alarms: AlarmsRaised,
    /// With `[wind_feedforward] enabled`: the mean horizontal wind force fed forward per fix,
    /// N (absent without it).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub wind_feedforward_mean_n: Option<f64>,
    /// With it: the largest horizontal force fed forward, N.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub wind_feedforward_max_n: Option<f64>,
    /// With it: the wind sensor's MWV sentences taken.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub wind_mwv_taken: Option<u64>,
    /// With it: MWV sentences refused (malformed, invalid, a true wind, faster than 75 m/s).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub wind_mwv_refused: Option<u64>,
    /// With it: fixes at which the last MWV was older than `stale_after_s` (the feed-forward
    /// fading), the fixes before the first included.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub wind_feedforward_stale_fixes: Option<u64>,
}

impl Counters {
    /// One line for a person: what was steered by, then only the counters that are not zero,
    /// by their JSON names.
    pub fn human(&self) -> String {
        let v = serde_json::to_value(self).unwrap_or_default();
        let mut line = format!(
            "{} fixes answered with {} frames ({} safe-state entries)",
            self.fixes, self.frames, self.safe_state_entries
        );
        let rest: Vec<String> = v
            .as_object()
            .into_iter()
            .flatten()
            .filter(|(k, n)| {
                !matches!(k.as_str(), "fixes" | "frames" | "safe_state_entries")
                    && n.as_u64().is_some_and(|n| n > 0)
            })
            .map(|(k, n)| format!("{k} {n}"))
            .collect();
        if !rest.is_empty() {
            line.push_str("; ");
            line.push_str(&rest.join(", "));
        }
        line
    }
}

/// One fix's worth of controller internals, for the log.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FixRecord {
    /// The fix's time on the fixes' unwrapped clock, s.
    pub fix_time_s: f64,
    /// The fix as received (the antenna's, before the lever arm), degrees.
    pub lat_deg: f64,
    /// The fix's longitude as received, degrees.
    pub lon_deg: f64,
    /// The antenna's altitude above mean sea level as received (GGA), m.
    pub altitude_m: Option<f64>,
    /// The measured pose of G (x, y in {I}, m; unwrapped ψ, rad).
    pub measured: Vector3<f64>,
    /// The estimated pose η the law fed back.
    pub filtered: Vector3<f64>,
    /// The estimated pose rate η̇ the law fed back.
    pub rate: Vector3<f64>,
    /// The jets' thrusts and azimuths commanded, with the demand and what they achieve.
    pub allocation: Allocation,
}

/// One thing the loop took in or gave out, for a log (see [`ControlLoop::keep_events`]): every
/// line read, every fix believed and every command written, in the order they happened.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// A line read (a sentence, or one of gpsd's reports), whatever became of it, with the
    /// receiver's time it carries (None: it carries none, an HDT, a GSV).
    Received {
        /// Which link it came on.
        input: Input,
        /// The line without its line end (lossy UTF-8: line noise is logged, not refused).
        text: String,
        /// The receiver's time of day and date it gives, if any.
        time: Option<ReceiverTime>,
        /// Monotonic time it was read at, s.
        now_s: f64,
    },
    /// A fix believed, and what the stages made of it.
    Fix {
        /// The fix's UTC time of day, s.
        time_of_day_s: f64,
        /// The controller's internals at it.
        record: FixRecord,
        /// Monotonic time, s.
        now_s: f64,
    },
    /// An alarm's ALR sentence (a change, or an active alarm's repeat; see
    /// [`crate::alarms`]).
    Alert {
        /// The sentence without its line end.
        text: String,
        /// Monotonic time it was sent at, s.
        now_s: f64,
    },
    /// A command written (an active one or the safe state's).
    Command {
        /// Its values.
        frame: JetCommandFrame,
        /// The bytes written to the jets line for it (with the ADAM-4024 modules' set-up before
        /// the first).
        wire: Vec<u8>,
        /// The UTC time of day of the fix it answers; None for the safe state's, which answer
        /// none.
        time_of_day_s: Option<f64>,
        /// Monotonic time it was written at, s.
        now_s: f64,
    },
}

/// Most events held between two [`ControlLoop::drain_events_into`]. The shells drain after
/// every read and tick, and one read of n bytes makes at most n / 2 + 1 lines (the shortest is
/// `$` and a line feed; the one more, a line begun in the read before), each one event, and at
/// most n / 20 fixes (a GGA or RMC with a time and a position is longer), each a fix and a
/// command: 2049 + 410 for the shells' 4096-byte reads. Past it, events are counted
/// ([`Counters::log_events_dropped`]) and not held: a log has a bound, not a leak.
pub const MAX_EVENTS: usize = 4096;

/// The events kept for a log, when they are kept.
#[derive(Debug, Default)]
struct Events {
    on: bool,
    queue: Vec<Event>,
}

impl Events {
    /// Keeps `event` (made only when kept: no log, no cost), or counts it as dropped.
    fn push(&mut self, counters: &mut Counters, event: impl FnOnce() -> Event) {
        if !self.on {
            return;
        }
        if self.queue.len() < MAX_EVENTS {
            self.queue.push(event());
        } else {
            counters.log_events_dropped += 1;
        }
    }
}

/// Safe-state reasons.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SafeReason {
    /// No valid fix for `fix_timeout_s`.
    NoFix,
    /// No valid heading for `fix_timeout_s`: fixes arrive, and are refused for want of one
    /// (`no_heading`), or the heading went stale while they were taken.
    NoHeading,
    /// The jets' ADAM-4024 modules answered none of the commands written to them for
    /// `fix_timeout_s` (the time the controller gives a silent receiver, 2.5 measured fix
    /// intervals when longer: at 5 Hz ten fixes, 60 channel writes, each given its line time
    /// and `reply_timeout_s` to be answered). Below the modules' own `watchdog_s`, which the
    /// configuration keeps above `fix_timeout_s` + 0.1 s, so the controller says so before the
    /// modules fall to their emergency values. No command is known to reach the jets: the law
    /// is not run, idle goes out every tick, and control resumes at the first fix after a
    /// module answers again.
    JetsUnanswered,
}

/// The DP controller of one platform: fed the receivers' bytes and the shell's monotonic
/// time, it answers each believed fix with one jets command (and the safe state's idle
/// commands when fixes stop).
pub struct ControlLoop {
    cfg: ControllerConfig,
    /// Stage 1: bytes to believed fixes.
    intake: Intake,
    /// Stages 2–4: estimate, law, allocation, output.
    stages: Stages,
    /// The last command written (a frame, or the same values as ADAM-4024 writes).
    pub last_command: Option<JetCommandFrame>,
    /// What was taken, refused and written so far.
    pub counters: Counters,
    /// The controller's internals at the last fix taken.
    pub last_record: Option<FixRecord>,
    /// What happened since the last drain, when kept for a log.
    events: Events,
    /// One line framer per further reference (index 1…) and one for the gyro (last).
    sensor_framers: Vec<protocol::nmea::LineFramer>,
    /// The wind sensor's line framer.
    wind_framer: protocol::nmea::LineFramer,
    /// The gyro's headings of one read, judged after its lines (kept: no allocation a read).
    gyro_headings: Vec<f64>,
    /// The ALR bytes not yet taken, when kept for an `--alerts` link
    /// ([`ControlLoop::keep_alerts`]).
    alerts_out: Option<Vec<u8>>,
    /// Reused between flushes.
    alert_lines: Vec<String>,
    /// ALR sentences the alerts link could not take.
    alerts_out_dropped: u64,
}

/// Most ALR bytes held for the `--alerts` link between two takes: every alarm's sentence
/// twice over at 82 characters. The shells take them after every read and tick.
pub const MAX_ALERT_BYTES: usize = 2 * crate::alarms::ALARM_COUNT * 82;

/// The stages after the intake.
struct Stages {
    /// The estimator → law → allocation composition, shared with the loop analysis.
    step: ControlStep,
    estimator: Box<dyn PoseEstimator>,
    law: LawState,
    allocation: AllocationStage,
    jets: JetsWriter,
    safe: Option<SafeReason>,
    /// In the safe state for [`SafeReason::JetsUnanswered`] (apart from `safe`, which the
    /// intake's silence drives).
    jets_lost: bool,
    seq: u32,
    /// The voting between position references and the gyro's cross-check, when configured.
    voting: Option<crate::voting::Voting>,
    /// `[trc] deselect_on_alarm`: a jet whose azimuth does not follow leaves the allocation.
    deselect_on_alarm: bool,
    /// `[alarms] heading_frozen_s`: how long the gyro may repeat itself before alarm 304.
    gyro_frozen_s: f64,
    /// How long a reference may be silent before alarm 205: the fix timeout, the time the
    /// controller gives its own receiver before it holds.
    reference_silent_s: f64,
    /// The alarm monitor: observes, never acts.
    alarms: AlarmMonitor,
    /// Which heading is steered by, the compass's or the gyro's (`[voting] gyro` and
    /// `heading_changeover`).
    heading_changeover: Option<crate::heading_changeover::HeadingChangeover>,
    /// `[wind_feedforward]`, when enabled.
    wind: Option<crate::wind_feedforward::WindFeedforward>,
    /// The receivers' latest epoch, s on the fixes' unwrapped clock: the newest time of a fix
    /// taken or of a further reference's sample. The heading changeover judges by it, not by
    /// the wall clock, so a run over processes in lockstep decides as one in process does.
    epoch_s: Option<f64>,
}

impl Stages {
    fn note_epoch(&mut self, t_s: f64) {
        if self.epoch_s.is_none_or(|e| t_s > e) {
            self.epoch_s = Some(t_s);
        }
    }
}

/// The stages after the intake with the loop's public state: where the intake's fixes go.
struct Answer<'a> {
    stages: &'a mut Stages,
    counters: &'a mut Counters,
    record: &'a mut Option<FixRecord>,
    command: &'a mut Option<JetCommandFrame>,
    events: &'a mut Events,
}

impl ControlLoop {
    /// The loop `cfg` configures, steering by the estimator `cfg.estimator` names.
    pub fn new(cfg: ControllerConfig) -> Result<Self, ConfigError> {
        let estimator = pose_estimator::build(&cfg.estimator, cfg.omega_n, cfg.jets.thrust_lag_s());
        Self::with_estimator(cfg, estimator)
    }

    /// The loop of `cfg` steering by `estimator` instead of the one `cfg.estimator` names
    /// (a coupled 3-DOF estimator, or a test's).
    pub fn with_estimator(
        cfg: ControllerConfig,
        estimator: Box<dyn PoseEstimator>,
    ) -> Result<Self, ConfigError> {
        cfg.validate()?;
        let (geometry, allocator) = Allocator::for_config(&cfg)?;
        let jets = JetsWriter::new(&cfg, &geometry, allocator.idle_thrust_n);
        let allocation = AllocationStage::new(&cfg, &geometry, allocator);
        let target = Vector3::new(
            cfg.target.x_m,
            cfg.target.y_m,
            cfg.target.psi_deg.to_radians(),
        );
        let voting = cfg.voting.enabled().then(|| {
            crate::voting::Voting::new(
                &cfg.voting,
                nalgebra::Vector2::new(cfg.antenna.x_m, cfg.antenna.y_m),
                &cfg.accepted_gga_qualities,
            )
        });
        let sensor_framers = (0..cfg.voting.references.len() + 1)
            .map(|_| protocol::nmea::LineFramer::new())
            .collect();
        let wind = cfg.wind_feedforward.enabled.then(|| {
            crate::wind_feedforward::WindFeedforward::new(&cfg.wind_feedforward, &geometry)
        });
        Ok(Self {
            intake: Intake::new(&cfg),
            sensor_framers,
            gyro_headings: Vec::new(),
            wind_framer: protocol::nmea::LineFramer::new(),
            stages: Stages {
                reference_silent_s: cfg.fix_timeout_s,
                gyro_frozen_s: cfg.alarms.heading_frozen_s,
                deselect_on_alarm: cfg.trc.feedback && cfg.trc.deselect_on_alarm,
                step: ControlStep::new(&cfg, geometry, target),
                estimator,
                law: LawState::default(),
                allocation,
                jets,
                safe: None,
                jets_lost: false,
                seq: 0,
                voting,
                alarms: AlarmMonitor::new(cfg.alarms.clone()),
                epoch_s: None,
                heading_changeover: (cfg.voting.gyro && cfg.voting.heading_changeover).then(|| {
                    crate::heading_changeover::HeadingChangeover::new(
                        cfg.alarms.heading_frozen_s,
                        cfg.voting.accept_after_s,
                    )
                }),
                wind,
            },
            last_command: None,
            counters: if cfg.wind_feedforward.enabled {
                // Present from the start when enabled: a run without one MWV says so as 0.
                Counters {
                    wind_feedforward_mean_n: Some(0.0),
                    wind_feedforward_max_n: Some(0.0),
                    wind_mwv_taken: Some(0),
                    wind_mwv_refused: Some(0),
                    wind_feedforward_stale_fixes: Some(0),
                    ..Counters::default()
                }
            } else {
                Counters::default()
            },
            last_record: None,
            events: Events::default(),
            alerts_out: None,
            alert_lines: Vec::new(),
            alerts_out_dropped: 0,
            cfg,
        })
    }

    /// The configuration the loop runs.
    pub fn config(&self) -> &ControllerConfig {
        &self.cfg
    }

    /// The allocator of the moment (the two-jet one once a lost jet is lost).
    pub fn allocator(&self) -> &Allocator {
        self.stages.allocation.allocator()
    }

    /// Tags every frame from now on with `key` (frame version 2), or not (`None`).
    pub fn set_frame_key(&mut self, key: Option<protocol::frame::FrameKey>) {
        self.stages.jets.set_frame_key(key);
    }

    /// What the shell says of its input links (addresses, a serial link's baud): named in the
    /// warnings and the advice ([`crate::advice`]).
    pub fn describe_links(&mut self, links: crate::advice::InputLinks) {
        self.intake.describe_links(links);
    }

    /// When no fix has been steered: why, and what to do (see
    /// [`crate::advice::no_fix_steered`]); None once one has.
    pub fn no_fix_steered(&self) -> Option<String> {
        (self.counters.fixes == 0)
            .then(|| crate::advice::no_fix_steered(&self.counters, &self.cfg, self.intake.links()))
    }

    /// Why the loop is in the safe state, if it is.
    pub fn safe_state(&self) -> Option<SafeReason> {
        self.stages
            .safe
            .or(self.stages.jets_lost.then_some(SafeReason::JetsUnanswered))
    }

    /// Encoded frames produced so far and not yet taken (each ends with 0x00).
    pub fn take_output(&mut self) -> Vec<u8> {
        self.stages.jets.take()
    }

    /// Appends the pending output to `buf` and clears it (no allocation on the hot path).
    pub fn drain_output_into(&mut self, buf: &mut Vec<u8>) {
        self.stages.jets.drain_into(buf);
    }

    /// From now on, keeps an [`Event`] for every line read, fix believed and command
    /// written, for a log, until [`Self::drain_events_into`] takes them (what the loop steers
    /// by is the same either way).
    pub fn keep_events(&mut self) {
        self.events.on = true;
    }

    /// From now on, keeps the ALR sentences for an alerts link until
    /// [`Self::drain_alerts_into`] takes them (at most [`MAX_ALERT_BYTES`]; past it they are
    /// counted in [`Counters::alerts_dropped`]).
    pub fn keep_alerts(&mut self) {
        self.alerts_out.get_or_insert_with(Vec::new);
    }

    /// Appends the ALR bytes (CRLF-ended sentences) kept since the last call to `buf`.
    pub fn drain_alerts_into(&mut self, buf: &mut Vec<u8>) {
        if let Some(out) = self.alerts_out.as_mut() {
            buf.append(out);
        }
    }

    /// Whether the alarm `id` is active.
    pub fn alarm_active(&self, id: AlarmId) -> bool {
        self.stages.alarms.is_active(id)
    }

    /// A condition judged outside the loop (the voting between position references:
    /// [`AlarmId::ReferencesDisagree`]), raised or cleared at monotonic `now_s`; `detail`
    /// follows the alarm's title in its ALR text.
    pub fn set_alarm_condition(&mut self, id: AlarmId, active: bool, now_s: f64, detail: &str) {
        self.stages.alarms.set_condition(id, active, now_s, detail);
        self.flush_alerts(now_s);
    }

    /// The monitor's new ALR sentences to the log's events and the alerts link; its
    /// counts to the counters.
    fn flush_alerts(&mut self, now_s: f64) {
        let alarms = &mut self.stages.alarms;
        alarms.drain_into(&mut self.alert_lines);
        self.counters.alarms_raised = alarms.raised_count();
        self.counters.alarms = alarms.raised();
        for line in self.alert_lines.drain(..) {
            if let Some(out) = self.alerts_out.as_mut() {
                if out.len() + line.len() <= MAX_ALERT_BYTES {
                    out.extend_from_slice(line.as_bytes());
                } else {
                    self.alerts_out_dropped += 1;
                }
            }
            self.events.push(&mut self.counters, || Event::Alert {
                text: line.trim_end().to_string(),
                now_s,
            });
        }
        self.counters.alerts_dropped = self.stages.alarms.dropped() + self.alerts_out_dropped;
    }

    /// ALR bytes taken for the alerts link that it could not take (its queue full): counted
    /// in [`Counters::alerts_dropped`].
    pub fn count_alerts_dropped(&mut self, sentences: u64) {
        self.alerts_out_dropped += sentences;
        self.counters.alerts_dropped = self.stages.alarms.dropped() + self.alerts_out_dropped;
    }

    /// Appends the events kept since the last call to `buf`, in order, and forgets them.
    pub fn drain_events_into(&mut self, buf: &mut Vec<Event>) {
        buf.append(&mut self.events.queue);
    }

    /// The intake and, apart, where its fixes go.
    fn split(&mut self) -> (&mut Intake, Answer<'_>) {
        (
            &mut self.intake,
            Answer {
                stages: &mut self.stages,
                counters: &mut self.counters,
                record: &mut self.last_record,
                command: &mut self.last_command,
                events: &mut self.events,
            },
        )
    }

    /// Feeds bytes from a named sensor of the suite, received at monotonic time `now_s`: a
    /// further position reference of `[[voting.references]]` (its GGA or RMC, voted with at
    /// the primary's next fix), `gyro` (HDT or THS, cross-checked against the compass) or
    /// `wind` (MWV, fed forward with `[wind_feedforward] enabled`). Bytes of a name that is
    /// none of these are passed over.
    pub fn on_sensor_bytes(&mut self, name: &str, bytes: &[u8], now_s: f64) {
        if name == crate::wind_feedforward::WIND_SENSOR {
            if let Some(w) = self.stages.wind.as_mut() {
                self.wind_framer.push(bytes, |line| w.on_line(line));
                let s = w.stats();
                self.counters.wind_mwv_taken = Some(s.taken);
                self.counters.wind_mwv_refused = Some(s.refused);
            }
            return;
        }
        let Some(v) = self.stages.voting.as_mut() else {
            return;
        };
        let gyro = name == "gyro" && self.cfg.voting.gyro;
        let index = v.index(name).filter(|&i| i > 0);
        let framer = match (gyro, index) {
            (true, _) => self.sensor_framers.last_mut(),
            (false, Some(i)) => self.sensor_framers.get_mut(i - 1),
            (false, None) => None,
        };
        let Some(framer) = framer else {
            return;
        };
        let local = self.intake.local_frame();
        let mut sample = None;
        let mut headings = std::mem::take(&mut self.gyro_headings);
        framer.push(bytes, |line| {
            if gyro {
                if let Some(h) = v.on_gyro_line(line, now_s) {
                    headings.push(h.heading_deg);
                }
            } else if let Some(i) = index {
                sample = v.on_reference_line(i, line, local).or(sample);
            }
        });
        for &h in &headings {
            self.steer_heading(h, now_s);
        }
        headings.clear();
        self.gyro_headings = headings;
        if let (Some(i), Some(fix)) = (index, sample) {
            let t = self.intake.unwrapped(fix.time_of_day_s);
            self.stages.note_epoch(t);
            self.change_over(i, fix, now_s);
        }
    }

    /// `[voting] heading_changeover`: a gyro heading, judged with the compass's (see
    /// [`crate::heading_changeover`]), and steered by while the compass is isolated.
    fn steer_heading(&mut self, heading_deg: f64, now_s: f64) {
        use crate::heading_changeover::Decision;
        let interval = self.intake.fix_interval_s();
        let (Some(c), Some(epoch)) = (self.stages.heading_changeover.as_mut(), self.stages.epoch_s)
        else {
            return;
        };
        let decision = c.on_gyro(heading_deg, epoch, interval);
        let on_gyro = c.steering_by_gyro();
        match decision {
            Decision::ToGyro(why) => {
                tracing::warn!(
                    "heading changeover: the compass is isolated ({why:?}); steering by the gyro"
                );
                self.counters.heading_changeovers += 1;
                self.intake.steer_by_gyro(true);
            }
            Decision::ToCompass => {
                tracing::info!(
                    "heading changeover: the compass has agreed with the gyro again; steering by the compass"
                );
                self.intake.steer_by_gyro(false);
            }
            Decision::Keep => {}
        }
        if on_gyro {
            let first = matches!(decision, Decision::ToGyro(_));
            let (intake, mut answer) = self.split();
            intake.on_gyro_heading(heading_deg, first, now_s, &mut answer);
        }
        let detail = match decision {
            Decision::ToGyro(why) => format!("{why:?}").to_lowercase(),
            _ => String::new(),
        };
        self.stages
            .alarms
            .set_condition(AlarmId::CompassIsolated, on_gyro, now_s, &detail);
        self.flush_alerts(now_s);
    }

    /// `[voting] changeover`: a further reference's new sample, taken as the fix when the own
    /// receiver has missed an epoch and it is the first reference that is accepted and
    /// current. 1.5 fix intervals: more than one, so the own receiver's fix of an epoch whose
    /// further samples came first is not pre-empted; less than the gap's 2.5, so the track goes
    /// on without the estimator's reset (at 5 Hz the first substitute is 0.4 s after the last
    /// fix, the gap 0.5 s, the safe state 2 s).
    fn change_over(&mut self, index: usize, fix: crate::intake::ReportedFix, now_s: f64) {
        const CHANGEOVER_INTERVALS: f64 = 1.5;
        let within = CHANGEOVER_INTERVALS * self.intake.fix_interval_s();
        let silent = self
            .intake
            .primary_silent_s(fix.time_of_day_s)
            .is_some_and(|s| s > within);
        let Some(v) = self.stages.voting.as_ref() else {
            return;
        };
        if !(self.cfg.voting.changeover
            && silent
            && v.substitute(fix.time_of_day_s, within) == Some(index))
        {
            return;
        }
        let arm = v.arm(index);
        let (intake, mut answer) = self.split();
        intake.on_substitute_fix(fix, index, arm, now_s, &mut answer);
        self.flush_alerts(now_s);
    }

    /// The voting between position references, when configured (`[voting]`).
    pub fn voting(&self) -> Option<&crate::voting::Voting> {
        self.stages.voting.as_ref()
    }

    /// Appends the voting's events since the last call to `buf` (none without voting).
    pub fn drain_voting_events_into(&mut self, buf: &mut Vec<crate::voting::VotingEvent>) {
        if let Some(v) = self.stages.voting.as_mut() {
            v.drain_events_into(buf);
        }
    }

    /// Feeds bytes from one input, received at monotonic time `now_s`.
    pub fn on_bytes(&mut self, input: Input, bytes: &[u8], now_s: f64) {
        self.on_input(input, Carries::Bytes, bytes, now_s);
    }

    /// Feeds bytes of what the link carries: NMEA, or gpsd's JSON reports. Stage 1, the
    /// intake, hands each fix it believes on to the stages after it, in the order received.
    pub fn on_input(&mut self, input: Input, carries: Carries, bytes: &[u8], now_s: f64) {
        let (intake, mut answer) = self.split();
        intake.on_input(input, carries, bytes, now_s, &mut answer);
        self.flush_alerts(now_s);
    }

    /// Feeds gpsd's JSON reports (a `gpsd://` link): TPV as fixes, ATT as headings, judged
    /// by the same rules as the sentences (its status as a GGA quality, the heading's age).
    pub fn on_gpsd_bytes(&mut self, input: Input, bytes: &[u8], now_s: f64) {
        self.on_input(input, Carries::GpsdJson, bytes, now_s);
    }

    /// A replay's clock stepped (see [`Intake::on_replay_clock_step`]); the shell calls this
    /// before the watchdog and the bytes at the new time.
    pub fn on_replay_clock_step(&mut self, from_s: f64, to_s: f64) {
        self.intake.on_replay_clock_step(from_s, to_s);
    }

    /// Monotonic watchdog: call periodically (the shell does, at 10 Hz). Enters the safe state
    /// after `fix_timeout_s` without a valid fix or heading (counted from the first call before
    /// any fix), and sends one idle frame each call while in it.
    pub fn on_tick(&mut self, now_s: f64) {
        let timeout = self.intake.fix_timeout_s();
        let reason = self.intake.silence(now_s);
        let fix_time_ms = self.intake.last_fix().map_or(0, |f| f.1);
        // Before three intervals, a receiver slower than the configuration expects looks
        // silent between its first fixes: say so, or the user hunts a dead link.
        let unmeasured = reason == Some(SafeReason::NoFix)
            && self.intake.last_fix().is_some()
            && self.intake.fix_rate_hz_measured().is_none();
        // Fixes without a heading: what is missing and how to give it, once a run (also when
        // the safe state began for want of fixes, and fixes without a heading came after).
        let advice = match (reason, self.stages.safe) {
            (Some(SafeReason::NoHeading), s) if s != reason => {
                self.intake.take_heading_advice(&self.counters)
            }
            _ => None,
        };
        let configured_hz = self.cfg.estimator.fix_rate_hz;
        let (_, mut answer) = self.split();
        match (reason, answer.stages.safe) {
            (Some(r), None) => {
                let why = if unmeasured {
                    format!(
                        " (the fix rate is not measured yet: a receiver slower than \
                         [estimator] fix_rate_hz = {configured_hz} looks silent between its \
                         first fixes)"
                    )
                } else {
                    String::new()
                };
                tracing::error!(
                    "safe state: {r:?} for more than {timeout} s; jets to idle, azimuths held{why}"
                );
                if let Some(a) = advice {
                    tracing::warn!("{a}");
                }
                answer.stages.safe = Some(r);
                answer.counters.safe_state_entries += 1;
                answer.emit_safe(fix_time_ms, now_s);
            }
            (Some(r), Some(was)) => {
                if r != was {
                    tracing::error!("safe state goes on: {r:?} now, {was:?} before");
                    if let Some(a) = advice {
                        tracing::warn!("{a}");
                    }
                    answer.stages.safe = Some(r);
                }
                answer.emit_safe(fix_time_ms, now_s);
            }
            _ => {}
        }
        self.stages.jets.expire(now_s, &mut self.counters);
        self.escalate_unanswered_jets(now_s, timeout, fix_time_ms);
        self.observe_tick(now_s);
    }

    /// The alarms a tick judges: the safe state's reasons (loss of position only once a fix
    /// has been had: a controller waiting for its first has lost nothing), the position
    /// refusals, the jets.
    fn observe_tick(&mut self, now_s: f64) {
        let c = &self.counters;
        let feedback = self.stages.jets.feedback_alarmed();
        let lost = self.stages.allocation.lost_jet();
        let tick = TickObservation {
            no_fix: self.stages.safe == Some(SafeReason::NoFix) && self.last_record.is_some(),
            no_heading: self.stages.safe == Some(SafeReason::NoHeading)
                || (self.last_record.is_some() && self.intake.heading_stale(now_s)),
            jets_unanswered: self.stages.jets_lost,
            position_refusals: c.refused_quality
                + c.outside_site
                + c.implausible_position
                + c.future_fix,
            thruster_fault: std::array::from_fn(|j| feedback[j] || lost == Some(j)),
        };
        self.stages.alarms.on_tick(&tick, now_s);
        self.flush_alerts(now_s);
    }

    /// Modules that stop answering (see [`SafeReason::JetsUnanswered`]): after `timeout_s`
    /// the safe state, once, with an error; its idle every tick while the intake's own safe
    /// state does not already write it; out of it once a module answers again.
    fn escalate_unanswered_jets(&mut self, now_s: f64, timeout_s: f64, fix_time_ms: u32) {
        let silent_s = self.stages.jets.unanswered_for_s(now_s);
        let lost = silent_s.is_some_and(|s| s > timeout_s);
        let intake_safe = self.stages.safe.is_some();
        let unanswered = self.stages.jets.unanswered_in_a_row();
        let (_, mut answer) = self.split();
        match (lost, answer.stages.jets_lost) {
            (true, false) => {
                tracing::error!(
                    "safe state: JetsUnanswered: the jets' modules answered none of the last \
                     {unanswered} commands in {:.1} s (more than {timeout_s} s): a dead module, \
                     a cut line, or a wrong address or checksum setting; jets to idle, \
                     azimuths held",
                    silent_s.unwrap_or(0.0)
                );
                answer.stages.jets_lost = true;
                answer.counters.safe_state_entries += 1;
                answer.counters.jets_unanswered_escalations += 1;
                if !intake_safe {
                    answer.emit_safe(fix_time_ms, now_s);
                }
            }
            (true, true) if !intake_safe => answer.emit_safe(fix_time_ms, now_s),
            (false, true) => {
                tracing::info!("the jets' modules answer again: control resumes at the next fix");
                answer.stages.jets_lost = false;
            }
            _ => {}
        }
    }

    /// Replies from the ADAM-4024 modules on the jets link, received at `now_s`. Refusals
    /// are logged (the first of a kind at once, then counted; see [`crate::refusals`]).
    pub fn on_jets_replies(&mut self, bytes: &[u8], now_s: f64) {
        let fix_s = self.last_record.map(|r| r.fix_time_s);
        let refused = self.stages.jets.on_replies(bytes, now_s, fix_s);
        for (cmd, reply) in refused {
            self.intake
                .refuse(&mut self.counters, Refusal::JetsRefused, now_s, |_| {
                    format!("the jets' module answered {reply:?} to {cmd:?}")
                });
        }
        self.stages.jets.sync_counters(&mut self.counters);
    }
}

impl Answer<'_> {
    /// Stages 2–4 for one believed fix: the estimate, the law and the allocation (one
    /// [`ControlStep`]), then the command out.
    fn answer(&mut self, fix: &Measurement, now_s: f64) -> (Vector3<f64>, Vector3<f64>) {
        let st = &mut *self.stages;
        match fix.start {
            // A new time base or a position believed again: the estimates start from here
            // (the heading's too: its filter's clock is the fixes').
            Start::Resync => st.estimator.restart(),
            Start::AfterGap => st.estimator.reset(),
            Start::Continuing => {}
        }
        if st.jets_lost {
            // No command is known to reach the jets: the estimate follows the fixes (fed the
            // idle the ticks write), the law waits (its integral would wind up against jets
            // that do not move). A fix ends the intake's own reason for the safe state, not
            // this one (whose idles the ticks then write).
            st.safe = None;
            return st.estimator.update(fix.t_s, &fix.measured);
        }
        if st.safe.take().is_some() {
            tracing::info!("fixes are back: control resumes");
        }
        let t = fix.t_s;
        st.allocation.lose_jet_at(t);
        if st.deselect_on_alarm
            && let Some(j) = st.jets.azimuth_fault_alarmed().iter().position(|&a| a)
        {
            st.allocation.deselect(j);
        }
        let mut measured = fix.measured;
        if let Some(v) = st.voting.as_mut() {
            // The estimator's prediction of G at this fix, along a continuing track.
            let predicted = match (fix.start, *self.record) {
                (Start::Continuing, Some(r)) => {
                    Some(r.filtered.xy() + r.rate.xy() * (t - r.fix_time_s))
                }
                _ => None,
            };
            let voted = v.vote(
                fix.source,
                t,
                fix.time_of_day_s,
                fix.measured.xy(),
                (fix.lat_deg, fix.lon_deg),
                fix.measured.z,
                predicted,
                now_s,
            );
            measured.x = voted.x;
            measured.y = voted.y;
        }
        // The wind sensor's samples since the last fix are dated by this one.
        let wind_load = match st.wind.as_mut() {
            Some(w) => {
                let q = w.at_fix(t, measured.z);
                let s = w.stats();
                self.counters.wind_feedforward_mean_n = Some(s.mean_force_n());
                self.counters.wind_feedforward_max_n = Some(s.force_max_n);
                self.counters.wind_feedforward_stale_fixes = Some(s.stale_fixes);
                q
            }
            None => Vector3::zeros(),
        };
        let input = StepInput {
            t_s: t,
            measured,
            dt_s: fix.law_dt_s(),
            saturated: st.allocation.last_saturated,
            wind_load,
        };
        let commanded_before = self.counters.frames > 0;
        let stage = &mut st.allocation;
        let out = st
            .step
            .run(st.estimator.as_mut(), &mut st.law, &input, |demand| {
                stage.allocate(demand, t, commanded_before)
            });
        let allocation: Allocation = out.allocation;
        st.allocation.commanded(&allocation);
        if allocation.saturated() {
            self.counters.saturated += 1;
        }
        let frame = JetCommandFrame {
            version: FRAME_VERSION,
            seq: st.seq,
            fix_time_ms: fix.time_ms,
            flags: if allocation.saturated() {
                FLAG_SATURATED
            } else {
                0
            },
            thrust_n: allocation.thrust_n,
            azimuth_rad: allocation.azimuth_rad,
        };
        let record = FixRecord {
            fix_time_s: t,
            lat_deg: fix.lat_deg,
            lon_deg: fix.lon_deg,
            altitude_m: fix.altitude_m,
            measured,
            filtered: out.pose,
            rate: out.pose_rate,
            allocation,
        };
        // The fix before the command that answers it, as the log is to read.
        self.events.push(self.counters, || Event::Fix {
            time_of_day_s: fix.time_of_day_s,
            record,
            now_s,
        });
        self.emit(&frame, Some(fix.time_of_day_s), now_s);
        *self.record = Some(record);
        (out.pose, out.pose_rate)
    }

    /// Stage 4: one command on the jets line, in its format (see [`crate::jets_writer`]).
    /// `time_of_day_s`: that of the fix it answers, for the log (None for the safe state's).
    fn emit(&mut self, frame: &JetCommandFrame, time_of_day_s: Option<f64>, now_s: f64) {
        *self.command = Some(*frame);
        self.stages.seq = self.stages.seq.wrapping_add(1);
        self.counters.frames += 1;
        let before = self.stages.jets.pending().len();
        self.stages.jets.write(frame, now_s, self.counters);
        let jets = &self.stages.jets;
        self.events.push(self.counters, || Event::Command {
            frame: *frame,
            wire: jets.pending().get(before..).unwrap_or_default().to_vec(),
            time_of_day_s,
            now_s,
        });
    }

    /// The safe state's command: idle thrust on the azimuths held, echoing the last fix's
    /// time.
    fn emit_safe(&mut self, fix_time_ms: u32, now_s: f64) {
        let st = &mut *self.stages;
        let frame = JetCommandFrame {
            version: FRAME_VERSION,
            seq: st.seq,
            fix_time_ms,
            flags: FLAG_SAFE_STATE,
            thrust_n: [st.allocation.allocator().idle_thrust_n; 3],
            azimuth_rad: st.allocation.last_azimuth,
        };
        self.emit(&frame, None, now_s);
        // The Kalman filter's input is what the jets are told: idle on held azimuths now, so
        // its prediction across the outage is not driven by the last active command.
        if let Some(r) = *self.record {
            let st = &mut *self.stages;
            let achieved = st
                .allocation
                .allocator()
                .force_of(&frame.thrust_n, &frame.azimuth_rad);
            st.step
                .feed_back(st.estimator.as_mut(), &r.filtered, &r.rate, &achieved);
        }
    }
}

impl MeasurementSink for Answer<'_> {
    fn counters(&mut self) -> &mut Counters {
        self.counters
    }

    fn received(&mut self, input: Input, line: &[u8], time: Option<ReceiverTime>, now_s: f64) {
        self.events.push(self.counters, || Event::Received {
            input,
            text: String::from_utf8_lossy(line).into_owned(),
            time,
            now_s,
        });
    }

    fn on_site_captured(&mut self, target: Vector3<f64>) {
        self.stages.step.target = target;
    }

    /// Stages 2–4 for one believed fix (see [`Answer::answer`]), then what the alarms make
    /// of the estimate.
    fn on_measurement(&mut self, fix: &Measurement, now_s: f64) -> (Vector3<f64>, Vector3<f64>) {
        self.stages.note_epoch(fix.t_s);
        let (pose, rate) = self.answer(fix, now_s);
        // The alarms the voting is the judge of (the references named in their text).
        let st = &mut *self.stages;
        if let Some(v) = st.voting.as_ref() {
            use crate::alarms::AlarmId;
            let out = v.first_rejected();
            // Silent for as long as the controller gives its own receiver before it holds.
            let silent = v.first_silent(fix.t_s, st.reference_silent_s);
            let conditions = [
                (
                    AlarmId::ReferencesDisagree,
                    v.disagreement(),
                    "two references, cannot isolate",
                ),
                (AlarmId::ReferenceVotedOut, out.is_some(), out.unwrap_or("")),
                (
                    AlarmId::GyroFrozen,
                    v.gyro_frozen(now_s, st.gyro_frozen_s),
                    "",
                ),
                (
                    AlarmId::HeadingReferencesDisagree,
                    v.heading_disagreement(),
                    "",
                ),
                (
                    AlarmId::ReferenceLost,
                    silent.is_some(),
                    silent.unwrap_or(""),
                ),
            ];
            for (id, active, detail) in conditions {
                st.alarms.set_condition(id, active, now_s, detail);
            }
        }
        let target = self.stages.step.target;
        let heading_off = platform::wrap_pi(pose.z - target.z);
        self.stages.alarms.on_fix(
            &FixObservation {
                t_s: fix.t_s,
                time_of_day_s: fix.time_of_day_s,
                position_error_m: (pose.x - target.x).hypot(pose.y - target.y),
                heading_error_deg: heading_off.abs().to_degrees(),
                measured_heading_rad: fix.measured.z,
            },
            now_s,
        );
        (pose, rate)
    }

    fn on_heading_reanchored(&mut self) {
        self.stages.estimator.restart_heading();
    }

    fn on_compass_heading(&mut self, heading_deg: f64, _now_s: f64) {
        if let (Some(c), Some(epoch)) =
            (self.stages.heading_changeover.as_mut(), self.stages.epoch_s)
        {
            c.on_compass(heading_deg, epoch);
        }
    }

    fn on_fix_interval(&mut self, change: crate::fix_rate::IntervalChange) -> bool {
        self.stages.allocation.set_fix_interval(change.to_s);
        self.stages.estimator.follow_fix_interval(change.to_s)
    }
}
