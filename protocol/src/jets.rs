//! What a jets link carries: the one list of the jet-command formats, shared by the controller
//! (which writes one) and the plant (which reads it). A new format is a variant here, its codec
//! in a module of its own beside [`crate::frame`] and [`crate::adam4024`].

use serde::{Deserialize, Serialize};

/// What a jets link carries: the rig's command frames, or ADAM-4024 channel writes. One
/// enum for both ends (the controller writes it, the plant reads it).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum JetsFormat {
    /// The rig's jet-command frame (postcard + CRC, optionally authenticated): one per fix.
    #[default]
    Frame,
    /// The paper's bench: ASCII commands to ADAM-4024 analog-output modules on RS-485, one
    /// per channel per fix (`[adam4024]` says which).
    Adam4024,
}

impl std::str::FromStr for JetsFormat {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "frame" => Ok(Self::Frame),
            "adam4024" => Ok(Self::Adam4024),
            _ => Err(format!("unknown jets format {s:?}: frame or adam4024")),
        }
    }
}
