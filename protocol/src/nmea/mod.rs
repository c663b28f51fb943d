//! NMEA 0183: line framing, checksums, parsing of GGA, RMC, HDT and THS from any talker and of
//! Trimble's `$PTNL,AVR` (HDG and HDM recognised as magnetic), a wind sensor's MWV, the thruster sentences TRC and
//! TRD ([`thruster`]), the alarm sentence ALR ([`alert`]), and fixed-precision writing.
//!
//! Written here rather than taken from the `nmea` crate: that crate has no THS, caps sentences
//! at 102 characters rather than the standard's 82, and keeps no count of why a sentence was
//! refused; and the writer has to be hand-made anyway (fixed decimals for centimetres within
//! 82 characters). The parser borrows, allocates nothing, and never panics on any input.

pub mod alert;
mod framer;
mod parse;
pub mod thruster;
mod write;

pub use framer::{LineFramer, MAX_LINE_BYTES};
pub use parse::{
    Avr, Date, Gga, Heading, Mwv, NmeaError, Rmc, Sentence, TimeOfDay, parse_sentence,
    parse_sentence_with_limit,
};
pub use write::field;
pub use write::{
    GgaFields, RmcFields, format_lat, format_lon, format_time, push_heading, rewrite_fields,
    rewrite_fields_into, sentence, write_gga, write_hdt, write_mwv, write_rmc, write_ths,
};

#[cfg(test)]
mod tests {
    use super::DayClock;

    #[test]
    fn midnight_is_the_next_day_and_small_steps_back_are_not() {
        let mut c = DayClock::default();
        assert_eq!(c.unwrap(86_399.8), 86_399.8);
        assert_eq!(c.unwrap(0.0), 86_400.0);
        assert_eq!(c.unwrap(0.2), 86_400.2);
        assert_eq!(
            c.unwrap(0.0),
            86_400.0,
            "a step back of 0.2 s stays on the same day"
        );
    }
}

/// The standard's limit: 82 characters from `$` to the line feed, CRLF included. Every
/// sentence limit in the rig is counted this way (the controller's `max_sentence_chars` too).
pub const MAX_SENTENCE_CHARS: usize = 82;

/// The longest sentence real receivers are taken at, CRLF included: gpsd's `NMEA_MAX` (102),
/// which the `nmea` crate keeps too. Septentrio, u-blox F9P in high-precision mode, Trimble and
/// SkyTraq RTK receivers write 86–94-character GGAs; MediaTek DGPS modules 83–84.
pub const MAX_RECEIVER_SENTENCE_CHARS: usize = 102;

/// Turns successive UTC times of day into one continuous time, since GGA carries no date: a
/// step back of more than 12 h is taken as the next day.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct DayClock {
    day_offset_s: f64,
    last_s: Option<f64>,
}

impl DayClock {
    /// The continuous time (s, from the first day's midnight) of a time of day.
    pub fn unwrap(&mut self, time_of_day_s: f64) -> f64 {
        let mut t = time_of_day_s + self.day_offset_s;
        if let Some(last) = self.last_s
            && t < last - 43_200.0
        {
            self.day_offset_s += 86_400.0;
            t += 86_400.0;
        }
        self.last_s = Some(t);
        t
    }

    /// What [`DayClock::unwrap`] would return, without taking the time in: for judging a
    /// sentence before believing it.
    pub fn peek(&self, time_of_day_s: f64) -> f64 {
        let mut c = *self;
        c.unwrap(time_of_day_s)
    }

    /// The last time returned.
    pub fn last(&self) -> Option<f64> {
        self.last_s
    }
}

/// XOR of the bytes between `$` (or `!`) and `*`.
pub fn checksum(body: &[u8]) -> u8 {
    body.iter().fold(0, |a, b| a ^ b)
}
