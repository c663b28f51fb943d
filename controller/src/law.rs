//! The model-based DP law of §4.1: (19) with the PID feedback (20) and the triple-pole gains
//! (22), integral anti-windup by conditional integration.

use nalgebra::{Matrix3, Vector3};

use platform::{Geometry, rotation, wrap_pi};

/// Diagonal gains of (22), equal on x, y and ψ.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gains {
    /// k_p = 3ω_n², s⁻².
    pub kp: f64,
    /// k_d = 3ω_n, s⁻¹.
    pub kd: f64,
    /// k_i = ω_n³, s⁻³.
    pub ki: f64,
}

impl Gains {
    /// (22): all three poles of the error dynamics (21) at −ω_n, i.e.
    /// s³ + k_d s² + k_p s + k_i = (s + ω_n)³.
    pub fn from_omega_n(omega_n: f64) -> Self {
        Self {
            kp: 3.0 * omega_n * omega_n,
            kd: 3.0 * omega_n,
            ki: omega_n.powi(3),
        }
    }
}

/// The controller's nominal model: M (8f) and q(r) (8b) from its own platform parameters.
#[derive(Debug, Clone)]
pub struct NominalModel {
    /// The platform's geometry: cylinders, CM, masses.
    pub geometry: Geometry,
    /// M of (8f).
    pub mass_matrix: Matrix3<f64>,
    /// M⁻¹.
    pub mass_matrix_inverse: Matrix3<f64>,
}

impl NominalModel {
    /// The model of `geometry`.
    pub fn new(geometry: Geometry) -> Self {
        let mass_matrix = geometry.mass_matrix();
        // M is symmetric positive definite for any CM inside the triangle (tested in platform).
        let mass_matrix_inverse = mass_matrix.try_inverse().unwrap_or_else(Matrix3::zeros);
        Self {
            geometry,
            mass_matrix,
            mass_matrix_inverse,
        }
    }
}

/// The law's state: the integral of the error.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LawState {
    /// ∫e dt of (20), held while the allocation saturates (anti-windup).
    pub error_integral: Vector3<f64>,
}

/// What the law needs at one fix: pose and its rate in {I} (filtered), the target, and dt.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LawInput {
    /// The estimated pose η (x, y, ψ).
    pub pose: Vector3<f64>,
    /// The estimated pose rate η̇.
    pub pose_rate: Vector3<f64>,
    /// The target pose η_d.
    pub target: Vector3<f64>,
    /// The interval the error is integrated over, s (0 at a fresh start).
    pub dt_s: f64,
    /// The last allocation had to scale the demand down.
    pub saturated: bool,
}

/// (20b) with the heading error wrapped to ±π (the target may sit where ψ crosses ±180°).
pub fn pose_error(pose: &Vector3<f64>, target: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(
        target.x - pose.x,
        target.y - pose.y,
        wrap_pi(target.z - pose.z),
    )
}

/// One step of the law; returns the demanded q_c in {B} (N, N, N m).
///
/// f_fb = K_D ė + K_P e + K_I ∫e (20a) with ẍ_des = 0 and ė = −ẋ (a fixed target);
/// q_c = M Rᵀ f_fb − q(r) (19), plus −M Rᵀ Ṙ Rᵀ ẋ when `paper_rdot_term` (see the config).
///
/// Anti-windup (conditional integration): while the previous allocation was saturated, an
/// error component is not integrated when doing so would grow its integral's magnitude; it is
/// integrated when it unwinds it.
pub fn control_law(
    model: &NominalModel,
    gains: &Gains,
    state: &mut LawState,
    input: &LawInput,
    paper_rdot_term: bool,
) -> Vector3<f64> {
    let e = pose_error(&input.pose, &input.target);
    for i in 0..3 {
        let grows = e[i] * state.error_integral[i] > 0.0;
        if !(input.saturated && grows) {
            state.error_integral[i] += e[i] * input.dt_s;
        }
    }
    let e_dot = -input.pose_rate;
    let f_fb = e_dot * gains.kd + e * gains.kp + state.error_integral * gains.ki;
    let r_ib = rotation(input.pose.z);
    let r_bi = r_ib.transpose();
    let nu = r_bi * input.pose_rate;
    let mut q_c = model.mass_matrix * (r_bi * f_fb) - model.geometry.coriolis_like_q(nu.z);
    if paper_rdot_term {
        let s_nu = Vector3::new(-nu.z * nu.y, nu.z * nu.x, 0.0);
        q_c -= model.mass_matrix * s_nu;
    }
    q_c
}

/// The acceleration of the pose in {I} that a body force/torque `achieved` gives the nominal
/// model at `pose` moving at `pose_rate`: R M⁻¹ (q_c + q(r)), the inverse of (19) without its
/// feedback. For an unsaturated allocation it is f_fb itself; it is the Kalman filter's input.
pub fn commanded_acceleration(
    model: &NominalModel,
    pose: &Vector3<f64>,
    pose_rate: &Vector3<f64>,
    achieved: &Vector3<f64>,
) -> Vector3<f64> {
    let r_ib = rotation(pose.z);
    let nu = r_ib.transpose() * pose_rate;
    let q = achieved + model.geometry.coriolis_like_q(nu.z);
    r_ib * (model.mass_matrix_inverse * q)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gains_at_0_04_match_section_5_2() {
        let g = Gains::from_omega_n(0.04);
        assert!((g.kp - 0.0048).abs() < 1e-15);
        assert!((g.kd - 0.12).abs() < 1e-15);
        assert!((g.ki - 0.000064).abs() < 1e-15);
    }

    #[test]
    fn analytic_step_response_has_a_triple_pole_at_minus_omega_n() {
        // The law on the rigid-body model it assumes, M(ν̇ + S(r)ν) = q(r) + q_c, with exact
        // measurements and small steps: from e(0) = e0, ė(0) = 0, ∫e(0) = 0 the error of
        // (21) with all poles at −ω is e(t) = e0 (1 + ωt − ω²t²) e^{−ωt}.
        let model = NominalModel::new(Geometry::paper());
        let omega = 0.04;
        let gains = Gains::from_omega_n(omega);
        let m_inv = model.mass_matrix.try_inverse().unwrap();
        let e0 = Vector3::new(5.0, -3.0, 0.2);
        let target = Vector3::zeros();
        let (mut pose, mut rate) = (target - e0, Vector3::zeros());
        let mut st = LawState::default();
        let dt = 0.01;
        let mut worst: f64 = 0.0;
        for k in 0..30_000 {
            let t = k as f64 * dt;
            let expected = e0 * (1.0 + omega * t - omega * omega * t * t) * (-omega * t).exp();
            worst = worst.max((pose_error(&pose, &target) - expected).abs().max() / e0.abs().max());
            let input = LawInput {
                pose,
                pose_rate: rate,
                target,
                dt_s: dt,
                saturated: false,
            };
            let q_c = control_law(&model, &gains, &mut st, &input, false);
            // Plant: ẍ = R M⁻¹ (q + q_c) (the transport term cancels with Ṙν).
            let r = rotation(pose.z);
            let nu = r.transpose() * rate;
            let acc = r * (m_inv * (model.geometry.coriolis_like_q(nu.z) + q_c));
            rate += acc * dt;
            pose += rate * dt;
        }
        assert!(
            worst < 2e-3,
            "largest deviation from the analytic response: {worst}"
        );
    }

    #[test]
    fn anti_windup_freezes_growth_but_lets_the_integral_unwind() {
        let model = NominalModel::new(Geometry::paper());
        let g = Gains::from_omega_n(0.04);
        let mut st = LawState {
            error_integral: Vector3::new(10.0, -10.0, 0.0),
        };
        let input = LawInput {
            pose: Vector3::new(-1.0, -1.0, 0.0),
            pose_rate: Vector3::zeros(),
            target: Vector3::zeros(),
            dt_s: 0.2,
            saturated: true,
        };
        control_law(&model, &g, &mut st, &input, false);
        assert_eq!(
            st.error_integral.x, 10.0,
            "e_x = +1 would grow a positive integral"
        );
        assert!(
            (st.error_integral.y - (-9.8)).abs() < 1e-12,
            "e_y = +1 unwinds a negative one"
        );
    }
}
