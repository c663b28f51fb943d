//! The controller's part of a run's MCAP log (see `record::mcap_log`): every line as it was
//! received, every fix's estimate, demand and allocation with the fix itself for the Map
//! panel, and every command as it was written, in the order they happened, from the loop's
//! [`Event`]s (so however many sentences one read carries).
//!
//! Log times are the receivers' own UTC, so the controller's log and the plant's share one
//! timeline (the plant dates its messages by its scenario's date, and that date is what its
//! RMCs say), and a replayed log shows in Foxglove on the day it was recorded. Each message has
//! its own time:
//!
//! - a GGA, an RMC or a gpsd TPV its own time of day; a fix, and the command answering it, the
//!   fix's;
//! - a line carrying no time (HDT, GSV, line noise) that of the next one that does, as the
//!   intake pairs an HDT with the GGA after it;
//! - a safe-state command, which answers no fix, the last time known moved on by the
//!   monotonic clock since.
//!
//! The date is the last one a line said (RMC's field 9, the date of a TPV's ISO time), the
//! day rolling on at midnight. Before the first date, messages wait (at most [`MAX_WAITING`])
//! and are then dated from it: a receiver that writes GGA before RMC logs its first GGA on the
//! RMC's date, never on 1970-01-01. The first date rather than the wall clock, because the
//! receiver's date is the one its times of day belong to (a replay of a 2011 log is dated
//! 2011, and the lines before its first RMC sit seconds before it, not on today's date). Only
//! when no date comes within [`MAX_WAITING`] messages (a GGA-only receiver), or by the end,
//! does the log fall back to its [`LogStart`]: the wall clock's UTC date and time at the
//! controller's start (given by the shell; the in-process rig gives the scenario's start, the
//! plant's own clock), the receivers' times of day read on the day within 12 h of it; a date
//! a line says later is taken from then on.

use std::collections::VecDeque;
use std::path::Path;

use protocol::frame::FLAG_SAFE_STATE;
use protocol::jets::JetsFormat;
use protocol::nmea::Date;
use record::mcap_log::{
    ALERTS, COMMAND_SENT, CONTROLLER, GPS_RECEIVED, GPS_RECEIVED_FIX, McapLog, McapLogError,
    location_fix,
};

use crate::control_loop::Event;
use crate::intake::ReceiverTime;

/// Most messages held waiting for a date or a time (each at most a line of
/// `max_sentence_chars`, or a gpsd report, with what the loop made of it): a bound, not a
/// leak. 1024 is a minute of a 1 Hz receiver's sentences; receivers that send RMC say the date
/// in their first epoch (the recordings in `fixtures/gps-noise` and `fixtures/replays` within
/// their first dozen lines; the Trimble one, GGA-only, never).
pub const MAX_WAITING: usize = 1024;

/// What a log's times fall back to before any line dates them: a UTC date and time of day, at
/// monotonic time 0 of the events.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LogStart {
    /// The UTC date.
    pub date: Date,
    /// The UTC time of day, s.
    pub time_of_day_s: f64,
}

impl LogStart {
    /// The start at Unix nanoseconds `ns` (the wall clock's reading).
    pub fn at_unix_ns(ns: u64) -> Self {
        let s = ns / 1_000_000_000;
        Self {
            date: Date::from_unix_days(i64::try_from(s / 86_400).unwrap_or(i64::MAX)),
            time_of_day_s: (s % 86_400) as f64 + (ns % 1_000_000_000) as f64 / 1e9,
        }
    }
}

/// When a message happened, as far as its event says.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Stamp {
    /// The receiver's time it carries.
    At(ReceiverTime),
    /// None of its own: that of the next message that has one.
    Next,
    /// None of its own and none to wait for: the last time known, moved on by the monotonic
    /// clock since, and never before the message before it (which it came after: a line dated
    /// by the fix after it can be later than the last time known).
    Since,
}

/// The last time dated: what the next undated time of day is read against.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Anchor {
    date: Date,
    time_of_day_s: f64,
    now_s: f64,
}

impl Anchor {
    /// Unix ns of `t` on the anchor's calendar (the day within 12 h of it, or `t`'s own date),
    /// and the anchor `t` makes.
    fn date(&self, t: ReceiverTime, now_s: f64) -> (u64, Anchor) {
        let date = t.date.unwrap_or_else(|| {
            let dt = t.time_of_day_s - self.time_of_day_s;
            match dt {
                _ if dt > 43_200.0 => self.date.plus_days(-1),
                _ if dt < -43_200.0 => self.date.plus_days(1),
                _ => self.date,
            }
        });
        let anchor = Anchor {
            date,
            time_of_day_s: t.time_of_day_s,
            now_s,
        };
        (date.unix_ns(t.time_of_day_s), anchor)
    }

    /// Unix ns at monotonic time `now_s`.
    fn since(&self, now_s: f64) -> u64 {
        self.date.unix_ns(self.time_of_day_s + (now_s - self.now_s))
    }
}

/// Dates a stream of messages by [`Stamp`]s, in order (sans-IO: no clock of its own). Holds
/// at most [`MAX_WAITING`] messages.
#[derive(Debug)]
pub struct LogClock<T> {
    waiting: VecDeque<(Stamp, f64, T)>,
    anchor: Option<Anchor>,
    start: LogStart,
    /// The time given to the last message out (0 before any).
    last_ns: u64,
}

impl<T> LogClock<T> {
    /// A clock that falls back to `start` (see the module's documentation).
    pub fn new(start: LogStart) -> Self {
        Self {
            waiting: VecDeque::new(),
            anchor: None,
            start,
            last_ns: 0,
        }
    }

    /// Takes `item`, stamped `stamp` at monotonic time `now_s`; appends to `out` every message
    /// now dated (Unix ns), in the order pushed.
    pub fn push(&mut self, stamp: Stamp, now_s: f64, item: T, out: &mut Vec<(u64, T)>) {
        self.waiting.push_back((stamp, now_s, item));
        self.release(false, out);
    }

    /// The end: dates what still waits (by the last time known, or by the start).
    pub fn finish(&mut self, out: &mut Vec<(u64, T)>) {
        self.release(true, out);
    }

    fn release(&mut self, all: bool, out: &mut Vec<(u64, T)>) {
        let full = all || self.waiting.len() >= MAX_WAITING;
        let anchor = match self.anchor {
            Some(a) => a,
            None => {
                let first_date = self.waiting.iter().find_map(|(s, now_s, _)| match s {
                    Stamp::At(t) => t.date.map(|date| Anchor {
                        date,
                        time_of_day_s: t.time_of_day_s,
                        now_s: *now_s,
                    }),
                    _ => None,
                });
                match first_date {
                    Some(a) => a,
                    None if full => Anchor {
                        date: self.start.date,
                        time_of_day_s: self.start.time_of_day_s,
                        now_s: 0.0,
                    },
                    None => return,
                }
            }
        };
        let mut anchor = anchor;
        while let Some((stamp, now_s, _)) = self.waiting.front() {
            let ns = match *stamp {
                Stamp::At(t) => {
                    let (ns, next) = anchor.date(t, *now_s);
                    anchor = next;
                    ns
                }
                Stamp::Since => anchor.since(*now_s).max(self.last_ns),
                Stamp::Next => {
                    let next = self.waiting.iter().find_map(|(s, now_s, _)| match s {
                        Stamp::At(t) => Some((*t, *now_s)),
                        _ => None,
                    });
                    match next {
                        Some((t, at_s)) => anchor.date(t, at_s).0,
                        None if full => anchor.since(*now_s),
                        None => break,
                    }
                }
            };
            if let Some((_, _, item)) = self.waiting.pop_front() {
                self.last_ns = ns;
                out.push((ns, item));
            }
        }
        self.anchor = Some(anchor);
    }
}

/// The stamp of a loop's event: a line's own time or the next's, a fix's and its command's
/// time, a safe-state command's monotonic time.
pub fn stamp(event: &Event) -> (Stamp, f64) {
    let at = |time_of_day_s| {
        Stamp::At(ReceiverTime {
            time_of_day_s,
            date: None,
        })
    };
    match event {
        Event::Received { time, now_s, .. } => (time.map_or(Stamp::Next, Stamp::At), *now_s),
        Event::Fix {
            time_of_day_s,
            now_s,
            ..
        } => (at(*time_of_day_s), *now_s),
        Event::Command {
            time_of_day_s,
            now_s,
            ..
        } => (time_of_day_s.map_or(Stamp::Since, at), *now_s),
        // Sent now, whatever time of change it carries: a repeat is logged when it went out.
        Event::Alert { now_s, .. } => (Stamp::Since, *now_s),
    }
}

/// The controller's MCAP run log: the lines received, each fix's internals and each command
/// sent, on the receivers' UTC clock.
pub struct ControllerLog {
    log: McapLog,
    clock: LogClock<Event>,
    dated: Vec<(u64, Event)>,
    adam: bool,
}

impl ControllerLog {
    /// Creates the log file at `path`; its times fall back to `start` (see the module's
    /// documentation); `jets` says how the commands' wire bytes read (ADAM-4024's and TRC's as text,
    /// frames in hex).
    pub fn create(path: &Path, start: LogStart, jets: JetsFormat) -> Result<Self, McapLogError> {
        Ok(Self {
            log: McapLog::create(path)?,
            clock: LogClock::new(start),
            dated: Vec::new(),
            adam: matches!(jets, JetsFormat::Adam4024 | JetsFormat::Trc),
        })
    }

    /// Logs one of the loop's events (once its time is known: see the module's
    /// documentation).
    pub fn on_event(&mut self, event: Event) -> Result<(), McapLogError> {
        let (s, now_s) = stamp(&event);
        self.clock.push(s, now_s, event, &mut self.dated);
        self.write_dated()
    }

    fn write_dated(&mut self) -> Result<(), McapLogError> {
        let mut result = Ok(());
        for (t, event) in self.dated.drain(..) {
            if result.is_ok() {
                result = write(&mut self.log, self.adam, t, &event);
            }
        }
        result
    }

    /// Dates and writes what still waits, writes the log's summary and closes it; returns the
    /// messages written.
    pub fn finish(mut self) -> Result<u64, McapLogError> {
        self.clock.finish(&mut self.dated);
        self.write_dated()?;
        self.log.finish()
    }
}

/// Writes `event`'s messages at `t` (Unix ns).
fn write(log: &mut McapLog, adam: bool, t: u64, event: &Event) -> Result<(), McapLogError> {
    match event {
        Event::Received { text, .. } => {
            log.write(&GPS_RECEIVED, t, &serde_json::json!({ "text": text }))
        }
        Event::Alert { text, .. } => {
            let alr = match protocol::nmea::parse_sentence(text.as_bytes()) {
                Ok(protocol::nmea::Sentence::Alr { alr, .. }) => Some(alr),
                _ => None,
            };
            log.write(
                &ALERTS,
                t,
                &serde_json::json!({
                    "alarm": alr.map(|a| a.alarm),
                    "active": alr.map(|a| a.active),
                    "acknowledged": alr.map(|a| a.acknowledged),
                    "description": alr.map(|a| a.text),
                    "changed_time_of_day_s": alr.and_then(|a| a.time).map(|t| t.0),
                    "text": text,
                }),
            )
        }
        Event::Fix { record: r, .. } => {
            let a = &r.allocation;
            log.write(
                &CONTROLLER,
                t,
                &serde_json::json!({
                    "fix_time_s": r.fix_time_s,
                    "measured": r.measured.as_slice(),
                    "filtered": r.filtered.as_slice(),
                    "rate": r.rate.as_slice(),
                    "demanded": a.demanded.as_slice(),
                    "achieved": a.achieved.as_slice(),
                    "scale": a.scale,
                }),
            )?;
            log.write(
                &GPS_RECEIVED_FIX,
                t,
                // The altitude the receiver gave (GGA's, above mean sea level); 0 from one that gives
                // none (RMC).
                &location_fix(
                    t,
                    "antenna",
                    r.lat_deg,
                    r.lon_deg,
                    r.altitude_m.unwrap_or(0.0),
                    None,
                ),
            )
        }
        Event::Command { frame: f, wire, .. } => {
            let text = if adam {
                String::from_utf8_lossy(wire).into_owned()
            } else {
                wire.iter().map(|b| format!("{b:02x}")).collect()
            };
            log.write(
                &COMMAND_SENT,
                t,
                &serde_json::json!({
                    "seq": f.seq,
                    "fix_time_ms": f.fix_time_ms,
                    "safe_state": f.flags & FLAG_SAFE_STATE != 0,
                    "thrust_n": f.thrust_n,
                    "azimuth_rad": f.azimuth_rad,
                    "wire": text,
                }),
            )
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn date(year: u16, month: u8, day: u8) -> Date {
        Date { year, month, day }
    }

    fn at(time_of_day_s: f64, date: Option<Date>) -> Stamp {
        Stamp::At(ReceiverTime {
            time_of_day_s,
            date,
        })
    }

    /// 1999-12-31 00:00 at monotonic 0: a start no test's receiver says.
    const START: LogStart = LogStart {
        date: Date {
            year: 1999,
            month: 12,
            day: 31,
        },
        time_of_day_s: 0.0,
    };

    #[test]
    fn lines_before_the_first_date_wait_for_it_and_take_it() {
        let mut c = LogClock::new(START);
        let mut out = Vec::new();
        // One epoch as the plant writes it: HDT, GGA (its fix and command), then RMC.
        c.push(Stamp::Next, 0.0, "HDT", &mut out);
        c.push(at(43_200.2, None), 0.0, "GGA", &mut out);
        c.push(at(43_200.2, None), 0.0, "fix", &mut out);
        c.push(at(43_200.2, None), 0.0, "command", &mut out);
        assert!(out.is_empty(), "nothing dated before a date: {out:?}");
        let june = date(2026, 6, 1);
        c.push(at(43_200.2, Some(june)), 0.0, "RMC", &mut out);
        let t = june.unix_ns(43_200.2);
        let want: Vec<(u64, &str)> = ["HDT", "GGA", "fix", "command", "RMC"]
            .into_iter()
            .map(|s| (t, s))
            .collect();
        assert_eq!(out, want);
        // Dated from then on: the next GGA at once, an HDT when the GGA after it comes.
        out.clear();
        c.push(Stamp::Next, 0.1, "HDT", &mut out);
        assert!(out.is_empty());
        c.push(at(43_200.4, None), 0.1, "GGA", &mut out);
        let t = june.unix_ns(43_200.4);
        assert_eq!(out, vec![(t, "HDT"), (t, "GGA")]);
        // The safe state's command: the last time, moved on by the monotonic clock.
        out.clear();
        c.push(Stamp::Since, 2.6, "safe", &mut out);
        assert_eq!(out, vec![(june.unix_ns(43_202.9), "safe")]);
    }

    #[test]
    fn a_safe_state_command_after_a_line_waiting_for_the_next_fix_is_not_dated_before_it() {
        let mut c = LogClock::new(START);
        let mut out = Vec::new();
        let june = date(2026, 6, 1);
        c.push(at(43_200.4, Some(june)), 0.1, "RMC", &mut out);
        // A PASHR read 50 ms later waits for the GGA after it; the watchdog's command 10 ms
        // after that would be 43 200.47 by the monotonic clock, before the PASHR's 43 200.6.
        c.push(Stamp::Next, 0.15, "PASHR", &mut out);
        c.push(Stamp::Since, 0.17, "safe", &mut out);
        c.push(at(43_200.6, None), 0.3, "GGA", &mut out);
        let t = june.unix_ns(43_200.6);
        assert_eq!(
            out,
            vec![
                (june.unix_ns(43_200.4), "RMC"),
                (t, "PASHR"),
                (t, "safe"),
                (t, "GGA")
            ]
        );
        // With nothing waiting before it, the monotonic clock's time.
        out.clear();
        c.push(Stamp::Since, 2.3, "safe", &mut out);
        assert_eq!(out, vec![(june.unix_ns(43_202.6), "safe")]);
    }

    #[test]
    fn the_day_rolls_on_at_midnight_without_a_new_date() {
        let mut c = LogClock::new(START);
        let mut out = Vec::new();
        let eve = date(2024, 12, 31);
        c.push(at(86_399.0, Some(eve)), 0.0, "RMC", &mut out);
        c.push(at(1.0, None), 2.0, "GGA", &mut out);
        // ...and a step back across midnight is the day before again.
        c.push(at(86_399.5, None), 2.1, "GGA", &mut out);
        let new_year = date(2025, 1, 1).unix_ns(1.0);
        assert_eq!(
            out,
            vec![
                (eve.unix_ns(86_399.0), "RMC"),
                (new_year, "GGA"),
                (eve.unix_ns(86_399.5), "GGA")
            ]
        );
        assert_eq!(new_year - eve.unix_ns(86_399.0), 2_000_000_000);
    }

    #[test]
    fn without_a_date_the_log_falls_back_to_its_start_and_holds_no_more_than_max_waiting() {
        let mut c = LogClock::new(START);
        let mut out = Vec::new();
        // A GGA-only receiver: nothing is dated until MAX_WAITING wait, then all of them.
        for k in 0..MAX_WAITING - 1 {
            c.push(at(3_600.0 + k as f64, None), k as f64, k, &mut out);
        }
        assert!(out.is_empty());
        c.push(Stamp::Next, 2_000.0, MAX_WAITING - 1, &mut out);
        assert_eq!(out.len(), MAX_WAITING);
        // On the start's date (the day within 12 h of its time): 1999-12-31 01:00 onwards;
        // the untimed last one at the last time.
        let day = START.date;
        assert_eq!(out[0], (day.unix_ns(3_600.0), 0));
        let last_gga = day.unix_ns(3_600.0 + (MAX_WAITING - 2) as f64);
        assert_eq!(out[MAX_WAITING - 2].0, last_gga);
        let moved_on = 2_000.0 - (MAX_WAITING - 2) as f64;
        assert_eq!(
            out[MAX_WAITING - 1].0,
            day.unix_ns(3_600.0 + (MAX_WAITING - 2) as f64 + moved_on)
        );
        // A date said later is taken from then on.
        out.clear();
        let d = date(2026, 6, 1);
        c.push(at(7_200.0, Some(d)), 2_001.0, 0, &mut out);
        assert_eq!(out, vec![(d.unix_ns(7_200.0), 0)]);
    }

    #[test]
    fn the_end_dates_what_waits_and_a_log_with_no_time_at_all_is_on_its_start() {
        let mut c = LogClock::new(START);
        let mut out = Vec::new();
        c.push(Stamp::Next, 1.5, "HDT", &mut out);
        c.push(Stamp::Since, 2.5, "safe", &mut out);
        assert!(out.is_empty());
        c.finish(&mut out);
        assert_eq!(
            out,
            vec![
                (START.date.unix_ns(1.5), "HDT"),
                (START.date.unix_ns(2.5), "safe")
            ]
        );
    }

    #[test]
    fn a_start_reads_off_unix_time() {
        // 2026-06-01 12:00:00.25 UTC.
        let s = LogStart::at_unix_ns(1_780_315_200_250_000_000);
        assert_eq!(s.date, date(2026, 6, 1));
        assert!((s.time_of_day_s - 43_200.25).abs() < 1e-9);
    }
}
