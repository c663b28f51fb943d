//! The GPS path of the rig, after the paper's §6.2: real measurement noise from recordings of
//! stationary receivers superimposed on the simulated fixes, faults of real links, and the
//! links themselves (UDP, serial, or a pty that the controller opens as a serial port).
//! Also home of the `hil` launcher that runs plant, bridge and controller together.
//!
//! [`recorded_noise`], [`noise_injector`], [`faults`] and [`pipeline`] are sans-IO;
//! [`process`] is the `hil-bridge` binary's shell.

pub mod faults;
pub mod launcher;
pub mod noise_injector;
pub mod pipeline;
pub mod process;
pub mod recorded_noise;
pub mod report;
pub mod rig;
pub mod sweep;
