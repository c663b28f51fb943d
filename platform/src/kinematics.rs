//! Plane kinematics (1) and the velocities and accelerations of body points (3).

use nalgebra::{Matrix3, Vector2, Vector3};
use std::f64::consts::{PI, TAU};

/// ᴵR_B of (1d): body → inertial rotation for heading ψ.
pub fn rotation(psi: f64) -> Matrix3<f64> {
    let (s, c) = psi.sin_cos();
    Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
}

/// Wraps an angle to (−π, π].
pub fn wrap_pi(angle: f64) -> f64 {
    let a = (angle + PI).rem_euclid(TAU) - PI;
    if a <= -PI { a + TAU } else { a }
}

/// Velocity of the body point at `s` (from G, in {B}), in {B}: (3a), (3c), (3e).
pub fn point_velocity(nu: &Vector3<f64>, s: &Vector2<f64>) -> Vector2<f64> {
    Vector2::new(nu.x - nu.z * s.y, nu.y + nu.z * s.x)
}

/// Acceleration of the body point at `s` as the paper's (3b), (3d), (3f) write it:
/// the time derivative of its body-frame velocity components, α = ṙ. The rigid-body transport
/// term ω × v is deliberately not here; see [`crate::Geometry::transport_q`].
pub fn point_acceleration(
    nu: &Vector3<f64>,
    nu_dot: &Vector3<f64>,
    s: &Vector2<f64>,
) -> Vector2<f64> {
    let (r, alpha) = (nu.z, nu_dot.z);
    Vector2::new(
        nu_dot.x - alpha * s.y - r * r * s.x,
        nu_dot.y + alpha * s.x - r * r * s.y,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Geometry;

    #[test]
    fn point_kinematics_match_the_papers_3a_to_3f() {
        let g = Geometry::paper();
        let (d_ad, d_ae, d_bf, l_bc) = (g.d_ad, g.d_ae, g.d_bf, 35.0);
        let nu = Vector3::new(0.3, -0.2, 0.04);
        let nu_dot = Vector3::new(0.01, 0.02, -0.003);
        let (u, v, r) = (nu.x, nu.y, nu.z);
        let (ud, vd, al) = (nu_dot.x, nu_dot.y, nu_dot.z);
        let expect_v = [
            Vector2::new(u + r * (l_bc / 2.0 - d_bf), v + r * d_ae),
            Vector2::new(u - r * d_bf, v - r * (d_ad - d_ae)),
            Vector2::new(u + r * (l_bc - d_bf), v - r * (d_ad - d_ae)),
        ];
        let expect_a = [
            Vector2::new(
                ud - al * (d_bf - l_bc / 2.0) - r * r * d_ae,
                vd + al * d_ae - r * r * (d_bf - l_bc / 2.0),
            ),
            Vector2::new(
                ud - al * d_bf + r * r * (d_ad - d_ae),
                vd - al * (d_ad - d_ae) - r * r * d_bf,
            ),
            Vector2::new(
                ud + al * (l_bc - d_bf) + r * r * (d_ad - d_ae),
                vd - al * (d_ad - d_ae) + r * r * (l_bc - d_bf),
            ),
        ];
        for i in 0..3 {
            let s = g.cylinder_positions[i];
            assert!((point_velocity(&nu, &s) - expect_v[i]).norm() < 1e-12);
            assert!((point_acceleration(&nu, &nu_dot, &s) - expect_a[i]).norm() < 1e-12);
        }
    }

    #[test]
    fn rotation_is_orthonormal_and_wrap_is_in_range() {
        let r = rotation(1.234);
        assert!((r * r.transpose() - Matrix3::identity()).norm() < 1e-15);
        for a in [-10.0, -PI, 0.0, PI, 3.5, 100.0] {
            let w = wrap_pi(a);
            assert!(w > -PI && w <= PI);
            assert!(((a - w) / TAU - ((a - w) / TAU).round()).abs() < 1e-9);
        }
    }
}
