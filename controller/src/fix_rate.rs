//! The receivers' fix rate as measured, and what the intake derives from it: the interval
//! that counts as a gap (the estimator resets), the silence that starts the safe state, the
//! time step a heading may turn in, and the azimuth travel one command may ask for. The
//! configured `[estimator] fix_rate_hz` is only the expectation until enough intervals have
//! been seen: a 1 Hz receiver under a 5 Hz configuration steers as a 1 Hz receiver, not as a
//! 5 Hz one that loses four fixes in five. Sans-IO: fed the believed fixes' intervals on their
//! own clock (the receivers' UTC), so a replay measures what the receiver did, not how fast it
//! was fed.

/// How many recent intervals the receiver's interval is judged from: 25 (5 s at 5 Hz, 25 s at
/// 1 Hz). Long enough that a line losing most of its fixes still shows three whole intervals
/// in it (1 % of the bytes flipped loses about half the fixes to the checksum: fewer than three
/// of 25 whole then happens once in 10⁵ windows; nine intervals flapped between 5, 2.5 and
/// 1.67 Hz on that line), short enough that a receiver slowing down is followed within 25 of
/// its intervals (a receiver speeding up is followed at its third short interval).
pub const WINDOW: usize = 25;

/// The receiver's interval is the shortest that recurs: [`RECURRING`] intervals in the window
/// within [`SNAP_FRACTION`] of one another, the middle of them taken. A lost fix only ever
/// lengthens an interval, so the receiver's own is the shortest that recurs, not the median
/// (the median of a line that loses half its fixes is two intervals: a 5 Hz receiver measured
/// at 2.5 Hz). Three, so one stray short interval (a fix time shifted early) or two cannot set
/// it, and a start with fixes lost (0.6, 0.8, 1.2 s) is not taken as a slow receiver: until
/// three intervals agree the configured rate stays in force. A steady receiver is measured at
/// its third interval.
pub const RECURRING: usize = 3;

/// Intervals longer than this are outages, not a rate, s. 10 s: the slowest receivers a DP
/// platform carries report at 0.2 Hz (5 s), and a loop with ω_n 0.04 crosses over at
/// 0.122 rad/s, where a 10 s sample-and-hold already costs 35° of phase (ω_c T / 2).
pub const MAX_FIX_INTERVAL_S: f64 = 10.0;

/// A measured interval within this fraction of the configured one is the configured one:
/// clock jitter of a few per cent must not redesign the filters fix after fix, and the rig's
/// own receivers (whose intervals are the configured one up to rounding) keep their hashes.
pub const SNAP_FRACTION: f64 = 0.05;

/// A fix interval longer than this many intervals is a gap (the differentiator resets): 2.5,
/// half-way between one lost fix (two intervals, which the estimators ride through) and two
/// lost in a row (three), so half an interval of jitter either way is judged right. At 5 Hz
/// that is 0.5 s, the `gap_s` floor.
pub const GAP_INTERVALS: f64 = 2.5;

/// No fix for this many intervals starts the safe state (when longer than the `fix_timeout_s`
/// floor): 2.5, two fixes lost in a row and the third half an interval late. At 0.5 Hz that is
/// 5 s, so a receiver that reports every 2 s is not declared silent between two fixes; at
/// 5 Hz it is 0.5 s, below the 2 s floor, which then rules.
pub const TIMEOUT_INTERVALS: f64 = 2.5;

/// The fix interval in force, measured or configured.
#[derive(Debug, Clone, PartialEq)]
pub struct FixRate {
    configured_s: f64,
    recent: [f64; WINDOW],
    seen: usize,
    in_force_s: f64,
    measured_hz: Option<f64>,
    /// The longest interval seen while the rate is not yet measured.
    provisional_s: f64,
}

/// What one observed interval changed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IntervalChange {
    /// The interval in force before, s.
    pub from_s: f64,
    /// The interval in force from now on, s.
    pub to_s: f64,
}

impl FixRate {
    /// A meter expecting fixes at `configured_hz` (`[estimator] fix_rate_hz`).
    pub fn new(configured_hz: f64) -> Self {
        let configured_s = 1.0 / configured_hz;
        Self {
            configured_s,
            recent: [0.0; WINDOW],
            seen: 0,
            in_force_s: configured_s,
            measured_hz: None,
            provisional_s: 0.0,
        }
    }

    /// The configured interval, s.
    pub fn configured_s(&self) -> f64 {
        self.configured_s
    }

    /// The interval in force: the configured one until the receiver's is measured, then the
    /// receiver's, the shortest recurring in the last [`WINDOW`] (see [`RECURRING`]; the
    /// configured one if within [`SNAP_FRACTION`] of it), s.
    pub fn interval_s(&self) -> f64 {
        self.in_force_s
    }

    /// The measured fix rate (the receiver's interval's inverse, unsnapped), Hz, once measured.
    pub fn measured_hz(&self) -> Option<f64> {
        self.measured_hz
    }

    /// Whether the rate in force is measured (enough intervals seen).
    pub fn is_measured(&self) -> bool {
        self.measured_hz.is_some()
    }

    /// The longest interval still continuing the track, at least `floor_s` (`gap_s`).
    pub fn gap_s(&self, floor_s: f64) -> f64 {
        floor_s.max(GAP_INTERVALS * self.in_force_s)
    }

    /// The silence that starts the safe state, at least `floor_s` (`fix_timeout_s`). Before
    /// the rate is measured, the longest interval seen counts too: a 0.5 Hz receiver is not
    /// declared silent between its second and third fix while it is being measured.
    pub fn timeout_s(&self, floor_s: f64) -> f64 {
        let interval = if self.is_measured() {
            self.in_force_s
        } else {
            self.in_force_s.max(self.provisional_s)
        };
        floor_s.max(TIMEOUT_INTERVALS * interval)
    }

    /// Takes the interval between two believed fixes on their own clock, s. Returns the change
    /// of the interval in force, if any. Non-finite, non-positive and outage-long intervals
    /// are not a rate and are ignored.
    pub fn observe(&mut self, dt_s: f64) -> Option<IntervalChange> {
        if !(dt_s.is_finite() && dt_s > 0.0 && dt_s <= MAX_FIX_INTERVAL_S) {
            return None;
        }
        self.recent[self.seen % WINDOW] = dt_s;
        self.seen += 1;
        let n = self.seen.min(WINDOW);
        let mut window = self.recent;
        let window = &mut window[..n];
        window.sort_by(f64::total_cmp);
        let recurring = window
            .windows(RECURRING)
            .find(|w| w[RECURRING - 1] - w[0] <= SNAP_FRACTION * w[0])
            .map(|w| w[RECURRING / 2]);
        let Some(interval) = recurring else {
            if !self.is_measured() {
                self.provisional_s = self.provisional_s.max(dt_s);
            }
            return None;
        };
        // Reported to the millihertz: the receivers' millisecond times make the intervals
        // exact only to rounding (5.00000000007 Hz says nothing 5.000 does not).
        self.measured_hz = Some((1000.0 / interval).round() / 1000.0);
        let snapped = if (interval - self.configured_s).abs() <= SNAP_FRACTION * self.configured_s {
            self.configured_s
        } else {
            interval
        };
        // Only a real change redesigns anything: an interval wandering by a few per cent is the
        // same receiver.
        let from_s = self.in_force_s;
        if snapped == from_s || (snapped - from_s).abs() <= SNAP_FRACTION * from_s {
            return None;
        }
        self.in_force_s = snapped;
        Some(IntervalChange {
            from_s,
            to_s: snapped,
        })
    }
}

/// The phase the sampling costs the loop at its crossover `crossover_radps` for fixes every
/// `interval_s`: a sample-and-hold delays by half an interval, ω_c T / 2, in degrees.
pub fn sampling_phase_deg(crossover_radps: f64, interval_s: f64) -> f64 {
    (crossover_radps * interval_s / 2.0).to_degrees()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_configured_rate_rules_until_three_intervals_are_seen() {
        let mut r = FixRate::new(5.0);
        assert_eq!(r.observe(1.0), None);
        assert_eq!(r.observe(1.0), None);
        assert_eq!(r.interval_s(), 0.2);
        // While measured, the timeout already allows for the intervals seen.
        assert_eq!(r.timeout_s(2.0), 2.5);
        assert_eq!(r.gap_s(0.5), 0.5);
        assert_eq!(
            r.observe(1.0),
            Some(IntervalChange {
                from_s: 0.2,
                to_s: 1.0
            })
        );
        assert_eq!(r.interval_s(), 1.0);
        assert_eq!(r.measured_hz(), Some(1.0));
        // Derived from the interval, never below the floors.
        assert_eq!(r.gap_s(0.5), 2.5);
        assert_eq!(r.timeout_s(2.0), 2.5);
    }

    #[test]
    fn lost_fixes_do_not_move_the_interval() {
        let mut r = FixRate::new(1.0);
        for dt in [1.0, 1.0, 2.0, 1.0, 3.0, 1.0, 1.0, 2.0, 1.0, 4.0] {
            assert_eq!(r.observe(dt), None, "{dt}");
        }
        assert_eq!(r.interval_s(), 1.0);
    }

    #[test]
    fn a_line_losing_half_its_fixes_is_still_its_receivers_rate() {
        // A 5 Hz receiver behind a line that loses every other fix or two: the median would
        // say 2.5 Hz, the receiver's interval is still 0.2 s.
        let mut r = FixRate::new(5.0);
        for dt in [0.2, 0.4, 0.6, 0.2, 0.2, 0.4, 0.2, 0.8, 0.4, 0.2, 0.6, 0.2] {
            assert_eq!(r.observe(dt), None, "{dt}");
        }
        assert_eq!(r.measured_hz(), Some(5.0));
        // A start with its fixes lost is not a slow receiver: nothing agrees yet, so the
        // configured rate stays in force (the timeout allowing for what was seen) until three
        // whole intervals agree.
        let mut r = FixRate::new(5.0);
        for dt in [0.6, 0.8, 1.2, 0.2, 0.2] {
            assert_eq!(r.observe(dt), None, "{dt}");
        }
        assert!(!r.is_measured());
        assert_eq!(r.timeout_s(2.0), 3.0);
        assert_eq!(r.observe(0.2), None);
        assert_eq!(r.measured_hz(), Some(5.0));
        assert_eq!(r.timeout_s(2.0), 2.0);
        // Two fix times half a second early do not make a 1 Hz receiver a 2 Hz one.
        let mut r = FixRate::new(1.0);
        for dt in [1.0, 1.0, 1.0, 1.0, 1.0, 0.5, 1.5, 0.5, 1.5, 1.0] {
            assert_eq!(r.observe(dt), None, "{dt}");
        }
        assert_eq!(r.interval_s(), 1.0);
    }

    #[test]
    fn jitter_within_five_per_cent_is_the_configured_rate() {
        let mut r = FixRate::new(5.0);
        for i in 0..20 {
            let jitter = if i % 2 == 0 { 0.008 } else { -0.006 };
            assert_eq!(r.observe(0.2 + jitter), None);
        }
        assert_eq!(r.interval_s(), 0.2);
        assert!((r.measured_hz().unwrap() - 5.0).abs() < 0.25);
        assert_eq!(r.gap_s(0.5), 0.5);
        assert_eq!(r.timeout_s(2.0), 2.0);
    }

    #[test]
    fn outages_and_nonsense_are_not_a_rate() {
        let mut r = FixRate::new(5.0);
        for dt in [f64::NAN, -1.0, 0.0, 60.0, f64::INFINITY, 11.0] {
            assert_eq!(r.observe(dt), None);
        }
        assert!(!r.is_measured());
        assert_eq!(r.interval_s(), 0.2);
    }

    #[test]
    fn a_receiver_that_changes_rate_is_followed() {
        let mut r = FixRate::new(5.0);
        for _ in 0..WINDOW {
            r.observe(0.2);
        }
        let mut changes = vec![];
        for _ in 0..WINDOW {
            changes.extend(r.observe(2.0));
        }
        assert_eq!(
            changes,
            vec![IntervalChange {
                from_s: 0.2,
                to_s: 2.0
            }]
        );
        assert_eq!(r.timeout_s(2.0), 5.0);
    }

    #[test]
    fn sampling_costs_half_an_interval_of_phase() {
        // ω_n 0.04: crossover 3.06 ω_n = 0.122 rad/s; at 1 Hz, 3.5°.
        let deg = sampling_phase_deg(0.1224, 1.0);
        assert!((deg - 3.507).abs() < 0.01, "{deg}");
    }
}
