//! Adds recorded noise to sentences in flight: a GGA's or RMC's position gets the noise
//! offset for its time, an HDT's or THS's heading the heading noise; the sentence is
//! re-encoded with a correct checksum and every other field is left as it came.

use protocol::LocalFrame;
use protocol::nmea::{
    DayClock, Sentence, TimeOfDay, format_lat, format_lon, format_time, parse_sentence_with_limit,
    push_heading, rewrite_fields_into,
};

use crate::recorded_noise::{EastNorth, Series};

/// A deliberate position jump: `offset` added while the noise time is within [at, at + for).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Jump {
    /// Noise time the jump starts, s since the first position sentence.
    pub at_s: f64,
    /// How long it lasts, s.
    pub for_s: f64,
    /// The offset added to the position meanwhile, m east and north.
    pub offset: EastNorth,
}

/// The time of day a GGA or RMC sentence (with or without its CRLF) carries.
fn parse_time_field(sentence: &str) -> Option<f64> {
    match parse_sentence_with_limit(
        sentence.trim_end().as_bytes(),
        protocol::nmea::MAX_LINE_BYTES,
    )
    .ok()?
    {
        Sentence::Gga { gga, .. } => gga.time.map(|t| t.0),
        Sentence::Rmc { rmc, .. } => rmc.time.map(|t| t.0),
        _ => None,
    }
}

/// Appends a GGA or RMC `line` (without CR/LF) with its position (`lat_deg`, `lon_deg`, the
/// latitude at field `lat_field`) moved by `offset` and its time by `shift` s, CRLF-ended.
/// None (nothing appended) when a field cannot be rewritten.
pub(crate) fn position_line(
    line: &[u8],
    lat_deg: f64,
    lon_deg: f64,
    lat_field: usize,
    offset: EastNorth,
    shift: Option<f64>,
    out: &mut Vec<u8>,
) -> Option<()> {
    let (nlat, nlon, _) =
        LocalFrame::new(lat_deg, lon_deg, 0.0).to_geodetic(offset.east, offset.north, 0.0);
    let fields = [format_lat(nlat), format_lon(nlon)];
    let fields = [fields[0].as_str(), fields[1].as_str()];
    let Some(shift) = shift else {
        return rewrite_fields_into(line, lat_field, &fields, out);
    };
    let mut moved = Vec::with_capacity(line.len() + 8);
    rewrite_fields_into(line, lat_field, &fields, &mut moved)?;
    // The time of day is field 1 of GGA and RMC alike.
    let body = moved.trim_ascii_end();
    let tod = std::str::from_utf8(body)
        .ok()
        .and_then(parse_time_field)
        .map(|x| x + shift);
    match tod {
        Some(tod) => rewrite_fields_into(body, 1, &[&format_time(TimeOfDay(tod))], out),
        None => {
            out.extend_from_slice(&moved);
            Some(())
        }
    }
}

/// The time of day of a GGA or RMC that [`NoiseInjector::classify`] takes as a position
/// (time and both coordinates present); None for anything else.
fn position_time_of_day(line: &[u8]) -> Option<TimeOfDay> {
    let (time, lat, lon) = match parse_sentence_with_limit(line, protocol::nmea::MAX_LINE_BYTES) {
        Ok(Sentence::Gga { gga, .. }) => (gga.time, gga.lat_deg, gga.lon_deg),
        Ok(Sentence::Rmc { rmc, .. }) => (rmc.time, rmc.lat_deg, rmc.lon_deg),
        _ => return None,
    };
    lat.and(lon).and(time)
}

/// Deliberate lies (see `FaultConfig`): heading flips by 180° in windows of noise time, and
/// GGA/RMC times shifted by `time_shift.0` s within [`.1`, `.1 + .2`).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Lies {
    /// [start, end) windows of noise time, s, in which headings are sent turned by 180°.
    pub heading_flips: Vec<[f64; 2]>,
    /// (shift, at, for), s: GGA/RMC times moved by `shift` while the noise time is within
    /// [at, at + for); None for no shift.
    pub time_shift: Option<(f64, f64, f64)>,
    /// Bursts of lying GGAs written right after each real one (a second writer's attack).
    pub bursts: Option<LieBursts>,
}

/// A burst of lying GGAs after every real GGA within the windows: `count` copies of it moved
/// by `offset`, the k-th (from 1) dated `k × time_step_s` after it, as if they were the
/// receiver's next fixes, and written at once (inside one fix interval).
#[derive(Debug, Clone, PartialEq)]
pub struct LieBursts {
    /// [start, end) windows of noise time, s.
    pub windows: Vec<[f64; 2]>,
    /// Lies after each real GGA.
    pub count: u32,
    /// Where the lies put the antenna, m east and north of the real (noisy) fix.
    pub offset: EastNorth,
    /// How much later than the real fix each lie says it is, s.
    pub time_step_s: f64,
}

/// What the injector did to the lines it saw.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct InjectorCounters {
    /// GGA and RMC sentences sent with a noisy position.
    pub positions_rewritten: u64,
    /// HDT and THS sentences sent with a noisy heading.
    pub headings_rewritten: u64,
    /// Lines passed on as they came (other sentences, or ones that could not be rewritten).
    pub passed_unchanged: u64,
    /// Lying GGAs written in bursts (`lie_burst_windows`).
    #[serde(default)]
    pub lies_written: u64,
}

/// What the injector adds, and where in the records it starts.
#[derive(Debug, Clone)]
pub struct NoiseInjector {
    position: Option<Series<EastNorth>>,
    heading: Option<Series<f64>>,
    heading_scale: f64,
    position_offset_s: f64,
    heading_offset_s: f64,
    jump: Option<Jump>,
    lies: Lies,
    first_time: Option<f64>,
    clock: DayClock,
    /// What the injector did so far.
    pub counters: InjectorCounters,
}

/// A line parsed once: what the fault stage decides on and the rewrite uses.
pub enum Kind {
    /// A GGA or RMC: its noise time (s since the first position sentence), its position,
    /// and the index of its latitude field.
    Position {
        /// Noise time, s since the first position sentence (time of day unwrapped past midnight).
        t: f64,
        /// Latitude the sentence carries, degrees (north positive).
        lat_deg: f64,
        /// Longitude the sentence carries, degrees (east positive).
        lon_deg: f64,
        /// Index of the latitude field (2 in GGA, 3 in RMC), where the rewrite of the position
        /// starts.
        lat_field: usize,
    },
    /// An HDT or THS with a heading, degrees true (clockwise from north, as NMEA gives it).
    Heading {
        /// The heading, degrees true.
        heading_deg: f64,
    },
    /// Anything else (passed on unchanged).
    Other,
}

impl NoiseInjector {
    /// An injector that adds nothing (the sentences still pass through its parse and rewrite).
    pub fn none() -> Self {
        Self::new(None, None, 1.0, 0.0, 0.0, None)
    }

    /// An injector of position noise `position` (m) and heading noise `heading` (degrees,
    /// multiplied by `heading_scale`), played from `position_offset_s` and `heading_offset_s`
    /// into their recordings, s, with an optional deliberate jump.
    pub fn new(
        position: Option<Series<EastNorth>>,
        heading: Option<Series<f64>>,
        heading_scale: f64,
        position_offset_s: f64,
        heading_offset_s: f64,
        jump: Option<Jump>,
    ) -> Self {
        Self {
            position,
            heading,
            heading_scale,
            position_offset_s,
            heading_offset_s,
            jump,
            lies: Lies::default(),
            first_time: None,
            clock: DayClock::default(),
            counters: InjectorCounters::default(),
        }
    }

    /// Adds the lies to tell (none by default).
    pub fn with_lies(mut self, lies: Lies) -> Self {
        self.lies = lies;
        self
    }

    /// Noise time of the latest position sentence (0 before the first).
    pub fn now_s(&self) -> f64 {
        match (self.first_time, self.clock.last()) {
            (Some(f), Some(l)) => l - f,
            _ => 0.0,
        }
    }

    fn position_time(&mut self, tod: TimeOfDay) -> f64 {
        let t = self.clock.unwrap(tod.0);
        t - *self.first_time.get_or_insert(t)
    }

    /// The position offset (noise + jump) at noise time t.
    pub fn position_offset(&self, t: f64) -> EastNorth {
        let mut o = self
            .position
            .as_ref()
            .map_or(EastNorth::default(), |s| s.at(self.position_offset_s, t));
        if let Some(j) = self.jump
            && t >= j.at_s
            && t < j.at_s + j.for_s
        {
            o = o + j.offset;
        }
        o
    }

    /// The recorded position noise alone at noise time t (no jump): what a sensor fault's
    /// `noise` factor scales.
    pub fn position_noise(&self, t: f64) -> EastNorth {
        self.position
            .as_ref()
            .map_or(EastNorth::default(), |s| s.at(self.position_offset_s, t))
    }

    /// For each of `lines`, in order, the noise time [`NoiseInjector::classify`] will give
    /// the first position sentence from it on (itself, or the next), taking nothing in: a
    /// heading sent before its epoch's GGA (as the plant sends it) is dated by that GGA.
    /// None where no position sentence follows in `lines`.
    pub fn forecast_times(&self, lines: &[Vec<u8>]) -> Vec<Option<f64>> {
        let (mut clock, mut first) = (self.clock, self.first_time);
        let mut own: Vec<Option<f64>> = lines
            .iter()
            .map(|line| {
                position_time_of_day(line).map(|tod| {
                    let t = clock.unwrap(tod.0);
                    t - *first.get_or_insert(t)
                })
            })
            .collect();
        let mut next = None;
        for t in own.iter_mut().rev() {
            if t.is_some() {
                next = *t;
            }
            *t = next;
        }
        own
    }

    /// The heading offset at noise time t, degrees.
    pub fn heading_offset(&self, t: f64) -> f64 {
        self.heading
            .as_ref()
            .map_or(0.0, |s| s.at(self.heading_offset_s, t) * self.heading_scale)
    }

    /// Parses a line once, without changing anything (for the fault stage's decisions and
    /// then [`NoiseInjector::rewrite`]).
    pub fn classify(&mut self, line: &[u8]) -> Kind {
        let position =
            |time: Option<TimeOfDay>, lat: Option<f64>, lon: Option<f64>, lat_field| match (
                time, lat, lon,
            ) {
                (Some(t), Some(la), Some(lo)) => Some((t, la, lo, lat_field)),
                _ => None,
            };
        let found = match parse_sentence_with_limit(line, protocol::nmea::MAX_LINE_BYTES) {
            Ok(Sentence::Gga { gga, .. }) => position(gga.time, gga.lat_deg, gga.lon_deg, 2),
            Ok(Sentence::Rmc { rmc, .. }) => position(rmc.time, rmc.lat_deg, rmc.lon_deg, 3),
            Ok(Sentence::Hdt { heading, .. } | Sentence::Ths { heading, .. }) => {
                return heading
                    .heading_deg
                    .map_or(Kind::Other, |h| Kind::Heading { heading_deg: h });
            }
            _ => None,
        };
        match found {
            Some((t, lat_deg, lon_deg, lat_field)) => Kind::Position {
                t: self.position_time(t),
                lat_deg,
                lon_deg,
                lat_field,
            },
            None => Kind::Other,
        }
    }

    /// Appends `line` (without CR/LF) to `out` with the noise for `kind` added, CRLF-ended.
    pub fn rewrite(&mut self, line: &[u8], kind: &Kind, out: &mut Vec<u8>) {
        let rewritten = match *kind {
            Kind::Position {
                t,
                lat_deg,
                lon_deg,
                lat_field,
            } => {
                let o = self.position_offset(t);
                let shift = self
                    .lies
                    .time_shift
                    .filter(|&(_, at, dur)| t >= at && t < at + dur)
                    .map(|(shift, _, _)| shift);
                let done = position_line(line, lat_deg, lon_deg, lat_field, o, shift, out);
                if let Some(b) = self.lies.bursts.as_ref()
                    && lat_field == 2
                    && done.is_some()
                    && b.windows.iter().any(|w| t >= w[0] && t < w[1])
                {
                    for k in 1..=b.count {
                        let step = f64::from(k) * b.time_step_s + shift.unwrap_or(0.0);
                        let lie = o + b.offset;
                        if position_line(line, lat_deg, lon_deg, 2, lie, Some(step), out).is_some()
                        {
                            self.counters.lies_written += 1;
                        }
                    }
                }
                self.counters.positions_rewritten += u64::from(done.is_some());
                done
            }
            Kind::Heading { heading_deg } => {
                let mut text = String::with_capacity(8);
                let now = self.now_s();
                let flip = self
                    .lies
                    .heading_flips
                    .iter()
                    .any(|w| now >= w[0] && now < w[1]);
                let lie = if flip { 180.0 } else { 0.0 };
                push_heading(&mut text, heading_deg + lie + self.heading_offset(now));
                let done = rewrite_fields_into(line, 1, &[&text], out);
                self.counters.headings_rewritten += u64::from(done.is_some());
                done
            }
            Kind::Other => None,
        };
        if rewritten.is_none() {
            self.counters.passed_unchanged += 1;
            out.extend_from_slice(line);
            out.extend_from_slice(b"\r\n");
        }
    }
}
