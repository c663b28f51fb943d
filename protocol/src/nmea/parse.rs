//! Sentence parsing: checksum and length first, then the fields of GGA, RMC, HDT, THS and
//! Trimble's `$PTNL,AVR`; HDG and HDM are recognised as magnetic, so a caller can say why it
//! refuses them.
//!
//! ```text
//! $--GGA,hhmmss.ss,llll.ll,a,yyyyy.yy,a,q,nn,h.h,a.a,M,g.g,M,age,stn*hh
//! $--RMC,hhmmss.ss,A,llll.ll,a,yyyyy.yy,a,sog,cog,ddmmyy,mv,e[,mode[,nav]]*hh
//! $--HDT,h.h,T*hh
//! $--THS,h.h,m*hh          (m: A autonomous, E estimated, M manual, S simulator, V invalid)
//! $PTNL,AVR,hhmmss.ss,yaw,Yaw,tilt,Tilt,roll,Roll,range,q,pdop,nn*hh
//!                          (q: 0 none, 1 autonomous, 2 RTK float, 3 RTK fixed, 4 DGPS)
//! $--HDG,h.h,dev,E/W,var,E/W*hh   (magnetic: deviation and variation, either may be empty)
//! $--HDM,h.h,M*hh          (magnetic)
//! ```

use thiserror::Error;

use super::{MAX_SENTENCE_CHARS, checksum};

/// Why a line is not a sentence the rig takes. Normal traffic on a real line: the caller
/// counts it by kind and logs it at debug, and a bad checksum is never accepted.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum NmeaError {
    /// The line is longer than the limit in force ([`super::MAX_SENTENCE_CHARS`] unless the
    /// caller gives another).
    #[error("sentence of {len} characters (with CRLF) exceeds the limit")]
    TooLong {
        /// The line's length counted as the standard does, from `$` through CRLF, characters.
        len: usize,
    },
    /// The first byte is neither `$` (a sentence) nor `!` (encapsulated data), or the line is
    /// empty.
    #[error("not a sentence: it does not start with '$' or '!'")]
    NoStart,
    /// A byte after the start is outside printable ASCII (0x20–0x7E): binary noise, or a line
    /// of another protocol.
    #[error("non-ASCII or control byte in sentence")]
    NotAscii,
    /// No `*hh` checksum field: the rig takes no sentence unchecked.
    #[error("no checksum")]
    MissingChecksum,
    /// The XOR checksum of the bytes between the start and `*` is not the `*hh` given.
    #[error("checksum mismatch: computed {computed:02X}, found {found}")]
    ChecksumMismatch {
        /// XOR of the bytes between `$` (or `!`) and `*`.
        computed: u8,
        /// The text after `*` as received (not necessarily two hex digits).
        found: String,
    },
    /// The address field (given) is not three or more letters and digits, e.g. `GPGGA`,
    /// `PTNL`.
    #[error("address field {0:?} is not a talker and sentence type")]
    BadAddress(String),
    /// A field has a value its sentence does not allow (an unparsable number, minutes ≥ 60, a
    /// hemisphere other than N/S or E/W, an unknown status or mode letter…).
    #[error("{sentence}: field {field} ({name}) = {value:?} is malformed")]
    BadField {
        /// Sentence type, e.g. `"GGA"`.
        sentence: &'static str,
        /// Index of the field after the address, counted from 0: one less than the
        /// standard's field number (GGA field 6, the fix quality, is 5 here).
        field: usize,
        /// What the field is, e.g. `"quality"`, `"latitude"`, `"hemisphere"`.
        name: &'static str,
        /// The field's text as received.
        value: String,
    },
    /// The sentence has fewer fields than its type needs (a truncated line whose checksum
    /// still matched, or another talker's shorter layout).
    #[error("{sentence}: {found} fields, at least {needed} needed")]
    TooFewFields {
        /// Sentence type, e.g. `"RMC"`.
        sentence: &'static str,
        /// Fields after the address in the line (at most 24 are looked at).
        found: usize,
        /// Fields its type needs: GGA 9 (through the altitude), RMC 9 (through the date),
        /// HDT 1, THS 2, `PTNL,AVR` 10 (through the quality), HDG and HDM 1.
        needed: usize,
    },
}

/// UTC time of day, seconds since midnight (hhmmss.ss with its decimals).
#[derive(Debug, Clone, Copy, PartialEq, PartialOrd)]
pub struct TimeOfDay(pub f64);

impl TimeOfDay {
    /// Milliseconds since midnight, rounded (NMEA gives at most millisecond decimals).
    pub fn millis(&self) -> u32 {
        (self.0 * 1000.0).round() as u32
    }
}

/// A UTC calendar date: RMC field 9 (ddmmyy), its two-digit year read as 1980–2079.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Date {
    /// Four-digit year: 80–99 are 1980–1999 (GPS began in 1980), 00–79 are 2000–2079.
    pub year: u16,
    /// Month, 1–12.
    pub month: u8,
    /// Day of the month, 1–31 (not checked against the month's length).
    pub day: u8,
}

impl Date {
    /// Nanoseconds since 1970-01-01 UTC of `seconds` after this day's midnight (proleptic
    /// Gregorian, no leap seconds, as GPS receivers' UTC fields have it); 0 before 1970.
    pub fn unix_ns(&self, seconds: f64) -> u64 {
        let s = self.unix_days() as f64 * 86_400.0 + seconds;
        if s.is_finite() && s > 0.0 {
            (s * 1e9).round() as u64
        } else {
            0
        }
    }

    /// Days since 1970-01-01 (negative before): H. Hinnant's `days_from_civil`.
    pub fn unix_days(&self) -> i64 {
        let (month, day) = (i64::from(self.month), i64::from(self.day));
        let y = i64::from(self.year) - i64::from(month <= 2);
        let era = y.div_euclid(400);
        let yoe = y - era * 400;
        let doy = (153 * (month + if month > 2 { -3 } else { 9 }) + 2) / 5 + day - 1;
        let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
        era * 146_097 + doe - 719_468
    }

    /// The date `days` after 1970-01-01 (Hinnant's `civil_from_days`); years past what a
    /// `u16` holds are clamped to its range.
    pub fn from_unix_days(days: i64) -> Self {
        let z = days + 719_468;
        let era = z.div_euclid(146_097);
        let doe = z - era * 146_097;
        let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
        let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
        let mp = (5 * doy + 2) / 153;
        let day = doy - (153 * mp + 2) / 5 + 1;
        let month = if mp < 10 { mp + 3 } else { mp - 9 };
        let year = yoe + era * 400 + i64::from(month <= 2);
        Self {
            year: year.clamp(0, i64::from(u16::MAX)) as u16,
            // Both within range by construction: 1–12 and 1–31.
            month: month as u8,
            day: day as u8,
        }
    }

    /// The date `n` days after this one (before it, for negative `n`).
    pub fn plus_days(&self, n: i64) -> Self {
        Self::from_unix_days(self.unix_days() + n)
    }

    /// Unix nanoseconds of a receiver's time of day `time_of_day_s`, given an RMC that said
    /// this date at `date_time_s` of its day: the day within 12 h of that RMC (so a time just
    /// past midnight after an RMC just before it is the next day); 1970-01-01 without one.
    pub fn unix_ns_near(rmc: Option<(Date, f64)>, time_of_day_s: f64) -> u64 {
        match rmc {
            Some((d, rmc_s)) => {
                let dt = (time_of_day_s - rmc_s + 43_200.0).rem_euclid(86_400.0) - 43_200.0;
                d.unix_ns(rmc_s + dt)
            }
            None => Date {
                year: 1970,
                month: 1,
                day: 1,
            }
            .unix_ns(time_of_day_s),
        }
    }
}

/// GGA, the position fix: time, position, fix quality and accuracy, fields 1–9 (the
/// geoid separation, DGPS age and station, fields 11–14, are not read).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gga {
    /// UTC time of the fix (GGA field 1, hhmmss.ss); `None` when the field is empty.
    pub time: Option<TimeOfDay>,
    /// Latitude, degrees, negative south (GGA fields 2–3, ddmm.mmmm and N/S); `None` when
    /// empty.
    pub lat_deg: Option<f64>,
    /// Longitude, degrees, negative west (GGA fields 4–5, dddmm.mmmm and E/W); `None` when
    /// empty.
    pub lon_deg: Option<f64>,
    /// Fix quality (GGA field 6): 0 = no fix; 1 GPS, 2 DGPS, 3 PPS, 4 RTK fixed, 5 RTK float,
    /// 6 dead reckoning, 7 manual input, 8 simulator (6–8 are no fix to steer by). An empty
    /// field reads as 0.
    pub quality: u8,
    /// Satellites in use (GGA field 7).
    pub satellites: Option<u8>,
    /// Horizontal dilution of precision (GGA field 8), dimensionless.
    pub hdop: Option<f64>,
    /// Antenna altitude above mean sea level (GGA field 9), m; the unit field 10 is not checked.
    pub altitude_m: Option<f64>,
}

impl Gga {
    /// A usable position: a fix quality other than 0 and both coordinates.
    pub fn has_fix(&self) -> bool {
        self.quality != 0 && self.lat_deg.is_some() && self.lon_deg.is_some() && self.time.is_some()
    }
}

/// RMC, the recommended minimum: time, status, position, speed and course over ground, date
/// and (from NMEA 2.3) the mode (fields 1–9 and 12; the magnetic variation is not read).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rmc {
    /// UTC time of the fix (RMC field 1, hhmmss.ss); `None` when the field is empty.
    pub time: Option<TimeOfDay>,
    /// Status A (valid); V is a warning (no fix). RMC field 2; an empty field reads as V.
    pub valid: bool,
    /// Latitude, degrees, negative south (RMC fields 3–4); `None` when empty.
    pub lat_deg: Option<f64>,
    /// Longitude, degrees, negative west (RMC fields 5–6); `None` when empty.
    pub lon_deg: Option<f64>,
    /// Speed over ground (RMC field 7), knots as on the wire.
    pub sog_kn: Option<f64>,
    /// Course over ground (RMC field 8), degrees clockwise from true north, as on the wire.
    pub cog_deg: Option<f64>,
    /// UTC date (RMC field 9); `None` when the field is empty.
    pub date: Option<Date>,
    /// NMEA 2.3's mode indicator (field 12), when present: A autonomous, D differential,
    /// R RTK fixed, F RTK float, P precise; E estimated (dead reckoning), M manual, S simulator,
    /// N not valid.
    pub mode: Option<u8>,
}

impl Rmc {
    /// The GGA fix quality that the RMC's mode corresponds to (A → 1, D → 2, P → 3, R → 4,
    /// F → 5, E → 6, M → 7, S → 8, N → 0), so one list of accepted qualities judges both.
    /// Without a mode (NMEA before 2.3) a valid RMC counts as quality 1.
    pub fn quality(&self) -> u8 {
        if !self.valid {
            return 0;
        }
        match self.mode {
            None | Some(b'A') => 1,
            Some(b'D') => 2,
            Some(b'P') => 3,
            Some(b'R') => 4,
            Some(b'F') => 5,
            Some(b'E') => 6,
            Some(b'M') => 7,
            Some(b'S') => 8,
            Some(_) => 0,
        }
    }
}

/// MWV wind speed and angle: `$--MWV,a.a,R,s.s,M,A` (angle the wind comes from, degrees
/// clockwise from the bow for `R`elative, from north for `T`rue; speed; its unit `K` km/h,
/// `M` m/s, `N` knots; status `A` valid, `V` invalid).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mwv {
    /// The angle the wind comes from, degrees, 0 ≤ a ≤ 360 (field 1); `None` when empty.
    pub angle_deg: Option<f64>,
    /// Field 2 is `R` (relative to the bow, what an anemometer on the platform measures);
    /// false for `T` (true, a computed wind).
    pub relative: bool,
    /// The speed in m/s whatever unit field 4 gave it in (0 or more); `None` when empty.
    pub speed_mps: Option<f64>,
    /// Status `A` (field 5); false for `V` or an empty status.
    pub valid: bool,
}

/// True heading from HDT, or THS with its mode indicator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Heading {
    /// True heading, degrees clockwise from north, 0–360 (HDT or THS field 1); `None` when the
    /// field is empty.
    pub heading_deg: Option<f64>,
    /// THS's mode (field 2: A, E, M, S or V; an empty field reads as V); HDT has none ('A' is
    /// assumed).
    pub mode: u8,
}

impl Heading {
    /// A value is present and the mode is A (autonomous), E (estimated), M (manual) or S
    /// (simulator): anything but V (invalid). Whether E, M or S is steered by is the reader's
    /// to judge ([`Self::quality`]: the controller refuses them as GGA's 6, 7 and 8 by default).
    pub fn is_valid(&self) -> bool {
        self.heading_deg.is_some() && matches!(self.mode, b'A' | b'E' | b'M' | b'S')
    }

    /// The GGA fix quality the mode corresponds to, as [`Rmc::quality`] maps RMC's: A → 1,
    /// E (estimated, a gyro running on without its reference) → 6, M (manual) → 7,
    /// S (simulator) → 8, V → 0; so one list of accepted qualities judges positions and
    /// headings alike. HDT, which has no mode, is 1.
    pub fn quality(&self) -> u8 {
        match self.mode {
            b'A' => 1,
            b'E' => 6,
            b'M' => 7,
            b'S' => 8,
            _ => 0,
        }
    }
}

/// Trimble's `$PTNL,AVR`: the attitude of a moving baseline between two antennas, of which
/// the yaw is the true heading of the baseline (antenna 1 to antenna 2), degrees clockwise
/// from north.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Avr {
    /// UTC time of the attitude (field 1, hhmmss.ss); `None` when empty.
    pub time: Option<TimeOfDay>,
    /// Yaw, degrees true, clockwise from north (field 2), brought into 0–360 (Trimble writes
    /// a sign, and may write −180–180); `None` when empty.
    pub yaw_deg: Option<f64>,
    /// Tilt of the baseline, degrees (field 4); `None` when empty.
    pub tilt_deg: Option<f64>,
    /// Length of the baseline, m (field 8); `None` when empty.
    pub range_m: Option<f64>,
    /// GPS quality (field 9): 0 no fix, 1 autonomous, 2 RTK float, 3 RTK fixed, 4 DGPS. An
    /// empty field reads as 0.
    pub quality: u8,
}

impl Avr {
    /// The quality of a carrier-phase fixed (RTK fixed) baseline: the only one whose yaw a
    /// sub-metre baseline gives to a fraction of a degree (float or code solutions err by
    /// centimetres to metres along it, tens of degrees of yaw).
    pub const RTK_FIXED: u8 = 3;
}

/// One checked sentence, borrowing from the line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Sentence<'a> {
    /// A GGA position fix.
    Gga {
        /// Two-character talker ID (`GP`, `GN`, `GL`…): any talker is taken.
        talker: &'a str,
        /// What it says: time, position, fix quality, HDOP, altitude.
        gga: Gga,
    },
    /// An RMC recommended minimum (position, speed, course, date).
    Rmc {
        /// Two-character talker ID (`GP`, `GN`…).
        talker: &'a str,
        /// What it says: time, status, position, speed and course, date, mode.
        rmc: Rmc,
    },
    /// An HDT true heading (a gyro's `HE`, or a two-antenna receiver's); it has no mode, so
    /// its `heading.mode` is A.
    Hdt {
        /// Two-character talker ID (`HE` gyro, `GP`/`GN` receiver…).
        talker: &'a str,
        /// The heading, mode A.
        heading: Heading,
    },
    /// A THS true heading with its mode indicator (field 2).
    Ths {
        /// Two-character talker ID.
        talker: &'a str,
        /// The heading and THS field 2's mode.
        heading: Heading,
    },
    /// Trimble's `$PTNL,AVR` moving-baseline attitude, its yaw a true heading.
    Avr(Avr),
    /// A magnetic heading (HDG or HDM): a compass's, before deviation and variation.
    Magnetic {
        /// Two-character talker ID (`HC` magnetic compass…).
        talker: &'a str,
        /// `"HDG"` or `"HDM"`.
        kind: &'static str,
        /// The magnetic heading, degrees (field 1); `None` when empty.
        heading_deg: Option<f64>,
    },
    /// A TRC thruster demand (IEC 61162-1; see [`super::thruster`]).
    Trc {
        /// Two-character talker ID (a DP system's, e.g. `DP`).
        talker: &'a str,
        /// The demand.
        trc: super::thruster::Trc,
    },
    /// A TRD thruster response (IEC 61162-1; see [`super::thruster`]).
    Trd {
        /// Two-character talker ID.
        talker: &'a str,
        /// What the thruster achieved.
        trd: super::thruster::Trd,
    },
    /// An ALR alarm state (IEC 61162-1; see [`super::alert`]).
    Alr {
        /// Two-character talker ID (the alarm source's, e.g. `DP`).
        talker: &'a str,
        /// The alarm's state.
        alr: super::alert::Alr<'a>,
    },
    /// An MWV wind speed and angle (a wind sensor's, talker `WI`).
    Mwv {
        /// Two-character talker ID.
        talker: &'a str,
        /// What it says.
        mwv: Mwv,
    },
    /// A well-formed sentence of another type (or proprietary), passed over.
    Other {
        /// The address field as received, e.g. `GPGSV` or `PTNL`.
        address: &'a str,
    },
}

/// Checks and parses one line (without CR/LF), refusing lines over the standard's 82
/// characters.
pub fn parse_sentence(line: &[u8]) -> Result<Sentence<'_>, NmeaError> {
    parse_sentence_with_limit(line, MAX_SENTENCE_CHARS)
}

/// As [`parse_sentence`] with another length limit (characters including CRLF). Real
/// high-precision receivers exceed 82: the Septentrio and u-blox F9P recordings in
/// `fixtures/gps-noise` write 86–94 character GGAs. The controller's limit is configurable
/// for them; the recording reader takes up to [`super::MAX_LINE_BYTES`].
pub fn parse_sentence_with_limit(line: &[u8], max_chars: usize) -> Result<Sentence<'_>, NmeaError> {
    if line.len() + 2 > max_chars {
        return Err(NmeaError::TooLong {
            len: line.len() + 2,
        });
    }
    let (&start, rest) = line.split_first().ok_or(NmeaError::NoStart)?;
    if start != b'$' && start != b'!' {
        return Err(NmeaError::NoStart);
    }
    if rest.iter().any(|&b| !(0x20..0x7f).contains(&b)) {
        return Err(NmeaError::NotAscii);
    }
    // ASCII checked above, so this cannot fail; map it anyway rather than unwrap.
    let text = std::str::from_utf8(rest).map_err(|_| NmeaError::NotAscii)?;
    let star = text.rfind('*').ok_or(NmeaError::MissingChecksum)?;
    let (body, found) = (&text[..star], &text[star + 1..]);
    let computed = checksum(body.as_bytes());
    match u8::from_str_radix(found, 16) {
        Ok(v) if found.len() == 2 && v == computed => {}
        _ => {
            return Err(NmeaError::ChecksumMismatch {
                computed,
                found: found.to_string(),
            });
        }
    }
    let mut fields = body.split(',');
    let address = fields.next().unwrap_or_default();
    if address.len() < 3 || !address.bytes().all(|b| b.is_ascii_alphanumeric()) {
        return Err(NmeaError::BadAddress(address.to_string()));
    }
    if address == "PTNL" {
        let f: Fields = Fields::collect(fields);
        return if f.get(0) == "AVR" {
            Ok(Sentence::Avr(parse_avr(&f)?))
        } else {
            Ok(Sentence::Other { address })
        };
    }
    if address.starts_with('P') || address.len() != 5 {
        return Ok(Sentence::Other { address });
    }
    let (talker, kind) = address.split_at(2);
    let f: Fields = Fields::collect(fields);
    match kind {
        "GGA" => Ok(Sentence::Gga {
            talker,
            gga: parse_gga(&f)?,
        }),
        "RMC" => Ok(Sentence::Rmc {
            talker,
            rmc: parse_rmc(&f)?,
        }),
        "HDT" => Ok(Sentence::Hdt {
            talker,
            heading: parse_hdt(&f)?,
        }),
        "THS" => Ok(Sentence::Ths {
            talker,
            heading: parse_ths(&f)?,
        }),
        "TRC" => Ok(Sentence::Trc {
            talker,
            trc: super::thruster::parse_trc(&f)?,
        }),
        "ALR" => Ok(Sentence::Alr {
            talker,
            alr: super::alert::parse_alr(&f)?,
        }),
        "TRD" => Ok(Sentence::Trd {
            talker,
            trd: super::thruster::parse_trd(&f)?,
        }),
        "MWV" => Ok(Sentence::Mwv {
            talker,
            mwv: parse_mwv(&f)?,
        }),
        "HDG" | "HDM" => {
            let kind = if kind == "HDG" { "HDG" } else { "HDM" };
            f.need(kind, 1)?;
            Ok(Sentence::Magnetic {
                talker,
                kind,
                heading_deg: heading_value(kind, &f)?,
            })
        }
        _ => Ok(Sentence::Other { address }),
    }
}

/// Up to 24 fields, borrowed; no allocation.
pub(super) struct Fields<'a> {
    items: [&'a str; 24],
    len: usize,
}

impl<'a> Fields<'a> {
    fn collect(it: impl Iterator<Item = &'a str>) -> Self {
        let mut f = Fields {
            items: [""; 24],
            len: 0,
        };
        for s in it.take(24) {
            f.items[f.len] = s;
            f.len += 1;
        }
        f
    }
    pub(super) fn get(&self, i: usize) -> &'a str {
        if i < self.len { self.items[i] } else { "" }
    }
    pub(super) fn need(&self, sentence: &'static str, needed: usize) -> Result<(), NmeaError> {
        if self.len < needed {
            Err(NmeaError::TooFewFields {
                sentence,
                found: self.len,
                needed,
            })
        } else {
            Ok(())
        }
    }
}

pub(super) fn bad(
    sentence: &'static str,
    field: usize,
    name: &'static str,
    value: &str,
) -> NmeaError {
    NmeaError::BadField {
        sentence,
        field,
        name,
        value: value.to_string(),
    }
}

pub(super) fn opt_f64(
    s: &'static str,
    f: &Fields,
    i: usize,
    name: &'static str,
) -> Result<Option<f64>, NmeaError> {
    let v = f.get(i);
    if v.is_empty() {
        return Ok(None);
    }
    match v.parse::<f64>() {
        Ok(x) if x.is_finite() => Ok(Some(x)),
        _ => Err(bad(s, i, name, v)),
    }
}

fn digits(v: &str, range: std::ops::Range<usize>) -> Option<u32> {
    let d = v.get(range)?;
    if d.bytes().all(|b| b.is_ascii_digit()) {
        d.parse().ok()
    } else {
        None
    }
}

pub(super) fn time_of_day(
    s: &'static str,
    f: &Fields,
    i: usize,
) -> Result<Option<TimeOfDay>, NmeaError> {
    let v = f.get(i);
    if v.is_empty() {
        return Ok(None);
    }
    let err = || bad(s, i, "time", v);
    let (hh, mm) = (
        digits(v, 0..2).ok_or_else(err)?,
        digits(v, 2..4).ok_or_else(err)?,
    );
    let secs: f64 = v
        .get(4..)
        .filter(|r| !r.is_empty() && !r.starts_with(['+', '-']))
        .ok_or_else(err)?
        .parse()
        .map_err(|_| err())?;
    // hhmmss[.s…]: two digits of seconds, always ("12345" is not 12:34:05).
    let two_digit_seconds = digits(v, 4..6).is_some();
    if hh > 23
        || mm > 59
        || !two_digit_seconds
        || !(0.0..61.0).contains(&secs)
        || v.as_bytes().get(6).is_some_and(|&b| b != b'.')
    {
        return Err(err());
    }
    Ok(Some(TimeOfDay(f64::from(hh * 3600 + mm * 60) + secs)))
}

/// ddmm.mmmm (lat, `deg_digits` = 2) or dddmm.mmmm (lon, 3) with its hemisphere.
fn coordinate(
    s: &'static str,
    f: &Fields,
    i: usize,
    deg_digits: usize,
    name: &'static str,
) -> Result<Option<f64>, NmeaError> {
    let (v, h) = (f.get(i), f.get(i + 1));
    if v.is_empty() && h.is_empty() {
        return Ok(None);
    }
    let err = || bad(s, i, name, v);
    let deg = digits(v, 0..deg_digits).ok_or_else(err)?;
    let min_text = v
        .get(deg_digits..)
        .filter(|m| m.len() >= 2 && m.as_bytes()[0].is_ascii_digit())
        .ok_or_else(err)?;
    let minutes: f64 = min_text.parse().map_err(|_| err())?;
    if !(0.0..60.0).contains(&minutes) {
        return Err(err());
    }
    let value = f64::from(deg) + minutes / 60.0;
    let (limit, pos, neg) = if deg_digits == 2 {
        (90.0, "N", "S")
    } else {
        (180.0, "E", "W")
    };
    if value > limit {
        return Err(err());
    }
    match h {
        _ if h == pos => Ok(Some(value)),
        _ if h == neg => Ok(Some(-value)),
        _ => Err(bad(s, i + 1, "hemisphere", h)),
    }
}

fn parse_gga(f: &Fields) -> Result<Gga, NmeaError> {
    const S: &str = "GGA";
    f.need(S, 9)?;
    let q = f.get(5);
    let quality = if q.is_empty() {
        0
    } else {
        q.parse::<u8>().map_err(|_| bad(S, 5, "quality", q))?
    };
    let sats = f.get(6);
    let satellites = if sats.is_empty() {
        None
    } else {
        Some(
            sats.parse::<u8>()
                .map_err(|_| bad(S, 6, "satellites", sats))?,
        )
    };
    Ok(Gga {
        time: time_of_day(S, f, 0)?,
        lat_deg: coordinate(S, f, 1, 2, "latitude")?,
        lon_deg: coordinate(S, f, 3, 3, "longitude")?,
        quality,
        satellites,
        hdop: opt_f64(S, f, 7, "hdop")?,
        altitude_m: opt_f64(S, f, 8, "altitude")?,
    })
}

fn parse_rmc(f: &Fields) -> Result<Rmc, NmeaError> {
    const S: &str = "RMC";
    f.need(S, 9)?;
    let status = f.get(1);
    let valid = match status {
        "A" => true,
        "V" | "" => false,
        _ => return Err(bad(S, 1, "status", status)),
    };
    let d = f.get(8);
    let date = if d.is_empty() {
        None
    } else {
        let err = || bad(S, 8, "date", d);
        if d.len() != 6 {
            return Err(err());
        }
        let (dd, mm, yy) = (
            digits(d, 0..2).ok_or_else(err)?,
            digits(d, 2..4).ok_or_else(err)?,
            digits(d, 4..6).ok_or_else(err)?,
        );
        if !(1..=31).contains(&dd) || !(1..=12).contains(&mm) {
            return Err(err());
        }
        // Two-digit years: 80–99 are 1980–1999 (GPS began in 1980), the rest 2000–2079.
        let year = if yy >= 80 { 1900 + yy } else { 2000 + yy };
        Some(Date {
            year: year as u16,
            month: mm as u8,
            day: dd as u8,
        })
    };
    Ok(Rmc {
        time: time_of_day(S, f, 0)?,
        valid,
        lat_deg: coordinate(S, f, 2, 2, "latitude")?,
        lon_deg: coordinate(S, f, 4, 3, "longitude")?,
        sog_kn: opt_f64(S, f, 6, "speed over ground")?,
        cog_deg: opt_f64(S, f, 7, "course over ground")?,
        date,
        mode: match f.get(11).as_bytes() {
            [] => None,
            [m @ (b'A' | b'D' | b'P' | b'R' | b'F' | b'E' | b'M' | b'S' | b'N')] => Some(*m),
            _ => return Err(bad(S, 11, "mode", f.get(11))),
        },
    })
}

fn heading_value(s: &'static str, f: &Fields) -> Result<Option<f64>, NmeaError> {
    let h = opt_f64(s, f, 0, "heading")?;
    match h {
        Some(v) if !(0.0..=360.0).contains(&v) => Err(bad(s, 0, "heading", f.get(0))),
        other => Ok(other),
    }
}

fn parse_hdt(f: &Fields) -> Result<Heading, NmeaError> {
    f.need("HDT", 1)?;
    let t = f.get(1);
    if !(t.is_empty() || t == "T") {
        return Err(bad("HDT", 1, "true indicator", t));
    }
    Ok(Heading {
        heading_deg: heading_value("HDT", f)?,
        mode: b'A',
    })
}

fn parse_ths(f: &Fields) -> Result<Heading, NmeaError> {
    f.need("THS", 2)?;
    let m = f.get(1);
    let mode = match m.as_bytes() {
        [c @ (b'A' | b'E' | b'M' | b'S' | b'V')] => *c,
        [] => b'V',
        _ => return Err(bad("THS", 1, "mode", m)),
    };
    Ok(Heading {
        heading_deg: heading_value("THS", f)?,
        mode,
    })
}

/// MWV's five fields: angle, reference, speed, unit, status.
fn parse_mwv(f: &Fields) -> Result<Mwv, NmeaError> {
    const S: &str = "MWV";
    f.need(S, 5)?;
    let angle_deg = opt_f64(S, f, 0, "wind angle")?;
    if angle_deg.is_some_and(|a| !(0.0..=360.0).contains(&a)) {
        return Err(bad(S, 0, "wind angle", f.get(0)));
    }
    let relative = match f.get(1) {
        "R" => true,
        "T" => false,
        r => return Err(bad(S, 1, "reference", r)),
    };
    let per_unit = match f.get(3) {
        "M" => 1.0,
        "N" => 1852.0 / 3600.0,
        "K" => 1000.0 / 3600.0,
        u => return Err(bad(S, 3, "speed unit", u)),
    };
    let speed = opt_f64(S, f, 2, "wind speed")?;
    if speed.is_some_and(|v| v < 0.0) {
        return Err(bad(S, 2, "wind speed", f.get(2)));
    }
    let valid = match f.get(4) {
        "A" => true,
        "V" | "" => false,
        v => return Err(bad(S, 4, "status", v)),
    };
    Ok(Mwv {
        angle_deg,
        relative,
        speed_mps: speed.map(|v| v * per_unit),
        valid,
    })
}

/// `$PTNL,AVR`'s fields after the address, `AVR` first: the time, the yaw and its `Yaw`
/// label, the tilt and its label, the roll (Trimble leaves it and its label empty), the
/// baseline's length, the quality.
fn parse_avr(f: &Fields) -> Result<Avr, NmeaError> {
    const S: &str = "PTNL,AVR";
    f.need(S, 10)?;
    for (i, label) in [(3, "Yaw"), (5, "Tilt")] {
        if !(f.get(i).is_empty() || f.get(i) == label) {
            return Err(bad(S, i, "label", f.get(i)));
        }
    }
    let yaw_deg = match opt_f64(S, f, 2, "yaw")? {
        Some(y) if (-360.0..=360.0).contains(&y) => Some(y.rem_euclid(360.0)),
        Some(_) => return Err(bad(S, 2, "yaw", f.get(2))),
        None => None,
    };
    let q = f.get(9);
    let quality = if q.is_empty() {
        0
    } else {
        q.parse::<u8>().map_err(|_| bad(S, 9, "quality", q))?
    };
    Ok(Avr {
        time: time_of_day(S, f, 1)?,
        yaw_deg,
        tilt_deg: opt_f64(S, f, 4, "tilt")?,
        range_m: opt_f64(S, f, 8, "range")?,
        quality,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nmea::sentence;

    #[test]
    fn days_since_1970_and_back_give_the_same_date() {
        let d = |year, month, day| Date { year, month, day };
        // Reference values: `date -u -d 2024-02-29 +%s` / 86400 and the like.
        assert_eq!(d(1970, 1, 1).unix_days(), 0);
        assert_eq!(d(2024, 2, 29).unix_days(), 19_782);
        assert_eq!(d(2025, 1, 1).unix_days(), 20_089);
        assert_eq!(d(1969, 12, 31).unix_days(), -1);
        for days in -700_000..800_000 {
            assert_eq!(Date::from_unix_days(days).unix_days(), days, "{days}");
        }
        assert_eq!(d(2024, 12, 31).plus_days(1), d(2025, 1, 1));
        assert_eq!(d(2024, 3, 1).plus_days(-1), d(2024, 2, 29));
        assert_eq!(d(2100, 3, 1).plus_days(-1), d(2100, 2, 28));
    }

    #[test]
    fn real_gga_rmc_hdt_ths_parse() {
        // From gpsd's skytraq-PX1172RH_DS.log in ../shared/gps-noise.
        let gga = b"$GPGGA,003832.000,4404.1271062,N,12118.8438377,W,5,14,0.8,1127.630,M,-20.300,M,1.000,0000*74";
        assert!(
            matches!(parse_sentence(gga), Err(NmeaError::TooLong { len: 94 })),
            "92 + CRLF is over 82"
        );
        match parse_sentence_with_limit(gga, 128).unwrap() {
            Sentence::Gga { talker, gga } => {
                assert_eq!(talker, "GP");
                assert!((gga.lat_deg.unwrap() - (44.0 + 4.1271062 / 60.0)).abs() < 1e-12);
                assert!((gga.lon_deg.unwrap() + (121.0 + 18.8438377 / 60.0)).abs() < 1e-12);
                assert_eq!((gga.quality, gga.satellites), (5, Some(14)));
                assert!((gga.time.unwrap().0 - (38.0 * 60.0 + 32.0)).abs() < 1e-9);
            }
            other => panic!("{other:?}"),
        }
        let Ok(Sentence::Ths {
            talker: "GN",
            heading,
        }) = parse_sentence(b"$GNTHS,244.28,A*11")
        else {
            panic!()
        };
        assert_eq!(heading.heading_deg, Some(244.28));
        let Ok(Sentence::Hdt { heading, .. }) = parse_sentence(b"$GNHDT,244.28,T*13") else {
            panic!()
        };
        assert!(heading.is_valid());
        let ths = crate::nmea::write_ths("GN", 77.52, 'V');
        let Ok(Sentence::Ths { heading, .. }) = parse_sentence(ths.trim_end().as_bytes()) else {
            panic!()
        };
        assert!(!heading.is_valid(), "THS mode V is no heading");
    }

    /// `body` between `$` and `*`, with its checksum.
    fn with_checksum(body: &str) -> String {
        format!("${body}*{:02X}", checksum(body.as_bytes()))
    }

    #[test]
    fn trimble_avr_yaw_is_a_true_heading_with_its_quality() {
        // From the Trimble recording in fixtures/gps-noise.
        let l = b"$PTNL,AVR,140143.00,+17.7861,Yaw,-0.6458,Tilt,,,0.314,3,2.0,12*07";
        let Ok(Sentence::Avr(avr)) = parse_sentence(l) else {
            panic!("{:?}", parse_sentence(l))
        };
        assert_eq!(
            (
                avr.time,
                avr.yaw_deg,
                avr.tilt_deg,
                avr.range_m,
                avr.quality
            ),
            (
                Some(TimeOfDay(14.0 * 3600.0 + 60.0 + 43.0)),
                Some(17.7861),
                Some(-0.6458),
                Some(0.314),
                Avr::RTK_FIXED
            )
        );
        assert!(matches!(
            parse_sentence(b"$PTNL,AVR,140143.00,+17.7861,Yaw,-0.6458,Tilt,,,0.314,3,2.0,12*08"),
            Err(NmeaError::ChecksumMismatch { .. })
        ));
        // A signed yaw west of north is the same heading clockwise from north.
        let west = with_checksum("PTNL,AVR,140143.00,-12.5000,Yaw,,Tilt,,,0.31,2,2.0,9");
        let Ok(Sentence::Avr(avr)) = parse_sentence(west.as_bytes()) else {
            panic!()
        };
        assert_eq!((avr.yaw_deg, avr.quality), (Some(347.5), 2));
        // Another Trimble sentence is passed over; a garbled AVR says which field.
        let vhd = with_checksum("PTNL,VHD,140143.00,010626,17.8,0.0,-0.6,0.0,0.31,0.0,3,12,2.0");
        assert_eq!(
            parse_sentence(vhd.as_bytes()),
            Ok(Sentence::Other { address: "PTNL" })
        );
        let garbled = with_checksum("PTNL,AVR,140143.00,+17.7861,Roll,-0.6,Tilt,,,0.3,3,2.0,12");
        assert!(matches!(
            parse_sentence(garbled.as_bytes()),
            Err(NmeaError::BadField { field: 3, .. })
        ));
        let short = with_checksum("PTNL,AVR,140143.00,+17.7861,Yaw");
        assert!(matches!(
            parse_sentence(short.as_bytes()),
            Err(NmeaError::TooFewFields { needed: 10, .. })
        ));
    }

    #[test]
    fn hdt_and_ths_of_any_talker_are_headings_and_hdg_hdm_are_magnetic() {
        for talker in ["HE", "HC", "GP", "GN", "IN", "TI", "II"] {
            let hdt = with_checksum(&format!("{talker}HDT,4.0,T"));
            assert!(
                matches!(parse_sentence(hdt.as_bytes()), Ok(Sentence::Hdt { talker: t, heading }) if t == talker && heading.heading_deg == Some(4.0)),
                "{hdt}"
            );
            let ths = with_checksum(&format!("{talker}THS,4.0,E"));
            assert!(
                matches!(parse_sentence(ths.as_bytes()), Ok(Sentence::Ths { heading, .. }) if heading.mode == b'E'),
                "{ths}"
            );
        }
        let hdg = with_checksum("HCHDG,82.9,,,3.1,E");
        assert_eq!(
            parse_sentence(hdg.as_bytes()),
            Ok(Sentence::Magnetic {
                talker: "HC",
                kind: "HDG",
                heading_deg: Some(82.9)
            })
        );
        let hdm = with_checksum("HCHDM,82.9,M");
        assert!(matches!(
            parse_sentence(hdm.as_bytes()),
            Ok(Sentence::Magnetic { kind: "HDM", .. })
        ));
    }

    #[test]
    fn refusals_say_why() {
        assert!(matches!(
            parse_sentence(b"$GPHDT,12.0,T*FF"),
            Err(NmeaError::ChecksumMismatch { .. })
        ));
        assert!(matches!(
            parse_sentence(b"$GPHDT,12.0,T"),
            Err(NmeaError::MissingChecksum)
        ));
        assert!(matches!(
            parse_sentence(b"GPHDT,12.0,T*00"),
            Err(NmeaError::NoStart)
        ));
        let long = format!("$GPGGA,{}*00", "1".repeat(80));
        assert!(matches!(
            parse_sentence(long.as_bytes()),
            Err(NmeaError::TooLong { .. })
        ));
        assert!(matches!(
            parse_sentence(b"$GP\xffDT*00"),
            Err(NmeaError::NotAscii)
        ));
    }

    #[test]
    fn a_time_has_two_digits_of_seconds() {
        let gga = |time: &str| {
            let body = format!("GPGGA,{time},4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,");
            let line = format!("${body}*{:02X}", super::super::checksum(body.as_bytes()));
            parse_sentence(line.as_bytes()).map(|s| match s {
                Sentence::Gga { gga, .. } => gga.time,
                _ => None,
            })
        };
        assert_eq!(gga("123405").unwrap(), Some(TimeOfDay(45_245.0)));
        assert_eq!(gga("123405.25").unwrap(), Some(TimeOfDay(45_245.25)));
        // One digit of seconds is not 12:34:05: refused, naming the field.
        for t in ["12345", "12345.0", "1234.5", "1234"] {
            let e = gga(t).unwrap_err().to_string();
            assert!(e.contains("time"), "{t}: {e}");
        }
    }

    #[test]
    fn mwv_gives_the_relative_wind_in_metres_a_second_and_refuses_garbage() {
        let knots = sentence("WIMWV,045.0,R,10.0,N,A");
        match parse_sentence(knots.trim_end().as_bytes()) {
            Ok(Sentence::Mwv { talker: "WI", mwv }) => {
                assert_eq!(mwv.angle_deg, Some(45.0));
                assert!(mwv.relative && mwv.valid);
                assert!((mwv.speed_mps.unwrap() - 10.0 * 1852.0 / 3600.0).abs() < 1e-12);
            }
            other => panic!("{other:?}"),
        }
        let invalid = sentence("WIMWV,,R,,M,V");
        assert!(matches!(
            parse_sentence(invalid.trim_end().as_bytes()),
            Ok(Sentence::Mwv {
                mwv: Mwv {
                    angle_deg: None,
                    speed_mps: None,
                    valid: false,
                    ..
                },
                ..
            })
        ));
        for body in [
            "WIMWV,400.0,R,5.0,M,A",
            "WIMWV,10.0,R,-5.0,M,A",
            "WIMWV,10.0,R,NaN,M,A",
            "WIMWV,10.0,X,5.0,M,A",
            "WIMWV,10.0,R,5.0,Q,A",
            "WIMWV,10.0,R,5.0,M,Z",
        ] {
            let line = sentence(body);
            assert!(
                matches!(
                    parse_sentence(line.trim_end().as_bytes()),
                    Err(NmeaError::BadField {
                        sentence: "MWV",
                        ..
                    })
                ),
                "{body}"
            );
        }
        let short = sentence("WIMWV,10.0,R,5.0");
        assert!(matches!(
            parse_sentence(short.trim_end().as_bytes()),
            Err(NmeaError::TooFewFields {
                sentence: "MWV",
                ..
            })
        ));
    }
}
