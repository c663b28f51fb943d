//! Refusal warnings, rate-limited: the first refusal of each kind is said at once with its
//! detail (what was wrong with which sentence), later ones are only counted and said as one
//! line per kind every [`WARNING_PERIOD_S`]. Sans-IO: fed the shell's monotonic time, it
//! returns the lines; the control loop logs them.
//!
//! Why 10 s: a persistent fault repeats at the fix rate (a receiver stuck in dead reckoning
//! sends a refused GGA five times a second), so one line per kind per 10 s keeps the log
//! readable (≤ 0.1 line/s per kind instead of 5) while still telling within one watchdog-scale
//! interval that the fault goes on.

use std::fmt;

/// The period of the count lines, s.
pub const WARNING_PERIOD_S: f64 = 10.0;

/// Why a sentence or a fix was refused (each is also a counter of the same name).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refusal {
    /// A sentence with a wrong or missing checksum.
    BadChecksum,
    /// A sentence over the configured length.
    TooLong,
    /// A sentence or gpsd report that does not parse.
    Malformed,
    /// A fix of a quality not in `accepted_gga_qualities`.
    RefusedQuality,
    /// A `$PTNL,AVR` heading of a quality not in `accepted_avr_qualities`.
    RefusedHeadingQuality,
    /// A magnetic heading (HDG, HDM): the controller steers by a true one.
    MagneticHeading,
    /// A fix with no heading, or a stale one.
    NoHeading,
    /// A report of no fix, or a heading sentence with no valid heading.
    NoFix,
    /// A fix at or before the last one's time.
    DuplicateOrOldFix,
    /// A fix dated further after the last than the wall clock allows.
    FutureFix,
    /// A fix farther from the site than `site_radius_m`.
    OutsideSite,
    /// A fix outside the gate around the estimator's prediction.
    ImplausiblePosition,
    /// A heading that turned faster than the platform can.
    ImplausibleHeading,
    /// A jets' module answered `?AA` (an ADAM-4024 command it would not do).
    JetsRefused,
}

impl Refusal {
    const ALL: [Refusal; 14] = [
        Refusal::BadChecksum,
        Refusal::TooLong,
        Refusal::Malformed,
        Refusal::RefusedQuality,
        Refusal::RefusedHeadingQuality,
        Refusal::MagneticHeading,
        Refusal::NoHeading,
        Refusal::NoFix,
        Refusal::DuplicateOrOldFix,
        Refusal::FutureFix,
        Refusal::OutsideSite,
        Refusal::ImplausiblePosition,
        Refusal::ImplausibleHeading,
        Refusal::JetsRefused,
    ];

    /// The counter's name in the summary.
    pub fn name(self) -> &'static str {
        match self {
            Refusal::BadChecksum => "bad_checksum",
            Refusal::TooLong => "too_long",
            Refusal::Malformed => "malformed",
            Refusal::RefusedQuality => "refused_quality",
            Refusal::RefusedHeadingQuality => "refused_heading_quality",
            Refusal::MagneticHeading => "magnetic_heading",
            Refusal::NoHeading => "no_heading",
            Refusal::NoFix => "no_fix",
            Refusal::DuplicateOrOldFix => "duplicate_or_old_fix",
            Refusal::FutureFix => "future_fix",
            Refusal::OutsideSite => "outside_site",
            Refusal::ImplausiblePosition => "implausible_position",
            Refusal::ImplausibleHeading => "implausible_heading",
            Refusal::JetsRefused => "jets_refused",
        }
    }
}

impl fmt::Display for Refusal {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

#[derive(Debug, Clone, Copy, Default)]
struct KindState {
    warned: bool,
    /// Refusals since the last line said about this kind, and when that line was said.
    pending: u64,
    said_at_s: f64,
}

/// Rate-limits the refusals' log lines: the first of a kind at once, then a count per
/// period.
#[derive(Debug, Clone)]
pub struct RefusalLog {
    period_s: f64,
    kinds: [KindState; Refusal::ALL.len()],
}

impl Default for RefusalLog {
    fn default() -> Self {
        Self::new(WARNING_PERIOD_S)
    }
}

impl RefusalLog {
    /// A log saying each kind's count at most every `period_s`.
    pub fn new(period_s: f64) -> Self {
        Self {
            period_s,
            kinds: [KindState::default(); Refusal::ALL.len()],
        }
    }

    /// Notes one refusal at monotonic time `now_s`. Returns the line to log when this is the
    /// first of its kind (`detail` is only built then), or when a period has passed since the
    /// kind was last said (then the line is the count).
    pub fn note(
        &mut self,
        kind: Refusal,
        now_s: f64,
        detail: impl FnOnce() -> String,
    ) -> Option<String> {
        let k = &mut self.kinds[kind as usize];
        if !k.warned {
            k.warned = true;
            k.said_at_s = now_s;
            return Some(format!(
                "refused ({kind}): {}; further ones are counted, and said every {} s",
                detail(),
                self.period_s
            ));
        }
        k.pending += 1;
        Self::due(kind, k, now_s, self.period_s)
    }

    /// The count lines due at `now_s` for kinds that were refused again but not said since
    /// (call it periodically, so a fault that stops is still reported).
    pub fn flush(&mut self, now_s: f64) -> Vec<String> {
        let period = self.period_s;
        Refusal::ALL
            .iter()
            .zip(self.kinds.iter_mut())
            .filter_map(|(&kind, k)| Self::due(kind, k, now_s, period))
            .collect()
    }

    fn due(kind: Refusal, k: &mut KindState, now_s: f64, period_s: f64) -> Option<String> {
        if k.pending == 0 || now_s - k.said_at_s < period_s {
            return None;
        }
        let line = format!(
            "refused ({kind}): {} more in the last {:.0} s",
            k.pending,
            now_s - k.said_at_s
        );
        k.pending = 0;
        k.said_at_s = now_s;
        Some(line)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_of_each_kind_is_said_then_one_count_per_period() {
        let mut log = RefusalLog::new(10.0);
        let mut lines = vec![];
        // 5 Hz of bad checksums for 25 s, and one old fix at 3 s.
        for k in 0..125 {
            let t = 0.2 * k as f64;
            lines.extend(log.note(Refusal::BadChecksum, t, || format!("line {k}")));
            if k == 15 {
                lines.extend(log.note(Refusal::DuplicateOrOldFix, t, || "t = 3 s".into()));
            }
            lines.extend(log.flush(t));
        }
        assert_eq!(lines.len(), 4, "{lines:#?}");
        assert!(lines[0].contains("bad_checksum") && lines[0].contains("line 0"));
        assert!(lines[1].contains("duplicate_or_old_fix") && lines[1].contains("t = 3 s"));
        assert!(
            lines[2].contains("50 more in the last 10 s"),
            "{}",
            lines[2]
        );
        assert!(
            lines[3].contains("50 more in the last 10 s"),
            "{}",
            lines[3]
        );
        // The fault stops: what was pending is still said once its period is up.
        assert!(log.flush(29.9).is_empty());
        let last = log.flush(30.0);
        assert_eq!(last.len(), 1);
        assert!(last[0].contains("24 more"), "{}", last[0]);
        assert!(log.flush(100.0).is_empty());
    }

    #[test]
    fn the_detail_is_built_only_for_the_first() {
        let mut log = RefusalLog::default();
        let mut built = 0;
        for k in 0..100 {
            log.note(Refusal::Malformed, k as f64 * 0.01, || {
                built += 1;
                String::new()
            });
        }
        assert_eq!(built, 1);
    }
}
