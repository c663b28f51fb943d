//! Hydrodynamic loads of the water on the three cylinders, (5a)–(6), split as (8a) does: the
//! added-mass term on the cylinders' own acceleration lives in M and q (platform crate); what
//! is here is q_wat, the inertia terms of the water's acceleration and the quadratic drag.

use nalgebra::{Vector2, Vector3};
use std::f64::consts::PI;

use platform::{Geometry, point_velocity};

/// Water velocity normal to the cylinder axis (current + wave, (5b)) and the water's
/// acceleration at one cylinder, both in {B}.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct WaterAtCylinder {
    /// v_wat⊥ of (5b): current plus the waves' orbital velocity averaged over the wet column,
    /// m/s, in {B}.
    pub velocity: Vector2<f64>,
    /// dv_wat⊥/dt: the waves' orbital acceleration averaged over the wet column, m/s², in {B}
    /// (the current's own rate of change is not included).
    pub acceleration: Vector2<f64>,
}

/// q_wat of (8a): for each cylinder
/// `f = (1 + C_a) π ρ_w [R_uc²(H_uc − h) + R_lc² H_lc] a_wat
///     + C_d ρ_w [R_uc(H_uc − h) + R_lc H_lc] ‖v_wat − v_i‖ (v_wat − v_i)`,
///
/// the first two terms of (5a) on the water's acceleration and its drag term, with the moment
/// s_i × f of (6). The vertical cylinders' axes are z_b, so the normal component of the water
/// velocity is all of its horizontal part.
pub fn water_load(
    geometry: &Geometry,
    nu: &Vector3<f64>,
    water: &[WaterAtCylinder; 3],
) -> Vector3<f64> {
    let p = &geometry.params;
    let inertia =
        (1.0 + p.added_mass_coefficient) * PI * p.water_density_kgm3 * geometry.volume_bracket;
    let drag = p.drag_coefficient * p.water_density_kgm3 * geometry.drag_bracket;
    let mut q = Vector3::zeros();
    for (s, w) in geometry.cylinder_positions.iter().zip(water) {
        let rel = w.velocity - point_velocity(nu, s);
        let f = w.acceleration * inertia + rel * (drag * rel.norm());
        q += Vector3::new(f.x, f.y, s.x * f.y - s.y * f.x);
    }
    q
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn uniform_current_on_a_still_platform_gives_three_drag_forces_and_no_moment() {
        let g = Geometry::paper();
        let v = Vector2::new(0.5, 0.0);
        let w = [WaterAtCylinder {
            velocity: v,
            acceleration: Vector2::zeros(),
        }; 3];
        let q = water_load(&g, &Vector3::zeros(), &w);
        let one = 0.8 * 1024.0 * (2.2 * g.upper_wet_length + 3.5 * 3.0) * 0.25;
        assert!((q.x - 3.0 * one).abs() < 1e-9 * one && q.y.abs() < 1e-9);
        assert!(q.z.abs() < 1e-6, "no moment about the centroid: {}", q.z);
    }
}
