//! Table 1 of the paper as typed, serde-loadable parameter sets whose defaults are Table 1.

use serde::{Deserialize, Serialize};

/// Rigid-body and hull parameters (Table 1). Lengths in m, mass in kg, densities in kg/m³.
///
/// The CM position is given by `d_ae_m` (distance from vertex A along the symmetry axis) and
/// `d_bf_m` (distance from vertex B to F, the foot of the perpendicular from G on BC, Fig. 2); either left
/// out means "at the triangle's centroid" (9), which is what the paper assumes from §2 on.
/// Table 1 prints d_AE = 27.64 m, the rounded centroid value 27.6385 m.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlatformParams {
    /// Total mass m of the structure, kg (Table 1: 425 000); it sets the draft (4) and M (8f).
    pub mass_kg: f64,
    /// Length L_AB = L_AC of the two equal sides of the triangle, m (Table 1: 45).
    pub l_ab_m: f64,
    /// Length L_BC of the base, the side between jets B and C, m (Table 1: 35).
    pub l_bc_m: f64,
    /// d_AE, distance of the CM G from vertex A along the symmetry axis AD, m; `None` is the
    /// centroid's (2/3) d_AD (9).
    pub d_ae_m: Option<f64>,
    /// d_BF, distance from vertex B to F (the foot of the perpendicular from G on BC), m; `None`
    /// is the centroid's L_BC/2 (9).
    pub d_bf_m: Option<f64>,
    /// Radius R_uc of each upper cylinder, the one that pierces the surface, m (Table 1: 2.2).
    pub r_uc_m: f64,
    /// Radius R_lc of each lower, fully submerged cylinder, m (Table 1: 3.5).
    pub r_lc_m: f64,
    /// Height H_uc of each upper cylinder, m (Table 1: 6.5); the waterline must fall on it (4).
    pub h_uc_m: f64,
    /// Height H_lc of each lower cylinder, m (Table 1: 3.0).
    pub h_lc_m: f64,
    /// Added mass coefficient C_a of (5a), dimensionless (Table 1: 0.8); sets m_a.
    pub added_mass_coefficient: f64,
    /// Drag coefficient C_d of the cylinders in (5a), dimensionless (Table 1: 0.8).
    pub drag_coefficient: f64,
    /// Air density ρ of the wind loads (15), kg/m³ (Table 1: 1.22).
    pub air_density_kgm3: f64,
    /// Sea water density ρ_w of (4), (5a) and m_a, kg/m³ (Table 1: 1024).
    pub water_density_kgm3: f64,
    /// Yaw moment of inertia about z_b through G. Not in Table 1: when left out it is derived
    /// by [`crate::Geometry::new`] with the platform's mass lumped in equal thirds on the three
    /// double cylinders' axes (the buoyancy cylinders, engines and jets dominate the mass; the
    /// deck truss is light), I_zz = (m/3) Σ |s_i/G|², 2.491e8 kg m² at the centroid.
    pub izz_kgm2: Option<f64>,
}

impl Default for PlatformParams {
    fn default() -> Self {
        Self {
            mass_kg: 425_000.0,
            l_ab_m: 45.0,
            l_bc_m: 35.0,
            d_ae_m: None,
            d_bf_m: None,
            r_uc_m: 2.2,
            r_lc_m: 3.5,
            h_uc_m: 6.5,
            h_lc_m: 3.0,
            added_mass_coefficient: 0.8,
            drag_coefficient: 0.8,
            air_density_kgm3: 1.22,
            water_density_kgm3: 1024.0,
            izz_kgm2: None,
        }
    }
}

/// Actuator parameters: Table 1's jet and diesel data, plus the pump-jet curve parameters that
/// the paper takes from data sheets it does not reproduce (see [`crate::pump_jet`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct JetParams {
    /// Table 1: jet maximum rotation speed, rad/s.
    pub max_azimuth_rate_radps: f64,
    /// Table 1: τ_φ of (10), s.
    pub azimuth_time_constant_s: f64,
    /// Table 1: τ_d, the diesel torque lag, s.
    pub engine_time_constant_s: f64,
    /// Table 1: T_eng,max, N m.
    pub max_engine_torque_nm: f64,
    /// Table 1: n_sh,max, rpm.
    pub max_shaft_speed_rpm: f64,
    /// Table 1: n_sh,min (idle), rpm.
    pub min_shaft_speed_rpm: f64,
    /// Table 1: I_r, inertia of the pump-jet's rotating parts, kg m².
    pub rotor_inertia_kgm2: f64,
    /// Bollard (zero inflow) thrust at n_sh,max, N. See [`crate::pump_jet`] for its source.
    pub bollard_thrust_at_max_speed_n: f64,
    /// Jet (nozzle) velocity at n_sh,max, m/s; sets how thrust falls with inflow speed.
    pub jet_velocity_at_max_speed_mps: f64,
    /// Load (friction) torque at n_sh,max, N m; the load torque is proportional to shaft speed.
    pub load_torque_at_max_speed_nm: f64,
    /// Proportional gain K_m of the engine governor (Fig. 4), N m per rad/s of speed error.
    ///
    /// 290 places the governor's own speed loop (engine torque lag τ_d, shaft inertia I_r,
    /// load b = T_f/ω) at damping 0.7, the usual tuning of a speed governor:
    /// τ_d I_r s² + I_r s + (b + K_m) = 0 has ζ = ½ √(I_r / (τ_d (b + K_m))), so ζ = 0.7 needs
    /// b + K_m = I_r / (4 ζ² τ_d) = 150 / (4 · 0.49 · 0.25) = 306 N m s, b = 1200 N m / 167.6
    /// rad/s = 7.2. Then the thrust follows a demand as a second-order lag of ω₀ = 2.8 rad/s
    /// (≈ 0.5 s), and K_m spans the engine's 1323 N m over 44 rpm of speed error, 2.7 % of
    /// 1600 rpm: the proportional band of a marine diesel governor. The earlier 50 had no such
    /// source and gave a 2.6 s lag (I_r / (b + K_m)), an overdamped governor slower than the
    /// jets' 1 s azimuth lag.
    pub governor_gain_nm_per_radps: f64,
    /// The governor asks the load torque at the desired speed, T_f(ω_des), besides its
    /// proportional term (Fig. 4 shows K_m alone). Without it a proportional governor holds
    /// each speed below its demand by T_f(ω)/K_m (at full speed 1200/290 = 4.1 rad/s, 2.5 % of the
    /// speed and 4.9 % of the thrust) and so each thrust below its demand; true by default (the README's departures table measures
    /// both).
    pub governor_load_feed_forward: bool,
}

impl JetParams {
    /// Every value finite and in its range, idle below full speed: what the allocation's
    /// thrust limits and the plant's engine model divide by and clamp between (a NaN or
    /// negative limit, or an idle above full speed, panicked both at their first use). The
    /// error names the key, its value and the range.
    pub fn validate(&self) -> Result<(), String> {
        let positive = [
            ("max_azimuth_rate_radps", self.max_azimuth_rate_radps, 100.0),
            ("azimuth_time_constant_s", self.azimuth_time_constant_s, 1e3),
            ("engine_time_constant_s", self.engine_time_constant_s, 1e3),
            ("max_engine_torque_nm", self.max_engine_torque_nm, 1e7),
            ("max_shaft_speed_rpm", self.max_shaft_speed_rpm, 1e5),
            ("rotor_inertia_kgm2", self.rotor_inertia_kgm2, 1e6),
            (
                "jet_velocity_at_max_speed_mps",
                self.jet_velocity_at_max_speed_mps,
                1e3,
            ),
        ];
        for (key, v, most) in positive {
            if !(v > 0.0 && v <= most) {
                return Err(format!("jets.{key} = {v}: must lie in (0, {most:e}]"));
            }
        }
        // Zero thrust is a jet that pushes nothing, which the plant can model (a free drift);
        // a controller needs some to allocate, and says so itself.
        let non_negative = [
            (
                "bollard_thrust_at_max_speed_n",
                self.bollard_thrust_at_max_speed_n,
                1e7,
            ),
            ("min_shaft_speed_rpm", self.min_shaft_speed_rpm, 1e5),
            (
                "load_torque_at_max_speed_nm",
                self.load_torque_at_max_speed_nm,
                1e7,
            ),
            (
                "governor_gain_nm_per_radps",
                self.governor_gain_nm_per_radps,
                1e7,
            ),
        ];
        for (key, v, most) in non_negative {
            if !(v >= 0.0 && v <= most) {
                return Err(format!("jets.{key} = {v}: must lie in [0, {most:e}]"));
            }
        }
        if self.min_shaft_speed_rpm >= self.max_shaft_speed_rpm {
            return Err(format!(
                "jets.min_shaft_speed_rpm = {} (idle) must lie below max_shaft_speed_rpm = {}",
                self.min_shaft_speed_rpm, self.max_shaft_speed_rpm
            ));
        }
        Ok(())
    }

    /// The thrust chain's first-order equivalent lag, s: I_r / (b + K_m), the time constant
    /// the shaft speed follows a small change of demand with once the engine lag is folded in
    /// (2ζ/ω₀ of the governor loop, see `governor_gain_nm_per_radps`).
    pub fn thrust_lag_s(&self) -> f64 {
        let b = self.load_torque_at_max_speed_nm
            / (self.max_shaft_speed_rpm * 2.0 * std::f64::consts::PI / 60.0);
        self.rotor_inertia_kgm2 / (b + self.governor_gain_nm_per_radps).max(1e-9)
    }
}

impl Default for JetParams {
    fn default() -> Self {
        Self {
            max_azimuth_rate_radps: 0.84,
            azimuth_time_constant_s: 1.0,
            engine_time_constant_s: 0.25,
            max_engine_torque_nm: 1323.0,
            max_shaft_speed_rpm: 1600.0,
            min_shaft_speed_rpm: 400.0,
            rotor_inertia_kgm2: 150.0,
            bollard_thrust_at_max_speed_n: 20_000.0,
            jet_velocity_at_max_speed_mps: 12.8,
            load_torque_at_max_speed_nm: 1200.0,
            governor_gain_nm_per_radps: 290.0,
            governor_load_feed_forward: true,
        }
    }
}

/// A pose to keep in {I}: position (m) and heading ψ (degrees, the paper's angle: counter-clockwise
/// from east). The scenario's target and the controller's are this one type.
///
/// In a file it is given either way a heading is written: `heading_deg`, the compass heading
/// (0 = north, clockwise, as HDT and every chart give it), or `psi_deg`, the paper's ψ; not both.
/// `heading_deg` is converted here, at the edge (ψ = 90° − heading, within ±180°); everything
/// inside keeps ψ. Serialized back, it is `psi_deg`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(try_from = "StationPoseFile")]
pub struct StationPose {
    /// x of the CM in {I} (east of the origin, (1b)), m; the paper's station is (0, 0) (§5).
    pub x_m: f64,
    /// y of the CM in {I} (north of the origin, (1b)), m.
    pub y_m: f64,
    /// Heading ψ, degrees counter-clockwise from east (the paper's angle, not the compass's
    /// clockwise from north); the paper keeps 0° ± 10° (§5), which is a compass heading of 090°.
    pub psi_deg: f64,
}

impl StationPose {
    /// The heading as a compass gives it: degrees clockwise from north, 0–360.
    pub fn heading_deg(&self) -> f64 {
        compass_from_psi_deg(self.psi_deg)
    }
}

/// ψ (degrees counter-clockwise from east) of a compass heading (degrees clockwise from north),
/// within (−180°, 180°].
pub fn psi_deg_from_compass(heading_deg: f64) -> f64 {
    let p = (90.0 - heading_deg).rem_euclid(360.0);
    if p > 180.0 { p - 360.0 } else { p }
}

/// The compass heading (degrees clockwise from north, within [0°, 360°)) of ψ (degrees
/// counter-clockwise from east).
pub fn compass_from_psi_deg(psi_deg: f64) -> f64 {
    (90.0 - psi_deg).rem_euclid(360.0)
}

/// [`StationPose`] as a file writes it: the heading either way.
#[derive(Debug, Clone, Copy, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct StationPoseFile {
    x_m: f64,
    y_m: f64,
    psi_deg: Option<f64>,
    heading_deg: Option<f64>,
}

impl TryFrom<StationPoseFile> for StationPose {
    type Error = String;
    fn try_from(f: StationPoseFile) -> Result<Self, String> {
        let psi_deg = match (f.psi_deg, f.heading_deg) {
            (Some(psi), Some(heading)) => {
                return Err(format!(
                    "heading_deg = {heading} and psi_deg = {psi} both given: give one. \
                     heading_deg is the compass heading (0 = north, clockwise, as HDT); psi_deg \
                     is the paper's ψ (0 = east, counter-clockwise): psi_deg = 90 − heading_deg"
                ));
            }
            (Some(psi), None) => psi,
            (None, Some(h)) if h.is_finite() && (0.0..=360.0).contains(&h) => {
                psi_deg_from_compass(h)
            }
            (None, Some(h)) => {
                return Err(format!(
                    "heading_deg = {h}: a compass heading is 0 to 360 degrees (0 = north, \
                     clockwise)"
                ));
            }
            (None, None) => 0.0,
        };
        // NaN or an infinity here is one constant command for ever (the error never shrinks).
        for (name, v) in [("x_m", f.x_m), ("y_m", f.y_m), ("psi_deg", psi_deg)] {
            if !v.is_finite() {
                return Err(format!(
                    "{name} = {v}: a station pose must be a finite number"
                ));
            }
        }
        Ok(Self {
            x_m: f.x_m,
            y_m: f.y_m,
            psi_deg,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose(text: &str) -> Result<StationPose, String> {
        toml::from_str::<StationPose>(text).map_err(|e| e.to_string())
    }

    #[test]
    fn a_target_heading_is_a_compass_heading_or_the_papers_psi_never_both() {
        // A ship's compass says 004°: 4° east of north, which is ψ = 86° from east.
        assert_eq!(pose("heading_deg = 4.0").unwrap().psi_deg, 86.0);
        // The paper's default, ψ = 0 (facing east), is a compass heading of 090°, exactly.
        assert_eq!(pose("heading_deg = 90.0").unwrap(), StationPose::default());
        for (compass, psi) in [(0.0, 90.0), (180.0, -90.0), (270.0, 180.0), (350.0, 100.0)] {
            let p = pose(&format!("x_m = 1.0\nheading_deg = {compass:.1}")).unwrap();
            assert_eq!((p.x_m, p.psi_deg), (1.0, psi), "{compass}");
            assert_eq!(p.heading_deg(), compass % 360.0);
        }
        // psi_deg is taken as it is written, as before.
        assert_eq!(pose("psi_deg = -190.0").unwrap().psi_deg, -190.0);
        let both = pose("psi_deg = 86.0\nheading_deg = 4.0").unwrap_err();
        assert!(
            both.contains("both given") && both.contains("psi_deg = 90 − heading_deg"),
            "{both}"
        );
        let off = pose("heading_deg = 400.0").unwrap_err();
        assert!(off.contains("0 to 360"), "{off}");
        assert!(pose("heading = 4.0").unwrap_err().contains("heading_deg"));
        // Written back, it is ψ: what every file before heading_deg said.
        let text = toml::to_string(&pose("heading_deg = 4.0").unwrap()).unwrap();
        assert!(text.contains("psi_deg = 86.0"), "{text}");
    }
}

#[cfg(test)]
mod jet_params_tests {
    use super::JetParams;

    #[test]
    fn jet_limits_that_would_panic_the_allocation_or_the_engine_are_refused_by_key() {
        assert_eq!(JetParams::default().validate(), Ok(()));
        let with = |f: fn(&mut JetParams)| {
            let mut j = JetParams::default();
            f(&mut j);
            j.validate().unwrap_err()
        };
        assert!(with(|j| j.bollard_thrust_at_max_speed_n = f64::NAN).contains("bollard_thrust"));
        assert!(with(|j| j.bollard_thrust_at_max_speed_n = f64::INFINITY).contains("[0, 1e7]"));
        assert!(with(|j| j.bollard_thrust_at_max_speed_n = -1.0).contains("bollard_thrust"));
        assert!(with(|j| j.max_engine_torque_nm = -1.0).contains("max_engine_torque_nm = -1"));
        assert!(with(|j| j.min_shaft_speed_rpm = 2000.0).contains("idle"));
        assert!(with(|j| j.governor_gain_nm_per_radps = f64::NAN).contains("governor_gain"));
    }
}
