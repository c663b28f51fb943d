//! What the bridge is built from and what it reports, without any IO loop: the noise
//! injector assembled from the recordings (read from files, once), and the summary types the
//! process writes and the rig reads back.

use std::path::Path;

use anyhow::Result;
use rand::RngExt;
use serde::Serialize;

use crate::faults::FaultConfig;
use crate::noise_injector::{Jump, NoiseInjector};
use crate::pipeline::{PathCounters, Stream, rng_for};
use crate::recorded_noise::{EastNorth, RecordedNoise, horizontal_std};
use crate::sensor_faults::{SensorFaultCounters, SensorNames, SensorTimeline};

/// The recording used when a position recording has no heading: Trimble's moving-baseline
/// yaw (`$PTNL,AVR`, 0.31 m baseline, σ ≈ 0.46°), looked for next to the position recording.
pub const HEADING_FALLBACK: &str = "bosch_nmea_navsat_driver_trimble.log";

/// Where the noise comes from, for the summary.
#[derive(Debug, Clone, Serialize, serde::Deserialize, Default)]
pub struct NoiseSummary {
    /// The position recording's path; None for no position noise.
    pub position_source: Option<String>,
    /// Horizontal standard deviation of the position noise, √(σ_E² + σ_N²), m.
    pub position_std_m: Option<f64>,
    /// Where in the position recording playback starts, s (drawn from the seed; the record
    /// plays ping-pong, so within twice its length).
    pub position_offset_s: f64,
    /// The heading recording's path; None for no heading noise.
    pub heading_source: Option<String>,
    /// RMS of the heading noise as sent (scaled), degrees.
    pub heading_std_deg: Option<f64>,
    /// Heading noise scale factor (1 = the recording's own noise, unscaled).
    pub heading_scale: f64,
    /// Where in the heading recording playback starts, s (drawn from the seed).
    pub heading_offset_s: f64,
}

/// What the bridge did during a run: the JSON it prints on stdout at the end and the rig
/// reads back.
#[derive(Debug, Clone, Serialize, serde::Deserialize, Default)]
pub struct BridgeSummary {
    /// Where the noise came from.
    pub noise: NoiseSummary,
    /// What the GPS path did.
    pub gps: PathCounters,
    /// What the command path did; None without a command pass-through.
    pub commands: Option<PathCounters>,
    /// Chunks the baud-rate-limited queue of the GPS line dropped because it was full.
    pub queue_dropped_chunks: u64,
    /// Bytes in those chunks.
    pub queue_dropped_bytes: u64,
    /// Chunks dropped because the latency queue was full.
    pub latency_dropped_chunks: u64,
    /// Bytes a pty held for a reader that was not there, discarded (see `PTY_BACKLOG_BYTES`).
    #[serde(default)]
    pub pty_backlog_dropped_bytes: u64,
    /// Episodes of a second writer on `--from` or `--commands-from` (a `tcp-server://`
    /// connection, or a `udp://` sender without `?from=`, sending while another was live).
    #[serde(default)]
    pub second_writers: u64,
    /// Lines a live TCP `--from` or `--commands-from` dropped because the bridge was behind
    /// (more than two epochs unread, the older ones go).
    #[serde(default)]
    pub input_backlog_dropped_lines: u64,
    /// The bridge process's peak resident memory, MB.
    #[serde(default)]
    pub peak_rss_mb: Option<f64>,
    /// What the noise injector did.
    pub injector: crate::noise_injector::InjectorCounters,
    /// What the named sensors' faults did (`[[faults.sensor]]`, `--sensor-fault`).
    #[serde(default)]
    pub sensor_faults: SensorFaultCounters,
    /// Each suite sensor's path (`--path`), in order; empty without a suite.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub suite: Vec<crate::suite::SuitePathSummary>,
    /// Untimed suite datagrams dropped while held for a fix (see `suite::MAX_HELD`).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub suite_held_dropped: u64,
}

fn is_zero(n: &u64) -> bool {
    *n == 0
}

/// The GPS path with the noise and faults of these options, its sensors under the default
/// names (`gnss1`, `compass`, `wind`): what the bridge process and `hil sim` both put between
/// the plant and the controller.
pub fn gps_path(
    noise: Option<&Path>,
    heading_noise: Option<&Path>,
    heading_scale: f64,
    seed: u64,
    faults: &FaultConfig,
) -> Result<(crate::pipeline::GpsPath, NoiseSummary)> {
    gps_path_named(
        noise,
        heading_noise,
        heading_scale,
        seed,
        faults,
        &SensorNames::default(),
    )
}

/// [`gps_path`] for a path whose sensors have these names: it takes the `[[faults.sensor]]`
/// entries that name them, and refuses one that does not fit its sensor.
pub fn gps_path_named(
    noise: Option<&Path>,
    heading_noise: Option<&Path>,
    heading_scale: f64,
    seed: u64,
    faults: &FaultConfig,
    names: &SensorNames,
) -> Result<(crate::pipeline::GpsPath, NoiseSummary)> {
    let sensors = SensorTimeline::for_path(&faults.sensor, names)?;
    let (injector, summary) = build_injector(noise, heading_noise, heading_scale, seed, faults)?;
    Ok((
        crate::pipeline::GpsPath::new(injector, faults, seed).with_sensor_faults(sensors),
        summary,
    ))
}

/// Builds the injector from the noise options: `noise` = None for no position noise.
pub fn build_injector(
    noise: Option<&Path>,
    heading_noise: Option<&Path>,
    heading_scale: f64,
    seed: u64,
    faults: &FaultConfig,
) -> Result<(NoiseInjector, NoiseSummary)> {
    let mut summary = NoiseSummary {
        heading_scale,
        ..Default::default()
    };
    let position = match noise {
        Some(p) => {
            let rec = RecordedNoise::load(p)?;
            let series = rec.require_position()?.clone();
            summary.position_source = Some(p.display().to_string());
            summary.position_std_m = Some(horizontal_std(&series));
            Some((rec, series))
        }
        None => None,
    };
    let heading = match heading_noise {
        Some(h) => {
            let rec = RecordedNoise::load(h)?;
            Some((h.display().to_string(), rec.require_heading()?.clone()))
        }
        None => match position.as_ref() {
            Some((rec, _)) if rec.heading_deg.is_some() => {
                rec.heading_deg.clone().map(|s| (rec.source.clone(), s))
            }
            Some(_) => {
                let fallback = noise
                    .and_then(|p| p.parent())
                    .map(|d| d.join(HEADING_FALLBACK));
                match fallback.filter(|f| f.exists()) {
                    Some(f) => {
                        let rec = RecordedNoise::load(&f)?;
                        Some((f.display().to_string(), rec.require_heading()?.clone()))
                    }
                    None => None,
                }
            }
            None => None,
        },
    };
    let mut rng = rng_for(seed, Stream::NoiseOffsets);
    let pos_series = position.map(|p| p.1);
    if let Some(s) = &pos_series {
        summary.position_offset_s = rng.random::<f64>() * 2.0 * s.duration();
    }
    let head_series = heading.map(|(src, s)| {
        summary.heading_source = Some(src);
        let n = s.v.len() as f64;
        summary.heading_std_deg =
            Some((s.v.iter().map(|v| v * v).sum::<f64>() / n).sqrt() * heading_scale);
        summary.heading_offset_s = rng.random::<f64>() * 2.0 * s.duration();
        s
    });
    let jump = (faults.jump_m > 0.0 && faults.jump_for_s > 0.0).then(|| {
        let (s, c) = faults.jump_direction_deg.to_radians().sin_cos();
        Jump {
            at_s: faults.jump_at_s,
            for_s: faults.jump_for_s,
            offset: EastNorth {
                east: faults.jump_m * c,
                north: faults.jump_m * s,
            },
        }
    });
    let injector = NoiseInjector::new(
        pos_series,
        head_series,
        heading_scale,
        summary.position_offset_s,
        summary.heading_offset_s,
        jump,
    )
    .with_lies(crate::noise_injector::Lies {
        heading_flips: faults.heading_flip_windows.clone(),
        time_shift: (faults.time_shift_s != 0.0 && faults.time_shift_for_s > 0.0).then_some((
            faults.time_shift_s,
            faults.time_shift_at_s,
            faults.time_shift_for_s,
        )),
        bursts: (!faults.lie_burst_windows.is_empty() && faults.lie_burst_count > 0).then(|| {
            let (s, c) = faults.lie_burst_direction_deg.to_radians().sin_cos();
            crate::noise_injector::LieBursts {
                windows: faults.lie_burst_windows.clone(),
                count: faults.lie_burst_count,
                offset: EastNorth {
                    east: faults.lie_burst_m * c,
                    north: faults.lie_burst_m * s,
                },
                time_step_s: faults.lie_burst_time_step_s,
            }
        }),
    });
    Ok((injector, summary))
}

/// The suite's gyrocompass, by the name `[sensors.gyro]` gives it (the plant's `gyro`).
pub const SUITE_GYRO: &str = "gyro";

/// The position role of the gyro's and wind sensor's shared path: a name no sensor has, so no
/// `[[faults.sensor]]` entry acts there as a position's.
const SUITE_SENSOR_POSITION: &str = "suite-position";

/// Each further GNSS receiver's GPS path (`[[sensors.gnss]]`, `names` in the scenario's
/// order), as the in-process rig and the bridge process both build them: the same recording
/// (`noise`, the one stationary receiver there is) played from its own offset, spread evenly
/// round the recording's ping-pong loop from the primary's (`primary_offset_s`): with three
/// receivers 436 s apart in the 654 s ZED-F9P record, far beyond its noise's correlation time
/// (offsets drawn at random can land a second apart, as seed 16's did: the same noise twice,
/// which no vote can tell from agreement). Side by side on one platform the receivers see
/// different multipath, which the offsets stand for; the atmosphere they share is a common
/// error that no voting can see, and it is left out. No path faults (`[faults]` is the
/// primary's path's); the `faults.sensor` entries naming a receiver act on its path.
pub fn suite_gnss_paths(
    noise: Option<&Path>,
    seed: u64,
    faults: &FaultConfig,
    names: &[String],
    primary_offset_s: f64,
) -> Result<Vec<crate::pipeline::GpsPath>> {
    let series = match noise {
        Some(p) => {
            let rec = RecordedNoise::load(p)?;
            Some(rec.require_position()?.clone())
        }
        None => None,
    };
    let n = names.len() + 1;
    names
        .iter()
        .enumerate()
        .map(|(i, name)| {
            let offset_s = series.as_ref().map_or(0.0, |s| {
                let lap = 2.0 * s.duration();
                (primary_offset_s + (i + 1) as f64 * lap / n as f64).rem_euclid(lap)
            });
            let injector = NoiseInjector::new(series.clone(), None, 1.0, offset_s, 0.0, None);
            // Its position role is the receiver; the other two roles' names are its own, so
            // nothing else acts here.
            let names = SensorNames {
                position: name.clone(),
                heading: format!("{name}-heading"),
                wind: format!("{name}-wind"),
            };
            let timeline = SensorTimeline::for_path(&faults.sensor, &names)?;
            Ok(crate::pipeline::GpsPath::new(
                injector,
                &FaultConfig::default(),
                record::seeds::receiver_seed(seed, i),
            )
            .with_sensor_faults(timeline))
        })
        .collect()
}

/// The path of the suite's gyro and wind sensor (one path for both): no noise (they model
/// their own errors in the plant), and the `faults.sensor` entries naming `gyro` or `wind` (a
/// frozen gyro, a lost wind sensor). Their sentences carry no time: the caller dates them
/// (`GpsPath::on_input_at`).
pub fn suite_sensor_path(seed: u64, faults: &FaultConfig) -> Result<crate::pipeline::GpsPath> {
    let names = SensorNames {
        position: SUITE_SENSOR_POSITION.into(),
        heading: SUITE_GYRO.into(),
        wind: crate::sensor_faults::DEFAULT_WIND_SENSOR.into(),
    };
    let timeline = SensorTimeline::for_path(&faults.sensor, &names)?;
    Ok(
        crate::pipeline::GpsPath::new(NoiseInjector::none(), &FaultConfig::default(), seed)
            .with_sensor_faults(timeline),
    )
}
