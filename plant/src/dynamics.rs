//! The equations of motion: ẋ = f(t, x, command, weather) for the whole plant state (pose,
//! body velocity, the three jets, their energy integrals), with the loads that make it up.
//! The integrator is elsewhere ([`crate::rk4`]).

use nalgebra::{Matrix2, Matrix3, Vector2, Vector3};

use platform::{Geometry, jet_force_body, point_velocity};

use crate::actuator::{JetCommand, JetModel, JetState};
use crate::environment::Weather;
use crate::hydrodynamics::{WaterAtCylinder, water_load};
use crate::jet_failures::JetCondition;
use crate::waves::{WaveField, WavePhasors};
use crate::wind::WindCoefficients;

/// Length of the flat state vector.
pub const STATE_LEN: usize = 18;

/// The plant's state. Pose in {I} (x, y in m; ψ in rad, continuous), body velocity
/// ν = (u, v, r), the jets, and each jet's ∫|p_i| dt in J (for (25)).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct State {
    /// (x, y, ψ) of the CM G in {I}: m, m, rad (ψ not wrapped, so it can be integrated).
    pub pose: Vector3<f64>,
    /// Body velocity ν = (u, v, r) of (1c): surge and sway in m/s, yaw rate in rad/s.
    pub nu: Vector3<f64>,
    /// The pump-jets A, B, C (azimuth, engine torque, shaft speed), in that order.
    pub jets: [JetState; 3],
    /// ∫|p_i| dt per jet since the start, J: the integrand of Ē in (25).
    pub energy_j: [f64; 3],
}

impl State {
    /// The state as the flat vector RK4 integrates: pose, ν, then (azimuth, torque, shaft speed)
    /// per jet, then the three energies.
    pub fn to_array(&self) -> [f64; STATE_LEN] {
        let mut a = [0.0; STATE_LEN];
        a[0..3].copy_from_slice(self.pose.as_slice());
        a[3..6].copy_from_slice(self.nu.as_slice());
        for (i, j) in self.jets.iter().enumerate() {
            a[6 + 3 * i] = j.azimuth_rad;
            a[7 + 3 * i] = j.engine_torque_nm;
            a[8 + 3 * i] = j.shaft_speed_radps;
        }
        a[15..18].copy_from_slice(&self.energy_j);
        a
    }

    /// The state from the flat vector of [`State::to_array`].
    pub fn from_array(a: &[f64; STATE_LEN]) -> Self {
        Self {
            pose: Vector3::new(a[0], a[1], a[2]),
            nu: Vector3::new(a[3], a[4], a[5]),
            jets: std::array::from_fn(|i| JetState {
                azimuth_rad: a[6 + 3 * i],
                engine_torque_nm: a[7 + 3 * i],
                shaft_speed_radps: a[8 + 3 * i],
            }),
            energy_j: [a[15], a[16], a[17]],
        }
    }
}

/// The loads on the platform at one instant, in {B} (N, N, N m), and what produced them.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Loads {
    /// q_wind of (8d) from (15), on the wind relative to the moving platform.
    pub wind: Vector3<f64>,
    /// q_wat of (8a): the water's drag and inertia on the three cylinders by (5)–(6), summed.
    pub water: Vector3<f64>,
    /// q_c of (7a): the jets' actual thrusts resolved at the CM.
    pub control: Vector3<f64>,
    /// q(r) of (8b); the transport term −M S(r) ν ([`Geometry::transport_q`]) enters ν̇ as
    /// −S(r) ν directly, see [`PlantModel::derivative`].
    pub inertial: Vector3<f64>,
    /// Each jet's developed thrust f, N (after the Fig. 4 chain; 0 for a lost jet).
    pub jet_thrust_n: [f64; 3],
    /// Each jet's input (engine) power p_i, W (the p_i of (25); 0 for a lost jet).
    pub jet_power_w: [f64; 3],
    /// Water speed into each jet along its thrust axis, m/s (what the thrust curve sees).
    pub jet_inflow_mps: [f64; 3],
}

/// Everything fixed during a run.
#[derive(Debug, Clone)]
pub struct PlantModel {
    /// Table 1's platform as built: cylinder positions (2), wet lengths (4), M (8f), q(r) (8b).
    pub geometry: Geometry,
    /// M⁻¹ of (8f), inverted once when the plant is built.
    pub mass_matrix_inv: Matrix3<f64>,
    /// The pump-jet model of §1.4 and Fig. 4 (the same for all three jets).
    pub jet: JetModel,
    /// The wind force coefficients and projected areas of (15).
    pub wind: WindCoefficients,
    /// The wave components of (14) and their water kinematics at the cylinders.
    pub waves: WaveField,
    /// A jet lost (`[failure]` or a `lost` entry of `[[jet_failures]]`, from its time on): it gives no thrust, draws no power, and its
    /// azimuth and shaft stay where they were.
    pub failed_jet: Option<usize>,
    /// Each jet's failure mode other than a loss (`[[jet_failures]]`, in force now): all
    /// healthy but for a scenario's timeline.
    pub jet_conditions: [JetCondition; 3],
}

fn rot2(psi: f64) -> Matrix2<f64> {
    let (s, c) = psi.sin_cos();
    Matrix2::new(c, -s, s, c)
}

impl PlantModel {
    /// Loads on state x under `weather`, with the waves at the time of `waves_now`.
    pub fn loads(&self, x: &State, weather: &Weather, waves_now: &WavePhasors) -> Loads {
        self.loads_rotated(x, weather, waves_now, &rot2(x.pose.z))
    }

    fn loads_rotated(
        &self,
        x: &State,
        weather: &Weather,
        waves_now: &WavePhasors,
        r_ib: &Matrix2<f64>,
    ) -> Loads {
        let g = &self.geometry;
        let r_bi = r_ib.transpose();
        let origin = x.pose.xy();
        let current = weather.current_velocity();
        let water: [WaterAtCylinder; 3] = std::array::from_fn(|i| {
            let p = origin + r_ib * g.cylinder_positions[i];
            let k = self.waves.kinematics_with(waves_now, &p);
            WaterAtCylinder {
                velocity: r_bi * (current + k.velocity),
                acceleration: r_bi * k.acceleration,
            }
        });
        let relative_wind = r_bi * weather.wind_velocity() - x.nu.xy();
        let mut control = Vector3::zeros();
        let mut jet_thrust_n = [0.0; 3];
        let mut jet_power_w = [0.0; 3];
        let mut jet_inflow_mps = [0.0; 3];
        for i in 0..3 {
            let s = &g.cylinder_positions[i];
            let js = &x.jets[i];
            let unit = jet_force_body(1.0, js.azimuth_rad);
            let inflow = (point_velocity(&x.nu, s) - water[i].velocity).dot(&unit);
            let lost = self.failed_jet == Some(i);
            let thrust = if lost {
                0.0
            } else {
                self.jet.pump.thrust(js.shaft_speed_radps, inflow)
            };
            let f: Vector2<f64> = unit * thrust;
            control += Vector3::new(f.x, f.y, s.x * f.y - s.y * f.x);
            jet_thrust_n[i] = thrust;
            jet_power_w[i] = if lost { 0.0 } else { self.jet.power(js) };
            jet_inflow_mps[i] = inflow;
        }
        Loads {
            wind: self.wind.load(&relative_wind),
            water: water_load(g, &x.nu, &water),
            control,
            inertial: g.coriolis_like_q(x.nu.z),
            jet_thrust_n,
            jet_power_w,
            jet_inflow_mps,
        }
    }

    /// ẋ and the loads behind it. M(ν̇ + S(r)ν) = q(r) + q_wat + q_wind + q_c, i.e. (8e) with
    /// the transport term; ẋ = ᴵR_B ν (1a); the jets by [`JetModel::derivative`].
    pub fn derivative(
        &self,
        x: &State,
        weather: &Weather,
        waves_now: &WavePhasors,
        command: &JetCommand,
    ) -> ([f64; STATE_LEN], Loads) {
        let r = rot2(x.pose.z);
        let loads = self.loads_rotated(x, weather, waves_now, &r);
        // M(ν̇ + S(r)ν) = Σq, so ν̇ = M⁻¹ Σq − S(r)ν with S(r)ν = (−r v, r u, 0).
        let (u, v, yaw_rate) = (x.nu.x, x.nu.y, x.nu.z);
        let nu_dot = self.mass_matrix_inv
            * (loads.inertial + loads.water + loads.wind + loads.control)
            - Vector3::new(-yaw_rate * v, yaw_rate * u, 0.0);
        let v = r * x.nu.xy();
        let pose_dot = Vector3::new(v.x, v.y, x.nu.z);
        let mut d = [0.0; STATE_LEN];
        d[0..3].copy_from_slice(pose_dot.as_slice());
        d[3..6].copy_from_slice(nu_dot.as_slice());
        for i in 0..3 {
            let jd = if self.failed_jet == Some(i) {
                [0.0; 3]
            } else {
                self.jet.derivative_in(
                    &x.jets[i],
                    command.thrust_n[i],
                    command.azimuth_rad[i],
                    &self.jet_conditions[i],
                )
            };
            d[6 + 3 * i..9 + 3 * i].copy_from_slice(&jd);
            d[15 + i] = loads.jet_power_w[i].abs();
        }
        (d, loads)
    }
}
