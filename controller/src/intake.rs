//! The intake stage: bytes from the position and heading links in, believed fixes out. It
//! frames lines and gpsd reports, keeps the receivers' day clock, pairs each fix with its
//! heading, and judges each by the plausibility rules; what it refuses it counts (and logs,
//! rate-limited), what it believes it hands to a [`MeasurementSink`]. Sans-IO: fed bytes and
//! the shell's monotonic times.

use nalgebra::{Vector2, Vector3};

use links::address::Carries;
use platform::wrap_pi;
use protocol::LocalFrame;
use protocol::gpsd::{GpsdDecoder, GpsdLine, GpsdReport};
use protocol::nmea::{Avr, DayClock, LineFramer, NmeaError, Sentence, parse_sentence_with_limit};

use crate::advice::{self, GARBLED_AFTER_BYTES, InputLinks};
use crate::config::{ControllerConfig, PositionSentence};
use crate::control_loop::{Counters, Input, SafeReason};
use crate::fix_rate::{FixRate, IntervalChange, sampling_phase_deg};
use crate::reacceptance::{
    ArrivalPace, CandidateRun, EARLY_FRACTION, Interleaving, Judged, Report,
};
use crate::refusals::{Refusal, RefusalLog};

/// How a believed fix stands to the ones before it: what the estimator is to make of it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Start {
    /// Along the track: within the gap (`gap_s`, or 2.5 measured fix intervals; see
    /// [`crate::fix_rate`]) of the last fix.
    Continuing,
    /// The first fix, or the first after a gap, or the first after the estimator was redesigned
    /// for a new fix rate: the estimator resets
    /// (see [`crate::pose_estimator::PoseEstimator::reset`]) and the law integrates nothing.
    AfterGap,
    /// Believed again after a run of refusals (a new time base, or a position): the estimator
    /// starts again from this fix, and the law integrates nothing.
    Resync,
}

/// A believed fix: the platform's pose as measured, and when.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    /// The fix's UTC time of day, s.
    pub time_of_day_s: f64,
    /// The same, in ms of day (echoed in the jets command).
    pub time_ms: u32,
    /// The fix's time on the fixes' unwrapped clock (across midnight), s.
    pub t_s: f64,
    /// The fix as received (the antenna's, before the lever arm), degrees.
    pub lat_deg: f64,
    /// The fix's longitude, degrees.
    pub lon_deg: f64,
    /// The antenna's altitude above mean sea level as the report gives it (GGA; None for RMC
    /// and gpsd's TPV), m.
    pub altitude_m: Option<f64>,
    /// The pose of G: the antenna's position less the lever arm R(ψ) r, and the unwrapped ψ
    /// (counter-clockwise from east), in the site's local frame.
    pub measured: Vector3<f64>,
    /// Time since the last fix taken, s (None for the first).
    pub dt_s: Option<f64>,
    /// How the fix continues the track.
    pub start: Start,
    /// Whose fix it is: 0 the intake's own receiver (`gnss1`), `i` the voting's further
    /// reference `i` taken in its place while it is silent.
    pub source: usize,
}

impl Measurement {
    /// The interval the law integrates over: none at a fresh start.
    pub fn law_dt_s(&self) -> f64 {
        match self.start {
            Start::Continuing => self.dt_s.unwrap_or(0.0),
            Start::AfterGap | Start::Resync => 0.0,
        }
    }
}

/// A receiver's own time as a line carries it: its UTC time of day, and its date when it says
/// one (RMC, gpsd's TPV).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReceiverTime {
    /// UTC time of day, s.
    pub time_of_day_s: f64,
    /// The UTC date, when the line gives it.
    pub date: Option<protocol::nmea::Date>,
}

/// Where the intake's believed fixes go: the rest of the loop.
pub trait MeasurementSink {
    /// The loop's counters: the intake counts sentences, refusals and fixes in them.
    fn counters(&mut self) -> &mut Counters;

    /// A line read from `input` at monotonic time `now_s` (a sentence, or one of gpsd's
    /// reports), whatever becomes of it, with the receiver's time it carries; given before
    /// the line is judged, so a fix it makes follows it. For logs: the loop does not steer by
    /// it.
    fn received(&mut self, input: Input, line: &[u8], time: Option<ReceiverTime>, now_s: f64) {
        let _ = (input, line, time, now_s);
    }

    /// A fix believed at monotonic time `now_s`. Returns the estimated pose and pose rate
    /// after it: the prediction the next fix's position is gated by.
    fn on_measurement(&mut self, fix: &Measurement, now_s: f64) -> (Vector3<f64>, Vector3<f64>);

    /// The heading was re-anchored after a run of implausible jumps: the heading's estimate
    /// is to start again.
    fn on_heading_reanchored(&mut self);

    /// A heading of the own links (the compass: HDT, THS, AVR; true, degrees) at monotonic
    /// `now_s`, steered by or not: what the heading changeover judges the compass by.
    fn on_compass_heading(&mut self, heading_deg: f64, now_s: f64) {
        let _ = (heading_deg, now_s);
    }

    /// The fix interval in force changed (measured, see [`crate::fix_rate`]): what is designed
    /// for a rate is to follow it. Returns whether the estimator was built again (the next fix
    /// then starts its track afresh).
    fn on_fix_interval(&mut self, change: IntervalChange) -> bool;

    /// The site was captured at this fix (`[site] capture = "first-fix"`): `target` (the pose
    /// measured there, in the new site's frame) is the station to keep from now on.
    fn on_site_captured(&mut self, target: Vector3<f64>);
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
    altitude_m: Option<f64>,
) -> Option<ReportedFix> {
    let (t, lat, lon) = (time?, lat?, lon?);
    Some(ReportedFix {
        time_of_day_s: t.0,
        time_ms: t.millis(),
        lat,
        lon,
        altitude_m,
    })
}

/// A position report's fix, whatever reported it: its UTC time of day (and in ms), where, and
/// the altitude above mean sea level when the report gives one (GGA).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct ReportedFix {
    pub(crate) time_of_day_s: f64,
    pub(crate) time_ms: u32,
    pub(crate) lat: f64,
    pub(crate) lon: f64,
    pub(crate) altitude_m: Option<f64>,
}

/// Whose fix the intake judges: its own receiver's, or a further reference's taken in its
/// place while it is silent (see [`Intake::on_substitute_fix`]).
#[derive(Debug, Clone, Copy, PartialEq)]
enum FixSource {
    Primary,
    Substitute { index: usize, arm: Vector2<f64> },
}

impl FixSource {
    fn index(self) -> usize {
        match self {
            Self::Primary => 0,
            Self::Substitute { index, .. } => index,
        }
    }
}

/// A signed span of time for a person: seconds, hours, or days.
fn human_seconds(d: f64) -> String {
    let sign = if d < 0.0 { "-" } else { "+" };
    let a = d.abs();
    if a < 3600.0 {
        format!("{sign}{a:.1} s")
    } else if a < 172_800.0 {
        format!("{sign}{:.1} h", a / 3600.0)
    } else {
        format!("{sign}{:.0} days", a / 86_400.0)
    }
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

/// What one input link's bytes have been, for the garbled-link warning.
#[derive(Debug, Clone, Copy, Default)]
struct LineHealth {
    bytes: u64,
    well_formed: u64,
    refused_lines: u64,
    /// The warning was given and no well-formed sentence has come since.
    warned: bool,
}

/// The intake stage's state: the framers, the receivers' clocks, the last heading, and the
/// plausibility checks' memory.
pub struct Intake {
    cfg: ControllerConfig,
    local: LocalFrame,
    lever_arm: Vector2<f64>,
    framers: [LineFramer; 2],
    gpsd: [GpsdDecoder; 2],
    /// Last measured ψ, unwrapped, and when it arrived: monotonic time, and the receivers'
    /// UTC time of day (that of the next timed sentence).
    heading: Option<HeadingSample>,
    refusals: RefusalLog,
    /// Agreeing refusals in a row, per plausibility [`Check`]: what may be believed instead.
    runs: [CandidateRun; 3],
    /// How fast believed fixes arrive per second of the receivers' clock.
    pace: ArrivalPace,
    /// Agreeing runs cut by believed fixes: a second position stream.
    interleaving: Interleaving,
    /// The last position report judged for its time: its unwrapped time, and its arrival.
    last_report: Option<(f64, f64)>,
    /// Time of the last accepted fix: unwrapped UTC seconds, and UTC ms of day.
    last_fix: Option<(f64, u32)>,
    last_fix_mono_s: Option<f64>,
    /// The last accepted fix that had a date (RMC, gpsd's TPV): Unix seconds.
    last_fix_dated_s: Option<f64>,
    /// The first monotonic time seen: the watchdog's reference before any fix.
    started_s: Option<f64>,
    day_clock: DayClock,
    /// The estimate (pose, pose rate) after the last fix: what the next one is gated by.
    estimate: Option<(Vector3<f64>, Vector3<f64>)>,
    /// The fix interval in force, measured from the believed fixes.
    fix_rate: FixRate,
    /// Whether the fix rate's warning has been given (once a run; later changes are info).
    fix_rate_warned: bool,
    /// What the shell says of the input links, for the advice ([`crate::advice`]).
    links: InputLinks,
    /// Per input, what its bytes have been (NMEA links only).
    health: [LineHealth; 2],
    /// Per input: whether gpsd relays heading sentences on it; its ATT reports (made from the
    /// same sentences, without THS's mode or AVR's quality) are then passed over.
    gpsd_relays_heading: [bool; 2],
    /// When a fix was last refused for want of a fresh heading (monotonic): the safe state's
    /// reason is then the heading, not the fixes.
    last_no_heading_mono_s: Option<f64>,
    /// Whether the missing heading's advice has been given (once a run).
    heading_advised: bool,
    /// `[site] capture = "first-fix"` and no fix believed yet: the site is still to be taken.
    capture_pending: bool,
    /// The unwrapped time of the own receiver's last fix that passed the time checks (taken,
    /// or the epoch a substitute was already taken for): when it last spoke.
    last_primary_t: Option<f64>,
    /// Whose the last fix taken was ([`Measurement::source`]).
    last_fix_source: usize,
    /// The gyro's headings are steered by (the compass isolated, see
    /// [`crate::heading_changeover`]): the own links' headings are judged, not taken.
    heading_from_gyro: bool,
}

impl Intake {
    /// The intake `cfg` configures (its site, antenna lever arm, sentences and plausibility).
    pub fn new(cfg: &ControllerConfig) -> Self {
        Self {
            local: LocalFrame::new(cfg.site.lat_deg, cfg.site.lon_deg, cfg.site.height_m),
            lever_arm: Vector2::new(cfg.antenna.x_m, cfg.antenna.y_m),
            framers: [LineFramer::new(), LineFramer::new()],
            gpsd: [GpsdDecoder::new(), GpsdDecoder::new()],
            heading: None,
            refusals: RefusalLog::default(),
            runs: Default::default(),
            pace: ArrivalPace::default(),
            interleaving: Interleaving::default(),
            last_report: None,
            last_fix: None,
            last_fix_mono_s: None,
            last_fix_dated_s: None,
            started_s: None,
            day_clock: DayClock::default(),
            estimate: None,
            fix_rate: FixRate::new(cfg.estimator.fix_rate_hz),
            fix_rate_warned: false,
            links: InputLinks::default(),
            health: [LineHealth::default(); 2],
            gpsd_relays_heading: [false; 2],
            last_no_heading_mono_s: None,
            heading_advised: false,
            capture_pending: cfg.site.capture == crate::config::SiteCapture::FirstFix,
            last_primary_t: None,
            last_fix_source: 0,
            heading_from_gyro: false,
            cfg: cfg.clone(),
        }
    }

    /// What the shell says of its input links (addresses, a serial link's baud), named in the
    /// warnings and the advice.
    pub fn describe_links(&mut self, links: InputLinks) {
        self.links = links;
    }

    /// The site's local frame {I} the fixes are taken to (the captured site's, once captured).
    pub fn local_frame(&self) -> &LocalFrame {
        &self.local
    }

    /// The input links as described.
    pub fn links(&self) -> &InputLinks {
        &self.links
    }

    /// The advice for fixes that arrive without a heading ([`advice::missing_heading`]) the
    /// first time it is asked for; None after (one warning a run, not one a fix).
    pub fn take_heading_advice(&mut self, counters: &Counters) -> Option<String> {
        (!std::mem::replace(&mut self.heading_advised, true))
            .then(|| advice::missing_heading(counters, &self.cfg, &self.links))
    }

    /// The watchdog's view at monotonic time `now_s`: what has been missing for longer than
    /// the timeout ([`Self::fix_timeout_s`]; counted from the first call before any fix), if
    /// anything. Flushes the refusals' pending log lines.
    pub fn silence(&mut self, now_s: f64) -> Option<SafeReason> {
        let timeout = self.fix_timeout_s();
        let started = *self.started_s.get_or_insert(now_s);
        let stale = |t: Option<f64>| now_s - t.unwrap_or(started) > timeout;
        for line in self.refusals.flush(now_s) {
            tracing::warn!("{line}");
        }
        if stale(self.last_fix_mono_s) {
            // Fixes that arrive and are refused for want of a heading are no heading, not no
            // fix: the log says which is missing.
            let for_heading = self
                .last_no_heading_mono_s
                .is_some_and(|t| now_s - t <= timeout);
            Some(if for_heading {
                SafeReason::NoHeading
            } else {
                SafeReason::NoFix
            })
        } else if stale(self.heading.map(|h| h.mono_s)) {
            Some(SafeReason::NoHeading)
        } else {
            None
        }
    }

    /// The heading is older than the fix timeout at `now_s` (or none has come in that long
    /// since the start), whatever the fixes do: the alarms' heading lost, which is lost with
    /// the position too when both come on one link.
    pub fn heading_stale(&self, now_s: f64) -> bool {
        let timeout = self.fix_timeout_s();
        match (self.heading.map(|h| h.mono_s), self.started_s) {
            (Some(t), _) | (None, Some(t)) => now_s - t > timeout,
            (None, None) => false,
        }
    }

    /// The silence after which a fix or heading is missing, s: `fix_timeout_s`, or 2.5 fix
    /// intervals of a slower receiver (see [`crate::fix_rate`]).
    pub fn fix_timeout_s(&self) -> f64 {
        self.fix_rate.timeout_s(self.cfg.fix_timeout_s)
    }

    /// A replay's clock stepped from `from_s` to `to_s` at a timed sentence (see
    /// `links::replay`): a heading received since the last step arrived, at sea, somewhere
    /// between the two, and is taken as received just before the new one, as its receiver
    /// time already is (an HDT takes the time of the next GGA or RMC). Without this, the
    /// HDT that precedes the first GGA after an outage in the log would be as old as the
    /// outage.
    pub fn on_replay_clock_step(&mut self, from_s: f64, to_s: f64) {
        if let Some(h) = self.heading.as_mut()
            && h.mono_s >= from_s
            && to_s > h.mono_s
        {
            h.mono_s = to_s;
        }
    }

    /// The fix rate measured from the believed fixes, Hz (None until three intervals).
    pub fn fix_rate_hz_measured(&self) -> Option<f64> {
        self.fix_rate.measured_hz()
    }

    /// How long the own receiver has been silent at a report of UTC time of day
    /// `time_of_day_s`, by the receivers' clock, s (None before its first fix: nothing is
    /// substituted for a receiver never heard, and the site is its to capture).
    pub fn primary_silent_s(&self, time_of_day_s: f64) -> Option<f64> {
        self.last_primary_t
            .map(|p| self.day_clock.peek(time_of_day_s) - p)
    }

    /// A further reference's fix (`index` ≥ 1 of the voting, its antenna at `arm` in {B})
    /// taken in place of the own receiver's while that is silent: judged by every check the
    /// own receiver's fixes are (time, site, heading, position gate), through its own lever
    /// arm, and handed on as [`Measurement::source`] `index`.
    pub(crate) fn on_substitute_fix(
        &mut self,
        fix: ReportedFix,
        index: usize,
        arm: Vector2<f64>,
        now_s: f64,
        sink: &mut dyn MeasurementSink,
    ) {
        self.started_s.get_or_insert(now_s);
        self.on_fix(fix, None, FixSource::Substitute { index, arm }, now_s, sink);
    }

    /// The fix interval in force, s (configured, or as measured).
    pub fn fix_interval_s(&self) -> f64 {
        self.fix_rate.interval_s()
    }

    /// The last fix taken: unwrapped time (s) and UTC ms of day.
    pub fn last_fix(&self) -> Option<(f64, u32)> {
        self.last_fix
    }

    /// Feeds bytes from one input, received at monotonic time `now_s`, of what the link
    /// carries: NMEA sentences, or gpsd's JSON reports (TPV as fixes, ATT as headings, judged
    /// by the same rules as the sentences: its status as a GGA quality, the heading's age)
    /// with the heading sentences gpsd relays between them.
    pub fn on_input(
        &mut self,
        input: Input,
        carries: Carries,
        bytes: &[u8],
        now_s: f64,
        sink: &mut dyn MeasurementSink,
    ) {
        self.started_s.get_or_insert(now_s);
        let idx = input as usize;
        match carries {
            Carries::Bytes => {
                let mut framer = std::mem::take(&mut self.framers[idx]);
                let before = framer.stats.bytes_skipped;
                framer.push(bytes, |line| self.on_line(input, line, false, now_s, sink));
                sink.counters().bytes_skipped += framer.stats.bytes_skipped - before;
                self.framers[idx] = framer;
                self.health[idx].bytes += bytes.len() as u64;
                self.judge_health(input);
            }
            Carries::GpsdJson => {
                let mut decoder = std::mem::take(&mut self.gpsd[idx]);
                decoder.push(bytes, |l| self.on_gpsd_line(input, l, now_s, sink));
                self.gpsd[idx] = decoder;
            }
        }
    }

    /// A link that has sent [`GARBLED_AFTER_BYTES`] and not one well-formed sentence is said
    /// once (at a wrong baud only the `malformed` count grows, which says nothing of why);
    /// the sentences that come after it are said too.
    fn judge_health(&mut self, input: Input) {
        let h = &mut self.health[input as usize];
        if h.well_formed == 0 && !h.warned && h.bytes >= GARBLED_AFTER_BYTES {
            h.warned = true;
            let (bytes, lines) = (h.bytes, h.refused_lines);
            tracing::warn!("{}", advice::garbled_link(&self.links, input, bytes, lines));
        } else if h.warned && h.well_formed > 0 {
            h.warned = false;
            tracing::info!(
                "well-formed sentences arrive on the {input:?} link now, after {} bytes without",
                h.bytes
            );
        }
    }

    fn on_gpsd_line(
        &mut self,
        input: Input,
        line: GpsdLine<'_>,
        now_s: f64,
        sink: &mut dyn MeasurementSink,
    ) {
        let (line, report) = match line {
            GpsdLine::Nmea(l) => return self.on_line(input, l, true, now_s, sink),
            GpsdLine::Report { line, report } => (line, report),
        };
        let time = match &report {
            Ok(GpsdReport::Fix(f)) => Some(ReceiverTime {
                time_of_day_s: f.time_of_day_s,
                date: f.date,
            }),
            _ => None,
        };
        sink.received(input, line, time, now_s);
        sink.counters().sentences += 1;
        match report {
            Err(e) => self.refuse(sink.counters(), Refusal::Malformed, now_s, |_| {
                format!("gpsd: {e}")
            }),
            // The relayed sentence is first-hand (and carries THS's mode, AVR's quality);
            // gpsd's ATT of the same heading would count it twice.
            Ok(GpsdReport::Heading(_)) if self.gpsd_relays_heading[input as usize] => {
                sink.counters().other_sentences += 1
            }
            Ok(GpsdReport::Heading(h)) => self.on_heading(h, None, now_s, sink),
            Ok(GpsdReport::Fix(f)) if input == Input::Position => {
                self.note_receiver_time(Some(protocol::nmea::TimeOfDay(f.time_of_day_s)));
                let fix = ReportedFix {
                    time_of_day_s: f.time_of_day_s,
                    time_ms: f.time_ms,
                    lat: f.lat_deg,
                    lon: f.lon_deg,
                    altitude_m: None,
                };
                let what = || String::from("gpsd's TPV");
                self.on_position(true, f.quality, Some(fix), f.date, now_s, what, sink);
            }
            Ok(GpsdReport::NoFix) if input == Input::Position => {
                let what = || String::from("gpsd's TPV (mode < 2)");
                self.on_position(false, 0, None, None, now_s, what, sink)
            }
            Ok(_) => sink.counters().other_sentences += 1,
        }
    }

    /// One line of NMEA; `relayed`: by gpsd between its JSON reports, where the fixes are its
    /// TPVs (a relayed GGA or RMC is the same fix again) and only the headings are taken.
    fn on_line(
        &mut self,
        input: Input,
        line: &[u8],
        relayed: bool,
        now_s: f64,
        sink: &mut dyn MeasurementSink,
    ) {
        sink.counters().sentences += 1;
        let parsed = parse_sentence_with_limit(line, self.cfg.sentence_limit());
        let health = &mut self.health[input as usize];
        if parsed.is_ok() {
            health.well_formed += 1;
        } else {
            health.refused_lines += 1;
        }
        if relayed
            && matches!(
                parsed,
                Ok(Sentence::Hdt { .. } | Sentence::Ths { .. } | Sentence::Avr(_))
            )
        {
            self.gpsd_relays_heading[input as usize] = true;
        }
        if parsed.is_ok() && line.len() + 2 > protocol::nmea::MAX_SENTENCE_CHARS {
            sink.counters().longer_than_82 += 1;
        }
        // The receiver's clock as the line gives it, for the logs (a line that fails its
        // checksum dates nothing: its digits may be the corrupted ones).
        let time = |t: Option<protocol::nmea::TimeOfDay>, date| {
            t.map(|t| ReceiverTime {
                time_of_day_s: t.0,
                date,
            })
        };
        let time = match &parsed {
            Ok(Sentence::Gga { gga, .. }) => {
                self.note_receiver_time(gga.time);
                time(gga.time, None)
            }
            Ok(Sentence::Rmc { rmc, .. }) => {
                self.note_receiver_time(rmc.time);
                time(rmc.time, rmc.date)
            }
            _ => None,
        };
        sink.received(input, line, time, now_s);
        match parsed {
            Err(e @ (NmeaError::ChecksumMismatch { .. } | NmeaError::MissingChecksum)) => self
                .refuse(sink.counters(), Refusal::BadChecksum, now_s, |_| {
                    format!("{e}: {}", quoted(line))
                }),
            Err(e @ NmeaError::TooLong { .. }) => {
                self.refuse(sink.counters(), Refusal::TooLong, now_s, |cfg| {
                    format!(
                        "{e} of {} (max_sentence_chars, strict_nmea): {}",
                        cfg.sentence_limit(),
                        quoted(line)
                    )
                })
            }
            Err(e) => self.refuse(sink.counters(), Refusal::Malformed, now_s, |_| {
                format!("{e}: {}", quoted(line))
            }),
            Ok(Sentence::Hdt { heading, .. } | Sentence::Ths { heading, .. })
                if heading.is_valid()
                    && !self.cfg.accepted_gga_qualities.contains(&heading.quality()) =>
            {
                // THS's mode judged by the positions' list: E (a gyro dead-reckoning), M and S
                // are refused by default, as GGA's 6, 7 and 8 are.
                let q = heading.quality();
                self.refuse(
                    sink.counters(),
                    Refusal::RefusedHeadingQuality,
                    now_s,
                    |cfg| {
                        format!(
                            "THS mode {} (quality {q}) is not in accepted_gga_qualities {:?}: {}",
                            char::from(heading.mode),
                            cfg.accepted_gga_qualities,
                            quoted(line)
                        )
                    },
                )
            }
            Ok(Sentence::Hdt { heading, .. } | Sentence::Ths { heading, .. }) => {
                match heading.heading_deg {
                    Some(h) if heading.is_valid() => self.on_heading(h, None, now_s, sink),
                    _ => self.refuse(sink.counters(), Refusal::NoFix, now_s, |_| {
                        format!(
                            "a heading sentence without a valid heading: {}",
                            quoted(line)
                        )
                    }),
                }
            }
            Ok(Sentence::Avr(avr)) => self.on_avr(&avr, line, now_s, sink),
            Ok(Sentence::Magnetic { talker, kind, .. }) => {
                self.refuse(sink.counters(), Refusal::MagneticHeading, now_s, |_| {
                    format!(
                        "{talker}{kind} is a magnetic heading (a compass's, before deviation and \
                         variation), not steered by: the controller takes a true heading, HDT, \
                         THS or $PTNL,AVR: {}",
                        quoted(line)
                    )
                })
            }
            Ok(Sentence::Gga { gga, .. })
                if !relayed
                    && input == Input::Position
                    && self.cfg.position_sentence == PositionSentence::Gga =>
            {
                let fix = timed_fix(gga.time, gga.lat_deg, gga.lon_deg, gga.altitude_m);
                let what = || format!("GGA {}", quoted(line));
                self.on_position(gga.has_fix(), gga.quality, fix, None, now_s, what, sink)
            }
            Ok(Sentence::Rmc { rmc, .. })
                if !relayed
                    && input == Input::Position
                    && self.cfg.position_sentence == PositionSentence::Rmc =>
            {
                // The RMC's mode judged by the same list as GGA's quality (E → 6, S → 8…).
                let fix = timed_fix(rmc.time, rmc.lat_deg, rmc.lon_deg, None);
                let what = || {
                    format!(
                        "RMC with mode {}: {}",
                        rmc.mode.map_or('-', char::from),
                        quoted(line)
                    )
                };
                self.on_position(rmc.valid, rmc.quality(), fix, rmc.date, now_s, what, sink)
            }
            Ok(_) => sink.counters().other_sentences += 1,
        }
    }

    /// Trimble's moving-baseline yaw: a true heading, of a quality judged by
    /// `accepted_avr_qualities`, at the time the sentence gives.
    fn on_avr(&mut self, avr: &Avr, line: &[u8], now_s: f64, sink: &mut dyn MeasurementSink) {
        match avr.yaw_deg {
            None => self.refuse(sink.counters(), Refusal::NoFix, now_s, |_| {
                format!(
                    "a $PTNL,AVR without a yaw (quality {}): {}",
                    avr.quality,
                    quoted(line)
                )
            }),
            Some(_) if !self.cfg.accepted_avr_qualities.contains(&avr.quality) => self.refuse(
                sink.counters(),
                Refusal::RefusedHeadingQuality,
                now_s,
                |cfg| {
                    format!(
                        "{} as quality {} is not in accepted_avr_qualities {:?} (0 none, \
                             1 autonomous, 2 RTK float, 3 RTK fixed, 4 DGPS)",
                        quoted(line),
                        avr.quality,
                        cfg.accepted_avr_qualities
                    )
                },
            ),
            Some(yaw) => self.on_heading(yaw, avr.time.map(|t| t.0), now_s, sink),
        }
    }

    /// A position report from any source (GGA, RMC, gpsd's TPV), judged one way: no fix, a
    /// fix of a quality not steered by, or a fix (time of day, its ms, lat, lon; its date,
    /// when the report gives one) for [`Self::on_fix`]. `what` names the report in the first
    /// warning of each kind.
    #[allow(clippy::too_many_arguments)]
    fn on_position(
        &mut self,
        has_fix: bool,
        quality: u8,
        fix: Option<ReportedFix>,
        date: Option<protocol::nmea::Date>,
        now_s: f64,
        what: impl FnOnce() -> String,
        sink: &mut dyn MeasurementSink,
    ) {
        match fix {
            _ if !has_fix => self.refuse(sink.counters(), Refusal::NoFix, now_s, |_| {
                format!("the receiver reports no fix: {}", what())
            }),
            _ if !self.cfg.accepted_gga_qualities.contains(&quality) => {
                self.refuse(sink.counters(), Refusal::RefusedQuality, now_s, |cfg| {
                    format!(
                        "{} as quality {quality} is not in accepted_gga_qualities {:?}",
                        what(),
                        cfg.accepted_gga_qualities
                    )
                })
            }
            Some(fix) => {
                let dated = date.map(|d| d.unix_days() as f64 * 86_400.0 + fix.time_of_day_s);
                self.on_fix(fix, dated, FixSource::Primary, now_s, sink)
            }
            None => self.refuse(sink.counters(), Refusal::NoFix, now_s, |_| {
                format!("the receiver reports no fix: {}", what())
            }),
        }
    }

    /// Counts a refusal and logs it, rate-limited ([`crate::refusals`]).
    pub fn refuse(
        &mut self,
        counters: &mut Counters,
        kind: Refusal,
        now_s: f64,
        detail: impl FnOnce(&ControllerConfig) -> String,
    ) {
        let c = counters;
        *match kind {
            Refusal::BadChecksum => &mut c.bad_checksum,
            Refusal::TooLong => &mut c.too_long,
            Refusal::Malformed => &mut c.malformed,
            Refusal::RefusedQuality => &mut c.refused_quality,
            Refusal::RefusedHeadingQuality => &mut c.refused_heading_quality,
            Refusal::MagneticHeading => &mut c.magnetic_heading,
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

    /// One more refusal by `check`, `agrees` saying whether it agrees with the run's last
    /// ([`CandidateRun::last`]). Returns whether the run is now believed
    /// ([`crate::reacceptance`]): then the caller takes the report instead (counted, logged)
    /// and the run starts again.
    fn refused_in_a_row(
        &mut self,
        counters: &mut Counters,
        check: Check,
        report: Report,
        agrees: bool,
    ) -> bool {
        let pl = &self.cfg.plausibility;
        let run = &mut self.runs[check as usize];
        let verdict = run.refused(
            report,
            agrees,
            pl.resync_after,
            pl.resync_after_s,
            self.fix_rate.interval_s(),
            self.pace.pace(),
        );
        if verdict == Judged::Refused {
            return false;
        }
        tracing::warn!(
            "{check:?} refusals agreeing among themselves for {} s or more (at least {}, \
             arrived at the receivers' pace): believing the receiver again, estimator restarted",
            pl.resync_after_s,
            pl.resync_after
        );
        counters.resyncs += 1;
        true
    }

    /// `check` passed: its run of refusals is over. Returns how many agreeing refusals it had.
    fn passed(&mut self, check: Check) -> u32 {
        self.runs[check as usize].passed()
    }

    /// The last refused report of `check`'s run, if any.
    fn candidate(&self, check: Check) -> Option<Report> {
        self.runs[check as usize].last().copied()
    }

    /// A position report of (unwrapped) time `t` at `now_s`: counted as early when it comes
    /// sooner after the last report of another time than half a fix interval at the pace
    /// believed fixes arrive (see [`crate::reacceptance::EARLY_FRACTION`]).
    fn note_early(&mut self, t: f64, now_s: f64, counters: &mut Counters) {
        if let Some((rt, at)) = self.last_report
            && t != rt
            && self.fix_rate.is_measured()
            && now_s - at < EARLY_FRACTION * self.fix_rate.interval_s() * self.pace.pace()
        {
            counters.early_reports += 1;
            if counters.early_reports.is_power_of_two() {
                tracing::info!(
                    "{} position report(s) came sooner after the last than the receivers' rate \
                     allows (a burst, a second writer, or a backlog read at once)",
                    counters.early_reports
                );
            }
        }
        self.last_report = Some((t, now_s));
    }

    /// A true heading (degrees clockwise from north) received at `now_s`; `receiver_time`: the
    /// UTC time of day the sentence gives (AVR's), else that of the next timed sentence.
    fn on_heading(
        &mut self,
        heading_deg: f64,
        receiver_time: Option<f64>,
        now_s: f64,
        sink: &mut dyn MeasurementSink,
    ) {
        sink.on_compass_heading(heading_deg, now_s);
        if self.heading_from_gyro {
            sink.counters().compass_headings_passed_over += 1;
            return;
        }
        self.take_heading(heading_deg, receiver_time, false, now_s, sink);
    }

    /// Whether the gyro's headings are steered by ([`Self::on_gyro_heading`]) rather than
    /// the own links'.
    pub(crate) fn steer_by_gyro(&mut self, on: bool) {
        self.heading_from_gyro = on;
    }

    /// The gyro's heading (true, degrees) at monotonic `now_s`, steered by while the compass
    /// is isolated: taken as the compass's would be, but the first after the changeover is
    /// taken whatever it differs by from the last (a compass that froze or jumped was wrong;
    /// the heading's estimate then starts again from the gyro's).
    pub(crate) fn on_gyro_heading(
        &mut self,
        heading_deg: f64,
        first: bool,
        now_s: f64,
        sink: &mut dyn MeasurementSink,
    ) {
        self.started_s.get_or_insert(now_s);
        self.take_heading(heading_deg, None, first, now_s, sink);
        sink.counters().gyro_headings += 1;
    }

    fn take_heading(
        &mut self,
        heading_deg: f64,
        receiver_time: Option<f64>,
        changeover: bool,
        now_s: f64,
        sink: &mut dyn MeasurementSink,
    ) {
        // NMEA true heading is clockwise from north; ψ is counter-clockwise from east.
        let psi = wrap_pi(std::f64::consts::FRAC_PI_2 - heading_deg.to_radians());
        if let Some(prev) = self.heading {
            let pl = &self.cfg.plausibility;
            // At least one fix interval: in lockstep or a replay the wall clock barely moves.
            let dt = (now_s - prev.mono_s).max(self.fix_rate.interval_s());
            let allowed = (pl.max_yaw_rate_dps * dt + pl.heading_noise_margin_deg).to_radians();
            let jump = wrap_pi(psi - prev.psi_unwrapped).abs();
            if jump > allowed && changeover {
                sink.on_heading_reanchored();
            } else if jump > allowed {
                // A heading carries no time: each stands for one fix interval after the last.
                let interval = self.fix_rate.interval_s();
                let last = self.candidate(Check::Heading);
                let agrees = last.is_some_and(|l| {
                    let dt = (now_s - l.arrival_s).max(interval);
                    let allowed =
                        (pl.max_yaw_rate_dps * dt + pl.heading_noise_margin_deg).to_radians();
                    wrap_pi(psi - l.value[0]).abs() <= allowed
                });
                let report = Report {
                    value: [psi, 0.0],
                    receiver_s: last.map_or(0.0, |l| l.receiver_s + interval),
                    arrival_s: now_s,
                };
                if !self.refused_in_a_row(sink.counters(), Check::Heading, report, agrees) {
                    self.refuse(sink.counters(), Refusal::ImplausibleHeading, now_s, |cfg| {
                        format!(
                            "a heading {:.1}° from the last within {dt:.2} s (max_yaw_rate_dps = {})",
                            jump.to_degrees(),
                            cfg.plausibility.max_yaw_rate_dps
                        )
                    });
                    return;
                }
                // Re-anchored: the unwrap goes on from here, the ψ estimate starts again.
                sink.on_heading_reanchored();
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
            receiver_time_of_day: receiver_time,
        });
        sink.counters().headings += 1;
    }

    /// The heading a fix at `time_of_day_s` is steered by, if one is fresh; otherwise the
    /// fix is refused as `no_heading` (a stale heading is no heading: stay, or go, safe).
    fn fresh_heading(
        &mut self,
        time_of_day_s: f64,
        now_s: f64,
        sink: &mut dyn MeasurementSink,
    ) -> Option<HeadingSample> {
        let Some(heading) = self.heading else {
            self.last_no_heading_mono_s = Some(now_s);
            self.refuse(sink.counters(), Refusal::NoHeading, now_s, |_| {
                format!(
                    "a fix at {time_of_day_s:.2} s of day before any heading (HDT, THS or \
                     $PTNL,AVR)"
                )
            });
            return None;
        };
        let age_s = self.heading_age_s(&heading, time_of_day_s, now_s);
        let timeout_s = self.fix_timeout_s();
        if age_s > timeout_s {
            self.last_no_heading_mono_s = Some(now_s);
            self.refuse(sink.counters(), Refusal::NoHeading, now_s, |cfg| {
                format!(
                    "a fix at {time_of_day_s:.2} s of day with a heading {age_s:.1} s old \
                     (timeout {timeout_s} s: fix_timeout_s = {}, or 2.5 fix intervals)",
                    cfg.fix_timeout_s
                )
            });
            return None;
        }
        Some(heading)
    }

    /// `[site] capture = "first-fix"`: the site moves to this fix (its height stays the
    /// configured one, which the site check takes every fix at); once a run.
    fn capture_site(&mut self, lat: f64, lon: f64) {
        self.capture_pending = false;
        self.cfg.site.lat_deg = lat;
        self.cfg.site.lon_deg = lon;
        self.local = LocalFrame::new(lat, lon, self.cfg.site.height_m);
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

    /// A fix at `time_of_day_s` (UTC; `dated_s`: the same as Unix seconds, when the report
    /// has a date: RMC, gpsd's TPV), judged by the plausibility checks and believed or refused.
    fn on_fix(
        &mut self,
        fix: ReportedFix,
        dated_s: Option<f64>,
        source: FixSource,
        now_s: f64,
        sink: &mut dyn MeasurementSink,
    ) {
        let ReportedFix {
            time_of_day_s,
            time_ms,
            lat,
            lon,
            altitude_m,
        } = fix;
        // A site to be captured is captured by the first fix that will be believed: one with
        // a fresh heading (the target's heading is the heading there).
        let captured = self.capture_pending;
        if captured {
            if self.fresh_heading(time_of_day_s, now_s, sink).is_none() {
                return;
            }
            self.capture_site(lat, lon);
        }
        // By the straight line (ECEF), not the plane's east and north: a fix near the antipode
        // is a few hundred metres "south" in the plane and 12 742 km away through the Earth.
        let [east, north, up] = self.local.to_local(lat, lon, self.cfg.site.height_m);
        let off_site = east.hypot(north).hypot(up);
        // NaN (an absurd latitude) is off the site too.
        if off_site.is_nan() || off_site > self.cfg.plausibility.site_radius_m {
            self.refuse(sink.counters(), Refusal::OutsideSite, now_s, |cfg| {
                outside_site_advice(cfg, lat, lon, off_site)
            });
            return;
        }
        // Judged before it is believed: the day clock takes the time in only once it is.
        let t = self.day_clock.peek(time_of_day_s);
        self.note_early(t, now_s, sink.counters());
        let mut resync = false;
        // The longest run of agreeing refusals this fix, if believed, ends.
        let mut ended_run = 0;
        if let Some((prev, _)) = self.last_fix {
            // The shell's clock is monotonic; a caller's that is not cannot make a fix early.
            let wall = (now_s - self.last_fix_mono_s.unwrap_or(now_s)).max(0.0);
            let lead = t - prev - wall;
            // A date is judged as the time of day is: a GPS week rollover (1024 weeks back, the
            // time of day right) or a date a day ahead is an old or a future fix.
            let by_date = dated_s.zip(self.last_fix_dated_s).map(|(a, b)| a - b);
            let verdict = if t == prev && source == FixSource::Primary && self.last_fix_source != 0
            {
                // The own receiver's fix of an epoch a substitute was taken for: it speaks
                // again, and takes over from the next epoch.
                self.last_primary_t = Some(t);
                return;
            } else if t == prev {
                // A repeat is never a new time base (a frozen receiver must time out).
                self.refuse(sink.counters(), Refusal::DuplicateOrOldFix, now_s, |_| {
                    format!("a second fix at {time_of_day_s:.2} s of day")
                });
                return;
            } else if t < prev || by_date.is_some_and(|d| d <= 0.0) {
                Some(Refusal::DuplicateOrOldFix)
            } else if lead > self.cfg.plausibility.max_fix_lead_s
                || by_date.is_some_and(|d| d - wall > self.cfg.plausibility.max_fix_lead_s)
            {
                Some(Refusal::FutureFix)
            } else {
                None
            };
            match verdict {
                Some(kind) => {
                    // Agreeing: later than the run's last, by no more than a fix may lead.
                    let last = self.candidate(Check::FixTime);
                    let agrees = last.is_some_and(|l| {
                        t > l.value[0]
                            && t - l.value[0] - (now_s - l.arrival_s).max(0.0)
                                <= self.cfg.plausibility.max_fix_lead_s
                    });
                    let report = Report {
                        value: [t, 0.0],
                        receiver_s: t,
                        arrival_s: now_s,
                    };
                    if !self.refused_in_a_row(sink.counters(), Check::FixTime, report, agrees) {
                        self.refuse(sink.counters(), kind, now_s, |cfg| match by_date {
                            Some(d) if d <= 0.0 || d - wall > cfg.plausibility.max_fix_lead_s => {
                                format!(
                                    "a fix dated {} after the last, by its date, {wall:.2} s of \
                                     wall clock later (max_fix_lead_s = {})",
                                    human_seconds(d),
                                    cfg.plausibility.max_fix_lead_s
                                )
                            }
                            _ => format!(
                                "a fix at {t:.2} s after one at {prev:.2} s, {wall:.2} s of wall \
                                 clock later (max_fix_lead_s = {})",
                                cfg.plausibility.max_fix_lead_s
                            ),
                        });
                        return;
                    }
                    resync = true;
                }
                None => ended_run = ended_run.max(self.passed(Check::FixTime)),
            }
        }
        let Some(heading) = self.fresh_heading(time_of_day_s, now_s, sink) else {
            return;
        };
        let timeout_s = self.fix_timeout_s();
        let psi_meas = heading.psi_unwrapped;
        // The antenna sits at the lever arm from G: p_G = p_antenna − R(ψ) r.
        let lever_arm = match source {
            FixSource::Primary => self.lever_arm,
            FixSource::Substitute { arm, .. } => arm,
        };
        let (s, c) = psi_meas.sin_cos();
        let arm = Vector2::new(
            c * lever_arm.x - s * lever_arm.y,
            s * lever_arm.x + c * lever_arm.y,
        );
        let measured = Vector3::new(east - arm.x, north - arm.y, psi_meas);
        if captured {
            tracing::warn!(
                "site captured from the first fix ([site] capture = \"first-fix\"): station kept \
                 at {:.7}°, {:.7}° (the antenna's fix), heading {:.1}° (compass, from north \
                 clockwise); the configured site and [target] are not used",
                self.cfg.site.lat_deg,
                self.cfg.site.lon_deg,
                (90.0 - psi_meas.to_degrees()).rem_euclid(360.0),
            );
            sink.on_site_captured(measured);
            sink.counters().site_captured = Some([self.cfg.site.lat_deg, self.cfg.site.lon_deg]);
        }
        // Only along a continuous track: after a break longer than the timeout there is no
        // prediction worth gating with (the platform drifted as it would), so the fix is taken.
        if let (false, Some(r), Some((prev, _))) = (resync, self.estimate, self.last_fix)
            && t - prev <= timeout_s
        {
            let predicted = r.0.xy() + r.1.xy() * (t - prev);
            let miss = (measured.xy() - predicted).norm();
            if miss > self.cfg.plausibility.position_gate_m {
                let last = self.candidate(Check::Position);
                let gate = self.cfg.plausibility.position_gate_m;
                let agrees = last.is_some_and(|l| {
                    (measured.xy() - Vector2::new(l.value[0], l.value[1])).norm() <= gate
                });
                let report = Report {
                    value: [measured.x, measured.y],
                    receiver_s: t,
                    arrival_s: now_s,
                };
                if !self.refused_in_a_row(sink.counters(), Check::Position, report, agrees) {
                    self.refuse(
                        sink.counters(),
                        Refusal::ImplausiblePosition,
                        now_s,
                        |cfg| {
                            format!(
                                "a fix {miss:.1} m from where the platform should be \
                             (position_gate_m = {})",
                                cfg.plausibility.position_gate_m
                            )
                        },
                    );
                    return;
                }
                resync = true;
            } else {
                ended_run = ended_run.max(self.passed(Check::Position));
            }
        }
        if resync {
            // Believed again at one check: a new start for both position checks.
            self.passed(Check::FixTime);
            self.passed(Check::Position);
        } else if self.interleaving.interrupted(ended_run, t) {
            sink.counters().interleaved_streams += 1;
            tracing::warn!(
                "two position streams on one input: runs of {ended_run} or so refused fixes \
                 that agree among themselves keep coming between the believed ones (a second \
                 writer on the link? a udp:// input takes one sender with ?from=IP:PORT); the \
                 other stream is refused, the believed one steered by"
            );
        }
        let t = self.day_clock.unwrap(time_of_day_s);
        let dt = self.last_fix.map(|(prev, _)| t - prev);
        // The interval this fix ends is measured before it is judged: the third interval of a
        // 1 Hz receiver under a 5 Hz configuration already continues the track.
        let redesigned = match dt.and_then(|d| self.fix_rate.observe(d)) {
            Some(change) => self.on_interval_change(change, sink),
            None => false,
        };
        sink.counters().fix_rate_hz_measured = self.fix_rate.measured_hz();
        let gap_s = self.fix_rate.gap_s(self.cfg.gap_s);
        let gap = dt.is_none_or(|d| d > gap_s);
        let start = if resync {
            Start::Resync
        } else if gap {
            if let Some(d) = dt {
                sink.counters().gaps += 1;
                if self.fix_rate.is_measured() {
                    tracing::warn!("fix gap of {d:.2} s (over {gap_s:.2} s): estimator reset");
                } else {
                    // Before three intervals are seen, a slow receiver's first intervals look
                    // like gaps against the configured rate: expected, not news.
                    tracing::info!(
                        "fix gap of {d:.2} s while the fix rate is being measured: estimator reset"
                    );
                }
            }
            Start::AfterGap
        } else if redesigned {
            Start::AfterGap
        } else {
            Start::Continuing
        };
        if let (Some(d), Some(at)) = (dt, self.last_fix_mono_s) {
            self.pace.observe(d, now_s - at);
        }
        self.last_fix = Some((t, time_ms));
        self.last_fix_mono_s = Some(now_s);
        self.last_fix_source = source.index();
        if source == FixSource::Primary {
            self.last_primary_t = Some(t);
        } else {
            sink.counters().substitute_fixes += 1;
        }
        if dated_s.is_some() {
            self.last_fix_dated_s = dated_s;
        }
        sink.counters().fixes += 1;
        let fix = Measurement {
            time_of_day_s,
            time_ms,
            t_s: t,
            lat_deg: lat,
            lon_deg: lon,
            altitude_m,
            measured,
            dt_s: dt,
            start,
            source: source.index(),
        };
        self.estimate = Some(sink.on_measurement(&fix, now_s));
    }
}

impl Intake {
    /// The interval in force changed: say what it costs (a warning the first time, a steady
    /// receiver's third interval; later changes, a receiver changing its rate or a line
    /// losing almost all its fixes, at info), and let the stages that depend on it follow.
    /// Returns whether the estimator was built again.
    fn on_interval_change(
        &mut self,
        change: IntervalChange,
        sink: &mut dyn MeasurementSink,
    ) -> bool {
        let cfg = &self.cfg;
        let crossover = crate::estimator::CROSSOVER_PER_OMEGA_N * cfg.omega_n;
        let configured_s = self.fix_rate.configured_s();
        let to = change.to_s;
        if to == configured_s {
            tracing::info!(
                "fixes arrive every {to:.2} s again, as configured ([estimator] fix_rate_hz = {})",
                cfg.estimator.fix_rate_hz
            );
        } else {
            let first = !std::mem::replace(&mut self.fix_rate_warned, true);
            let message = format!(
                "fixes arrive every {to:.2} s ({:.2} Hz), not at the configured {} Hz \
                 ([estimator] fix_rate_hz): the loop's crossover of {crossover:.3} rad/s \
                 (ω_n {}) loses {:.1}° of phase to the sampling against {:.1}° at the configured \
                 rate; gap and safe-state timeout now {:.2} s and {:.2} s. Steering on at this \
                 rate; `hil analyze --fix-rate-hz {:.2}` shows the loop's damping and margins \
                 at it, and setting fix_rate_hz to it silences this warning",
                1.0 / to,
                cfg.estimator.fix_rate_hz,
                cfg.omega_n,
                sampling_phase_deg(crossover, to),
                sampling_phase_deg(crossover, configured_s),
                self.fix_rate.gap_s(cfg.gap_s),
                self.fix_rate.timeout_s(cfg.fix_timeout_s),
                1.0 / to,
            );
            if first {
                tracing::warn!("{message}");
            } else {
                tracing::info!("{message}");
            }
        }
        let asked_hz = cfg.estimator.butterworth_cutoff_hz(cfg.omega_n);
        let most_hz = crate::position_filter::MAX_CUTOFF_PER_SAMPLE_RATE / to;
        if cfg.estimator.kind == crate::config::EstimatorKind::Butterworth && asked_hz > most_hz {
            tracing::warn!(
                "the Butterworth's cutoff of {asked_hz:.3} Hz lies above what fixes every \
                 {to:.2} s can carry (their Nyquist frequency is {:.3} Hz): it is designed at \
                 {most_hz:.3} Hz for this rate; a lower ω_n or `[estimator] kind = \"kalman\"` \
                 keeps the design asked for",
                0.5 / to
            );
        }
        sink.on_fix_interval(change)
    }
}

/// What the `outside_site` warning says: where the fix is and how far (along the surface, and
/// the straight line the check uses), where the configured site is, and the ways to move it,
/// so that raising `site_radius_m` does not look like the fix.
pub fn outside_site_advice(cfg: &ControllerConfig, lat: f64, lon: f64, straight_m: f64) -> String {
    use protocol::geodesy::{human_distance, surface_distance_m};
    let site = &cfg.site;
    let along = surface_distance_m(site.lat_deg, site.lon_deg, lat, lon);
    format!(
        "a fix at {lat:.5}, {lon:.5} is {} from the configured site at {:.5}, {:.5} along the \
         surface ({} in a straight line; site_radius_m = {}). If the receiver is where the \
         platform is, the site is wrong: set [site] lat_deg and lon_deg in the controller's \
         configuration (--config FILE), or give --site LAT,LON[,HEIGHT], or --site first-fix \
         to keep station where the first fix is",
        human_distance(along),
        site.lat_deg,
        site.lon_deg,
        human_distance(straight_m),
        cfg.plausibility.site_radius_m
    )
}

#[cfg(test)]
pub(crate) mod tests {
    use protocol::nmea::{GgaFields, write_gga, write_hdt, write_ths};

    use super::*;

    /// Collects what the intake hands on; its estimate is the measurement itself.
    #[derive(Default)]
    struct Collect {
        counters: Counters,
        fixes: Vec<Measurement>,
        reanchored: u32,
        targets: Vec<Vector3<f64>>,
    }

    impl MeasurementSink for Collect {
        fn counters(&mut self) -> &mut Counters {
            &mut self.counters
        }
        fn on_measurement(&mut self, fix: &Measurement, _: f64) -> (Vector3<f64>, Vector3<f64>) {
            self.fixes.push(*fix);
            (fix.measured, Vector3::zeros())
        }
        fn on_heading_reanchored(&mut self) {
            self.reanchored += 1;
        }
        fn on_fix_interval(&mut self, _: IntervalChange) -> bool {
            false
        }
        fn on_site_captured(&mut self, target: Vector3<f64>) {
            self.targets.push(target);
        }
    }

    /// A GGA of quality `quality` at time of day `t` with G at (x, y) m from `cfg`'s site.
    pub(crate) fn gga(cfg: &ControllerConfig, t: f64, x: f64, y: f64, quality: u8) -> String {
        let (lat, lon, _) =
            LocalFrame::new(cfg.site.lat_deg, cfg.site.lon_deg, 0.0).to_geodetic(x, y, 0.0);
        write_gga(
            "GN",
            &GgaFields {
                quality,
                ..GgaFields::fix(t, lat, lon)
            },
        )
    }

    /// An intake fed by hand, its sink at hand.
    struct Fed {
        cfg: ControllerConfig,
        intake: Intake,
        sink: Collect,
    }

    impl Fed {
        fn new() -> Self {
            let cfg = ControllerConfig::default();
            Self {
                intake: Intake::new(&cfg),
                sink: Collect::default(),
                cfg,
            }
        }
        fn text(&mut self, text: &str, now_s: f64) -> &Counters {
            self.intake.on_input(
                Input::Position,
                Carries::Bytes,
                text.as_bytes(),
                now_s,
                &mut self.sink,
            );
            &self.sink.counters
        }
        /// A GGA at time of day `t` with G at (x, 0) m, received at `now_s`.
        fn gga(&mut self, t: f64, x: f64, quality: u8, now_s: f64) -> &Counters {
            let text = gga(&self.cfg, t, x, 0.0, quality);
            self.text(&text, now_s)
        }
    }

    #[test]
    fn each_refusal_is_counted_by_its_kind_and_hands_nothing_on() {
        let mut f = Fed::new();
        assert_eq!(
            f.gga(43_200.0, 0.0, 4, 0.0).no_heading,
            1,
            "a fix before any heading"
        );
        let bad = gga(&f.cfg, 43_200.2, 0.0, 0.0, 4).replacen("GNGGA", "GNGGB", 1);
        assert_eq!(f.text(&bad, 0.2).bad_checksum, 1);
        f.text(&write_hdt("GP", 90.0), 0.3);
        assert_eq!(f.gga(43_200.4, 0.0, 0, 0.4).no_fix, 1);
        // 6 (dead reckoning) is not in the default list.
        assert_eq!(f.gga(43_200.6, 0.0, 6, 0.6).refused_quality, 1);
        let far = f.cfg.plausibility.site_radius_m + 1000.0;
        assert_eq!(f.gga(43_200.8, far, 4, 0.8).outside_site, 1);
        // 1 km off the antipode: in the plane a few hundred metres south of the site.
        let s = f.cfg.site;
        let antipode = write_gga(
            "GN",
            &GgaFields {
                quality: 4,
                ..GgaFields::fix(43_200.9, -s.lat_deg + 0.009, s.lon_deg - 180.0)
            },
        );
        assert_eq!(f.text(&antipode, 0.9).outside_site, 2);
        let advice = outside_site_advice(&f.cfg, -s.lat_deg + 0.009, s.lon_deg - 180.0, 12.7e6);
        for says in [
            "20014 km",
            "36.62000, 21.58000",
            "[site] lat_deg",
            "--config",
            "--site",
            "first-fix",
        ] {
            assert!(advice.contains(says), "{says}: {advice}");
        }
        assert!(f.sink.fixes.is_empty());
        // One taken, then the same time again, then one 40 m from where it should be.
        f.gga(43_201.0, 0.0, 4, 1.0);
        assert_eq!(f.gga(43_201.0, 0.0, 4, 1.1).duplicate_or_old_fix, 1);
        assert_eq!(f.gga(43_201.2, 40.0, 4, 1.2).implausible_position, 1);
        // A dual-antenna flip: 180° within one fix interval.
        assert_eq!(f.text(&write_hdt("GP", 270.0), 1.3).implausible_heading, 1);
        assert_eq!(f.sink.fixes.len(), 1);
        assert_eq!((f.sink.counters.fixes, f.sink.counters.resyncs), (1, 0));
    }

    #[test]
    fn a_good_gga_and_hdt_pair_is_a_measurement_of_g() {
        let mut f = Fed::new();
        let text = write_hdt("GP", 30.0) + &gga(&f.cfg, 43_200.2, 12.0, -7.0, 4);
        f.text(&text, 1.0);
        assert_eq!(f.sink.fixes.len(), 1, "{:?}", f.sink.counters);
        let m = f.sink.fixes[0];
        assert_eq!(
            (m.time_ms, m.start, m.dt_s),
            (43_200_200, Start::AfterGap, None)
        );
        // ψ counter-clockwise from east: a true heading of 30° is 60°.
        assert!((m.measured.z - 60f64.to_radians()).abs() < 1e-12);
        // G is the antenna less the lever arm turned by ψ.
        let (s, c) = m.measured.z.sin_cos();
        let (ax, ay) = (f.cfg.antenna.x_m, f.cfg.antenna.y_m);
        assert!((m.measured.x - (12.0 - (c * ax - s * ay))).abs() < 1e-3);
        assert!((m.measured.y - (-7.0 - (s * ax + c * ay))).abs() < 1e-3);
        assert_eq!((f.sink.counters.fixes, f.sink.counters.headings), (1, 1));
        // The next epoch continues the track, 0.2 s on.
        let text = write_hdt("GP", 30.0) + &gga(&f.cfg, 43_200.4, 12.0, -7.0, 4);
        f.text(&text, 1.2);
        let m = f.sink.fixes[1];
        assert_eq!(m.start, Start::Continuing);
        assert!((m.dt_s.unwrap() - 0.2).abs() < 1e-9 && (m.law_dt_s() - 0.2).abs() < 1e-9);
    }

    /// `$body*hh` with CRLF.
    fn nmea(body: &str) -> String {
        protocol::nmea::sentence(body)
    }

    #[test]
    fn a_true_heading_of_any_talker_and_trimbles_yaw_are_headings_a_magnetic_one_is_not() {
        for (k, heading) in [
            write_hdt("HE", 30.0),
            write_hdt("IN", 30.0),
            write_ths("HE", 30.0, 'A'),
            nmea("PTNL,AVR,120000.00,+30.0000,Yaw,-0.6,Tilt,,,0.314,3,2.0,12"),
        ]
        .iter()
        .enumerate()
        {
            let mut f = Fed::new();
            let text = heading.clone() + &gga(&f.cfg, 43_200.2, 0.0, 0.0, 4);
            f.text(&text, 1.0);
            assert_eq!(
                (f.sink.counters.headings, f.sink.fixes.len()),
                (1, 1),
                "{k}: {heading}: {:?}",
                f.sink.counters
            );
            // ψ counter-clockwise from east: a true heading of 30° is 60°, whoever says it.
            assert!((f.sink.fixes[0].measured.z - 60f64.to_radians()).abs() < 1e-12);
        }
        // A float baseline's yaw is refused for its quality; an AVR without a yaw is no fix.
        let mut f = Fed::new();
        f.text(
            &nmea("PTNL,AVR,120000.00,+30.0000,Yaw,-0.6,Tilt,,,0.314,2,2.0,12"),
            0.0,
        );
        f.text(&nmea("PTNL,AVR,120000.00,,Yaw,,Tilt,,,,0,,00"), 0.1);
        // A magnetic compass's HDG and HDM: counted as what they are, never steered by.
        f.text(&nmea("HCHDG,30.0,,,3.1,E"), 0.2);
        f.text(&nmea("HCHDM,30.0,M"), 0.3);
        let c = f.gga(43_200.4, 0.0, 4, 0.4);
        assert_eq!(
            (
                c.refused_heading_quality,
                c.no_fix,
                c.magnetic_heading,
                c.headings,
                c.no_heading
            ),
            (1, 1, 2, 0, 1),
            "{c:?}"
        );
        // Its quality allowed, the float yaw is taken.
        let mut f = Fed::new();
        f.cfg.accepted_avr_qualities = vec![2, 3];
        f.intake = Intake::new(&f.cfg);
        f.text(
            &nmea("PTNL,AVR,120000.00,+30.0000,Yaw,-0.6,Tilt,,,0.314,2,2.0,12"),
            0.0,
        );
        assert_eq!(f.sink.counters.headings, 1);
    }

    #[test]
    fn an_avr_heading_is_as_old_as_its_own_time() {
        let mut f = Fed::new();
        // Fed at once (a replay): the AVR's own time, 3 s before the fix, makes it stale.
        let avr = nmea("PTNL,AVR,115957.20,+30.0000,Yaw,-0.6,Tilt,,,0.314,3,2.0,12");
        let c = f.text(&(avr + &gga(&f.cfg, 43_200.2, 0.0, 0.0, 4)), 0.0);
        assert_eq!((c.headings, c.no_heading, c.fixes), (1, 1, 0), "{c:?}");
    }

    #[test]
    fn through_gpsd_the_relayed_heading_sentence_is_taken_and_its_att_passed_over() {
        let mut f = Fed::new();
        let gpsd = |f: &mut Fed, text: &str, now_s: f64| {
            f.intake.on_input(
                Input::Position,
                Carries::GpsdJson,
                text.as_bytes(),
                now_s,
                &mut f.sink,
            );
        };
        let (lat, lon, _) = f.intake.local.to_geodetic(0.0, 0.0, 0.0);
        let tpv = |t: &str| {
            format!(
                "{{\"class\":\"TPV\",\"mode\":3,\"time\":\"2026-06-01T12:00:{t}Z\",\"lat\":{lat},\"lon\":{lon}}}\r\n"
            )
        };
        // Before any relayed sentence, gpsd's ATT is the heading (a device gpsd reads in
        // binary has no other).
        gpsd(
            &mut f,
            &(String::from("{\"class\":\"ATT\",\"heading\":30.0}\r\n") + &tpv("00.200")),
            0.0,
        );
        assert_eq!((f.sink.counters.headings, f.sink.fixes.len()), (1, 1));
        // As gpsd 3.22 interleaves them: THS (which it never reports) relayed, the GGA relayed
        // too (its TPV is the fix), then an ATT of an HDT.
        let epoch = nmea("GPTHS,31.0,A")
            + &gga(&f.cfg, 43_200.4, 0.0, 0.0, 1)
            + &tpv("00.400")
            + "{\"class\":\"ATT\",\"heading\":31.0}\r\n";
        gpsd(&mut f, &epoch, 0.2);
        let c = f.sink.counters;
        assert_eq!((c.headings, c.fixes), (2, 2), "{c:?}");
        assert_eq!(c.other_sentences, 2, "the relayed GGA and the ATT: {c:?}");
        assert!((f.sink.fixes[1].measured.z - 59f64.to_radians()).abs() < 1e-9);
        // A relayed THS of mode V is no heading, as on a serial line.
        gpsd(&mut f, &nmea("GPTHS,31.0,V"), 0.3);
        assert_eq!(f.sink.counters.no_fix, 1);
    }

    #[test]
    fn fixes_without_a_heading_are_no_heading_to_the_watchdog_and_advised_once() {
        let mut f = Fed::new();
        for k in 0..15 {
            let now = 0.2 * f64::from(k);
            f.gga(43_200.0 + now, 0.0, 4, now);
            // Not NoFix: fixes arrive, a heading is what they lack.
            let want = (now > f.cfg.fix_timeout_s).then_some(SafeReason::NoHeading);
            assert_eq!(f.intake.silence(now), want, "{now}");
        }
        let advice = f.intake.take_heading_advice(&f.sink.counters).unwrap();
        assert!(
            advice.contains("--heading") && advice.contains("15 refused"),
            "{advice}"
        );
        assert_eq!(f.intake.take_heading_advice(&f.sink.counters), None);
        // The fixes stop too: no fix, then.
        assert_eq!(f.intake.silence(5.0), Some(SafeReason::NoFix));
    }

    #[test]
    fn a_link_of_nothing_but_garbage_is_said_once_and_good_sentences_after_it_too() {
        let mut f = Fed::new();
        // What a receiver at 4800 baud looks like read at 9600: a '$' and a line end now and
        // then, nothing that checks.
        let mut x = 0x2545_f491_4f6c_dd1du64;
        let garbage: Vec<u8> = (0..400)
            .map(|_| {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                match x % 40 {
                    0 => b'$',
                    1 => b'\n',
                    _ => (x >> 32) as u8,
                }
            })
            .collect();
        f.intake
            .on_input(Input::Position, Carries::Bytes, &garbage, 0.0, &mut f.sink);
        assert!(
            !f.intake.health[0].warned,
            "400 bytes are not yet a verdict"
        );
        f.intake
            .on_input(Input::Position, Carries::Bytes, &garbage, 0.5, &mut f.sink);
        let h = f.intake.health[0];
        assert!(h.warned && h.well_formed == 0 && h.bytes == 800, "{h:?}");
        assert!(f.sink.counters.malformed + f.sink.counters.bad_checksum > 0);
        f.text(&write_hdt("GP", 30.0), 1.0);
        assert!(!f.intake.health[0].warned, "a good sentence ends it");
    }

    #[test]
    fn a_heading_kept_against_the_rule_is_re_anchored_and_said() {
        let mut f = Fed::new();
        f.text(&write_hdt("GP", 90.0), 0.0);
        let runs = f.cfg.plausibility.resync_after;
        for k in 1..=runs {
            f.text(&write_hdt("GP", 270.0), 0.2 * f64::from(k));
        }
        // resync_after − 1 refused, the last believed: the heading's estimate restarts.
        assert_eq!(f.sink.counters.implausible_heading, u64::from(runs - 1));
        assert_eq!((f.sink.counters.resyncs, f.sink.reanchored), (1, 1));
    }

    #[test]
    fn a_captured_site_is_the_first_believed_fix_and_the_pose_there_the_target() {
        let mut cfg = ControllerConfig::default();
        cfg.site.capture = crate::config::SiteCapture::FirstFix;
        // Dunedin, 17 000 km from the configured site.
        let (lat, lon) = (-45.8775915, 170.5001248);
        let here = |t: f64, north_m: f64| {
            let (la, lo, _) = LocalFrame::new(lat, lon, 0.0).to_geodetic(0.0, north_m, 0.0);
            write_gga("GN", &GgaFields::fix(t, la, lo))
        };
        let mut f = Fed {
            intake: Intake::new(&cfg),
            sink: Collect::default(),
            cfg,
        };
        // No heading yet: not believed, so not captured.
        assert_eq!(f.text(&here(100.0, 0.0), 0.0).no_heading, 1);
        assert_eq!(f.sink.counters.site_captured, None);
        f.text(&(write_hdt("HE", 4.0) + &here(100.2, 0.0)), 0.2);
        assert_eq!(f.sink.counters.site_captured, Some([lat, lon]));
        // The target: where the platform is (the antenna's lever arm from G), heading 4°
        // compass = 86° from east.
        let target = f.sink.targets[0];
        assert_eq!(f.sink.fixes[0].measured, target);
        assert!((target.z - 86f64.to_radians()).abs() < 1e-12);
        // From now on the site check is about the captured site: 3 m north is steered, 20 km
        // is outside, and nothing is captured again.
        f.text(&(write_hdt("HE", 4.0) + &here(100.4, 3.0)), 0.4);
        assert_eq!(f.sink.fixes.len(), 2);
        assert!((f.sink.fixes[1].measured.y - target.y - 3.0).abs() < 1e-3);
        assert_eq!(f.text(&here(100.6, 20_000.0), 0.6).outside_site, 1);
        assert_eq!(f.sink.targets.len(), 1);
    }

    #[test]
    fn ths_modes_are_judged_like_rmcs() {
        let mut f = Fed::new();
        for (mode, refused) in [('A', 0), ('E', 1), ('M', 2), ('S', 3)] {
            let c = f.text(&protocol::nmea::write_ths("GP", 30.0, mode), 0.1);
            assert_eq!(c.refused_heading_quality, refused, "mode {mode}");
        }
        assert_eq!(f.sink.counters.headings, 1);
        // A list that takes dead reckoning takes E.
        let mut cfg = ControllerConfig::default();
        cfg.accepted_gga_qualities.push(6);
        let mut f = Fed {
            intake: Intake::new(&cfg),
            sink: Collect::default(),
            cfg,
        };
        f.text(&protocol::nmea::write_ths("GP", 30.0, 'E'), 0.1);
        assert_eq!(f.sink.counters.headings, 1);
    }
}
