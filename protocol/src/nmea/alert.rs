//! IEC 61162-1 ALR, "set alarm state": one alarm's condition and acknowledgement, as an alarm
//! source (here the DP controller) reports it to a bridge's alarm panel or alert management.
//!
//! ```text
//! $--ALR,hhmmss.ss,xxx,A,A,c--c*hh   time of the condition's last change (UTC, or empty),
//!                                    alarm number at the source (000–999), condition
//!                                    (A threshold exceeded, V not), acknowledge state
//!                                    (A acknowledged, V unacknowledged), description text
//! ```
//!
//! ALR rather than bridge alert management's ALF/ALC/ACN (IEC 61924-2, IEC 62923): ALR is the
//! one alert sentence every IEC 61162-1 listener reads (alarm panels, VDRs, BNWAS, the
//! integrated bridges that predate BAM all take it), it is one self-contained sentence per
//! alarm (ALF needs two sentences an alert, a revision counter and instance numbers kept
//! consistent with ALC's cyclic list, and only pays off with ACN acknowledgements coming
//! back, which the rig has no operator to give). A BAM system takes ALR through its legacy
//! interface. ALF can be added beside it here when a console that speaks BAM is on the rig.
//!
//! The text field is at most what fits 82 characters; characters IEC 61162-1 reserves
//! (`$ * , ! \ ^ ~`) and anything outside printable ASCII are written as spaces.

use super::MAX_SENTENCE_CHARS;
use super::NmeaError;
use super::parse::{Fields, TimeOfDay, bad, time_of_day};
use super::write::{format_time, sentence};

/// One ALR: an alarm's state at the source.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Alr<'a> {
    /// When the condition last changed, UTC time of day; None when the source has no time
    /// (an empty field, as the standard allows).
    pub time: Option<TimeOfDay>,
    /// The alarm's number at its source, 0–999 (written with three digits).
    pub alarm: u16,
    /// `A`: the threshold is exceeded (the alarm is active); `V`: it is not.
    pub active: bool,
    /// `A`: acknowledged; `V`: not.
    pub acknowledged: bool,
    /// The alarm's description.
    pub text: &'a str,
}

/// The largest alarm number the three-digit field holds.
pub const MAX_ALARM_NUMBER: u16 = 999;

fn flag(s: &'static str, f: &Fields, i: usize, name: &'static str) -> Result<bool, NmeaError> {
    match f.get(i) {
        "A" => Ok(true),
        "V" => Ok(false),
        v => Err(bad(s, i, name, v)),
    }
}

/// ALR's fields after the address.
pub(super) fn parse_alr<'a>(f: &Fields<'a>) -> Result<Alr<'a>, NmeaError> {
    const S: &str = "ALR";
    f.need(S, 5)?;
    let n = f.get(1);
    let alarm = match n.parse::<u16>() {
        Ok(a)
            if a <= MAX_ALARM_NUMBER && !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()) =>
        {
            a
        }
        _ => return Err(bad(S, 1, "alarm number", n)),
    };
    Ok(Alr {
        time: time_of_day(S, f, 0)?,
        alarm,
        active: flag(S, f, 2, "alarm condition")?,
        acknowledged: flag(S, f, 3, "acknowledge state")?,
        text: f.get(4),
    })
}

/// `$--ALR,…`, checksummed and CRLF-ended, within 82 characters: the alarm number is clamped
/// to 999, reserved characters in the text become spaces, and the text is cut to fit.
pub fn write_alr(talker: &str, alr: &Alr) -> String {
    let time = alr.time.map(format_time).unwrap_or_default();
    let flag = |b: bool| if b { 'A' } else { 'V' };
    let mut body = format!(
        "{talker}ALR,{time},{:03},{},{},",
        alr.alarm.min(MAX_ALARM_NUMBER),
        flag(alr.active),
        flag(alr.acknowledged)
    );
    // `$`, the body, `*hh` and CRLF.
    let room = MAX_SENTENCE_CHARS.saturating_sub(body.len() + 6);
    body.extend(alr.text.chars().take(room).map(|c| match c {
        '$' | '*' | ',' | '!' | '\\' | '^' | '~' => ' ',
        c if (' '..='}').contains(&c) => c,
        _ => ' ',
    }));
    sentence(&body)
}

#[cfg(test)]
mod tests {
    use super::super::{Sentence, parse_sentence};
    use super::*;

    fn alr(line: &str) -> Result<(String, Alr<'_>), NmeaError> {
        match parse_sentence(line.trim_end().as_bytes())? {
            Sentence::Alr { talker, alr } => Ok((talker.to_string(), alr)),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn an_alarm_round_trips_and_reads_as_the_standard_lays_it_out() {
        let a = Alr {
            time: Some(TimeOfDay(43_262.5)),
            alarm: 11,
            active: true,
            acknowledged: false,
            text: "DP position alarm: 5.3 m from target",
        };
        let line = write_alr("DP", &a);
        assert_eq!(
            line,
            sentence("DPALR,120102.50,011,A,V,DP position alarm: 5.3 m from target")
        );
        let (talker, back) = alr(&line).unwrap();
        assert_eq!((talker.as_str(), back), ("DP", a));
        // No time: the field is empty, and read back as none.
        let quiet = Alr {
            time: None,
            active: false,
            ..a
        };
        let line = write_alr("DP", &quiet);
        assert!(line.starts_with("$DPALR,,011,V,V,"), "{line}");
        assert_eq!(alr(&line).unwrap().1, quiet);
    }

    #[test]
    fn the_text_is_cut_to_82_characters_and_reserved_characters_are_spaces() {
        let long = "x".repeat(200);
        let a = Alr {
            time: Some(TimeOfDay(0.0)),
            alarm: 1234,
            active: true,
            acknowledged: true,
            text: &long,
        };
        let line = write_alr("DP", &a);
        assert_eq!(line.len(), MAX_SENTENCE_CHARS, "{line}");
        let (_, back) = alr(&line).unwrap();
        assert_eq!(back.alarm, 999, "clamped to three digits");
        let odd = Alr {
            text: "a,b*c$d!e\\f^g~h\u{e9}",
            ..a
        };
        let line = write_alr("DP", &odd);
        assert_eq!(alr(&line).unwrap().1.text, "a b c d e f g h ");
    }

    #[test]
    fn malformed_fields_are_named() {
        for (body, field) in [
            ("DPALR,120000.00,,A,V,x", "alarm number"),
            ("DPALR,120000.00,1000,A,V,x", "alarm number"),
            ("DPALR,120000.00,-01,A,V,x", "alarm number"),
            ("DPALR,120000.00,001,X,V,x", "alarm condition"),
            ("DPALR,120000.00,001,A,,x", "acknowledge state"),
            ("DPALR,250000.00,001,A,V,x", "time"),
        ] {
            match alr(&sentence(body)) {
                Err(NmeaError::BadField { name, .. }) => assert_eq!(name, field, "{body}"),
                other => panic!("{body}: {other:?}"),
            }
        }
        assert!(matches!(
            alr(&sentence("DPALR,120000.00,001,A")),
            Err(NmeaError::TooFewFields { needed: 5, .. })
        ));
    }
}
