//! A log's own timing (sans-IO): splits a recorded byte stream into lines and says when each
//! is due, from the times its GGA and RMC sentences carry, so a replay runs at `rate` × the
//! receiver's pace (through midnight), or at once with rate 0. The shell sleeps; this decides.
//!
//! What a log holds besides sentences is passed through as it is (binary receiver protocols,
//! other talkers), except gpsd's `#` comment lines, which no receiver wrote. A jump in the
//! log's time of more than [`MAX_WAIT_S`] (a log spliced from two sessions, a receiver reset) or
//! backwards is replayed without waiting, and counted.
//!
//! Each line also carries the log's own clock ([`LineTime::log_s`]): the receivers' time
//! elapsed since the first timed sentence, every forward step counted however long (a gap of
//! minutes is minutes) and steps back held. That is the clock a reader judges the replayed
//! fixes' times by: a replay outruns the wall clock by design (rate 0, or any rate over 1), and
//! judged by the wall clock its fixes would all look early.

use protocol::nmea::{DayClock, Sentence, parse_sentence_with_limit};

/// Longest line kept; longer ones (a binary blob without a newline) are dropped, counted.
pub const MAX_REPLAY_LINE_BYTES: usize = 4096;
/// The longest wait between two timed sentences honoured, s.
pub const MAX_WAIT_S: f64 = 60.0;

/// What a replay has passed on, skipped and dropped so far (logged at the log's end).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct ReplayStats {
    /// Lines passed on (everything but comments and overlong lines), timed or not.
    pub lines: u64,
    /// Of those, GGA and RMC sentences with a good checksum and a time: the ones that set the
    /// pace.
    pub timed: u64,
    /// gpsd `#` comment lines, dropped (no receiver wrote them).
    pub comments: u64,
    /// Lines dropped for reaching [`MAX_REPLAY_LINE_BYTES`] without a line feed.
    pub overlong: u64,
    /// Steps of the log's time backwards or of more than [`MAX_WAIT_S`], replayed without
    /// waiting.
    pub jumps: u64,
}

/// When a replayed line is due, and what the log's clock says at it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LineTime {
    /// Seconds after the replay's start at which the line is to be delivered (never
    /// decreasing; 0 throughout at rate 0).
    pub due_s: f64,
    /// The log's clock at the line: the receivers' time elapsed since the log's first timed
    /// sentence (GGA or RMC), s, gaps of any length counted, never decreasing; 0 before the
    /// first. A line without a time (HDT) carries the clock of the last timed one.
    pub log_s: f64,
}

/// A log's replay pacing: bytes in, lines out with the time each is due.
#[derive(Debug, Clone)]
pub struct LogReplay {
    rate: f64,
    line: Vec<u8>,
    overlong: bool,
    day: DayClock,
    last_time_s: Option<f64>,
    /// Log time elapsed since the first timed sentence, jumps left out (what pacing waits for).
    elapsed_s: f64,
    /// Log time elapsed since the first timed sentence, forward jumps in (the log's clock).
    log_s: f64,
    /// Counts since the replay began.
    pub stats: ReplayStats,
}

impl LogReplay {
    /// `rate`: 1 the log's own pace, 2 twice as fast, 0 as fast as possible.
    pub fn new(rate: f64) -> Self {
        Self {
            rate: if rate.is_finite() && rate > 0.0 {
                rate
            } else {
                0.0
            },
            line: Vec::with_capacity(256),
            overlong: false,
            day: DayClock::default(),
            last_time_s: None,
            elapsed_s: 0.0,
            log_s: 0.0,
            stats: ReplayStats::default(),
        }
    }

    /// Feeds bytes; calls `on_line` with each complete line (its line end kept) and its
    /// [`LineTime`].
    pub fn push(&mut self, bytes: &[u8], mut on_line: impl FnMut(&[u8], LineTime)) {
        for &b in bytes {
            if self.overlong {
                if b == b'\n' {
                    self.overlong = false;
                }
                continue;
            }
            self.line.push(b);
            if b == b'\n' {
                self.emit(&mut on_line);
            } else if self.line.len() >= MAX_REPLAY_LINE_BYTES {
                self.line.clear();
                self.overlong = true;
                self.stats.overlong += 1;
            }
        }
    }

    /// The end of the log: a last line without a line end (a file's missing final newline)
    /// is delivered too, with CRLF, so a reader's framer takes it.
    pub fn finish(&mut self, mut on_line: impl FnMut(&[u8], LineTime)) {
        if !self.line.is_empty() && !self.overlong {
            self.line.extend_from_slice(b"\r\n");
            self.emit(&mut on_line);
        }
    }

    fn emit(&mut self, on_line: &mut impl FnMut(&[u8], LineTime)) {
        let line = std::mem::take(&mut self.line);
        if line.first() == Some(&b'#') {
            self.stats.comments += 1;
        } else {
            self.stats.lines += 1;
            if let Some(tod) = sentence_time(&line) {
                self.on_time(tod);
            }
            let due = if self.rate > 0.0 {
                self.elapsed_s / self.rate
            } else {
                0.0
            };
            on_line(
                &line,
                LineTime {
                    due_s: due,
                    log_s: self.log_s,
                },
            );
        }
        self.line = line;
        self.line.clear();
    }

    fn on_time(&mut self, time_of_day_s: f64) {
        self.stats.timed += 1;
        let t = self.day.unwrap(time_of_day_s);
        if let Some(last) = self.last_time_s {
            let dt = t - last;
            if (0.0..=MAX_WAIT_S).contains(&dt) {
                self.elapsed_s += dt;
            } else {
                self.stats.jumps += 1;
            }
            // A step back (a receiver reset, a spliced log) holds the clock; it never runs
            // backwards, or everything timed by it would be judged twice.
            if dt > 0.0 {
                self.log_s += dt;
            }
        }
        self.last_time_s = Some(t);
    }
}

/// The UTC time of day a GGA or RMC line carries (checksum checked).
fn sentence_time(line: &[u8]) -> Option<f64> {
    let end = line
        .iter()
        .rposition(|b| !b.is_ascii_whitespace())
        .map_or(0, |i| i + 1);
    let start = line.iter().position(|&b| b == b'$')?;
    match parse_sentence_with_limit(&line[start..end], 1024).ok()? {
        Sentence::Gga { gga, .. } => gga.time.map(|t| t.0),
        Sentence::Rmc { rmc, .. } => rmc.time.map(|t| t.0),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::nmea::{GgaFields, write_gga, write_hdt};

    fn gga(t: f64) -> String {
        write_gga("GP", &GgaFields::fix(t, 36.62, 21.58))
    }

    fn replay(log: &str, rate: f64, chunk: usize) -> (Vec<(String, f64)>, ReplayStats) {
        let (out, stats) = replay_timed(log, rate, chunk);
        (out.into_iter().map(|(l, t)| (l, t.due_s)).collect(), stats)
    }

    fn replay_timed(log: &str, rate: f64, chunk: usize) -> (Vec<(String, LineTime)>, ReplayStats) {
        let mut r = LogReplay::new(rate);
        let mut out = vec![];
        for c in log.as_bytes().chunks(chunk) {
            r.push(c, |l, t| {
                out.push((String::from_utf8_lossy(l).into_owned(), t))
            });
        }
        r.finish(|l, t| out.push((String::from_utf8_lossy(l).into_owned(), t)));
        (out, r.stats)
    }

    #[test]
    fn the_logs_clock_counts_every_gap_at_any_rate_and_never_runs_back() {
        // A 5-minute outage, a step back of 100 s, then on: the pacing skips the outage, the
        // clock counts it, and holds over the step back.
        let mut log = gga(1000.0);
        log.push_str(&write_hdt("GP", 10.0));
        for t in [1001.0, 1301.0, 1201.0, 1202.0] {
            log.push_str(&gga(t));
        }
        for rate in [0.0, 1.0, 50.0] {
            let (out, _) = replay_timed(&log, rate, 5);
            let clock: Vec<f64> = out.iter().map(|o| o.1.log_s).collect();
            assert_eq!(clock, [0.0, 0.0, 1.0, 301.0, 301.0, 302.0], "rate {rate}");
            let due: Vec<f64> = out.iter().map(|o| o.1.due_s).collect();
            let want = if rate > 0.0 { 2.0 / rate } else { 0.0 };
            assert!((due[5] - want).abs() < 1e-9, "{due:?}");
        }
    }

    #[test]
    fn lines_are_due_at_the_logs_own_pace_through_midnight() {
        let mut log = String::from("# gpsd test log header\n");
        for t in [86_399.6, 86_399.8, 0.0, 0.2] {
            log.push_str(&write_hdt("GP", 10.0));
            log.push_str(&gga(t));
        }
        for (rate, chunk) in [(1.0, 7), (2.0, 4096)] {
            let (out, stats) = replay(&log, rate, chunk);
            assert_eq!(out.len(), 8);
            let dues: Vec<f64> = out.iter().map(|o| o.1).collect();
            let want = [0.0, 0.0, 0.0, 0.2, 0.2, 0.4, 0.4, 0.6];
            for (d, w) in dues.iter().zip(want) {
                assert!((d - w / rate).abs() < 1e-6, "{dues:?} at rate {rate}");
            }
            assert!(out.iter().all(|o| o.0.ends_with("\r\n")), "line ends kept");
            assert_eq!((stats.comments, stats.timed, stats.jumps), (1, 4, 0));
        }
        let (out, _) = replay(&log, 0.0, 3);
        assert!(out.iter().all(|o| o.1 == 0.0));
    }

    #[test]
    fn jumps_and_steps_back_are_not_waited_for_and_overlong_lines_are_dropped() {
        let mut log = gga(100.0);
        log.push_str(&gga(3700.0));
        log.push_str(&gga(3600.0));
        log.push_str(&gga(3600.2));
        log.push_str(&"x".repeat(10_000));
        log.push('\n');
        log.push_str(&gga(3600.4));
        log.push_str("$GPHDT,12.0,T*hh-no-newline");
        let (out, stats) = replay(&log, 1.0, 1000);
        let dues: Vec<f64> = out.iter().map(|o| o.1).collect();
        assert_eq!(out.len(), 6, "{out:?}");
        assert!(
            dues.windows(2).all(|w| w[1] >= w[0]) && (dues[4] - 0.4).abs() < 1e-9,
            "{dues:?}"
        );
        assert_eq!((stats.jumps, stats.overlong), (2, 1));
        assert_eq!(out[5].0, "$GPHDT,12.0,T*hh-no-newline\r\n");
    }
}
