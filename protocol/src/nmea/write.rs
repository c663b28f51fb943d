//! Fixed-precision sentence writing. Minutes of latitude and longitude carry 6 decimals
//! (1e-6 minute = 1.9 mm), time 2 decimals, heading 3 (0.001°); every sentence written here
//! stays within 82 characters including CRLF.

use std::fmt::Write as _;

use super::{Date, TimeOfDay, checksum};

/// `$` + body + `*HH\r\n`.
pub fn sentence(body: &str) -> String {
    let mut s = String::with_capacity(body.len() + 6);
    s.push('$');
    s.push_str(body);
    let _ = write!(s, "*{:02X}\r\n", checksum(body.as_bytes()));
    s
}

fn time_field(out: &mut String, t: TimeOfDay) {
    // Round to centiseconds first so 59.999 s never prints as "60.00".
    let cs = (t.0 * 100.0).round() as u64 % (86_400 * 100);
    let (h, m, s, c) = (cs / 360_000, cs / 6000 % 60, cs / 100 % 60, cs % 100);
    let _ = write!(out, "{h:02}{m:02}{s:02}.{c:02}");
}

fn angle_field(out: &mut String, value_deg: f64, deg_digits: usize, pos: char, neg: char) {
    let hemi = if value_deg < 0.0 { neg } else { pos };
    // Work in integer micro-minutes so rounding can carry into the degrees.
    let micro_min = (value_deg.abs() * 60.0e6).round() as u64;
    let (deg, rem) = (micro_min / 60_000_000, micro_min % 60_000_000);
    let _ = write!(
        out,
        "{deg:0deg_digits$}{:02}.{:06},{hemi}",
        rem / 1_000_000,
        rem % 1_000_000
    );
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
    pub time: TimeOfDay,
    pub lat_deg: f64,
    pub lon_deg: f64,
    pub quality: u8,
    pub satellites: u8,
    pub hdop: f64,
    pub altitude_m: f64,
    pub geoid_separation_m: f64,
}

pub fn write_gga(talker: &str, g: &GgaFields) -> String {
    let mut b = String::with_capacity(80);
    let _ = write!(b, "{talker}GGA,");
    time_field(&mut b, g.time);
    b.push(',');
    angle_field(&mut b, g.lat_deg, 2, 'N', 'S');
    b.push(',');
    angle_field(&mut b, g.lon_deg, 3, 'E', 'W');
    let _ = write!(
        b,
        ",{},{:02},{:.1},{:.2},M,{:.1},M,,",
        g.quality, g.satellites, g.hdop, g.altitude_m, g.geoid_separation_m
    );
    sentence(&b)
}

/// What an RMC carries.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RmcFields {
    pub time: TimeOfDay,
    pub valid: bool,
    pub lat_deg: f64,
    pub lon_deg: f64,
    pub sog_kn: f64,
    pub cog_deg: f64,
    pub date: Date,
}

pub fn write_rmc(talker: &str, r: &RmcFields) -> String {
    let mut b = String::with_capacity(80);
    let _ = write!(b, "{talker}RMC,");
    time_field(&mut b, r.time);
    let _ = write!(b, ",{},", if r.valid { 'A' } else { 'V' });
    angle_field(&mut b, r.lat_deg, 2, 'N', 'S');
    b.push(',');
    angle_field(&mut b, r.lon_deg, 3, 'E', 'W');
    let cog = r.cog_deg.rem_euclid(360.0);
    let _ = write!(
        b,
        ",{:.3},{:.2},{:02}{:02}{:02},,,{}",
        r.sog_kn.max(0.0),
        if cog >= 359.995 { 0.0 } else { cog },
        r.date.day,
        r.date.month,
        r.date.year % 100,
        if r.valid { 'D' } else { 'N' }
    );
    sentence(&b)
}

fn heading_text(heading_deg: f64) -> String {
    let h = heading_deg.rem_euclid(360.0);
    let h = if h >= 359.9995 { 0.0 } else { h };
    format!("{h:.3}")
}

pub fn write_hdt(talker: &str, heading_deg: f64) -> String {
    sentence(&format!("{talker}HDT,{},T", heading_text(heading_deg)))
}

pub fn write_ths(talker: &str, heading_deg: f64, mode: char) -> String {
    sentence(&format!("{talker}THS,{},{mode}", heading_text(heading_deg)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nmea::{Sentence, parse_sentence};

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
        };
        let s = write_rmc("GP", &r);
        assert!(s.len() <= 82);
        let Sentence::Rmc { rmc, .. } = parse(&s) else {
            panic!()
        };
        assert_eq!(rmc.date, Some(r.date));
        assert!(rmc.valid && rmc.cog_deg == Some(0.0));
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
