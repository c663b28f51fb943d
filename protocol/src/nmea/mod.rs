//! NMEA 0183: line framing, checksums, parsing of GGA, RMC, HDT and THS from any talker, and
//! fixed-precision writing.
//!
//! Written here rather than taken from the `nmea` crate: that crate has no THS, caps sentences
//! at 102 characters rather than the standard's 82, and keeps no count of why a sentence was
//! refused; and the writer has to be hand-made anyway (fixed decimals for centimetres within
//! 82 characters). The parser borrows, allocates nothing, and never panics on any input.

mod framer;
mod parse;
mod write;

pub use framer::{LineFramer, MAX_LINE_BYTES};
pub use parse::{
    Date, Gga, Heading, NmeaError, Rmc, Sentence, TimeOfDay, parse_sentence,
    parse_sentence_with_limit,
};
pub use write::{
    GgaFields, RmcFields, format_lat, format_lon, sentence, write_gga, write_hdt, write_rmc,
    write_ths,
};

/// The standard's limit: 82 characters from `$` to the line feed, so 80 before CRLF.
pub const MAX_SENTENCE_CHARS: usize = 80;

/// XOR of the bytes between `$` (or `!`) and `*`.
pub fn checksum(body: &[u8]) -> u8 {
    body.iter().fold(0, |a, b| a ^ b)
}
