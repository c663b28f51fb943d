//! The wave-filtering observer (`[estimator] kind = "wave-filter"`): per axis (x, y, unwrapped
//! ψ) a Kalman filter on the low-frequency position, velocity and force bias, as
//! [`crate::estimator::KalmanAxis`], plus Fossen's (2011, §11.3.5) wave-frequency model, a
//! second-order resonator at the sea's peak frequency ω₀ with relative damping λ, the fix
//! being their sum. The law is fed the low-frequency estimate only, so the jets are not asked
//! to follow the platform's first-order wave motion, which they cannot (it is at ω₀ ≈ 1 rad/s,
//! 8 times the loop's crossover ω_c at ω_n = 0.04) and which costs azimuth travel and fuel.
//!
//! Model per axis, continuous time: ξ̇ = η_w, η̇_w = −ω₀² ξ − 2λω₀ η_w + w_w (the wave motion
//! η_w, a narrow-band process of variance σ_w²: the white density is 4λω₀σ_w²); ṗ = v,
//! v̇ = a_eff + b + w_a, ḃ = w_b (the LF part and its tuning exactly as the Kalman filter's);
//! y = p + η_w + noise of variance r. The commanded acceleration enters through the jets' lag
//! as in the Kalman filter. Discretised exactly at each fix's own interval (Van Loan for the
//! resonator's process noise), so it works on the fixes' times and needs no redesign when the
//! rate changes.

use nalgebra::{Matrix2, Matrix4, SMatrix, SVector, Vector3};

use crate::config::EstimatorConfig;
use crate::estimator::kalman_noise;
use crate::pose_estimator::PoseEstimator;

/// The filter's states on one axis: ξ, η_w, p, v, b.
const N: usize = 5;
type Mat = SMatrix<f64, N, N>;
type Vec5 = SVector<f64, N>;

/// Index of the LF position in the state.
const P: usize = 2;
/// Index of the LF velocity.
const V: usize = 3;
/// Index of the force bias.
const B: usize = 4;
/// Index of the wave motion η_w (what the fix sees of the waves).
const W: usize = 1;

/// One axis of the wave-filtering observer.
#[derive(Debug, Clone, PartialEq)]
pub struct WaveAxis {
    x: Vec5,
    p: Mat,
    a_eff: f64,
    a_cmd: f64,
    last_t: Option<f64>,
    q_accel: f64,
    q_bias: f64,
    r: f64,
    omega0: f64,
    damping: f64,
    wave_sigma: f64,
    actuator_lag_s: f64,
    /// Φ and Q_d for the last interval (the fixes come at one rate; the exponentials are
    /// computed again only when the interval changes).
    discrete: Option<(f64, Mat, Mat)>,
}

impl WaveAxis {
    /// An axis with the Kalman filter's LF densities `q_accel`, `q_bias`, measurement variance
    /// `r`, the resonator at `omega0` rad/s with relative damping `damping`, the wave motion's
    /// σ `wave_sigma` (the axis's units), and the jets' first-order lag.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        q_accel: f64,
        q_bias: f64,
        r: f64,
        omega0: f64,
        damping: f64,
        wave_sigma: f64,
        actuator_lag_s: f64,
    ) -> Self {
        Self {
            x: Vec5::zeros(),
            p: Mat::zeros(),
            a_eff: 0.0,
            a_cmd: 0.0,
            last_t: None,
            q_accel,
            q_bias,
            r,
            omega0,
            damping,
            wave_sigma,
            actuator_lag_s,
            discrete: None,
        }
    }

    fn initial_covariance(&self) -> Mat {
        // The wave states at their stationary variances (ξ's is η_w's over ω₀²); p, v, b as
        // the Kalman filter's: one fix, 1 m/s, 0.05 m/s².
        let s2 = self.wave_sigma * self.wave_sigma;
        Mat::from_diagonal(&Vec5::from([
            s2 / (self.omega0 * self.omega0),
            s2,
            self.r,
            1.0,
            0.05 * 0.05,
        ]))
    }

    /// Φ and Q_d over `dt`: the resonator's by its matrix exponential (Van Loan), the LF
    /// chain's in closed form (the Kalman filter's).
    fn discretise(&self, dt: f64) -> (Mat, Mat) {
        let (w0, l) = (self.omega0, self.damping);
        let a = Matrix2::new(0.0, 1.0, -w0 * w0, -2.0 * l * w0);
        let qw = 4.0 * l * w0 * self.wave_sigma * self.wave_sigma;
        let mut m = Matrix4::zeros();
        m.fixed_view_mut::<2, 2>(0, 0).copy_from(&(-a * dt));
        m[(1, 3)] = qw * dt;
        m.fixed_view_mut::<2, 2>(2, 2)
            .copy_from(&(a.transpose() * dt));
        let e = m.exp();
        let phi_w = e.fixed_view::<2, 2>(2, 2).transpose();
        let q_w = phi_w * e.fixed_view::<2, 2>(0, 2);
        let mut phi = Mat::zeros();
        let mut q = Mat::zeros();
        phi.fixed_view_mut::<2, 2>(0, 0).copy_from(&phi_w);
        q.fixed_view_mut::<2, 2>(0, 0)
            .copy_from(&(0.5 * (q_w + q_w.transpose())));
        phi[(P, P)] = 1.0;
        phi[(P, V)] = dt;
        phi[(P, B)] = 0.5 * dt * dt;
        phi[(V, V)] = 1.0;
        phi[(V, B)] = dt;
        phi[(B, B)] = 1.0;
        let lf = crate::estimator::low_frequency_process_noise(dt, self.q_accel, self.q_bias);
        for (i, row) in lf.iter().enumerate() {
            for (j, v) in row.iter().enumerate() {
                q[(P + i, P + j)] = *v;
            }
        }
        (phi, q)
    }

    fn transition(&mut self, dt: f64) -> (Mat, Mat) {
        match self.discrete {
            Some((d, phi, q)) if d == dt => (phi, q),
            _ => {
                let (phi, q) = self.discretise(dt);
                self.discrete = Some((dt, phi, q));
                (phi, q)
            }
        }
    }

    fn predict_covariance(&mut self, dt: f64) {
        let (phi, q) = self.transition(dt);
        self.p = phi * self.p * phi.transpose() + q;
    }

    fn predict(&mut self, dt: f64) {
        self.a_eff =
            crate::estimator::thrust_lagged(self.a_eff, self.a_cmd, dt, self.actuator_lag_s);
        let (phi, _) = self.transition(dt);
        let mut x = phi * self.x;
        x[P] += 0.5 * dt * dt * self.a_eff;
        x[V] += dt * self.a_eff;
        self.x = x;
        self.predict_covariance(dt);
    }

    /// The gain for a fix (H = [0, 1, 1, 0, 0]: the LF position plus the wave motion).
    fn gain(&self) -> Vec5 {
        let ph = self.p.column(W) + self.p.column(P);
        let s = ph[W] + ph[P] + self.r;
        ph / s
    }

    fn correct_covariance(&mut self, k: &Vec5) {
        let hp = self.p.row(W) + self.p.row(P);
        self.p -= k * hp;
        self.p = 0.5 * (self.p + self.p.transpose());
    }

    /// Feeds a fix at `t_s`; returns the LF (position, velocity).
    pub fn update(&mut self, t_s: f64, y: f64) -> (f64, f64) {
        match self.last_t {
            Some(t0) if t_s > t0 => self.predict(t_s - t0),
            Some(_) => {}
            None => {
                self.x = Vec5::from([0.0, 0.0, y, 0.0, 0.0]);
                self.p = self.initial_covariance();
                self.last_t = Some(t_s);
                return (y, 0.0);
            }
        }
        let k = self.gain();
        let innovation = y - self.x[P] - self.x[W];
        self.x += k * innovation;
        self.correct_covariance(&k);
        self.last_t = Some(t_s);
        (self.x[P], self.x[V])
    }

    /// The acceleration the next interval's command asks for (held until the next fix).
    pub fn set_input(&mut self, a_cmd: f64) {
        if a_cmd.is_finite() {
            self.a_cmd = a_cmd;
        }
    }

    /// Forget the state: the next fix starts again from itself.
    pub fn restart(&mut self) {
        self.last_t = None;
    }

    /// After a gap: keep the state, let the next fix pull harder (as the Kalman filter).
    pub fn reset(&mut self) {
        if self.last_t.is_some() {
            self.p[(P, P)] = self.p[(P, P)].max(self.r);
            self.p[(V, V)] = self.p[(V, V)].max(0.25);
        }
    }

    /// Runs the covariance recursion alone until it settles: the steady-state filter for
    /// fixes every `dt`.
    pub fn settle_covariance(&mut self, dt: f64) {
        self.p = self.initial_covariance();
        for _ in 0..50_000 {
            let before = self.p;
            self.predict_covariance(dt);
            let k = self.gain();
            self.correct_covariance(&k);
            let change = (self.p - before)
                .iter()
                .zip(before.iter())
                .map(|(d, b)| d.abs() / b.abs().max(1e-30))
                .fold(0.0f64, f64::max);
            if change < 1e-13 {
                break;
            }
        }
    }

    /// The steady-state gain (ξ, η_w, p, v, b) for fixes every `dt`.
    pub fn steady_state_gain(&self, dt: f64) -> [f64; N] {
        let mut k = self.clone();
        k.settle_covariance(dt);
        k.predict_covariance(dt);
        k.gain().into()
    }

    /// (ξ, η_w, p, v, b, a_eff, a_cmd): the analysis's flat state.
    fn flat(&self) -> [f64; N + 2] {
        let x = &self.x;
        [x[0], x[1], x[2], x[3], x[4], self.a_eff, self.a_cmd]
    }

    fn set_flat(&mut self, v: &[f64], t_s: f64) {
        self.x = Vec5::from_column_slice(&v[..N]);
        self.a_eff = v[N];
        self.a_cmd = v[N + 1];
        self.last_t = Some(t_s);
    }
}

/// The resonator's stationary σ for the notch depth `d` (see
/// [`crate::config::WaveFilterConfig::notch_depth`]): its density at ω₀, σ²/(λω₀), is
/// (1/d² − 1) times the fixes' noise density r T.
pub fn wave_sigma(r: f64, sample_s: f64, omega0: f64, damping: f64, d: f64) -> f64 {
    (damping * omega0 * r * sample_s * (1.0 / (d * d) - 1.0)).sqrt()
}

/// The observer on x, y and unwrapped ψ (see the module's doc).
#[derive(Debug, Clone, PartialEq)]
pub struct WaveFilter(pub [WaveAxis; 3]);

impl WaveFilter {
    /// The observer `cfg` asks for at the loop's ω_n: the LF part tuned from the loop as the
    /// Kalman filter is ([`crate::config::WaveFilterConfig`]'s bandwidths), the receivers' σ
    /// from `[estimator.kalman]`, the resonator from `[estimator.wave_filter]`, and the jets'
    /// lag `actuator_lag_s` unless the Kalman table gives one.
    pub fn new(cfg: &EstimatorConfig, omega_n: f64, actuator_lag_s: f64) -> Self {
        let w = &cfg.wave_filter;
        let mut lf = cfg.kalman;
        lf.bandwidth_per_crossover = w.bandwidth_per_crossover;
        lf.bias_bandwidth_per_omega_n = w.bias_bandwidth_per_omega_n;
        let lag = cfg.kalman.actuator_lag_s.unwrap_or(actuator_lag_s);
        let mut noise = kalman_noise(&lf, omega_n);
        let mut yaw = lf;
        yaw.bandwidth_per_crossover = w.yaw_bandwidth_per_crossover;
        noise[2] = kalman_noise(&yaw, omega_n)[2];
        let sample_s = 1.0 / cfg.fix_rate_hz;
        Self(noise.map(|(qa, qb, r)| {
            let sigma = wave_sigma(
                r,
                sample_s,
                w.peak_frequency_radps,
                w.relative_damping,
                w.notch_depth,
            );
            WaveAxis::new(
                qa,
                qb,
                r,
                w.peak_frequency_radps,
                w.relative_damping,
                sigma,
                lag,
            )
        }))
    }
}

impl PoseEstimator for WaveFilter {
    fn update(&mut self, t_s: f64, measured: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
        let mut pose = Vector3::zeros();
        let mut rate = Vector3::zeros();
        for i in 0..3 {
            (pose[i], rate[i]) = self.0[i].update(t_s, measured[i]);
        }
        (pose, rate)
    }

    fn reset(&mut self) {
        self.0.iter_mut().for_each(WaveAxis::reset);
    }

    fn restart(&mut self) {
        self.0.iter_mut().for_each(WaveAxis::restart);
    }

    fn restart_heading(&mut self) {
        self.0[2].restart();
    }

    fn uses_input(&self) -> bool {
        true
    }

    fn set_input(&mut self, commanded_acceleration: &Vector3<f64>) {
        for i in 0..3 {
            self.0[i].set_input(commanded_acceleration[i]);
        }
    }

    /// Per axis (x, y, ψ) (ξ, η_w, p, v, b, a_eff, a_cmd); the covariance is not part of it
    /// (the analysis freezes it at its steady state).
    fn state(&self) -> Vec<f64> {
        self.0.iter().flat_map(WaveAxis::flat).collect()
    }

    fn set_state(&mut self, state: &[f64], t_s: f64) {
        for (e, s) in self.0.iter_mut().zip(state.chunks(N + 2)) {
            e.set_flat(s, t_s);
        }
    }

    fn equilibrium(
        &mut self,
        t_s: f64,
        sample_s: f64,
        commanded_acceleration: &Vector3<f64>,
    ) -> Vec<f64> {
        let mut out = Vec::new();
        for (i, e) in self.0.iter_mut().enumerate() {
            e.update(t_s, 0.0);
            e.settle_covariance(sample_s);
            // At rest with no waves, the commanded acceleration balanced by the bias.
            let a = commanded_acceleration[i];
            let s = [0.0, 0.0, 0.0, 0.0, -a, a, a];
            e.set_flat(&s, t_s);
            out.extend(s);
        }
        out
    }

    fn boxed_clone(&self) -> Box<dyn PoseEstimator> {
        Box::new(self.clone())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimator::KalmanAxis;

    fn axis(d: f64) -> WaveAxis {
        // The defaults' x axis at ω_n = 0.04: q from the Kalman tuning, ω₀ 1.01 rad/s.
        let cfg = EstimatorConfig::default();
        let (qa, qb, r) = kalman_noise(&cfg.kalman, 0.04)[0];
        WaveAxis::new(
            qa,
            qb,
            r,
            1.013,
            0.1,
            wave_sigma(r, 0.2, 1.013, 0.1, d),
            0.0,
        )
    }

    /// The standard deviation of the LF velocity estimate's answer to a sine of amplitude 1 at
    /// `omega` rad/s in the fixes (5 Hz, after the transient).
    fn velocity_gain(mut f: impl FnMut(f64, f64) -> f64, omega: f64) -> f64 {
        let mut sum = 0.0;
        let mut n = 0.0;
        for k in 0..30_000 {
            let t = 0.2 * f64::from(k);
            let v = f(t, (omega * t).sin());
            if k > 15_000 {
                sum += v * v;
                n += 1.0;
            }
        }
        (2.0 * sum / n).sqrt()
    }

    #[test]
    fn the_wave_band_is_notched_out_of_the_velocity_the_law_sees() {
        let cfg = EstimatorConfig::default();
        let (qa, qb, r) = kalman_noise(&cfg.kalman, 0.04)[0];
        let w0 = 1.013;
        let mut kalman = KalmanAxis::new(qa, qb, r, 0.0);
        let g_kalman = velocity_gain(|t, y| kalman.update(t, y).1, w0);
        // At the peak the observer puts the motion into η_w: the velocity fed back is the
        // notch's fraction of the plain Kalman filter's (within 10 %).
        for d in [0.5, 0.3, 0.1] {
            let mut wave = axis(d);
            let g_wave = velocity_gain(|t, y| wave.update(t, y).1, w0);
            let ratio = g_wave / g_kalman;
            assert!(
                (ratio / d - 1.0).abs() < 0.1,
                "d {d}: {g_wave} vs {g_kalman}"
            );
        }
        // Well below the waves (the loop's crossover at ω_n = 0.04) it follows as the Kalman
        // filter does: within 10 %.
        let wc = 0.122;
        let mut wave = axis(0.1);
        let mut kalman = KalmanAxis::new(qa, qb, r, 0.0);
        let lw = velocity_gain(|t, y| wave.update(t, y).1, wc);
        let lk = velocity_gain(|t, y| kalman.update(t, y).1, wc);
        assert!((lw / lk - 1.0).abs() < 0.1, "{lw} vs {lk}");
    }

    #[test]
    fn a_constant_unknown_force_is_learnt_as_bias() {
        let mut e = axis(0.1);
        let a = 0.001;
        let mut v = 0.0;
        for i in 0..5000 {
            let t = f64::from(i) * 0.2;
            v = e.update(t, 0.5 * a * t * t).1;
        }
        assert!((e.x[B] - a).abs() < 1e-5, "bias {}", e.x[B]);
        assert!((v - a * 4999.0 * 0.2).abs() < 1e-3);
    }

    #[test]
    fn the_discretisation_is_the_resonators_exponential() {
        let e = axis(0.1);
        let (phi, q) = e.discretise(0.2);
        // Undamped check: for λ → 0 Φ_w is a rotation by ω₀ dt; with λ = 0.1 its determinant
        // is e^{−2λω₀ dt} (the trace of A times dt).
        let det = phi[(0, 0)] * phi[(1, 1)] - phi[(0, 1)] * phi[(1, 0)];
        assert!(
            (det - (-2.0 * 0.1 * 1.013 * 0.2f64).exp()).abs() < 1e-12,
            "{det}"
        );
        // Over a long interval the resonator forgets: Q_d tends to the stationary covariance,
        // σ_w² on η_w and σ_w²/ω₀² on ξ.
        let s2 = e.wave_sigma * e.wave_sigma;
        let (_, q_long) = e.discretise(500.0);
        assert!(
            (q_long[(1, 1)] / s2 - 1.0).abs() < 1e-6,
            "{}",
            q_long[(1, 1)]
        );
        assert!((q_long[(0, 0)] * 1.013 * 1.013 / s2 - 1.0).abs() < 1e-6);
        assert!(q[(1, 1)] > 0.0 && q[(P, P)] > 0.0);
    }

    #[test]
    fn the_flat_state_round_trips_and_restart_heading_restarts_psi_alone() {
        let cfg = EstimatorConfig::default();
        let mut e = WaveFilter::new(&cfg, 0.04, 0.5);
        e.update(0.0, &Vector3::new(1.0, 2.0, 0.5));
        e.set_input(&Vector3::new(0.01, -0.02, 0.001));
        e.update(0.2, &Vector3::new(1.1, 2.1, 0.6));
        let mut other = WaveFilter::new(&cfg, 0.04, 0.5);
        other.update(0.0, &Vector3::zeros());
        other.set_state(&e.state(), 0.2);
        assert_eq!(other.state(), e.state());
        assert_eq!(e.state().len(), 21);
        e.restart_heading();
        let (pose, rate) = e.update(0.4, &Vector3::new(1.2, 2.2, 3.0));
        assert_eq!((pose.z, rate.z), (3.0, 0.0));
        assert!(pose.x != 1.2 && rate.x != 0.0, "{pose} {rate}");
    }

    #[test]
    fn the_configuration_refuses_what_cannot_be_a_wave_filter() {
        use crate::config::{ControllerConfig, EstimatorKind};
        let mut c = ControllerConfig::default();
        c.estimator.kind = EstimatorKind::WaveFilter;
        assert!(c.validate().is_ok());
        for (what, set) in [
            (
                "notch_depth",
                (|c: &mut ControllerConfig| c.estimator.wave_filter.notch_depth = f64::NAN)
                    as fn(&mut ControllerConfig),
            ),
            ("relative_damping", |c| {
                c.estimator.wave_filter.relative_damping = 1.5
            }),
            ("peak_frequency_radps", |c| {
                c.estimator.wave_filter.peak_frequency_radps = f64::INFINITY
            }),
            // At the loop's crossover the resonator would take the platform's motion for waves.
            ("peak_frequency_radps", |c| {
                c.estimator.wave_filter.peak_frequency_radps = 0.15
            }),
        ] {
            let mut bad = c.clone();
            set(&mut bad);
            let e = bad.validate().unwrap_err().to_string();
            assert!(e.contains(what), "{e}");
        }
        let parsed =
            ControllerConfig::from_toml_str("[estimator]\nkind = \"wave-filter\"\n", "t").unwrap();
        assert_eq!(parsed.estimator.kind, EstimatorKind::WaveFilter);
        assert_eq!(
            "wave-filter".parse::<EstimatorKind>(),
            Ok(EstimatorKind::WaveFilter)
        );
    }
}
