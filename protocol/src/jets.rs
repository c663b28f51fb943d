//! What a jets link carries: the one list of the jet-command formats, shared by the controller
//! (which writes one) and the plant (which reads it). A new format is a variant here, its codec
//! in a module of its own beside [`crate::frame`], [`crate::adam4024`] and [`crate::trc`].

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
    /// The standard jet interface of DP systems: IEC 61162-1 (NMEA 0183) TRC thruster demands,
    /// one per jet per fix, answered by TRD responses on the same line (`[trc]` says which
    /// thruster number is which jet).
    Trc,
    /// Modbus registers (`protocol::modbus`): one write of the demands and a heartbeat per
    /// command, to a server on Modbus TCP or RTU (`[modbus]` says its unit id and watchdog).
    Modbus,
}

impl JetsFormat {
    /// Every format, in the order `--help` lists them.
    pub const ALL: [JetsFormat; 4] = [
        JetsFormat::Frame,
        JetsFormat::Adam4024,
        JetsFormat::Trc,
        JetsFormat::Modbus,
    ];

    /// Its name in configurations and on command lines (`jets_format`, `--commands-format`).
    pub fn name(self) -> &'static str {
        match self {
            Self::Frame => "frame",
            Self::Adam4024 => "adam4024",
            Self::Trc => "trc",
            Self::Modbus => "modbus",
        }
    }

    /// Whether the far end answers on the same line (the ADAM-4024 modules' replies on their
    /// half-duplex bus, the thruster drives' TRD): the plant then writes back on the link it reads, and over serial the
    /// rig gives the line its own pty pair, opened by the plant's emulated devices.
    pub fn answers(self) -> bool {
        match self {
            Self::Frame => false,
            Self::Adam4024 | Self::Trc | Self::Modbus => true,
        }
    }
}

impl JetsFormat {
    /// Why a frame key cannot be used with this format (it has no room for a MAC), if so.
    pub fn refuses_a_key(self) -> Option<&'static str> {
        match self {
            Self::Frame => None,
            Self::Adam4024 => Some(crate::adam4024::NO_ROOM_FOR_A_MAC),
            Self::Trc => Some(crate::trc::NO_ROOM_FOR_A_MAC),
            Self::Modbus => Some(crate::modbus::NO_AUTHENTICATION),
        }
    }
}

impl std::fmt::Display for JetsFormat {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for JetsFormat {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Self::ALL
            .into_iter()
            .find(|f| f.name() == s)
            .ok_or_else(|| {
                let names: Vec<_> = Self::ALL.iter().map(|f| f.name()).collect();
                format!("unknown jets format {s:?}: {}", names.join(" or "))
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_format_is_read_back_from_its_name_and_nothing_else_is() {
        for f in JetsFormat::ALL {
            assert_eq!(f.name().parse::<JetsFormat>(), Ok(f));
            assert_eq!(f.to_string(), f.name());
        }
        let e = "pwm".parse::<JetsFormat>().unwrap_err();
        assert_eq!(
            e,
            "unknown jets format \"pwm\": frame or adam4024 or trc or modbus"
        );
    }
}
