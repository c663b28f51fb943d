//! Jet commands in: frames from `protocol` decoded, checked and clamped before the actuators
//! see them. Bad CRC, unknown layout or non-finite numbers: refused and counted. Thrusts
//! outside 0..max and azimuths outside ±π: clamped (wrapped) and counted. Frames answering a
//! fix older than the last one applied, or one not published yet (a controller's start-up idle
//! frames answer no fix of this run): dropped and counted.

use protocol::frame::{FLAG_SAFE_STATE, FrameError};
use protocol::{FrameDecoder, JetCommandFrame};
use serde::Serialize;

use platform::wrap_pi;

use crate::actuator::JetCommand;

/// What the command intake did with what it got since the start (in the summary). A frame
/// counts once, as applied or under the first reason it was refused for; the last three
/// counters count datagrams and bytes, not frames.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, serde::Deserialize)]
#[serde(default)]
pub struct CommandCounters {
    /// Frames applied to the jets (clamped ones included); ADAM-4024 writes completing a command
    /// too.
    pub applied: u64,
    /// Frames refused for a bad CRC or a COBS error.
    pub bad_crc: u64,
    /// Frames refused for any other decoding error: too long or too short a block, an unknown
    /// version byte, a payload that is not a command frame.
    pub bad_layout: u64,
    /// Frames refused for a non-finite thrust or azimuth.
    pub non_finite: u64,
    /// Frames refused for answering a fix older than the one last applied.
    pub stale: u64,
    /// Frames refused for answering no fix published yet (e.g. a controller's start-up idles).
    pub unknown_fix: u64,
    /// Applied frames that had a thrust outside 0..max or an azimuth outside ±π (clamped or
    /// wrapped before use).
    pub clamped: u64,
    /// Frames for the fix already applied whose sequence number does not advance: re-sent or
    /// replayed copies. Dropped.
    pub repeated: u64,
    /// Frames whose HMAC tag is wrong or missing where a key is set (or keyed where none is).
    pub unauthenticated: u64,
    /// Datagrams with bytes after their last frame delimiter (garbage, a truncated frame).
    pub partial_datagrams: u64,
    /// Bytes that made no frame (garbage on a serial line, overlong blocks, partial tails).
    pub skipped_bytes: u64,
    /// Datagrams from a sender other than the command link's `?from=`, dropped by the link
    /// before any decoding (the shell fills it in).
    pub foreign: u64,
    /// Episodes of a second writer on the command link (a `tcp-server://` connection, or a
    /// `udp://` sender without `?from=`, sending while another was live); the shell fills it
    /// in.
    pub second_writers: u64,
}

impl CommandCounters {
    /// All refused frames: bad CRC, bad layout, non-finite, stale, unknown fix, repeated,
    /// unauthenticated (not partial datagrams, skipped bytes or foreign datagrams).
    pub fn rejected(&self) -> u64 {
        self.bad_crc
            + self.bad_layout
            + self.non_finite
            + self.stale
            + self.unknown_fix
            + self.repeated
            + self.unauthenticated
    }

    /// Frames came and every one failed authentication: most likely the plant's and the
    /// controller's keys differ (a spoofer beside a controller that shares the key leaves
    /// frames applied). What to say, if so.
    pub fn key_mismatch(&self) -> Option<String> {
        (self.unauthenticated > 0 && self.applied == 0).then(|| {
            format!(
                "{} command frame(s) failed authentication and none was applied: do the plant's \
                 and the controller's keys differ (plant --auth-key-file, the controller's \
                 auth_key_file)?",
                self.unauthenticated
            )
        })
    }
}

/// A command accepted for the actuators.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Accepted {
    /// The command to hold, thrusts clamped to 0..max and azimuths wrapped to ±π.
    pub command: JetCommand,
    /// The fix it answers, UTC ms of day (as in the frame).
    pub fix_time_ms: u32,
    /// The controller's sequence number of the frame.
    pub seq: u32,
    /// Sent by a controller in its safe state (a watchdog's idles): it does not answer a fix.
    pub safe_state: bool,
}

const DAY_MS: u32 = 86_400_000;

/// Is `a` (ms of day) older than `b`? Times within 12 h behind are older (midnight wraps).
fn older(a: u32, b: u32) -> bool {
    let behind = (b as i64 - a as i64).rem_euclid(DAY_MS as i64);
    behind > 0 && behind < DAY_MS as i64 / 2
}

/// The plant's side of the command link: decodes [`JetCommandFrame`]s, refuses and clamps as
/// the module says, and keeps the last fix answered and the last fix published.
#[derive(Debug)]
pub struct CommandIntake {
    decoder: FrameDecoder,
    max_thrust_n: f64,
    last_fix_ms: Option<u32>,
    last_seq: Option<u32>,
    latest_published_ms: Option<u32>,
    /// What it did so far.
    pub counters: CommandCounters,
}

impl CommandIntake {
    /// An intake for jets of at most `max_thrust_n`, N, before any fix is published.
    pub fn new(max_thrust_n: f64) -> Self {
        Self {
            decoder: FrameDecoder::new(),
            max_thrust_n,
            last_fix_ms: None,
            last_seq: None,
            latest_published_ms: None,
            counters: CommandCounters::default(),
        }
    }

    /// Takes only frames tagged under `key` from now on (`None`: untagged ones).
    pub fn set_key(&mut self, key: Option<protocol::frame::FrameKey>) {
        self.decoder = FrameDecoder::with_key(key);
    }

    /// The fix the last applied frame answered.
    pub fn last_applied_fix_ms(&self) -> Option<u32> {
        self.last_fix_ms
    }

    /// A command that came another way (the ADAM-4024 line) answered the fix `fix_time_ms`.
    pub fn note_applied(&mut self, fix_time_ms: u32) {
        self.last_fix_ms = Some(fix_time_ms);
    }

    /// The plant has published the fix of `fix_time_ms`; frames may answer it from now on.
    pub fn published(&mut self, fix_time_ms: u32) {
        self.latest_published_ms = Some(fix_time_ms);
    }

    /// Feeds bytes of a stream (serial): frames may span calls; calls `on_accepted` per good
    /// frame.
    pub fn push(&mut self, bytes: &[u8], on_accepted: impl FnMut(Accepted)) {
        self.feed(bytes, false, on_accepted);
    }

    /// Feeds one datagram (UDP): whole frames or garbage, nothing kept for the next one.
    pub fn push_datagram(&mut self, datagram: &[u8], on_accepted: impl FnMut(Accepted)) {
        self.feed(datagram, true, on_accepted);
    }

    fn feed(&mut self, bytes: &[u8], datagram: bool, mut on_accepted: impl FnMut(Accepted)) {
        let mut decoder = std::mem::take(&mut self.decoder);
        let skipped = decoder.skipped_bytes;
        let mut each = |r: Result<JetCommandFrame, FrameError>| match r {
            Ok(f) => {
                if let Some(a) = self.check(&f) {
                    on_accepted(a);
                }
            }
            Err(FrameError::Crc { .. } | FrameError::Cobs) => self.counters.bad_crc += 1,
            Err(FrameError::NonFinite) => self.counters.non_finite += 1,
            Err(FrameError::Auth(_)) => self.counters.unauthenticated += 1,
            Err(e) => {
                tracing::debug!("refused command frame: {e}");
                self.counters.bad_layout += 1;
            }
        };
        if datagram {
            if decoder.push_datagram(bytes, &mut each) {
                self.counters.partial_datagrams += 1;
            }
        } else {
            decoder.push(bytes, &mut each);
        }
        self.counters.skipped_bytes += decoder.skipped_bytes - skipped;
        self.decoder = decoder;
    }

    fn check(&mut self, f: &JetCommandFrame) -> Option<Accepted> {
        if self
            .latest_published_ms
            .is_none_or(|p| older(p, f.fix_time_ms))
        {
            self.counters.unknown_fix += 1;
            return None;
        }
        if self
            .last_fix_ms
            .is_some_and(|last| older(f.fix_time_ms, last))
        {
            self.counters.stale += 1;
            return None;
        }
        // A second frame for the fix already applied is taken only if it is newer from the
        // controller (its safe-state frames, one per watchdog tick): a copy is not. A restarted
        // controller's counter starts again, but it answers newer fixes, which pass.
        let seq_advances = self
            .last_seq
            .is_none_or(|last| (f.seq.wrapping_sub(last) as i32) > 0);
        if self.last_fix_ms == Some(f.fix_time_ms) && !seq_advances {
            self.counters.repeated += 1;
            return None;
        }
        let mut clamped = false;
        let mut command = JetCommand {
            thrust_n: f.thrust_n,
            azimuth_rad: f.azimuth_rad,
        };
        for t in &mut command.thrust_n {
            let c = t.clamp(0.0, self.max_thrust_n);
            clamped |= c != *t;
            *t = c;
        }
        for a in &mut command.azimuth_rad {
            if a.abs() > std::f64::consts::PI {
                *a = wrap_pi(*a);
                clamped = true;
            }
        }
        if clamped {
            self.counters.clamped += 1;
        }
        self.last_fix_ms = Some(f.fix_time_ms);
        self.last_seq = Some(f.seq);
        self.counters.applied += 1;
        Some(Accepted {
            command,
            fix_time_ms: f.fix_time_ms,
            seq: f.seq,
            safe_state: f.flags & FLAG_SAFE_STATE != 0,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn older_handles_midnight() {
        assert!(older(1000, 2000));
        assert!(!older(2000, 1000));
        assert!(!older(1000, 1000));
        assert!(
            older(DAY_MS - 200, 100),
            "23:59:59.8 is older than 00:00:00.1"
        );
        assert!(!older(100, DAY_MS - 200));
    }
}
