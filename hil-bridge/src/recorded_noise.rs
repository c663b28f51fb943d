//! Real measurement noise from a recording of a stationary receiver (the paper's §6.2 trick):
//! each fix minus the recording's reference, in local metres (east, north), and, where the
//! recording has a heading, the heading minus its mean, in degrees.
//!
//! - Reference: the mean of every fix in the whole record (the noise is strongly
//!   time-correlated, so a short window would understate it), expressed in the ENU plane at
//!   that mean.
//! - Positions come from GGA fixes (quality ≠ 0), or RMC (status A) for a record without GGA;
//!   headings from HDT/THS, or Trimble's `$PTNL,AVR` yaw. Anything else is skipped, as real
//!   mixed NMEA/binary captures require.
//! - Resampling: the plant sends 5 Hz and the records are 0.2–2 Hz, so the series is
//!   interpolated linearly in time between the recorded epochs (the 0.2 Hz Septentrio records
//!   have millimetre epoch-to-epoch jitter, so this is faithful; for 1 Hz receivers it
//!   smooths what happens between their fixes, which they do not report either).
//! - Looping: played forward to the end, then backward to the start, and so on (ping-pong),
//!   so there is never a jump; the starting offset into the record comes from the seed.

use std::path::Path;

use protocol::LocalFrame;
use protocol::nmea::{DayClock, LineFramer, MAX_LINE_BYTES, Sentence, parse_sentence_with_limit};
use thiserror::Error;

/// Why a recording gives no noise.
#[derive(Debug, Error)]
pub enum NoiseError {
    /// The recording could not be read.
    #[error("cannot read the recording {path}: {source}")]
    Io {
        /// The path as given.
        path: String,
        /// The read error.
        source: std::io::Error,
    },
    /// The recording has fewer than 2 usable samples of what was asked for.
    #[error("the recording {path} has {found} usable {what}; at least 2 are needed")]
    TooFew {
        /// The path as given.
        path: String,
        /// What was missing (`position fixes`, `headings`).
        what: &'static str,
        /// How many were usable.
        found: usize,
    },
}

/// A series of samples (t in s from the record's first sample, value).
#[derive(Debug, Clone, PartialEq)]
pub struct Series<T> {
    /// Sample times, s from the first sample, increasing (duplicate epochs removed).
    pub t: Vec<f64>,
    /// The samples, one per time (m east/north for positions, degrees for headings).
    pub v: Vec<T>,
}

impl<
    T: Copy + std::ops::Sub<Output = T> + std::ops::Add<Output = T> + std::ops::Mul<f64, Output = T>,
> Series<T>
{
    /// Length of the record, s (its last sample's time).
    pub fn duration(&self) -> f64 {
        self.t.last().copied().unwrap_or(0.0)
    }

    /// Linear interpolation at t within [0, duration].
    fn at_linear(&self, t: f64) -> T {
        let i = self
            .t
            .partition_point(|&x| x <= t)
            .clamp(1, self.t.len() - 1);
        let (t0, t1) = (self.t[i - 1], self.t[i]);
        let w = if t1 > t0 {
            ((t - t0) / (t1 - t0)).clamp(0.0, 1.0)
        } else {
            0.0
        };
        self.v[i - 1] + (self.v[i] - self.v[i - 1]) * w
    }

    /// The value at playback time `t` from `offset`, looping ping-pong.
    pub fn at(&self, offset: f64, t: f64) -> T {
        let d = self.duration();
        if d <= 0.0 {
            return self.v[0];
        }
        let p = (offset + t).rem_euclid(2.0 * d);
        self.at_linear(if p <= d { p } else { 2.0 * d - p })
    }
}

/// East/north offset in metres.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EastNorth {
    /// Offset toward east, m.
    pub east: f64,
    /// Offset toward north, m.
    pub north: f64,
}

impl std::ops::Sub for EastNorth {
    type Output = Self;
    fn sub(self, o: Self) -> Self {
        Self {
            east: self.east - o.east,
            north: self.north - o.north,
        }
    }
}
impl std::ops::Add for EastNorth {
    type Output = Self;
    fn add(self, o: Self) -> Self {
        Self {
            east: self.east + o.east,
            north: self.north + o.north,
        }
    }
}
impl std::ops::Mul<f64> for EastNorth {
    type Output = Self;
    fn mul(self, k: f64) -> Self {
        Self {
            east: self.east * k,
            north: self.north * k,
        }
    }
}

/// The noise of one recording.
#[derive(Debug, Clone)]
pub struct RecordedNoise {
    /// Where the noise came from (the recording's path as given).
    pub source: String,
    /// Position noise, m east/north from the reference; None with fewer than 2 fixes.
    pub position: Option<Series<EastNorth>>,
    /// Heading noise, degrees, unwrapped and minus its mean; None with fewer than 2 headings.
    pub heading_deg: Option<Series<f64>>,
    /// Reference (mean) position of the record, degrees.
    pub reference: (f64, f64),
}

impl RecordedNoise {
    /// Reads the recording at `path` and takes its noise (see [`RecordedNoise::from_bytes`]).
    pub fn load(path: &Path) -> Result<Self, NoiseError> {
        let shown = path.display().to_string();
        let bytes = links::supervision::read_bounded(path, links::supervision::MAX_RECORDING_BYTES)
            .map_err(|source| NoiseError::Io {
                path: shown.clone(),
                source,
            })?;
        Ok(Self::from_bytes(&bytes, &shown))
    }

    /// Takes the noise from a recording's bytes (NMEA, possibly mixed with binary): position noise
    /// from GGA (or RMC when it has fewer than 2 GGA fixes), heading noise from HDT/THS or
    /// `$PTNL,AVR`. `source` names it in the result; a record with too few samples gives None
    /// for that part.
    pub fn from_bytes(bytes: &[u8], source: &str) -> Self {
        let (mut gga, mut rmc, mut heading) = (vec![], vec![], vec![]);
        let (mut clock_g, mut clock_r, mut clock_h) = (
            DayClock::default(),
            DayClock::default(),
            DayClock::default(),
        );
        let mut each = |line: &[u8]| {
            // Checksum verification applies to $PTNL too; a proprietary sentence with a bad
            // checksum is refused by the same parser first.
            let parsed = parse_sentence_with_limit(line, MAX_LINE_BYTES);
            match parsed {
                Ok(Sentence::Gga { gga: g, .. }) if g.has_fix() => {
                    if let (Some(t), Some(la), Some(lo)) = (g.time, g.lat_deg, g.lon_deg) {
                        gga.push((clock_g.unwrap(t.0), la, lo));
                    }
                }
                Ok(Sentence::Rmc { rmc: r, .. }) if r.valid => {
                    if let (Some(t), Some(la), Some(lo)) = (r.time, r.lat_deg, r.lon_deg) {
                        rmc.push((clock_r.unwrap(t.0), la, lo));
                    }
                }
                Ok(Sentence::Hdt { heading: h, .. } | Sentence::Ths { heading: h, .. })
                    if h.is_valid() =>
                {
                    // HDT carries no time: place it at the latest position time.
                    if let (Some(v), Some(t)) = (h.heading_deg, clock_g.last().or(clock_r.last())) {
                        heading.push((t, v));
                    }
                }
                Ok(Sentence::Avr(avr)) => {
                    if let (Some(t), Some(yaw)) = (avr.time, avr.yaw_deg) {
                        heading.push((clock_h.unwrap(t.0), yaw));
                    }
                }
                _ => {}
            }
        };
        let mut framer = LineFramer::new();
        framer.push(bytes, &mut each);
        framer.finish(&mut each);
        let fixes = if gga.len() >= 2 { gga } else { rmc };
        let mut fixes: Vec<(f64, f64, f64)> = dedup_by_time(fixes);
        let mut noise = Self {
            source: source.to_string(),
            position: None,
            heading_deg: None,
            reference: (0.0, 0.0),
        };
        if fixes.len() >= 2 {
            let n = fixes.len() as f64;
            let lat0 = fixes.iter().map(|f| f.1).sum::<f64>() / n;
            let lon0 = fixes.iter().map(|f| f.2).sum::<f64>() / n;
            let local = LocalFrame::new(lat0, lon0, 0.0);
            let en: Vec<EastNorth> = fixes
                .iter()
                .map(|f| {
                    let [e, nn, _] = local.to_local(f.1, f.2, 0.0);
                    EastNorth { east: e, north: nn }
                })
                .collect();
            // The ENU mean is not exactly zero (the frame is curved); remove it too.
            let mean = en.iter().fold(EastNorth::default(), |a, b| a + *b) * (1.0 / n);
            let t0 = fixes[0].0;
            noise.position = Some(Series {
                t: fixes.iter().map(|f| f.0 - t0).collect(),
                v: en.iter().map(|v| *v - mean).collect(),
            });
            noise.reference = (lat0, lon0);
            fixes.clear();
        }
        let heading = dedup_by_time(heading.into_iter().map(|(t, h)| (t, h, 0.0)).collect());
        if heading.len() >= 2 {
            // Unwrap, then remove the mean.
            let mut un = vec![heading[0].1];
            for w in heading.windows(2) {
                let d = (w[1].1 - w[0].1 + 540.0).rem_euclid(360.0) - 180.0;
                un.push(un.last().copied().unwrap_or_default() + d);
            }
            let mean = un.iter().sum::<f64>() / un.len() as f64;
            let t0 = heading[0].0;
            noise.heading_deg = Some(Series {
                t: heading.iter().map(|h| h.0 - t0).collect(),
                v: un.iter().map(|h| h - mean).collect(),
            });
        }
        noise
    }

    /// The position noise, or [`NoiseError::TooFew`] when the recording has none.
    pub fn require_position(&self) -> Result<&Series<EastNorth>, NoiseError> {
        self.position.as_ref().ok_or(NoiseError::TooFew {
            path: self.source.clone(),
            what: "position fixes",
            found: 0,
        })
    }

    /// The heading noise, or [`NoiseError::TooFew`] when the recording has none.
    pub fn require_heading(&self) -> Result<&Series<f64>, NoiseError> {
        self.heading_deg.as_ref().ok_or(NoiseError::TooFew {
            path: self.source.clone(),
            what: "headings",
            found: 0,
        })
    }
}

/// Keeps the first sample of each time (receivers repeat epochs), in time order.
fn dedup_by_time(mut v: Vec<(f64, f64, f64)>) -> Vec<(f64, f64, f64)> {
    v.sort_by(|a, b| a.0.total_cmp(&b.0));
    v.dedup_by(|b, a| (b.0 - a.0).abs() < 1e-6);
    v
}

/// Standard deviation of the horizontal noise, sqrt(σ_E² + σ_N²), over the record's samples.
pub fn horizontal_std(s: &Series<EastNorth>) -> f64 {
    let n = s.v.len() as f64;
    let (me, mn) = (
        s.v.iter().map(|v| v.east).sum::<f64>() / n,
        s.v.iter().map(|v| v.north).sum::<f64>() / n,
    );
    (s.v.iter()
        .map(|v| (v.east - me).powi(2) + (v.north - mn).powi(2))
        .sum::<f64>()
        / n)
        .sqrt()
}
