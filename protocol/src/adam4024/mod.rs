//! The jets' analog path of the paper's bench (§6.2, Fig. 19d): Advantech ADAM-4024 analog-output
//! modules on RS-485, both sides of their ASCII protocol, sans-IO. It owns the command and reply
//! text, the optional checksum, the modules' 12-bit outputs, their communication watchdog and
//! emergency-stop values, and the mapping of three jets' thrust and azimuth onto channels.
//!
//! Source: Advantech, *ADAM-4000 Series User's Manual*: the ADAM-4024 command table (ch. 4,
//! p. 4-25), the ADAM-4024 command review (ch. 6, pp. 6-19 to 6-21) and the analog data-out
//! command's replies (ch. 6, `#AA`, p. 6-6). The commands used here:
//!
//! | command | what | reply |
//! |---|---|---|
//! | `#AACn(data)` | channel n (0–3) outputs `data` (engineering units, `+dd.ddd` mA or V) | `>` valid; `?AA` out of range (the module outputs the nearest value in range) |
//! | `#AAECn(data)` | `data` is channel n's emergency-stop value | `>` (as `#AACn`: the manual lists no other) |
//! | `$AAX0nnnn` | communication watchdog cycle, nnnn × 0.1 s (0000: off) | `!AA` |
//! | `$AAX1` | read the watchdog cycle | `!AAnnnn` |
//! | `$AA6Cn` | read back channel n's last value | `!AA(data)` |
//! | `$AAM` | module name | `!AA4024` |
//!
//! Every command and reply ends with a CR. With the checksum enabled (`%AANNTTCCFF`), two
//! upper-case hex digits, the sum of every character before them mod 256, come before the CR,
//! in both directions. A module does not answer at all on a syntax or communication error (a
//! wrong checksum) or a command for an address it does not have: the host sees a timeout.
//! `?AA` answers a command it parsed but cannot do. When the watchdog's cycle passes with no
//! valid command for the module, every channel goes to its emergency-stop value until the
//! next data command.
//!
//! This file is the codec both sides share (command and reply text, the checksum, the CR
//! framer); `config.rs` maps three jets onto channels ([`Adam4024Config`]), `bus.rs` is the
//! modules (the plant's side, [`Adam4024Bus`]), `host.rs` the controller's ([`Adam4024Host`]). The line's timing is `links::serial_line`'s.

use serde::{Deserialize, Serialize};
use std::fmt::Write as _;

mod bus;
mod config;
mod host;
#[cfg(test)]
mod tests;

pub use bus::{Adam4024Bus, BusCounters, BusEvent};
pub use config::{
    Adam4024Config, Adam4024ConfigError, AzimuthSignal, ChannelRef, JetSignals, OutputRange,
};
pub use host::{Adam4024Host, HostCounters};

/// Why a frame key cannot go with the ADAM-4024 path (refused at start by the controller and
/// the plant): the modules' ASCII commands are fixed by their firmware, `#AACn+dd.ddd` with at
/// most a two-digit checksum, and a module answers nothing to anything else, so there is no
/// field a MAC could travel in and nothing on the module that could check one. A keyed line to
/// the modules needs a gateway that verifies frames and speaks ASCII on a bus of its own.
pub const NO_ROOM_FOR_A_MAC: &str = "a frame key (auth_key_file, --auth-key-file) cannot \
    authenticate the ADAM-4024 path: the modules' ASCII commands (#AACn+dd.ddd, at most a \
    two-digit checksum) have no room for a MAC and the modules could not check one. Keep the \
    RS-485 bus physically inside the platform and drop the key, or use jets_format = \"frame\" \
    (HMAC-SHA-256 tagged) to a gateway that drives the modules";

/// Longest line either side writes (`#AAECn+dd.dddHH` and the CR is 16); anything longer is
/// garbage and is dropped at the CR.
pub const MAX_LINE: usize = 32;

/// The DAC's resolution: 12 bits over the output range.
pub const DAC_CODES: f64 = 4095.0;

/// `#AA<kind>n+dd.ddd` (kind "C" for data out, "EC" for the emergency-stop value), without
/// checksum or CR.
pub fn data_command(kind: &str, c: ChannelRef, value: f64) -> String {
    let mut s = String::with_capacity(16);
    let _ = write!(s, "#{:02X}{kind}{}", c.address, c.channel);
    push_value(&mut s, value);
    s
}

/// Engineering units as the 4024 takes them: sign, two digits, three decimals ("+12.345").
pub fn push_value(s: &mut String, value: f64) {
    let v = if value.is_finite() { value } else { 0.0 };
    let _ = write!(
        s,
        "{}{:06.3}",
        if v < 0.0 { '-' } else { '+' },
        v.abs().min(99.999)
    );
}

/// The checksum: the sum of the characters mod 256.
pub fn checksum(text: &[u8]) -> u8 {
    text.iter().fold(0u8, |a, &b| a.wrapping_add(b))
}

/// `text` as it goes on the wire: with its checksum when `with_checksum`, then the CR.
pub fn wire(text: &str, with_checksum: bool, out: &mut Vec<u8>) {
    out.extend_from_slice(text.as_bytes());
    if with_checksum {
        const HEX: &[u8; 16] = b"0123456789ABCDEF";
        let c = checksum(text.as_bytes());
        out.extend_from_slice(&[HEX[usize::from(c >> 4)], HEX[usize::from(c & 15)]]);
    }
    out.push(b'\r');
}

/// A line's text without its checksum, if the checksum is right (or none is expected).
fn strip_checksum(line: &[u8], with_checksum: bool) -> Option<&[u8]> {
    if !with_checksum {
        return Some(line);
    }
    if line.len() < 3 {
        return None;
    }
    let (text, sum) = line.split_at(line.len() - 2);
    let sum = std::str::from_utf8(sum).ok()?;
    let found = u8::from_str_radix(sum, 16).ok()?;
    (found == checksum(text) && sum.bytes().all(|b| !b.is_ascii_lowercase())).then_some(text)
}

/// CR-terminated lines out of a byte stream, each at most [`MAX_LINE`] (longer ones are
/// counted and dropped whole); LF and NUL are ignored (RS-485 converters add them).
#[derive(Debug, Default, Clone)]
pub struct CrFramer {
    line: Vec<u8>,
    overlong: bool,
    /// Lines dropped at their CR for exceeding [`MAX_LINE`] bytes.
    pub overlong_lines: u64,
}

impl CrFramer {
    /// Feeds bytes; calls `on_line` with each CR-terminated line (without the CR; an empty line
    /// too); an unfinished line is kept for the next call.
    pub fn push(&mut self, bytes: &[u8], mut on_line: impl FnMut(&[u8])) {
        for &b in bytes {
            match b {
                b'\r' => {
                    if self.overlong {
                        self.overlong_lines += 1;
                    } else {
                        on_line(&self.line);
                    }
                    self.line.clear();
                    self.overlong = false;
                }
                b'\n' | 0 => {}
                _ if self.line.len() >= MAX_LINE => self.overlong = true,
                _ => self.line.push(b),
            }
        }
    }
}

/// A value in engineering units: optional sign, digits, optional decimals; nothing else.
fn parse_value(s: &str) -> Option<f64> {
    let digits = s.strip_prefix(['+', '-']).unwrap_or(s);
    let ok = !digits.is_empty()
        && digits.len() <= 7
        && digits.bytes().all(|b| b.is_ascii_digit() || b == b'.')
        && digits.bytes().filter(|&b| b == b'.').count() <= 1
        && digits.bytes().any(|b| b.is_ascii_digit());
    ok.then(|| s.parse().ok()).flatten()
}
