//! The estimators between the receivers and the law: what turns fixes (x, y and the unwrapped
//! ψ, at the fixes' own times) into the pose and pose rate the law (19)–(20) feeds back.
//!
//! - `none`: the fix itself, and the backward difference of fixes for the rate: what §5's
//!   noise-free simulations imply.
//! - `butterworth`: §6.1, a Butterworth low-pass per channel, then the backward difference.
//! - `kalman`: the alternative §6.1 names (Fossen & Perez 2009): per axis a Kalman filter on
//!   position, velocity and a slowly varying acceleration bias, driven by the acceleration the
//!   last command asked for (through the jets' lag), so the rate comes from the model, not from
//!   differencing noise.
//!
//! Each is a per-axis state machine fed (time, measurement) and, for the Kalman filter, the
//! known input. Their state is also exposed as a flat vector ([`AxisEstimator::state`]) so the
//! loop analysis linearises the very code the controller runs.

use crate::config::{EstimatorConfig, KalmanConfig};
use crate::position_filter::{Butterworth, Channel};

/// Crossover of the open loop of (21) with the gains (22) on an ideal double integrator, in
/// units of ω_n: |L(jω)| = 1 for L(s) = (3ω_n s² + 3ω_n² s + ω_n³)/s³ solves
/// x⁶ − 9x⁴ − 3x² − 1 = 0 with x = ω/ω_n: x = 3.0550. Filters are judged by their lag here,
/// not at ω_n.
pub const CROSSOVER_PER_OMEGA_N: f64 = 3.05498;

/// A Kalman filter on one axis: state (position, velocity, acceleration bias), input the
/// acceleration the controller commanded, seen through a first-order actuator lag.
///
/// Model, per fix interval dt: a_eff ← a_eff + (1 − e^{−dt/τ}) (a_cmd − a_eff) (the jets'
/// lag, deterministic), then p ← p + v dt + ½ dt² (a_eff + b), v ← v + dt (a_eff + b),
/// b ← b. Process noise: white acceleration of density `q_accel` on v and a random walk of
/// density `q_bias` on b (the continuous-time chain discretised exactly). Measurement: p with
/// variance `r`.
#[derive(Debug, Clone, PartialEq)]
pub struct KalmanAxis {
    /// (p, v, b).
    x: [f64; 3],
    p: [[f64; 3]; 3],
    a_eff: f64,
    a_cmd: f64,
    last_t: Option<f64>,
    q_accel: f64,
    q_bias: f64,
    r: f64,
    actuator_lag_s: f64,
}

impl KalmanAxis {
    /// A filter with process-noise densities `q_accel` (white acceleration) and `q_bias` (the
    /// bias's random walk), measurement variance `r`, and the jets' first-order lag.
    pub fn new(q_accel: f64, q_bias: f64, r: f64, actuator_lag_s: f64) -> Self {
        Self {
            x: [0.0; 3],
            p: [[0.0; 3]; 3],
            a_eff: 0.0,
            a_cmd: 0.0,
            last_t: None,
            q_accel,
            q_bias,
            r,
            actuator_lag_s,
        }
    }

    /// The acceleration the next interval's command asks for (held until the next fix).
    pub fn set_input(&mut self, a_cmd: f64) {
        if a_cmd.is_finite() {
            self.a_cmd = a_cmd;
        }
    }

    fn initial_covariance(&self) -> [[f64; 3]; 3] {
        // Position as uncertain as one fix; velocity and bias unknown within what the platform
        // can do (1 m/s, 0.05 m/s² ≈ 40 kN on 765 t): wide enough to converge in a few fixes.
        [[self.r, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.05 * 0.05]]
    }

    fn predict(&mut self, dt: f64) {
        self.a_eff = thrust_lagged(self.a_eff, self.a_cmd, dt, self.actuator_lag_s);
        let [p, v, b] = self.x;
        let a = self.a_eff + b;
        self.x = [p + v * dt + 0.5 * dt * dt * a, v + dt * a, b];
        let f = [[1.0, dt, 0.5 * dt * dt], [0.0, 1.0, dt], [0.0, 0.0, 1.0]];
        let mut fp = [[0.0; 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                fp[i][j] = (0..3).map(|k| f[i][k] * self.p[k][j]).sum();
            }
        }
        let q = low_frequency_process_noise(dt, self.q_accel, self.q_bias);
        for i in 0..3 {
            for j in 0..3 {
                self.p[i][j] = (0..3).map(|k| fp[i][k] * f[j][k]).sum::<f64>() + q[i][j];
            }
        }
    }

    /// The gain for a position measurement now.
    fn gain(&self) -> [f64; 3] {
        let s = self.p[0][0] + self.r;
        [self.p[0][0] / s, self.p[1][0] / s, self.p[2][0] / s]
    }

    /// P ← (I − K H) P for the gain `k`, kept symmetric (the Joseph form is not needed for a
    /// 3-state filter in f64).
    fn correct_covariance(&mut self, k: &[f64; 3]) {
        let row0 = self.p[0];
        for i in 0..3 {
            for j in 0..3 {
                self.p[i][j] -= k[i] * row0[j];
            }
        }
        for i in 0..3 {
            for j in 0..i {
                let m = 0.5 * (self.p[i][j] + self.p[j][i]);
                self.p[i][j] = m;
                self.p[j][i] = m;
            }
        }
    }

    fn correct(&mut self, y: f64) {
        let k = self.gain();
        let innovation = y - self.x[0];
        for i in 0..3 {
            self.x[i] += k[i] * innovation;
        }
        self.correct_covariance(&k);
    }

    /// Feeds a fix at `t_s`; returns (position, velocity).
    pub fn update(&mut self, t_s: f64, y: f64) -> (f64, f64) {
        match self.last_t {
            Some(t0) if t_s > t0 => self.predict(t_s - t0),
            Some(_) => {}
            None => {
                self.x = [y, 0.0, 0.0];
                self.p = self.initial_covariance();
                self.last_t = Some(t_s);
                return (y, 0.0);
            }
        }
        self.correct(y);
        self.last_t = Some(t_s);
        (self.x[0], self.x[1])
    }

    /// Forget the state: the next fix starts the filter again from itself (a re-synchronised
    /// time base, a position or heading believed again after a run of refusals).
    pub fn restart(&mut self) {
        self.last_t = None;
    }

    /// After a gap: keep the state (the model carries it), but let the next fix pull harder.
    pub fn reset(&mut self) {
        if self.last_t.is_some() {
            self.p[0][0] = self.p[0][0].max(self.r);
            self.p[1][1] = self.p[1][1].max(0.25);
        }
    }

    /// Runs the covariance recursion alone until it settles: the steady-state filter.
    pub fn settle_covariance(&mut self, dt: f64) {
        self.p = self.initial_covariance();
        for _ in 0..20_000 {
            let before = self.p;
            self.predict_covariance_only(dt);
            let k = self.gain();
            self.correct_covariance(&k);
            let change = (0..3)
                .flat_map(|i| (0..3).map(move |j| (i, j)))
                .map(|(i, j)| (self.p[i][j] - before[i][j]).abs() / before[i][j].abs().max(1e-30))
                .fold(0.0f64, f64::max);
            if change < 1e-13 {
                break;
            }
        }
    }

    fn predict_covariance_only(&mut self, dt: f64) {
        let (x, a_eff) = (self.x, self.a_eff);
        self.predict(dt);
        self.x = x;
        self.a_eff = a_eff;
    }

    /// The steady-state gain (position, velocity, bias) for fixes every `dt`.
    pub fn steady_state_gain(&self, dt: f64) -> [f64; 3] {
        let mut k = self.clone();
        k.settle_covariance(dt);
        k.predict_covariance_only(dt);
        k.gain()
    }
}

/// One axis's estimator.
#[derive(Debug, Clone, PartialEq)]
pub enum AxisEstimator {
    /// `none` is a Butterworth of order 0: the differencing of the fixes.
    Differencing(Channel),
    /// The Kalman filter on position, velocity and acceleration bias.
    Kalman(KalmanAxis),
}

impl AxisEstimator {
    /// Feeds a fix's value `y` at `t_s`; returns (estimate, rate).
    pub fn update(&mut self, t_s: f64, y: f64) -> (f64, f64) {
        match self {
            Self::Differencing(c) => c.update(t_s, y),
            Self::Kalman(k) => k.update(t_s, y),
        }
    }

    /// After a gap of fixes (see [`KalmanAxis::reset`], [`Channel::reset`]).
    pub fn reset(&mut self) {
        match self {
            Self::Differencing(c) => c.reset(),
            Self::Kalman(k) => k.reset(),
        }
    }

    /// Starts again from the next fix, whatever the estimator (see [`KalmanAxis::restart`]).
    pub fn restart(&mut self) {
        match self {
            Self::Differencing(c) => c.reset(),
            Self::Kalman(k) => k.restart(),
        }
    }

    /// The acceleration of {I} the command just sent asks for on this axis.
    pub fn set_input(&mut self, a_cmd: f64) {
        if let Self::Kalman(k) = self {
            k.set_input(a_cmd)
        }
    }

    /// Redesigns what depends on the fix rate for fixes every `interval_s` (the Butterworth;
    /// the differencing and the Kalman filter work on the fixes' own times). Returns whether
    /// anything changed (the channel then starts again from the next fix).
    pub fn follow_fix_interval(&mut self, interval_s: f64) -> bool {
        match self {
            Self::Differencing(c) => c.follow_sample_rate(1.0 / interval_s),
            Self::Kalman(_) => false,
        }
    }

    /// Whether the estimator uses [`Self::set_input`].
    pub fn uses_input(&self) -> bool {
        matches!(self, Self::Kalman(_))
    }

    /// The dynamic state as a flat vector (for the loop analysis). The Kalman filter's
    /// covariance is not part of it: the analysis freezes it at its steady state.
    pub fn state(&self) -> Vec<f64> {
        match self {
            Self::Differencing(c) => c.state(),
            Self::Kalman(k) => vec![k.x[0], k.x[1], k.x[2], k.a_eff, k.a_cmd],
        }
    }

    /// Sets the state from [`Self::state`]'s layout, as if the last fix came at `t_s`.
    pub fn set_state(&mut self, v: &[f64], t_s: f64) {
        match self {
            Self::Differencing(c) => c.set_state(v, t_s),
            Self::Kalman(k) => {
                k.x = [v[0], v[1], v[2]];
                k.a_eff = v[3];
                k.a_cmd = v[4];
                k.last_t = Some(t_s);
            }
        }
    }

    /// Freezes the Kalman covariance at its steady state for fixes every `dt` (analysis).
    pub fn settle(&mut self, dt: f64) {
        if let Self::Kalman(k) = self {
            k.settle_covariance(dt);
        }
    }
}

/// Per-axis Kalman tuning for ω_n: measurement variance from the receiver's σ, process noise
/// from the loop (see [`KalmanConfig`]). Returns (q_accel, q_bias, r) per axis x, y, ψ.
pub fn kalman_noise(k: &KalmanConfig, omega_n: f64) -> [(f64, f64, f64); 3] {
    let w_e = k.bandwidth_per_crossover * CROSSOVER_PER_OMEGA_N * omega_n;
    let w_b = k.bias_bandwidth_per_omega_n * omega_n;
    let axis = |sigma: f64| {
        let r = sigma * sigma;
        (r * w_e.powi(4), r * w_b.powi(6), r)
    };
    let heading = k.heading_sigma_deg.to_radians();
    [
        axis(k.position_sigma_m),
        axis(k.position_sigma_m),
        axis(heading),
    ]
}

/// Pure differencing on each axis (x, y, unwrapped ψ): `estimator.kind = "none"`.
pub fn differencing(cfg: &EstimatorConfig) -> [AxisEstimator; 3] {
    std::array::from_fn(|_| {
        AxisEstimator::Differencing(Channel::new(Butterworth::new(0, 1.0, cfg.fix_rate_hz)))
    })
}

/// The Butterworth low-pass and differencing of §6.1 on each axis, its cut-off from ω_n.
pub fn butterworth(cfg: &EstimatorConfig, omega_n: f64) -> [AxisEstimator; 3] {
    let cutoff = cfg.butterworth_cutoff_hz(omega_n);
    std::array::from_fn(|_| {
        AxisEstimator::Differencing(Channel::new(Butterworth::new(
            cfg.butterworth.order,
            cutoff,
            cfg.fix_rate_hz,
        )))
    })
}

/// The per-axis Kalman filter on each axis, its input the thrust with `actuator_lag_s` (or the
/// configured lag).
pub fn kalman(cfg: &EstimatorConfig, omega_n: f64, actuator_lag_s: f64) -> [AxisEstimator; 3] {
    let lag = cfg.kalman.actuator_lag_s.unwrap_or(actuator_lag_s);
    kalman_noise(&cfg.kalman, omega_n)
        .map(|(qa, qb, r)| AxisEstimator::Kalman(KalmanAxis::new(qa, qb, r, lag)))
}

/// The acceleration the jets deliver after `dt` of the first-order thrust lag `lag_s` (0: none)
/// from `a_eff` toward the commanded `a_cmd`, exactly (the lag's step response over `dt`).
pub(crate) fn thrust_lagged(a_eff: f64, a_cmd: f64, dt: f64, lag_s: f64) -> f64 {
    let lag = if lag_s > 0.0 {
        1.0 - (-dt / lag_s).exp()
    } else {
        1.0
    };
    a_eff + lag * (a_cmd - a_eff)
}

/// The discrete process noise of the low-frequency states (position, velocity, force bias) over
/// `dt`: white acceleration of density `qa` on the velocity and a random-walk bias of density
/// `qb` (Van Loan's integral of the continuous model, exact for this chain).
pub(crate) fn low_frequency_process_noise(dt: f64, qa: f64, qb: f64) -> [[f64; 3]; 3] {
    let (d2, d3, d4, d5) = (dt * dt, dt.powi(3), dt.powi(4), dt.powi(5));
    [
        [
            qa * d3 / 3.0 + qb * d5 / 20.0,
            qa * d2 / 2.0 + qb * d4 / 8.0,
            qb * d3 / 6.0,
        ],
        [
            qa * d2 / 2.0 + qb * d4 / 8.0,
            qa * dt + qb * d3 / 3.0,
            qb * d2 / 2.0,
        ],
        [qb * d3 / 6.0, qb * d2 / 2.0, qb * dt],
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crossover_constant_solves_its_polynomial() {
        let x: f64 = CROSSOVER_PER_OMEGA_N;
        let u = x * x;
        assert!((u.powi(3) - 9.0 * u * u - 3.0 * u - 1.0).abs() < 1e-2);
    }

    #[test]
    fn kalman_tracks_a_commanded_ramp_without_lag() {
        // Known constant acceleration through the model: the estimate follows with no bias.
        let mut k = KalmanAxis::new(1e-6, 1e-12, 1.42 * 1.42, 0.0);
        let a = 0.002;
        let mut out = (0.0, 0.0);
        for i in 0..3000 {
            let t = i as f64 * 0.2;
            k.set_input(a);
            out = k.update(t, 0.5 * a * t * t);
        }
        let t = 2999.0 * 0.2;
        assert!((out.0 - 0.5 * a * t * t).abs() < 1e-3, "{out:?}");
        assert!((out.1 - a * t).abs() < 1e-4, "{out:?}");
    }

    #[test]
    fn kalman_learns_an_unknown_constant_force_as_bias() {
        let mut k = KalmanAxis::new(1e-6, 1e-10, 1.0, 0.0);
        let a = 0.001; // not told to the filter
        let mut v = 0.0;
        for i in 0..5000 {
            let t = i as f64 * 0.2;
            v = k.update(t, 0.5 * a * t * t).1;
        }
        assert!((k.x[2] - a).abs() < 1e-5, "bias {}", k.x[2]);
        assert!((v - a * 4999.0 * 0.2).abs() < 1e-3);
    }

    #[test]
    fn state_round_trips_through_the_flat_vector() {
        let mut k = AxisEstimator::Kalman(KalmanAxis::new(1e-4, 1e-9, 2.0, 1.0));
        k.update(0.0, 1.0);
        k.set_input(0.01);
        k.update(0.2, 1.1);
        let s = k.state();
        let mut k2 = AxisEstimator::Kalman(KalmanAxis::new(1e-4, 1e-9, 2.0, 1.0));
        k2.update(0.0, 0.0);
        k2.set_state(&s, 0.2);
        assert_eq!(k.state(), k2.state());
    }
}
