//! Derived geometry (2), equilibrium draft (4), added mass, the mass matrix M (8f) and the
//! velocity-quadratic vectors of the equations of motion (8b), (8e).

use nalgebra::{Matrix3, Vector2, Vector3};
use std::f64::consts::PI;
use thiserror::Error;

use crate::params::PlatformParams;

/// The three jets / double cylinders, in the paper's order.
pub const JETS: [&str; 3] = ["A", "B", "C"];

/// One of the jets, by the paper's name (in TOML and on command lines: "A", "B", "C").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum Jet {
    /// Jet A, under the cylinder at vertex A, the apex on the symmetry axis ahead of G, (2a).
    A,
    /// Jet B, under the cylinder at the base vertex B, on the +y_b side, (2b).
    B,
    /// Jet C, under the cylinder at the base vertex C, on the −y_b side, (2c).
    C,
}

impl Jet {
    /// The three jets in the paper's order, the order of every per-jet array.
    pub const ALL: [Jet; 3] = [Jet::A, Jet::B, Jet::C];

    /// Its index in every per-jet array (A 0, B 1, C 2).
    pub fn index(self) -> usize {
        self as usize
    }

    /// Its name as the paper and the configuration files write it: "A", "B" or "C".
    pub fn name(self) -> &'static str {
        JETS[self.index()]
    }
}

impl std::str::FromStr for Jet {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "A" | "a" => Ok(Jet::A),
            "B" | "b" => Ok(Jet::B),
            "C" | "c" => Ok(Jet::C),
            _ => Err(format!("no jet {s:?}: A, B or C")),
        }
    }
}

/// Why a [`PlatformParams`] set does not describe a platform that [`Geometry::new`] can model.
#[derive(Debug, Error, PartialEq)]
pub enum GeometryError {
    /// A parameter that must be a finite, positive number is not (NaN, ∞, zero or negative).
    #[error("parameter {name} must be finite and positive, got {value}")]
    NotPositive {
        /// The parameter's field name in [`PlatformParams`] (as in TOML), e.g. `"mass_kg"`.
        name: &'static str,
        /// The value given.
        value: f64,
    },
    /// The two equal sides cannot meet above the base: L_AB ≤ L_BC/2 leaves no height d_AD.
    #[error("L_AB = {l_ab} m is too short for a base L_BC = {l_bc} m (need L_AB > L_BC/2)")]
    NotATriangle {
        /// Side length L_AB = L_AC given, m.
        l_ab: f64,
        /// Base length L_BC given, m.
        l_bc: f64,
    },
    /// The CM G given by d_AE and d_BF does not lie strictly inside the triangle ABC.
    #[error("the CM (d_AE = {d_ae} m, d_BF = {d_bf} m) is outside the triangle")]
    CmOutsideTriangle {
        /// Distance of G from A along the symmetry axis, m (given or the centroid's 2/3 d_AD).
        d_ae: f64,
        /// Distance from B to F, the foot of G on BC, m (given or the centroid's L_BC/2).
        d_bf: f64,
    },
    /// The equilibrium draft (4) puts the waterline outside the upper cylinder: the platform
    /// would sink past the top (wet length ≥ H_uc) or ride on the lower cylinders alone
    /// (wet length ≤ 0), where (4) and the brackets of (5a) no longer hold.
    #[error(
        "a platform of {mass_kg} kg does not float on these cylinders: the upper cylinder's wet \
         length would be {wet_m} m, outside 0..{h_uc} m"
    )]
    DoesNotFloat {
        /// Total mass m given, kg.
        mass_kg: f64,
        /// Wet length of the upper cylinder H_uc − h that (4) gives, m.
        wet_m: f64,
        /// Height H_uc of the upper cylinder, m.
        h_uc: f64,
    },
}

/// Everything derived from [`PlatformParams`] once; all lengths in m.
#[derive(Debug, Clone, PartialEq)]
pub struct Geometry {
    /// The parameter set this geometry was derived from.
    pub params: PlatformParams,
    /// Height of the triangle from A to the base midpoint D.
    pub d_ad: f64,
    /// Distance of the CM from A along the symmetry axis.
    pub d_ae: f64,
    /// Distance from B to F along BC.
    pub d_bf: f64,
    /// Normalising length d_V = (L_AD + L_BC)/2 of (11d).
    pub d_v: f64,
    /// Cylinder (= jet) positions relative to G in {B}, (2a)–(2c), order A, B, C.
    pub cylinder_positions: [Vector2<f64>; 3],
    /// Equilibrium height h of each cylinder above the surface, (4).
    pub freeboard: f64,
    /// Wet length of the upper cylinder, H_uc − h.
    pub upper_wet_length: f64,
    /// R_uc²(H_uc − h) + R_lc² H_lc, m³/π: the bracket of (5a) (displaced volume over π).
    pub volume_bracket: f64,
    /// R_uc(H_uc − h) + R_lc H_lc, m²: the drag bracket of (5a) (half the projected wet area).
    pub drag_bracket: f64,
    /// m_a = −C_a π ρ_w [R_uc²(H_uc − h) + R_lc² H_lc], kg; negative, as in the paper.
    pub added_mass: f64,
    /// I_zz, kg m².
    pub izz: f64,
}

fn positive(name: &'static str, value: f64) -> Result<f64, GeometryError> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(GeometryError::NotPositive { name, value })
    }
}

impl Geometry {
    /// Derives the geometry (2), the freeboard (4), the added mass m_a and I_zz from `params`.
    ///
    /// Refuses a parameter that is not finite and positive, a triangle that cannot close
    /// (L_AB ≤ L_BC/2), a CM outside the triangle, and a mass the cylinders cannot float
    /// (the wet length of the upper cylinder outside 0..H_uc).
    pub fn new(params: &PlatformParams) -> Result<Self, GeometryError> {
        let p = params;
        for (name, v) in [
            ("mass_kg", p.mass_kg),
            ("l_ab_m", p.l_ab_m),
            ("l_bc_m", p.l_bc_m),
            ("r_uc_m", p.r_uc_m),
            ("r_lc_m", p.r_lc_m),
            ("h_uc_m", p.h_uc_m),
            ("h_lc_m", p.h_lc_m),
            ("added_mass_coefficient", p.added_mass_coefficient),
            ("drag_coefficient", p.drag_coefficient),
            ("air_density_kgm3", p.air_density_kgm3),
            ("water_density_kgm3", p.water_density_kgm3),
        ] {
            positive(name, v)?;
        }
        let half_base = p.l_bc_m / 2.0;
        if p.l_ab_m <= half_base {
            return Err(GeometryError::NotATriangle {
                l_ab: p.l_ab_m,
                l_bc: p.l_bc_m,
            });
        }
        let d_ad = (p.l_ab_m * p.l_ab_m - half_base * half_base).sqrt();
        let d_ae = p.d_ae_m.unwrap_or(2.0 * d_ad / 3.0);
        let d_bf = p.d_bf_m.unwrap_or(half_base);
        // Inside the triangle: 0 < d_AE < d_AD and |d_BF − L_BC/2| below the half-width there.
        let half_width_at_cm = half_base * d_ae / d_ad;
        if !(d_ae.is_finite() && d_bf.is_finite())
            || d_ae <= 0.0
            || d_ae >= d_ad
            || (d_bf - half_base).abs() >= half_width_at_cm
        {
            return Err(GeometryError::CmOutsideTriangle { d_ae, d_bf });
        }
        let cylinder_positions = [
            Vector2::new(d_ae, d_bf - half_base),
            Vector2::new(-(d_ad - d_ae), d_bf),
            Vector2::new(-(d_ad - d_ae), d_bf - p.l_bc_m),
        ];
        // (4): each cylinder carries a third of the weight.
        let r_uc2 = p.r_uc_m * p.r_uc_m;
        let r_lc2 = p.r_lc_m * p.r_lc_m;
        let freeboard =
            p.h_uc_m - (p.mass_kg / (3.0 * PI * p.water_density_kgm3) - r_lc2 * p.h_lc_m) / r_uc2;
        let upper_wet_length = p.h_uc_m - freeboard;
        if !(upper_wet_length > 0.0 && upper_wet_length < p.h_uc_m) {
            return Err(GeometryError::DoesNotFloat {
                mass_kg: p.mass_kg,
                wet_m: upper_wet_length,
                h_uc: p.h_uc_m,
            });
        }
        let volume_bracket = r_uc2 * upper_wet_length + r_lc2 * p.h_lc_m;
        let drag_bracket = p.r_uc_m * upper_wet_length + p.r_lc_m * p.h_lc_m;
        let added_mass = -p.added_mass_coefficient * PI * p.water_density_kgm3 * volume_bracket;
        let izz = match p.izz_kgm2 {
            Some(v) => positive("izz_kgm2", v)?,
            None => {
                p.mass_kg / 3.0
                    * cylinder_positions
                        .iter()
                        .map(|s| s.norm_squared())
                        .sum::<f64>()
            }
        };
        Ok(Self {
            params: p.clone(),
            d_ad,
            d_ae,
            d_bf,
            d_v: (d_ad + p.l_bc_m) / 2.0,
            cylinder_positions,
            freeboard,
            upper_wet_length,
            volume_bracket,
            drag_bracket,
            added_mass,
            izz,
        })
    }

    /// The paper's platform (Table 1, CM at the centroid).
    pub fn paper() -> Self {
        Self::new(&PlatformParams::default()).expect("Table 1 is a valid platform")
    }

    /// The farthest cylinder's distance from G, m: the lever that turns a moment into a force
    /// at the cylinders.
    pub fn max_cylinder_distance(&self) -> f64 {
        self.cylinder_positions
            .iter()
            .map(|p| p.norm())
            .fold(0.0, f64::max)
    }

    /// Σ s_i/G over the three cylinders: zero exactly when G is the centroid.
    pub fn position_sum(&self) -> Vector2<f64> {
        self.cylinder_positions.iter().sum()
    }

    /// Mass and added-mass matrix M of (8f), with the paper's typo corrected (the first term of
    /// the m33 bracket is −2 d_AD²; the bracket equals −Σ|s_i/G|²).
    pub fn mass_matrix(&self) -> Matrix3<f64> {
        let (m, ma) = (self.params.mass_kg, self.added_mass);
        let (d_ad, d_ae, d_bf, l_bc) = (self.d_ad, self.d_ae, self.d_bf, self.params.l_bc_m);
        let m11 = m - 3.0 * ma;
        let m13 = 3.0 * (d_bf - l_bc / 2.0) * ma;
        let m23 = (2.0 * d_ad - 3.0 * d_ae) * ma;
        let m33 = self.izz
            + ma * (-2.0 * d_ad * d_ad + 4.0 * d_ad * d_ae
                - 3.0 * d_ae * d_ae
                - 1.25 * l_bc * l_bc
                + 3.0 * l_bc * d_bf
                - 3.0 * d_bf * d_bf);
        Matrix3::new(m11, 0.0, m13, 0.0, m11, m23, m13, m23, m33)
    }

    /// The vector q(r) of (8b): the added-mass terms quadratic in the yaw rate, with the paper's
    /// typo in m_a corrected. Zero at the centroid (9).
    pub fn coriolis_like_q(&self, r: f64) -> Vector3<f64> {
        let ma = self.added_mass;
        let l_bc = self.params.l_bc_m;
        Vector3::new(
            ma * (2.0 * self.d_ad - 3.0 * self.d_ae) * r * r,
            ma * (1.5 * l_bc - 3.0 * self.d_bf) * r * r,
            0.0,
        )
    }

    /// The transport term −M S(r) ν, S(r)ν = (−r v, r u, 0), which (3) and (8e) leave out.
    ///
    /// The paper writes the cylinder accelerations (3) as d/dt of the body-frame components,
    /// dropping ω × v; written for a rigid body in a rotating frame, the equations of motion
    /// are M(ν̇ + S(r)ν) = q(r) + q_dist + q_c. Collecting the dropped terms of the rigid body
    /// and of the three cylinders' added mass gives exactly −M S(r)ν, which this returns. The
    /// plant integrates the corrected form (as ν̇ = M⁻¹Σq − S(r)ν); with it, the inertial error dynamics (21) hold for
    /// q_c = M Rᵀ f_fb − q, i.e. (19) without its Ṙ term (that term cancels the omission).
    pub fn transport_q(&self, nu: &Vector3<f64>) -> Vector3<f64> {
        let (u, v, r) = (nu.x, nu.y, nu.z);
        -(self.mass_matrix() * Vector3::new(-r * v, r * u, 0.0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    #[test]
    fn paper_facts_geometry() {
        let g = Geometry::paper();
        assert!(close(g.d_ad, 41.4578, 5e-5), "d_AD = {}", g.d_ad);
        assert!(close(g.d_ae, 27.6385, 5e-5), "d_AE = {}", g.d_ae);
        assert!(close(g.d_bf, 17.5, 1e-12));
        assert!(close(g.freeboard, 4.9944, 5e-5), "h = {}", g.freeboard);
        assert!(close(g.upper_wet_length, 1.5056, 5e-5));
        assert!(
            close(g.added_mass, -113_333.0, 1.0),
            "m_a = {}",
            g.added_mass
        );
        let m = g.mass_matrix();
        assert!(close(m[(0, 0)], 765_000.0, 3.0) && close(m[(1, 1)], 765_000.0, 3.0));
    }

    #[test]
    fn m33_bracket_at_centroid_is_minus_1758_3() {
        let g = Geometry::paper();
        let m = g.mass_matrix();
        let bracket = (m[(2, 2)] - g.izz) / g.added_mass;
        assert!(close(bracket, -1758.3, 0.05), "bracket = {bracket}");
        // The corrected (8f) bracket is −Σ|s|²; checks the typo fix against the geometry.
        let sum_s2: f64 = g.cylinder_positions.iter().map(|s| s.norm_squared()).sum();
        assert!(close(bracket, -sum_s2, 1e-9));
    }

    #[test]
    fn mass_matrix_diagonal_and_q_zero_at_centroid() {
        let g = Geometry::paper();
        let m = g.mass_matrix();
        for (i, j) in [(0, 1), (0, 2), (1, 2)] {
            assert!(
                m[(i, j)].abs() < 1e-6 && m[(j, i)].abs() < 1e-6,
                "m{i}{j} = {}",
                m[(i, j)]
            );
        }
        assert!(g.coriolis_like_q(0.05).norm() < 1e-6);
        assert!(g.position_sum().norm() < 1e-12);
    }

    #[test]
    fn mass_matrix_spd_for_cm_inside_triangle() {
        let base = Geometry::paper();
        for i in 1..20 {
            for j in -9..=9 {
                let d_ae = base.d_ad * i as f64 / 20.0;
                let half_w = 17.5 * d_ae / base.d_ad;
                let d_bf = 17.5 + half_w * j as f64 / 10.0;
                let p = PlatformParams {
                    d_ae_m: Some(d_ae),
                    d_bf_m: Some(d_bf),
                    ..Default::default()
                };
                let g = Geometry::new(&p).unwrap();
                let m = g.mass_matrix();
                assert_eq!(m, m.transpose());
                let eig = m.symmetric_eigenvalues();
                assert!(
                    eig.iter().all(|&e| e > 0.0),
                    "M not PD at d_AE={d_ae}, d_BF={d_bf}: {eig}"
                );
            }
        }
    }

    #[test]
    fn q_matches_the_cylinders_centripetal_added_mass() {
        // (8b) is −m_a r² Σ s_i, the centripetal part of the three cylinders' added-mass force.
        let p = PlatformParams {
            d_ae_m: Some(25.0),
            d_bf_m: Some(15.0),
            ..Default::default()
        };
        let g = Geometry::new(&p).unwrap();
        let r = 0.03;
        let expected = -g.added_mass * r * r * g.position_sum();
        let q = g.coriolis_like_q(r);
        assert!((q.xy() - expected).norm() < 1e-9 * expected.norm());
    }

    #[test]
    fn transport_term_is_the_rigid_body_coriolis_at_the_centroid() {
        // At the centroid M is diagonal: −M S(r)ν = (m11 r v, −m11 r u, 0), the familiar
        // m(r v, −r u) of a rigid body in a rotating frame, with the added mass included.
        let g = Geometry::paper();
        let nu = Vector3::new(0.3, -0.2, 0.01);
        let m11 = g.mass_matrix()[(0, 0)];
        let t = g.transport_q(&nu);
        let expected = Vector3::new(m11 * nu.z * nu.y, -m11 * nu.z * nu.x, 0.0);
        assert!((t - expected).norm() < 1e-9 * expected.norm());
        // Off the centroid it also carries a moment, −m_a (Σ s_i) × S(r)ν.
        let p = PlatformParams {
            d_ae_m: Some(25.0),
            ..Default::default()
        };
        assert!(Geometry::new(&p).unwrap().transport_q(&nu).z.abs() > 1.0);
    }

    #[test]
    fn bad_parameters_are_refused() {
        let p = PlatformParams {
            mass_kg: f64::NAN,
            ..Default::default()
        };
        assert!(matches!(
            Geometry::new(&p),
            Err(GeometryError::NotPositive {
                name: "mass_kg",
                ..
            })
        ));
        let p = PlatformParams {
            mass_kg: 2.0e6,
            ..Default::default()
        };
        assert!(matches!(
            Geometry::new(&p),
            Err(GeometryError::DoesNotFloat { .. })
        ));
        let p = PlatformParams {
            d_ae_m: Some(50.0),
            ..Default::default()
        };
        assert!(matches!(
            Geometry::new(&p),
            Err(GeometryError::CmOutsideTriangle { .. })
        ));
        let p = PlatformParams {
            l_ab_m: 10.0,
            ..Default::default()
        };
        assert!(matches!(
            Geometry::new(&p),
            Err(GeometryError::NotATriangle { .. })
        ));
    }

    #[test]
    fn table1_loads_from_toml_with_defaults() {
        let p: PlatformParams = toml::from_str("mass_kg = 400000.0").unwrap();
        assert_eq!(p.mass_kg, 400_000.0);
        assert_eq!(p.l_ab_m, 45.0);
        assert!(toml::from_str::<PlatformParams>("mas_kg = 1.0").is_err());
    }
}
