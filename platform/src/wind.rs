//! Wind loads (15) with coefficient tables C_X, C_Y, C_T for this platform: the plant's "true"
//! wind load and, from its own parameters, the controller's wind feed-forward.
//!
//! The paper takes C_X, C_Y, C_T "from tables" (Fossen 1994; Isherwood 1972), but those tables
//! are for merchant ships, not a triangle on three cylinders. The tables here are built, once,
//! by the member build-up method of API RP 2A (the paper's own reference for the
//! hydrodynamics): each above-water member takes a drag force ½ ρ C_s A V² along the relative
//! wind, with API's shape coefficients C_s = 0.5 for cylindrical sections and 1.5 for beams.
//! The members assumed for this platform:
//! - the dry part of each upper cylinder (diameter 2R_uc, height h from (4)), C_s = 0.5,
//!   acting at the cylinder's axis;
//! - a deck girder along each side of the triangle, `deck_girder_height_m` tall (2 m assumed;
//!   the paper gives no deck drawing), C_s = 1.5, projected normal to the wind, acting at the
//!   side's midpoint.
//!
//! Shielding of one member by another and lift are ignored (conservative). The areas of (15)
//! follow from the same members: A_T is the frontal (wind along x_b) and A_L the lateral (wind
//! along y_b) projected area, and L = d_AD. Coefficients are tabulated every 5° of γ_R and
//! interpolated linearly. γ_R is the direction the relative wind blows toward, in {B} from
//! x_b counter-clockwise: γ_R = 0 pushes toward +x_b, so C_X(0) > 0. V_R is in m/s (the paper
//! says knots, which with ρ in kg/m³ would not give newtons).

use nalgebra::{Vector2, Vector3};
use std::f64::consts::{PI, TAU};

use crate::Geometry;

const CYLINDER_SHAPE_COEFFICIENT: f64 = 0.5;
const BEAM_SHAPE_COEFFICIENT: f64 = 1.5;
const TABLE_STEP_DEG: f64 = 5.0;

#[derive(Debug, Clone, Copy)]
struct Member {
    /// Point of action in {B}.
    at: Vector2<f64>,
    /// Drag area for cylinders (direction-independent), or girder length × height.
    area: f64,
    /// Unit vector along a girder; `None` for an axisymmetric cylinder.
    along: Option<Vector2<f64>>,
    shape: f64,
}

/// The coefficient tables of (15) and the reference areas they are normalised by.
#[derive(Debug, Clone)]
pub struct WindCoefficients {
    /// γ_R grid, rad, from −π to π inclusive.
    pub gamma: Vec<f64>,
    /// C_X of (15a) at each γ_R of `gamma`, normalised by A_T.
    pub c_x: Vec<f64>,
    /// C_Y of (15b) at each γ_R of `gamma`, normalised by A_L.
    pub c_y: Vec<f64>,
    /// C_T of (15c) at each γ_R of `gamma`, normalised by A_L L.
    pub c_t: Vec<f64>,
    /// Transverse (frontal) projected area A_T, m².
    pub a_t: f64,
    /// Lateral projected area A_L, m².
    pub a_l: f64,
    /// Overall length L, m.
    pub length: f64,
    /// ρ, air density, kg/m³ (Table 1: 1.22).
    pub air_density: f64,
}

fn members(geometry: &Geometry, deck_girder_height_m: f64) -> Vec<Member> {
    let p = &geometry.params;
    let mut m: Vec<Member> = geometry
        .cylinder_positions
        .iter()
        .map(|&at| Member {
            at,
            area: 2.0 * p.r_uc_m * geometry.freeboard,
            along: None,
            shape: CYLINDER_SHAPE_COEFFICIENT,
        })
        .collect();
    let s = geometry.cylinder_positions;
    for (a, b) in [(0, 1), (0, 2), (1, 2)] {
        let d = s[b] - s[a];
        m.push(Member {
            at: (s[a] + s[b]) / 2.0,
            area: d.norm() * deck_girder_height_m,
            along: Some(d.normalize()),
            shape: BEAM_SHAPE_COEFFICIENT,
        });
    }
    m
}

/// Force and moment about G of the members for unit dynamic pressure (½ρV² = 1) with the wind
/// blowing toward γ in {B}.
fn unit_load(members: &[Member], gamma: f64) -> Vector3<f64> {
    let dir = Vector2::new(gamma.cos(), gamma.sin());
    let mut q = Vector3::zeros();
    for m in members {
        let projected = match m.along {
            None => m.area,
            Some(t) => m.area * (t.x * dir.y - t.y * dir.x).abs(),
        };
        let f = dir * (m.shape * projected);
        q += Vector3::new(f.x, f.y, m.at.x * f.y - m.at.y * f.x);
    }
    q
}

fn projected_area(members: &[Member], gamma: f64) -> f64 {
    let dir = Vector2::new(gamma.cos(), gamma.sin());
    members
        .iter()
        .map(|m| match m.along {
            None => m.area,
            Some(t) => m.area * (t.x * dir.y - t.y * dir.x).abs(),
        })
        .sum()
}

impl WindCoefficients {
    /// The tables for `geometry` by the member build-up of the module's text, every 5° of γ_R,
    /// with deck girders `deck_girder_height_m` tall, m.
    pub fn for_platform(geometry: &Geometry, deck_girder_height_m: f64) -> Self {
        let ms = members(geometry, deck_girder_height_m);
        let a_t = projected_area(&ms, 0.0);
        let a_l = projected_area(&ms, PI / 2.0);
        let length = geometry.d_ad;
        let n = (360.0 / TABLE_STEP_DEG).round() as usize;
        let mut t = Self {
            gamma: vec![],
            c_x: vec![],
            c_y: vec![],
            c_t: vec![],
            a_t,
            a_l,
            length,
            air_density: geometry.params.air_density_kgm3,
        };
        for i in 0..=n {
            let g = -PI + TAU * i as f64 / n as f64;
            let q = unit_load(&ms, g);
            t.gamma.push(g);
            t.c_x.push(q.x / a_t);
            t.c_y.push(q.y / a_l);
            t.c_t.push(q.z / (a_l * length));
        }
        t
    }

    /// (C_X, C_Y, C_T) at γ_R, linearly interpolated.
    pub fn coefficients(&self, gamma_r: f64) -> (f64, f64, f64) {
        let g = crate::wrap_pi(gamma_r);
        let step = TAU / (self.gamma.len() - 1) as f64;
        let x = ((g + PI) / step).clamp(0.0, (self.gamma.len() - 1) as f64);
        let i = (x.floor() as usize).min(self.gamma.len() - 2);
        let w = x - i as f64;
        let lerp = |v: &[f64]| v[i] * (1.0 - w) + v[i + 1] * w;
        (lerp(&self.c_x), lerp(&self.c_y), lerp(&self.c_t))
    }

    /// q_wind of (8d) by (15), for the relative wind `relative_wind_body` (m/s, in {B}: the
    /// wind's velocity minus the platform's).
    pub fn load(&self, relative_wind_body: &Vector2<f64>) -> Vector3<f64> {
        let v2 = relative_wind_body.norm_squared();
        if v2 == 0.0 {
            return Vector3::zeros();
        }
        let gamma = relative_wind_body.y.atan2(relative_wind_body.x);
        let (cx, cy, ct) = self.coefficients(gamma);
        let q = 0.5 * self.air_density * v2;
        Vector3::new(
            cx * q * self.a_t,
            cy * q * self.a_l,
            ct * q * self.a_l * self.length,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tables_are_symmetric_for_the_symmetric_platform() {
        let w = WindCoefficients::for_platform(&Geometry::paper(), 2.0);
        let (cx0, cy0, _) = w.coefficients(0.0);
        assert!(cx0 > 0.0 && cy0.abs() < 1e-12);
        let (cx90, cy90, _) = w.coefficients(PI / 2.0);
        assert!(cx90.abs() < 1e-12 && cy90 > 0.0);
        // Mirror in x_b: C_Y and C_T change sign with γ, C_X does not.
        for g in [0.3, 1.1, 2.5] {
            let (a, b) = (w.coefficients(g), w.coefficients(-g));
            assert!(
                (a.0 - b.0).abs() < 1e-12 && (a.1 + b.1).abs() < 1e-12 && (a.2 + b.2).abs() < 1e-12
            );
        }
        assert!(
            w.a_t > 100.0 && w.a_l > 100.0,
            "A_T {} A_L {}",
            w.a_t,
            w.a_l
        );
    }
}
