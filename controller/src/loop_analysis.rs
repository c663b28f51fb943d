//! The linearised, sampled closed loop as the controller's own model knows it: the poles,
//! damping and margins of the loop the law (19)–(22) actually closes.
//!
//! What is linearised, and how:
//! - the platform: M ν̇ = q with the controller's nominal M (8f), about rest at the target
//!   (the quadratic drag and q(r) have no first-order term there, so no damping is assumed);
//! - the jets as the controller's [`platform::JetParams`] describe them: per jet the azimuth lag
//!   (10) and the thrust chain of Fig. 4 (governor → engine torque lag → shaft inertia against
//!   the load torque → thrust ∝ n²), linearised at the operating thrust and azimuth;
//! - all of that held over each fix interval (zero-order hold) and discretised exactly;
//! - the controller side is *the controller's own code*: the loop's [`ControlStep`] (its pose
//!   estimator, the law and the [`Allocator`], joined as the loop joins them), linearised by
//!   central differences about the equilibrium. So the analysis cannot drift from what runs.
//!
//! Damping is read from the continuous equivalents s = ln(z)/T of the closed-loop poles z;
//! margins from the loop broken at the law's output q_c, one axis at a time (the other two
//! closed).

use nalgebra::{Complex, DMatrix, DVector, Vector3};
use serde::Serialize;

use platform::{Geometry, PumpJet, allocation_matrix, wrap_pi};

use crate::allocation::{Allocator, IdleSide};
use crate::config::{ConfigError, ControllerConfig};
use crate::control_step::{ControlStep, StepInput};
use crate::law::{LawState, commanded_acceleration};
use crate::pose_estimator::{self, PoseEstimator};

/// Platform states: x, y, ψ, then ν (u, v, r), then per jet (T_eng, ω_sh, φ).
const PLANT_STATES: usize = 15;
const AXES: [&str; 3] = ["surge", "sway", "yaw"];

/// One axis's loop broken at the law's output.
#[derive(Debug, Clone, Serialize)]
pub struct AxisMargins {
    /// `surge`, `sway` or `yaw`.
    pub axis: &'static str,
    /// The gain crossover, rad/s (none if |L| never falls through 1).
    pub crossover_radps: Option<f64>,
    /// The phase margin at the crossover, degrees.
    pub phase_margin_deg: Option<f64>,
    /// The gain margin at the first phase crossing of −180° above the crossover, dB.
    pub gain_margin_db: Option<f64>,
}

/// The analysis at one ω_n.
#[derive(Debug, Clone, Serialize)]
pub struct AnalysisRow {
    /// ω_n of (22), rad/s.
    pub omega_n: f64,
    /// The estimator's name.
    pub estimator: &'static str,
    /// Every closed-loop pole inside the unit circle.
    pub stable: bool,
    /// The smallest damping ratio among the closed-loop poles' continuous equivalents.
    pub damping: f64,
    /// The smallest over the three axes.
    pub phase_margin_deg: Option<f64>,
    /// The smallest over the three axes.
    pub gain_margin_db: Option<f64>,
    /// The surge loop's gain crossover (the three axes share the gains).
    pub crossover_radps: Option<f64>,
    /// Continuous equivalents (re, im) of the closed-loop poles with im ≥ 0, slowest first.
    pub poles: Vec<[f64; 2]>,
    /// Each axis's margins.
    pub axes: Vec<AxisMargins>,
}

/// The linearised closed loop at one ω_n.
pub struct LinearLoop {
    /// ω_n of (22), rad/s.
    pub omega_n: f64,
    /// The fix interval T, s: the loop's sample time.
    pub sample_s: f64,
    /// z_{k+1} = A z_k, z = (plant states, estimator states, integral of the error).
    pub a: DMatrix<f64>,
    eq: Equilibrium,
}

struct Equilibrium {
    cfg: ControllerConfig,
    /// The loop's own step, steering to the origin (z is the perturbation from the target).
    step: ControlStep,
    allocator: Allocator,
    estimator: Box<dyn PoseEstimator>,
    /// The estimator's state at the equilibrium.
    est_eq: Vec<f64>,
    integral: Vector3<f64>,
    thrust: [f64; 3],
    azimuth: [f64; 3],
    side: IdleSide,
    phi: DMatrix<f64>,
    gamma: DMatrix<f64>,
}

/// Where the loop is linearised: the body force/torque the jets hold on average (what the
/// integral has learnt: current, wind), and the water's speed past the cylinders; both zero in
/// calm water.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct OperatingPoint {
    /// The mean body force and torque the jets hold (N, N, N m).
    pub force_body: Vector3<f64>,
    /// Relative current speed, m/s: the quadratic drag of (5a) linearised about it gives the
    /// platform damping (the cross-flow value C_d ρ D' w₀ per cylinder, the smaller of the
    /// two, so the analysis errs toward less damping). 0 leaves the platform undamped.
    pub current_mps: f64,
}

const T0: f64 = 1000.0;

impl Equilibrium {
    fn new(cfg: &ControllerConfig, op: OperatingPoint) -> Result<Self, ConfigError> {
        cfg.validate()?;
        let (geometry, allocator) = Allocator::for_config(cfg)?;
        let pump = PumpJet::new(&cfg.jets);
        let step = ControlStep::new(cfg, geometry.clone(), Vector3::zeros());
        let (model, gains) = (&step.model, &step.gains);
        let sample_s = 1.0 / cfg.estimator.fix_rate_hz;
        let q0 = op.force_body;
        let a0 = allocator.allocate(&q0);
        // At rest on target the law's output is M f_fb = M k_i ∫e: the integral holds q0.
        let integral = model.mass_matrix_inverse * q0 / gains.ki;
        let accel0 =
            commanded_acceleration(model, &Vector3::zeros(), &Vector3::zeros(), &a0.achieved);
        let mut estimator =
            pose_estimator::build(&cfg.estimator, cfg.omega_n, cfg.jets.thrust_lag_s());
        let est_eq = estimator.equilibrium(T0 - sample_s, sample_s, &accel0);
        let (phi, gamma) = plant_discrete(
            cfg,
            &geometry,
            &pump,
            (&a0.thrust_n, &a0.azimuth_rad),
            op.current_mps,
            sample_s,
        );
        Ok(Self {
            cfg: cfg.clone(),
            step,
            allocator,
            estimator,
            est_eq,
            integral,
            thrust: a0.thrust_n,
            azimuth: a0.azimuth_rad,
            side: a0.idle_side,
            phi,
            gamma,
        })
    }

    /// One fix interval of the loop from perturbation `z`; `broken` replaces axis j's q_c by
    /// q0_j + w and returns the law's own q_c_j − q0_j alongside.
    fn step(&self, z: &DVector<f64>, broken: Option<(usize, f64)>) -> (DVector<f64>, f64) {
        let t = 1.0 / self.cfg.estimator.fix_rate_hz;
        let n = self.est_eq.len();
        let x = z.rows(0, PLANT_STATES);
        let mut est = self.estimator.boxed_clone();
        let s: Vec<f64> = (0..n)
            .map(|k| self.est_eq[k] + z[PLANT_STATES + k])
            .collect();
        est.set_state(&s, T0 - t);
        let mut law = LawState {
            error_integral: self.integral
                + Vector3::new(
                    z[PLANT_STATES + n],
                    z[PLANT_STATES + n + 1],
                    z[PLANT_STATES + n + 2],
                ),
        };
        let input = StepInput {
            t_s: T0,
            measured: Vector3::new(x[0], x[1], x[2]),
            dt_s: t,
            saturated: false,
            // The wind feed-forward is fed by the wind, not the state: outside the loop.
            wind_load: Vector3::zeros(),
        };
        let q0 = self.q0();
        let mut returned = 0.0;
        let alloc = self
            .step
            .run(est.as_mut(), &mut law, &input, |q_c| {
                let mut demand = *q_c;
                if let Some((j, w)) = broken {
                    returned = q_c[j] - q0[j];
                    demand[j] = q0[j] + w;
                }
                self.allocator.allocate_on(&demand, self.side)
            })
            .allocation;
        let mut u = DVector::zeros(6);
        for i in 0..3 {
            u[i] = alloc.thrust_n[i] - self.thrust[i];
            u[3 + i] = wrap_pi(alloc.azimuth_rad[i] - self.azimuth[i]);
        }
        let mut out = DVector::zeros(z.len());
        out.rows_mut(0, PLANT_STATES)
            .copy_from(&(&self.phi * x + &self.gamma * u));
        let s = est.state();
        for k in 0..n {
            out[PLANT_STATES + k] = s[k] - self.est_eq[k];
        }
        for i in 0..3 {
            out[PLANT_STATES + n + i] = law.error_integral[i] - self.integral[i];
        }
        (out, returned)
    }

    fn q0(&self) -> Vector3<f64> {
        self.step.model.mass_matrix * self.integral * self.step.gains.ki
    }
}

/// The continuous linear plant about the operating jets, discretised with a zero-order hold:
/// (Φ, Γ) with inputs (thrust_A..C, azimuth_A..C) perturbations.
fn plant_discrete(
    cfg: &ControllerConfig,
    geometry: &Geometry,
    pump: &PumpJet,
    (thrust, azimuth): (&[f64; 3], &[f64; 3]),
    current_mps: f64,
    sample_s: f64,
) -> (DMatrix<f64>, DMatrix<f64>) {
    let jets = &cfg.jets;
    let m_inv = geometry
        .mass_matrix()
        .try_inverse()
        .unwrap_or_else(nalgebra::Matrix3::zeros);
    let j = allocation_matrix(geometry);
    let n = PLANT_STATES;
    let mut a = DMatrix::<f64>::zeros(n, n);
    let mut b = DMatrix::<f64>::zeros(n, 6);
    for k in 0..3 {
        a[(k, 3 + k)] = 1.0;
    }
    // Linearised drag: per cylinder C_d ρ D' w₀ against its own velocity (ν_xy + r ẑ × s_i).
    let p = &geometry.params;
    let per_cylinder =
        p.drag_coefficient * p.water_density_kgm3 * geometry.drag_bracket * current_mps.abs();
    let arm2: f64 = geometry
        .cylinder_positions
        .iter()
        .map(|s| s.norm_squared())
        .sum();
    let damping = nalgebra::Matrix3::from_diagonal(&Vector3::new(
        3.0 * per_cylinder,
        3.0 * per_cylinder,
        per_cylinder * arm2,
    ));
    let md = -(m_inv * damping);
    for r in 0..3 {
        for c in 0..3 {
            a[(3 + r, 3 + c)] = md[(r, c)];
        }
    }
    let b_load = pump.load_coefficient;
    let k_gov = jets.governor_gain_nm_per_radps;
    let tau_d = jets.engine_time_constant_s.max(1e-6);
    let inertia = jets.rotor_inertia_kgm2;
    for i in 0..3 {
        let (s, c) = azimuth[i].sin_cos();
        let col_x = j.column(2 * i);
        let col_y = j.column(2 * i + 1);
        // q = J (f sin φ, f cos φ): ∂q/∂f and ∂q/∂φ at the operating jet.
        let dq_df = col_x * s + col_y * c;
        let dq_dphi = (col_x * c - col_y * s) * thrust[i];
        let w0 = pump.shaft_speed_for_thrust(thrust[i]);
        let x = w0 / pump.max_shaft_speed_radps;
        // Thrust ∝ ω²: dT/dω; and the inverse curve's slope dω_des/df_des.
        let dt_dw = 2.0 * pump.max_thrust_n * x / pump.max_shaft_speed_radps;
        let dw_df = if dt_dw > 0.0 { 1.0 / dt_dw } else { 0.0 };
        let (it, iw, ip) = (6 + 3 * i, 7 + 3 * i, 8 + 3 * i);
        let acc_w = m_inv * dq_df * dt_dw;
        let acc_p = m_inv * dq_dphi;
        for r in 0..3 {
            a[(3 + r, iw)] = acc_w[r];
            a[(3 + r, ip)] = acc_p[r];
        }
        // Governor: T_dem = T_f(ω_des) + K (ω_des − ω); engine lag τ_d; I ω̇ = T − b ω.
        a[(it, it)] = -1.0 / tau_d;
        a[(it, iw)] = -k_gov / tau_d;
        b[(it, i)] = (b_load + k_gov) * dw_df / tau_d;
        a[(iw, it)] = 1.0 / inertia;
        a[(iw, iw)] = -b_load / inertia;
        // Azimuth (10).
        let tau_phi = jets.azimuth_time_constant_s.max(1e-6);
        a[(ip, ip)] = -1.0 / tau_phi;
        b[(ip, 3 + i)] = 1.0 / tau_phi;
    }
    // exp([[A, B], [0, 0]] T) = [[Φ, Γ], [0, I]].
    let mut aug = DMatrix::<f64>::zeros(n + 6, n + 6);
    aug.view_mut((0, 0), (n, n)).copy_from(&a);
    aug.view_mut((0, n), (n, 6)).copy_from(&b);
    let e = (aug * sample_s).exp();
    (
        e.view((0, 0), (n, n)).into_owned(),
        e.view((0, n), (n, 6)).into_owned(),
    )
}

/// Central-difference step for state k: scaled to the state's kind.
fn probe_size(k: usize) -> f64 {
    match k {
        k if (6..PLANT_STATES).contains(&k) && (k - 6) % 3 == 0 => 1e-3, // engine torque, N m
        _ => 1e-6,
    }
}

impl LinearLoop {
    /// The loop of `cfg` linearised about `op`: A by central differences of one fix interval
    /// of the controller's own [`ControlStep`] against the plant's exact discretisation.
    pub fn new(cfg: &ControllerConfig, op: OperatingPoint) -> Result<Self, ConfigError> {
        let eq = Equilibrium::new(cfg, op)?;
        let dim = PLANT_STATES + eq.est_eq.len() + 3;
        let mut a = DMatrix::zeros(dim, dim);
        for k in 0..dim {
            let h = probe_size(k);
            let mut zp = DVector::zeros(dim);
            zp[k] = h;
            let zm = -zp.clone();
            let d = (eq.step(&zp, None).0 - eq.step(&zm, None).0) / (2.0 * h);
            a.set_column(k, &d);
        }
        Ok(Self {
            omega_n: cfg.omega_n,
            sample_s: 1.0 / cfg.estimator.fix_rate_hz,
            a,
            eq,
        })
    }

    /// The number of states z: the plant's, the estimator's and the law's integral.
    pub fn dimension(&self) -> usize {
        self.a.nrows()
    }

    /// The closed-loop poles z.
    pub fn poles(&self) -> Vec<Complex<f64>> {
        self.a.complex_eigenvalues().iter().copied().collect()
    }

    /// The state a first fix at pose `start` (x, y, ψ offsets from the target, at rest)
    /// leaves: the platform there, the estimators initialised by that one fix.
    pub fn initial_state(&self, start: Vector3<f64>) -> DVector<f64> {
        let cfg = &self.eq.cfg;
        let mut fresh =
            pose_estimator::build(&cfg.estimator, self.omega_n, cfg.jets.thrust_lag_s());
        let mut z = DVector::zeros(self.dimension());
        for i in 0..3 {
            z[i] = start[i];
        }
        fresh.update(T0 - self.sample_s, &start);
        for (k, v) in fresh.state().iter().enumerate() {
            z[PLANT_STATES + k] = v - self.eq.est_eq[k];
        }
        z
    }

    /// The pose (x, y, ψ) at each fix of the linear loop's free response from `z0`.
    pub fn response(&self, z0: &DVector<f64>, fixes: usize) -> Vec<Vector3<f64>> {
        let mut z = z0.clone();
        let mut out = Vec::with_capacity(fixes);
        for _ in 0..fixes {
            out.push(Vector3::new(z[0], z[1], z[2]));
            z = &self.a * z;
        }
        out
    }

    /// The loop gain L(e^{jωT}) of axis `axis` broken at the law's output, at each ω.
    pub fn loop_gain(&self, axis: usize, omegas: &[f64]) -> Vec<Complex<f64>> {
        let dim = self.dimension();
        let mut a = DMatrix::zeros(dim, dim);
        let mut c = DVector::zeros(dim);
        for k in 0..dim {
            let h = probe_size(k);
            let mut zp = DVector::zeros(dim);
            zp[k] = h;
            let zm = -zp.clone();
            let (fp, rp) = self.eq.step(&zp, Some((axis, 0.0)));
            let (fm, rm) = self.eq.step(&zm, Some((axis, 0.0)));
            a.set_column(k, &((fp - fm) / (2.0 * h)));
            c[k] = (rp - rm) / (2.0 * h);
        }
        let h = 1.0;
        let zero = DVector::zeros(dim);
        let b = (self.eq.step(&zero, Some((axis, h))).0 - self.eq.step(&zero, Some((axis, -h))).0)
            / (2.0 * h);
        let ac = a.map(|v| Complex::new(v, 0.0));
        let bc = b.map(|v| Complex::new(v, 0.0));
        omegas
            .iter()
            .map(|&w| {
                let z = Complex::from_polar(1.0, w * self.sample_s);
                let m = DMatrix::<Complex<f64>>::identity(dim, dim) * z - &ac;
                let x = m.lu().solve(&bc).unwrap_or_else(|| DVector::zeros(dim));
                let g: Complex<f64> = (0..dim).map(|k| x[k] * c[k]).sum();
                -g
            })
            .collect()
    }

    /// Crossover, phase margin and gain margin of one axis.
    pub fn margins(&self, axis: usize) -> AxisMargins {
        let nyquist = std::f64::consts::PI / self.sample_s;
        let n = 1500;
        let (lo, hi) = (1e-4f64, nyquist * 0.999);
        let omegas: Vec<f64> = (0..n)
            .map(|i| lo * (hi / lo).powf(i as f64 / (n - 1) as f64))
            .collect();
        let l = self.loop_gain(axis, &omegas);
        // Unwrapped phase, referred to the low-frequency triple integrator's −270°.
        let mut phase = Vec::with_capacity(n);
        let mut prev = l[0].arg().to_degrees();
        if prev > -90.0 {
            prev -= 360.0;
        }
        phase.push(prev);
        for g in &l[1..] {
            let mut p = g.arg().to_degrees();
            while p - prev > 180.0 {
                p -= 360.0;
            }
            while p - prev < -180.0 {
                p += 360.0;
            }
            phase.push(p);
            prev = p;
        }
        let mag: Vec<f64> = l.iter().map(|g| g.norm()).collect();
        // The gain crossover: the last fall of |L| through 1.
        let cross = (1..n).rev().find(|&i| mag[i - 1] >= 1.0 && mag[i] < 1.0);
        let interp = |i: usize, v: &[f64], target: f64| {
            let f = (target - v[i - 1]) / (v[i] - v[i - 1]);
            let f = if f.is_finite() {
                f.clamp(0.0, 1.0)
            } else {
                0.0
            };
            (omegas[i - 1] * (omegas[i] / omegas[i - 1]).powf(f), f)
        };
        let (crossover, pm) = match cross {
            Some(i) => {
                let lm: Vec<f64> = mag.iter().map(|m| m.ln()).collect();
                let (w, f) = interp(i, &lm, 0.0);
                let p = phase[i - 1] + f * (phase[i] - phase[i - 1]);
                (Some(w), Some(180.0 + p))
            }
            None => (None, None),
        };
        // Gain margin: the first phase crossing of −180° (mod 360°) above the crossover.
        let start = cross.unwrap_or(1);
        let mut gm = None;
        for i in start.max(1)..n {
            let k0 = ((phase[i - 1] + 180.0) / 360.0).floor();
            let k1 = ((phase[i] + 180.0) / 360.0).floor();
            if k0 != k1 {
                let level = k0.max(k1) * 360.0 - 180.0;
                let (_, f) = interp(i, &phase, level);
                let m = mag[i - 1].ln() + f * (mag[i].ln() - mag[i - 1].ln());
                gm = Some(-20.0 * m / std::f64::consts::LN_10);
                break;
            }
        }
        AxisMargins {
            axis: AXES[axis],
            crossover_radps: crossover,
            phase_margin_deg: pm,
            gain_margin_db: gm,
        }
    }

    /// Stability, damping, poles and margins at this ω_n.
    pub fn row(&self) -> AnalysisRow {
        let t = self.sample_s;
        let z = self.poles();
        let stable = z.iter().all(|p| p.norm() < 1.0);
        let mut poles: Vec<[f64; 2]> = z
            .iter()
            .filter(|p| p.norm() > 1e-9 && p.im >= 0.0)
            .map(|p| {
                let s = p.ln() / t;
                [s.re, s.im]
            })
            .collect();
        poles.sort_by(|a, b| a[0].hypot(a[1]).total_cmp(&b[0].hypot(b[1])));
        let damping = poles
            .iter()
            .map(|p| -p[0] / p[0].hypot(p[1]))
            .fold(1.0f64, f64::min);
        let axes: Vec<AxisMargins> = (0..3).map(|a| self.margins(a)).collect();
        let min_opt =
            |f: &dyn Fn(&AxisMargins) -> Option<f64>| axes.iter().filter_map(f).reduce(f64::min);
        AnalysisRow {
            omega_n: self.omega_n,
            estimator: self.eq.cfg.estimator.kind.name(),
            stable,
            damping,
            phase_margin_deg: min_opt(&|a| a.phase_margin_deg),
            gain_margin_db: min_opt(&|a| a.gain_margin_db),
            crossover_radps: axes[0].crossover_radps,
            poles,
            axes,
        }
    }
}

/// The analysis of `cfg` at each ω_n of `grid`, about `op`.
pub fn analyze(
    cfg: &ControllerConfig,
    grid: &[f64],
    op: OperatingPoint,
) -> Result<Vec<AnalysisRow>, ConfigError> {
    grid.iter()
        .map(|&w| {
            let mut c = cfg.clone();
            c.omega_n = w;
            Ok(LinearLoop::new(&c, op)?.row())
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::EstimatorKind;

    fn cfg(kind: EstimatorKind, omega_n: f64) -> ControllerConfig {
        let mut c = ControllerConfig {
            omega_n,
            ..Default::default()
        };
        c.estimator.kind = kind;
        c
    }

    #[test]
    fn the_equilibrium_is_a_fixed_point() {
        for kind in [
            EstimatorKind::None,
            EstimatorKind::Butterworth,
            EstimatorKind::Kalman,
            EstimatorKind::WaveFilter,
        ] {
            for q0 in [Vector3::zeros(), Vector3::new(8000.0, -3000.0, 2e4)] {
                let eq = Equilibrium::new(
                    &cfg(kind, 0.04),
                    OperatingPoint {
                        force_body: q0,
                        current_mps: 0.5,
                    },
                )
                .unwrap();
                let dim = PLANT_STATES + eq.est_eq.len() + 3;
                let (z, _) = eq.step(&DVector::zeros(dim), None);
                assert!(z.amax() < 1e-9, "{kind:?} {q0}: {}", z.amax());
            }
        }
    }

    #[test]
    fn ideal_loop_has_the_triple_pole_and_its_crossover() {
        // Exact measurements and nearly ideal jets: the design's triple pole at −ω_n, and the
        // crossover at 3.06 ω_n.
        let mut c = cfg(EstimatorKind::None, 0.04);
        c.estimator.fix_rate_hz = 50.0;
        c.jets.azimuth_time_constant_s = 0.01;
        c.jets.engine_time_constant_s = 0.005;
        c.jets.governor_gain_nm_per_radps = 20_000.0;
        let l = LinearLoop::new(&c, OperatingPoint::default()).unwrap();
        let row = l.row();
        assert!(row.stable);
        let slow: Vec<&[f64; 2]> = row
            .poles
            .iter()
            .filter(|p| p[0].hypot(p[1]) < 0.1)
            .collect();
        // Three per axis; `poles` lists one of each conjugate pair, so 2 per axis.
        assert_eq!(slow.len(), 6, "{slow:?}");
        // A triple pole splits by the cube root of any perturbation: here the sampling's
        // half-interval lags (0.01 s) give ~(k_d T/2)^(1/3) ω_n ≈ 0.1 ω_n. Its centre stays.
        let (mut sum, mut count) = (0.0, 0.0);
        for p in &slow {
            assert!((p[0].hypot(p[1]) / 0.04 - 1.0).abs() < 0.2, "{p:?}");
            let k = if p[1] > 0.0 { 2.0 } else { 1.0 };
            sum += k * p[0];
            count += k;
        }
        assert!(
            (sum / count / -0.04 - 1.0).abs() < 0.02,
            "centre {}",
            sum / count
        );
        let w_c = row.crossover_radps.unwrap();
        assert!(
            (w_c / 0.04 - crate::estimator::CROSSOVER_PER_OMEGA_N).abs() < 0.05,
            "{w_c}"
        );
    }

    #[test]
    fn the_default_controller_keeps_its_design_from_0_02_to_0_11() {
        let grid: Vec<f64> = (2..=11).map(|k| k as f64 / 100.0).collect();
        let rows = analyze(
            &ControllerConfig::default(),
            &grid,
            OperatingPoint::default(),
        )
        .unwrap();
        for r in &rows {
            assert_eq!(r.estimator, "kalman");
            assert!(r.stable, "ω_n {}: unstable", r.omega_n);
            assert!(r.damping >= 0.6, "ω_n {}: ζ {}", r.omega_n, r.damping);
            assert!(r.phase_margin_deg.unwrap() >= 45.0, "ω_n {}", r.omega_n);
        }
        // Under a mean load too (≈ 4 kN a jet against set B's current and wind), in its
        // 0.5 m/s current.
        let op = OperatingPoint {
            force_body: Vector3::new(-12_000.0, 6_000.0, 0.0),
            current_mps: 0.5,
        };
        let r = &analyze(&ControllerConfig::default(), &[0.04], op).unwrap()[0];
        assert!(r.stable && r.damping >= 0.6, "{r:?}");
    }

    #[test]
    fn the_old_filter_is_what_made_the_loop_oscillate() {
        // §6.1's Butterworth at the old 0.05 Hz: 32° of lag at the crossover. Lightly damped
        // at the design point and unstable from 0.08 even with today's faster jets.
        let mut c = cfg(EstimatorKind::Butterworth, 0.04);
        c.estimator.butterworth.cutoff_hz = Some(0.05);
        let rows = analyze(&c, &[0.04, 0.08], OperatingPoint::default()).unwrap();
        assert!(
            rows[0].stable && rows[0].damping < 0.4,
            "{}",
            rows[0].damping
        );
        assert!(!rows[1].stable);
        // The same loop with the cutoff from the loop's rule is stable at both.
        c.estimator.butterworth.cutoff_hz = None;
        for r in analyze(&c, &[0.04, 0.08], OperatingPoint::default()).unwrap() {
            assert!(
                r.stable && r.damping > 0.6,
                "ω_n {}: ζ {}",
                r.omega_n,
                r.damping
            );
        }
        // And the old governor (K_m = 50, a 2.6 s thrust lag) caps even the Kalman loop.
        let mut c = cfg(EstimatorKind::Kalman, 0.04);
        c.jets.governor_gain_nm_per_radps = 50.0;
        let r = &analyze(&c, &[0.04], OperatingPoint::default()).unwrap()[0];
        assert!(r.stable && r.damping < 0.5, "ζ {}", r.damping);
    }

    #[test]
    fn the_wave_filter_keeps_the_loops_damping() {
        // The resonator sits 8 crossovers above the loop at ω_n = 0.04 (config.rs, notch_depth)
        // and the LF part is slower than the Kalman filter's (its bandwidths, config.rs): the
        // loop is stable over the analysed range, ζ ≥ 0.6 at 0.04 (issue 25), and its phase
        // margin no smaller than the Kalman filter's less 2°.
        let grid = [0.02, 0.04, 0.07, 0.11];
        let wave = analyze(
            &cfg(EstimatorKind::WaveFilter, 0.04),
            &grid,
            OperatingPoint::default(),
        )
        .unwrap();
        let kalman = analyze(
            &cfg(EstimatorKind::Kalman, 0.04),
            &grid,
            OperatingPoint::default(),
        )
        .unwrap();
        for (w, k) in wave.iter().zip(&kalman) {
            assert!(w.stable, "ω_n {}", w.omega_n);
            assert_eq!(w.estimator, "wave-filter");
            let (pw, pk) = (w.phase_margin_deg.unwrap(), k.phase_margin_deg.unwrap());
            assert!(pw > pk - 2.0, "ω_n {}: PM {pw} vs {pk}", w.omega_n);
        }
        assert!(wave[1].damping >= 0.6, "ζ {}", wave[1].damping);
    }
}
