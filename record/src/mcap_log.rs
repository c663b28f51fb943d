//! A run's MCAP log, the file Foxglove (and every MCAP reader) opens: the topics the rig
//! writes, their JSON schemas (Foxglove's well-known `foxglove.LocationFix` and
//! `foxglove.PoseInFrame` where one fits, plain JSON Schema otherwise), a writer, and the merge
//! of the processes' logs into one file.
//!
//! Every message is JSON. Log times are UTC nanoseconds of the *simulated* clock (the plant's
//! scenario date and time plus simulated time; the controller's from the fixes' UTC time and
//! the RMC date), so a lockstep run replays in the viewer at its true speed, not at the speed
//! it ran.

use std::collections::{BTreeMap, HashMap};
use std::io::{BufWriter, Seek, Write};
use std::path::{Path, PathBuf};

use serde::Serialize;
use thiserror::Error;

/// Why an MCAP log could not be written, read or merged; file errors name the file.
#[derive(Debug, Error)]
pub enum McapLogError {
    /// The file could not be created or read; also a merge part with a topic that is not
    /// one of [`TOPICS`].
    #[error("MCAP log {path}: {source}")]
    Io {
        /// The log file.
        path: PathBuf,
        /// The file system's error (or the unknown topic, for a merge).
        source: std::io::Error,
    },
    /// The MCAP library refused to write, or could not read, the file.
    #[error("MCAP log {path}: {source}")]
    Mcap {
        /// The log file.
        path: PathBuf,
        /// The `mcap` crate's error.
        source: mcap::McapError,
    },
    /// A message could not be serialised as JSON.
    #[error("MCAP log: {0}")]
    Json(#[from] serde_json::Error),
}

/// A topic: its name, and its schema's name and JSON Schema text.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Topic {
    /// The channel's topic, e.g. `/truth/state`.
    pub name: &'static str,
    /// The schema's name, e.g. `foxglove.LocationFix` or `dp_hil.TruthState`: what Foxglove
    /// picks a panel by.
    pub schema_name: &'static str,
    /// The schema itself, JSON Schema text (encoding `jsonschema`; the messages are `json`).
    pub schema: &'static str,
}

/// foxglove.Time's JSON Schema (a literal, for `concat!`).
macro_rules! time_schema {
    () => {
        r#"{"type":"object","properties":{"sec":{"type":"integer","minimum":0},"nsec":{"type":"integer","minimum":0,"maximum":999999999}}}"#
    };
}

macro_rules! location_fix_schema {
    () => {
        concat!(
            r#"{"title":"foxglove.LocationFix","description":"A navigation satellite fix","type":"object","properties":{"timestamp":"#,
            time_schema!(),
            r#","frame_id":{"type":"string"},"latitude":{"type":"number"},"longitude":{"type":"number"},"altitude":{"type":"number"},"position_covariance":{"type":"array","items":{"type":"number"},"minItems":9,"maxItems":9},"position_covariance_type":{"type":"integer","minimum":0,"maximum":3}}}"#
        )
    };
}

/// Every integration step's truth: pose, velocities, each jet, the weather (the CSV truth
/// log's columns, by name).
pub const TRUTH: Topic = Topic {
    name: "/truth/state",
    schema_name: "dp_hil.TruthState",
    schema: r#"{"title":"dp_hil.TruthState","description":"The plant's state at one integration step (SI units, angles in rad, {I} east-north, psi counter-clockwise from east); jets A, B, C in order","type":"object","properties":{"t_s":{"type":"number"},"x_m":{"type":"number"},"y_m":{"type":"number"},"psi_rad":{"type":"number"},"u_mps":{"type":"number"},"v_mps":{"type":"number"},"r_radps":{"type":"number"},"jets":{"type":"array","items":{"type":"object","properties":{"thrust_cmd_n":{"type":"number"},"thrust_n":{"type":"number"},"azimuth_cmd_rad":{"type":"number"},"azimuth_rad":{"type":"number"},"shaft_speed_rpm":{"type":"number"},"engine_torque_nm":{"type":"number"},"power_kw":{"type":"number"},"energy_kj":{"type":"number"}}}},"disturbances":{"type":"object"}}}"#,
};

/// Every integration step's pose, for Foxglove's 3D panel (frame "local": east, north, up
/// from the site).
pub const TRUTH_POSE: Topic = Topic {
    name: "/truth/pose",
    schema_name: "foxglove.PoseInFrame",
    schema: concat!(
        r#"{"title":"foxglove.PoseInFrame","description":"A timestamped pose in a named frame","type":"object","properties":{"timestamp":"#,
        time_schema!(),
        r#","frame_id":{"type":"string"},"pose":{"type":"object","properties":{"position":{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"}}},"orientation":{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"},"w":{"type":"number"}}}}}}}"#
    ),
};

const SENTENCE: &str = r#"{"title":"dp_hil.NmeaSentence","description":"One NMEA 0183 sentence as it crossed a wire, without its CR LF","type":"object","properties":{"text":{"type":"string"}}}"#;

/// The sentences as the plant published them (one message a sentence).
pub const GPS_PUBLISHED: Topic = Topic {
    name: "/gps/published",
    schema_name: "dp_hil.NmeaSentence",
    schema: SENTENCE,
};

/// The sentences as the bridge passed them on (after its noise and faults, before its latency
/// and baud queues): `hil-bridge --mcap`, for by-hand runs.
pub const GPS_BRIDGED: Topic = Topic {
    name: "/gps/bridged",
    schema_name: "dp_hil.NmeaSentence",
    schema: SENTENCE,
};

/// The antenna's true position at each fix, for the Map panel.
pub const GPS_PUBLISHED_FIX: Topic = Topic {
    name: "/gps/published/fix",
    schema_name: "foxglove.LocationFix",
    schema: location_fix_schema!(),
};

/// The sentences as the controller received them (after the bridge's noise and faults).
pub const GPS_RECEIVED: Topic = Topic {
    name: "/gps/received",
    schema_name: "dp_hil.NmeaSentence",
    schema: SENTENCE,
};

/// The fixes the controller took, for the Map panel beside the published ones.
pub const GPS_RECEIVED_FIX: Topic = Topic {
    name: "/gps/received/fix",
    schema_name: "foxglove.LocationFix",
    schema: location_fix_schema!(),
};

/// The controller's estimate, demand and allocation at each fix.
pub const CONTROLLER: Topic = Topic {
    name: "/controller/fix",
    schema_name: "dp_hil.ControllerFix",
    schema: r#"{"title":"dp_hil.ControllerFix","description":"One fix through the controller: measured and filtered pose in {I} (x_m, y_m, psi_rad), the filtered rate, the demanded and achieved body force (fx_n, fy_n, nz_nm), the allocation's scale","type":"object","properties":{"fix_time_s":{"type":"number"},"measured":{"type":"array","items":{"type":"number"}},"filtered":{"type":"array","items":{"type":"number"}},"rate":{"type":"array","items":{"type":"number"}},"demanded":{"type":"array","items":{"type":"number"}},"achieved":{"type":"array","items":{"type":"number"}},"scale":{"type":"number"}}}"#,
};

const COMMAND: &str = r#"{"title":"dp_hil.JetCommand","description":"A command to jets A, B, C: thrust N and azimuth rad in {B}; the wire's own bytes (a frame as hex, or the ADAM-4024 lines)","type":"object","properties":{"seq":{"type":"integer"},"fix_time_ms":{"type":"integer"},"safe_state":{"type":"boolean"},"thrust_n":{"type":"array","items":{"type":"number"}},"azimuth_rad":{"type":"array","items":{"type":"number"}},"wire":{"type":"string"}}}"#;

/// Every command as the controller sent it.
pub const COMMAND_SENT: Topic = Topic {
    name: "/jets/command/sent",
    schema_name: "dp_hil.JetCommand",
    schema: COMMAND,
};

/// Every command as the plant applied it (after decoding, checks, clamping, the DAC).
pub const COMMAND_APPLIED: Topic = Topic {
    name: "/jets/command/applied",
    schema_name: "dp_hil.JetCommand",
    schema: COMMAND,
};

/// Every alarm sentence (IEC 61162-1 ALR) the controller sent: a change, or an active alarm's
/// repeat.
pub const ALERTS: Topic = Topic {
    name: "/controller/alerts",
    schema_name: "dp_hil.Alert",
    schema: r#"{"title":"dp_hil.Alert","description":"One ALR sentence as the controller sent it: the alarm's number and condition, its acknowledge state, its text, the time of its last change (UTC time of day, s) and the sentence itself","type":"object","properties":{"alarm":{"type":"integer"},"active":{"type":"boolean"},"acknowledged":{"type":"boolean"},"description":{"type":"string"},"changed_time_of_day_s":{"type":["number","null"]},"text":{"type":"string"}}}"#,
};

/// Every topic the rig writes: the names [`topic`] knows, and all that a merge accepts.
pub const TOPICS: [Topic; 11] = [
    TRUTH,
    TRUTH_POSE,
    GPS_PUBLISHED,
    GPS_BRIDGED,
    GPS_PUBLISHED_FIX,
    GPS_RECEIVED,
    GPS_RECEIVED_FIX,
    CONTROLLER,
    COMMAND_SENT,
    COMMAND_APPLIED,
    ALERTS,
];

/// `foxglove.Time` of UTC nanoseconds.
pub fn foxglove_time(ns: u64) -> serde_json::Value {
    serde_json::json!({ "sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000 })
}

/// A `foxglove.LocationFix` (covariance: the position's variance on the diagonal, east,
/// north, up, type 1 "approximated"; 0 "unknown" when none is given).
pub fn location_fix(
    ns: u64,
    frame: &str,
    lat: f64,
    lon: f64,
    alt: f64,
    sigma_m: Option<f64>,
) -> serde_json::Value {
    let (cov, kind) = match sigma_m {
        Some(s) => {
            let v = s * s;
            ([v, 0.0, 0.0, 0.0, v, 0.0, 0.0, 0.0, v], 1)
        }
        None => ([0.0; 9], 0),
    };
    serde_json::json!({
        "timestamp": foxglove_time(ns),
        "frame_id": frame,
        "latitude": lat,
        "longitude": lon,
        "altitude": alt,
        "position_covariance": cov,
        "position_covariance_type": kind,
    })
}

/// A `foxglove.PoseInFrame` of a planar pose (yaw about up).
pub fn planar_pose(ns: u64, frame: &str, x: f64, y: f64, yaw: f64) -> serde_json::Value {
    let (s, c) = (yaw / 2.0).sin_cos();
    serde_json::json!({
        "timestamp": foxglove_time(ns),
        "frame_id": frame,
        "pose": {
            "position": { "x": x, "y": y, "z": 0.0 },
            "orientation": { "x": 0.0, "y": 0.0, "z": s, "w": c },
        },
    })
}

/// UTC nanoseconds since 1970 of a civil date plus `seconds` (see
/// [`protocol::nmea::Date::unix_ns`]).
pub fn utc_ns(year: u16, month: u8, day: u8, seconds: f64) -> u64 {
    protocol::nmea::Date { year, month, day }.unix_ns(seconds)
}

/// The receivers' own clock read off a stream of sentences, for a log's times where nothing
/// else tells the time (the bridge): the last GGA or RMC time of day, on the last RMC's date
/// (1970-01-01 before one).
#[derive(Debug, Clone, Copy, Default)]
pub struct SentenceClock {
    date: Option<(protocol::nmea::Date, f64)>,
    time_of_day_s: Option<f64>,
}

impl SentenceClock {
    /// Takes a sentence's time (and an RMC's date) in.
    pub fn observe(&mut self, line: &[u8]) {
        use protocol::nmea::Sentence;
        match protocol::nmea::parse_sentence(line) {
            Ok(Sentence::Gga { gga, .. }) => {
                if let Some(t) = gga.time {
                    self.time_of_day_s = Some(t.0);
                }
            }
            Ok(Sentence::Rmc { rmc, .. }) => {
                if let Some(t) = rmc.time {
                    self.time_of_day_s = Some(t.0);
                    if let Some(d) = rmc.date {
                        self.date = Some((d, t.0));
                    }
                }
            }
            _ => {}
        }
    }

    /// UTC nanoseconds of the last time seen (0 before any).
    pub fn utc_ns(&self) -> u64 {
        self.time_of_day_s
            .map_or(0, |t| protocol::nmea::Date::unix_ns_near(self.date, t))
    }
}

/// Sentences on a topic, logged at the time the stream itself gives ([`SentenceClock`]): the
/// lines completed by one call share the time of the latest GGA or RMC among them, so an
/// epoch's HDT, which carries no time and comes first, is logged with its GGA. Lines may span
/// calls.
pub struct SentenceLog {
    log: McapLog,
    topic: Topic,
    framer: protocol::nmea::LineFramer,
    clock: SentenceClock,
    lines: Vec<String>,
}

impl SentenceLog {
    /// Creates (or truncates) the MCAP file at `path` for sentences on `topic`.
    pub fn create(path: &Path, topic: Topic) -> Result<Self, McapLogError> {
        Ok(Self {
            log: McapLog::create(path)?,
            topic,
            framer: protocol::nmea::LineFramer::new(),
            clock: SentenceClock::default(),
            lines: Vec::new(),
        })
    }

    /// Feeds bytes of the sentence stream: each line they complete is logged as one message,
    /// `{"text": …}` without its CR LF, at the stream's own time after these bytes.
    pub fn on_bytes(&mut self, bytes: &[u8]) -> Result<(), McapLogError> {
        let (clock, lines) = (&mut self.clock, &mut self.lines);
        self.framer.push(bytes, |line| {
            clock.observe(line);
            lines.push(String::from_utf8_lossy(line).into_owned());
        });
        let t = self.clock.utc_ns();
        for text in self.lines.drain(..) {
            self.log
                .write(&self.topic, t, &serde_json::json!({ "text": text }))?;
        }
        Ok(())
    }

    /// Writes the summary and index and closes the file; returns the messages written.
    pub fn finish(self) -> Result<u64, McapLogError> {
        self.log.finish()
    }
}

/// An MCAP file being written.
pub struct McapLog<W: Write + Seek = BufWriter<std::fs::File>> {
    writer: mcap::Writer<W>,
    channels: HashMap<&'static str, u16>,
    path: PathBuf,
    sequence: u32,
    /// Messages written so far.
    pub messages: u64,
}

fn options() -> mcap::WriteOptions {
    mcap::WriteOptions::new()
        .profile("")
        .library(concat!("dp-hil ", env!("CARGO_PKG_VERSION")))
        .compression(Some(mcap::Compression::Zstd))
}

impl McapLog {
    /// Creates (or truncates) `path` and writes the header.
    pub fn create(path: &Path) -> Result<Self, McapLogError> {
        let f = std::fs::File::create(path).map_err(|source| McapLogError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::new(BufWriter::new(f), path)
    }
}

impl<W: Write + Seek> McapLog<W> {
    fn new(w: W, path: &Path) -> Result<Self, McapLogError> {
        let writer = options().create(w).map_err(|source| McapLogError::Mcap {
            path: path.to_path_buf(),
            source,
        })?;
        Ok(Self {
            writer,
            channels: HashMap::new(),
            path: path.to_path_buf(),
            sequence: 0,
            messages: 0,
        })
    }

    fn err(&self) -> impl Fn(mcap::McapError) -> McapLogError + '_ {
        |source| McapLogError::Mcap {
            path: self.path.clone(),
            source,
        }
    }

    fn channel(&mut self, topic: &Topic) -> Result<u16, McapLogError> {
        if let Some(&id) = self.channels.get(topic.name) {
            return Ok(id);
        }
        let schema = self
            .writer
            .add_schema(topic.schema_name, "jsonschema", topic.schema.as_bytes())
            .map_err(|source| McapLogError::Mcap {
                path: self.path.clone(),
                source,
            })?;
        let id = self
            .writer
            .add_channel(schema, topic.name, "json", &BTreeMap::new())
            .map_err(|source| McapLogError::Mcap {
                path: self.path.clone(),
                source,
            })?;
        self.channels.insert(topic.name, id);
        Ok(id)
    }

    /// Writes `message` (serialised as JSON) on `topic` at `log_time_ns`.
    pub fn write(
        &mut self,
        topic: &Topic,
        log_time_ns: u64,
        message: &impl Serialize,
    ) -> Result<(), McapLogError> {
        let data = serde_json::to_vec(message)?;
        self.write_json(topic, log_time_ns, &data)
    }

    /// Writes bytes that already are the JSON of a message.
    pub fn write_json(
        &mut self,
        topic: &Topic,
        log_time_ns: u64,
        data: &[u8],
    ) -> Result<(), McapLogError> {
        let channel_id = self.channel(topic)?;
        self.sequence = self.sequence.wrapping_add(1);
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence: self.sequence,
            log_time: log_time_ns,
            publish_time: log_time_ns,
        };
        self.writer
            .write_to_known_channel(&header, data)
            .map_err(self.err())?;
        self.messages += 1;
        Ok(())
    }

    /// Writes the summary and index, flushes, closes.
    pub fn finish(mut self) -> Result<u64, McapLogError> {
        self.writer.finish().map_err(self.err())?;
        Ok(self.messages)
    }
}

/// The topic of a name, if it is one of the rig's.
pub fn topic(name: &str) -> Option<Topic> {
    TOPICS.iter().copied().find(|t| t.name == name)
}

/// Writes `out` with every message of `parts` (the processes' own logs), ordered by log time
/// (equal times keep the parts' order: the plant's publication before the controller's
/// reading of it). Topics that are not the rig's are refused, not dropped silently.
pub fn merge(parts: &[PathBuf], out: &Path) -> Result<u64, McapLogError> {
    let mut all: Vec<(u64, usize, Topic, Vec<u8>)> = Vec::new();
    for (k, p) in parts.iter().enumerate() {
        let bytes = std::fs::read(p).map_err(|source| McapLogError::Io {
            path: p.clone(),
            source,
        })?;
        let stream = mcap::MessageStream::new(&bytes).map_err(|source| McapLogError::Mcap {
            path: p.clone(),
            source,
        })?;
        for m in stream {
            let m = m.map_err(|source| McapLogError::Mcap {
                path: p.clone(),
                source,
            })?;
            let t = topic(&m.channel.topic).ok_or_else(|| McapLogError::Io {
                path: p.clone(),
                source: std::io::Error::other(format!("unknown topic {}", m.channel.topic)),
            })?;
            all.push((m.log_time, k, t, m.data.into_owned()));
        }
    }
    all.sort_by_key(|(t, k, _, _)| (*t, *k));
    let mut log = McapLog::create(out)?;
    for (t, _, topic, data) in &all {
        log.write_json(topic, *t, data)?;
    }
    log.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schemas_are_json_and_times_are_utc() {
        for t in TOPICS {
            let v: serde_json::Value = serde_json::from_str(t.schema).unwrap();
            assert_eq!(v["title"], t.schema_name, "{}", t.name);
        }
        // 2026-06-01 12:00:00 UTC.
        assert_eq!(utc_ns(2026, 6, 1, 43_200.0), 1_780_315_200 * 1_000_000_000);
        assert_eq!(utc_ns(1970, 1, 1, 1.5), 1_500_000_000);
        let p = planar_pose(5, "local", 1.0, 2.0, std::f64::consts::PI);
        assert!((p["pose"]["orientation"]["z"].as_f64().unwrap() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn a_sentence_log_takes_its_times_from_the_sentences() {
        let dir = std::env::temp_dir().join(format!("mcap-s-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("s.mcap");
        let mut log = SentenceLog::create(&p, GPS_BRIDGED).unwrap();
        let rmc =
            protocol::nmea::sentence("GPRMC,120000.00,A,3637.2,N,02134.8,E,0.1,90.0,010626,,,A");
        let gga =
            protocol::nmea::sentence("GPGGA,120000.20,3637.2,N,02134.8,E,1,12,0.8,3.0,M,26.7,M,,");
        let bytes = format!("{rmc}{gga}$GPHDT,80.0,T*0B\r\n");
        // Split mid-sentence: lines span calls.
        let (a, b) = bytes.as_bytes().split_at(30);
        log.on_bytes(a).unwrap();
        log.on_bytes(b).unwrap();
        assert_eq!(log.finish().unwrap(), 3);
        let data = std::fs::read(&p).unwrap();
        let times: Vec<u64> = mcap::MessageStream::new(&data)
            .unwrap()
            .map(|m| m.unwrap().log_time)
            .collect();
        let noon = utc_ns(2026, 6, 1, 43_200.0);
        // The first call completes nothing; the second the RMC (12:00:00.00), the GGA
        // (12:00:00.20) and the HDT: all three at the latest time among them.
        assert_eq!(times, vec![noon + 200_000_000; 3]);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_log_reads_back_and_merges_in_time_order() {
        let dir = std::env::temp_dir().join(format!("mcap-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let (a, b, m) = (dir.join("a.mcap"), dir.join("b.mcap"), dir.join("m.mcap"));
        let mut la = McapLog::create(&a).unwrap();
        la.write(&GPS_PUBLISHED, 20, &serde_json::json!({"text": "$A"}))
            .unwrap();
        la.write(&GPS_PUBLISHED, 10, &serde_json::json!({"text": "$B"}))
            .unwrap();
        assert_eq!(la.finish().unwrap(), 2);
        let mut lb = McapLog::create(&b).unwrap();
        lb.write(&CONTROLLER, 15, &serde_json::json!({"scale": 1.0}))
            .unwrap();
        lb.finish().unwrap();
        assert_eq!(merge(&[a, b], &m).unwrap(), 3);
        let bytes = std::fs::read(&m).unwrap();
        let got: Vec<(u64, String)> = mcap::MessageStream::new(&bytes)
            .unwrap()
            .map(|m| {
                let m = m.unwrap();
                (m.log_time, m.channel.topic.clone())
            })
            .collect();
        assert_eq!(
            got,
            vec![
                (10, "/gps/published".into()),
                (15, "/controller/fix".into()),
                (20, "/gps/published".into())
            ]
        );
        assert!(merge(&[dir.join("missing.mcap")], &dir.join("x.mcap")).is_err());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
