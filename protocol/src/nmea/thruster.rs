//! IEC 61162-1 (NMEA 0183) thruster sentences, the standard jet interface of DP systems and
//! thruster drives: TRC, thruster control data (a demand), and TRD, thruster response data
//! (what the thruster achieved). Parsed strictly (every field's letter and range checked, as
//! GGA's are) and written with fixed decimals.
//!
//! ```text
//! $--TRC,x,x.x,a,x.x,a,x.x,a,a*hh   thruster number, RPM demand, RPM mode, pitch demand,
//!                                   pitch mode, azimuth demand, operating location, status
//! $--TRD,x,x.x,a,x.x,a,x.x*hh       thruster number, RPM response, RPM mode, pitch response,
//!                                   pitch mode, azimuth response
//! ```
//! RPM mode: P percent of the maximum, R revolutions a minute, V invalid (the value is not to
//! be used). Pitch mode: P percent, D degrees, V invalid. Azimuth in degrees, 0 ≤ a < 360,
//! clockwise from the bow. Operating location: B bridge, P port wing, S starboard wing,
//! C engine control room, E engine side (local), W wing. Status: C a command (the thruster
//! in use), R a report (not in use).

use std::fmt::Write as _;

use super::NmeaError;
use super::parse::{Fields, bad, opt_f64};
use super::write::sentence;

/// How a shaft speed is given.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RpmMode {
    /// Percent of the maximum speed (negative: astern).
    Percent,
    /// Revolutions a minute.
    Rpm,
}

/// How a pitch is given.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PitchMode {
    /// Percent of full pitch.
    Percent,
    /// Degrees.
    Degrees,
}

/// A TRC's status field: whether the demand is to be acted on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TrcStatus {
    /// `C`: a command; the thruster is in use.
    Command,
    /// `R`: a report; the thruster is not in use (the demand is not to be acted on).
    Report,
}

/// Thruster control data: a demand for one thruster.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Trc {
    /// The thruster's number, 1–99.
    pub thruster: u8,
    /// The shaft-speed demand and its unit; None when empty or marked invalid (V).
    pub rpm: Option<(f64, RpmMode)>,
    /// The pitch demand and its unit; None when empty or invalid (the pump-jets have no pitch).
    pub pitch: Option<(f64, PitchMode)>,
    /// The azimuth demand, degrees 0 ≤ a < 360 clockwise from the bow; None when empty.
    pub azimuth_deg: Option<f64>,
    /// Where the demand comes from (B, P, S, C, E or W); None when empty.
    pub location: Option<char>,
    /// Command or report.
    pub status: TrcStatus,
}

/// Thruster response data: what one thruster achieved.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Trd {
    /// The thruster's number, 1–99.
    pub thruster: u8,
    /// The shaft speed and its unit; None when empty or invalid.
    pub rpm: Option<(f64, RpmMode)>,
    /// The pitch and its unit; None when empty or invalid.
    pub pitch: Option<(f64, PitchMode)>,
    /// The azimuth, degrees 0 ≤ a < 360; None when empty.
    pub azimuth_deg: Option<f64>,
}

/// Percent demands beyond this magnitude are malformed: 100 % is full speed either way.
const MAX_PERCENT: f64 = 100.0;
/// Shaft speeds beyond this magnitude are malformed, rpm: 10⁵, above any marine shaft.
const MAX_RPM: f64 = 1e5;

fn thruster_number(s: &'static str, f: &Fields) -> Result<u8, NmeaError> {
    let v = f.get(0);
    match v.parse::<u8>() {
        Ok(n) if (1..=99).contains(&n) && v.bytes().all(|b| b.is_ascii_digit()) => Ok(n),
        _ => Err(bad(s, 0, "thruster number", v)),
    }
}

fn rpm(s: &'static str, f: &Fields, i: usize) -> Result<Option<(f64, RpmMode)>, NmeaError> {
    let value = opt_f64(s, f, i, "rpm")?;
    let mode = match f.get(i + 1) {
        "P" => Some(RpmMode::Percent),
        "R" => Some(RpmMode::Rpm),
        "V" | "" => None,
        m => return Err(bad(s, i + 1, "rpm mode", m)),
    };
    match (value, mode) {
        (Some(v), Some(RpmMode::Percent)) if v.abs() > MAX_PERCENT => {
            Err(bad(s, i, "rpm", f.get(i)))
        }
        (Some(v), Some(RpmMode::Rpm)) if v.abs() > MAX_RPM => Err(bad(s, i, "rpm", f.get(i))),
        (Some(v), Some(m)) => Ok(Some((v, m))),
        // A value with no unit cannot be acted on; neither can a unit with no value.
        (Some(_), None) if f.get(i + 1).is_empty() => Err(bad(s, i + 1, "rpm mode", "")),
        _ => Ok(None),
    }
}

fn pitch(s: &'static str, f: &Fields, i: usize) -> Result<Option<(f64, PitchMode)>, NmeaError> {
    let value = opt_f64(s, f, i, "pitch")?;
    let mode = match f.get(i + 1) {
        "P" => Some(PitchMode::Percent),
        "D" => Some(PitchMode::Degrees),
        "V" | "" => None,
        m => return Err(bad(s, i + 1, "pitch mode", m)),
    };
    Ok(value.zip(mode))
}

fn azimuth(s: &'static str, f: &Fields, i: usize) -> Result<Option<f64>, NmeaError> {
    match opt_f64(s, f, i, "azimuth")? {
        Some(a) if !(0.0..360.0).contains(&a) => Err(bad(s, i, "azimuth", f.get(i))),
        a => Ok(a),
    }
}

/// TRC's fields after the address.
pub(super) fn parse_trc(f: &Fields) -> Result<Trc, NmeaError> {
    const S: &str = "TRC";
    f.need(S, 8)?;
    let location = match f.get(6) {
        "" => None,
        l @ ("B" | "P" | "S" | "C" | "E" | "W") => l.chars().next(),
        l => return Err(bad(S, 6, "operating location", l)),
    };
    let status = match f.get(7) {
        "C" => TrcStatus::Command,
        "R" => TrcStatus::Report,
        st => return Err(bad(S, 7, "status", st)),
    };
    Ok(Trc {
        thruster: thruster_number(S, f)?,
        rpm: rpm(S, f, 1)?,
        pitch: pitch(S, f, 3)?,
        azimuth_deg: azimuth(S, f, 5)?,
        location,
        status,
    })
}

/// TRD's fields after the address.
pub(super) fn parse_trd(f: &Fields) -> Result<Trd, NmeaError> {
    const S: &str = "TRD";
    f.need(S, 6)?;
    Ok(Trd {
        thruster: thruster_number(S, f)?,
        rpm: rpm(S, f, 1)?,
        pitch: pitch(S, f, 3)?,
        azimuth_deg: azimuth(S, f, 5)?,
    })
}

fn push_rpm(body: &mut String, rpm: Option<(f64, RpmMode)>) {
    match rpm {
        // 0.1 % of full speed, 1 rpm: finer than any drive takes a demand.
        Some((v, RpmMode::Percent)) => {
            let _ = write!(body, ",{v:.1},P");
        }
        Some((v, RpmMode::Rpm)) => {
            let _ = write!(body, ",{v:.0},R");
        }
        None => body.push_str(",,V"),
    }
}

fn push_pitch(body: &mut String, pitch: Option<(f64, PitchMode)>) {
    match pitch {
        Some((v, PitchMode::Percent)) => {
            let _ = write!(body, ",{v:.1},P");
        }
        Some((v, PitchMode::Degrees)) => {
            let _ = write!(body, ",{v:.1},D");
        }
        None => body.push_str(",,V"),
    }
}

fn push_azimuth(body: &mut String, azimuth_deg: Option<f64>) {
    if let Some(a) = azimuth_deg {
        // 0.1°, as "0–359.9" gives it; 359.96 rounds to 0.0, not to 360.0.
        let a = (a.rem_euclid(360.0) * 10.0).round() / 10.0;
        let a = if a >= 360.0 { 0.0 } else { a };
        let _ = write!(body, ",{a:.1}");
    } else {
        body.push(',');
    }
}

/// `$--TRC,…`, checksummed and CRLF-ended; values out of range are clamped to it (percent
/// to ±100, the azimuth wrapped to 0–359.9).
pub fn write_trc(talker: &str, trc: &Trc) -> String {
    let mut body = format!("{talker}TRC,{}", trc.thruster.clamp(1, 99));
    push_rpm(
        &mut body,
        trc.rpm.map(|(v, m)| match m {
            RpmMode::Percent => (v.clamp(-MAX_PERCENT, MAX_PERCENT), m),
            RpmMode::Rpm => (v.clamp(-MAX_RPM, MAX_RPM), m),
        }),
    );
    push_pitch(&mut body, trc.pitch);
    push_azimuth(&mut body, trc.azimuth_deg);
    body.push(',');
    if let Some(l) = trc.location {
        body.push(l);
    }
    body.push_str(match trc.status {
        TrcStatus::Command => ",C",
        TrcStatus::Report => ",R",
    });
    sentence(&body)
}

/// `$--TRD,…`, checksummed and CRLF-ended.
pub fn write_trd(talker: &str, trd: &Trd) -> String {
    let mut body = format!("{talker}TRD,{}", trd.thruster.clamp(1, 99));
    push_rpm(&mut body, trd.rpm);
    push_pitch(&mut body, trd.pitch);
    push_azimuth(&mut body, trd.azimuth_deg);
    sentence(&body)
}

#[cfg(test)]
mod tests {
    use super::super::{Sentence, parse_sentence};
    use super::*;

    fn trc(line: &str) -> Result<Trc, NmeaError> {
        match parse_sentence(line.trim_end().as_bytes())? {
            Sentence::Trc { trc, .. } => Ok(trc),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn a_demand_round_trips_with_every_field() {
        let d = Trc {
            thruster: 2,
            rpm: Some((-42.5, RpmMode::Percent)),
            pitch: None,
            azimuth_deg: Some(359.9),
            location: Some('B'),
            status: TrcStatus::Command,
        };
        let line = write_trc("DP", &d);
        assert_eq!(line, sentence("DPTRC,2,-42.5,P,,V,359.9,B,C"));
        assert_eq!(trc(&line).unwrap(), d);
        let r = Trd {
            thruster: 3,
            rpm: Some((1200.0, RpmMode::Rpm)),
            pitch: Some((12.5, PitchMode::Degrees)),
            azimuth_deg: Some(0.0),
        };
        let line = write_trd("TH", &r);
        match parse_sentence(line.trim_end().as_bytes()).unwrap() {
            Sentence::Trd { talker, trd } => assert_eq!((talker, trd), ("TH", r)),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn an_azimuth_of_359_96_is_written_as_0_and_demands_are_clamped() {
        let d = Trc {
            thruster: 1,
            rpm: Some((150.0, RpmMode::Percent)),
            pitch: None,
            azimuth_deg: Some(359.96),
            location: None,
            status: TrcStatus::Command,
        };
        assert_eq!(write_trc("DP", &d), sentence("DPTRC,1,100.0,P,,V,0.0,,C"));
    }

    #[test]
    fn malformed_fields_are_named() {
        for (body, field) in [
            ("DPTRC,0,10.0,P,,V,90.0,B,C", "thruster number"),
            ("DPTRC,100,10.0,P,,V,90.0,B,C", "thruster number"),
            ("DPTRC,1,101.0,P,,V,90.0,B,C", "rpm"),
            ("DPTRC,1,10.0,X,,V,90.0,B,C", "rpm mode"),
            ("DPTRC,1,10.0,,,V,90.0,B,C", "rpm mode"),
            ("DPTRC,1,10.0,P,,V,360.0,B,C", "azimuth"),
            ("DPTRC,1,10.0,P,,V,-1.0,B,C", "azimuth"),
            ("DPTRC,1,10.0,P,,V,nan,B,C", "azimuth"),
            ("DPTRC,1,10.0,P,,V,90.0,Q,C", "operating location"),
            ("DPTRC,1,10.0,P,,V,90.0,B,X", "status"),
            ("DPTRC,1,10.0,P,5,Z,90.0,B,C", "pitch mode"),
        ] {
            match trc(&sentence(body)) {
                Err(NmeaError::BadField { name, .. }) => assert_eq!(name, field, "{body}"),
                other => panic!("{body}: {other:?}"),
            }
        }
        assert!(matches!(
            trc(&sentence("DPTRC,1,10.0,P,,V,90.0")),
            Err(NmeaError::TooFewFields { needed: 8, .. })
        ));
        // Invalid (V) values are there but not to be used.
        let t = trc(&sentence("DPTRC,1,55.0,V,,V,90.0,B,R")).unwrap();
        assert_eq!((t.rpm, t.status), (None, TrcStatus::Report));
    }
}
