//! A queue of byte chunks each due at a time, in order, with their total size: what a serial
//! line ([`crate::serial_line`]) and a link's latency (the bridge's `LatencyQueue`) hold.

use std::collections::VecDeque;

/// Chunks in the order they were queued, each with the time it is due (s, the caller's clock).
#[derive(Debug, Clone, Default)]
pub struct TimedChunks {
    queue: VecDeque<(f64, Vec<u8>)>,
    bytes: usize,
}

impl TimedChunks {
    /// Queues `chunk`, due at `due_s` (no earlier than what is queued before it is taken).
    pub fn push(&mut self, due_s: f64, chunk: Vec<u8>) {
        self.bytes += chunk.len();
        self.queue.push_back((due_s, chunk));
    }

    /// When the head chunk is due.
    pub fn next_due(&self) -> Option<f64> {
        self.queue.front().map(|c| c.0)
    }

    /// The head chunk if it is due by `now_s`.
    pub fn pop_due(&mut self, now_s: f64) -> Option<Vec<u8>> {
        if self.queue.front().is_some_and(|c| c.0 <= now_s) {
            let (_, c) = self.queue.pop_front()?;
            self.bytes -= c.len();
            Some(c)
        } else {
            None
        }
    }

    /// Bytes queued.
    pub fn bytes(&self) -> usize {
        self.bytes
    }

    /// Chunks queued.
    pub fn len(&self) -> usize {
        self.queue.len()
    }

    /// Whether nothing is queued.
    pub fn is_empty(&self) -> bool {
        self.queue.is_empty()
    }

    /// The last chunk's due time.
    pub fn last_due(&self) -> Option<f64> {
        self.queue.back().map(|c| c.0)
    }
}
