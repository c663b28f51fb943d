//! Heading changeover: which heading the controller steers by when it has a gyrocompass as
//! well as the GNSS compass (`[voting] gyro`). The compass is steered by (the paper's); the
//! gyro takes its place when the compass is isolated as failed, and gives it back after the
//! compass has agreed with it for a while (hysteresis). Isolated only where two sources can
//! tell which is wrong:
//! - **silent**: no compass heading for 2.5 fix intervals while the gyro speaks (the gap the
//!   intake gives a fix; well inside `fix_timeout_s`, so the safe state never begins);
//! - **frozen**: the compass's heading bit-identical for `[alarms] heading_frozen_s` while the
//!   gyro's changes (alarm 302's test, the frozen one the one that does not move);
//! - **jumped**: the compass's heading steps by more than `JUMP_DEG` from one sentence to the
//!   next while the gyro's steps by less than `STILL_DEG` (the one that jumped is the one that
//!   moved).
//!
//! A slow drift of either cannot be told apart with two sources (303 says they disagree; the
//! compass stays steered by), as two position references cannot vote. Sans-IO: fed headings
//! and times.

use serde::{Deserialize, Serialize};

use crate::alarms::Unchanged;

/// A step of the compass's heading between two of its sentences that is a jump, degrees.
/// 5°: the compass's noise (Trimble's 0.46° σ) steps by more than 2° one sentence in a
/// million, and the platform turns at most 0.5°/s (a fifth of that between 5 Hz sentences).
pub const JUMP_DEG: f64 = 5.0;

/// The gyro's step in the same interval below which it did not jump, degrees (its noise is
/// 0.05° σ: 1° is 20 σ, and far above what the platform turns in an interval).
pub const STILL_DEG: f64 = 1.0;

/// Within this of the gyro, the compass agrees again, degrees. 1.5°: three of the compass's σ
/// plus the gyro's bias (within 0.3°).
pub const AGREE_DEG: f64 = 1.5;

/// Why the compass was isolated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CompassFailure {
    /// No compass heading for 2.5 fix intervals.
    Silent,
    /// Bit-identical for `heading_frozen_s` while the gyro's changed.
    Frozen,
    /// A step of more than [`JUMP_DEG`] the gyro did not make.
    Jumped,
}

/// What a gyro heading decided.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Decision {
    /// Keep steering by what is steered by.
    Keep,
    /// The compass is isolated: steer by the gyro from this heading on.
    ToGyro(CompassFailure),
    /// The compass has agreed for `accept_after_s`: steer by it again.
    ToCompass,
}

/// The changeover's record, as the summary carries it (key `heading_changeover`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct ChangeoverReport {
    /// Steering by the gyro at the end.
    pub on_gyro: bool,
    /// Times the gyro took over.
    pub changeovers: u64,
    /// Times the compass was taken back.
    pub returns: u64,
    /// Why the compass was last isolated.
    pub last_failure: Option<CompassFailure>,
    /// When the gyro first took over (monotonic time of the shell), s.
    pub first_changeover_at_s: Option<f64>,
}

/// The heading changeover between the GNSS compass and the gyrocompass.
#[derive(Debug, Clone)]
pub struct HeadingChangeover {
    frozen_after_s: f64,
    accept_after_s: f64,
    compass: Option<(f64, f64)>,
    compass_step_deg: f64,
    compass_unchanged: Unchanged,
    gyro: Option<(f64, f64)>,
    gyro_unchanged: Unchanged,
    agree_since: Option<f64>,
    report: ChangeoverReport,
}

fn wrap_deg(d: f64) -> f64 {
    (d + 180.0).rem_euclid(360.0) - 180.0
}

impl HeadingChangeover {
    /// The changeover with the compass frozen after `frozen_after_s` (`[alarms]
    /// heading_frozen_s`) and taken back after agreeing for `accept_after_s` (`[voting]
    /// accept_after_s`: as a position reference).
    pub fn new(frozen_after_s: f64, accept_after_s: f64) -> Self {
        Self {
            frozen_after_s,
            accept_after_s,
            compass: None,
            compass_step_deg: 0.0,
            compass_unchanged: Unchanged::default(),
            gyro: None,
            gyro_unchanged: Unchanged::default(),
            agree_since: None,
            report: ChangeoverReport::default(),
        }
    }

    /// Whether the gyro is steered by now.
    pub fn steering_by_gyro(&self) -> bool {
        self.report.on_gyro
    }

    /// The record so far.
    pub fn report(&self) -> ChangeoverReport {
        self.report
    }

    /// A compass heading (true, degrees) at monotonic `now_s`, steered by or not.
    pub fn on_compass(&mut self, heading_deg: f64, now_s: f64) {
        if !heading_deg.is_finite() {
            return;
        }
        self.compass_step_deg = self
            .compass
            .map_or(0.0, |(h, _)| wrap_deg(heading_deg - h).abs());
        self.compass = Some((heading_deg, now_s));
        self.compass_unchanged.observe(heading_deg, now_s);
    }

    /// A gyro heading (true, degrees) at monotonic `now_s`, with the fix interval in force
    /// (`interval_s`): the decision it makes.
    pub fn on_gyro(&mut self, heading_deg: f64, now_s: f64, interval_s: f64) -> Decision {
        if !heading_deg.is_finite() {
            return Decision::Keep;
        }
        let gyro_step = self
            .gyro
            .map_or(0.0, |(h, _)| wrap_deg(heading_deg - h).abs());
        self.gyro = Some((heading_deg, now_s));
        let gyro_held = self.gyro_unchanged.observe(heading_deg, now_s).is_some();
        if !self.report.on_gyro {
            let Some(failure) = self.compass_failure(now_s, interval_s, gyro_held, gyro_step)
            else {
                return Decision::Keep;
            };
            self.report.on_gyro = true;
            self.report.changeovers += 1;
            self.report.last_failure = Some(failure);
            self.report.first_changeover_at_s.get_or_insert(now_s);
            self.agree_since = None;
            // The jump is spent: a compass that stays where it jumped to disagrees, and is
            // not taken back, by the agreement test.
            self.compass_step_deg = 0.0;
            return Decision::ToGyro(failure);
        }
        let agrees = self.compass.is_some_and(|(h, at)| {
            now_s - at <= 2.5 * interval_s
                && self.compass_unchanged.held_at(now_s) < self.frozen_after_s
                && wrap_deg(h - heading_deg).abs() <= AGREE_DEG
        });
        if !agrees {
            self.agree_since = None;
            return Decision::Keep;
        }
        let since = *self.agree_since.get_or_insert(now_s);
        if now_s - since >= self.accept_after_s - 1e-9 {
            self.report.on_gyro = false;
            self.report.returns += 1;
            self.agree_since = None;
            return Decision::ToCompass;
        }
        Decision::Keep
    }

    fn compass_failure(
        &self,
        now_s: f64,
        interval_s: f64,
        gyro_held: bool,
        gyro_step_deg: f64,
    ) -> Option<CompassFailure> {
        // Before the compass's first heading nothing is substituted: the intake waits for a
        // heading as it always has.
        let (_, at) = self.compass?;
        if now_s - at > 2.5 * interval_s {
            Some(CompassFailure::Silent)
        } else if self.compass_unchanged.held_at(now_s) >= self.frozen_after_s && !gyro_held {
            Some(CompassFailure::Frozen)
        } else if self.compass_step_deg > JUMP_DEG && gyro_step_deg < STILL_DEG {
            Some(CompassFailure::Jumped)
        } else {
            None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Compass and gyro at 5 Hz, each `f(k)` at epoch k; the decisions.
    fn run(
        n: usize,
        compass: impl Fn(usize) -> Option<f64>,
        gyro: impl Fn(usize) -> f64,
    ) -> (HeadingChangeover, Vec<(usize, Decision)>) {
        let mut c = HeadingChangeover::new(5.0, 60.0);
        let mut out = Vec::new();
        for k in 0..n {
            let t = k as f64 * 0.2;
            if let Some(h) = compass(k) {
                c.on_compass(h, t);
            }
            let d = c.on_gyro(gyro(k), t + 0.01, 0.2);
            if d != Decision::Keep {
                out.push((k, d));
            }
        }
        (c, out)
    }

    fn noise(k: usize, sigma: f64) -> f64 {
        // A deterministic wiggle that never repeats a value.
        sigma * ((k as f64 * 1.37).sin() + 0.3 * (k as f64 * 0.71).cos())
    }

    #[test]
    fn agreeing_sources_keep_the_compass() {
        let (c, d) = run(
            3000,
            |k| Some(90.0 + noise(k, 0.46)),
            |k| 90.1 + noise(k, 0.05),
        );
        assert!(d.is_empty(), "{d:?}");
        assert_eq!(c.report().changeovers, 0);
    }

    #[test]
    fn a_silent_compass_hands_over_within_three_intervals_and_is_taken_back_after_agreeing() {
        // Silent from epoch 100 to 200.
        let (c, d) = run(
            1000,
            |k| (!(100..200).contains(&k)).then(|| 90.0 + noise(k, 0.46)),
            |k| 90.0 + noise(k, 0.05),
        );
        assert_eq!(
            d[0],
            (102, Decision::ToGyro(CompassFailure::Silent)),
            "{d:?}"
        );
        // Back at 200, agreeing: 60 s (300 epochs) later.
        assert_eq!(d[1], (500, Decision::ToCompass), "{d:?}");
        assert_eq!((c.report().changeovers, c.report().returns), (1, 1));
    }

    #[test]
    fn a_frozen_compass_is_isolated_at_the_freeze_time_and_a_frozen_gyro_isolates_nothing() {
        let (_, d) = run(
            400,
            |k| {
                Some(if k >= 100 {
                    90.0
                } else {
                    90.0 + noise(k, 0.46)
                })
            },
            |k| 90.0 + noise(k, 0.05),
        );
        // 5 s (25 epochs) of the same bits.
        assert_eq!(d, vec![(125, Decision::ToGyro(CompassFailure::Frozen))]);
        let (_, d) = run(
            400,
            |k| {
                Some(if k >= 100 {
                    90.0
                } else {
                    90.0 + noise(k, 0.46)
                })
            },
            |k| if k >= 50 { 90.0 } else { 90.0 + noise(k, 0.05) },
        );
        assert!(d.is_empty(), "both frozen: neither can be told wrong {d:?}");
    }

    #[test]
    fn a_compass_jump_the_gyro_did_not_make_is_isolated_at_once_and_a_drift_is_not() {
        let (c, d) = run(
            600,
            |k| Some(90.0 + noise(k, 0.46) + if k >= 100 { 10.0 } else { 0.0 }),
            |k| 90.0 + noise(k, 0.05),
        );
        // Never taken back: it stays 10° off.
        assert_eq!(d, vec![(100, Decision::ToGyro(CompassFailure::Jumped))]);
        assert!(c.steering_by_gyro());
        // Both turning together by 10° in one interval is no jump of the compass.
        let (_, d) = run(
            300,
            |k| Some(90.0 + noise(k, 0.46) + if k >= 100 { 10.0 } else { 0.0 }),
            |k| 90.0 + noise(k, 0.05) + if k >= 100 { 10.0 } else { 0.0 },
        );
        assert!(d.is_empty(), "{d:?}");
        // A drift of 0.05 °/s: steps of 0.01°, never a jump.
        let (_, d) = run(
            3000,
            |k| Some(90.0 + noise(k, 0.46) + 0.01 * k as f64),
            |k| 90.0 + noise(k, 0.05),
        );
        assert!(d.is_empty(), "{d:?}");
    }

    #[test]
    fn garbage_headings_are_passed_over() {
        let mut c = HeadingChangeover::new(5.0, 60.0);
        c.on_compass(f64::NAN, 0.0);
        assert_eq!(c.on_gyro(f64::INFINITY, 0.0, 0.2), Decision::Keep);
        assert_eq!(c.on_gyro(90.0, 10.0, 0.2), Decision::Keep, "no compass yet");
    }
}
