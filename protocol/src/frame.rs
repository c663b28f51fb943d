//! The jet-command frame: thrust (N) and azimuth (rad) for jets A, B, C, the fix it answers,
//! and flags. Wire format: postcard(frame) ‖ CRC-32 (ISO-HDLC, little-endian) of those bytes,
//! COBS-encoded and terminated by 0x00 — so one frame is one UDP datagram or a run of serial
//! bytes alike, and a decoder resynchronises on the next 0x00 after garbage. COBS alone does
//! not catch a flipped byte; the CRC does. The first field is a layout version.
//!
//! Version 2 is the authenticated frame, for a shared key ([`FrameKey`]): postcard(frame) ‖
//! tag ‖ CRC-32, the tag the first 16 bytes of HMAC-SHA-256(key, postcard(frame)). HMAC-SHA-256
//! rather than a keyed BLAKE3: it is the standard one (RFC 2104, FIPS 198-1) that a jet
//! controller's firmware already has (mbedTLS, OpenSSL, wolfSSL); at 5 frames a second its
//! cost (≈ 1 µs) is nothing, so BLAKE3's speed buys nothing here. 128 bits of tag are what NIST
//! SP 800-107 allows for truncation and leave a forger 2⁻¹²⁸ a try; the sequence number and
//! fix time it covers make a replayed frame stale.

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Layout version written in every frame without a key.
pub const FRAME_VERSION: u8 = 1;
/// Layout version of the authenticated frame (with a [`FrameKey`]).
pub const FRAME_VERSION_KEYED: u8 = 2;
/// Bytes of the truncated HMAC-SHA-256 tag of a version-2 frame.
pub const TAG_BYTES: usize = 16;
/// The shortest key taken, bytes: 128 bits, the tag's strength.
pub const MIN_KEY_BYTES: usize = 16;

type HmacSha256 = hmac::Hmac<sha2::Sha256>;

/// The key the controller and the plant (or a real jet controller) share. Its bytes are never
/// printed.
#[derive(Clone, PartialEq, Eq)]
pub struct FrameKey(Vec<u8>);

impl std::fmt::Debug for FrameKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "FrameKey({} bytes)", self.0.len())
    }
}

impl FrameKey {
    /// A key from a key file's contents: its bytes, a trailing line end dropped, at least
    /// [`MIN_KEY_BYTES`] (e.g. `head -c 32 /dev/urandom > jets.key`).
    pub fn from_file_bytes(bytes: &[u8]) -> Result<Self, FrameError> {
        let mut b = bytes;
        while let [rest @ .., b'\n' | b'\r'] = b {
            b = rest;
        }
        if b.len() < MIN_KEY_BYTES {
            return Err(FrameError::Key(b.len()));
        }
        Ok(Self(b.to_vec()))
    }

    fn mac(&self) -> HmacSha256 {
        use hmac::Mac;
        // HMAC takes a key of any length; this cannot fail.
        <HmacSha256 as Mac>::new_from_slice(&self.0).expect("HMAC accepts any key length")
    }
}
/// Largest encoded frame, delimiter included (a frame is ~70 bytes).
pub const MAX_FRAME_BYTES: usize = 128;

const CRC: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);

/// Flag bit: the controller is in its safe state (no valid fix), the thrusts are idle.
pub const FLAG_SAFE_STATE: u8 = 1;
/// Flag bit: the demand exceeded the jets and was scaled down.
pub const FLAG_SATURATED: u8 = 2;

/// One jet command, controller → plant (or jet controller): the thrust and azimuth demand of
/// each jet, f and φ of (24), and which fix it answers (how the plant pairs a command with
/// its fix in lockstep).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct JetCommandFrame {
    /// Layout version, the first byte on the wire: [`FRAME_VERSION`], or [`FRAME_VERSION_KEYED`]
    /// for a frame sent with a key.
    pub version: u8,
    /// The controller's frame counter.
    pub seq: u32,
    /// UTC time of day of the position fix this frame answers, ms since midnight.
    pub fix_time_ms: u32,
    /// Bit set of [`FLAG_SAFE_STATE`] and [`FLAG_SATURATED`]; other bits are unassigned.
    pub flags: u8,
    /// Demanded thrust f_i,des of (24) per jet, order A, B, C, N: a magnitude, ≥ 0 (a diesel
    /// jet cannot reverse; the azimuth turns the thrust instead, §1.4).
    pub thrust_n: [f64; 3],
    /// Demanded azimuth φ_i,des of (24) per jet, order A, B, C, rad: a jet at φ pushes
    /// (f sin φ, −f cos φ) in {B} (7c), so φ = 0 pushes along −y_b.
    pub azimuth_rad: [f64; 3],
}

/// Why a block of bytes is not a jet-command frame (normal traffic on a noisy line: count it,
/// do not stop).
#[derive(Debug, Clone, PartialEq, Error)]
pub enum FrameError {
    /// The block (or the bytes before a 0x00) exceeds [`MAX_FRAME_BYTES`].
    #[error("frame longer than {MAX_FRAME_BYTES} bytes")]
    TooLong,
    /// The block is not valid COBS.
    #[error("COBS decoding failed")]
    Cobs,
    /// The decoded block (its length in bytes given) cannot hold a layout byte and the CRC-32,
    /// or a version-2 tag.
    #[error("frame too short for its CRC ({0} bytes)")]
    TooShort(usize),
    /// The CRC-32 over the payload does not match the one sent: a corrupted byte.
    #[error("CRC mismatch: computed {computed:08x}, found {found:08x}")]
    Crc {
        /// CRC-32 (ISO-HDLC) computed over the received payload.
        computed: u32,
        /// CRC-32 found in the frame's last four bytes (little-endian).
        found: u32,
    },
    /// The payload is not a postcard [`JetCommandFrame`], or has bytes left after one.
    #[error("unknown frame layout: {0}")]
    Layout(String),
    /// The layout byte is neither [`FRAME_VERSION`] nor [`FRAME_VERSION_KEYED`].
    #[error("unknown frame version {0} (this build reads {FRAME_VERSION})")]
    Version(u8),
    /// A thrust or azimuth is NaN or infinite.
    #[error("non-finite value in a command frame")]
    NonFinite,
    /// The frame's authentication does not fit the decoder's key: a wrong or forged tag, or a
    /// frame of the other version (keyed where no key is set, or unkeyed where one is).
    #[error("frame authentication: {0}")]
    Auth(&'static str),
    /// A frame key file holds fewer than [`MIN_KEY_BYTES`] bytes (the count given, line end
    /// dropped).
    #[error("a frame key needs at least {MIN_KEY_BYTES} bytes, got {0}")]
    Key(usize),
}

impl JetCommandFrame {
    /// Appends the encoded frame (with its 0x00 delimiter) to `out`.
    pub fn encode_into(&self, out: &mut Vec<u8>) {
        self.encode_keyed_into(None, out);
    }

    /// Appends the frame as version 1, or with a key as version 2 (tagged; its `version` field
    /// is written as 2 whatever it says).
    pub fn encode_keyed_into(&self, key: Option<&FrameKey>, out: &mut Vec<u8>) {
        let mut raw = [0u8; MAX_FRAME_BYTES];
        let frame = JetCommandFrame {
            version: if key.is_some() {
                FRAME_VERSION_KEYED
            } else {
                self.version
            },
            ..*self
        };
        // A frame of fixed-size fields always fits; postcard errors only on a full buffer.
        let mut used = postcard::to_slice(&frame, &mut raw)
            .map(|s| s.len())
            .unwrap_or(0);
        if let Some(k) = key {
            use hmac::Mac;
            let mut m = k.mac();
            m.update(&raw[..used]);
            let tag = m.finalize().into_bytes();
            raw[used..used + TAG_BYTES].copy_from_slice(&tag[..TAG_BYTES]);
            used += TAG_BYTES;
        }
        let crc = CRC.checksum(&raw[..used]).to_le_bytes();
        raw[used..used + 4].copy_from_slice(&crc);
        let start = out.len();
        out.resize(start + cobs::max_encoding_length(used + 4), 0);
        let n = cobs::encode(&raw[..used + 4], &mut out[start..]);
        out.truncate(start + n);
        out.push(0);
    }

    /// The encoded frame as a new vector, its 0x00 delimiter included; as
    /// [`Self::encode_into`].
    pub fn encode(&self) -> Vec<u8> {
        let mut v = Vec::with_capacity(80);
        self.encode_into(&mut v);
        v
    }

    /// Decodes one COBS block (without its 0x00 delimiter), version 1 only.
    pub fn decode_block(block: &[u8]) -> Result<Self, FrameError> {
        Self::decode_block_keyed(block, None)
    }

    /// Decodes one block: version 1 without a key; with one, version 2 only, its tag checked
    /// (in constant time) before anything of it is used.
    pub fn decode_block_keyed(block: &[u8], key: Option<&FrameKey>) -> Result<Self, FrameError> {
        if block.len() > MAX_FRAME_BYTES {
            return Err(FrameError::TooLong);
        }
        let mut raw = [0u8; MAX_FRAME_BYTES];
        let n = cobs::decode(block, &mut raw)
            .map_err(|_| FrameError::Cobs)?
            .frame_size();
        if n < 5 {
            return Err(FrameError::TooShort(n));
        }
        let (payload, crc) = raw[..n].split_at(n - 4);
        let found = u32::from_le_bytes([crc[0], crc[1], crc[2], crc[3]]);
        let computed = CRC.checksum(payload);
        if computed != found {
            return Err(FrameError::Crc { computed, found });
        }
        let payload = match (payload[0], key) {
            (FRAME_VERSION, None) => payload,
            (FRAME_VERSION_KEYED, Some(k)) => {
                use hmac::Mac;
                if payload.len() < TAG_BYTES + 1 {
                    return Err(FrameError::TooShort(n));
                }
                let (body, tag) = payload.split_at(payload.len() - TAG_BYTES);
                let mut m = k.mac();
                m.update(body);
                m.verify_truncated_left(tag)
                    .map_err(|_| FrameError::Auth("wrong tag (another key, or forged)"))?;
                body
            }
            (FRAME_VERSION, Some(_)) => {
                return Err(FrameError::Auth(
                    "an unauthenticated frame where a key is set",
                ));
            }
            (FRAME_VERSION_KEYED, None) => {
                return Err(FrameError::Auth(
                    "an authenticated frame, and no key to check it",
                ));
            }
            (v, _) => return Err(FrameError::Version(v)),
        };
        let (frame, rest): (Self, &[u8]) =
            postcard::take_from_bytes(payload).map_err(|e| FrameError::Layout(e.to_string()))?;
        if !rest.is_empty() {
            return Err(FrameError::Layout(format!("{} trailing bytes", rest.len())));
        }
        if frame
            .thrust_n
            .iter()
            .chain(&frame.azimuth_rad)
            .any(|v| !v.is_finite())
        {
            return Err(FrameError::NonFinite);
        }
        Ok(frame)
    }
}

/// Accumulates bytes and yields a result per 0x00-delimited block; bounded memory. On a byte
/// stream (serial) it resynchronises at the next 0x00 after garbage; on datagrams use
/// [`FrameDecoder::push_datagram`], which keeps nothing from one datagram to the next.
#[derive(Debug, Default)]
pub struct FrameDecoder {
    buf: Vec<u8>,
    overflow: bool,
    key: Option<FrameKey>,
    /// Bytes thrown away without making a frame: an overlong block's, or a datagram's tail
    /// with no 0x00 after it.
    pub skipped_bytes: u64,
}

impl FrameDecoder {
    /// An empty decoder without a key: takes version-1 frames only.
    pub fn new() -> Self {
        Self {
            buf: Vec::with_capacity(MAX_FRAME_BYTES),
            overflow: false,
            key: None,
            skipped_bytes: 0,
        }
    }

    /// A decoder that takes only version-2 frames under `key` (with `None`, as [`Self::new`]).
    pub fn with_key(key: Option<FrameKey>) -> Self {
        Self { key, ..Self::new() }
    }

    /// Feeds bytes of a stream (serial, TCP) and calls `on_frame` once per 0x00-terminated block
    /// (empty blocks are skipped). A block longer than [`MAX_FRAME_BYTES`] gives
    /// [`FrameError::TooLong`] at its 0x00; bytes of an unfinished block are kept for the next
    /// call.
    pub fn push(
        &mut self,
        bytes: &[u8],
        mut on_frame: impl FnMut(Result<JetCommandFrame, FrameError>),
    ) {
        for &b in bytes {
            if b == 0 {
                if self.overflow {
                    on_frame(Err(FrameError::TooLong));
                } else if !self.buf.is_empty() {
                    on_frame(JetCommandFrame::decode_block_keyed(
                        &self.buf,
                        self.key.as_ref(),
                    ));
                }
                self.buf.clear();
                self.overflow = false;
            } else if self.buf.len() < MAX_FRAME_BYTES {
                self.buf.push(b);
            } else {
                self.overflow = true;
                self.skipped_bytes += 1;
            }
        }
    }

    /// Decodes one datagram on its own: a datagram is whole frames or garbage, so a byte sent
    /// before it (a poisoning one-byte datagram) cannot spoil the next real frame. Returns
    /// whether the datagram ended with an unterminated tail (counted in `skipped_bytes`).
    pub fn push_datagram(
        &mut self,
        datagram: &[u8],
        on_frame: impl FnMut(Result<JetCommandFrame, FrameError>),
    ) -> bool {
        self.discard();
        self.push(datagram, on_frame);
        let tail = !self.buf.is_empty() || self.overflow;
        self.discard();
        tail
    }

    fn discard(&mut self) {
        self.skipped_bytes += self.buf.len() as u64;
        self.buf.clear();
        self.overflow = false;
    }

    /// Bytes held of a block whose 0x00 has not arrived yet (at most [`MAX_FRAME_BYTES`]).
    pub fn pending(&self) -> usize {
        self.buf.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame() -> JetCommandFrame {
        JetCommandFrame {
            version: FRAME_VERSION,
            seq: 7,
            fix_time_ms: 45_296_200,
            flags: FLAG_SATURATED,
            thrust_n: [1250.0, 20_000.0, 3456.5],
            azimuth_rad: [0.0, -3.1, 1.2],
        }
    }

    #[test]
    fn round_trip_and_one_zero_at_the_end() {
        let f = frame();
        let bytes = f.encode();
        assert_eq!(bytes.iter().filter(|&&b| b == 0).count(), 1);
        assert_eq!(*bytes.last().unwrap(), 0);
        assert!(bytes.len() <= MAX_FRAME_BYTES);
        assert_eq!(
            JetCommandFrame::decode_block(&bytes[..bytes.len() - 1]),
            Ok(f)
        );
    }

    #[test]
    fn every_single_byte_flip_is_refused() {
        let bytes = frame().encode();
        for i in 0..bytes.len() - 1 {
            for bit in 0..8 {
                let mut b = bytes.clone();
                b[i] ^= 1 << bit;
                let mut got = vec![];
                FrameDecoder::new().push(&b, |r| got.push(r));
                assert!(
                    got.iter().all(|r| r.is_err()),
                    "flip of bit {bit} in byte {i} accepted: {got:?}"
                );
            }
        }
    }

    #[test]
    fn nan_and_wrong_version_are_refused() {
        let mut f = frame();
        f.thrust_n[1] = f64::NAN;
        let b = f.encode();
        assert_eq!(
            JetCommandFrame::decode_block(&b[..b.len() - 1]),
            Err(FrameError::NonFinite)
        );
        let mut f = frame();
        f.version = 9;
        let b = f.encode();
        assert_eq!(
            JetCommandFrame::decode_block(&b[..b.len() - 1]),
            Err(FrameError::Version(9))
        );
    }

    #[test]
    fn decoder_resyncs_after_garbage_and_stays_bounded() {
        let mut d = FrameDecoder::new();
        let mut got = vec![];
        d.push(&[0x55; 1000], |r| got.push(r));
        assert!(d.pending() <= MAX_FRAME_BYTES);
        d.push(&[0], |r| got.push(r));
        d.push(&frame().encode(), |r| got.push(r));
        assert_eq!(got.len(), 2);
        assert_eq!(got[0], Err(FrameError::TooLong));
        assert_eq!(got[1], Ok(frame()));
    }

    #[test]
    fn a_poison_datagram_spoils_the_next_frame_on_a_stream_but_not_as_datagrams() {
        let real = frame().encode();
        let mut stream = FrameDecoder::new();
        let mut got = vec![];
        stream.push(&[0x01], |r| got.push(r));
        stream.push(&real, |r| got.push(r));
        assert!(
            matches!(got[..], [Err(_)]),
            "a stream joins the byte to the frame"
        );
        let mut dgrams = FrameDecoder::new();
        let mut got = vec![];
        assert!(
            dgrams.push_datagram(&[0x01], |r| got.push(r)),
            "an unterminated tail"
        );
        assert!(!dgrams.push_datagram(&real, |r| got.push(r)));
        assert_eq!(got, vec![Ok(frame())]);
        assert_eq!(dgrams.skipped_bytes, 1);
    }

    #[test]
    fn keyed_frames_authenticate_and_nothing_else_passes_a_keyed_decoder() {
        let k = FrameKey::from_file_bytes(b"0123456789abcdef0123456789abcdef\n").unwrap();
        let other = FrameKey::from_file_bytes(b"another key of sixteen+ bytes").unwrap();
        assert!(FrameKey::from_file_bytes(b"short\n").is_err());
        assert_eq!(
            format!("{k:?}"),
            "FrameKey(32 bytes)",
            "a key is never printed"
        );
        let mut keyed = vec![];
        frame().encode_keyed_into(Some(&k), &mut keyed);
        assert!(keyed.len() <= MAX_FRAME_BYTES && keyed.len() > frame().encode().len());
        let block = &keyed[..keyed.len() - 1];
        let back = JetCommandFrame::decode_block_keyed(block, Some(&k)).unwrap();
        assert_eq!(
            back,
            JetCommandFrame {
                version: FRAME_VERSION_KEYED,
                ..frame()
            }
        );
        for (bytes, key) in [
            (block, Some(&other)),
            (block, None),
            (&frame().encode()[..frame().encode().len() - 1], Some(&k)),
        ] {
            assert!(
                matches!(
                    JetCommandFrame::decode_block_keyed(bytes, key),
                    Err(FrameError::Auth(_))
                ),
                "{key:?}"
            );
        }
        let mut d = FrameDecoder::with_key(Some(k));
        let mut got = vec![];
        d.push(&keyed, |r| got.push(r));
        d.push(&frame().encode(), |r| got.push(r));
        assert!(got[0].is_ok() && matches!(got[1], Err(FrameError::Auth(_))));
    }
}
