//! The plant's physics as a pure, deterministic library: the sea, wind and waves of §3, the
//! hydrodynamic forces (5)–(6), the pump-jet actuators of §1.4, and the equations of motion
//! (8e) integrated by fixed-step RK4. Same scenario and seed ⇒ bit-identical truth record.
//!
//! No I/O and no clock: [`simulation::Plant`] is advanced by simulated time only; the plant
//! process (a later shell) moves bytes and passes times in.

#![warn(missing_docs)]

pub mod actuator;
#[cfg(feature = "shell")]
pub mod cli;
pub mod commands;
pub mod dynamics;
pub mod environment;
pub mod gps;
pub mod hydrodynamics;
pub mod jet_failures;
pub mod metrics;
#[cfg(feature = "shell")]
pub mod process;
pub mod rk4;
pub mod run;
#[cfg(feature = "shell")]
pub mod run_log;
pub mod scenario;
pub mod simulation;
pub mod trc_intake;
pub mod truth;
pub mod waves;
pub mod wind;

pub use actuator::{JetCommand, JetState};
pub use run::{Next, PlantRun, Summary};
pub use scenario::{Disturbance, Scenario, ScenarioError};
pub use simulation::{Plant, PlantError};
pub use truth::{TruthRecorder, TruthRow};
