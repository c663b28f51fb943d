//! The bridge's sans-IO paths: bytes in, chunks out. The GPS path frames sentences, decides
//! dropouts per epoch, adds recorded noise (and a jump), applies the named sensors' faults,
//! corrupts bytes, duplicates and reorders chunks. The command path applies the byte- and
//! chunk-level faults to COBS frames. The baud queue models a serial line's capacity with a
//! bounded buffer.

use rand::RngExt;
use rand::rngs::ChaCha8Rng;
use serde::Serialize;

use links::timed_chunks::TimedChunks;
use protocol::nmea::LineFramer;

use crate::faults::FaultConfig;
use crate::noise_injector::{Kind, NoiseInjector};
use crate::sensor_faults::SensorTimeline;

/// What one path ([`GpsPath`] or [`CommandPath`]) did to its traffic since the start; in the
/// bridge's summary. On the command path a "line" is one COBS frame.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, serde::Deserialize)]
pub struct PathCounters {
    /// Whole lines (or frames) received.
    pub lines_in: u64,
    /// Lines (or frames) forwarded, possibly corrupted.
    pub lines_out: u64,
    /// GPS epochs dropped by a dropout (a window or the per-epoch probability).
    pub epochs_dropped: u64,
    /// Lines (or frames) dropped: all lines of dropped epochs, or command frames lost.
    pub lines_dropped: u64,
    /// Chunks sent on, duplicates and released reordered chunks included.
    pub chunks_out: u64,
    /// Bytes with a bit flipped.
    pub bytes_corrupted: u64,
    /// Lines (or frames) with at least one flipped bit.
    pub lines_corrupted: u64,
    /// Chunks sent twice.
    pub duplicated: u64,
    /// Chunks held back to go out after the next one.
    pub reordered: u64,
}

pub use record::seeds::{Stream, rng_for};

/// Byte- and chunk-level faults shared by both paths.
#[derive(Debug)]
struct ChunkFaults {
    corrupt_byte_rate: f64,
    duplicate_probability: f64,
    reorder_probability: f64,
    held: Option<Vec<u8>>,
    rng: ChaCha8Rng,
}

impl ChunkFaults {
    fn new(faults: &FaultConfig, rng: ChaCha8Rng) -> Self {
        Self {
            corrupt_byte_rate: faults.corrupt_byte_rate,
            duplicate_probability: faults.duplicate_probability,
            reorder_probability: faults.reorder_probability,
            held: None,
            rng,
        }
    }

    /// Flips one random bit in each byte selected at the configured rate; returns how many.
    fn corrupt(&mut self, bytes: &mut [u8]) -> u64 {
        if self.corrupt_byte_rate <= 0.0 {
            return 0;
        }
        let mut n = 0;
        for b in bytes {
            if self.rng.random::<f64>() < self.corrupt_byte_rate {
                *b ^= 1 << self.rng.random_range(0..8u32);
                n += 1;
            }
        }
        n
    }

    fn emit(&mut self, chunk: Vec<u8>, out: &mut Vec<Vec<u8>>, c: &mut PathCounters) {
        let dup = self.duplicate_probability > 0.0
            && self.rng.random::<f64>() < self.duplicate_probability;
        if let Some(h) = self.held.take() {
            out.push(chunk.clone());
            out.push(h);
            c.chunks_out += 2;
        } else if self.reorder_probability > 0.0
            && self.rng.random::<f64>() < self.reorder_probability
        {
            self.held = Some(chunk.clone());
            c.reordered += 1;
        } else {
            out.push(chunk.clone());
            c.chunks_out += 1;
        }
        if dup {
            out.push(chunk);
            c.duplicated += 1;
            c.chunks_out += 1;
        }
    }
}

/// The GPS path from the plant (or a receiver) to the controller.
#[derive(Debug)]
pub struct GpsPath {
    framer: LineFramer,
    /// Adds the recorded noise (and any jump or lie) to the sentences; public for its counters.
    pub injector: NoiseInjector,
    /// The faults of this path's named sensors; public for its counters.
    pub sensors: SensorTimeline,
    faults: FaultConfig,
    chunk: ChunkFaults,
    dropping: bool,
    /// GPS time of the last dropout decision: GGA and RMC of one epoch share it.
    decided_at: Option<f64>,
    /// Lines of one input, held while the sensor faults date them (reused).
    lines: Vec<Vec<u8>>,
    /// One line as the injector wrote it, before the sensor faults (reused).
    written: Vec<u8>,
    /// What this path did so far.
    pub counters: PathCounters,
}

impl GpsPath {
    /// A path with its injector and faults; the fault draws come from `seed`'s GPS-faults stream,
    /// apart from the noise's, so a seed gives the same faults whatever noise is added. The
    /// sensor faults (`faults.sensor`) come with [`GpsPath::with_sensor_faults`], checked
    /// against the path's sensor names.
    pub fn new(injector: NoiseInjector, faults: &FaultConfig, seed: u64) -> Self {
        Self {
            framer: LineFramer::new(),
            injector,
            sensors: SensorTimeline::default(),
            chunk: ChunkFaults::new(faults, rng_for(seed, Stream::GpsFaults)),
            faults: faults.clone(),
            dropping: false,
            decided_at: None,
            lines: Vec::new(),
            written: Vec::new(),
            counters: PathCounters::default(),
        }
    }

    /// The path with these sensor faults (the entries for its sensors, from
    /// [`SensorTimeline::for_path`]).
    pub fn with_sensor_faults(mut self, sensors: SensorTimeline) -> Self {
        self.sensors = sensors;
        self
    }

    /// Feeds received bytes; appends the chunks to forward (one per input that produced
    /// whole lines, plus duplicates or a released reordered chunk).
    pub fn on_input(&mut self, bytes: &[u8], out: &mut Vec<Vec<u8>>) {
        self.on_input_dated(bytes, None, out);
    }

    /// [`GpsPath::on_input`] for a path whose sentences carry no time of their own (a gyro's
    /// HDT, a wind sensor's MWV): its sensor faults are dated `t_s` (s from the first fix, the
    /// caller's clock), as a GGA would date them.
    pub fn on_input_at(&mut self, bytes: &[u8], t_s: f64, out: &mut Vec<Vec<u8>>) {
        self.on_input_dated(bytes, Some(t_s), out);
    }

    /// The time (s from the first fix, the path's own clock) of the first position sentence
    /// in `bytes` (whole lines, as a datagram holds them), as [`GpsPath::on_input`] would date
    /// it; None when they hold none. Changes nothing: a caller dates other sensors' untimed
    /// sentences by the fix before the fix itself is passed on.
    pub fn fix_time_of(&self, bytes: &[u8]) -> Option<f64> {
        let mut lines = Vec::new();
        LineFramer::new().push(bytes, |line| lines.push(line.to_vec()));
        self.injector
            .forecast_times(&lines)
            .into_iter()
            .flatten()
            .next()
    }

    fn on_input_dated(&mut self, bytes: &[u8], at: Option<f64>, out: &mut Vec<Vec<u8>>) {
        let mut chunk = Vec::with_capacity(bytes.len() + 64);
        let mut framer = std::mem::take(&mut self.framer);
        if self.sensors.is_empty() {
            framer.push(bytes, |line| self.pass_line(line, None, &mut chunk));
        } else {
            // Sensor faults date each line by its epoch: a heading sent before its epoch's GGA
            // (as the plant sends HDT, GGA, RMC) belongs to that GGA, so the input's lines
            // are all framed before the first is passed on.
            let mut lines = std::mem::take(&mut self.lines);
            let mut used = 0;
            framer.push(bytes, |line| {
                if used == lines.len() {
                    lines.push(Vec::new());
                }
                lines[used].clear();
                lines[used].extend_from_slice(line);
                used += 1;
            });
            let times = match at {
                Some(t) => vec![Some(t); used],
                None => self.injector.forecast_times(&lines[..used]),
            };
            for (line, t) in lines[..used].iter().zip(times) {
                self.pass_line(line, Some(t), &mut chunk);
            }
            // Only as many kept as one input held, each as long as one line (≤ the framer's
            // limit).
            self.lines = lines;
        }
        self.framer = framer;
        if !chunk.is_empty() {
            self.chunk.emit(chunk, out, &mut self.counters);
        }
    }

    /// One line through the dropout decision, the noise, the sensor faults (when `dated`:
    /// the time of the position sentence it belongs to, None for the latest) and corruption.
    fn pass_line(&mut self, line: &[u8], dated: Option<Option<f64>>, chunk: &mut Vec<u8>) {
        self.counters.lines_in += 1;
        let kind = self.injector.classify(line);
        if let Kind::Position { t, .. } = kind
            && self.decided_at != Some(t)
        {
            self.decided_at = Some(t);
            let was = self.dropping;
            self.dropping = self.faults.in_window(t)
                || (self.faults.dropout_probability > 0.0
                    && self.chunk.rng.random::<f64>() < self.faults.dropout_probability);
            if self.dropping && !was {
                tracing::debug!("dropout from t = {t:.1} s");
            }
            if self.dropping {
                self.counters.epochs_dropped += 1;
            }
        }
        if self.dropping {
            self.counters.lines_dropped += 1;
            return;
        }
        let start = chunk.len();
        match dated {
            None => self.injector.rewrite(line, &kind, chunk),
            Some(t) => {
                let mut written = std::mem::take(&mut self.written);
                written.clear();
                self.injector.rewrite(line, &kind, &mut written);
                let t = t.unwrap_or_else(|| self.injector.now_s());
                self.sensors.apply(&written, t, &self.injector, chunk);
                self.written = written;
                if chunk.len() == start {
                    // Lost to its sensor's fault (counted there).
                    return;
                }
            }
        }
        let flipped = self.chunk.corrupt(&mut chunk[start..]);
        if flipped > 0 {
            self.counters.bytes_corrupted += flipped;
            self.counters.lines_corrupted += 1;
        }
        self.counters.lines_out += 1;
    }
}

/// The optional command path (controller → plant): COBS frames with the same byte- and
/// chunk-level faults, and dropouts by probability per frame.
#[derive(Debug)]
pub struct CommandPath {
    dropout_probability: f64,
    chunk: ChunkFaults,
    /// What this path did so far.
    pub counters: PathCounters,
}

impl CommandPath {
    /// A path with the command-link faults; draws from `seed`'s command-faults stream.
    pub fn new(faults: &FaultConfig, seed: u64) -> Self {
        Self {
            dropout_probability: faults.dropout_probability,
            chunk: ChunkFaults::new(faults, rng_for(seed, Stream::CommandFaults)),
            counters: PathCounters::default(),
        }
    }

    /// Takes one COBS frame (or a datagram's bytes): drops it with the dropout probability, or
    /// corrupts its bytes at the configured rate and appends it (duplicated or reordered) to `out`.
    pub fn on_input(&mut self, bytes: &[u8], out: &mut Vec<Vec<u8>>) {
        self.counters.lines_in += 1;
        if self.dropout_probability > 0.0
            && self.chunk.rng.random::<f64>() < self.dropout_probability
        {
            self.counters.lines_dropped += 1;
            return;
        }
        let mut chunk = bytes.to_vec();
        let flipped = self.chunk.corrupt(&mut chunk);
        if flipped > 0 {
            self.counters.bytes_corrupted += flipped;
            self.counters.lines_corrupted += 1;
        }
        self.counters.lines_out += 1;
        self.chunk.emit(chunk, out, &mut self.counters);
    }
}

/// A link's latency: every chunk leaves `latency_s` after it arrived, in order, and the queue
/// holds at most `capacity` bytes (a flood into a long latency drops, counted, rather than
/// growing memory). Times are seconds on the caller's clock.
#[derive(Debug)]
pub struct LatencyQueue {
    latency_s: f64,
    capacity: usize,
    queue: TimedChunks,
    /// Chunks refused because the queue was full (`capacity` bytes).
    pub dropped_chunks: u64,
}

impl LatencyQueue {
    /// A queue delaying each chunk by `latency_s`, s, and holding at most `capacity_bytes`.
    pub fn new(latency_s: f64, capacity_bytes: usize) -> Self {
        Self {
            latency_s,
            capacity: capacity_bytes,
            queue: TimedChunks::default(),
            dropped_chunks: 0,
        }
    }

    /// Takes a chunk that arrived at `now_s`; false (and counted) when it does not fit.
    pub fn push(&mut self, now_s: f64, chunk: Vec<u8>) -> bool {
        if self.queue.bytes() + chunk.len() > self.capacity {
            self.dropped_chunks += 1;
            return false;
        }
        self.queue.push(now_s + self.latency_s, chunk);
        true
    }

    /// When the head chunk is due.
    pub fn next_ready_at(&self) -> Option<f64> {
        self.queue.next_due()
    }

    /// The head chunk if it is due by `now_s`.
    pub fn pop_ready(&mut self, now_s: f64) -> Option<Vec<u8>> {
        self.queue.pop_due(now_s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn latency_queue_delays_in_order_and_bounds() {
        let mut q = LatencyQueue::new(0.3, 100);
        assert!(q.push(1.0, vec![1; 40]));
        assert!(q.push(1.1, vec![2; 40]));
        assert!(!q.push(1.2, vec![3; 40]), "past 100 bytes");
        assert_eq!(q.dropped_chunks, 1);
        assert_eq!(q.next_ready_at(), Some(1.3));
        assert_eq!(q.pop_ready(1.29), None);
        assert_eq!(q.pop_ready(1.3), Some(vec![1; 40]));
        assert_eq!(q.pop_ready(1.3), None, "the second is due at 1.4");
        assert!(q.push(1.35, vec![4; 40]), "room again");
        assert_eq!(q.pop_ready(2.0), Some(vec![2; 40]));
        assert_eq!(q.pop_ready(2.0), Some(vec![4; 40]));
        assert_eq!(q.next_ready_at(), None);
    }
}

#[cfg(test)]
mod chunk_fault_tests {
    use super::*;
    use crate::noise_injector::NoiseInjector;

    fn path(f: FaultConfig) -> GpsPath {
        GpsPath::new(NoiseInjector::none(), &f, 1)
    }

    fn line(i: u32) -> Vec<u8> {
        protocol::nmea::write_hdt("GP", f64::from(i)).into_bytes()
    }

    #[test]
    fn duplicates_send_each_chunk_twice() {
        let mut p = path(FaultConfig {
            duplicate_probability: 1.0,
            ..Default::default()
        });
        let mut out = vec![];
        p.on_input(&line(1), &mut out);
        p.on_input(&line(2), &mut out);
        assert_eq!(out, vec![line(1), line(1), line(2), line(2)]);
        assert_eq!(p.counters.duplicated, 2);
    }

    #[test]
    fn reordering_holds_a_chunk_back_behind_the_next() {
        let mut p = path(FaultConfig {
            reorder_probability: 1.0,
            ..Default::default()
        });
        let mut out = vec![];
        for i in 1..=4 {
            p.on_input(&line(i), &mut out);
        }
        // 1 held, 2 released before it; 3 held, 4 released before it.
        assert_eq!(out, vec![line(2), line(1), line(4), line(3)]);
        assert_eq!(p.counters.reordered, 2);
    }
}
