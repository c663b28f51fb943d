//! GPS receiver emulation: from the truth state to the sentences real receivers would send.
//! The position receiver's antenna sits at the configured lever arm; its position goes to
//! WGS84 lat/lon by the exact ENU ⇄ geodetic transform of `protocol::geodesy` around the
//! scenario's site; the heading receiver reports the two-antenna baseline's true heading.

use nalgebra::Vector2;

use protocol::LocalFrame;
use protocol::nmea::{
    Date, GgaFields, RmcFields, TimeOfDay, write_gga, write_hdt, write_rmc, write_ths,
};

use crate::dynamics::State;
use serde::{Deserialize, Serialize};

use protocol::Site;

/// "YYYY-MM-DD" → date.
pub fn parse_date(s: &str) -> Option<Date> {
    let mut it = s.split('-');
    let (y, m, d) = (
        it.next()?.parse().ok()?,
        it.next()?.parse().ok()?,
        it.next()?.parse().ok()?,
    );
    if it.next().is_some()
        || !(1980..=2079).contains(&y)
        || !(1..=12).contains(&m)
        || d == 0
        || d > days_in_month(y, m)
    {
        return None;
    }
    Some(Date {
        year: y,
        month: m,
        day: d,
    })
}

fn days_in_month(y: u16, m: u8) -> u8 {
    match m {
        2 if (y.is_multiple_of(4) && !y.is_multiple_of(100)) || y.is_multiple_of(400) => 29,
        2 => 28,
        4 | 6 | 9 | 11 => 30,
        _ => 31,
    }
}

/// `[gps] start_date` and `start_time_s` for the UTC instant `unix_s` seconds after 1970 (`plant
/// --utc-now`), to the centisecond the sentences carry; None before 1980 or after 2079, the years
/// RMC's two digits can say.
pub fn start_of_unix(unix_s: f64) -> Option<(String, f64)> {
    if !unix_s.is_finite() || unix_s < 0.0 {
        return None;
    }
    let cs = (unix_s * 100.0).round() as u64;
    let epoch = Date {
        year: 1970,
        month: 1,
        day: 1,
    };
    let d = add_days(epoch, cs / 8_640_000);
    let date = format!("{:04}-{:02}-{:02}", d.year, d.month, d.day);
    parse_date(&date)?;
    Some((date, (cs % 8_640_000) as f64 / 100.0))
}

fn add_days(mut d: Date, mut n: u64) -> Date {
    while n > 0 {
        if d.day < days_in_month(d.year, d.month) {
            d.day += 1;
        } else if d.month < 12 {
            d.day = 1;
            d.month += 1;
        } else {
            d = Date {
                year: d.year + 1,
                month: 1,
                day: 1,
            };
        }
        n -= 1;
    }
    d
}

/// One epoch's sentences: position-receiver bytes and heading-receiver bytes, and the fix's
/// UTC time of day in ms (what the answering command frame must echo).
#[derive(Debug, Clone, PartialEq)]
pub struct Epoch {
    /// The position receiver's sentences (GGA, RMC as configured), CRLF-ended.
    pub position: Vec<u8>,
    /// The heading receiver's sentences (HDT, THS as configured), CRLF-ended.
    pub heading: Vec<u8>,
    /// UTC time of day of the fix, ms (centisecond resolution, as the sentences carry it).
    pub fix_time_ms: u32,
    /// The position antenna's true latitude, degrees WGS84 (before the bridge adds noise).
    pub lat_deg: f64,
    /// The position antenna's true longitude, degrees WGS84.
    pub lon_deg: f64,
    /// The position antenna's altitude above mean sea level, m: GGA's.
    pub altitude_m: f64,
    /// True heading sent, degrees clockwise from north (90° − ψ, in [0, 360)).
    pub heading_deg: f64,
    /// What the suite's other sensors sent at this fix, each a stream of its own (empty
    /// without `[sensors]`; see [`crate::sensors`]).
    pub suite: Vec<crate::sensors::SensorOutput>,
}

/// UTC date of t = 0 unless a scenario says otherwise.
pub const DEFAULT_START_DATE: Date = Date {
    year: 2026,
    month: 6,
    day: 1,
};

/// Which fix the emulated position receiver claims, said the same way in the GGA's quality and
/// the RMC's mode indicator (gpsd, OpenCPN and the controller read one or the other).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FixQuality {
    /// Autonomous GNSS: GGA 1, RMC A (what the default ZED-F9P recording reports).
    #[default]
    Gps,
    /// SBAS or DGPS corrections: GGA 2, RMC D.
    Dgps,
    /// RTK with fixed ambiguities: GGA 4, RMC R.
    RtkFixed,
    /// RTK float: GGA 5, RMC F.
    RtkFloat,
}

impl FixQuality {
    /// GGA's fix quality field (1, 2, 4 or 5).
    pub fn gga_quality(self) -> u8 {
        match self {
            FixQuality::Gps => 1,
            FixQuality::Dgps => 2,
            FixQuality::RtkFixed => 4,
            FixQuality::RtkFloat => 5,
        }
    }

    /// RMC's mode indicator (A, D, R or F).
    pub fn rmc_mode(self) -> char {
        match self {
            FixQuality::Gps => 'A',
            FixQuality::Dgps => 'D',
            FixQuality::RtkFixed => 'R',
            FixQuality::RtkFloat => 'F',
        }
    }
}

/// What the emulated receivers send, and when.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GpsSettings {
    /// Fix rate, Hz (the paper's receivers: 5 Hz).
    pub rate_hz: f64,
    /// Sentences of each epoch, in order: any of "HDT", "THS", "GGA", "RMC". The heading
    /// comes first so the controller has it when the position fix arrives.
    pub sentences: Vec<String>,
    /// Talker of the position receiver's sentences (two capital letters, e.g. "GP", "GN").
    pub talker: String,
    /// Talker of the heading receiver's sentences.
    pub heading_talker: String,
    /// Position antenna in {B} relative to G, m (the lever arm the controller must know).
    pub antenna_x_m: f64,
    /// y of the position antenna in {B}, m (x is `antenna_x_m`).
    pub antenna_y_m: f64,
    /// UTC date of t = 0, "YYYY-MM-DD".
    pub start_date: String,
    /// UTC time of day of t = 0, s.
    pub start_time_s: f64,
    /// Satellites in use, GGA's field 7.
    pub satellites: u8,
    /// Horizontal dilution of precision, GGA's field 8.
    pub hdop: f64,
    /// The fix the receiver claims (GGA quality and RMC mode agree): "gps", "dgps", "rtk-fixed"
    /// or "rtk-float".
    pub fix_quality: FixQuality,
    /// The position antenna's height above mean sea level, m: GGA's altitude field (the
    /// platform does not heave in the 3-DOF model, so it is constant). 3 m: a mast on the
    /// paper's deck.
    pub antenna_height_m: f64,
}

impl Default for GpsSettings {
    fn default() -> Self {
        Self {
            rate_hz: 5.0,
            sentences: vec!["HDT".into(), "GGA".into(), "RMC".into()],
            talker: "GP".into(),
            heading_talker: "GP".into(),
            antenna_x_m: 0.0,
            antenna_y_m: 0.0,
            start_date: format!(
                "{:04}-{:02}-{:02}",
                DEFAULT_START_DATE.year, DEFAULT_START_DATE.month, DEFAULT_START_DATE.day
            ),
            start_time_s: 43_200.0,
            satellites: 12,
            hdop: 0.8,
            fix_quality: FixQuality::Gps,
            antenna_height_m: 3.0,
        }
    }
}

/// The emulated position and heading receivers: turn the state into an [`Epoch`] of sentences
/// at the site's latitude/longitude and on the scenario's UTC calendar.
#[derive(Debug, Clone)]
pub struct GpsEmulator {
    settings: GpsSettings,
    local: LocalFrame,
    geoid_separation_m: f64,
    start_date: Date,
}

impl GpsEmulator {
    /// Receivers of `settings` at `site` (the origin of {I}: x east, y north).
    pub fn new(settings: &GpsSettings, site: &Site) -> Self {
        Self {
            local: LocalFrame::new(site.lat_deg, site.lon_deg, site.height_m),
            geoid_separation_m: site.geoid_separation_m,
            // Validated with the scenario; fall back to the default rather than panic.
            start_date: parse_date(&settings.start_date).unwrap_or(DEFAULT_START_DATE),
            settings: settings.clone(),
        }
    }

    /// UTC nanoseconds since 1970 of simulated time t (for logs).
    pub fn utc_ns(&self, t_s: f64) -> u64 {
        self.start_date.unix_ns(self.settings.start_time_s + t_s)
    }

    /// UTC (date, time of day) of simulated time t.
    pub fn utc(&self, t_s: f64) -> (Date, TimeOfDay) {
        // Centisecond resolution, as the sentences carry it; integer arithmetic for the day.
        let cs = ((self.settings.start_time_s + t_s) * 100.0).round() as u64;
        (
            add_days(self.start_date, cs / 8_640_000),
            TimeOfDay((cs % 8_640_000) as f64 / 100.0),
        )
    }

    /// The sentences of the epoch at simulated time t for state `s`.
    pub fn epoch(&self, t_s: f64, s: &State) -> Epoch {
        self.epoch_with(t_s, s, |a| a)
    }

    /// An antenna at lever arm `arm` in {B}: its position and velocity in {I} for state `s`.
    pub fn antenna_motion(s: &State, arm: Vector2<f64>) -> (Vector2<f64>, Vector2<f64>) {
        let psi = s.pose.z;
        let (sn, cs) = psi.sin_cos();
        let arm_i = Vector2::new(cs * arm.x - sn * arm.y, sn * arm.x + cs * arm.y);
        let antenna = s.pose.xy() + arm_i;
        // Antenna velocity in {I}: R (v + r × arm).
        let v_b = Vector2::new(s.nu.x - s.nu.z * arm.y, s.nu.y + s.nu.z * arm.x);
        let v_i = Vector2::new(cs * v_b.x - sn * v_b.y, sn * v_b.x + cs * v_b.y);
        (antenna, v_i)
    }

    /// The position sentences (`[gps] sentences`' GGA and RMC, in its order) of a receiver
    /// with `talker` whose antenna is at `antenna` in {I}, moving at `v_i`, at time t.
    pub fn position_sentences(
        &self,
        talker: &str,
        t_s: f64,
        antenna: Vector2<f64>,
        v_i: Vector2<f64>,
    ) -> String {
        let (lat, lon, _) = self.local.to_geodetic(antenna.x, antenna.y, 0.0);
        self.position_sentences_at(talker, t_s, lat, lon, v_i)
    }

    fn position_sentences_at(
        &self,
        talker: &str,
        t_s: f64,
        lat: f64,
        lon: f64,
        v_i: Vector2<f64>,
    ) -> String {
        let g = &self.settings;
        let sog_kn = v_i.norm() / platform::KNOT_MPS;
        let cog_deg = v_i.x.atan2(v_i.y).to_degrees().rem_euclid(360.0);
        let (date, time) = self.utc(t_s);
        let mut position = String::with_capacity(200);
        for kind in &g.sentences {
            match kind.as_str() {
                "GGA" => position.push_str(&write_gga(
                    talker,
                    &GgaFields {
                        time,
                        lat_deg: lat,
                        lon_deg: lon,
                        quality: g.fix_quality.gga_quality(),
                        satellites: g.satellites,
                        hdop: g.hdop,
                        altitude_m: g.antenna_height_m,
                        geoid_separation_m: self.geoid_separation_m,
                    },
                )),
                "RMC" => position.push_str(&write_rmc(
                    talker,
                    &RmcFields {
                        time,
                        valid: true,
                        lat_deg: lat,
                        lon_deg: lon,
                        sog_kn,
                        cog_deg,
                        date,
                        mode: g.fix_quality.rmc_mode(),
                    },
                )),
                _ => {}
            }
        }
        position
    }

    /// [`GpsEmulator::epoch`] with the position antenna moved by `antenna` (a receiver error,
    /// [`crate::sensors`]): the heading receiver is not.
    pub fn epoch_with(
        &self,
        t_s: f64,
        s: &State,
        antenna: impl FnOnce(Vector2<f64>) -> Vector2<f64>,
    ) -> Epoch {
        let g = &self.settings;
        let psi = s.pose.z;
        let (at, v_i) = Self::antenna_motion(s, Vector2::new(g.antenna_x_m, g.antenna_y_m));
        let at = antenna(at);
        let (lat, lon, _) = self.local.to_geodetic(at.x, at.y, 0.0);
        let heading_deg = (90.0 - psi.to_degrees()).rem_euclid(360.0);
        let (_, time) = self.utc(t_s);
        let position = self.position_sentences_at(&g.talker, t_s, lat, lon, v_i);
        let mut heading = String::with_capacity(40);
        for kind in &g.sentences {
            match kind.as_str() {
                "HDT" => heading.push_str(&write_hdt(&g.heading_talker, heading_deg)),
                "THS" => heading.push_str(&write_ths(&g.heading_talker, heading_deg, 'A')),
                _ => {}
            }
        }
        Epoch {
            position: position.into_bytes(),
            heading: heading.into_bytes(),
            fix_time_ms: time.millis(),
            lat_deg: lat,
            lon_deg: lon,
            altitude_m: g.antenna_height_m,
            heading_deg,
            suite: Vec::new(),
        }
    }

    /// Both receivers' bytes in one stream, heading first (one link carries both).
    pub fn combined(epoch: &Epoch) -> Vec<u8> {
        let mut v = epoch.heading.clone();
        v.extend_from_slice(&epoch.position);
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_wall_clock_instant_is_the_start_date_and_time_its_sentences_carry() {
        // 2026-12-25T00:00:00Z and 2024-02-29T13:45:30.25Z (a leap day), by `date -d … +%s`.
        assert_eq!(
            start_of_unix(1_798_156_800.0),
            Some(("2026-12-25".to_string(), 0.0))
        );
        let (date, time_s) = start_of_unix(1_709_214_330.25).unwrap();
        assert_eq!((date.as_str(), time_s), ("2024-02-29", 49_530.25));
        // The plant's own UTC of that start is the instant again.
        let settings = GpsSettings {
            start_date: date,
            start_time_s: time_s,
            ..Default::default()
        };
        let gps = GpsEmulator::new(&settings, &Site::default());
        let off_ns = gps.utc_ns(0.0) as i64 - 1_709_214_330_250_000_000;
        assert!(off_ns.abs() < 1_000, "{off_ns} ns (f64 seconds since 1970)");
        // Before 1980 an RMC cannot date it; NaN is no time.
        assert_eq!(start_of_unix(0.0), None);
        assert_eq!(start_of_unix(f64::NAN), None);
    }

    #[test]
    fn dates_roll_over_months_years_and_leap_days() {
        let d = |s| parse_date(s).unwrap();
        assert_eq!(add_days(d("2024-02-28"), 1), d("2024-02-29"));
        assert_eq!(add_days(d("2023-02-28"), 1), d("2023-03-01"));
        assert_eq!(add_days(d("2026-12-31"), 1), d("2027-01-01"));
        assert!(
            parse_date("2026-02-30").is_none()
                && parse_date("26-1-1").is_none()
                && parse_date("x").is_none()
        );
    }
}
