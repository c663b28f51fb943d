//! When refused reports become the new truth, and what gives a second writer away. A run of
//! refusals by one plausibility check (a fix's time, its position, a heading) may mean the
//! world changed (the receiver's clock jumped, the platform moved while fixes were away, the
//! antennas were swapped); it may also be a liar. A liar can write many sentences in a
//! moment, with any times in them; it cannot make the moment longer. So a run is believed
//! only once its reports agree among themselves, number [`Plausibility::resync_after`], cover
//! [`Plausibility::resync_after_s`] of the receivers' clock, *and* arrived over at least half
//! of that on the clock they arrived by (scaled by how fast believed fixes arrive: the
//! monotonic clock in real time, far faster in lockstep; a replay's clock is the log's). A
//! burst inside one fix interval cannot pass the last test at any fix rate (see
//! [`ARRIVAL_FRACTION`]). A believed fix ends the run: a second writer interleaved with the
//! real receiver never builds one, and a run of agreeing refusals ended by a believed fix, again
//! and again, is two position streams on one input ([`Interleaving`]).
//!
//! Sans-IO: fed each report's values and times by the intake.
//!
//! [`Plausibility::resync_after`]: crate::config::Plausibility::resync_after
//! [`Plausibility::resync_after_s`]: crate::config::Plausibility::resync_after_s

/// A run is believed once it arrived over at least this fraction of the receivers' time it
/// covers (in believed-fix pace). 0.5: a run covers at least `resync_after` (≥ 5) fix intervals,
/// so it must have arrived over ≥ 2.5 intervals, while a burst written inside one fix interval
/// arrives within that interval (plus the one interval a run's last report stands for: two),
/// at any fix rate. A real receiver's run arrives at its own pace (fraction 1), jitter of
/// half of it allowed.
pub const ARRIVAL_FRACTION: f64 = 0.5;

/// Believed fixes whose arrival pace is remembered: 9 (the median of nine shrugs off a stalled
/// reader's backlog or a scheduler hiccup in four of them).
const PACE_WINDOW: usize = 9;

/// A report arriving sooner than this fraction of a fix interval (in pace) after the last
/// report with another time is early: a receiver does not report faster than its rate.
/// 0.5: half an interval of jitter is a late and an early report, not a second stream.
pub const EARLY_FRACTION: f64 = 0.5;

/// Interruptions of an agreeing run by a believed fix that make two streams: 3 within
/// [`INTERLEAVING_WINDOW_S`]. A real receiver's refusals (an outlier, multipath) do not agree
/// with one another, and one world change ends in a run believed, not interrupted; three
/// agreeing runs each cut by the real receiver is a second writer.
pub const INTERLEAVING_RUNS: usize = 3;

/// The receivers' time over which those interruptions are counted, s: 30 (150 fixes at 5 Hz,
/// 30 at 1 Hz); an episode ends after as long without one.
pub const INTERLEAVING_WINDOW_S: f64 = 30.0;

/// A refused report's place in the run that may be believed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Report {
    /// What the check judged (a position's east and north in {I}, m; a time, s; a heading, rad).
    pub value: [f64; 2],
    /// The receivers' time it stands for, s.
    pub receiver_s: f64,
    /// When it arrived (the shell's clock, or the log's in a replay), s.
    pub arrival_s: f64,
}

/// Refusals of one check in a row that agree with one another.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CandidateRun {
    count: u32,
    first: Option<Report>,
    last: Option<Report>,
}

/// What a refused report did to its run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Judged {
    /// Still refused; the run goes on (or starts again from this report).
    Refused,
    /// The run is believed: the report is taken as the new truth, the run starts again.
    Believed,
}

impl CandidateRun {
    /// The last refused report of the run, which the next must agree with.
    pub fn last(&self) -> Option<&Report> {
        self.last.as_ref()
    }

    /// Refused reports in the run.
    pub fn count(&self) -> u32 {
        self.count
    }

    /// Takes one more refused report. `agrees`: whether it agrees with [`Self::last`] (the
    /// caller's check); one that does not starts the run again from itself. Believed when the
    /// run has `min_count` reports, covers `min_span_s` of the receivers' clock (each report
    /// standing for one `interval_s`) and arrived over [`ARRIVAL_FRACTION`] of that at `pace`
    /// (arrival seconds per receiver second of believed fixes).
    pub fn refused(
        &mut self,
        report: Report,
        agrees: bool,
        min_count: u32,
        min_span_s: f64,
        interval_s: f64,
        pace: f64,
    ) -> Judged {
        if !agrees || self.first.is_none() {
            self.count = 0;
            self.first = Some(report);
        }
        self.count += 1;
        self.last = Some(report);
        let first = self.first.unwrap_or(report);
        let covered_s = report.receiver_s - first.receiver_s + interval_s;
        let arrived_s = report.arrival_s - first.arrival_s + interval_s * pace;
        // A hair under, so five reports 0.2 s apart cover 1 s whatever the rounding.
        let long_enough = covered_s >= min_span_s * (1.0 - 1e-9);
        let paced = arrived_s >= ARRIVAL_FRACTION * covered_s * pace;
        if self.count >= min_count && long_enough && paced {
            *self = Self::default();
            Judged::Believed
        } else {
            Judged::Refused
        }
    }

    /// A report passed the check: the run is over. Returns how many agreeing refusals it had.
    pub fn passed(&mut self) -> u32 {
        std::mem::take(self).count
    }
}

/// How fast believed fixes arrive per second of the receivers' clock: 1 in real time (and in
/// a replay, judged by the log's clock), far less in lockstep, where the wall clock that
/// stamps arrivals races the receivers'. The median of the last [`PACE_WINDOW`] intervals,
/// taken once a believed fix (on a copy on the stack), read at every report.
#[derive(Debug, Clone, PartialEq)]
pub struct ArrivalPace {
    recent: [f64; PACE_WINDOW],
    len: usize,
    next: usize,
    median: f64,
}

impl Default for ArrivalPace {
    fn default() -> Self {
        Self {
            recent: [0.0; PACE_WINDOW],
            len: 0,
            next: 0,
            median: 1.0,
        }
    }
}

impl ArrivalPace {
    /// A believed interval: `receiver_dt_s` of the receivers' clock in `arrival_dt_s`.
    pub fn observe(&mut self, receiver_dt_s: f64, arrival_dt_s: f64) {
        if !(receiver_dt_s > 0.0 && arrival_dt_s.is_finite() && arrival_dt_s >= 0.0) {
            return;
        }
        self.recent[self.next] = arrival_dt_s / receiver_dt_s;
        self.next = (self.next + 1) % PACE_WINDOW;
        self.len = (self.len + 1).min(PACE_WINDOW);
        let mut v = self.recent;
        let v = &mut v[..self.len];
        v.sort_unstable_by(f64::total_cmp);
        self.median = v[v.len() / 2];
    }

    /// Arrival seconds per receiver second: the median seen, or 1 (real time) before any.
    pub fn pace(&self) -> f64 {
        self.median
    }
}

/// Runs of agreeing refusals cut short by a believed fix: two position streams on one input
/// when [`INTERLEAVING_RUNS`] come within [`INTERLEAVING_WINDOW_S`].
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Interleaving {
    /// Receivers' times of the recent interruptions.
    recent: Vec<f64>,
    /// The current episode's last interruption, once one is declared.
    episode_until_s: Option<f64>,
}

impl Interleaving {
    /// A believed fix at receivers' time `t_s` ended a run of `run` agreeing refusals. Returns
    /// true when this starts an episode of two streams (once an episode).
    pub fn interrupted(&mut self, run: u32, t_s: f64) -> bool {
        if self
            .episode_until_s
            .is_some_and(|u| t_s - u > INTERLEAVING_WINDOW_S || t_s < u)
        {
            self.episode_until_s = None;
        }
        if run < 2 {
            return false;
        }
        if let Some(u) = self.episode_until_s.as_mut() {
            *u = t_s;
            return false;
        }
        self.recent
            .retain(|&s| t_s - s <= INTERLEAVING_WINDOW_S && s <= t_s);
        self.recent.push(t_s);
        if self.recent.len() >= INTERLEAVING_RUNS {
            self.recent.clear();
            self.episode_until_s = Some(t_s);
            true
        } else {
            false
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report(k: usize, receiver_step: f64, arrival_step: f64) -> Report {
        Report {
            value: [1000.0, 0.0],
            receiver_s: 100.0 + receiver_step * k as f64,
            arrival_s: 50.0 + arrival_step * k as f64,
        }
    }

    fn judge(
        run: &mut CandidateRun,
        reports: impl Iterator<Item = Report>,
        pace: f64,
    ) -> Vec<bool> {
        reports
            .map(|r| run.refused(r, true, 5, 1.0, 0.2, pace) == Judged::Believed)
            .collect()
    }

    #[test]
    fn a_world_change_at_the_receivers_pace_is_believed_at_the_fifth_report() {
        let mut run = CandidateRun::default();
        let v = judge(&mut run, (0..6).map(|k| report(k, 0.2, 0.2)), 1.0);
        assert_eq!(v, [false, false, false, false, true, false]);
    }

    #[test]
    fn a_burst_inside_one_interval_is_never_believed_whatever_times_it_carries() {
        for n in [5, 6, 10, 50, 500] {
            let mut run = CandidateRun::default();
            // Times forged 0.2 s apart (covering n × 0.2 s), written 10 ms apart; and then
            // a burst spread just under one interval.
            let v = judge(
                &mut run,
                (0..n).map(|k| report(k, 0.2, 0.01 / n as f64 * 20.0)),
                1.0,
            );
            assert!(v.iter().all(|b| !b), "{n}: {v:?}");
        }
        // 1 Hz receiver, a burst within its one-second interval.
        let mut run = CandidateRun::default();
        let v: Vec<bool> = (0..20)
            .map(|k| {
                let r = Report {
                    value: [0.0; 2],
                    receiver_s: k as f64,
                    arrival_s: 0.04 * k as f64,
                };
                run.refused(r, true, 5, 1.0, 1.0, 1.0) == Judged::Believed
            })
            .collect();
        assert!(v.iter().all(|b| !b), "{v:?}");
    }

    #[test]
    fn lockstep_pace_believes_a_real_change_and_refuses_a_burst_in_it() {
        // Lockstep: believed fixes arrive 1 ms apart for 0.2 s of the receivers' clock.
        let pace = 0.005;
        let mut run = CandidateRun::default();
        let v = judge(&mut run, (0..5).map(|k| report(k, 0.2, 0.001)), pace);
        assert_eq!(v, [false, false, false, false, true]);
        let mut run = CandidateRun::default();
        let v = judge(&mut run, (0..20).map(|k| report(k, 0.2, 0.00001)), pace);
        assert!(v.iter().all(|b| !b), "{v:?}");
    }

    #[test]
    fn a_report_that_disagrees_starts_the_run_again_and_a_pass_ends_it() {
        let mut run = CandidateRun::default();
        for k in 0..4 {
            assert_eq!(
                run.refused(report(k, 0.2, 0.2), true, 5, 1.0, 0.2, 1.0),
                Judged::Refused
            );
        }
        assert_eq!(
            run.refused(report(4, 0.2, 0.2), false, 5, 1.0, 0.2, 1.0),
            Judged::Refused
        );
        assert_eq!(run.count(), 1);
        assert_eq!(run.passed(), 1);
        assert_eq!(run.count(), 0);
        assert!(run.last().is_none());
    }

    #[test]
    fn a_slow_receiver_needs_the_count_a_fast_one_the_time() {
        // 10 Hz: five reports cover 0.5 s; ten are needed for 1 s.
        let mut run = CandidateRun::default();
        let v: Vec<bool> = (0..10)
            .map(|k| {
                let r = report(k, 0.1, 0.1);
                run.refused(r, true, 5, 1.0, 0.1, 1.0) == Judged::Believed
            })
            .collect();
        assert_eq!(v.iter().position(|&b| b), Some(9), "{v:?}");
    }

    #[test]
    fn pace_is_the_median_and_one_before_any() {
        let mut p = ArrivalPace::default();
        assert_eq!(p.pace(), 1.0);
        for a in [0.001, 0.001, 10.0, 0.001, 0.002] {
            p.observe(0.2, a);
        }
        assert!((p.pace() - 0.005).abs() < 1e-12, "{}", p.pace());
        p.observe(0.0, 1.0);
        p.observe(0.2, f64::NAN);
        assert!((p.pace() - 0.005).abs() < 1e-12);
    }

    #[test]
    fn three_agreeing_runs_cut_by_the_receiver_are_two_streams_once_an_episode() {
        let mut i = Interleaving::default();
        // Single refusals (outliers) never count.
        assert!(!(0..50).any(|k| i.interrupted(1, k as f64)));
        let v: Vec<bool> = (0..10)
            .map(|k| i.interrupted(5, 100.0 + k as f64))
            .collect();
        assert_eq!(
            v,
            [
                false, false, true, false, false, false, false, false, false, false
            ]
        );
        // Quiet for longer than the window: a new episode can start.
        let v: Vec<bool> = (0..3).map(|k| i.interrupted(5, 200.0 + k as f64)).collect();
        assert_eq!(v, [false, false, true]);
        // Interruptions further apart than the window are not an episode.
        let mut i = Interleaving::default();
        assert!(!(0..10).any(|k| i.interrupted(5, 40.0 * k as f64)));
    }
}
