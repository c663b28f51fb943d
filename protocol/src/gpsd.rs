//! gpsd's JSON reports as fixes and headings (sans-IO): what `gpsd://` links carry. A TPV is
//! a position fix, its `status` mapped to the GGA quality it stands for so the controller's one
//! list of accepted qualities judges both; an ATT with a `heading` is a true heading. Every
//! other class (VERSION, DEVICES, WATCH, SKY…) is passed over. Lines are bounded; a bad one is
//! an error for the caller to count, never a panic.
//!
//! A `gpsd://` link also watches the devices' NMEA as gpsd relays it (the stream then holds
//! both, a line each), because gpsd 3.22 makes an ATT of HDT alone: THS and Trimble's
//! `$PTNL,AVR` are relayed but never reported (measured: README, "Headings through gpsd"). The
//! decoder hands such a line on as it is, for the caller's NMEA parser.
//!
//! The protocol: <https://gpsd.gitlab.io/gpsd/gpsd_json.html> (gpsd 3.22, the release
//! `scripts/setup` installs).

use serde::Deserialize;
use thiserror::Error;

/// gpsd's own reports stay well under this (a SKY with 64 satellites is ≈ 7 KiB).
pub const MAX_REPORT_BYTES: usize = 16 * 1024;

/// The `?WATCH` command for a link, from one device or all: the devices' NMEA alone
/// (`nmea_only`), or gpsd's JSON reports with the devices' NMEA between them (the headings
/// gpsd relays but does not report; see the module's documentation).
pub fn watch_command(nmea_only: bool, device: Option<&str>) -> String {
    let mut v = serde_json::json!({ "enable": true, "nmea": true });
    if !nmea_only {
        v["json"] = true.into();
    }
    if let Some(d) = device {
        v["device"] = d.into();
    }
    format!("?WATCH={v}\n")
}

/// A position fix from a TPV report, reduced to what the controller's GGA intake also takes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GpsdFix {
    /// UTC time of day, s, and the same in whole ms (what a command frame echoes).
    pub time_of_day_s: f64,
    /// The same time of day in whole ms since UTC midnight, rounded (wrapped below 86 400 000): the
    /// value a command frame's `fix_time_ms` echoes.
    pub time_ms: u32,
    /// TPV `lat`: latitude, degrees north (WGS84), within ±90.
    pub lat_deg: f64,
    /// TPV `lon`: longitude, degrees east (WGS84), within ±180.
    pub lon_deg: f64,
    /// The GGA fix quality this TPV stands for (0: no fix).
    pub quality: u8,
    /// The UTC date of its `time` (None if that part does not read as `YYYY-MM-DD`: the time
    /// of day is what steers, the date only dates logs).
    pub date: Option<crate::nmea::Date>,
}

/// What one gpsd report line says, as far as the rig cares.
#[derive(Debug, Clone, PartialEq)]
pub enum GpsdReport {
    /// A TPV with a 2D or 3D fix, a time and a position.
    Fix(GpsdFix),
    /// A TPV without a usable fix (mode 0 or 1, or no time or position yet).
    NoFix,
    /// True heading, degrees clockwise from north.
    Heading(f64),
    /// Another class, by name.
    Other(String),
}

/// Why a gpsd report line was refused; the caller counts it and reads on.
#[derive(Debug, Clone, Error, PartialEq)]
pub enum GpsdError {
    /// The line is not JSON, or not an object with a string `class` and the known fields'
    /// types (serde_json's message given).
    #[error("gpsd report is not JSON: {0}")]
    NotJson(String),
    /// The line exceeds [`MAX_REPORT_BYTES`].
    #[error("gpsd report of more than {MAX_REPORT_BYTES} bytes")]
    TooLong,
    /// A TPV's `time` (given) is not `YYYY-MM-DDThh:mm:ss[.fff]Z`.
    #[error("gpsd TPV time {0:?} is not ISO 8601 UTC")]
    BadTime(String),
    /// A TPV's `lat` or `lon`, or an ATT's `heading` (the field named), is not finite or out of
    /// its range (±90°, ±180°, 0–360°).
    #[error("gpsd report field {0} is out of range")]
    OutOfRange(&'static str),
}

#[derive(Deserialize)]
struct Raw {
    class: String,
    mode: Option<u8>,
    status: Option<u8>,
    time: Option<String>,
    lat: Option<f64>,
    lon: Option<f64>,
    heading: Option<f64>,
}

/// gpsd's `status` (gps.h: STATUS_*) as a GGA fix quality.
fn quality_of_status(status: Option<u8>) -> u8 {
    match status {
        None | Some(1) => 1,
        Some(2) => 2,
        Some(3) => 4, // RTK fixed
        Some(4) => 5, // RTK float
        Some(5) => 6, // dead reckoning only
        Some(6) => 1, // GNSS aided by dead reckoning: a GNSS fix
        Some(8) => 8, // simulated
        Some(9) => 3, // P(Y)
        _ => 0,       // 0 no fix, 7 time only, unknown
    }
}

/// "2026-06-01T12:00:03.200Z" → seconds of the UTC day.
fn time_of_day(iso: &str) -> Option<f64> {
    let t = iso.strip_suffix('Z')?.split_once('T')?.1;
    let mut it = t.splitn(3, ':');
    let (h, m, s) = (it.next()?, it.next()?, it.next()?);
    let (h, m, s): (u32, u32, f64) = (h.parse().ok()?, m.parse().ok()?, s.parse().ok()?);
    (h < 24 && m < 60 && (0.0..61.0).contains(&s)).then(|| f64::from(h * 3600 + m * 60) + s)
}

/// "2026-06-01T12:00:03.200Z" → 2026-06-01.
fn date_of(iso: &str) -> Option<crate::nmea::Date> {
    let d = iso.split_once('T')?.0;
    let mut it = d.splitn(3, '-');
    let (y, m, d) = (it.next()?, it.next()?, it.next()?);
    let (year, month, day): (u16, u8, u8) = (y.parse().ok()?, m.parse().ok()?, d.parse().ok()?);
    ((1..=12).contains(&month) && (1..=31).contains(&day)).then_some(crate::nmea::Date {
        year,
        month,
        day,
    })
}

/// One report line (without its newline).
pub fn parse_report(line: &[u8]) -> Result<GpsdReport, GpsdError> {
    if line.len() > MAX_REPORT_BYTES {
        return Err(GpsdError::TooLong);
    }
    let raw: Raw = serde_json::from_slice(line).map_err(|e| GpsdError::NotJson(e.to_string()))?;
    match raw.class.as_str() {
        "TPV" => {
            let (Some(mode), Some(time), Some(lat), Some(lon)) =
                (raw.mode, raw.time, raw.lat, raw.lon)
            else {
                return Ok(GpsdReport::NoFix);
            };
            if mode < 2 {
                return Ok(GpsdReport::NoFix);
            }
            let Some(tod) = time_of_day(&time) else {
                return Err(GpsdError::BadTime(time));
            };
            if !(lat.is_finite() && lat.abs() <= 90.0) {
                return Err(GpsdError::OutOfRange("lat"));
            }
            if !(lon.is_finite() && lon.abs() <= 180.0) {
                return Err(GpsdError::OutOfRange("lon"));
            }
            Ok(GpsdReport::Fix(GpsdFix {
                time_of_day_s: tod,
                time_ms: ((tod * 1000.0).round() as u32) % 86_400_000,
                lat_deg: lat,
                lon_deg: lon,
                quality: quality_of_status(raw.status),
                date: date_of(&time),
            }))
        }
        "ATT" => match raw.heading {
            Some(h) if h.is_finite() && (0.0..=360.0).contains(&h) => Ok(GpsdReport::Heading(h)),
            Some(_) => Err(GpsdError::OutOfRange("heading")),
            None => Ok(GpsdReport::Other("ATT".into())),
        },
        other => Ok(GpsdReport::Other(other.to_string())),
    }
}

/// One line of gpsd's stream.
#[derive(Debug, Clone, PartialEq)]
pub enum GpsdLine<'a> {
    /// A JSON report, parsed (or why it could not be), with its line as received (trimmed as
    /// parsed; empty for a line dropped as too long, whose bytes are not kept).
    Report {
        /// The line.
        line: &'a [u8],
        /// What it says.
        report: Result<GpsdReport, GpsdError>,
    },
    /// A device's NMEA sentence as gpsd relays it (a line starting with `$` or `!`, without
    /// its line end), for the caller's NMEA parser.
    Nmea(&'a [u8]),
}

/// Splits gpsd's stream into lines, bounded: a line longer than [`MAX_REPORT_BYTES`] is
/// skipped up to its end and reported once as [`GpsdError::TooLong`].
#[derive(Debug, Default)]
pub struct GpsdDecoder {
    line: Vec<u8>,
    discarding: bool,
}

impl GpsdDecoder {
    /// A decoder holding no partial line.
    pub fn new() -> Self {
        Self::default()
    }

    /// Feeds bytes of gpsd's stream and calls `on_line` once per complete non-blank line (its
    /// trailing whitespace and CR dropped): a relayed sentence as it is, a report parsed; a
    /// partial line is kept for the next call.
    pub fn push(&mut self, bytes: &[u8], mut on_line: impl FnMut(GpsdLine<'_>)) {
        for &b in bytes {
            match b {
                b'\n' => {
                    if !self.discarding {
                        let end = self
                            .line
                            .iter()
                            .rposition(|c| !c.is_ascii_whitespace())
                            .map_or(0, |i| i + 1);
                        let line = &self.line[..end];
                        match line.first() {
                            None => {}
                            Some(b'$' | b'!') => on_line(GpsdLine::Nmea(line)),
                            Some(_) => on_line(GpsdLine::Report {
                                line,
                                report: parse_report(line),
                            }),
                        }
                    }
                    self.line.clear();
                    self.discarding = false;
                }
                _ if self.discarding => {}
                _ if self.line.len() >= MAX_REPORT_BYTES => {
                    self.line.clear();
                    self.discarding = true;
                    on_line(GpsdLine::Report {
                        line: &[],
                        report: Err(GpsdError::TooLong),
                    });
                }
                _ => self.line.push(b),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tpv_and_att_as_gpsd_3_22_writes_them() {
        // Lines as gpsd 3.22 printed them for the plant's sentences (plant/tests/gps.rs).
        let tpv = br#"{"class":"TPV","device":"/dev/pts/0","mode":3,"time":"2026-06-01T12:00:06.800Z","ept":0.005,"lat":36.620052950,"lon":21.580181600,"altHAE":29.7000,"altMSL":3.0000,"alt":3.0000,"track":329.7400,"speed":0.482,"geoidSep":26.700,"eph":15.200}"#;
        let GpsdReport::Fix(f) = parse_report(tpv).unwrap() else {
            panic!()
        };
        assert_eq!((f.time_ms, f.quality), (43_206_800, 1));
        assert!((f.time_of_day_s - 43_206.8).abs() < 1e-9 && f.lat_deg == 36.620052950);
        let june_first = crate::nmea::Date {
            year: 2026,
            month: 6,
            day: 1,
        };
        assert_eq!(f.date, Some(june_first));
        let att = br#"{"class":"ATT","device":"/dev/pts/0","heading":329.740,"mag_st":"T"}"#;
        assert_eq!(parse_report(att).unwrap(), GpsdReport::Heading(329.74));
        for (status, q) in [(2, 2), (3, 4), (4, 5), (5, 6), (8, 8), (7, 0)] {
            let l = format!(
                r#"{{"class":"TPV","mode":3,"status":{status},"time":"2026-06-01T00:00:00.000Z","lat":1.0,"lon":2.0}}"#
            );
            let GpsdReport::Fix(f) = parse_report(l.as_bytes()).unwrap() else {
                panic!()
            };
            assert_eq!(f.quality, q, "status {status}");
        }
        let no_fix = br#"{"class":"TPV","device":"/dev/pts/0","mode":1}"#;
        assert_eq!(parse_report(no_fix).unwrap(), GpsdReport::NoFix);
        assert_eq!(
            parse_report(br#"{"class":"VERSION","release":"3.22"}"#).unwrap(),
            GpsdReport::Other("VERSION".into())
        );
    }

    #[test]
    fn bad_reports_are_errors_and_the_decoder_stays_bounded() {
        for bad in [
            &b"{"[..],
            br#"{"class":"TPV","mode":3,"time":"12:00","lat":1,"lon":2}"#,
            br#"{"class":"TPV","mode":3,"time":"2026-06-01T12:00:00Z","lat":91,"lon":2}"#,
            br#"{"class":"ATT","heading":-5}"#,
            br#"{"mode":3}"#,
        ] {
            assert!(
                parse_report(bad).is_err(),
                "{}",
                String::from_utf8_lossy(bad)
            );
        }
        let mut d = GpsdDecoder::new();
        let mut seen: Vec<Result<GpsdReport, GpsdError>> = vec![];
        let mut stream = vec![b'x'; 100_000];
        stream.extend_from_slice(b"\n{\"class\":\"ATT\",\"heading\":10.5}\r\n");
        for c in stream.chunks(333) {
            d.push(c, |l| match l {
                GpsdLine::Report { report, .. } => seen.push(report),
                GpsdLine::Nmea(s) => panic!("{s:?}"),
            });
        }
        assert_eq!(
            seen,
            vec![Err(GpsdError::TooLong), Ok(GpsdReport::Heading(10.5))]
        );
        assert!(d.line.capacity() <= 2 * MAX_REPORT_BYTES);
    }

    #[test]
    fn the_watch_command_asks_for_what_the_link_carries() {
        let watch = |nmea_only, device| {
            let w = watch_command(nmea_only, device);
            assert!(w.ends_with('\n'));
            serde_json::from_str::<serde_json::Value>(w.trim().strip_prefix("?WATCH=").unwrap())
                .unwrap()
        };
        // JSON with the relayed NMEA between the reports: THS and PTNL,AVR come no other way.
        let v = watch(false, None);
        assert_eq!((&v["json"], &v["nmea"]), (&true.into(), &true.into()));
        let v = watch(true, Some("/dev/ttyUSB0"));
        assert_eq!(
            (&v["nmea"], &v["json"]),
            (&true.into(), &serde_json::Value::Null)
        );
        assert_eq!(v["device"], "/dev/ttyUSB0");
    }

    #[test]
    fn relayed_sentences_between_the_reports_are_handed_on_as_they_are() {
        // As gpsd 3.22 interleaves them with ?WATCH={"json":true,"nmea":true}.
        let stream = b"{\"class\":\"VERSION\",\"release\":\"3.22\"}\r\n$GPTHS,80.5,A*0A\r\n\
            {\"class\":\"ATT\",\"heading\":80.5}\r\n!AIVDM,1,1,,A,13u?etPv2;0n:dDPwUM1U1Cb069D,0*24\r\n\r\n";
        let mut d = GpsdDecoder::new();
        let mut seen = vec![];
        for c in stream.chunks(7) {
            d.push(c, |l| {
                seen.push(match l {
                    GpsdLine::Nmea(s) => String::from_utf8_lossy(s).into_owned(),
                    GpsdLine::Report { report, .. } => format!("{report:?}"),
                })
            });
        }
        assert_eq!(
            seen,
            [
                "Ok(Other(\"VERSION\"))",
                "$GPTHS,80.5,A*0A",
                "Ok(Heading(80.5))",
                "!AIVDM,1,1,,A,13u?etPv2;0n:dDPwUM1U1Cb069D,0*24"
            ]
        );
    }
}
