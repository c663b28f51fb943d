//! Which channels carry which jet's thrust and azimuth, in what range, and the signals
//! three jets' commands become: the bench's wiring (`[adam4024]` in a scenario or the
//! controller's config).

use super::*;

/// A channel table no bench could have, as [`Adam4024Config::validate`] finds it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Adam4024ConfigError {
    /// Two signals on one channel.
    #[error("[adam4024]: a channel carries two signals")]
    ChannelUsedTwice,
    /// `thrust_full_scale_n` zero, negative or not a number.
    #[error("[adam4024] thrust_full_scale_n must be positive, got {0}")]
    ThrustFullScale(f64),
    /// `watchdog_s` outside what the modules' `$AAX0nnnn` can hold.
    #[error("[adam4024] watchdog_s {0} is outside the modules' 0.1-999.9 s")]
    Watchdog(f64),
    /// `reply_timeout_s` outside (0, 1] s.
    #[error("[adam4024] reply_timeout_s must be in (0, 1] s, got {0}")]
    ReplyTimeout(f64),
    /// `baud` zero.
    #[error("[adam4024] baud must be positive")]
    Baud,
    /// An `emergency_azimuth_deg` that is not a number.
    #[error("[adam4024] emergency_azimuth_deg must be finite")]
    EmergencyAzimuth,
}

/// A channel: the module's address (00–FF, hex in the text) and its output (0–3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct ChannelRef {
    /// The module's RS-485 address, the `AA` of its commands (two hex digits in the text).
    pub address: u8,
    /// The module's analog output, the `n` of `#AACn`: 0–3.
    pub channel: u8,
}

impl std::fmt::Display for ChannelRef {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:02X}:{}", self.address, self.channel)
    }
}

impl std::str::FromStr for ChannelRef {
    type Err = String;
    /// "AA:n": hex address, channel 0–3.
    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || format!("channel {s:?}: want \"AA:n\" (hex module address, channel 0-3)");
        let (a, c) = s.split_once(':').ok_or_else(bad)?;
        let address = u8::from_str_radix(a, 16).map_err(|_| bad())?;
        let channel: u8 = c.parse().map_err(|_| bad())?;
        if a.len() != 2 || channel > 3 {
            return Err(bad());
        }
        Ok(Self { address, channel })
    }
}

impl Serialize for ChannelRef {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> Deserialize<'de> for ChannelRef {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        s.parse().map_err(serde::de::Error::custom)
    }
}

/// The output range a channel is configured for (`$AA7CnRxx`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum OutputRange {
    /// 4–20 mA: a live zero, so a cut wire (0 mA) reads as a fault, not as the range's bottom.
    #[serde(rename = "4-20mA")]
    Current4To20,
    /// 0–20 mA.
    #[serde(rename = "0-20mA")]
    Current0To20,
    /// −10 to +10 V.
    #[serde(rename = "+-10V")]
    Voltage10,
}

impl OutputRange {
    /// (low, high) of the range, mA or V.
    pub fn span(self) -> (f64, f64) {
        match self {
            Self::Current4To20 => (4.0, 20.0),
            Self::Current0To20 => (0.0, 20.0),
            Self::Voltage10 => (-10.0, 10.0),
        }
    }

    /// The value the DAC really outputs for `value`: clamped to the range and rounded to one of
    /// its 4096 codes. Also whether `value` was out of range.
    pub fn quantise(self, value: f64) -> (f64, bool) {
        let (lo, hi) = self.span();
        let out_of_range = !(lo..=hi).contains(&value);
        let code = ((value.clamp(lo, hi) - lo) / (hi - lo) * DAC_CODES).round();
        (lo + code * (hi - lo) / DAC_CODES, out_of_range)
    }

    /// The signal for a fraction 0…1 of the range.
    pub fn at(self, fraction: f64) -> f64 {
        let (lo, hi) = self.span();
        lo + fraction.clamp(0.0, 1.0) * (hi - lo)
    }

    /// The fraction 0…1 of the range a signal is at.
    pub fn fraction(self, signal: f64) -> f64 {
        let (lo, hi) = self.span();
        ((signal - lo) / (hi - lo)).clamp(0.0, 1.0)
    }
}

/// How a jet's azimuth is carried.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AzimuthSignal {
    /// One channel, 0…360° over the range (the azimuth in {B}, counter-clockwise from x_b).
    Angle,
    /// Two channels, cos and sin of the azimuth over −1…1: no jump at 0°/360°, for a drive that
    /// takes a resolver-style pair; three jets then need nine channels (three modules).
    SinCos,
}

/// `[adam4024]`: which channel carries what, the range, the watchdog. Shared by the
/// controller (which writes) and the plant's emulation (which decodes), so both ends agree by
/// construction when they read the same table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Adam4024Config {
    /// Thrust of jets A, B, C ("AA:n").
    pub thrust_channels: [ChannelRef; 3],
    /// Azimuth of jets A, B, C (with `sin-cos`: the cosine).
    pub azimuth_channels: [ChannelRef; 3],
    /// With `sin-cos`: the sine of each azimuth.
    pub azimuth_sin_channels: [ChannelRef; 3],
    /// Whether an azimuth is one angle channel or a cos/sin pair of channels.
    pub azimuth_signal: AzimuthSignal,
    /// Every channel's range. 4–20 mA by default: a live zero, so a cut wire (0 mA) is seen by
    /// the drive as a fault, not as "no thrust".
    pub range: OutputRange,
    /// The thrust at the top of the range, N (the paper's bollard thrust at full shaft speed);
    /// one 12-bit step is then 4.9 N.
    pub thrust_full_scale_n: f64,
    /// Append the two-digit checksum to every command and expect it on every reply.
    pub checksum: bool,
    /// The modules' communication watchdog, s (0.1 s steps, up to 999.9 s). 3 s: longer than
    /// the controller's own `fix_timeout_s` (2 s) plus its 0.1 s tick, because the controller
    /// itself goes to idle after 2 s without fixes and keeps writing idle at 10 Hz; the modules'
    /// watchdog is for a controller or a line that is dead, so it must not fire first.
    pub watchdog_s: f64,
    /// A command unanswered for this long counts as a timeout, s. 50 ms: a 16-character
    /// command and its 2-character reply take 19 ms on the wire at 9 600 baud, and a module
    /// answers within a few ms (the manual's 4000 series turnaround).
    pub reply_timeout_s: f64,
    /// The RS-485 line's rate, for the load figure (six writes and replies per fix must fit),
    /// and the pace of the line in real time.
    pub baud: u32,
    /// In real time, the plant's emulation takes each command only when its last character
    /// would have arrived at `baud` (10 bits a character), on a half-duplex line that its
    /// replies occupy too: the jets then see the line's delay (94 ms for a fix's six writes
    /// and replies at 9600 baud), as on the bench. Lockstep is never paced.
    pub pace_line: bool,
    /// Each jet's azimuth when the watchdog fires (or at emergency stop), degrees in {B} (the
    /// φ of (7c)). None: each pushing out from the cylinders' centroid, so that three jets at
    /// idle thrust cancel (no net force, no net moment) whatever the platform is doing.
    pub emergency_azimuth_deg: Option<[f64; 3]>,
}

impl Default for Adam4024Config {
    fn default() -> Self {
        let ch = |address, channel| ChannelRef { address, channel };
        Self {
            thrust_channels: [ch(1, 0), ch(1, 1), ch(1, 2)],
            azimuth_channels: [ch(2, 0), ch(2, 1), ch(2, 2)],
            azimuth_sin_channels: [ch(3, 0), ch(3, 1), ch(3, 2)],
            azimuth_signal: AzimuthSignal::Angle,
            range: OutputRange::Current4To20,
            thrust_full_scale_n: 20_000.0,
            checksum: false,
            watchdog_s: 3.0,
            reply_timeout_s: 0.05,
            baud: 9_600,
            pace_line: true,
            emergency_azimuth_deg: None,
        }
    }
}

/// A jet command as the channels carry it: thrust N, azimuth rad.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JetSignals {
    /// Thrust demand per jet, order A, B, C, N: 0 at the range's bottom, `thrust_full_scale_n`
    /// at its top.
    pub thrust_n: [f64; 3],
    /// Azimuth demand φ per jet, order A, B, C, rad, as in [`crate::JetCommandFrame`]; decoded
    /// into (−π, π].
    pub azimuth_rad: [f64; 3],
}

impl Adam4024Config {
    /// Every channel used, in the order the host writes them for one fix: jet A's thrust and
    /// azimuth (and sine), then B's, then C's. The last is the one whose write completes a
    /// fix's command (see the plant's lockstep rule).
    pub fn channels(&self) -> Vec<ChannelRef> {
        let mut v = Vec::with_capacity(9);
        for i in 0..3 {
            v.push(self.thrust_channels[i]);
            v.push(self.azimuth_channels[i]);
            if self.azimuth_signal == AzimuthSignal::SinCos {
                v.push(self.azimuth_sin_channels[i]);
            }
        }
        v
    }

    /// The modules' addresses, each once, in ascending order.
    pub fn modules(&self) -> Vec<u8> {
        let mut a: Vec<u8> = self.channels().iter().map(|c| c.address).collect();
        a.sort_unstable();
        a.dedup();
        a
    }

    /// Refuses a table no bench could have: a channel used twice, a non-positive full scale,
    /// a watchdog outside 0.1…999.9 s.
    pub fn validate(&self) -> Result<(), Adam4024ConfigError> {
        let ch = self.channels();
        let mut seen = ch.clone();
        seen.sort_unstable();
        seen.dedup();
        if seen.len() != ch.len() {
            return Err(Adam4024ConfigError::ChannelUsedTwice);
        }
        if !(self.thrust_full_scale_n.is_finite() && self.thrust_full_scale_n > 0.0) {
            return Err(Adam4024ConfigError::ThrustFullScale(
                self.thrust_full_scale_n,
            ));
        }
        if !(0.1..=999.9).contains(&self.watchdog_s) {
            return Err(Adam4024ConfigError::Watchdog(self.watchdog_s));
        }
        if !(self.reply_timeout_s > 0.0 && self.reply_timeout_s <= 1.0) {
            return Err(Adam4024ConfigError::ReplyTimeout(self.reply_timeout_s));
        }
        if self.baud == 0 {
            return Err(Adam4024ConfigError::Baud);
        }
        if let Some(a) = self.emergency_azimuth_deg
            && a.iter().any(|x| !x.is_finite())
        {
            return Err(Adam4024ConfigError::EmergencyAzimuth);
        }
        Ok(())
    }

    /// The (channel, signal) writes for one command, in [`Self::channels`] order. Thrust is
    /// 0…full scale over the range; the angle 0…360° (wrapped) over it; cos and sin −1…1.
    pub fn encode_signals(&self, jets: &JetSignals) -> Vec<(ChannelRef, f64)> {
        let r = self.range;
        let mut v = Vec::with_capacity(9);
        for i in 0..3 {
            let thrust = jets.thrust_n[i] / self.thrust_full_scale_n;
            v.push((self.thrust_channels[i], r.at(thrust)));
            let az = jets.azimuth_rad[i];
            match self.azimuth_signal {
                AzimuthSignal::Angle => {
                    let turn = az.rem_euclid(std::f64::consts::TAU) / std::f64::consts::TAU;
                    v.push((self.azimuth_channels[i], r.at(turn)));
                }
                AzimuthSignal::SinCos => {
                    v.push((self.azimuth_channels[i], r.at(0.5 + 0.5 * az.cos())));
                    v.push((self.azimuth_sin_channels[i], r.at(0.5 + 0.5 * az.sin())));
                }
            }
        }
        v
    }

    /// The command the channels' outputs stand for (`output(channel)` gives each one's signal).
    /// Azimuths in (−π, π].
    pub fn decode_signals(&self, output: impl Fn(ChannelRef) -> f64) -> JetSignals {
        let r = self.range;
        let mut j = JetSignals {
            thrust_n: [0.0; 3],
            azimuth_rad: [0.0; 3],
        };
        for i in 0..3 {
            j.thrust_n[i] = r.fraction(output(self.thrust_channels[i])) * self.thrust_full_scale_n;
            let az = match self.azimuth_signal {
                AzimuthSignal::Angle => {
                    r.fraction(output(self.azimuth_channels[i])) * std::f64::consts::TAU
                }
                AzimuthSignal::SinCos => {
                    let c = 2.0 * r.fraction(output(self.azimuth_channels[i])) - 1.0;
                    let s = 2.0 * r.fraction(output(self.azimuth_sin_channels[i])) - 1.0;
                    s.atan2(c)
                }
            };
            j.azimuth_rad[i] = wrap_pi(az);
        }
        j
    }

    /// The set-up a host writes at start: each module's watchdog, each channel's
    /// emergency-stop value (`idle` thrust on the azimuths `emergency_azimuth_rad`).
    pub fn setup_commands(&self, idle: &JetSignals) -> Vec<String> {
        let mut v = Vec::new();
        let cycles = (self.watchdog_s * 10.0).round() as u32;
        for a in self.modules() {
            v.push(format!("${a:02X}X0{cycles:04}"));
        }
        for (c, s) in self.encode_signals(idle) {
            v.push(data_command("EC", c, s));
        }
        v
    }

    /// Bytes on the wire for one fix: the commands and their `>` replies, with checksums
    /// and CRs.
    pub fn bytes_per_fix(&self) -> usize {
        let extra = if self.checksum { 3 } else { 1 };
        // "#AACn+dd.ddd" is 12 characters, ">" 1.
        self.channels().len() * (12 + extra + 1 + extra)
    }

    /// The fraction of the line's time one fix's traffic takes at `rate_hz` (10 bits a
    /// character: start, 8 data, stop).
    pub fn line_load(&self, rate_hz: f64) -> f64 {
        self.bytes_per_fix() as f64 * 10.0 / self.baud as f64 * rate_hz
    }
}

pub(super) fn wrap_pi(a: f64) -> f64 {
    let w = a.rem_euclid(std::f64::consts::TAU);
    if w > std::f64::consts::PI {
        w - std::f64::consts::TAU
    } else {
        w
    }
}
