//! Fixed-precision sentence writing. Minutes of latitude and longitude carry 6 decimals
//! (1e-6 minute = 1.9 mm), time 2 decimals, heading 3 (0.001°); every sentence written here
//! stays within 82 characters including CRLF.

use std::fmt::Write as _;

use super::{Date, TimeOfDay, checksum};

/// `$` + body + `*HH\r\n`.
pub fn sentence(body: &str) -> String {
    const HEX: &[u8; 16] = b"0123456789ABCDEF";
    let mut s = String::with_capacity(body.len() + 6);
    s.push('$');
    s.push_str(body);
    let c = checksum(body.as_bytes());
    s.push('*');
    s.push(HEX[usize::from(c >> 4)] as char);
    s.push(HEX[usize::from(c & 15)] as char);
    s.push_str("\r\n");
    s
}

// The fields are written digit by digit rather than through `core::fmt`: the plant and the
// bridge write three sentences a fix, and `fmt`'s float path was 6 % of a whole `hil sim`.

/// Appends `v` in decimal, zero-padded to at least `width` digits.
fn push_uint(out: &mut String, mut v: u64, width: usize) {
    let mut buf = [0u8; 20];
    let mut i = buf.len();
    loop {
        i -= 1;
        buf[i] = b'0' + (v % 10) as u8;
        v /= 10;
        if v == 0 {
            break;
        }
    }
    for _ in buf.len() - i..width {
        out.push('0');
    }
    out.extend(buf[i..].iter().map(|&b| b as char));
}

/// Appends `x` rounded to `decimals` places (half away from zero).
fn push_fixed(out: &mut String, x: f64, decimals: u32) {
    let scale = 10u64.pow(decimals);
    let scaled = (x.abs() * scale as f64).round();
    if !scaled.is_finite() || scaled >= 1e18 {
        // Not a number a receiver would send; `fmt` copes with anything.
        let _ = write!(out, "{x:.*}", decimals as usize);
        return;
    }
    let n = scaled as u64;
    if x < 0.0 && n != 0 {
        out.push('-');
    }
    push_uint(out, n / scale, 1);
    if decimals > 0 {
        out.push('.');
        push_uint(out, n % scale, decimals as usize);
    }
}

/// hhmmss.ss of a time of day (wrapped into the day), as GGA and RMC write it.
pub fn format_time(t: TimeOfDay) -> String {
    let mut s = String::with_capacity(9);
    time_field(&mut s, TimeOfDay(t.0.rem_euclid(86_400.0)));
    s
}

fn time_field(out: &mut String, t: TimeOfDay) {
    // Round to centiseconds first so 59.999 s never prints as "60.00".
    let cs = (t.0 * 100.0).round() as u64 % (86_400 * 100);
    push_uint(out, cs / 360_000, 2);
    push_uint(out, cs / 6000 % 60, 2);
    push_uint(out, cs / 100 % 60, 2);
    out.push('.');
    push_uint(out, cs % 100, 2);
}

fn angle_field(out: &mut String, value_deg: f64, deg_digits: usize, pos: char, neg: char) {
    let hemi = if value_deg < 0.0 { neg } else { pos };
    // Work in integer micro-minutes so rounding can carry into the degrees.
    let micro_min = (value_deg.abs() * 60.0e6).round() as u64;
    let (deg, rem) = (micro_min / 60_000_000, micro_min % 60_000_000);
    push_uint(out, deg, deg_digits);
    push_uint(out, rem / 1_000_000, 2);
    out.push('.');
    push_uint(out, rem % 1_000_000, 6);
    out.push(',');
    out.push(hemi);
}

/// `ddmm.mmmmmm,N` for a latitude in degrees.
pub fn format_lat(lat_deg: f64) -> String {
    let mut s = String::new();
    angle_field(&mut s, lat_deg, 2, 'N', 'S');
    s
}

/// `dddmm.mmmmmm,E` for a longitude in degrees.
pub fn format_lon(lon_deg: f64) -> String {
    let mut s = String::new();
    angle_field(&mut s, lon_deg, 3, 'E', 'W');
    s
}

/// What a GGA carries.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GgaFields {
    /// UTC time of the fix (GGA field 1), written hhmmss.ss.
    pub time: TimeOfDay,
    /// Latitude of the antenna, degrees, negative south (GGA fields 2–3), written ddmm.mmmmmm.
    pub lat_deg: f64,
    /// Longitude of the antenna, degrees, negative west (GGA fields 4–5), written dddmm.mmmmmm.
    pub lon_deg: f64,
    /// Fix quality (GGA field 6): 0 no fix, 1 GPS, 2 DGPS, 3 PPS, 4 RTK fixed, 5 RTK float,
    /// 6 dead reckoning, 7 manual input, 8 simulator.
    pub quality: u8,
    /// Satellites in use (GGA field 7), written with two digits.
    pub satellites: u8,
    /// Horizontal dilution of precision (GGA field 8), written with one decimal.
    pub hdop: f64,
    /// Antenna altitude above mean sea level (GGA field 9, unit M in field 10), m, two decimals.
    pub altitude_m: f64,
    /// Geoid height above the WGS84 ellipsoid (GGA field 11, unit M in field 12), m, one decimal:
    /// altitude + separation is the ellipsoidal height. Fields 13–14 (DGPS age, station) stay
    /// empty.
    pub geoid_separation_m: f64,
}

impl GgaFields {
    /// A plain fix at `time_s` (seconds of the UTC day), `lat_deg`, `lon_deg`: quality 1 (GPS),
    /// 10 satellites, HDOP 0.9, at the ellipsoid (altitude and separation 0). For the cases
    /// that need other fields: `GgaFields { quality: 4, ..GgaFields::fix(t, lat, lon) }`.
    pub fn fix(time_s: f64, lat_deg: f64, lon_deg: f64) -> Self {
        Self {
            time: TimeOfDay(time_s),
            lat_deg,
            lon_deg,
            quality: 1,
            satellites: 10,
            hdop: 0.9,
            altitude_m: 0.0,
            geoid_separation_m: 0.0,
        }
    }
}

/// A whole GGA sentence from talker `talker` (e.g. `"GP"`), checksummed and CRLF-ended.
pub fn write_gga(talker: &str, g: &GgaFields) -> String {
    let mut b = String::with_capacity(80);
    b.push_str(talker);
    b.push_str("GGA,");
    time_field(&mut b, g.time);
    b.push(',');
    angle_field(&mut b, g.lat_deg, 2, 'N', 'S');
    b.push(',');
    angle_field(&mut b, g.lon_deg, 3, 'E', 'W');
    b.push(',');
    push_uint(&mut b, u64::from(g.quality), 1);
    b.push(',');
    push_uint(&mut b, u64::from(g.satellites), 2);
    b.push(',');
    push_fixed(&mut b, g.hdop, 1);
    b.push(',');
    push_fixed(&mut b, g.altitude_m, 2);
    b.push_str(",M,");
    push_fixed(&mut b, g.geoid_separation_m, 1);
    b.push_str(",M,,");
    sentence(&b)
}

/// What an RMC carries.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RmcFields {
    /// UTC time of the fix (RMC field 1), written hhmmss.ss.
    pub time: TimeOfDay,
    /// RMC field 2: `true` writes status A (valid), `false` V (warning) and mode N.
    pub valid: bool,
    /// Latitude, degrees, negative south (RMC fields 3–4).
    pub lat_deg: f64,
    /// Longitude, degrees, negative west (RMC fields 5–6).
    pub lon_deg: f64,
    /// Speed over ground (RMC field 7), knots (the wire's unit), three decimals; negative
    /// writes 0.
    pub sog_kn: f64,
    /// Course over ground (RMC field 8), degrees clockwise from true north, wrapped into
    /// 0–360 and written with two decimals.
    pub cog_deg: f64,
    /// UTC date (RMC field 9), written ddmmyy. Fields 10–11 (magnetic variation) stay empty.
    pub date: Date,
    /// The mode indicator (A, D, R, F, …): the same claim as the GGA's quality.
    pub mode: char,
}

/// A whole RMC sentence (NMEA 2.3, with the mode in field 12) from talker `talker`,
/// checksummed and CRLF-ended.
pub fn write_rmc(talker: &str, r: &RmcFields) -> String {
    let mut b = String::with_capacity(80);
    b.push_str(talker);
    b.push_str("RMC,");
    time_field(&mut b, r.time);
    b.push_str(if r.valid { ",A," } else { ",V," });
    angle_field(&mut b, r.lat_deg, 2, 'N', 'S');
    b.push(',');
    angle_field(&mut b, r.lon_deg, 3, 'E', 'W');
    let cog = r.cog_deg.rem_euclid(360.0);
    b.push(',');
    push_fixed(&mut b, r.sog_kn.max(0.0), 3);
    b.push(',');
    push_fixed(&mut b, if cog >= 359.995 { 0.0 } else { cog }, 2);
    b.push(',');
    push_uint(&mut b, u64::from(r.date.day), 2);
    push_uint(&mut b, u64::from(r.date.month), 2);
    push_uint(&mut b, u64::from(r.date.year % 100), 2);
    b.push_str(",,,");
    b.push(if r.valid { r.mode } else { 'N' });
    sentence(&b)
}

/// A heading in 0 ≤ h < 360 with 3 decimals (359.9996 is north, not "360.000").
pub fn push_heading(out: &mut String, heading_deg: f64) {
    let h = heading_deg.rem_euclid(360.0);
    push_fixed(out, if h >= 359.9995 { 0.0 } else { h }, 3);
}

fn write_heading(talker: &str, kind: &str, heading_deg: f64, last: char) -> String {
    let mut b = String::with_capacity(24);
    b.push_str(talker);
    b.push_str(kind);
    b.push(',');
    push_heading(&mut b, heading_deg);
    b.push(',');
    b.push(last);
    sentence(&b)
}

/// `$--HDT,h.hhh,T`: true heading in degrees clockwise from north, checksummed and
/// CRLF-ended (a gyro writes talker `HE`).
pub fn write_hdt(talker: &str, heading_deg: f64) -> String {
    write_heading(talker, "HDT", heading_deg, 'T')
}

/// `$--THS,h.hhh,m`: true heading in degrees clockwise from north with THS field 2's mode
/// (A autonomous, E estimated, M manual, S simulator, V invalid), checksummed and CRLF-ended.
pub fn write_ths(talker: &str, heading_deg: f64, mode: char) -> String {
    write_heading(talker, "THS", heading_deg, mode)
}

/// `$--MWV,a.a,R,s.s,M,A`: relative wind (field 2 `R`), the angle it comes from in degrees
/// clockwise from the bow (0 ≤ a < 360, one decimal: an anemometer's resolution) and its speed
/// in m/s (unit `M`, one decimal), status A; checksummed and CRLF-ended (a wind sensor writes
/// talker `WI`). A negative or non-finite speed is written as 0.
pub fn write_mwv(talker: &str, angle_deg: f64, speed_mps: f64) -> String {
    let mut b = String::with_capacity(32);
    b.push_str(talker);
    b.push_str("MWV,");
    let a = angle_deg.rem_euclid(360.0);
    push_fixed(&mut b, if a.is_finite() && a < 359.95 { a } else { 0.0 }, 1);
    b.push_str(",R,");
    push_fixed(
        &mut b,
        if speed_mps.is_finite() {
            speed_mps.max(0.0)
        } else {
            0.0
        },
        1,
    );
    b.push_str(",M,A");
    sentence(&b)
}

/// Replaces fields `first..` of a sentence line (without CR/LF) with `new` (each may hold
/// commas, as "ddmm.mmmmmm,N" stands for two fields), keeps every other field as it came,
/// and re-checksums it; CRLF-ended. None when the line has no `*` or too few fields.
pub fn rewrite_fields(line: &[u8], first: usize, new: &[&str]) -> Option<String> {
    let mut out = Vec::with_capacity(line.len() + 8);
    rewrite_fields_into(line, first, new, &mut out)?;
    // Only ASCII from an ASCII-checked line and the caller's `&str`s went in.
    String::from_utf8(out).ok()
}

/// [`rewrite_fields`] appending to `out` (nothing appended on None): the bridge rewrites
/// every position sentence, so this path allocates nothing.
pub fn rewrite_fields_into(
    line: &[u8],
    first: usize,
    new: &[&str],
    out: &mut Vec<u8>,
) -> Option<()> {
    const HEX: &[u8; 16] = b"0123456789ABCDEF";
    let (&start, rest) = line.split_first()?;
    let star = rest.iter().rposition(|&b| b == b'*')?;
    let body = &rest[..star];
    if new.is_empty() || !body.is_ascii() {
        return None;
    }
    let count: usize = new.iter().map(|s| 1 + s.matches(',').count()).sum();
    // Byte offsets of the commas; field i spans from after comma i-1 to comma i.
    let mut commas = body
        .iter()
        .enumerate()
        .filter(|&(_, &b)| b == b',')
        .map(|(i, _)| i);
    let from = match first {
        0 => 0,
        n => commas.nth(n - 1)? + 1,
    };
    // The comma after the last replaced field, or the end of the body when it is the last.
    let to = commas.nth(count - 1).or_else(|| {
        let fields = 1 + body.iter().filter(|&&b| b == b',').count();
        (fields == first + count).then_some(body.len())
    })?;
    let mark = out.len();
    out.push(start);
    out.extend_from_slice(&body[..from]);
    for (k, piece) in new.iter().enumerate() {
        if k > 0 {
            out.push(b',');
        }
        out.extend_from_slice(piece.as_bytes());
    }
    out.extend_from_slice(&body[to..]);
    let c = checksum(&out[mark + 1..]);
    out.extend_from_slice(&[b'*', HEX[usize::from(c >> 4)], HEX[usize::from(c & 15)]]);
    out.extend_from_slice(b"\r\n");
    Some(())
}

/// The text of field `index` of a sentence line (without CR/LF): 0 is the address (`GPGGA`,
/// `PTNL`), the last field ends at the `*`; the same numbering as [`rewrite_fields`]. None when
/// the line has no `*` or fewer fields. The checksum is not checked: it reads lines a parse has
/// taken, to copy a field as it came (a time of day with the receiver's own decimals).
pub fn field(line: &[u8], index: usize) -> Option<&[u8]> {
    let rest = line.get(1..)?;
    let star = rest.iter().rposition(|&b| b == b'*')?;
    rest[..star].split(|&b| b == b',').nth(index)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nmea::{Sentence, parse_sentence};

    #[test]
    fn mwv_is_relative_wind_in_metres_a_second_and_checksums() {
        let s = write_mwv("WI", 359.97, 7.94);
        assert_eq!(s, sentence("WIMWV,0.0,R,7.9,M,A"));
        assert!(matches!(
            parse_sentence(s.trim_end().as_bytes()),
            Ok(Sentence::Mwv {
                talker: "WI",
                mwv: crate::nmea::Mwv {
                    angle_deg: Some(0.0),
                    relative: true,
                    speed_mps: Some(7.9),
                    valid: true,
                },
            })
        ));
        // What a sensor would never send is written as calm, never as garbage.
        assert_eq!(
            write_mwv("WI", f64::NAN, -1.0),
            sentence("WIMWV,0.0,R,0.0,M,A")
        );
        assert_eq!(
            write_mwv("WI", -90.0, 3.0),
            sentence("WIMWV,270.0,R,3.0,M,A")
        );
    }

    #[test]
    fn a_field_is_read_as_it_came() {
        let line = b"$GNGGA,011903.00,4552.65550,S,17030.00756,E,1,12,1.17,16.7,M,1.8,M,,*5C";
        assert_eq!(field(line, 0), Some(&b"GNGGA"[..]));
        assert_eq!(field(line, 1), Some(&b"011903.00"[..]));
        assert_eq!(
            field(line, 14),
            Some(&b""[..]),
            "the last field ends at the '*'"
        );
        assert_eq!(field(line, 15), None);
        assert_eq!(field(b"$GPHDT,1,T", 1), None, "no checksum");
        assert_eq!(field(b"", 0), None);
    }

    #[test]
    fn rewritten_fields_get_a_new_checksum_and_the_rest_stays() {
        let line = b"$GNGGA,011903.00,4552.65550,S,17030.00756,E,1,12,1.17,16.7,M,1.8,M,,*5C";
        let s = rewrite_fields(line, 2, &["4552.660000,S", "17030.010000,E"]).unwrap();
        assert_eq!(
            s,
            sentence("GNGGA,011903.00,4552.660000,S,17030.010000,E,1,12,1.17,16.7,M,1.8,M,,")
        );
        assert!(parse_sentence(s.trim_end().as_bytes()).is_ok());
        assert!(
            rewrite_fields(b"$GPHDT,1,T", 1, &["2"]).is_none(),
            "no checksum"
        );
        assert!(
            rewrite_fields(b"$GPHDT*00", 1, &["2", "3"]).is_none(),
            "too few fields"
        );
        // The last fields, the first field, and a '!' start are kept as they came.
        assert_eq!(
            rewrite_fields(b"$GPHDT,1,T*00", 1, &["2.5,T"]).unwrap(),
            sentence("GPHDT,2.5,T")
        );
        assert_eq!(
            rewrite_fields(b"$GPHDT,1,T*00", 2, &["X"]).unwrap(),
            sentence("GPHDT,1,X")
        );
        assert!(rewrite_fields(b"$GPHDT,1,T*00", 2, &["X,Y"]).is_none());
        assert_eq!(
            rewrite_fields(b"!AIVDM,1,2*00", 0, &["AIVDO"]).unwrap(),
            sentence("AIVDO,1,2").replacen('$', "!", 1)
        );
    }

    #[test]
    fn digits_agree_with_fmt() {
        for (x, d) in [
            (0.7, 1),
            (-12.345, 2),
            (35.2, 1),
            (0.0, 3),
            (-0.0001, 2),
            (359.25, 2),
            (1234.5678, 3),
            (7.0, 0),
        ] {
            let mut s = String::new();
            push_fixed(&mut s, x, d);
            let f = format!("{x:.*}", d as usize);
            let f = if f.starts_with("-0") && f.trim_start_matches(['-', '0', '.']).is_empty() {
                f[1..].to_string()
            } else {
                f
            };
            assert_eq!(s, f, "{x} to {d}");
        }
        let mut s = String::new();
        push_uint(&mut s, 7, 3);
        push_uint(&mut s, 12345, 2);
        assert_eq!(s, "00712345");
    }

    fn parse(s: &str) -> Sentence<'_> {
        parse_sentence(s.trim_end().as_bytes()).unwrap()
    }

    #[test]
    fn gga_round_trips_to_a_millimetre_and_fits_in_82() {
        let g = GgaFields {
            time: TimeOfDay(86_399.996),
            lat_deg: -36.999_999_999_9,
            lon_deg: 179.999_999_99,
            quality: 4,
            satellites: 12,
            hdop: 0.7,
            altitude_m: -12.345,
            geoid_separation_m: 35.2,
        };
        let s = write_gga("GN", &g);
        assert!(
            s.len() <= 82 && s.ends_with("\r\n"),
            "{} chars: {s}",
            s.len()
        );
        let Sentence::Gga { gga, .. } = parse(&s) else {
            panic!()
        };
        assert!((gga.lat_deg.unwrap() - g.lat_deg).abs() * 111_000.0 < 2e-3);
        assert!((gga.lon_deg.unwrap() - g.lon_deg).abs() * 111_000.0 < 2e-3);
        assert_eq!(
            gga.time.unwrap().0,
            0.0,
            "86399.996 s rounds to the next midnight, not 24:00:00"
        );
    }

    #[test]
    fn rmc_hdt_ths_round_trip() {
        let r = RmcFields {
            time: TimeOfDay(45_296.25),
            valid: true,
            lat_deg: 36.62,
            lon_deg: 21.58,
            sog_kn: 0.4,
            cog_deg: 359.999,
            date: Date {
                year: 2026,
                month: 12,
                day: 14,
            },
            mode: 'R',
        };
        let s = write_rmc("GP", &r);
        assert!(s.len() <= 82);
        let Sentence::Rmc { rmc, .. } = parse(&s) else {
            panic!()
        };
        assert_eq!(rmc.date, Some(r.date));
        assert!(rmc.valid && rmc.cog_deg == Some(0.0));
        assert_eq!((rmc.mode, rmc.quality()), (Some(b'R'), 4));
        let Sentence::Hdt { heading, .. } = parse(&write_hdt("GP", 359.9999)) else {
            panic!()
        };
        assert_eq!(heading.heading_deg, Some(0.0));
        let Sentence::Ths { heading, .. } = parse(&write_ths("GN", 77.52, 'A')) else {
            panic!()
        };
        assert_eq!((heading.heading_deg, heading.mode), (Some(77.52), b'A'));
    }
}
