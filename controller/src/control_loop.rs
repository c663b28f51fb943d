//! The controller as a sans-IO state machine: bytes from the position and heading links in,
//! encoded jet-command frames (or ADAM-4024 channel writes, their replies back in) out.
//! Control time comes only from the fixes' UTC time; the shell's monotonic clock (`now_s`) is
//! used for two things: the fix watchdog that starts the safe state when fixes stop arriving
//! at all, and the modules' reply timeout.

use nalgebra::{Vector2, Vector3};

use platform::wrap_pi;
use protocol::address::Carries;
use protocol::frame::{FLAG_SAFE_STATE, FLAG_SATURATED, FRAME_VERSION};
use protocol::gpsd::{GpsdDecoder, GpsdReport};
use protocol::nmea::{DayClock, LineFramer, NmeaError, Sentence, parse_sentence_with_limit};
use protocol::{JetCommandFrame, LocalFrame};

use crate::allocation::{Allocation, Allocator};
use crate::allocation_stage::AllocationStage;
use crate::config::{ConfigError, ControllerConfig, PositionSentence};
use crate::control_step::{ControlStep, StepInput};
use crate::jets_writer::JetsWriter;
use crate::law::LawState;
use crate::pose_estimator::{self, PoseEstimator};
use crate::refusals::{Refusal, RefusalLog};

/// Which input a chunk of bytes came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Input {
    Position,
    Heading,
}

/// Why sentences and fixes were refused; every refusal is counted, none is fatal.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct Counters {
    pub sentences: u64,
    pub bad_checksum: u64,
    pub too_long: u64,
    /// Taken, but longer than NMEA 0183's 82 characters (high-precision receivers).
    pub longer_than_82: u64,
    /// GGAs whose fix quality is not in `accepted_gga_qualities` (6, 7, 8 by default).
    pub refused_quality: u64,
    /// Fixes that came with no heading, or one older than `fix_timeout_s` (by the monotonic
    /// clock, or by the receivers' own time: see [`ControlLoop::on_fix`]).
    pub no_heading: u64,
    pub malformed: u64,
    pub other_sentences: u64,
    pub no_fix: u64,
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
    pub gaps: u64,
    pub fixes: u64,
    pub headings: u64,
    pub frames: u64,
    pub safe_state_entries: u64,
    pub saturated: u64,
    pub bytes_skipped: u64,
    /// With `jets_format = "adam4024"`: commands written to the modules, and how they were
    /// answered (`>`/`!`, `?AA`, nothing within `reply_timeout_s`, a reply matching nothing).
    pub jets_commands: u64,
    pub jets_acknowledged: u64,
    pub jets_refused: u64,
    pub jets_timeouts: u64,
    pub jets_unexpected_replies: u64,
    /// The controller process's peak resident memory, MB (filled by its shell at the end).
    pub peak_rss_mb: Option<f64>,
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
    pub fix_time_s: f64,
    /// The fix as received (the antenna's, before the lever arm), degrees.
    pub lat_deg: f64,
    pub lon_deg: f64,
    pub measured: Vector3<f64>,
    pub filtered: Vector3<f64>,
    pub rate: Vector3<f64>,
    pub allocation: Allocation,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct HeadingSample {
    psi_unwrapped: f64,
    mono_s: f64,
    receiver_time_of_day: Option<f64>,
}

/// A sentence's time and position, when it has all three.
fn timed_fix(
    time: Option<protocol::nmea::TimeOfDay>,
    lat: Option<f64>,
    lon: Option<f64>,
) -> Option<(f64, u32, f64, f64)> {
    let (t, lat, lon) = (time?, lat?, lon?);
    Some((t.0, t.millis(), lat, lon))
}

/// A sentence for a log line: printable, and short.
fn quoted(line: &[u8]) -> String {
    let text: String = String::from_utf8_lossy(&line[..line.len().min(100)])
        .chars()
        .map(|c| if c.is_control() { '.' } else { c })
        .collect();
    format!("{text:?}")
}

/// The plausibility checks that count their refusals in a row (see [`Plausibility`]).
///
/// [`Plausibility`]: crate::config::Plausibility
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Check {
    FixTime,
    Position,
    Heading,
}

/// Safe-state reasons.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SafeReason {
    NoFix,
    NoHeading,
}

pub struct ControlLoop {
    cfg: ControllerConfig,
    local: LocalFrame,
    lever_arm: Vector2<f64>,
    framers: [LineFramer; 2],
    gpsd: [GpsdDecoder; 2],
    /// The estimator → law → allocation composition, shared with the loop analysis.
    step: ControlStep,
    estimator: Box<dyn PoseEstimator>,
    law: LawState,
    allocation: AllocationStage,
    jets: JetsWriter,
    /// Last measured ψ, unwrapped, and when it arrived: monotonic time, and the receivers'
    /// UTC time of day (that of the next timed sentence).
    heading: Option<HeadingSample>,
    refusals: RefusalLog,
    /// Refusals in a row, per plausibility [`Check`].
    runs: [u32; 3],
    /// Time of the last accepted fix: unwrapped UTC seconds, and UTC ms of day.
    last_fix: Option<(f64, u32)>,
    last_fix_mono_s: Option<f64>,
    /// The first monotonic time seen: the watchdog's reference before any fix.
    started_s: Option<f64>,
    day_clock: DayClock,
    safe: Option<SafeReason>,
    seq: u32,
    /// The last RMC's date and time of day: the calendar the fixes' times of day belong to.
    rmc_date: Option<(protocol::nmea::Date, f64)>,
    /// The last command written (a frame, or the same values as ADAM-4024 writes).
    pub last_command: Option<JetCommandFrame>,
    pub counters: Counters,
    pub last_record: Option<FixRecord>,
}

impl ControlLoop {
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
        Ok(Self {
            step: ControlStep::new(&cfg, geometry, target),
            local: LocalFrame::new(cfg.site.lat_deg, cfg.site.lon_deg, cfg.site.height_m),
            lever_arm: Vector2::new(cfg.antenna.x_m, cfg.antenna.y_m),
            framers: [LineFramer::new(), LineFramer::new()],
            gpsd: [GpsdDecoder::new(), GpsdDecoder::new()],
            estimator,
            law: LawState::default(),
            allocation,
            jets,
            heading: None,
            refusals: RefusalLog::default(),
            runs: [0; 3],
            last_fix: None,
            last_fix_mono_s: None,
            started_s: None,
            day_clock: DayClock::default(),
            safe: None,
            seq: 0,
            rmc_date: None,
            last_command: None,
            counters: Counters::default(),
            last_record: None,
            cfg,
        })
    }

    pub fn config(&self) -> &ControllerConfig {
        &self.cfg
    }

    pub fn allocator(&self) -> &Allocator {
        self.allocation.allocator()
    }

    /// Tags every frame from now on with `key` (frame version 2), or not (`None`).
    pub fn set_frame_key(&mut self, key: Option<protocol::frame::FrameKey>) {
        self.jets.set_frame_key(key);
    }

    pub fn safe_state(&self) -> Option<SafeReason> {
        self.safe
    }

    /// Encoded frames produced so far and not yet taken (each ends with 0x00).
    pub fn take_output(&mut self) -> Vec<u8> {
        self.jets.take()
    }

    /// Appends the pending output to `buf` and clears it (no allocation on the hot path).
    pub fn drain_output_into(&mut self, buf: &mut Vec<u8>) {
        self.jets.drain_into(buf);
    }

    /// Feeds bytes from one input, received at monotonic time `now_s`.
    pub fn on_bytes(&mut self, input: Input, bytes: &[u8], now_s: f64) {
        self.started_s.get_or_insert(now_s);
        let idx = input as usize;
        let mut framer = std::mem::take(&mut self.framers[idx]);
        let before = framer.stats.bytes_skipped;
        framer.push(bytes, |line| self.on_line(input, line, now_s));
        self.counters.bytes_skipped += framer.stats.bytes_skipped - before;
        self.framers[idx] = framer;
    }

    /// Feeds bytes of what the link carries: NMEA, or gpsd's JSON reports.
    pub fn on_input(&mut self, input: Input, carries: Carries, bytes: &[u8], now_s: f64) {
        match carries {
            Carries::Bytes => self.on_bytes(input, bytes, now_s),
            Carries::GpsdJson => self.on_gpsd_bytes(input, bytes, now_s),
        }
    }

    /// Feeds gpsd's JSON reports (a `gpsd://` link): TPV as fixes, ATT as headings, judged
    /// by the same rules as the sentences (its status as a GGA quality, the heading's age).
    pub fn on_gpsd_bytes(&mut self, input: Input, bytes: &[u8], now_s: f64) {
        self.started_s.get_or_insert(now_s);
        let idx = input as usize;
        let mut decoder = std::mem::take(&mut self.gpsd[idx]);
        decoder.push(bytes, |r| self.on_gpsd_report(input, r, now_s));
        self.gpsd[idx] = decoder;
    }

    fn on_gpsd_report(
        &mut self,
        input: Input,
        report: Result<GpsdReport, protocol::gpsd::GpsdError>,
        now_s: f64,
    ) {
        self.counters.sentences += 1;
        match report {
            Err(e) => self.refuse(Refusal::Malformed, now_s, |_| format!("gpsd: {e}")),
            Ok(GpsdReport::Heading(h)) => self.on_heading(h, now_s),
            Ok(GpsdReport::Fix(f)) if input == Input::Position => {
                self.note_receiver_time(Some(protocol::nmea::TimeOfDay(f.time_of_day_s)));
                let fix = (f.time_of_day_s, f.time_ms, f.lat_deg, f.lon_deg);
                self.on_position(true, f.quality, Some(fix), now_s, || "gpsd's TPV".into());
            }
            Ok(GpsdReport::NoFix) if input == Input::Position => {
                self.on_position(false, 0, None, now_s, || "gpsd's TPV (mode < 2)".into())
            }
            Ok(_) => self.counters.other_sentences += 1,
        }
    }

    fn on_line(&mut self, input: Input, line: &[u8], now_s: f64) {
        self.counters.sentences += 1;
        let parsed = parse_sentence_with_limit(line, self.cfg.sentence_limit());
        if parsed.is_ok() && line.len() + 2 > protocol::nmea::MAX_SENTENCE_CHARS {
            self.counters.longer_than_82 += 1;
        }
        match &parsed {
            Ok(Sentence::Gga { gga, .. }) => self.note_receiver_time(gga.time),
            Ok(Sentence::Rmc { rmc, .. }) => {
                self.note_receiver_time(rmc.time);
                if let (Some(d), Some(t)) = (rmc.date, rmc.time) {
                    self.rmc_date = Some((d, t.0));
                }
            }
            _ => {}
        }
        match parsed {
            Err(e @ (NmeaError::ChecksumMismatch { .. } | NmeaError::MissingChecksum)) => self
                .refuse(Refusal::BadChecksum, now_s, |_| {
                    format!("{e}: {}", quoted(line))
                }),
            Err(e @ NmeaError::TooLong { .. }) => self.refuse(Refusal::TooLong, now_s, |cfg| {
                format!(
                    "{e} of {} (max_sentence_chars, strict_nmea): {}",
                    cfg.sentence_limit(),
                    quoted(line)
                )
            }),
            Err(e) => self.refuse(Refusal::Malformed, now_s, |_| {
                format!("{e}: {}", quoted(line))
            }),
            Ok(Sentence::Hdt { heading, .. } | Sentence::Ths { heading, .. }) => {
                match heading.heading_deg {
                    Some(h) if heading.is_valid() => self.on_heading(h, now_s),
                    _ => self.refuse(Refusal::NoFix, now_s, |_| {
                        format!(
                            "a heading sentence without a valid heading: {}",
                            quoted(line)
                        )
                    }),
                }
            }
            Ok(Sentence::Gga { gga, .. })
                if input == Input::Position
                    && self.cfg.position_sentence == PositionSentence::Gga =>
            {
                let fix = timed_fix(gga.time, gga.lat_deg, gga.lon_deg);
                self.on_position(gga.has_fix(), gga.quality, fix, now_s, || {
                    format!("GGA {}", quoted(line))
                })
            }
            Ok(Sentence::Rmc { rmc, .. })
                if input == Input::Position
                    && self.cfg.position_sentence == PositionSentence::Rmc =>
            {
                // The RMC's mode judged by the same list as GGA's quality (E → 6, S → 8…).
                let fix = timed_fix(rmc.time, rmc.lat_deg, rmc.lon_deg);
                self.on_position(rmc.valid, rmc.quality(), fix, now_s, || {
                    format!(
                        "RMC with mode {}: {}",
                        rmc.mode.map_or('-', char::from),
                        quoted(line)
                    )
                })
            }
            Ok(_) => self.counters.other_sentences += 1,
        }
    }

    /// A position report from any source (GGA, RMC, gpsd's TPV), judged one way: no fix, a
    /// fix of a quality not steered by, or a fix (time of day, its ms, lat, lon) for
    /// [`Self::on_fix`]. `what` names the report in the first warning of each kind.
    fn on_position(
        &mut self,
        has_fix: bool,
        quality: u8,
        fix: Option<(f64, u32, f64, f64)>,
        now_s: f64,
        what: impl FnOnce() -> String,
    ) {
        match fix {
            _ if !has_fix => self.refuse(Refusal::NoFix, now_s, |_| {
                format!("the receiver reports no fix: {}", what())
            }),
            _ if !self.cfg.accepted_gga_qualities.contains(&quality) => {
                self.refuse(Refusal::RefusedQuality, now_s, |cfg| {
                    format!(
                        "{} as quality {quality} is not in accepted_gga_qualities {:?}",
                        what(),
                        cfg.accepted_gga_qualities
                    )
                })
            }
            Some((tod, ms, lat, lon)) => self.on_fix(tod, ms, lat, lon, now_s),
            None => self.refuse(Refusal::NoFix, now_s, |_| {
                format!("the receiver reports no fix: {}", what())
            }),
        }
    }

    /// Counts a refusal and logs it, rate-limited ([`crate::refusals`]).
    fn refuse(
        &mut self,
        kind: Refusal,
        now_s: f64,
        detail: impl FnOnce(&ControllerConfig) -> String,
    ) {
        let c = &mut self.counters;
        *match kind {
            Refusal::BadChecksum => &mut c.bad_checksum,
            Refusal::TooLong => &mut c.too_long,
            Refusal::Malformed => &mut c.malformed,
            Refusal::RefusedQuality => &mut c.refused_quality,
            Refusal::NoHeading => &mut c.no_heading,
            Refusal::NoFix => &mut c.no_fix,
            Refusal::DuplicateOrOldFix => &mut c.duplicate_or_old_fix,
            Refusal::FutureFix => &mut c.future_fix,
            Refusal::OutsideSite => &mut c.outside_site,
            Refusal::ImplausiblePosition => &mut c.implausible_position,
            Refusal::ImplausibleHeading => &mut c.implausible_heading,
            Refusal::JetsRefused => &mut c.jets_refused,
        } += 1;
        let cfg = &self.cfg;
        if let Some(line) = self.refusals.note(kind, now_s, || detail(cfg)) {
            tracing::warn!("{line}");
        }
    }

    /// HDT carries no time: a heading takes the time of the first timed sentence (GGA or RMC,
    /// taken or not) after it, the epoch it belongs to whichever order the receiver writes.
    fn note_receiver_time(&mut self, time: Option<protocol::nmea::TimeOfDay>) {
        if let (Some(t), Some(h)) = (time, self.heading.as_mut())
            && h.receiver_time_of_day.is_none()
        {
            h.receiver_time_of_day = Some(t.0);
        }
    }

    /// One more refusal in a row by `check`. Returns whether the run has reached
    /// `resync_after`: then the caller believes the receiver instead (counted, logged) and the
    /// run starts again.
    fn refused_in_a_row(&mut self, check: Check) -> bool {
        let run = &mut self.runs[check as usize];
        *run += 1;
        if *run < self.cfg.plausibility.resync_after {
            return false;
        }
        tracing::warn!(
            "{run} {check:?} refusals in a row: believing the receiver again, estimator restarted"
        );
        *run = 0;
        self.counters.resyncs += 1;
        true
    }

    /// `check` passed: its run of refusals is over.
    fn passed(&mut self, check: Check) {
        self.runs[check as usize] = 0;
    }

    fn on_heading(&mut self, heading_deg: f64, now_s: f64) {
        // NMEA true heading is clockwise from north; ψ is counter-clockwise from east.
        let psi = wrap_pi(std::f64::consts::FRAC_PI_2 - heading_deg.to_radians());
        if let Some(prev) = self.heading {
            let pl = &self.cfg.plausibility;
            // At least one fix interval: in lockstep or a replay the wall clock barely moves.
            let dt = (now_s - prev.mono_s).max(1.0 / self.cfg.estimator.fix_rate_hz);
            let allowed = (pl.max_yaw_rate_dps * dt + pl.heading_noise_margin_deg).to_radians();
            let jump = wrap_pi(psi - prev.psi_unwrapped).abs();
            if jump > allowed {
                if !self.refused_in_a_row(Check::Heading) {
                    self.refuse(Refusal::ImplausibleHeading, now_s, |cfg| {
                        format!(
                            "a heading {:.1}° from the last within {dt:.2} s (max_yaw_rate_dps = {})",
                            jump.to_degrees(),
                            cfg.plausibility.max_yaw_rate_dps
                        )
                    });
                    return;
                }
                // Re-anchored: the unwrap goes on from here, the ψ estimate starts again.
                self.estimator.restart_heading();
            } else {
                self.passed(Check::Heading);
            }
        }
        let unwrapped = match self.heading {
            Some(prev) => prev.psi_unwrapped + wrap_pi(psi - prev.psi_unwrapped),
            None => psi,
        };
        self.heading = Some(HeadingSample {
            psi_unwrapped: unwrapped,
            mono_s: now_s,
            receiver_time_of_day: None,
        });
        self.counters.headings += 1;
    }

    /// How old the heading is at a fix of time of day `fix_time_of_day_s`, s: by the monotonic
    /// clock, and by the receivers' clock (the fix's time against the heading's epoch),
    /// whichever is older. The second is what catches a replayed log, fed
    /// faster than real time, reusing one old HDT for many later fixes.
    fn heading_age_s(&self, h: &HeadingSample, fix_time_of_day_s: f64, now_s: f64) -> f64 {
        let by_receiver = h.receiver_time_of_day.map_or(0.0, |at| {
            let d = (fix_time_of_day_s - at).rem_euclid(86_400.0);
            // A heading stamped "after" the fix (d near a day) is fresh, not a day old.
            if d > 43_200.0 { 0.0 } else { d }
        });
        (now_s - h.mono_s).max(by_receiver)
    }

    /// Monotonic watchdog: call periodically (the shell does, at 10 Hz). Enters the safe state
    /// after `fix_timeout_s` without a valid fix or heading (counted from the first call before
    /// any fix), and sends one idle frame each call while in it.
    pub fn on_tick(&mut self, now_s: f64) {
        let timeout = self.cfg.fix_timeout_s;
        let started = *self.started_s.get_or_insert(now_s);
        let stale = |t: Option<f64>| now_s - t.unwrap_or(started) > timeout;
        for line in self.refusals.flush(now_s) {
            tracing::warn!("{line}");
        }
        let reason = if stale(self.last_fix_mono_s) {
            Some(SafeReason::NoFix)
        } else if stale(self.heading.map(|h| h.mono_s)) {
            Some(SafeReason::NoHeading)
        } else {
            None
        };
        match (reason, self.safe) {
            (Some(r), None) => {
                tracing::error!(
                    "safe state: {r:?} for more than {timeout} s; jets to idle, azimuths held"
                );
                self.safe = Some(r);
                self.counters.safe_state_entries += 1;
                self.emit_safe(now_s);
            }
            (Some(_), Some(_)) => self.emit_safe(now_s),
            _ => {}
        }
        self.jets.expire(now_s, &mut self.counters);
    }

    /// Writes one command on the jets line, in its format (see [`crate::jets_writer`]).
    fn emit(&mut self, frame: &JetCommandFrame, now_s: f64) {
        self.last_command = Some(*frame);
        self.seq = self.seq.wrapping_add(1);
        self.counters.frames += 1;
        self.jets.write(frame, now_s, &mut self.counters);
    }

    /// UTC nanoseconds of a time of day (s) of the receivers, on the calendar of the last RMC
    /// (the day within 12 h of it); 1970-01-01 before any RMC with a date. For logs.
    pub fn utc_ns(&self, time_of_day_s: f64) -> u64 {
        protocol::nmea::Date::unix_ns_near(self.rmc_date, time_of_day_s)
    }

    /// UTC nanoseconds of the last fix taken (0 before any).
    pub fn last_fix_utc_ns(&self) -> u64 {
        self.last_fix
            .map_or(0, |(_, ms)| self.utc_ns(f64::from(ms) / 1000.0))
    }

    /// Replies from the ADAM-4024 modules on the jets link, received at `now_s`. Refusals
    /// are logged (the first of a kind at once, then counted; see [`RefusalLog`]).
    pub fn on_jets_replies(&mut self, bytes: &[u8], now_s: f64) {
        let refused = self.jets.on_replies(bytes, now_s);
        for (cmd, reply) in refused {
            self.refuse(Refusal::JetsRefused, now_s, |_| {
                format!("the jets' module answered {reply:?} to {cmd:?}")
            });
        }
        self.jets.sync_counters(&mut self.counters);
    }

    fn emit_safe(&mut self, now_s: f64) {
        let frame = JetCommandFrame {
            version: FRAME_VERSION,
            seq: self.seq,
            fix_time_ms: self.last_fix.map_or(0, |f| f.1),
            flags: FLAG_SAFE_STATE,
            thrust_n: [self.allocator().idle_thrust_n; 3],
            azimuth_rad: self.allocation.last_azimuth,
        };
        self.emit(&frame, now_s);
        // The Kalman filter's input is what the jets are told: idle on held azimuths now, so
        // its prediction across the outage is not driven by the last active command.
        if let Some(r) = self.last_record {
            let achieved = self
                .allocator()
                .force_of(&frame.thrust_n, &frame.azimuth_rad);
            self.step
                .feed_back(self.estimator.as_mut(), &r.filtered, &r.rate, &achieved);
        }
    }

    fn on_fix(&mut self, time_of_day_s: f64, time_ms: u32, lat: f64, lon: f64, now_s: f64) {
        let [east, north, _] = self.local.to_local(lat, lon, self.cfg.site.height_m);
        let off_site = east.hypot(north);
        // NaN (an absurd latitude) is off the site too.
        if off_site.is_nan() || off_site > self.cfg.plausibility.site_radius_m {
            self.refuse(Refusal::OutsideSite, now_s, |cfg| {
                format!(
                    "a fix at {lat:.5}, {lon:.5}: {:.0} m from the site (site_radius_m = {})",
                    off_site, cfg.plausibility.site_radius_m
                )
            });
            return;
        }
        // Judged before it is believed: the day clock takes the time in only once it is.
        let t = self.day_clock.peek(time_of_day_s);
        let mut resync = false;
        if let Some((prev, _)) = self.last_fix {
            // The shell's clock is monotonic; a caller's that is not cannot make a fix early.
            let wall = (now_s - self.last_fix_mono_s.unwrap_or(now_s)).max(0.0);
            let lead = t - prev - wall;
            let verdict = if t == prev {
                // A repeat is never a new time base (a frozen receiver must time out).
                self.refuse(Refusal::DuplicateOrOldFix, now_s, |_| {
                    format!("a second fix at {time_of_day_s:.2} s of day")
                });
                return;
            } else if t < prev {
                Some(Refusal::DuplicateOrOldFix)
            } else if lead > self.cfg.plausibility.max_fix_lead_s {
                Some(Refusal::FutureFix)
            } else {
                None
            };
            match verdict {
                Some(kind) => {
                    if !self.refused_in_a_row(Check::FixTime) {
                        self.refuse(kind, now_s, |cfg| {
                            format!(
                                "a fix at {t:.2} s after one at {prev:.2} s, {wall:.2} s of wall \
                                 clock later (max_fix_lead_s = {})",
                                cfg.plausibility.max_fix_lead_s
                            )
                        });
                        return;
                    }
                    resync = true;
                }
                None => self.passed(Check::FixTime),
            }
        }
        let Some(heading) = self.heading else {
            self.refuse(Refusal::NoHeading, now_s, |_| {
                format!("a fix at {time_of_day_s:.2} s of day before any heading (HDT or THS)")
            });
            return;
        };
        let age_s = self.heading_age_s(&heading, time_of_day_s, now_s);
        if age_s > self.cfg.fix_timeout_s {
            // A stale heading is no heading: stay (or go) safe, answer nothing.
            self.refuse(Refusal::NoHeading, now_s, |cfg| {
                format!(
                    "a fix at {time_of_day_s:.2} s of day with a heading {age_s:.1} s old \
                     (fix_timeout_s = {})",
                    cfg.fix_timeout_s
                )
            });
            return;
        }
        let psi_meas = heading.psi_unwrapped;
        // The antenna sits at the lever arm from G: p_G = p_antenna − R(ψ) r.
        let (s, c) = psi_meas.sin_cos();
        let arm = Vector2::new(
            c * self.lever_arm.x - s * self.lever_arm.y,
            s * self.lever_arm.x + c * self.lever_arm.y,
        );
        let measured = Vector3::new(east - arm.x, north - arm.y, psi_meas);
        // Only along a continuous track: after a break longer than fix_timeout_s there is no
        // prediction worth gating with (the platform drifted as it would), so the fix is taken.
        if let (false, Some(r), Some((prev, _))) = (resync, self.last_record, self.last_fix)
            && t - prev <= self.cfg.fix_timeout_s
        {
            let predicted = r.filtered.xy() + r.rate.xy() * (t - prev);
            let miss = (measured.xy() - predicted).norm();
            if miss > self.cfg.plausibility.position_gate_m {
                if !self.refused_in_a_row(Check::Position) {
                    self.refuse(Refusal::ImplausiblePosition, now_s, |cfg| {
                        format!(
                            "a fix {miss:.1} m from where the platform should be \
                             (position_gate_m = {})",
                            cfg.plausibility.position_gate_m
                        )
                    });
                    return;
                }
                resync = true;
            } else {
                self.passed(Check::Position);
            }
        }
        if resync {
            // Believed again at one check: a new start for both position checks.
            self.passed(Check::FixTime);
            self.passed(Check::Position);
        }
        let t = self.day_clock.unwrap(time_of_day_s);
        let dt = self.last_fix.map(|(prev, _)| t - prev);
        let gap = dt.is_none_or(|d| d > self.cfg.gap_s);
        if resync {
            // A new time base or a position believed again: the estimates start from here
            // (the heading's too: its filter's clock is the fixes').
            self.estimator.restart();
        } else if gap {
            if let Some(d) = dt {
                self.counters.gaps += 1;
                tracing::warn!("fix gap of {d:.2} s: differentiator reset");
            }
            self.estimator.reset();
        }
        // The first fix, the first after a gap and the first believed again integrate nothing.
        let fresh_start = gap || resync;
        self.last_fix = Some((t, time_ms));
        self.last_fix_mono_s = Some(now_s);
        if self.safe.take().is_some() {
            tracing::info!("fixes are back: control resumes");
        }
        self.counters.fixes += 1;

        self.allocation.lose_jet_at(t);
        let input = StepInput {
            t_s: t,
            measured,
            dt_s: if fresh_start { 0.0 } else { dt.unwrap_or(0.0) },
            saturated: self.allocation.last_saturated,
        };
        let commanded_before = self.counters.frames > 0;
        let stage = &mut self.allocation;
        let out = self
            .step
            .run(self.estimator.as_mut(), &mut self.law, &input, |demand| {
                stage.allocate(demand, t, commanded_before)
            });
        let (filtered, rate, allocation) = (out.pose, out.pose_rate, out.allocation);
        self.allocation.commanded(&allocation);
        if allocation.saturated() {
            self.counters.saturated += 1;
        }
        let frame = JetCommandFrame {
            version: FRAME_VERSION,
            seq: self.seq,
            fix_time_ms: time_ms,
            flags: if allocation.saturated() {
                FLAG_SATURATED
            } else {
                0
            },
            thrust_n: allocation.thrust_n,
            azimuth_rad: allocation.azimuth_rad,
        };
        self.emit(&frame, now_s);
        self.last_record = Some(FixRecord {
            fix_time_s: t,
            lat_deg: lat,
            lon_deg: lon,
            measured,
            filtered,
            rate,
            allocation,
        });
    }
}
