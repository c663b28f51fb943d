//! How the rig's bytes travel, and nothing of what they mean: link addresses (`udp://`,
//! `serial://`, `tcp://`, `tcp-server://`, `gpsd://`, `file://`), one model of a serial line's
//! timing (the ADAM-4024 bus and the bridge's baud limit), a recorded log's replay pacing, and
//! behind the `io` feature the async opening of links and what every process's shell does
//! alike (signals, ready and summary files, timerfd pacing, tracing set-up).
//!
//! Without `io` the crate is sans-IO (addresses, [`serial_line`], [`replay`]) and pulls in no
//! tokio: the cores (`plant`, `controller`, `hil-bridge` without their `shell`) depend on that
//! half only.

#![warn(missing_docs)]

pub mod address;
#[cfg(feature = "io")]
pub mod duplex;
#[cfg(feature = "io")]
pub mod link;
pub mod live_input;
pub mod replay;
pub mod serial_line;
pub mod supervision;
#[cfg(feature = "io")]
pub mod tcp;
pub mod timed_chunks;

pub use address::{AddressError, Carries, LinkAddress};
#[cfg(feature = "io")]
pub use link::{Link, LinkError};
pub use serial_line::SerialLine;
