//! The jets of §1.4: azimuth as the rate-limited first-order lag (10), and the thrust chain of
//! Fig. 4 (desired thrust → desired shaft speed → governor → diesel torque lag with its limit
//! → shaft inertia against the load torque → pump-jet thrust, reduced by inflow speed).

use serde::{Deserialize, Serialize};

use platform::{JetParams, PumpJet, wrap_pi};

use crate::jet_failures::JetCondition;

/// What the controller asks of the three jets A, B, C: thrust (N) and azimuth (rad, the
/// paper's φ of (7c)).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct JetCommand {
    /// Desired thrust f_des per jet A, B, C, N (jets push only forward: 0 or more).
    pub thrust_n: [f64; 3],
    /// Desired azimuth φ_des per jet A, B, C, rad, in {B} as in (7c).
    pub azimuth_rad: [f64; 3],
}

impl JetCommand {
    /// Every jet at idle, pointing at φ = 0.
    pub fn idle() -> Self {
        Self {
            thrust_n: [0.0; 3],
            azimuth_rad: [0.0; 3],
        }
    }
}

/// One jet's dynamic state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JetState {
    /// φ, rad (kept continuous; wrap for display).
    pub azimuth_rad: f64,
    /// T_eng, N m.
    pub engine_torque_nm: f64,
    /// ω_sh, rad/s.
    pub shaft_speed_radps: f64,
}

/// Limits and lags of one jet, precomputed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JetModel {
    /// The pump-jet's static curves (thrust against shaft speed and inflow, load torque T_f).
    pub pump: PumpJet,
    /// φ̇_max of (10), rad/s (Table 1: 0.84).
    pub max_azimuth_rate: f64,
    /// τ_φ of (10), s (Table 1: 1).
    pub azimuth_time_constant: f64,
    /// τ_d, the diesel engine's torque lag of Fig. 4, s (Table 1: 0.25).
    pub engine_time_constant: f64,
    /// T_eng,max, the engine torque limit of Fig. 4, N m (Table 1: 1323).
    pub max_engine_torque: f64,
    /// I_r, inertia of the pump-jet's rotating parts, kg m² (Table 1: 150).
    pub rotor_inertia: f64,
    /// K_m, the governor's gain of Fig. 4, N m per rad/s of shaft speed error.
    pub governor_gain: f64,
    /// Whether the governor feeds the load torque at the desired speed forward.
    pub governor_load_feed_forward: bool,
}

impl JetModel {
    /// The model of one jet from its parameters (Table 1 and the pump-jet curves).
    pub fn new(p: &JetParams) -> Self {
        Self {
            pump: PumpJet::new(p),
            max_azimuth_rate: p.max_azimuth_rate_radps,
            azimuth_time_constant: p.azimuth_time_constant_s,
            engine_time_constant: p.engine_time_constant_s,
            max_engine_torque: p.max_engine_torque_nm,
            rotor_inertia: p.rotor_inertia_kgm2,
            governor_gain: p.governor_gain_nm_per_radps,
            governor_load_feed_forward: p.governor_load_feed_forward,
        }
    }

    /// An idling jet at azimuth φ: shaft at n_sh,min, engine torque balancing the load.
    pub fn idle_state(&self, azimuth_rad: f64) -> JetState {
        let w = self.pump.min_shaft_speed_radps;
        JetState {
            azimuth_rad,
            engine_torque_nm: self.pump.load_torque(w),
            shaft_speed_radps: w,
        }
    }

    /// Time derivative of (φ, T_eng, ω) for the commanded thrust and azimuth.
    ///
    /// Azimuth (10): φ̇ = (φ_des − φ)/τ_φ with φ_des − φ taken the short way round (wrapped to
    /// ±π), then limited to ±φ̇_max. Engine: the governor asks
    /// T = T_f(ω_des) + K_m (ω_des − ω), held within 0..T_eng,max, and the engine torque
    /// follows it with lag τ_d. Shaft: I_r ω̇ = T_eng − T_f(ω), with ω held within
    /// n_sh,min..n_sh,max (at a limit, a derivative pushing outward is dropped).
    pub fn derivative(
        &self,
        s: &JetState,
        thrust_command_n: f64,
        azimuth_command_rad: f64,
    ) -> [f64; 3] {
        self.derivative_in(
            s,
            thrust_command_n,
            azimuth_command_rad,
            &JetCondition::HEALTHY,
        )
    }

    /// [`JetModel::derivative`] of a jet in `condition` (a failure mode of
    /// [`crate::jet_failures`]): a held azimuth or shaft does not move; a runaway governor asks
    /// for n_sh,max whatever the demand; φ̇_max is multiplied by the azimuth's factor and the
    /// engine's and shaft's derivatives by the thrust's (the thrust chain's time scale
    /// stretched by its inverse); the azimuth settles `azimuth_offset_rad` beside its demand.
    /// Healthy, every multiplication is by 1 and nothing is added: the same bits.
    pub fn derivative_in(
        &self,
        s: &JetState,
        thrust_command_n: f64,
        azimuth_command_rad: f64,
        condition: &JetCondition,
    ) -> [f64; 3] {
        let az_rate = if condition.azimuth_held {
            0.0
        } else {
            let target = if condition.azimuth_offset_rad != 0.0 {
                azimuth_command_rad + condition.azimuth_offset_rad
            } else {
                azimuth_command_rad
            };
            let az_err = if target.is_finite() {
                wrap_pi(target - s.azimuth_rad)
            } else {
                0.0
            };
            let max_rate = self.max_azimuth_rate * condition.azimuth_rate_factor;
            (az_err / self.azimuth_time_constant).clamp(-max_rate, max_rate)
        };
        if condition.shaft_held {
            return [az_rate, 0.0, 0.0];
        }
        let w_des = if condition.runaway {
            self.pump.max_shaft_speed_radps
        } else {
            self.pump.shaft_speed_for_thrust(thrust_command_n)
        };
        let feed_forward = if self.governor_load_feed_forward {
            self.pump.load_torque(w_des)
        } else {
            0.0
        };
        let torque_demand = (feed_forward + self.governor_gain * (w_des - s.shaft_speed_radps))
            .clamp(0.0, self.max_engine_torque);
        let torque_rate = (torque_demand - s.engine_torque_nm) / self.engine_time_constant;
        let mut w_rate =
            (s.engine_torque_nm - self.pump.load_torque(s.shaft_speed_radps)) / self.rotor_inertia;
        if (s.shaft_speed_radps >= self.pump.max_shaft_speed_radps && w_rate > 0.0)
            || (s.shaft_speed_radps <= self.pump.min_shaft_speed_radps && w_rate < 0.0)
        {
            w_rate = 0.0;
        }
        let k = condition.thrust_response_factor;
        [az_rate, torque_rate * k, w_rate * k]
    }

    /// Holds a state inside its limits after an integration step (RK4's intermediate stages
    /// can overshoot a limit by a rounding error's worth or, with a large step, more).
    pub fn enforce_limits(&self, s: &mut JetState) {
        s.engine_torque_nm = s.engine_torque_nm.clamp(0.0, self.max_engine_torque);
        s.shaft_speed_radps = s.shaft_speed_radps.clamp(
            self.pump.min_shaft_speed_radps,
            self.pump.max_shaft_speed_radps,
        );
    }

    /// Input power p_i = T_eng ω, W.
    pub fn power(&self, s: &JetState) -> f64 {
        s.engine_torque_nm * s.shaft_speed_radps
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Seconds a bollard jet's thrust takes from `from_n` to 95 % of the way to `to_n`, by
    /// RK4 at the plant's 0.05 s step.
    fn thrust_rise_s(p: &JetParams, from_n: f64, to_n: f64) -> f64 {
        let m = JetModel::new(p);
        let w0 = m.pump.shaft_speed_for_thrust(from_n);
        let mut x = [0.0, m.pump.load_torque(w0), w0];
        let h = 0.05;
        for k in 0..20_000 {
            let f = m.pump.bollard_thrust(x[2]);
            if f >= from_n + 0.95 * (to_n - from_n) {
                return k as f64 * h;
            }
            let d = |_: f64, x: &[f64; 3]| {
                let s = JetState {
                    azimuth_rad: x[0],
                    engine_torque_nm: x[1],
                    shaft_speed_radps: x[2],
                };
                m.derivative(&s, to_n, 0.0)
            };
            x = crate::rk4::rk4_step(d, 0.0, &x, h);
            let mut s = JetState {
                azimuth_rad: x[0],
                engine_torque_nm: x[1],
                shaft_speed_radps: x[2],
            };
            m.enforce_limits(&mut s);
            x = [s.azimuth_rad, s.engine_torque_nm, s.shaft_speed_radps];
        }
        f64::INFINITY
    }

    /// Fig. 14's transient (README, "Departures from the paper"): Table 1's rotor inertia and
    /// engine torque alone bound the spin-up from idle to full speed below by
    /// I_r Δω / T_eng,max = 150 × 125.7 / 1323 = 14.25 s, whatever the load; the linear load
    /// chosen here (1200 N m at full speed) makes it 40 s to 95 % of full thrust. τ_d = 0.25 s is
    /// the engine's torque lag, not the thrust's.
    #[test]
    fn table_1s_inertia_and_torque_make_the_spin_up_slow_whatever_the_load() {
        let paper = JetParams::default();
        let rpm = std::f64::consts::PI / 30.0;
        let bound = paper.rotor_inertia_kgm2
            * (paper.max_shaft_speed_rpm - paper.min_shaft_speed_rpm)
            * rpm
            / paper.max_engine_torque_nm;
        assert!((bound - 14.25).abs() < 0.01, "{bound}");
        let idle = JetModel::new(&paper).pump.idle_thrust();
        let full = paper.bollard_thrust_at_max_speed_n;
        let rise = thrust_rise_s(&paper, idle, full);
        let from_5 = thrust_rise_s(&paper, 5000.0, full);
        eprintln!("idle → full 95 %: {rise:.1} s; 5 → 20 kN: {from_5:.1} s (bound {bound:.2} s)");
        assert!((38.0..43.0).contains(&rise), "{rise}");
        assert!((31.0..36.0).contains(&from_5), "{from_5}");
        // A near-frictionless load is still slower than the bound: the bound is the paper's.
        let light = JetParams {
            load_torque_at_max_speed_nm: 1.0,
            ..paper
        };
        let r = thrust_rise_s(&light, idle, full);
        assert!(r > 0.95 * bound && r < 1.2 * bound, "{r}");
        // A tenth of the inertia: a few seconds.
        let light_rotor = JetParams {
            rotor_inertia_kgm2: 15.0,
            ..paper
        };
        let r = thrust_rise_s(&light_rotor, idle, full);
        assert!(r < 5.0, "{r}");
    }

    /// The governor's load feed-forward (README, "Departures from the paper"): with it a steady
    /// demand is met; without it (Fig. 4's K_m alone) the shaft settles T_f(ω)/K_m below.
    #[test]
    fn without_the_feed_forward_the_governor_leaves_a_speed_error_of_the_load_over_its_gain() {
        let settled_rpm = |feed_forward: bool| {
            let p = JetParams {
                governor_load_feed_forward: feed_forward,
                ..JetParams::default()
            };
            let m = JetModel::new(&p);
            let mut x = [
                0.0,
                m.pump.load_torque(m.pump.min_shaft_speed_radps),
                m.pump.min_shaft_speed_radps,
            ];
            for _ in 0..6000 {
                let d = |_: f64, x: &[f64; 3]| {
                    let s = JetState {
                        azimuth_rad: x[0],
                        engine_torque_nm: x[1],
                        shaft_speed_radps: x[2],
                    };
                    m.derivative(&s, 10_000.0, 0.0)
                };
                x = crate::rk4::rk4_step(d, 0.0, &x, 0.05);
            }
            (x[2], m.pump.shaft_speed_for_thrust(10_000.0), m)
        };
        let (with, want, _) = settled_rpm(true);
        assert!((with - want).abs() < 1e-6, "{with} vs {want}");
        let (without, want, m) = settled_rpm(false);
        // ω = K_m ω_des / (K_m + b): short by b ω / K_m.
        let expected = want * m.governor_gain / (m.governor_gain + m.pump.load_coefficient);
        assert!((without - expected).abs() < 1e-6, "{without} vs {expected}");
        assert!(want - without > 2.0, "{} rad/s short", want - without);
    }
}
