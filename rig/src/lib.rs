//! The `hil` bench: the rig around plant, hil-bridge and controller. [`harness`] runs the
//! loop in one process through the same sans-IO code as the processes; [`launcher`] runs the
//! three binaries with their links wired; [`sweep`] runs §5.1's sets over ω_n; [`report`]
//! draws runs, sweeps and the closed-loop analysis; [`bench_ipc`] measures the IPC floor
//! under `hil run`; [`capability`] finds the DP capability envelope, intact and after a jet's
//! loss. [`cmd`] holds the `hil` commands themselves.

#![warn(missing_docs)]

pub mod acceptance;
pub mod bench_ipc;
pub mod campaign;
pub mod capability;
pub mod cmd;
pub mod fixtures;
pub mod fmea;
pub mod harness;
pub mod launcher;
pub mod parallel;
pub mod plot;
pub mod report;
pub mod scenario;
pub mod shard;
pub mod summary;
pub mod sweep;
