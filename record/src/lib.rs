//! A run's identity and its record. A run is reproducible from its scenario and seed: the
//! seed keys one random stream per purpose ([`seeds`]), and those purposes' numbers are part of
//! every `trajectory_sha256`. What a run leaves to look at afterwards is its MCAP log
//! ([`mcap_log`], behind the `mcap` feature: a file format with zstd): topics, schemas, the
//! writer each process uses and the merge of their logs into one file.

#![warn(missing_docs)]

#[cfg(feature = "mcap")]
pub mod mcap_log;
pub mod seeds;
