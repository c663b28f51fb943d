//! The `controller` process's shell: opens the links, moves bytes between them and the
//! [`ControlLoop`], runs the watchdog tick, writes the per-fix log, stops on a signal.

use std::io::Write;
use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result};
use links::address::Carries;
use links::link::Role;
use links::{Link, LinkAddress};
use tokio::time::Instant;

use crate::config::ControllerConfig;
use crate::control_loop::{ControlLoop, Counters, Event, FixRecord, Input};
use crate::run_log::{ControllerLog, LogStart};

/// The watchdog period.
const TICK: Duration = Duration::from_millis(100);

/// The controller process's links, opened by the shell.
pub struct Links {
    /// The position receiver's link.
    pub position: Link,
    /// The heading receiver's link, when the headings do not come on the position link.
    pub heading: Option<Link>,
    /// The jets line.
    pub jets: Link,
    /// With `--jets-pty`: the pty's slave (held open, so the pty lasts until the jets' side
    /// opens it) and its path.
    pub jets_pty: Option<(tokio_serial::SerialStream, String)>,
    /// What the position and heading links carry (NMEA, or gpsd's JSON reports).
    pub position_carries: Carries,
    /// What the heading link carries.
    pub heading_carries: Carries,
    /// What the warnings and the advice say of the position and heading links (their
    /// addresses, a serial link's baud); empty when not known.
    pub inputs: crate::advice::InputLinks,
}

impl Links {
    /// `jets` None: a new pty pair carries the jets' commands (the RS-485 line of the
    /// paper's bench, which the plant's emulated ADAM-4024 modules then open).
    pub async fn open(
        position: &LinkAddress,
        heading: Option<&LinkAddress>,
        jets: Option<&LinkAddress>,
    ) -> Result<Self> {
        Self::open_for(position, heading, jets, crate::config::JetsFormat::Frame).await
    }

    /// [`Links::open`] for a jets line in `format`: a Modbus client's `tcp://` is read as
    /// well as written, its responses on the request's connection ([`Link::open_duplex`]).
    pub async fn open_for(
        position: &LinkAddress,
        heading: Option<&LinkAddress>,
        jets: Option<&LinkAddress>,
        format: crate::config::JetsFormat,
    ) -> Result<Self> {
        let (position_addr, heading_addr) = (position, heading);
        let position = Link::open(position, Role::Receive)
            .await
            .context("opening --position")?;
        let heading = match heading {
            Some(h) => Some(
                Link::open(h, Role::Receive)
                    .await
                    .context("opening --heading")?,
            ),
            None => None,
        };
        let (jets, jets_pty) = match jets {
            Some(j) => (
                if format == crate::config::JetsFormat::Modbus {
                    Link::open_duplex(j, Role::Send).await
                } else {
                    Link::open(j, Role::Send).await
                }
                .context("opening --jets")?,
                None,
            ),
            None => {
                let (master, slave) =
                    tokio_serial::SerialStream::pair().context("creating the jets pty")?;
                let path = tokio_serial::SerialPort::name(&slave).context("the pty has no name")?;
                (
                    Link::from_serial(master, format!("pty {path}")),
                    Some((slave, path)),
                )
            }
        };
        Ok(Self {
            position,
            heading,
            jets,
            jets_pty,
            position_carries: position_addr.carries(),
            heading_carries: heading_addr.map_or(Carries::Bytes, |h| h.carries()),
            inputs: crate::advice::InputLinks::of(position_addr, heading_addr),
        })
    }
}

/// The per-fix CSV log's header: one column per [`log_line`] value.
pub const LOG_HEADER: &str = "fix_time_s,x_meas_m,y_meas_m,psi_meas_rad,x_m,y_m,psi_rad,x_rate_mps,y_rate_mps,psi_rate_radps,\
demand_fx_n,demand_fy_n,demand_nz_nm,achieved_fx_n,achieved_fy_n,achieved_nz_nm,scale,\
A_thrust_n,B_thrust_n,C_thrust_n,A_azimuth_rad,B_azimuth_rad,C_azimuth_rad\n";

/// One fix's CSV line of the per-fix log (see [`LOG_HEADER`]).
pub fn log_line(r: &FixRecord) -> String {
    let a = &r.allocation;
    let v: Vec<String> = [r.fix_time_s]
        .iter()
        .chain(r.measured.iter())
        .chain(r.filtered.iter())
        .chain(r.rate.iter())
        .chain(a.demanded.iter())
        .chain(a.achieved.iter())
        .chain(std::iter::once(&a.scale))
        .chain(a.thrust_n.iter())
        .chain(a.azimuth_rad.iter())
        .map(|x| x.to_string())
        .collect();
    v.join(",") + "\n"
}

/// Today's UTC date and time: what the MCAP log's times fall back to while no line has said
/// a date (see [`crate::run_log`]).
// reason: read once at the start, for the log's dates only; control never sees it.
#[allow(clippy::disallowed_methods)]
fn wall_clock_start() -> LogStart {
    let ns = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX));
    LogStart::at_unix_ns(ns)
}

/// Sends pending frames: one datagram per frame on UDP, the byte stream otherwise (and the
/// ADAM-4024 commands as one write: the line is a stream even over UDP).
async fn send_frames(jets: &mut Link, out: &[u8], frames: bool) -> Result<()> {
    if out.is_empty() {
        return Ok(());
    }
    if jets.is_datagram() && frames {
        for frame in out.split_inclusive(|&b| b == 0) {
            jets.send(frame)
                .await
                .with_context(|| format!("sending a command frame on {}", jets.name()))?;
        }
    } else {
        jets.send(out)
            .await
            .with_context(|| format!("writing command frames to {}", jets.name()))?;
    }
    Ok(())
}

/// Longest a write to the jets' link may take: 250 ms. A write returns once the kernel holds
/// the bytes (a serial port's buffer is kilobytes), so only a line that does not drain makes
/// one wait at all; and even one fix's whole traffic on the slowest line, the ADAM-4024
/// commands and replies (90 B at 9600 baud, 94 ms), would be on the wire within it. A write
/// that misses it costs the 5 Hz loop at most its next fix's 200 ms.
/// SIGTERM and the safe-state watchdog are never further away than this.
const JETS_WRITE_DEADLINE: Duration = Duration::from_millis(250);
/// After a write missed its deadline, what comes for the jets is dropped (counted) for this
/// long before the link is tried again: a line that does not drain is not waited on at every
/// fix (5 fixes a second each 250 ms late would be the loop stopped).
const JETS_STALL_RETRY: Duration = Duration::from_secs(1);

/// The jets' link as the loop sees it: written with a deadline, and left alone for a while
/// when it does not drain.
#[derive(Default)]
struct JetsOutlet {
    stalled_until: Option<Instant>,
}

impl JetsOutlet {
    // The shell's watchdog on its own output: how long a write has taken is the wall clock's.
    #[allow(clippy::disallowed_methods)]
    async fn send(
        &mut self,
        core: &mut ControlLoop,
        jets: &mut Link,
        out: &[u8],
        frames: bool,
    ) -> Result<()> {
        if out.is_empty() {
            return Ok(());
        }
        if self.stalled_until.is_some_and(|t| Instant::now() < t) {
            core.counters.jets_writes_dropped += 1;
            return Ok(());
        }
        match tokio::time::timeout(JETS_WRITE_DEADLINE, send_frames(jets, out, frames)).await {
            Ok(sent) => {
                sent?;
                if self.stalled_until.take().is_some() {
                    tracing::info!("the jets link {} drains again", jets.name());
                }
            }
            Err(_) => {
                core.counters.jets_write_stalls += 1;
                core.counters.jets_writes_dropped += 1;
                self.stalled_until = Some(Instant::now() + JETS_STALL_RETRY);
                let n = core.counters.jets_write_stalls;
                if n.is_power_of_two() {
                    tracing::error!(
                        "the jets link {} does not drain: a write took over {} ms ({n} so far); \
                         commands are dropped for {} s, then tried again. Is anything reading it?",
                        jets.name(),
                        JETS_WRITE_DEADLINE.as_millis(),
                        JETS_STALL_RETRY.as_secs()
                    );
                }
            }
        }
        Ok(())
    }
}

/// ALR sentences waiting for the alerts link, at most: one flush's worth each
/// ([`crate::control_loop::MAX_ALERT_BYTES`]), so 64 flushes; a link that is behind by that
/// many is not draining, and what comes next is dropped (counted) rather than waited on.
const ALERTS_QUEUE: usize = 64;

/// Longest a write to the alerts link may take before it is given up (counted): 250 ms, as
/// the jets' (a write returns once the kernel holds the bytes; only a link that does not
/// drain waits at all), in the writer's own task, never the loop's.
const ALERTS_WRITE_DEADLINE: Duration = Duration::from_millis(250);

/// The alerts link, written by a task of its own from a bounded queue: the loop only ever
/// `try_send`s, so an alerts link nobody reads (a full pty, a TCP peer that stopped
/// reading) costs the loop nothing and loses alerts, counted.
struct AlertsOutlet {
    queue: tokio::sync::mpsc::Sender<Vec<u8>>,
    writer: tokio::task::JoinHandle<()>,
}

impl AlertsOutlet {
    async fn open(addr: &LinkAddress) -> Result<Self> {
        let link = Link::open(addr, Role::Send)
            .await
            .context("opening --alerts")?;
        Ok(Self::on(link))
    }

    /// The outlet writing to `link` (opened), its writer a task of its own.
    fn on(mut link: Link) -> Self {
        let (queue, mut rx) = tokio::sync::mpsc::channel::<Vec<u8>>(ALERTS_QUEUE);
        let writer = tokio::spawn(async move {
            let mut failures = 0u64;
            while let Some(bytes) = rx.recv().await {
                // One datagram a sentence over UDP, as a listener on an alarm panel reads.
                for line in bytes.split_inclusive(|&b| b == b'\n') {
                    let sent = tokio::time::timeout(ALERTS_WRITE_DEADLINE, link.send(line)).await;
                    if !matches!(sent, Ok(Ok(()))) {
                        failures += 1;
                        if failures.is_power_of_two() {
                            tracing::warn!(
                                "the alerts link {} did not take an ALR ({failures} so far)",
                                link.name()
                            );
                        }
                    }
                }
            }
        });
        Self { queue, writer }
    }

    /// Hands `bytes` (whole ALR lines) to the writer without waiting, and clears them.
    fn offer(&mut self, core: &mut ControlLoop, bytes: &mut Vec<u8>) {
        if bytes.is_empty() {
            return;
        }
        let n = bytes.iter().filter(|&&b| b == b'\n').count() as u64;
        if self.queue.try_send(std::mem::take(bytes)).is_err() {
            core.count_alerts_dropped(n);
        }
    }

    /// Lets the writer send what is queued (at most a second), then stops it.
    async fn finish(self) {
        drop(self.queue);
        let mut writer = self.writer;
        if tokio::time::timeout(Duration::from_secs(1), &mut writer)
            .await
            .is_err()
        {
            writer.abort();
        }
    }
}

/// A log that cannot be written (a full disk) stops, said once and counted; control goes on
/// (the run's counters say so, and the program exits non-zero after printing them).
fn log_failed<T>(
    core: &mut ControlLoop,
    log: &mut Option<T>,
    what: &str,
    err: &dyn std::fmt::Display,
) {
    core.counters.log_write_failures += 1;
    if log.take().is_some() || core.counters.log_write_failures == 1 {
        tracing::error!("{what}: {err}: this log stops here; control goes on");
    }
}

/// What the shell does besides control: its logs, and what a jets link that does not drain
/// does to the run.
#[derive(Debug, Clone, Default)]
pub struct ShellOptions {
    /// The per-fix CSV log (`--log`).
    pub log: Option<PathBuf>,
    /// The controller's part of an MCAP log (`--mcap`).
    pub mcap: Option<PathBuf>,
    /// Where the ALR alarm sentences go (`--alerts`), written by a task of their own so the
    /// loop never waits on them ([`AlertsOutlet`]).
    pub alerts: Option<LinkAddress>,
    /// End the run at the first jets write that misses its deadline (`--stop-on-jets-stall`):
    /// a supervisor's choice (`hil run` makes it), for whom a jets line that does not drain
    /// has stopped the rig. Without it the controller keeps controlling, the link retried
    /// every second, as on a boat.
    pub stop_on_jets_stall: bool,
    /// The sensor suite's inputs (`--reference NAME=ADDR`, `--gyro`, `--wind`): each further
    /// position reference, the gyro and the wind sensor on a link of its own, by name.
    /// Whatever waits on them is taken before each position input is (see [`run_to_end`]).
    pub suite: Vec<(String, LinkAddress)>,
}

/// Runs until `shutdown` resolves or a position stream ends; returns the counters.
pub async fn run(
    cfg: ControllerConfig,
    links: Links,
    log: Option<PathBuf>,
    shutdown: impl std::future::Future<Output = ()>,
) -> Result<Counters> {
    run_logged(cfg, links, log, None, shutdown).await
}

/// [`run`], also writing the controller's part of an MCAP log to `mcap`.
pub async fn run_logged(
    cfg: ControllerConfig,
    links: Links,
    log: Option<PathBuf>,
    mcap: Option<PathBuf>,
    shutdown: impl std::future::Future<Output = ()>,
) -> Result<Counters> {
    let opts = ShellOptions {
        log,
        mcap,
        ..Default::default()
    };
    Ok(run_to_end(cfg, links, opts, shutdown).await?.counters)
}

/// How a run ended: its counters, and when it steered no fix at all, why.
#[derive(Debug, Clone)]
pub struct RunEnd {
    /// What was taken, refused and written.
    pub counters: Counters,
    /// None when a fix was steered; else why none was, and what to do
    /// ([`crate::advice::no_fix_steered`]).
    pub no_fix_steered: Option<String>,
    /// The jets link's name, for the errors that name it.
    pub jets_link: String,
    /// With a sensor suite (`[voting]`): the voting's record, as `hil sim`'s summary gives
    /// it (key `references`).
    pub references: Option<crate::voting::ReferencesSummary>,
}

/// What the controller's `--json` and `--summary-file` write: its counters, and with a sensor
/// suite the voting's record beside them (`references`).
#[derive(Debug, serde::Serialize)]
pub struct SummaryOut<'a> {
    /// The counters, flat as they always were.
    #[serde(flatten)]
    pub counters: &'a Counters,
    /// The voting's record (absent without a suite).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub references: Option<&'a crate::voting::ReferencesSummary>,
}

impl RunEnd {
    /// What the summary writes of this run.
    pub fn summary(&self) -> SummaryOut<'_> {
        SummaryOut {
            counters: &self.counters,
            references: self.references.as_ref(),
        }
    }
}

/// Longest a suite datagram waits for a position fix before it is fed alone, s: 0.25, more
/// than the 5 Hz receivers' 0.2 s period (so while gnss1 sends, its fix always comes first and
/// lockstep never feeds by the clock), and little enough that a further reference's fixes go
/// on reaching the changeover, a fix period late, while gnss1 is silent (the safe state waits
/// 2 s).
const SUITE_HOLD: Duration = Duration::from_millis(250);

/// Suite datagrams held, at most: 64, more than two epochs of the largest suite (8 further
/// receivers, a gyro, a wind sensor) at 5 Hz, which is what [`SUITE_HOLD`] lets wait; past it
/// the oldest go, counted as `input_backlog_dropped_lines`.
const SUITE_HELD: usize = 64;

/// The sensor suite's inputs, by the epoch rule: a datagram is held until the next position
/// datagram comes (the bridge writes an epoch's suite before its primary fix), and then fed
/// before it, every datagram waiting on the suite's sockets with it (read from the sockets
/// themselves, [`Link::try_recv`]), in the suite's order. An epoch is so taken whole, suite
/// then fix, even when a further reference's sample answers it (the changeover, gnss1 silent)
/// before the fix's own datagram is read: the in-process rig's order, and so in lockstep its
/// trajectory.
struct SuiteIntake {
    /// Each sensor's name, in the suite's order.
    names: Vec<String>,
    /// The inputs still open, each with its buffer and its sensor's index in `which`.
    links: Vec<Link>,
    bufs: Vec<Vec<u8>>,
    which: Vec<usize>,
    /// Held: (index into `names`, bytes).
    held: Vec<(usize, Vec<u8>)>,
    hold_until: Option<Instant>,
    dropped: u64,
}

impl SuiteIntake {
    fn new(names: Vec<String>, links: Vec<Link>) -> Self {
        Self {
            bufs: vec![vec![0u8; 4096]; links.len()],
            which: (0..links.len()).collect(),
            names,
            links,
            held: Vec::new(),
            hold_until: None,
            dropped: 0,
        }
    }

    /// Input `k` has ended: it is read no more (what it sent before is still fed).
    fn close(&mut self, k: usize) {
        self.links.remove(k);
        self.bufs.remove(k);
        self.which.remove(k);
    }

    // The hold's deadline is wall-clock time.
    #[allow(clippy::disallowed_methods)]
    fn hold(&mut self, k: usize, n: usize) {
        if self.held.len() == SUITE_HELD {
            self.held.remove(0);
            self.dropped += 1;
        }
        self.held.push((self.which[k], self.bufs[k][..n].to_vec()));
        self.hold_until
            .get_or_insert_with(|| Instant::now() + SUITE_HOLD);
    }

    /// Every datagram waiting on the suite's sockets now, held.
    fn drain(&mut self) -> Result<()> {
        for k in 0..self.links.len() {
            while let Some(n) = {
                let (link, buf) = (&mut self.links[k], &mut self.bufs[k]);
                link.try_recv(buf)
                    .with_context(|| format!("reading {}", link.name()))?
            } {
                self.hold(k, n);
            }
        }
        Ok(())
    }

    /// The held datagrams to the loop at `now_s`, in the suite's order (each input's in the
    /// order they came).
    fn feed(&mut self, core: &mut ControlLoop, now_s: f64) {
        self.hold_until = None;
        self.held.sort_by_key(|(k, _)| *k);
        for (k, bytes) in self.held.drain(..) {
            core.on_sensor_bytes(&self.names[k], &bytes, now_s);
        }
    }
}

/// Opens the suite's inputs (name, address) to receive on, after checking each name against
/// `cfg`: a further reference of `[[voting.references]]` (not `gnss1`, the position link's),
/// `gyro` (with `[voting] gyro`) or `wind`; each once.
async fn open_suite(
    cfg: &ControllerConfig,
    suite: &[(String, LinkAddress)],
) -> Result<(Vec<String>, Vec<Link>)> {
    let (mut names, mut links) = (Vec::new(), Vec::new());
    for (i, (name, addr)) in suite.iter().enumerate() {
        let known = cfg.voting.references.iter().any(|r| r.name == *name);
        match name.as_str() {
            "gyro" => anyhow::ensure!(
                cfg.voting.gyro,
                "--gyro {addr}: the configuration does not cross-check a gyro ([voting] gyro = true)"
            ),
            "wind" => {}
            _ => anyhow::ensure!(
                known,
                "--reference {name}={addr}: the configuration has no [[voting.references]] named \
                 {name:?} (it has: {})",
                links::address::names_or_none(
                    cfg.voting.references.iter().map(|r| r.name.as_str())
                )
            ),
        }
        anyhow::ensure!(
            !suite[..i].iter().any(|(n, _)| n == name),
            "the suite's input {name} is given twice"
        );
        links.push(
            Link::open(addr, Role::Receive)
                .await
                .with_context(|| format!("opening {name}'s input {addr}"))?,
        );
        names.push(name.clone());
    }
    Ok((names, links))
}

/// [`run_logged`], returning also why no fix was steered if none was.
// The fix watchdog (the safe state when fixes stop) runs on the shell's monotonic clock.
#[allow(clippy::disallowed_methods)]
pub async fn run_to_end(
    cfg: ControllerConfig,
    mut links: Links,
    opts: ShellOptions,
    shutdown: impl std::future::Future<Output = ()>,
) -> Result<RunEnd> {
    let ShellOptions {
        log,
        mcap,
        alerts,
        stop_on_jets_stall,
        suite,
    } = opts;
    let (suite_names, suite_links) = open_suite(&cfg, &suite).await?;
    let mut suite = SuiteIntake::new(suite_names, suite_links);
    let mut alerts = match &alerts {
        Some(a) => Some(AlertsOutlet::open(a).await?),
        None => None,
    };
    let start = Instant::now();
    let mut mcap = match &mcap {
        Some(p) => Some(ControllerLog::create(
            p,
            wall_clock_start(),
            cfg.jets_format,
        )?),
        None => None,
    };
    let key = match &cfg.auth_key_file {
        Some(p) => Some(links::supervision::load_frame_key(p)?),
        None => None,
    };
    let mut cfg = cfg;
    // Modbus on a serial line (or the jets pty) is RTU; on anything else, Modbus TCP.
    if matches!(links.jets, Link::Serial { .. }) {
        cfg.modbus.framing = protocol::modbus::Framing::Rtu;
    }
    let mut core = ControlLoop::new(cfg)?;
    core.set_frame_key(key);
    core.describe_links(links.inputs.clone());
    if log.is_some() || mcap.is_some() {
        core.keep_events();
    }
    if alerts.is_some() {
        core.keep_alerts();
    }
    let mut alert_bytes = Vec::new();
    let mut events: Vec<Event> = Vec::new();
    let mut log = match log {
        Some(p) => {
            let f = std::fs::File::create(&p)
                .with_context(|| format!("creating the log {}", p.display()))?;
            let mut w = std::io::BufWriter::new(f);
            w.write_all(LOG_HEADER.as_bytes())?;
            Some(w)
        }
        None => None,
    };
    // A replayed log (`file://` position) is judged by its own clock, not the wall clock it
    // outruns by design: every time check (a fix's lead, a heading's age, the silence that
    // starts the safe state) sees the time a real-time feed of the same receiver would have.
    // The watchdog then runs at each step of the log's clock (a gap in the log is a silence),
    // and a live heading or jets link is stamped with the log's clock of the moment.
    let replay = links.position.is_replay();
    let mut replay_now = 0.0;
    let mut outlet = JetsOutlet::default();
    let mut tick = tokio::time::interval(TICK);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let (mut pbuf, mut hbuf, mut jbuf) = (vec![0u8; 4096], vec![0u8; 4096], vec![0u8; 1024]);
    let replies = core.config().jets_format.answers();
    let mut out = Vec::with_capacity(1024);
    tokio::pin!(shutdown);
    tracing::info!(
        position = links.position.name(),
        heading = links.heading.as_ref().map(|h| h.name()),
        jets = links.jets.name(),
        "controller running"
    );
    loop {
        tokio::select! {
            r = links.position.recv(&mut pbuf) => {
                let n = r.with_context(|| format!("reading {}", links.position.name()))?;
                if n == 0 {
                    tracing::info!("{} closed", links.position.name());
                    break;
                }
                let now = if replay {
                    let log_s = links.position.log_time_s().unwrap_or(replay_now);
                    if log_s > replay_now {
                        core.on_replay_clock_step(replay_now, log_s);
                        replay_now = log_s;
                        core.on_tick(replay_now);
                    }
                    replay_now
                } else {
                    start.elapsed().as_secs_f64()
                };
                // The jets' replies to the last command, sent before this fix (in lockstep the
                // plant answers, then steps on), are dated by the fix they answer, as in one
                // process: taken first (a UDP jets link; a pty's are taken as they come).
                if replies {
                    loop {
                        match links.jets.try_recv(&mut jbuf) {
                            Ok(Some(n)) if n > 0 => core.on_jets_replies(&jbuf[..n], now),
                            Ok(_) => break,
                            Err(e) => {
                                return Err(e).with_context(|| {
                                    format!("reading replies on {}", links.jets.name())
                                });
                            }
                        }
                    }
                }
                // The suite's samples sent before this fix are the vote's at it (see
                // SuiteIntake): the in-process rig's order, and so its trajectory, in lockstep.
                suite.drain()?;
                suite.feed(&mut core, now);
                core.on_input(Input::Position, links.position_carries, &pbuf[..n], now);
            }
            r = async {
                match links.heading.as_mut() {
                    Some(h) => h.recv(&mut hbuf).await,
                    None => std::future::pending().await,
                }
            } => {
                let n = r.context("reading the heading link")?;
                if n == 0 {
                    tracing::warn!("heading link closed");
                    links.heading = None;
                } else {
                    let now = if replay { replay_now } else { start.elapsed().as_secs_f64() };
                    core.on_input(Input::Heading, links.heading_carries, &hbuf[..n], now);
                }
            }
            r = async {
                if replies {
                    links.jets.recv(&mut jbuf).await
                } else {
                    std::future::pending().await
                }
            } => {
                let n = r.with_context(|| format!("reading replies on {}", links.jets.name()))?;
                if n == 0 {
                    tracing::warn!("the jets link {} closed", links.jets.name());
                    break;
                }
                let now = if replay { replay_now } else { start.elapsed().as_secs_f64() };
                core.on_jets_replies(&jbuf[..n], now);
            }
            (k, r) = links::link::recv_any(&mut suite.links, &mut suite.bufs) => {
                let n = r.with_context(|| format!("reading {}", suite.links[k].name()))?;
                if n == 0 {
                    // A stream's end returns 0 at once for ever: read it no more.
                    tracing::warn!("{} ({}) closed", suite.links[k].name(), suite.names[suite.which[k]]);
                    suite.close(k);
                } else {
                    suite.hold(k, n);
                }
            }
            _ = async {
                match suite.hold_until {
                    Some(t) => tokio::time::sleep_until(t).await,
                    None => std::future::pending().await,
                }
            } => {
                // No position fix within the hold (gnss1 silent): the suite goes on alone.
                let now = if replay { replay_now } else { start.elapsed().as_secs_f64() };
                suite.feed(&mut core, now);
            }
            _ = tick.tick() => core.on_tick(if replay { replay_now } else { start.elapsed().as_secs_f64() }),
            _ = &mut shutdown => {
                tracing::info!("signal: stopping");
                break;
            }
        }
        core.drain_output_into(&mut out);
        outlet
            .send(&mut core, &mut links.jets, &out, !replies)
            .await?;
        out.clear();
        if stop_on_jets_stall && core.counters.jets_write_stalls > 0 {
            tracing::error!(
                "the jets link {} does not drain: the run stops (--stop-on-jets-stall)",
                links.jets.name()
            );
            break;
        }
        if let Some(a) = alerts.as_mut() {
            core.drain_alerts_into(&mut alert_bytes);
            a.offer(&mut core, &mut alert_bytes);
        }
        // Every fix, line and command of this read, however many it held.
        core.drain_events_into(&mut events);
        for e in events.drain(..) {
            if let (Some(w), Event::Fix { record, .. }) = (log.as_mut(), &e)
                && let Err(err) = w.write_all(log_line(record).as_bytes())
            {
                log_failed(&mut core, &mut log, "--log", &err);
            }
            if let Some(m) = mcap.as_mut()
                && let Err(err) = m.on_event(e)
            {
                log_failed(&mut core, &mut mcap, "--mcap", &err);
            }
        }
    }
    if let Some(a) = alerts {
        a.finish().await;
    }
    if let Some(mut w) = log
        && let Err(err) = w.flush()
    {
        log_failed(&mut core, &mut None::<()>, "--log", &err);
    }
    if let Some(m) = mcap {
        match m.finish() {
            Ok(n) => tracing::info!("MCAP log: {n} messages"),
            Err(err) => log_failed(&mut core, &mut None::<()>, "--mcap", &err),
        }
    }
    if core.counters.log_events_dropped > 0 {
        tracing::warn!(
            "{} lines, fixes or commands left out of the logs (log_events_dropped: more were \
             waiting than one read makes)",
            core.counters.log_events_dropped
        );
    }
    for input in std::iter::once(&links.position).chain(links.heading.as_ref()) {
        let c = input.counters();
        core.counters.second_writers += c.second_writers;
        core.counters.input_backlog_dropped_lines += c.backlog_lines_dropped;
    }
    core.counters.input_backlog_dropped_lines += suite.dropped;
    core.counters.peak_rss_mb = links::supervision::peak_rss_mb();
    tracing::info!("controller stopped: {}", core.counters.human());
    Ok(RunEnd {
        no_fix_steered: core.no_fix_steered(),
        references: core.voting().map(|v| v.summary()),
        counters: core.counters,
        jets_link: links.jets.name().to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    // A test bounds its own wall time: the outlet must never make the loop wait.
    #[allow(clippy::disallowed_methods)]
    #[tokio::test]
    async fn an_alerts_pty_nobody_reads_never_holds_the_loop_and_its_losses_are_counted() {
        // A pty whose other side nobody reads: its buffer fills within a few hundred ALRs and
        // every write after waits out ALERTS_WRITE_DEADLINE, in the writer's task.
        let (_unread, slave) = tokio_serial::SerialStream::pair().expect("pty pair");
        let mut outlet = AlertsOutlet::on(Link::from_serial(slave, "pty alerts"));
        let mut core = ControlLoop::new(crate::config::ControllerConfig::default()).unwrap();
        let alr = "$DPALR,120000.00,102,A,V,DP position alarm: 7.0 m from target*00\r\n";
        let t0 = std::time::Instant::now();
        // 5 000 flushes of four sentences (1.3 MB): what a flapping alarm set would offer over
        // hours, offered at once.
        for _ in 0..5_000 {
            let mut bytes = alr.repeat(4).into_bytes();
            outlet.offer(&mut core, &mut bytes);
            assert!(
                bytes.is_empty(),
                "offered bytes are taken or dropped, never kept"
            );
            tokio::task::yield_now().await;
        }
        let offering = t0.elapsed();
        // The writer cannot have sent more than the pty holds and ALERTS_QUEUE flushes: the
        // rest were dropped and counted, four to a flush.
        let dropped = core.counters.alerts_dropped;
        assert!(dropped >= 4 * (5_000 - 1_000), "{dropped} dropped");
        assert_eq!(dropped % 4, 0, "whole flushes are dropped: {dropped}");
        let t1 = std::time::Instant::now();
        outlet.finish().await;
        let finishing = t1.elapsed();
        // Bounds far above what the machine takes (milliseconds), far below a loop held up
        // by 5 000 writes of 250 ms.
        assert!(
            offering < Duration::from_secs(5),
            "offering took {offering:?}"
        );
        assert!(
            finishing < Duration::from_secs(3),
            "finishing took {finishing:?}"
        );
        println!(
            "alerts pty unread: 20 000 ALR offered in {offering:?}, {dropped} dropped, finished in {finishing:?}"
        );
    }
}
