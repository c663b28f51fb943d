//! A run of the plant: the model, the environment processes, the state, and fixed-step RK4 in
//! simulated time. Commands are held between updates (zero-order hold).

use nalgebra::Vector3;
use rand::rngs::ChaCha8Rng;
use thiserror::Error;

use platform::{Geometry, GeometryError, wrap_pi};

use crate::actuator::{JetCommand, JetModel};
use crate::dynamics::{Loads, PlantModel, STATE_LEN, State};
use crate::environment::{Environment, Weather};
use crate::jet_failures::{JetCondition, JetFailureEvent, JetFailureTimeline};
use crate::rk4::rk4_step;
use crate::scenario::Scenario;
use crate::truth::{JetRow, TruthRow};
use crate::waves::{SeaState, WaveField, WavePhasors, WetColumn};
use crate::wind::WindCoefficients;

/// Why a [`Plant`] (or a [`crate::PlantRun`]) could not be built or could not write its record.
#[derive(Debug, Error)]
pub enum PlantError {
    /// The scenario's platform parameters give no valid geometry (Table 1, (2)–(4)).
    #[error("invalid platform: {0}")]
    Geometry(#[from] GeometryError),
    /// The mass and added-mass matrix M of (8f) has no inverse, so (8e) cannot be solved for the
    /// accelerations.
    #[error("the mass matrix is singular")]
    SingularMassMatrix,
    /// Writing the truth record failed.
    #[error("truth record: {0}")]
    Io(#[from] std::io::Error),
    /// The scenario's `[adam4024]` table cannot be a bench's.
    #[error("scenario: {0}")]
    Adam4024(#[from] protocol::adam4024::Adam4024ConfigError),
    /// The scenario's `[trc]` table cannot be a line's.
    #[error("scenario: {0}")]
    Trc(#[from] protocol::trc::TrcConfigError),
    /// The scenario's `[modbus]` table cannot be a server's.
    #[error("scenario: {0}")]
    Modbus(#[from] protocol::modbus::ModbusConfigError),
}

pub use record::seeds::{Stream, rng_for};
/// How often the wave phasors are recomputed from sines and cosines rather than rotated.
const REANCHOR_STEPS: u64 = 200;

/// The simulated platform of one scenario: its "true" model (geometry, M⁻¹, jets, wind
/// coefficients, waves), the current/wind processes and their RNG, the state (pose, body
/// velocities, jets, energy) and the jet command held since it last arrived (zero-order hold).
/// Advanced by simulated time only, one fixed RK4 step of `plant.step_s` at a time.
pub struct Plant {
    model: PlantModel,
    env: Environment,
    env_rng: ChaCha8Rng,
    state: State,
    command: JetCommand,
    step_s: f64,
    steps_per_sample: u64,
    step_index: u64,
    /// Wave phasors at the step's start, middle and end, and the rotations between them.
    waves_at: [WavePhasors; 3],
    half_step_rotation: WavePhasors,
    /// `[failure]` and `[[jet_failures]]` in time; what it says goes into the model each step.
    failures: JetFailureTimeline,
}

impl Plant {
    /// Builds the plant at the scenario's start pose, jets idle, simulated time 0. The environment
    /// and the wave field are drawn from the scenario's disturbance seed, so one scenario gives one
    /// realisation of the sea.
    pub fn new(scenario: &Scenario) -> Result<Self, PlantError> {
        let geometry = Geometry::new(&scenario.platform)?;
        let mass_matrix_inv = geometry
            .mass_matrix()
            .try_inverse()
            .ok_or(PlantError::SingularMassMatrix)?;
        let env_cfg = scenario.environment();
        let mut env_rng = rng_for(scenario.disturbance_seed(), Stream::Environment);
        let env = Environment::new(&env_cfg, &mut env_rng);
        let w0 = env.weather(0.0);
        let column = WetColumn {
            upper_radius_m: geometry.params.r_uc_m,
            upper_wet_length_m: geometry.upper_wet_length,
            lower_radius_m: geometry.params.r_lc_m,
            lower_length_m: geometry.params.h_lc_m,
        };
        let waves = if env_cfg.wave_components > 0 {
            let sea = SeaState::fully_developed(w0.wind_speed_mps, w0.wind_direction_rad);
            WaveField::new(
                sea,
                env_cfg.wave_components,
                &column,
                &mut rng_for(scenario.disturbance_seed(), Stream::Waves),
            )
        } else {
            WaveField::calm()
        };
        let wind = WindCoefficients::for_platform(&geometry, scenario.plant.deck_girder_height_m);
        let jet = JetModel::new(&scenario.jets);
        let half_step_rotation = waves.rotation(scenario.plant.step_s / 2.0);
        let s = &scenario.start;
        let state = State {
            pose: Vector3::new(s.x_m, s.y_m, s.psi_deg.to_radians()),
            nu: Vector3::new(s.u_mps, s.v_mps, s.r_radps),
            jets: s
                .jet_azimuth_deg
                .unwrap_or([0.0; 3])
                .map(|a| jet.idle_state(platform::wrap_pi(a.to_radians()))),
            energy_j: [0.0; 3],
        };
        Ok(Self {
            model: PlantModel {
                geometry,
                mass_matrix_inv,
                jet,
                wind,
                waves,
                failed_jet: None,
                jet_conditions: [JetCondition::HEALTHY; 3],
            },
            env,
            env_rng,
            state,
            command: JetCommand::idle(),
            step_s: scenario.plant.step_s,
            steps_per_sample: scenario.steps_per_sample(),
            step_index: 0,
            waves_at: Default::default(),
            half_step_rotation,
            failures: JetFailureTimeline::new(&scenario.jet_failure_timeline()),
        })
    }

    /// The plant's true model, which computes ẋ = f(x, u, d) ((8e) with (5)–(6), (10), (15)).
    pub fn model(&self) -> &PlantModel {
        &self.model
    }

    /// The state at [`Plant::time`]: pose in {I}, body velocities, jets, energy per jet.
    pub fn state(&self) -> &State {
        &self.state
    }

    /// The jet command held now (thrust, N; azimuth, rad; per jet A, B, C).
    pub fn command(&self) -> &JetCommand {
        &self.command
    }

    /// Simulated time, s (an integer number of steps, so no drift).
    pub fn time(&self) -> f64 {
        self.step_index as f64 * self.step_s
    }

    /// The fixed RK4 step, s (the scenario's `plant.step_s`).
    pub fn step_s(&self) -> f64 {
        self.step_s
    }

    /// The current and wind at [`Plant::time`] (speeds m/s, directions rad).
    pub fn weather(&self) -> Weather {
        self.env.weather(self.time())
    }

    /// Holds `command` from now on. Non-finite values are not applied by the actuators
    /// (a non-finite thrust idles the jet, a non-finite azimuth holds it).
    pub fn set_command(&mut self, command: JetCommand) {
        self.command = command;
    }

    /// One RK4 step; returns the truth row of the state the step started from.
    pub fn step(&mut self) -> TruthRow {
        if !self.failures.is_empty() {
            let c = self.failures.at(self.time(), self.step_s);
            self.model.jet_conditions = c.jets;
            // Lost for good (a loss takes no `for_s`), as `[failure]` has always been.
            if self.model.failed_jet.is_none() {
                self.model.failed_jet = c.lost;
            }
        }
        if self.step_index > 0 && self.step_index.is_multiple_of(self.steps_per_sample) {
            self.env.next_interval(&mut self.env_rng);
        }
        let t = self.time();
        // RK4 evaluates at t, t + h/2 (twice), t + h. The phasors at t are the last step's end,
        // recomputed exactly every REANCHOR_STEPS steps (rotation by complex products is two
        // multiplications a component instead of a sine and a cosine, and drifts ~1e-16 a step).
        self.waves_at.swap(0, 2);
        let [w0, w1, w2] = &mut self.waves_at;
        if self.step_index.is_multiple_of(REANCHOR_STEPS) {
            self.model.waves.phasors_at(t, w0);
        }
        w0.advanced(&self.half_step_rotation, w1);
        w1.advanced(&self.half_step_rotation, w2);
        let (model, env, command, waves_at) =
            (&self.model, &self.env, &self.command, &self.waves_at);
        let mut first: Option<(Loads, Weather)> = None;
        let mut stage = 0;
        let next = rk4_step(
            |tt, x: &[f64; STATE_LEN]| {
                let weather = env.weather(tt);
                let waves_now = &waves_at[[0, 1, 1, 2][stage.min(3)]];
                stage += 1;
                let (d, loads) =
                    model.derivative(&State::from_array(x), &weather, waves_now, command);
                if first.is_none() {
                    first = Some((loads, weather));
                }
                d
            },
            t,
            &self.state.to_array(),
            self.step_s,
        );
        let (loads, weather) = first.expect("rk4 evaluates the derivative");
        let elevation = self
            .model
            .waves
            .elevation_with(&self.waves_at[0], &self.state.pose.xy());
        let row = self.row(t, &loads, &weather, elevation);
        let mut s = State::from_array(&next);
        for j in &mut s.jets {
            self.model.jet.enforce_limits(j);
        }
        self.state = s;
        self.step_index += 1;
        row
    }

    /// Steps until the simulated time reaches `t_s` (to within half a step).
    pub fn advance_to(&mut self, t_s: f64, mut on_row: impl FnMut(&TruthRow)) {
        while self.time() + 0.5 * self.step_s <= t_s {
            let row = self.step();
            on_row(&row);
        }
    }

    /// The truth row of the current state (for the last row of a run).
    pub fn truth_row(&self) -> TruthRow {
        let t = self.time();
        let weather = self.env.weather(t);
        let mut phasors = WavePhasors::default();
        self.model.waves.phasors_at(t, &mut phasors);
        let loads = self.model.loads(&self.state, &weather, &phasors);
        let elevation = self
            .model
            .waves
            .elevation_with(&phasors, &self.state.pose.xy());
        self.row(t, &loads, &weather, elevation)
    }

    /// The failures that have begun so far, with when they began and ended (the summary's
    /// `jet_failures`).
    pub fn jet_failure_events(&self) -> Vec<JetFailureEvent> {
        self.failures.events()
    }

    /// The platform's distance from its target (m) and heading error (°) at a step, for the
    /// failures' worst-since figures (nothing to do without failures).
    pub fn observe_station_error(&mut self, pos_error_m: f64, heading_error_deg: f64) {
        self.failures
            .observe_station_error(pos_error_m, heading_error_deg);
    }

    /// Whether the run has any jet failure on its timeline.
    pub fn has_jet_failures(&self) -> bool {
        !self.failures.is_empty()
    }

    /// What the jets' drives read of themselves (what TRD and the Modbus feedback report):
    /// per jet the shaft speed, rad/s, and the azimuth φ by the drive's encoder, rad: the
    /// achieved azimuth but for an `azimuth_offset` failure, whose encoder reads the offset
    /// less (it steers that reading onto the demand).
    pub fn drive_feedback(&self) -> ([f64; 3], [f64; 3]) {
        let jets = &self.state.jets;
        let offset = self.model.jet_conditions.map(|c| c.azimuth_offset_rad);
        (
            jets.map(|j| j.shaft_speed_radps),
            std::array::from_fn(|i| encoder_reading(jets[i].azimuth_rad, offset[i])),
        )
    }

    /// Each jet's azimuth encoder's offset now, rad (0 but for an `azimuth_offset` failure).
    pub fn encoder_offset_rad(&self) -> [f64; 3] {
        self.model.jet_conditions.map(|c| c.azimuth_offset_rad)
    }

    /// Loads on the current state (what the truth row reports), for inspection.
    pub fn loads_now(&self) -> Loads {
        let mut phasors = WavePhasors::default();
        self.model.waves.phasors_at(self.time(), &mut phasors);
        self.model.loads(&self.state, &self.weather(), &phasors)
    }

    fn row(&self, t: f64, loads: &Loads, weather: &Weather, wave_elevation_m: f64) -> TruthRow {
        let s = &self.state;
        let jets = std::array::from_fn(|i| {
            let j = &s.jets[i];
            JetRow {
                thrust_cmd_n: self.command.thrust_n[i],
                thrust_n: loads.jet_thrust_n[i],
                azimuth_cmd_rad: self.command.azimuth_rad[i],
                azimuth_rad: wrap_pi(j.azimuth_rad),
                shaft_speed_rpm: j.shaft_speed_radps * 60.0 / std::f64::consts::TAU,
                engine_torque_nm: j.engine_torque_nm,
                power_kw: loads.jet_power_w[i] / 1e3,
                energy_kj: s.energy_j[i] / 1e3,
            }
        });
        TruthRow {
            t_s: t,
            x_m: s.pose.x,
            y_m: s.pose.y,
            psi_rad: wrap_pi(s.pose.z),
            u_mps: s.nu.x,
            v_mps: s.nu.y,
            r_radps: s.nu.z,
            jets,
            wind_load: loads.wind.into(),
            water_load: loads.water.into(),
            wind_speed_mps: weather.wind_speed_mps,
            wind_direction_rad: weather.wind_direction_rad,
            current_speed_mps: weather.current_speed_mps,
            current_direction_rad: weather.current_direction_rad,
            wave_elevation_m,
        }
    }
}

/// What an azimuth encoder `offset_rad` off reads of azimuth `azimuth_rad` (wrapped to ±π
/// when off; the same bits when it is not).
pub fn encoder_reading(azimuth_rad: f64, offset_rad: f64) -> f64 {
    if offset_rad != 0.0 {
        wrap_pi(azimuth_rad - offset_rad)
    } else {
        azimuth_rad
    }
}
