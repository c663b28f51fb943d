//! Faults of named sensors on a timeline (a scenario's `[[faults.sensor]]` entries, the
//! `--sensor-fault` flags): drift, freeze, offset, scaled noise, loss, a wrong talker, quality
//! flags, several at once, each from `at_s` for `for_s`. A path knows which of its sentences
//! are which sensor's ([`SensorNames`]: GGA, RMC, GNS its position receiver's; HDT, THS,
//! `$PTNL,AVR` its heading sensor's; MWV its wind sensor's) and acts on its own sensors'
//! entries only. Sans-IO: lines in, lines out, on the sentences' own clock; every byte is read
//! and written by `protocol`'s parser and writer.

use protocol::nmea::{
    MAX_LINE_BYTES, Sentence, field, parse_sentence_with_limit, push_heading, rewrite_fields_into,
};
use serde::{Deserialize, Serialize};

use crate::noise_injector::{NoiseInjector, position_line};
use crate::recorded_noise::EastNorth;

/// The position receiver's name when a path is given none: today's one receiver.
pub const DEFAULT_POSITION_SENSOR: &str = "gnss1";
/// The heading sensor's name when a path is given none: today's dual-antenna receiver.
pub const DEFAULT_HEADING_SENSOR: &str = "compass";
/// The wind sensor's name when a path is given none.
pub const DEFAULT_WIND_SENSOR: &str = "wind";

/// The kinds an entry's `kind` names, in the order errors list them.
pub const KINDS: [&str; 7] = [
    "drift", "freeze", "offset", "noise", "loss", "talker", "quality",
];

/// One `[[faults.sensor]]` entry as written (TOML, or a `--sensor-fault` flag): checked into a
/// [`SensorFault`] by [`SensorFaultEntry::check`], which names the entry in its errors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorFaultEntry {
    /// The sensor it strikes: `gnss1`, `compass`, `gnss2`, `gyro`, `wind`…
    pub sensor: String,
    /// `drift`, `freeze`, `offset`, `noise`, `loss`, `talker` or `quality`.
    pub kind: String,
    /// When it starts, s of the sentences' time from the path's first fix (as every fault's).
    pub at_s: f64,
    /// How long it lasts, s; absent: to the end of the run.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub for_s: Option<f64>,
    /// `drift` of a position receiver: m/s toward `direction_deg`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rate_mps: Option<f64>,
    /// `drift` of a heading sensor: degrees a second added to the true heading (clockwise
    /// positive, as NMEA's heading turns).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rate_dps: Option<f64>,
    /// `drift` or `offset` of a position receiver: toward where, degrees from east,
    /// counter-clockwise (in {I}, as `jump_direction_deg`); 0 when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub direction_deg: Option<f64>,
    /// `offset` of a position receiver: a jump of metres toward `direction_deg`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub offset_m: Option<f64>,
    /// `offset` of a heading sensor: degrees added to the true heading.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub offset_deg: Option<f64>,
    /// `noise`: the recorded noise's deviation multiplied by this (0 removes it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub factor: Option<f64>,
    /// `talker`: the two-character talker ID the sensor's sentences are sent with (`GN`,
    /// `HE`, or a wrong one).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub talker: Option<String>,
    /// `quality`: the fix quality stated, in GGA's numbers (0 no fix, 1 GPS, 2 DGPS, 4 RTK
    /// fixed, 5 float, 6 dead reckoning, …): GGA field 6 set to it, RMC's status V for 0 (else
    /// A) and its mode letter, THS's mode (0 V, 6 E, 7 M, 8 S, else A), an HDT's heading
    /// emptied for 0 (HDT has no flag), AVR's quality, MWV's status V for 0.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub quality: Option<u8>,
}

/// What a checked entry does to its sensor's sentences.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Effect {
    /// The position moves at this velocity from the fault's start, m/s east and north.
    PositionDrift(EastNorth),
    /// The heading turns at this rate from the fault's start, °/s (clockwise positive).
    HeadingDrift(f64),
    /// The position jumps by this much, m east and north.
    PositionOffset(EastNorth),
    /// The heading jumps by this much, degrees.
    HeadingOffset(f64),
    /// Every value held at the fault's start, the sentences' times advancing.
    Freeze,
    /// The recorded noise scaled by this factor.
    NoiseScale(f64),
    /// The sensor's sentences dropped.
    Loss,
    /// The talker ID replaced by this one.
    Talker([u8; 2]),
    /// The fix quality set to this one (GGA's numbers).
    Quality(u8),
}

impl Effect {
    /// Which kind of sensor the effect fits: None for any.
    fn needs(&self) -> Option<Role> {
        match self {
            Effect::PositionDrift(_) | Effect::PositionOffset(_) => Some(Role::Position),
            Effect::HeadingDrift(_) | Effect::HeadingOffset(_) => Some(Role::Heading),
            _ => None,
        }
    }
}

/// A checked entry: `effect` on `sensor`'s sentences dated within [`at_s`, `until_s`).
#[derive(Debug, Clone, PartialEq)]
pub struct SensorFault {
    /// The sensor's name.
    pub sensor: String,
    /// The entry's kind, as written (for logs and errors).
    pub kind: &'static str,
    /// Start, s of the path's sentence time.
    pub at_s: f64,
    /// End (exclusive), s; infinite without `for_s`.
    pub until_s: f64,
    /// What it does.
    pub effect: Effect,
}

/// An entry refused, named by its place in the list, its sensor and its kind.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("faults.sensor[{index}] ({sensor} {kind}): {problem}")]
pub struct SensorFaultError {
    /// Its index in the list (from 0; flags follow the file's or scenario's entries).
    pub index: usize,
    /// Its `sensor`.
    pub sensor: String,
    /// Its `kind`.
    pub kind: String,
    /// What is wrong.
    pub problem: String,
}

/// The three kinds of sensor a path carries, by the sentences each sends.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// A position receiver: GGA, RMC, GNS.
    Position,
    /// A heading sensor: HDT, THS, `$PTNL,AVR`.
    Heading,
    /// A wind sensor: MWV.
    Wind,
}

/// Which sensor on this path sends which sentences: the names its entries are matched by.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorNames {
    /// The position receiver (GGA, RMC, GNS).
    pub position: String,
    /// The heading sensor (HDT, THS, `$PTNL,AVR`).
    pub heading: String,
    /// The wind sensor (MWV).
    pub wind: String,
}

impl Default for SensorNames {
    fn default() -> Self {
        Self {
            position: DEFAULT_POSITION_SENSOR.into(),
            heading: DEFAULT_HEADING_SENSOR.into(),
            wind: DEFAULT_WIND_SENSOR.into(),
        }
    }
}

impl SensorNames {
    /// The role `name` has on this path, if it is one of its sensors.
    pub fn role_of(&self, name: &str) -> Option<Role> {
        if name == self.position {
            Some(Role::Position)
        } else if name == self.heading {
            Some(Role::Heading)
        } else if name == self.wind {
            Some(Role::Wind)
        } else {
            None
        }
    }

    /// Refuses a name that is not a sensor's name, or two roles under one name.
    pub fn validate(&self) -> Result<(), String> {
        for n in [&self.position, &self.heading, &self.wind] {
            check_name(n)?;
        }
        if self.position == self.heading || self.position == self.wind || self.heading == self.wind
        {
            return Err(format!(
                "the sensors' names must differ: position {}, heading {}, wind {}",
                self.position, self.heading, self.wind
            ));
        }
        Ok(())
    }
}

/// A sensor's name: 1–32 ASCII letters, digits, `-` or `_` (it goes in flags and file keys).
fn check_name(n: &str) -> Result<(), String> {
    if n.is_empty()
        || n.len() > 32
        || !n
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_')
    {
        return Err(format!(
            "{n:?} is not a sensor name (1–32 letters, digits, - or _)"
        ));
    }
    Ok(())
}

impl SensorFaultEntry {
    /// Parses a `--sensor-fault` flag: `SENSOR:KIND@AT[+FOR][,KEY=VALUE…]`, e.g.
    /// `gnss1:drift@300,rate=0.05,dir=0` or `compass:freeze@300+60`. The keys are the TOML
    /// entry's, with `rate` for `rate_mps`, `dps` for `rate_dps`, `dir` for `direction_deg`,
    /// `m` for `offset_m` and `deg` for `offset_deg`. Values are checked by [`Self::check`].
    pub fn from_flag(s: &str) -> Result<Self, String> {
        const FORM: &str = "expected SENSOR:KIND@AT[+FOR][,KEY=VALUE…]";
        let mut parts = s.split(',');
        let head = parts.next().unwrap_or_default();
        let (sensor, rest) = head.split_once(':').ok_or(FORM)?;
        let (kind, when) = rest.split_once('@').ok_or(FORM)?;
        let num = |what: &str, x: &str| {
            x.trim()
                .parse::<f64>()
                .map_err(|_| format!("{what} {x:?} is not a number"))
        };
        let (at_s, for_s) = match when.split_once('+') {
            Some((a, f)) => (num("AT", a)?, Some(num("FOR", f)?)),
            None => (num("AT", when)?, None),
        };
        let mut e = Self {
            sensor: sensor.trim().into(),
            kind: kind.trim().into(),
            at_s,
            for_s,
            rate_mps: None,
            rate_dps: None,
            direction_deg: None,
            offset_m: None,
            offset_deg: None,
            factor: None,
            talker: None,
            quality: None,
        };
        for kv in parts {
            let (k, v) = kv
                .split_once('=')
                .ok_or_else(|| format!("{kv:?}: expected KEY=VALUE"))?;
            let (k, v) = (k.trim(), v.trim());
            match k {
                "rate" | "rate_mps" => e.rate_mps = Some(num(k, v)?),
                "dps" | "rate_dps" => e.rate_dps = Some(num(k, v)?),
                "dir" | "direction_deg" => e.direction_deg = Some(num(k, v)?),
                "m" | "offset_m" => e.offset_m = Some(num(k, v)?),
                "deg" | "offset_deg" => e.offset_deg = Some(num(k, v)?),
                "factor" => e.factor = Some(num(k, v)?),
                "talker" => e.talker = Some(v.into()),
                "quality" => {
                    e.quality = Some(v.parse().map_err(|_| format!("quality {v:?} is not 0–9"))?)
                }
                _ => {
                    return Err(format!(
                        "unknown key {k:?}: rate (m/s), dps, dir, m, deg, factor, talker, quality"
                    ));
                }
            }
        }
        Ok(e)
    }

    /// Checks the entry (the `index`-th of its list) into what it does: a known kind with the
    /// keys it needs and no others, each finite and within its range.
    pub fn check(&self, index: usize) -> Result<SensorFault, SensorFaultError> {
        let err = |problem: String| SensorFaultError {
            index,
            sensor: self.sensor.clone(),
            kind: self.kind.clone(),
            problem,
        };
        check_name(&self.sensor).map_err(err)?;
        let Some(&kind) = KINDS.iter().find(|k| **k == self.kind) else {
            return Err(err(format!(
                "unknown kind {:?}: one of {}",
                self.kind,
                KINDS.join(", ")
            )));
        };
        // 10⁶ s is the longest run any command takes.
        if !(self.at_s.is_finite() && (0.0..=1e6).contains(&self.at_s)) {
            return Err(err(format!(
                "at_s must be within 0..=1e6, got {}",
                self.at_s
            )));
        }
        let until_s = match self.for_s {
            Some(f) if f.is_finite() && f > 0.0 && f <= 1e6 => self.at_s + f,
            Some(f) => return Err(err(format!("for_s must be within (0, 1e6], got {f}"))),
            None => f64::INFINITY,
        };
        let given: Vec<&str> = [
            ("rate_mps", self.rate_mps.is_some()),
            ("rate_dps", self.rate_dps.is_some()),
            ("direction_deg", self.direction_deg.is_some()),
            ("offset_m", self.offset_m.is_some()),
            ("offset_deg", self.offset_deg.is_some()),
            ("factor", self.factor.is_some()),
            ("talker", self.talker.is_some()),
            ("quality", self.quality.is_some()),
        ]
        .into_iter()
        .filter_map(|(k, g)| g.then_some(k))
        .collect();
        let allowed: &[&str] = match kind {
            "drift" => &["rate_mps", "rate_dps", "direction_deg"],
            "offset" => &["offset_m", "offset_deg", "direction_deg"],
            "noise" => &["factor"],
            "talker" => &["talker"],
            "quality" => &["quality"],
            _ => &[],
        };
        if let Some(k) = given.iter().find(|k| !allowed.contains(k)) {
            return Err(err(format!(
                "{k} is not a key of a {kind} (it takes {})",
                links::address::names_or_none(allowed.iter().copied())
            )));
        }
        let ranged = |name: &str, v: f64, max: f64| {
            if v.is_finite() && (-max..=max).contains(&v) {
                Ok(v)
            } else {
                Err(err(format!("{name} must be within ±{max}, got {v}")))
            }
        };
        let direction = ranged("direction_deg", self.direction_deg.unwrap_or(0.0), 360.0)?;
        let toward = |m: f64| {
            let (s, c) = direction.to_radians().sin_cos();
            EastNorth {
                east: m * c,
                north: m * s,
            }
        };
        let effect = match kind {
            "drift" => match (self.rate_mps, self.rate_dps) {
                // 100 m/s leaves a 10 km site in 100 s: past it, nothing is tested.
                (Some(r), None) if r.is_finite() && (0.0..=100.0).contains(&r) => {
                    Effect::PositionDrift(toward(r))
                }
                (Some(r), None) => {
                    return Err(err(format!(
                        "rate_mps must be within 0..=100 (the direction is direction_deg), got {r}"
                    )));
                }
                (None, Some(_)) if self.direction_deg.is_some() => {
                    return Err(err("direction_deg is for a position's drift".into()));
                }
                // A turn a second at most: 72 × the controller's 5 °/s yaw gate.
                (None, Some(r)) => Effect::HeadingDrift(ranged("rate_dps", r, 360.0)?),
                _ => {
                    return Err(err(
                        "takes one of rate_mps (a position), rate_dps (a heading)".into(),
                    ));
                }
            },
            "offset" => match (self.offset_m, self.offset_deg) {
                // 20 000 km is half the Earth round (as jump_m).
                (Some(m), None) if m.is_finite() && (0.0..=2e7).contains(&m) => {
                    Effect::PositionOffset(toward(m))
                }
                (Some(m), None) => {
                    return Err(err(format!(
                        "offset_m must be within 0..=2e7 (the direction is direction_deg), got {m}"
                    )));
                }
                (None, Some(_)) if self.direction_deg.is_some() => {
                    return Err(err("direction_deg is for a position's offset".into()));
                }
                (None, Some(d)) => Effect::HeadingOffset(ranged("offset_deg", d, 360.0)?),
                _ => {
                    return Err(err(
                        "takes one of offset_m (a position), offset_deg (a heading)".into(),
                    ));
                }
            },
            "noise" => match self.factor {
                // As --heading-noise-scale: 100 × a recording's noise is metres to tens of metres.
                Some(f) if f.is_finite() && (0.0..=100.0).contains(&f) => Effect::NoiseScale(f),
                Some(f) => return Err(err(format!("factor must be within 0..=100, got {f}"))),
                None => return Err(err("takes factor".into())),
            },
            "talker" => match self.talker.as_deref().map(str::as_bytes) {
                Some(&[a, b])
                    if [a, b]
                        .iter()
                        .all(|c| c.is_ascii_uppercase() || c.is_ascii_digit()) =>
                {
                    Effect::Talker([a, b])
                }
                Some(_) => {
                    return Err(err(format!(
                        "talker must be two capital letters or digits, got {:?}",
                        self.talker.as_deref().unwrap_or_default()
                    )));
                }
                None => return Err(err("takes talker".into())),
            },
            "quality" => match self.quality {
                Some(q) if q <= 9 => Effect::Quality(q),
                Some(q) => return Err(err(format!("quality must be 0–9 (GGA's), got {q}"))),
                None => return Err(err("takes quality".into())),
            },
            "freeze" => Effect::Freeze,
            _ => Effect::Loss,
        };
        Ok(SensorFault {
            sensor: self.sensor.clone(),
            kind,
            at_s: self.at_s,
            until_s,
            effect,
        })
    }
}

/// Checks every entry of a list, in order (the first refusal is returned).
pub fn check_all(entries: &[SensorFaultEntry]) -> Result<Vec<SensorFault>, SensorFaultError> {
    entries
        .iter()
        .enumerate()
        .map(|(i, e)| e.check(i))
        .collect()
}

/// What the sensor faults did to a path's lines; in the bridge's summary (`sensor_faults`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct SensorFaultCounters {
    /// Sentences dropped by a `loss`.
    pub lines_lost: u64,
    /// Sentences sent with the values held by a `freeze` (their times advanced).
    pub lines_frozen: u64,
    /// Sentences whose position or heading a `drift`, `offset` or `noise` moved.
    pub lines_shifted: u64,
    /// Sentences whose quality flags a `quality` set.
    pub lines_requalified: u64,
    /// Sentences sent with a `talker`'s ID.
    pub lines_retalked: u64,
}

/// The sentence types a path assigns to sensors.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Type {
    Gga,
    Rmc,
    Gns,
    Hdt,
    Ths,
    Avr,
    Mwv,
}

impl Type {
    const ALL: usize = 7;

    fn index(self) -> usize {
        self as usize
    }

    fn role(self) -> Role {
        match self {
            Type::Gga | Type::Rmc | Type::Gns => Role::Position,
            Type::Hdt | Type::Ths | Type::Avr => Role::Heading,
            Type::Mwv => Role::Wind,
        }
    }

    /// The fields that carry the sentence's time (and date), which a freeze lets advance.
    fn time_fields(self) -> &'static [usize] {
        match self {
            Type::Gga | Type::Gns => &[1],
            Type::Rmc => &[1, 9],
            Type::Avr => &[2],
            Type::Hdt | Type::Ths | Type::Mwv => &[],
        }
    }
}

/// A line parsed once: its type and what a shift moves.
struct Parsed {
    ty: Type,
    /// Latitude, longitude and the latitude's field (GGA 2, RMC 3), when present.
    position: Option<(f64, f64, usize)>,
    /// Heading and its field (HDT, THS 1; AVR 3), when present.
    heading: Option<(f64, usize)>,
}

fn parse(line: &[u8]) -> Option<Parsed> {
    let (ty, position, heading) = match parse_sentence_with_limit(line, MAX_LINE_BYTES).ok()? {
        Sentence::Gga { gga, .. } => (
            Type::Gga,
            gga.lat_deg.zip(gga.lon_deg).map(|(a, o)| (a, o, 2)),
            None,
        ),
        Sentence::Rmc { rmc, .. } => (
            Type::Rmc,
            rmc.lat_deg.zip(rmc.lon_deg).map(|(a, o)| (a, o, 3)),
            None,
        ),
        Sentence::Hdt { heading, .. } => (Type::Hdt, None, heading.heading_deg.map(|h| (h, 1))),
        Sentence::Ths { heading, .. } => (Type::Ths, None, heading.heading_deg.map(|h| (h, 1))),
        Sentence::Avr(avr) => (Type::Avr, None, avr.yaw_deg.map(|h| (h, 3))),
        // The anemometer's angle off the bow turns as a heading does (a vane mounted askew).
        Sentence::Mwv { mwv, .. } => (Type::Mwv, None, mwv.angle_deg.map(|a| (a, 1))),
        Sentence::Other { address } if address.len() == 5 && !address.starts_with('P') => {
            match &address[2..] {
                "GNS" => (Type::Gns, None, None),
                _ => return None,
            }
        }
        _ => return None,
    };
    Some(Parsed {
        ty,
        position,
        heading,
    })
}

/// GGA's fix quality as the mode letter of RMC, GNS and NMEA 2.3 (as `Rmc::quality` reads it
/// back); 9 (WAAS) is differential.
fn mode_letter(q: u8) -> u8 {
    match q {
        0 => b'N',
        2 | 9 => b'D',
        3 => b'P',
        4 => b'R',
        5 => b'F',
        6 => b'E',
        7 => b'M',
        8 => b'S',
        _ => b'A',
    }
}

/// Replaces fields `first..` of `cur` (no CR/LF) in place; false when it has too few.
fn rewrite(cur: &mut Vec<u8>, first: usize, new: &[&str]) -> bool {
    let mut next = Vec::with_capacity(cur.len() + 8);
    if rewrite_fields_into(cur, first, new, &mut next).is_none() {
        return false;
    }
    next.truncate(next.trim_ascii_end().len());
    *cur = next;
    true
}

/// Sets the quality flags of a `ty` line to GGA quality `q`; false when nothing could be set.
fn requalify(cur: &mut Vec<u8>, ty: Type, q: u8) -> bool {
    let valid = if q == 0 { "V" } else { "A" };
    let letter = (mode_letter(q) as char).to_string();
    match ty {
        Type::Gga => rewrite(cur, 6, &[&q.to_string()]),
        Type::Rmc => {
            let status = rewrite(cur, 2, &[valid]);
            // NMEA 2.3's mode (field 12), when the line has one.
            let mode =
                field(cur, 12).is_some_and(|m| !m.is_empty()) && rewrite(cur, 12, &[&letter]);
            status || mode
        }
        Type::Gns => {
            // One mode letter per constellation; each says the same.
            let n = field(cur, 6).map_or(0, <[u8]>::len).max(1);
            rewrite(cur, 6, &[&letter.repeat(n)])
        }
        Type::Ths => {
            let mode = match q {
                0 => "V",
                6 => "E",
                7 => "M",
                8 => "S",
                _ => "A",
            };
            rewrite(cur, 2, &[mode])
        }
        // HDT has no flag: a sensor with nothing to say sends its field empty.
        Type::Hdt => q == 0 && rewrite(cur, 1, &[""]),
        Type::Avr => {
            // AVR's own numbers: 0 none, 1 autonomous, 2 RTK float, 3 RTK fixed, 4 DGPS.
            let avr = match q {
                0 => 0,
                2 | 9 => 4,
                4 => 3,
                5 => 2,
                _ => 1,
            };
            rewrite(cur, 10, &[&avr.to_string()])
        }
        Type::Mwv => rewrite(cur, 5, &[valid]),
    }
}

/// One path's sensor faults: the entries for its own sensors, what each freeze holds, and
/// what they did.
#[derive(Debug, Clone, Default)]
pub struct SensorTimeline {
    faults: Vec<(Role, SensorFault)>,
    started: Vec<bool>,
    /// Per sentence type, the line (no CR/LF) a freeze holds.
    held: [Option<Vec<u8>>; Type::ALL],
    /// What the faults did so far.
    pub counters: SensorFaultCounters,
}

impl SensorTimeline {
    /// The faults among `entries` that strike this path's sensors (`names`); entries for other
    /// sensors are another path's and left out. Refuses an entry that is not valid, or whose
    /// effect does not fit its sensor (a heading's drift on the position receiver, a drift on
    /// the wind sensor).
    pub fn for_path(
        entries: &[SensorFaultEntry],
        names: &SensorNames,
    ) -> Result<Self, SensorFaultError> {
        names.validate().map_err(|problem| SensorFaultError {
            index: 0,
            sensor: names.position.clone(),
            kind: "names".into(),
            problem,
        })?;
        let mut faults = Vec::new();
        for (index, e) in entries.iter().enumerate() {
            let f = e.check(index)?;
            let Some(role) = names.role_of(&f.sensor) else {
                continue;
            };
            let needs = f.effect.needs();
            let misfit = match role {
                Role::Wind
                    if needs == Some(Role::Position)
                        || matches!(f.effect, Effect::NoiseScale(_)) =>
                {
                    Some(
                        "is this path's wind sensor: it takes freeze, loss, talker, quality, or \
                         a drift (rate_dps) or offset (offset_deg) of its angle",
                    )
                }
                Role::Position if needs == Some(Role::Heading) => Some(
                    "is this path's position receiver: its drift takes rate_mps, its offset offset_m",
                ),
                Role::Heading if needs == Some(Role::Position) => Some(
                    "is this path's heading sensor: its drift takes rate_dps, its offset offset_deg",
                ),
                _ => None,
            };
            if let Some(problem) = misfit {
                return Err(SensorFaultError {
                    index,
                    sensor: e.sensor.clone(),
                    kind: e.kind.clone(),
                    problem: problem.into(),
                });
            }
            faults.push((role, f));
        }
        Ok(Self {
            started: vec![false; faults.len()],
            faults,
            ..Default::default()
        })
    }

    /// True when no fault strikes this path (its lines then pass untouched, unparsed).
    pub fn is_empty(&self) -> bool {
        self.faults.is_empty()
    }

    /// Passes one CRLF-ended `line` (as the noise injector wrote it) dated `t` (s of the path's
    /// sentence time): appends what goes on to `out`, or nothing when a loss drops it. `noise`
    /// is the injector that wrote it, for the recorded noise a `noise` factor scales.
    pub fn apply(&mut self, line: &[u8], t: f64, noise: &NoiseInjector, out: &mut Vec<u8>) {
        let body = line.trim_ascii_end();
        let Some(p) = parse(body) else {
            out.extend_from_slice(line);
            return;
        };
        let role = p.ty.role();
        let active = |f: &(Role, SensorFault)| f.0 == role && t >= f.1.at_s && t < f.1.until_s;
        let mut any = false;
        for (i, f) in self.faults.iter().enumerate() {
            if active(f) {
                any = true;
                if !self.started[i] {
                    self.started[i] = true;
                    tracing::info!(
                        sensor = f.1.sensor,
                        kind = f.1.kind,
                        "sensor fault from t = {t:.1} s"
                    );
                }
            }
        }
        let slot = p.ty.index();
        if !any {
            self.held[slot] = None;
            out.extend_from_slice(line);
            return;
        }
        let effects = || self.faults.iter().filter(|f| active(f)).map(|f| f.1.effect);
        if effects().any(|e| e == Effect::Loss) {
            self.counters.lines_lost += 1;
            return;
        }
        let freeze = effects().any(|e| e == Effect::Freeze);
        if freeze && let Some(held) = &self.held[slot] {
            let mut cur = held.clone();
            for &i in p.ty.time_fields() {
                if let Some(now) = field(body, i).and_then(|f| std::str::from_utf8(f).ok()) {
                    rewrite(&mut cur, i, &[now]);
                }
            }
            self.counters.lines_frozen += 1;
            out.extend_from_slice(&cur);
            out.extend_from_slice(b"\r\n");
            return;
        }
        let (mut shift, mut turn, mut factor) = (EastNorth::default(), 0.0, 1.0);
        let (mut quality, mut talker) = (None, None);
        for f in self.faults.iter().filter(|f| active(f)) {
            let since = t - f.1.at_s;
            match f.1.effect {
                Effect::PositionDrift(v) => {
                    shift = shift
                        + EastNorth {
                            east: v.east * since,
                            north: v.north * since,
                        }
                }
                Effect::PositionOffset(o) => shift = shift + o,
                Effect::HeadingDrift(r) => turn += r * since,
                Effect::HeadingOffset(d) => turn += d,
                Effect::NoiseScale(k) => factor *= k,
                Effect::Quality(q) => quality = Some(q),
                Effect::Talker(id) => talker = Some(id),
                Effect::Freeze | Effect::Loss => {}
            }
        }
        let mut cur = body.to_vec();
        if let Some((lat, lon, lat_field)) = p.position {
            let n = noise.position_noise(t);
            let moved = shift
                + EastNorth {
                    east: (factor - 1.0) * n.east,
                    north: (factor - 1.0) * n.north,
                };
            if moved != EastNorth::default() {
                let mut next = Vec::with_capacity(cur.len() + 8);
                if position_line(&cur, lat, lon, lat_field, moved, None, &mut next).is_some() {
                    next.truncate(next.trim_ascii_end().len());
                    cur = next;
                    self.counters.lines_shifted += 1;
                }
            }
        }
        if let Some((heading, at)) = p.heading {
            // The injector dates a heading by the latest position's time, as it added its noise.
            let d = turn + (factor - 1.0) * noise.heading_offset(noise.now_s());
            if d != 0.0 {
                let mut text = String::with_capacity(8);
                push_heading(&mut text, heading + d);
                if rewrite(&mut cur, at, &[&text]) {
                    self.counters.lines_shifted += 1;
                }
            }
        }
        if let Some(q) = quality
            && requalify(&mut cur, p.ty, q)
        {
            self.counters.lines_requalified += 1;
        }
        if let Some(id) = talker
            && p.ty != Type::Avr
            && let Some(address) = field(&cur, 0).map(<[u8]>::to_vec)
            && address.len() == 5
        {
            let mut a = address;
            a[..2].copy_from_slice(&id);
            if let Ok(a) = std::str::from_utf8(&a)
                && rewrite(&mut cur, 0, &[a])
            {
                self.counters.lines_retalked += 1;
            }
        }
        self.held[slot] = freeze.then(|| cur.clone());
        out.extend_from_slice(&cur);
        out.extend_from_slice(b"\r\n");
    }
}
