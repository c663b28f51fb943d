//! The `hil-bridge` process's shell: links in and out (or a pty), the latency and baud-rate
//! queues in wall-clock time, the optional command pass-through, signals, the summary.

use std::collections::VecDeque;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{Context, Result};
use protocol::link::Role;
use protocol::{Link, LinkAddress};
use rand::RngExt;
use serde::Serialize;
use tokio::time::{Instant, sleep_until};

use crate::faults::FaultConfig;
use crate::noise_injector::{Jump, NoiseInjector};
use crate::pipeline::{BaudQueue, CommandPath, GpsPath, PathCounters, Stream, rng_for};
use crate::recorded_noise::{EastNorth, RecordedNoise, horizontal_std};

/// The recording used when a position recording has no heading: Trimble's moving-baseline
/// yaw (`$PTNL,AVR`, 0.31 m baseline, σ ≈ 0.46°), looked for next to the position recording.
pub const HEADING_FALLBACK: &str = "bosch_nmea_navsat_driver_trimble.log";

/// Where the noise comes from, for the summary.
#[derive(Debug, Clone, Serialize, serde::Deserialize, Default)]
pub struct NoiseSummary {
    pub position_source: Option<String>,
    pub position_std_m: Option<f64>,
    pub position_offset_s: f64,
    pub heading_source: Option<String>,
    pub heading_std_deg: Option<f64>,
    /// Heading noise scale factor (1 = the recording's own noise, unscaled).
    pub heading_scale: f64,
    pub heading_offset_s: f64,
}

#[derive(Debug, Clone, Serialize, serde::Deserialize, Default)]
pub struct BridgeSummary {
    pub noise: NoiseSummary,
    pub gps: PathCounters,
    pub commands: Option<PathCounters>,
    pub queue_dropped_chunks: u64,
    pub queue_dropped_bytes: u64,
    /// Chunks dropped because the latency queue was full.
    pub latency_dropped_chunks: u64,
    pub injector: crate::noise_injector::InjectorCounters,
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
    );
    Ok((injector, summary))
}

pub struct Options {
    pub from: LinkAddress,
    /// None: create a pty.
    pub to: Option<LinkAddress>,
    pub noise: Option<PathBuf>,
    pub heading_noise: Option<PathBuf>,
    pub heading_scale: f64,
    pub seed: u64,
    pub faults: FaultConfig,
    pub commands_from: Option<LinkAddress>,
    pub commands_to: Option<LinkAddress>,
}

/// Bytes the latency queue may hold (about 20 minutes of the plant's sentences at 5 Hz).
const MAX_DELAYED_BYTES: usize = 1 << 20;

/// Writes delayed and rate-limited chunks to one link.
struct Outlet {
    link: Link,
    latency: Duration,
    delayed: VecDeque<(Instant, Vec<u8>)>,
    delayed_bytes: usize,
    /// Chunks dropped because the latency queue was full.
    pub delay_dropped: u64,
    baud: Option<BaudQueue>,
    epoch: Instant,
    warned_overload: bool,
    /// Bytes offered to the line, for the load warning.
    offered_bytes: u64,
    warned_load: bool,
}

impl Outlet {
    fn new(link: Link, faults: &FaultConfig, epoch: Instant) -> Self {
        Self {
            link,
            latency: Duration::from_secs_f64(faults.latency_ms / 1e3),
            delayed: VecDeque::new(),
            delayed_bytes: 0,
            delay_dropped: 0,
            baud: faults.baud.map(|b| BaudQueue::new(b, faults.queue_bytes)),
            epoch,
            warned_overload: false,
            offered_bytes: 0,
            warned_load: false,
        }
    }

    async fn accept(&mut self, chunk: Vec<u8>) -> Result<()> {
        if self.latency.is_zero() {
            self.enqueue(chunk).await
        } else if self.delayed_bytes + chunk.len() > MAX_DELAYED_BYTES {
            // A flood into a long latency must not grow memory without bound.
            self.delay_dropped += 1;
            Ok(())
        } else {
            self.delayed_bytes += chunk.len();
            self.delayed
                .push_back((Instant::now() + self.latency, chunk));
            Ok(())
        }
    }

    async fn enqueue(&mut self, chunk: Vec<u8>) -> Result<()> {
        match self.baud.as_mut() {
            None => self
                .link
                .send(&chunk)
                .await
                .with_context(|| format!("writing to {}", self.link.name())),
            Some(q) => {
                let now = self.epoch.elapsed().as_secs_f64();
                self.offered_bytes += chunk.len() as u64;
                let load = self.offered_bytes as f64 / now.max(1e-9);
                if now > 2.0 && load > q.bytes_per_s() && !self.warned_load {
                    tracing::warn!(
                        "the sentence load, {load:.0} B/s, exceeds the line's capacity of {:.0} B/s: the queue will fill and drop",
                        q.bytes_per_s()
                    );
                    self.warned_load = true;
                }
                if !q.push(now, chunk) && !self.warned_overload {
                    tracing::warn!(
                        "the sentence load exceeds the line's capacity ({:.0} B/s): queue full, chunks dropped",
                        q.bytes_per_s()
                    );
                    self.warned_overload = true;
                }
                Ok(())
            }
        }
    }

    fn next_wake(&self) -> Option<Instant> {
        let d = self.delayed.front().map(|d| d.0);
        let b = self
            .baud
            .as_ref()
            .and_then(|q| q.next_ready_at())
            .map(|s| self.epoch + Duration::from_secs_f64(s));
        match (d, b) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
    }

    async fn wake(&mut self) -> Result<()> {
        let now = Instant::now();
        while self.delayed.front().is_some_and(|d| d.0 <= now) {
            if let Some((_, c)) = self.delayed.pop_front() {
                self.delayed_bytes -= c.len();
                self.enqueue(c).await?;
            }
        }
        let t = self.epoch.elapsed().as_secs_f64();
        while let Some(c) = self.baud.as_mut().and_then(|q| q.pop_ready(t)) {
            self.link
                .send(&c)
                .await
                .with_context(|| format!("writing to {}", self.link.name()))?;
        }
        Ok(())
    }
}

async fn wake_at(t: Option<Instant>) {
    match t {
        Some(t) => sleep_until(t).await,
        None => std::future::pending().await,
    }
}

/// Runs the bridge until `shutdown`; `on_ready` is told, once every link is open, the pty's
/// path when one was made.
pub async fn run(
    opts: Options,
    on_ready: impl FnOnce(Option<&str>) -> Result<()>,
    shutdown: impl std::future::Future<Output = ()>,
) -> Result<BridgeSummary> {
    opts.faults
        .validate()
        .map_err(anyhow::Error::msg)
        .context("fault options")?;
    let (injector, noise) = build_injector(
        opts.noise.as_deref(),
        opts.heading_noise.as_deref(),
        opts.heading_scale,
        opts.seed,
        &opts.faults,
    )?;
    let mut gps = GpsPath::new(injector, &opts.faults, opts.seed);
    let mut input = Link::open(&opts.from, Role::Receive)
        .await
        .context("opening --from")?;
    let mut _pty_slave = None;
    let mut pty_path = None;
    let out_link = match &opts.to {
        Some(a) => Link::open(a, Role::Send).await.context("opening --to")?,
        None => {
            let (master, slave) = tokio_serial::SerialStream::pair().context("creating a pty")?;
            let path = tokio_serial::SerialPort::name(&slave).context("the pty has no name")?;
            pty_path = Some(path.clone());
            // Held open so the pty persists whether or not the controller has opened it yet.
            _pty_slave = Some(slave);
            Link::from_serial(master, format!("pty {path}"))
        }
    };
    let epoch = Instant::now();
    let mut outlet = Outlet::new(out_link, &opts.faults, epoch);
    let (mut cmd_in, mut cmd_out, mut cmd_path) = match (&opts.commands_from, &opts.commands_to) {
        (Some(f), Some(t)) => (
            Some(
                Link::open(f, Role::Receive)
                    .await
                    .context("opening --commands-from")?,
            ),
            Some(Outlet::new(
                Link::open(t, Role::Send)
                    .await
                    .context("opening --commands-to")?,
                &opts.faults,
                epoch,
            )),
            Some(CommandPath::new(&opts.faults, opts.seed)),
        ),
        (None, None) => (None, None, None),
        _ => anyhow::bail!("--commands-from and --commands-to go together"),
    };
    tracing::info!(from = input.name(), to = outlet.link.name(), noise = ?noise.position_source, heading = ?noise.heading_source, "bridge running");
    on_ready(pty_path.as_deref())?;
    tokio::pin!(shutdown);
    let (mut buf, mut cbuf) = (vec![0u8; 4096], vec![0u8; 4096]);
    let mut chunks = Vec::new();
    loop {
        let wake_gps = outlet.next_wake();
        let wake_cmd = cmd_out.as_ref().and_then(|o| o.next_wake());
        tokio::select! {
            r = input.recv(&mut buf) => {
                let n = r.with_context(|| format!("reading {}", input.name()))?;
                if n == 0 {
                    tracing::info!("{} closed", input.name());
                    break;
                }
                gps.on_input(&buf[..n], &mut chunks);
                for c in chunks.drain(..) {
                    outlet.accept(c).await?;
                }
            }
            r = async {
                match cmd_in.as_mut() {
                    Some(l) => l.recv(&mut cbuf).await,
                    None => std::future::pending().await,
                }
            } => {
                let n = r.context("reading --commands-from")?;
                if let (Some(p), Some(o)) = (cmd_path.as_mut(), cmd_out.as_mut()) {
                    p.on_input(&cbuf[..n], &mut chunks);
                    for c in chunks.drain(..) {
                        o.accept(c).await?;
                    }
                }
            }
            _ = wake_at(wake_gps) => outlet.wake().await?,
            _ = wake_at(wake_cmd) => if let Some(o) = cmd_out.as_mut() { o.wake().await? },
            _ = &mut shutdown => break,
        }
    }
    let (qc, qb) = outlet
        .baud
        .as_ref()
        .map_or((0, 0), |q| (q.dropped_chunks, q.dropped_bytes));
    Ok(BridgeSummary {
        noise,
        gps: gps.counters,
        commands: cmd_path.map(|p| p.counters),
        queue_dropped_chunks: qc,
        queue_dropped_bytes: qb,
        latency_dropped_chunks: outlet.delay_dropped,
        injector: gps.injector.counters,
    })
}

/// Tells a person the pty (on stderr: stdout carries only the JSON summary) and a supervisor
/// too (the `--ready-file`, with `"pty"`).
pub fn announce_ready(ready_file: Option<&std::path::Path>, pty: Option<&str>) -> Result<()> {
    if let Some(p) = pty {
        let mut err = std::io::stderr().lock();
        let _ = writeln!(err, "pty: {p}");
        let _ = err.flush();
    }
    let extra: Vec<(&str, &str)> = pty.map(|p| ("pty", p)).into_iter().collect();
    protocol::shell::announce_ready(ready_file, &extra).context("writing --ready-file")
}
