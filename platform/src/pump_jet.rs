//! Static pump-jet curves of Fig. 4: shaft speed ⇄ bollard thrust, the thrust loss with inflow
//! speed, and the load torque.
//!
//! The paper takes these from the Schottel SPJ 57RD data sheet (HDB3007–3009, 11/00) and the
//! Caterpillar 3406C marine performance sheet (DM6094-01), neither of which it reproduces and
//! neither of which is publicly available as data. What is public and used here:
//! - Table 1: T_eng,max = 1323 N m, n_sh = 400–1600 rpm, I_r = 150 kg m². At 1600 rpm the
//!   torque limit is 1323 × 167.6 rad/s = 222 kW, the rating Schottel publishes for the SPJ 57
//!   class (150–180 kW electric, more with a diesel; Schottel press releases 2004–2019).
//! - Momentum theory for a jet (thrust T = ρ A_j V_j², hydraulic power ½ ρ A_j V_j³) with an
//!   assumed total nozzle area A_j ≈ 0.12 m² and pump efficiency ≈ 0.6 gives a bollard thrust
//!   of order 15–25 kN at 200 kW; we take 20 kN at 1600 rpm (a parameter, see
//!   [`crate::JetParams`]) and V_j = √(T/(ρ A_j)) = 12.8 m/s.
//! - A centrifugal pump's head ∝ n², so bollard thrust ∝ n²: the idle thrust at 400 rpm is
//!   1/16 of the maximum (1.25 kN), which is why an idling jet still pushes.
//! - Thrust falls with the speed V_a of the water entering the jet along the thrust axis,
//!   T = T_bollard (1 − V_a / V_j(n)), V_j ∝ n, from the same momentum balance.
//! - The load torque, the paper's "friction torque proportional to the shaft speed", is
//!   T_f = b ω with b set by `load_torque_at_max_speed_nm` (1200 N m at 1600 rpm, leaving
//!   the engine 10 % torque margin to accelerate near full speed).
//!
//! These are modelling assumptions, flagged as such; the energy metric inherits them.

use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

use crate::JetParams;

const RPM_TO_RADPS: f64 = 2.0 * PI / 60.0;

/// The static characteristics of one pump-jet, precomputed from [`JetParams`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PumpJet {
    /// n_sh,min (idle) as a shaft speed, rad/s: the lowest speed a running engine turns at.
    pub min_shaft_speed_radps: f64,
    /// n_sh,max as a shaft speed, rad/s: the governor's upper limit (Fig. 4).
    pub max_shaft_speed_radps: f64,
    /// Bollard (zero-inflow) thrust at n_sh,max, N: the most the jet pushes.
    pub max_thrust_n: f64,
    /// Jet (nozzle) velocity V_j at n_sh,max, m/s; V_j scales with shaft speed and sets the
    /// inflow loss T = T_bollard (1 − V_a / V_j).
    pub jet_velocity_at_max_mps: f64,
    /// b of T_f = b ω, N m s/rad.
    pub load_coefficient: f64,
}

impl PumpJet {
    /// Precomputes the curves from `p`, converting its rpm to rad/s.
    pub fn new(p: &JetParams) -> Self {
        let max_shaft_speed_radps = p.max_shaft_speed_rpm * RPM_TO_RADPS;
        Self {
            min_shaft_speed_radps: p.min_shaft_speed_rpm * RPM_TO_RADPS,
            max_shaft_speed_radps,
            max_thrust_n: p.bollard_thrust_at_max_speed_n,
            jet_velocity_at_max_mps: p.jet_velocity_at_max_speed_mps,
            load_coefficient: p.load_torque_at_max_speed_nm / max_shaft_speed_radps,
        }
    }

    /// The default jet: Table 1's engine data with this module's curve assumptions.
    pub fn paper() -> Self {
        Self::new(&JetParams::default())
    }

    /// Bollard thrust at shaft speed ω (rad/s), ∝ ω².
    pub fn bollard_thrust(&self, shaft_speed_radps: f64) -> f64 {
        let x = shaft_speed_radps / self.max_shaft_speed_radps;
        self.max_thrust_n * x * x
    }

    /// Bollard thrust at idle (n_sh,min): the least a running jet pushes.
    pub fn idle_thrust(&self) -> f64 {
        self.bollard_thrust(self.min_shaft_speed_radps)
    }

    /// "From f_des to n_des" of Fig. 4: the shaft speed whose bollard thrust is `thrust_n`,
    /// held within n_sh,min..n_sh,max. Non-finite demands (and a jet with no thrust at all)
    /// give idle.
    pub fn shaft_speed_for_thrust(&self, thrust_n: f64) -> f64 {
        if !thrust_n.is_finite() || self.max_thrust_n <= 0.0 {
            return self.min_shaft_speed_radps;
        }
        let x = (thrust_n.max(0.0) / self.max_thrust_n).sqrt();
        (x * self.max_shaft_speed_radps)
            .clamp(self.min_shaft_speed_radps, self.max_shaft_speed_radps)
    }

    /// The "f = f(Speed)" block: thrust factor for inflow speed `inflow_mps` along the thrust
    /// axis (positive when the jet moves the way it pushes), kept within 0..1.5.
    pub fn inflow_factor(&self, shaft_speed_radps: f64, inflow_mps: f64) -> f64 {
        let jet_velocity =
            self.jet_velocity_at_max_mps * shaft_speed_radps / self.max_shaft_speed_radps;
        if jet_velocity <= 0.0 {
            return 0.0;
        }
        (1.0 - inflow_mps / jet_velocity).clamp(0.0, 1.5)
    }

    /// Developed thrust at shaft speed ω with inflow `inflow_mps`.
    pub fn thrust(&self, shaft_speed_radps: f64, inflow_mps: f64) -> f64 {
        self.bollard_thrust(shaft_speed_radps) * self.inflow_factor(shaft_speed_radps, inflow_mps)
    }

    /// Load ("friction") torque T_f at shaft speed ω, N m.
    pub fn load_torque(&self, shaft_speed_radps: f64) -> f64 {
        self.load_coefficient * shaft_speed_radps
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn idle_is_a_sixteenth_and_inverse_round_trips() {
        let j = PumpJet::paper();
        assert!((j.idle_thrust() - 1250.0).abs() < 1e-9);
        for f in [1250.0, 3000.0, 12_345.0, 20_000.0] {
            let w = j.shaft_speed_for_thrust(f);
            assert!((j.bollard_thrust(w) - f).abs() < 1e-6 * f);
        }
        assert_eq!(j.shaft_speed_for_thrust(0.0), j.min_shaft_speed_radps);
        assert_eq!(j.shaft_speed_for_thrust(1e9), j.max_shaft_speed_radps);
        assert_eq!(j.shaft_speed_for_thrust(f64::NAN), j.min_shaft_speed_radps);
    }

    #[test]
    fn thrust_falls_with_inflow_speed() {
        let j = PumpJet::paper();
        let w = j.max_shaft_speed_radps;
        assert!(j.thrust(w, 1.0) < j.thrust(w, 0.0));
        assert!(j.thrust(w, -1.0) > j.thrust(w, 0.0));
        assert!((j.thrust(w, 0.0) - 20_000.0).abs() < 1e-9);
        assert_eq!(j.thrust(w, 100.0), 0.0);
    }
}
