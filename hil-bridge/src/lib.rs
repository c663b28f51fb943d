//! The GPS path of the rig, after the paper's §6.2: real measurement noise from recordings of
//! stationary receivers superimposed on the simulated fixes, faults of real links, and the
//! links themselves (UDP, serial, or a pty that the controller opens as a serial port).
//! It knows NMEA and links (`protocol`), not the plant or the controller: it is the process a
//! user puts on a real receiver's line. The rig that runs the three together is `rig`.
//!
//! [`recorded_noise`], [`noise_injector`], [`faults`], [`sensor_faults`], [`pipeline`] and
//! [`suite`] are sans-IO; [`process`] is the `hil-bridge` binary's shell.

#![warn(missing_docs)]

#[cfg(feature = "shell")]
pub mod cli;
pub mod faults;
pub mod noise_injector;
pub mod pipeline;
#[cfg(feature = "shell")]
pub mod process;
pub mod recorded_noise;
pub mod sensor_faults;
pub mod setup;
pub mod suite;
