//! What crosses the rig's wires, and nothing of how it travels: NMEA 0183 sentences (parsing
//! with checksums and limits, writing, line framing), gpsd's JSON reports, WGS84 lat/lon ⇄
//! local metres (the one unit conversion at the wire's edge that needs a model), the
//! jet-command frame, the ADAM-4024 analog-output modules' ASCII protocol, and Modbus (TCP and
//! RTU) with the jets' register map.
//!
//! Everything here is sans-IO, by construction: the crate depends on no async runtime and
//! opens nothing; its parsers are fed bytes, never panic and hold a bounded number of them
//! (`dp-fuzz` runs each). How bytes travel (addresses, links, a serial line's timing, a log's
//! replay) is the `links` crate's; what a run leaves behind (MCAP, the random streams that
//! identify it) is `record`'s.

#![warn(missing_docs)]

pub mod adam4024;
pub mod frame;
pub mod geodesy;
pub mod gpsd;
pub mod jets;
pub mod modbus;
pub mod nmea;
pub mod trc;

pub use frame::{FrameDecoder, FrameError, JetCommandFrame};
pub use geodesy::{LocalFrame, Site};
