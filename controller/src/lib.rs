//! The DP controller that would run on the platform, unchanged between simulation and sea:
//! NMEA position and heading in, an estimator (Kalman by default; §6.1's Butterworth and
//! differentiation; or none), the model-based law (19)–(22), the allocation (23)–(24), safe
//! states, jet-command frames out. [`loop_analysis`] linearises that very code in closed loop.
//!
//! [`control_loop::ControlLoop`] is the sans-IO core; [`process`] is the thin tokio shell of
//! the `controller` binary.

#![warn(missing_docs)]

pub mod advice;
pub mod alarms;
pub mod allocation;
pub mod allocation_stage;
#[cfg(feature = "shell")]
pub mod cli;
pub mod config;
pub mod control_loop;
pub mod control_step;
pub mod estimator;
pub mod fix_rate;
pub mod heading_changeover;
pub mod intake;
pub mod jets_writer;
pub mod law;
pub mod loop_analysis;
pub mod pose_estimator;
pub mod position_filter;
#[cfg(feature = "shell")]
pub mod process;
pub mod qp_allocation;
pub mod reacceptance;
pub mod refusals;
#[cfg(feature = "shell")]
pub mod run_log;
pub mod trc_line;
pub mod voting;
pub mod wave_filter;
pub mod wind_feedforward;

pub use config::ControllerConfig;
pub use control_loop::{ControlLoop, Counters, Event, Input};
pub use intake::ReceiverTime;
