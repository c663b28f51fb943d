//! The `plant` process's shell: links for the emulated receivers and the commands, the
//! lockstep and real-time clocks, the command watchdog, signals. All physics is in
//! [`PlantRun`].

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result};
use links::link::Role;
use links::{Link, LinkAddress};
use tokio::time::{Instant, sleep_until};

use crate::gps::{Epoch, GpsEmulator};
use crate::run::{Next, PlantRun, Summary};
use crate::scenario::Scenario;

/// How the plant's simulated time is paced (DESIGN.md, "Two clocks, one controller").
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Clock {
    /// Publish the fix for t, wait for the command answering it, integrate to the next fix.
    Lockstep,
    /// Paced by the wall clock; commands are applied as they arrive.
    Realtime,
}

impl Clock {
    /// The clock's name as the summary and the logs give it ("lockstep", "realtime").
    pub fn name(self) -> &'static str {
        match self {
            Clock::Lockstep => "lockstep",
            Clock::Realtime => "realtime",
        }
    }
}

/// What lockstep does when a fix gets no answer within `lockstep_timeout`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Unanswered {
    /// End the run with an error naming the link (the default: a lost answer is a fault).
    Fail,
    /// Keep the last command and go on (for deliberately lossy GPS paths), counting it.
    Hold,
}

/// The plant process's options (from its command line).
pub struct Options {
    /// Apply only frames tagged under this key.
    pub frame_key: Option<protocol::frame::FrameKey>,
    /// Lockstep (deterministic, as fast as the loop allows) or real time.
    pub clock: Clock,
    /// Lockstep: how long the plant waits, in wall-clock time, for the command answering a fix.
    pub lockstep_timeout: Duration,
    /// Real time: the command watchdog; with no valid command for this long the jets are idled
    /// (azimuths kept).
    pub command_timeout: Duration,
    /// Lockstep: what a fix with no answer within `lockstep_timeout` does to the run.
    pub unanswered: Unanswered,
    /// Write the truth record's CSV here (it is hashed whether or not it is written).
    pub truth_log: Option<PathBuf>,
    /// The jets' command format on the command link: frames, or ADAM-4024 lines.
    pub commands_format: protocol::jets::JetsFormat,
    /// Write the plant's part of an MCAP log here.
    pub mcap: Option<PathBuf>,
    /// A controller the plant knows nothing of (`hil run --controller-cmd`), ready when it
    /// first answers: the first fix is sent again every [`STARTUP_RESEND`] until a command
    /// answers it, for at most this long, whatever `unanswered` says; in real time the clock
    /// starts then. None: the first fix is waited for as any other.
    pub first_answer_within: Option<Duration>,
}

/// The plant's open links.
pub struct Links {
    /// Where the position receiver's sentences go (and the heading's too when `heading` is None).
    pub gps: Link,
    /// A separate link for the heading receiver's sentences (the paper's separate receivers).
    pub heading: Option<Link>,
    /// Where the jet commands come from (and the ADAM-4024 replies go back).
    pub commands: Link,
    /// Each suite sensor's own link (`--sensor NAME=ADDR`), by name: what that sensor sends
    /// goes there, before the primary's epoch (see [`send_epoch`]). A sensor without one is
    /// not sent anywhere.
    pub sensors: Vec<(String, Link)>,
}

impl Links {
    /// Opens the links: `commands` to receive on, `gps` and `heading` to send on.
    pub async fn open(
        gps: &LinkAddress,
        heading: Option<&LinkAddress>,
        commands: &LinkAddress,
    ) -> Result<Self> {
        Self::open_for(gps, heading, commands, protocol::jets::JetsFormat::Frame).await
    }

    /// [`Links::open`] for commands in `format`: a Modbus server's `tcp-server://` serves
    /// each client on its own connection ([`Link::open_duplex`]).
    pub async fn open_for(
        gps: &LinkAddress,
        heading: Option<&LinkAddress>,
        commands: &LinkAddress,
        format: protocol::jets::JetsFormat,
    ) -> Result<Self> {
        let commands = if format == protocol::jets::JetsFormat::Modbus {
            Link::open_duplex(commands, Role::Receive).await
        } else {
            Link::open(commands, Role::Receive).await
        }
        .context("opening --commands")?;
        Ok(Self {
            gps: Link::open(gps, Role::Send).await.context("opening --gps")?,
            heading: match heading {
                Some(h) => Some(
                    Link::open(h, Role::Send)
                        .await
                        .context("opening --heading-gps")?,
                ),
                None => None,
            },
            commands,
            sensors: Vec::new(),
        })
    }

    /// Opens a link to send on for each suite sensor of `sensors` (name, address), after
    /// checking that `scenario`'s `[sensors]` has each name, once.
    pub async fn open_sensors(
        &mut self,
        scenario: &Scenario,
        sensors: &[(String, LinkAddress)],
    ) -> Result<()> {
        let known = scenario.sensors.names();
        for (i, (name, addr)) in sensors.iter().enumerate() {
            anyhow::ensure!(
                known.iter().any(|k| k == name),
                "--sensor {name}={addr}: the scenario's [sensors] has no sensor {name:?} (it has: {})",
                links::address::names_or_none(known.iter().map(String::as_str))
            );
            anyhow::ensure!(
                !sensors[..i].iter().any(|(n, _)| n == name),
                "--sensor {name}: given twice"
            );
            let link = Link::open(addr, Role::Send)
                .await
                .with_context(|| format!("opening --sensor {name}={addr}"))?;
            self.sensors.push((name.clone(), link));
        }
        Ok(())
    }
}

async fn publish(run: &mut PlantRun, links: &mut Links, mcap: &mut McapPart) -> Result<Epoch> {
    let e = run.publish();
    let t = run.utc_ns(run.time());
    mcap.write(|m| m.on_publish(t, &e));
    send_epoch(links, &e).await?;
    Ok(e)
}

/// The plant's part of an MCAP log, written as the run goes: a write that fails (a full disk)
/// stops it, said once and kept for the summary; the run goes on (a log is not the run).
struct McapPart {
    log: Option<crate::run_log::PlantLog>,
    error: Option<String>,
}

impl McapPart {
    fn write(
        &mut self,
        f: impl FnOnce(&mut crate::run_log::PlantLog) -> Result<(), record::mcap_log::McapLogError>,
    ) {
        if let Some(Err(e)) = self.log.as_mut().map(f) {
            self.failed(&e);
        }
    }

    fn failed(&mut self, e: &dyn std::fmt::Display) {
        tracing::error!("--mcap: {e}: this log stops here; the run goes on");
        self.log = None;
        self.error
            .get_or_insert_with(|| format!("--mcap: {e}: the log stops there"));
    }
}

/// A read of the command link: its length, or why the run ends (an error, or the link
/// closed: a pty whose other side went away), said as an error; the summary is still written.
fn command_bytes(r: std::io::Result<usize>, link: &Link) -> Result<usize, String> {
    let e = match r {
        Ok(0) => format!("the command link {} closed", link.name()),
        Ok(n) => return Ok(n),
        Err(e) => format!("reading {}: {e}", link.name()),
    };
    tracing::error!("{e}");
    Err(e)
}

/// What a lockstep fix that got no answer says, beyond its link: frames that came in the
/// wait and failed authentication are a key that differs, not a controller that is silent.
fn unanswered_because(unauthenticated_in_wait: u64) -> String {
    if unauthenticated_in_wait == 0 {
        return String::new();
    }
    format!(
        "; {unauthenticated_in_wait} command frame(s) came in that time and failed \
         authentication: do the plant's and the controller's keys differ (plant \
         --auth-key-file, the controller's auth_key_file)?"
    )
}

/// An epoch's sentences on the GPS link (and the heading link, if there is one), each suite
/// sensor's first on its own link, in the order the in-process rig hands them to the
/// controller: a reader that takes every suite datagram waiting when the primary's arrives
/// (loopback UDP delivers before `send` returns) has the epoch's suite samples by then.
async fn send_epoch(links: &mut Links, e: &Epoch) -> Result<()> {
    for out in &e.suite {
        if let Some((_, link)) = links.sensors.iter_mut().find(|(n, _)| *n == out.name) {
            link.send(&out.bytes)
                .await
                .with_context(|| format!("sending {} on {}", out.name, link.name()))?;
        }
    }
    match links.heading.as_mut() {
        Some(h) => {
            h.send(&e.heading)
                .await
                .with_context(|| format!("sending heading on {}", h.name()))?;
            links
                .gps
                .send(&e.position)
                .await
                .with_context(|| format!("sending GPS on {}", links.gps.name()))?;
        }
        None => {
            let both = GpsEmulator::combined(e);
            links
                .gps
                .send(&both)
                .await
                .with_context(|| format!("sending GPS on {}", links.gps.name()))?;
        }
    }
    Ok(())
}

/// Lockstep, until the first answer: how often the pending fix is sent again. Started by hand
/// (README, "The three processes by hand"), the plant's first fix may leave before the bridge
/// or the controller listens, and UDP keeps nothing for a socket not yet bound. Resending the
/// same epoch (same bytes, same UTC) until the first answer makes the start order not matter;
/// a controller that got two copies takes the second as `duplicate_or_old_fix` and answers
/// once. 0.5 s: ten times the processes' start-up skew seen here (tens of ms), and ten resends
/// within the default 5 s `--lockstep-timeout`. After the first answer the peers are up and
/// nothing is resent, so a run's bytes are those of `hil run`. Only with `--unanswered fail`:
/// with `hold` a lossy path loses fixes by design, and a resend would draw the bridge's fault
/// dice again.
const STARTUP_RESEND: Duration = Duration::from_millis(500);

/// How a wait for the command answering the pending fix ended.
enum Waited {
    /// A command answered it.
    Answered,
    /// The deadline passed first.
    TimedOut,
    /// The command link failed or closed (said as an error).
    LinkFailed(String),
    /// The run was asked to stop.
    Interrupted,
}

/// Waits until a command answers the pending fix or `deadline` passes, taking commands (and
/// sending the replies of the formats that answer) as they come; `resend`: the epoch to send
/// again every [`STARTUP_RESEND`] meanwhile (a start, while the peers may not listen yet).
// The deadline and the resends are wall-clock times.
#[allow(clippy::disallowed_methods)]
async fn await_answer(
    run: &mut PlantRun,
    links: &mut Links,
    buf: &mut [u8],
    replies: &mut Vec<u8>,
    deadline: Instant,
    resend: Option<&Epoch>,
    shutdown: &mut std::pin::Pin<&mut impl std::future::Future<Output = ()>>,
) -> Result<Waited> {
    let mut resend_at = Instant::now() + STARTUP_RESEND;
    while run.next() != Next::Step {
        tokio::select! {
            _ = sleep_until(resend_at), if resend.is_some() => {
                if let Some(e) = resend {
                    tracing::info!("no answer yet to the fix at t = {:.1} s: sending it again (are the bridge and the controller up?)", run.time());
                    send_epoch(links, e).await?;
                }
                resend_at += STARTUP_RESEND;
            }
            r = links.commands.recv(buf) => {
                let n = match command_bytes(r, &links.commands) {
                    Ok(n) => n,
                    Err(e) => return Ok(Waited::LinkFailed(e)),
                };
                run.on_commands_from(&buf[..n], links.commands.is_datagram(), links.commands.last_peer());
                send_replies(run, &mut links.commands, replies).await?;
            }
            _ = sleep_until(deadline) => return Ok(Waited::TimedOut),
            _ = shutdown.as_mut() => return Ok(Waited::Interrupted),
        }
    }
    Ok(Waited::Answered)
}

/// Why a run whose controller never answered its first fix ends (see
/// [`Options::first_answer_within`]).
fn first_answer_missing(run: &PlantRun, links: &Links, within: Option<Duration>) -> String {
    let c = run.command_counters();
    let heard = if c.applied + c.rejected() + c.skipped_bytes > 0 {
        format!(
            " ({} command(s) applied, {} refused, {} byte(s) that made no command: see the \
             summary's commands for why)",
            c.applied,
            c.rejected(),
            c.skipped_bytes
        )
    } else {
        " (nothing at all came)".into()
    };
    format!(
        "no command answering the first fix arrived on {} within {:.1} s{heard}: is the \
         controller up, reading its position link and writing to this one in the jets format \
         the plant reads?",
        links.commands.name(),
        within.unwrap_or_default().as_secs_f64()
    )
}

/// The emulated modules' replies, back on the link the commands came on; returns their
/// length.
async fn send_replies(run: &mut PlantRun, link: &mut Link, replies: &mut Vec<u8>) -> Result<usize> {
    run.take_replies(replies);
    let n = replies.len();
    if n > 0 {
        link.send(replies)
            .await
            .with_context(|| format!("answering on {}", link.name()))?;
        replies.clear();
    }
    Ok(n)
}

/// Real time's command bookkeeping: the fixes published and when, the latency of their
/// answers, the command watchdog's state.
struct RealtimeIntake {
    published: std::collections::VecDeque<(u32, Instant)>,
    latency_ms: Vec<f64>,
    last_command: Instant,
    idled: bool,
    /// Frames refused as unauthenticated up to the last command applied: those since are
    /// what the watchdog's error names.
    unauthenticated_at_last_command: u64,
    replies: Vec<u8>,
}

impl RealtimeIntake {
    /// Feeds command bytes to the run, sends the replies back; returns the reply bytes.
    // The ADAM-4024 watchdog counts real time since the last command.
    #[allow(clippy::disallowed_methods)]
    async fn take(
        &mut self,
        run: &mut PlantRun,
        link: &mut Link,
        bytes: &[u8],
        datagram: bool,
    ) -> Result<usize> {
        let (applied_before, answered_before) =
            (run.command_counters().applied, run.last_applied_fix_ms());
        run.on_commands_from(bytes, datagram, link.last_peer());
        let replied = send_replies(run, link, &mut self.replies).await?;
        if run.command_counters().applied > applied_before {
            self.last_command = Instant::now();
            self.unauthenticated_at_last_command = run.command_counters().unauthenticated;
            self.idled = false;
            let answered = run.last_applied_fix_ms();
            if answered != answered_before
                && let Some(at) = self
                    .published
                    .iter()
                    .find(|(ms, _)| Some(*ms) == answered)
                    .map(|p| p.1)
            {
                self.latency_ms.push(at.elapsed().as_secs_f64() * 1e3);
            }
        }
        Ok(replied)
    }
}

fn percentile(sorted: &[f64], p: f64) -> Option<f64> {
    if sorted.is_empty() {
        return None;
    }
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    Some(sorted[i])
}

/// Runs the scenario to its end (or until `shutdown`); returns the summary.
// Real-time pacing, the modules' watchdog and the lockstep timeout run on the monotonic clock.
#[allow(clippy::disallowed_methods)]
pub async fn run(
    scenario: &Scenario,
    opts: Options,
    mut links: Links,
    shutdown: impl std::future::Future<Output = ()>,
) -> Result<Summary> {
    let sink = opts
        .truth_log
        .as_deref()
        .map(|p| {
            crate::truth::csv_file(p)
                .with_context(|| format!("creating the truth log {}", p.display()))
        })
        .transpose()?;
    let mut run = PlantRun::new(scenario, sink).context("building the plant")?;
    // Modbus on a serial line is RTU; on anything else, Modbus TCP's MBAP.
    if matches!(links.commands, Link::Serial { .. }) {
        run.scenario.modbus.framing = protocol::modbus::Framing::Rtu;
    }
    run.set_frame_key(opts.frame_key.clone());
    run.set_commands_format(opts.commands_format)
        .with_context(|| {
            format!(
                "the scenario's table for --commands-format {}",
                opts.commands_format
            )
        })?;
    let mut mcap = McapPart {
        log: match &opts.mcap {
            Some(p) => Some(crate::run_log::PlantLog::create(p)?),
            None => None,
        },
        error: None,
    };
    // Why a lockstep run ended early (its summary is still written).
    let mut failed: Option<String> = None;
    tokio::pin!(shutdown);
    let mut buf = vec![0u8; 2048];
    let mut wall = Instant::now();
    let mut jitter_ms = vec![];
    let mut intake = RealtimeIntake {
        published: Default::default(),
        latency_ms: vec![],
        last_command: Instant::now(),
        idled: false,
        unauthenticated_at_last_command: 0,
        replies: Vec::new(),
    };
    let mut interrupted = false;
    // The ADAM-4024 line in real time: commands taken when they have crossed it.
    let mut pacer = (opts.clock == Clock::Realtime
        && opts.commands_format == protocol::jets::JetsFormat::Adam4024
        && scenario.adam4024.pace_line)
        .then(|| links::SerialLine::new(scenario.adam4024.baud));
    let mut line_timer = links::supervision::PreciseTimer::new().context("creating the timer")?;
    // Publications to tens of µs, not to tokio's 1 ms timer wheel (real time only).
    let mut timer = links::supervision::PreciseTimer::new().context("creating the timer")?;
    tracing::info!(scenario = %scenario.name, clock = opts.clock.name(), gps = links.gps.name(), commands = links.commands.name(), "plant running");
    // Lockstep: the epoch awaiting its answer, and whether any fix has been answered yet.
    let (mut pending, mut answered_once): (Option<Epoch>, bool) = (None, false);
    // Whatever ends the run, its summary is written: an error (a link that fails, a write
    // that cannot go out) ends it as `failed` would.
    let ran: Result<()> = async {
        if opts.clock == Clock::Realtime
            && let Some(within) = opts.first_answer_within
        {
            let deadline = Instant::now() + within;
            let first = publish(&mut run, &mut links, &mut mcap).await?;
            let waited = await_answer(&mut run, &mut links, &mut buf, &mut intake.replies, deadline, Some(&first), &mut shutdown).await?;
            match waited {
                Waited::Answered => {}
                Waited::TimedOut => {
                    let e = first_answer_missing(&run, &links, Some(within));
                    tracing::error!("{e}");
                    failed = Some(e);
                    return Ok(());
                }
                Waited::LinkFailed(e) => {
                    failed = Some(e);
                    return Ok(());
                }
                Waited::Interrupted => {
                    interrupted = true;
                    return Ok(());
                }
            }
            // The clock starts now, one step in: the first fix was published and answered.
            let row = run.step().context("writing the truth log")?;
            mcap.write(|m| m.on_run_step(&run, &row));
            intake.last_command = Instant::now();
            let now = Instant::now();
            wall = now.checked_sub(Duration::from_secs_f64(run.time())).unwrap_or(now);
        }
        'outer: while !run.done() {
            match opts.clock {
                Clock::Lockstep => match run.next() {
                    Next::Done => break,
                    Next::Publish => pending = Some(publish(&mut run, &mut links, &mut mcap).await?),
                    Next::AwaitCommand { .. } => {
                        let starting = !answered_once && opts.first_answer_within.is_some();
                        let deadline = Instant::now() + match opts.first_answer_within {
                            Some(within) if starting => within,
                            _ => opts.lockstep_timeout,
                        };
                        let unauthenticated = run.command_counters().unauthenticated;
                        let resend = (starting || (!answered_once && opts.unanswered == Unanswered::Fail))
                            .then_some(pending.as_ref())
                            .flatten();
                        match await_answer(&mut run, &mut links, &mut buf, &mut intake.replies, deadline, resend, &mut shutdown).await? {
                            Waited::Answered => {}
                            Waited::LinkFailed(e) => {
                                failed = Some(e);
                                break 'outer;
                            }
                            Waited::Interrupted => {
                                interrupted = true;
                                break 'outer;
                            }
                            Waited::TimedOut => match opts.unanswered {
                                _ if starting => {
                                    let e = first_answer_missing(&run, &links, opts.first_answer_within);
                                    tracing::error!("{e}");
                                    failed = Some(e);
                                    break 'outer;
                                }
                                Unanswered::Fail => {
                                    let why = unanswered_because(run.command_counters().unauthenticated - unauthenticated);
                                    let e = format!(
                                        "lockstep: no command answering the fix at t = {:.1} s arrived on {} within {:.1} s{why}",
                                        run.time(), links.commands.name(), opts.lockstep_timeout.as_secs_f64()
                                    );
                                    tracing::error!("{e}");
                                    failed = Some(e);
                                    break 'outer;
                                }
                                Unanswered::Hold => run.give_up(),
                            },
                        }
                    }
                    Next::Step => {
                        answered_once = true;
                        let row = run.step().context("writing the truth log")?;
                        mcap.write(|m| m.on_run_step(&run, &row));
                    }
                },
                Clock::Realtime => {
                    let due = wall + Duration::from_secs_f64(run.time());
                    let line_due = pacer
                        .as_ref()
                        .and_then(|p| p.next_due())
                        .map(|t| wall + Duration::from_secs_f64(t));
                    tokio::select! {
                        r = timer.sleep_until(due) => {
                            r.context("the publication timer")?;
                            if run.is_fix_time() {
                                jitter_ms.push((Instant::now() - due).as_secs_f64() * 1e3);
                                publish(&mut run, &mut links, &mut mcap).await?;
                                if let Some(ms) = run.pending_fix_ms() {
                                    intake.published.push_back((ms, Instant::now()));
                                    // The answer to a fix 64 publications old is not coming.
                                    if intake.published.len() > 64 {
                                        intake.published.pop_front();
                                    }
                                }
                            }
                            if intake.last_command.elapsed() > opts.command_timeout {
                                if !intake.idled {
                                    let why = unanswered_because(run.command_counters().unauthenticated - intake.unauthenticated_at_last_command);
                                    tracing::error!("no valid command for {:.1} s: jets to idle{why}", opts.command_timeout.as_secs_f64());
                                    intake.idled = true;
                                }
                                run.idle_jets();
                            }
                            let row = run.step().context("writing the truth log")?;
                            mcap.write(|m| m.on_run_step(&run, &row));
                        }
                        r = links.commands.recv(&mut buf) => {
                            let n = match command_bytes(r, &links.commands) {
                                Ok(n) => n,
                                Err(e) => {
                                    failed = Some(e);
                                    break 'outer;
                                }
                            };
                            match pacer.as_mut() {
                                Some(p) => p.write_lines(
                                    wall.elapsed().as_secs_f64(),
                                    &buf[..n],
                                    b'\r',
                                    4 * protocol::adam4024::MAX_LINE,
                                ),
                                None => {
                                    let datagram = links.commands.is_datagram();
                                    intake.take(&mut run, &mut links.commands, &buf[..n], datagram).await?;
                                }
                            }
                        }
                        r = line_timer.sleep_until_some(line_due) => {
                            r.context("the ADAM-4024 line's timer")?;
                            let now = wall.elapsed().as_secs_f64();
                            while let Some(line) = pacer.as_mut().and_then(|p| p.pop_due(now)) {
                                let n = intake.take(&mut run, &mut links.commands, &line, false).await?;
                                if let Some(p) = pacer.as_mut() {
                                    p.occupy(now, n);
                                }
                            }
                        }
                        _ = &mut shutdown => {
                                    interrupted = true;
                                    break 'outer;
                                }
                    }
                }
            }
        }
        Ok(())
    }
    .await;
    if let Err(e) = ran {
        let e = format!("{e:#}");
        tracing::error!("{e}");
        failed.get_or_insert(e);
    }
    if let Some(m) = mcap.log.take() {
        match m.finish() {
            Ok(n) => tracing::info!("MCAP log: {n} messages"),
            Err(e) => mcap.failed(&e),
        }
    }
    let mut summary = run
        .finish(opts.clock.name(), wall.elapsed().as_secs_f64())
        .context("closing the truth log")?;
    summary.failed = failed;
    if summary.log_error.is_none() {
        summary.log_error = mcap.error;
    }
    summary.commands.foreign = links.commands.foreign();
    summary.commands.second_writers = links.commands.second_writers();
    summary.interrupted = interrupted;
    summary.peak_rss_mb = links::supervision::peak_rss_mb();
    if opts.clock == Clock::Realtime {
        jitter_ms.sort_by(f64::total_cmp);
        summary.publish_jitter_p50_ms = percentile(&jitter_ms, 0.5);
        summary.publish_jitter_p99_ms = percentile(&jitter_ms, 0.99);
        let latency_ms = &mut intake.latency_ms;
        latency_ms.sort_by(f64::total_cmp);
        summary.command_latency_p50_ms = percentile(latency_ms, 0.5);
        summary.command_latency_p99_ms = percentile(latency_ms, 0.99);
        summary.timing = Some(crate::run::TimingHistograms::of(&jitter_ms, latency_ms));
        if let (Some(p), Some(a)) = (&pacer, summary.adam4024.as_mut()) {
            a.paced_lines_dropped = p.dropped_chunks;
        }
    }
    Ok(summary)
}
