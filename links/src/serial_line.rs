//! One serial line's timing, sans-IO: 8N1 (ten bits a byte), the bytes crossing one after
//! another at the baud rate, and a bounded backlog. The ADAM-4024 bus (half-duplex: the
//! modules' replies hold the line too, and a module acts on a command when its CR has crossed)
//! and the bridge's baud limit on the GPS path (chunks as they were written) are this one line.
//!
//! Times are seconds on the caller's clock; the shell sleeps until [`SerialLine::next_due`].

use crate::timed_chunks::TimedChunks;

/// The most line time a line holds, s: what would wait longer is dropped (counted), as a real
/// line loses it in the adapter's buffer, so the lag stays bounded when the load exceeds the
/// line. 1 s costs 7° of phase margin at the loop's crossover (ω_c = 3.06 ω_n = 0.12 rad/s at
/// ω_n 0.04: 0.12 rad/s × 1 s = 0.12 rad), stays within the controller's 2 s fix timeout, and is
/// five fixes' worth at 5 Hz; a longer queue only delivers older fixes and commands.
pub const MAX_LAG_S: f64 = 1.0;

/// A serial line of `baud` (8N1) with a bounded send queue.
#[derive(Debug, Clone)]
pub struct SerialLine {
    seconds_per_byte: f64,
    capacity_bytes: usize,
    /// When the line has carried everything written or occupied so far.
    free_at_s: f64,
    /// Each unit (a chunk, or a line) with when its last byte has crossed.
    queue: TimedChunks,
    /// [`SerialLine::write_lines`]'s line so far.
    partial: Vec<u8>,
    /// Chunks (or lines) dropped because they did not fit the backlog.
    pub dropped_chunks: u64,
    /// Their bytes.
    pub dropped_bytes: u64,
}

impl SerialLine {
    /// A line of `baud` bits a second whose queue holds at most [`MAX_LAG_S`] of line time.
    pub fn new(baud: u32) -> Self {
        let seconds_per_byte = 10.0 / f64::from(baud.max(1));
        Self {
            seconds_per_byte,
            capacity_bytes: (MAX_LAG_S / seconds_per_byte).ceil() as usize,
            free_at_s: 0.0,
            queue: TimedChunks::default(),
            partial: Vec::new(),
            dropped_chunks: 0,
            dropped_bytes: 0,
        }
    }

    /// The same line with its queue bounded also at `bytes` (an adapter's buffer smaller than
    /// [`MAX_LAG_S`] of line time).
    pub fn with_capacity(mut self, bytes: usize) -> Self {
        self.capacity_bytes = self.capacity_bytes.min(bytes);
        self
    }

    /// Bytes a second the line carries (baud / 10).
    pub fn bytes_per_s(&self) -> f64 {
        1.0 / self.seconds_per_byte
    }

    /// Bytes written and not yet taken with [`SerialLine::pop_due`].
    pub fn queued_bytes(&self) -> usize {
        self.queue.bytes()
    }

    /// A chunk written at `now_s`, delivered whole when its last byte has crossed, after
    /// everything before it; false (and counted) when it does not fit the backlog.
    pub fn send(&mut self, now_s: f64, chunk: Vec<u8>) -> bool {
        let start = self.free_at_s.max(now_s);
        if self.queue.bytes() + chunk.len() > self.capacity_bytes || start - now_s > MAX_LAG_S {
            self.dropped_chunks += 1;
            self.dropped_bytes += chunk.len() as u64;
            return false;
        }
        self.free_at_s = start + chunk.len() as f64 * self.seconds_per_byte;
        self.queue.push(self.free_at_s, chunk);
        true
    }

    /// Bytes written at `now_s` by a host whose receiver acts on whole lines (each ending in
    /// `end`, e.g. the ADAM-4024's CR): each complete line is sent as one unit when its end is
    /// written; a line longer than `max_line` keeps only its first `max_line` bytes (the
    /// receiver refuses it whole anyway).
    pub fn write_lines(&mut self, now_s: f64, bytes: &[u8], end: u8, max_line: usize) {
        for &b in bytes {
            if self.partial.len() < max_line {
                self.partial.push(b);
            }
            if b == end {
                let line = std::mem::take(&mut self.partial);
                self.send(now_s, line);
            }
        }
    }

    /// The line carries `n` bytes the other way from `now_s` (or once it is free): a
    /// half-duplex line's replies delay what comes after them.
    pub fn occupy(&mut self, now_s: f64, n: usize) {
        self.free_at_s = self.free_at_s.max(now_s) + n as f64 * self.seconds_per_byte;
    }

    /// When the head chunk (or line) has finished crossing.
    pub fn next_due(&self) -> Option<f64> {
        self.queue.next_due()
    }

    /// The head chunk (or line) if it has crossed by `now_s`.
    pub fn pop_due(&mut self, now_s: f64) -> Option<Vec<u8>> {
        self.queue.pop_due(now_s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chunks_cross_at_the_baud_rate_and_the_queue_is_bounded() {
        let mut q = SerialLine::new(9600).with_capacity(1000);
        assert!(q.send(0.0, vec![b'x'; 480]));
        assert!(q.send(0.0, vec![b'y'; 480]));
        assert!(!q.send(0.0, vec![b'z'; 100]), "over the 1000-byte bound");
        assert_eq!((q.dropped_chunks, q.dropped_bytes), (1, 100));
        assert!(q.pop_due(0.49).is_none());
        assert_eq!(
            q.pop_due(0.5).unwrap().len(),
            480,
            "480 bytes take 0.5 s at 960 B/s"
        );
        assert_eq!(q.next_due(), Some(1.0));
        assert_eq!(q.queued_bytes(), 480);
    }

    #[test]
    fn a_line_that_cannot_carry_the_load_drops_and_its_lag_stays_under_a_second() {
        // GGA + RMC + HDT at 5 Hz (170 B an epoch, 850 B/s) on a 2400-baud line (240 B/s).
        let mut q = SerialLine::new(2400).with_capacity(2048);
        let mut worst_lag: f64 = 0.0;
        for k in 0..300 {
            let now = 0.2 * k as f64;
            while q.pop_due(now).is_some() {}
            for _ in 0..3 {
                q.send(now, vec![b'x'; 57]);
            }
            worst_lag = worst_lag.max(
                q.next_due()
                    .map_or(0.0, |_| q.queued_bytes() as f64 / q.bytes_per_s()),
            );
        }
        assert!(worst_lag <= MAX_LAG_S + 0.25, "lag {worst_lag} s");
        assert!(
            q.dropped_chunks > 500,
            "{} chunks dropped",
            q.dropped_chunks
        );
    }

    #[test]
    fn each_command_line_is_delivered_when_its_last_character_has_crossed() {
        let mut p = SerialLine::new(9600);
        // Two 13-character commands written at once at t = 1 s.
        p.write_lines(1.0, b"#01C0+12.000\r#01C1+12.000\r", b'\r', 128);
        let per = 13.0 * 10.0 / 9600.0;
        assert!((p.next_due().unwrap() - (1.0 + per)).abs() < 1e-12);
        assert!(p.pop_due(1.0 + per / 2.0).is_none());
        assert_eq!(p.pop_due(1.0 + per).unwrap(), b"#01C0+12.000\r");
        // The module's two-byte reply holds the half-duplex line before the next command.
        p.occupy(1.0 + per, 2);
        // (The second line was queued behind the first; the reply pushes what comes next.)
        assert!((p.next_due().unwrap() - (1.0 + 2.0 * per)).abs() < 1e-12);
        p.write_lines(1.0 + 2.0 * per, b"#01C2+", b'\r', 128);
        assert_eq!(p.queue.len(), 1, "half a line is not sent");
        p.write_lines(1.0 + 2.0 * per, b"12.000\r", b'\r', 128);
        let third = p.queue.last_due().unwrap();
        assert!((third - (1.0 + 3.0 * per + 2.0 * 10.0 / 9600.0)).abs() < 1e-12);
    }

    #[test]
    fn a_host_far_faster_than_the_line_loses_lines_beyond_a_second_of_backlog() {
        let mut q = SerialLine::new(1200);
        for _ in 0..200 {
            q.write_lines(0.0, b"#01C0+12.000\r", b'\r', 128);
        }
        // 1200 baud carries 120 B/s: 9 lines of 13 bytes fit in a second.
        assert_eq!(q.queue.len(), 9);
        assert_eq!(q.dropped_chunks, 191);
        assert!(q.next_due().unwrap() <= MAX_LAG_S);
    }

    #[test]
    fn replies_alone_can_fill_the_backlog() {
        let mut q = SerialLine::new(9600);
        q.occupy(0.0, 2000); // 2.08 s of replies
        assert!(!q.send(0.0, b"#01C0+12.000\r".to_vec()));
        assert!(q.send(1.2, b"#01C0+12.000\r".to_vec()));
    }
}
