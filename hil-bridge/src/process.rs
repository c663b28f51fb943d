//! The `hil-bridge` process's shell: links in and out (or a pty), the latency and baud-rate
//! queues in wall-clock time, the optional command pass-through, signals, the summary.

use std::io::Write as _;
use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result};
use links::link::Role;
use links::{Link, LinkAddress};
use tokio::time::Instant;

use crate::faults::FaultConfig;
use links::SerialLine;

use crate::pipeline::{CommandPath, LatencyQueue};

pub use crate::setup::{BridgeSummary, HEADING_FALLBACK, NoiseSummary, build_injector};

/// The bridge's options (from its command line): the links, the noise, the faults.
pub struct Options {
    /// Where the GPS sentences come from (the plant, a receiver, a replay).
    pub from: LinkAddress,
    /// None: create a pty.
    pub to: Option<LinkAddress>,
    /// Recording for the position noise; None for no position noise.
    pub noise: Option<PathBuf>,
    /// Recording for the heading noise; None to take the position recording's own (or the
    /// [`HEADING_FALLBACK`] next to it).
    pub heading_noise: Option<PathBuf>,
    /// Multiplies the heading noise (1 = the recording's own).
    pub heading_scale: f64,
    /// Seeds the noise offsets and the faults' draws (a run is reproducible from it).
    pub seed: u64,
    /// The faults to inject on the paths.
    pub faults: FaultConfig,
    /// Where the controller's command frames come from; given with `commands_to`.
    pub commands_from: Option<LinkAddress>,
    /// Where the command frames are sent on (the plant); given with `commands_from`.
    pub commands_to: Option<LinkAddress>,
    /// Log the sentences passed on (after noise and faults) to this MCAP file.
    pub mcap: Option<PathBuf>,
    /// The names of the sensors whose sentences this bridge carries (which
    /// `[[faults.sensor]]` entries are its own).
    pub sensor_names: crate::sensor_faults::SensorNames,
    /// The sensor suite's paths (`--path NAME=IN,OUT`), each from its own input to its own
    /// output, in the scenario's order (see [`crate::suite`]).
    pub suite: Vec<SuitePath>,
}

/// One suite sensor's path through the bridge: its name, where its sentences come from and
/// where they go.
#[derive(Debug, Clone, PartialEq)]
pub struct SuitePath {
    /// The sensor (`gnss2`, …, `gyro`, `wind`).
    pub name: String,
    /// Where its sentences come from (the plant's `--sensor NAME=…`).
    pub from: LinkAddress,
    /// Where they go (the controller's `--reference NAME=…`, `--gyro`, `--wind`).
    pub to: LinkAddress,
}

/// The suite's links and paths in the bridge's loop.
struct Suite {
    paths: crate::suite::SuitePaths,
    /// The inputs still open, each with its buffer and its sensor's index in `which`.
    inputs: Vec<Link>,
    which: Vec<usize>,
    outputs: Vec<Link>,
    bufs: Vec<Vec<u8>>,
    out: Vec<(usize, Vec<u8>)>,
    /// The primary's last fix: its time (s from the first fix) and when it came.
    last_fix: Option<(f64, Instant)>,
    /// When the untimed datagrams held now go out undated by a fix.
    hold_until: Option<Instant>,
}

impl Suite {
    async fn open(specs: &[SuitePath], paths: crate::suite::SuitePaths) -> Result<Self> {
        let (mut inputs, mut outputs) = (Vec::new(), Vec::new());
        for p in specs {
            inputs.push(
                Link::open(&p.from, Role::Receive)
                    .await
                    .with_context(|| format!("opening --path {}'s input {}", p.name, p.from))?,
            );
            outputs.push(
                Link::open(&p.to, Role::Send)
                    .await
                    .with_context(|| format!("opening --path {}'s output {}", p.name, p.to))?,
            );
        }
        Ok(Self {
            paths,
            which: (0..inputs.len()).collect(),
            bufs: vec![vec![0u8; 4096]; inputs.len()],
            inputs,
            outputs,
            out: Vec::new(),
            last_fix: None,
            hold_until: None,
        })
    }

    /// Input `k` has ended: it is read no more (its sensor's path stays, idle).
    fn close(&mut self, k: usize) {
        self.inputs.remove(k);
        self.which.remove(k);
        self.bufs.remove(k);
    }

    /// One datagram of input `k`, held for the primary's fix (see [`crate::suite`]).
    // The hold's deadline is wall-clock time.
    #[allow(clippy::disallowed_methods)]
    fn take(&mut self, k: usize, n: usize) {
        self.paths.hold(self.which[k], &self.bufs[k][..n]);
        if self.hold_until.is_none() {
            self.hold_until = Some(Instant::now() + Duration::from_secs_f64(crate::suite::HOLD_S));
        }
    }

    /// Every datagram waiting on the suite's inputs now, held: called as the primary's
    /// datagram comes, so the epoch's suite (which the plant wrote first) goes on before it.
    fn drain(&mut self) -> Result<()> {
        for k in 0..self.inputs.len() {
            while let Some(n) = {
                let (link, buf) = (&mut self.inputs[k], &mut self.bufs[k]);
                link.try_recv(buf)
                    .with_context(|| format!("reading {}", link.name()))?
            } {
                self.take(k, n);
            }
        }
        Ok(())
    }

    /// The held datagrams through their paths (the untimed dated `t_s`), on to their outputs.
    async fn release(&mut self, t_s: f64) -> Result<()> {
        self.hold_until = None;
        self.paths.release(t_s, &mut self.out);
        self.flush().await
    }

    /// No primary fix came in [`crate::suite::HOLD_S`]: the held go on, the untimed dated by
    /// the last fix's time and the wall time since (the time since the start before any fix).
    async fn release_undated(&mut self, start: Instant) -> Result<()> {
        let t = match self.last_fix {
            Some((t, at)) => t + at.elapsed().as_secs_f64(),
            None => start.elapsed().as_secs_f64(),
        };
        self.release(t).await
    }

    async fn flush(&mut self) -> Result<()> {
        for (i, c) in self.out.drain(..) {
            let link = &mut self.outputs[i];
            link.send(&c)
                .await
                .with_context(|| format!("writing to {}", link.name()))?;
        }
        Ok(())
    }
}

/// Bytes the latency queue may hold (about 20 minutes of the plant's sentences at 5 Hz).
const MAX_DELAYED_BYTES: usize = 1 << 20;

/// Writes delayed and rate-limited chunks to one link: the IO around the sans-IO
/// [`LatencyQueue`] and [`SerialLine`], on one clock (seconds since `epoch`).
struct Outlet {
    link: Link,
    delay: Option<LatencyQueue>,
    baud: Option<SerialLine>,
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
            delay: (faults.latency_ms > 0.0)
                .then(|| LatencyQueue::new(faults.latency_ms / 1e3, MAX_DELAYED_BYTES)),
            baud: faults
                .baud
                .map(|b| SerialLine::new(b).with_capacity(faults.queue_bytes)),
            epoch,
            warned_overload: false,
            offered_bytes: 0,
            warned_load: false,
        }
    }

    fn now(&self) -> f64 {
        self.epoch.elapsed().as_secs_f64()
    }

    fn delay_dropped(&self) -> u64 {
        self.delay.as_ref().map_or(0, |d| d.dropped_chunks)
    }

    async fn accept(&mut self, chunk: Vec<u8>) -> Result<()> {
        let now = self.now();
        match self.delay.as_mut() {
            None => self.enqueue(chunk).await,
            Some(d) => {
                d.push(now, chunk);
                Ok(())
            }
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
                if !q.send(now, chunk) && !self.warned_overload {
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
        let d = self.delay.as_ref().and_then(|q| q.next_ready_at());
        let b = self.baud.as_ref().and_then(|q| q.next_due());
        let due = match (d, b) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        };
        due.map(|s| self.epoch + Duration::from_secs_f64(s.max(0.0)))
    }

    async fn wake(&mut self) -> Result<()> {
        let now = self.now();
        while let Some(c) = self.delay.as_mut().and_then(|q| q.pop_ready(now)) {
            self.enqueue(c).await?;
        }
        let t = self.now();
        while let Some(c) = self.baud.as_mut().and_then(|q| q.pop_due(t)) {
            self.link
                .send(&c)
                .await
                .with_context(|| format!("writing to {}", self.link.name()))?;
        }
        Ok(())
    }
}

/// Waits for the queue's next due time with the kernel's high-resolution timer (a latency of
/// 2 ms must not become 3 on tokio's 1 ms wheel).
/// Runs the bridge until `shutdown`; `on_ready` is told, once every link is open, the pty's
/// path when one was made.
/// Unread bytes a pty may hold when the next input comes: two epochs of GGA + RMC + HDT
/// (≈ 230 B each). More means nobody is reading, or the reader is seconds behind: what it
/// would get when it (re)opens the pty is a backlog of old fixes (a fix 40 s old was once
/// answered), so it is discarded and counted; the reader gets the next epoch.
pub const PTY_BACKLOG_BYTES: u32 = 512;

/// Discards a pty's backlog (see [`PTY_BACKLOG_BYTES`]); returns the bytes dropped.
fn drop_pty_backlog(slave: &tokio_serial::SerialStream) -> u64 {
    use tokio_serial::SerialPort;
    match slave.bytes_to_read() {
        Ok(n) if n > PTY_BACKLOG_BYTES && slave.clear(tokio_serial::ClearBuffer::Input).is_ok() => {
            u64::from(n)
        }
        _ => 0,
    }
}

/// Runs the bridge until `shutdown` or until `from` closes: the GPS path from `from` to `to`
/// (or a pty), and the command path when both its links are given. `on_ready` is told, once
/// every link is open, the pty's path when one was made. Returns what the paths counted.
// The latency and baud queues run on the shell's monotonic clock (real time).
#[allow(clippy::disallowed_methods)]
pub async fn run(
    opts: Options,
    on_ready: impl FnOnce(Option<&str>) -> Result<()>,
    shutdown: impl std::future::Future<Output = ()>,
) -> Result<BridgeSummary> {
    opts.faults.validate().context("fault options")?;
    let (mut gps, noise) = crate::setup::gps_path_named(
        opts.noise.as_deref(),
        opts.heading_noise.as_deref(),
        opts.heading_scale,
        opts.seed,
        &opts.faults,
        &opts.sensor_names,
    )?;
    if opts.from.carries() == links::address::Carries::GpsdJson {
        anyhow::bail!(
            "--from {}: the bridge passes NMEA sentences, and gpsd's default stream is JSON; \
             ask gpsd for its NMEA with {}?nmea",
            opts.from,
            opts.from
        );
    }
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
    let suite_paths = crate::suite::SuitePaths::new(
        &opts
            .suite
            .iter()
            .map(|p| p.name.clone())
            .collect::<Vec<_>>(),
        opts.noise.as_deref(),
        opts.seed,
        &opts.faults,
        noise.position_offset_s,
    )?;
    let mut suite = Suite::open(&opts.suite, suite_paths).await?;
    tracing::info!(from = input.name(), to = outlet.link.name(), noise = ?noise.position_source, heading = ?noise.heading_source, suite = suite.inputs.len(), "bridge running");
    on_ready(pty_path.as_deref())?;
    tokio::pin!(shutdown);
    let (mut buf, mut cbuf) = (vec![0u8; 4096], vec![0u8; 4096]);
    let mut chunks = Vec::new();
    let (mut pty_backlog_dropped, mut pty_discards) = (0, 0u64);
    let mut gps_timer = links::supervision::PreciseTimer::new().context("creating a timer")?;
    let mut mcap = match &opts.mcap {
        Some(p) => Some(record::mcap_log::SentenceLog::create(
            p,
            record::mcap_log::GPS_BRIDGED,
        )?),
        None => None,
    };
    let mut cmd_timer = links::supervision::PreciseTimer::new().context("creating a timer")?;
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
                if let Some(slave) = &_pty_slave {
                    let n = drop_pty_backlog(slave);
                    if n > 0 {
                        pty_backlog_dropped += n;
                        pty_discards += 1u64;
                        if pty_discards.is_power_of_two() {
                            tracing::warn!("{pty_discards} time(s) the pty held more than {PTY_BACKLOG_BYTES} unread bytes: discarded, so a reader gets new fixes, not old ones");
                        }
                    }
                }
                if !suite.inputs.is_empty() {
                    // The epoch's suite before its primary fix (see crate::suite), the untimed
                    // sensors dated by this fix.
                    let t = gps.fix_time_of(&buf[..n]);
                    suite.drain()?;
                    match t {
                        Some(t) => {
                            suite.last_fix = Some((t, Instant::now()));
                            suite.release(t).await?;
                        }
                        // A datagram without a position (a heading alone) still ends an epoch.
                        None => suite.release_undated(epoch).await?,
                    }
                }
                gps.on_input(&buf[..n], &mut chunks);
                for c in chunks.drain(..) {
                    if let Some(m) = mcap.as_mut() {
                        m.on_bytes(&c)?;
                    }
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
                if n == 0 {
                    // The command source ended for good (a serial stream's end): read no more
                    // (every later recv would return 0 at once, a busy loop); the GPS path goes on.
                    tracing::warn!("--commands-from closed: no more commands are forwarded");
                    cmd_in = None;
                    continue;
                }
                if let (Some(p), Some(o)) = (cmd_path.as_mut(), cmd_out.as_mut()) {
                    p.on_input(&cbuf[..n], &mut chunks);
                    for c in chunks.drain(..) {
                        o.accept(c).await?;
                    }
                }
            }
            (i, r) = links::link::recv_any(&mut suite.inputs, &mut suite.bufs) => {
                let n = r.with_context(|| format!("reading {}", suite.inputs[i].name()))?;
                if n == 0 {
                    // A stream's end returns 0 at once for ever: read it no more.
                    tracing::warn!("{} closed: its sensor's path stops", suite.inputs[i].name());
                    suite.close(i);
                    continue;
                }
                suite.take(i, n);
            }
            _ = async {
                match suite.hold_until {
                    Some(t) => tokio::time::sleep_until(t).await,
                    None => std::future::pending().await,
                }
            } => suite.release_undated(epoch).await?,
            r = gps_timer.sleep_until_some(wake_gps) => {
                r.context("the latency timer")?;
                outlet.wake().await?
            }
            r = cmd_timer.sleep_until_some(wake_cmd) => {
                r.context("the latency timer")?;
                if let Some(o) = cmd_out.as_mut() { o.wake().await? }
            }
            _ = &mut shutdown => break,
        }
    }
    if let Some(m) = mcap {
        let n = m.finish()?;
        tracing::info!("MCAP log: {n} sentences");
    }
    let inputs: Vec<_> = std::iter::once(&input)
        .chain(cmd_in.as_ref())
        .map(|l| l.counters())
        .collect();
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
        latency_dropped_chunks: outlet.delay_dropped(),
        pty_backlog_dropped_bytes: pty_backlog_dropped,
        second_writers: inputs.iter().map(|c| c.second_writers).sum(),
        input_backlog_dropped_lines: inputs.iter().map(|c| c.backlog_lines_dropped).sum(),
        peak_rss_mb: links::supervision::peak_rss_mb(),
        injector: gps.injector.counters,
        sensor_faults: gps.sensors.counters,
        suite: suite.paths.summary(),
        suite_held_dropped: suite.paths.held_dropped,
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
    links::supervision::announce_ready(ready_file, &extra).context("writing --ready-file")
}
