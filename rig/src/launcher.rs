//! `hil run`: plant, bridge and controller as three OS processes with their links wired,
//! started in the order that lets each find its peer listening, stopped together. A child
//! that fails stops the others, and its error is the launcher's.

use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use crate::scenario::RigScenario as Scenario;
use anyhow::{Context, Result, anyhow, bail};
use controller::ControllerConfig;
use tokio::io::{AsyncBufReadExt, BufReader};
use tokio::process::{Child, Command};

use crate::harness::NoiseOptions;
use crate::summary::RunSummary;

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Transport {
    /// Every link on loopback UDP.
    Udp,
    /// The controller reads its GPS from the bridge's pty, as from a serial port.
    Serial,
}

impl Transport {
    pub fn name(self) -> &'static str {
        match self {
            Transport::Udp => "udp",
            Transport::Serial => "serial",
        }
    }
}

/// One of the three programs: the running `hil` itself with the program's name as its first
/// argument (`hil plant …`), so an installed `hil` needs nothing beside it.
fn program(name: &str) -> Result<Command> {
    let exe = std::env::current_exe().context("locating the hil executable")?;
    let mut cmd = Command::new(exe);
    cmd.arg(name);
    Ok(cmd)
}

fn free_udp_port() -> Result<u16> {
    Ok(std::net::UdpSocket::bind("127.0.0.1:0")?
        .local_addr()?
        .port())
}

/// A child with its stderr forwarded (prefixed) and its last lines kept for error reports.
struct Managed {
    name: &'static str,
    child: Child,
    tail: Arc<Mutex<VecDeque<String>>>,
}

impl Managed {
    /// Spawns with `--ready-file` and waits until the child writes it (once its links are
    /// open); returns what it wrote. Readiness is a file, not a log line, so it holds whatever
    /// `RUST_LOG` says.
    async fn start(
        name: &'static str,
        mut cmd: Command,
        ready_file: &Path,
        quiet: bool,
        cpu: Option<usize>,
    ) -> Result<(Self, serde_json::Value)> {
        cmd.arg("--ready-file")
            .arg(ready_file)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            // Its own process group: a Ctrl-C at the terminal reaches hil alone, which stops
            // the children in order (the plant first, so its summary is whole).
            .process_group(0)
            // And it ends with hil, whatever kills hil (see links::supervision::exit_with_parent).
            .env(
                links::supervision::PARENT_PID_ENV,
                std::process::id().to_string(),
            )
            .kill_on_drop(true);
        let mut child = cmd.spawn().with_context(|| format!("starting {name}"))?;
        if let Some(cpu) = cpu {
            pin(child.id(), cpu, name);
        }
        let stderr = child
            .stderr
            .take()
            .ok_or_else(|| anyhow!("{name}: no stderr"))?;
        let tail = Arc::new(Mutex::new(VecDeque::new()));
        let t2 = tail.clone();
        tokio::spawn(async move {
            let mut lines = BufReader::new(stderr).lines();
            while let Ok(Some(l)) = lines.next_line().await {
                if !quiet {
                    // Drained whether or not hil's own stderr is still open.
                    links::supervision::say(&format!("[{name}] {l}"));
                }
                let mut t = t2.lock().unwrap_or_else(|e| e.into_inner());
                t.push_back(l);
                if t.len() > 200 {
                    t.pop_front();
                }
            }
        });
        let mut m = Managed { name, child, tail };
        let poll = async {
            loop {
                if let Ok(text) = std::fs::read_to_string(ready_file) {
                    return text;
                }
                tokio::time::sleep(Duration::from_millis(5)).await;
            }
        };
        let text = tokio::select! {
            biased;
            t = poll => t,
            s = m.child.wait() => match std::fs::read_to_string(ready_file) {
                // Ready, and already done (a short lockstep run): its exit status is read later.
                Ok(t) => t,
                Err(_) => {
                    // Let the stderr reader catch the child's last words.
                    tokio::time::sleep(Duration::from_millis(50)).await;
                    bail!("{name} exited ({}) before it was ready: {}", s.map(|s| s.to_string()).unwrap_or_default(), m.tail_text())
                }
            },
            _ = tokio::time::sleep(Duration::from_secs(20)) => bail!("{name} was not ready within 20 s: {}", m.tail_text()),
        };
        let info = serde_json::from_str(&text)
            .with_context(|| format!("{name} wrote {text:?} as its ready file"))?;
        Ok((m, info))
    }

    /// The child's error for a report: from its "Error:" line (anyhow's), without a
    /// backtrace; else its last lines.
    fn tail_text(&self) -> String {
        let t = self.tail.lock().unwrap_or_else(|e| e.into_inner());
        let lines: Vec<&String> = t.iter().collect();
        match lines.iter().position(|l| l.starts_with("Error:")) {
            Some(i) => lines[i..]
                .iter()
                .take_while(|l| !l.contains("backtrace"))
                .map(|l| l.trim())
                .filter(|l| !l.is_empty())
                .collect::<Vec<_>>()
                .join(" "),
            None => lines
                .iter()
                .rev()
                .take(5)
                .rev()
                .map(|l| l.as_str())
                .collect::<Vec<_>>()
                .join(" | "),
        }
    }

    /// SIGTERM, then SIGKILL after a grace period.
    async fn stop(&mut self) {
        if let Some(pid) = self.child.id() {
            let _ = std::process::Command::new("kill")
                .args(["-TERM", &pid.to_string()])
                .status();
        }
        if tokio::time::timeout(Duration::from_secs(3), self.child.wait())
            .await
            .is_err()
        {
            let _ = self.child.kill().await;
        }
    }
}

/// The controller, and what its ready file says (its jets pty under `--jets-pty`).
async fn start_controller(
    cmd: Command,
    dir: &Path,
    opts: &RunOptions,
) -> Result<(Managed, serde_json::Value)> {
    let ready = dir.join("controller.ready");
    Managed::start("controller", cmd, &ready, opts.quiet, opts.cpu).await
}

/// The bridge, and what its ready file says (its pty under `--pty`).
async fn start_bridge(
    cmd: Command,
    dir: &Path,
    opts: &RunOptions,
) -> Result<(Managed, serde_json::Value)> {
    let ready = dir.join("hil-bridge.ready");
    Managed::start("hil-bridge", cmd, &ready, opts.quiet, opts.cpu).await
}

pub struct RunOptions {
    /// The CPU every child is pinned to (see [`lockstep_cpu`]); none: the OS places them.
    pub cpu: Option<usize>,
    pub transport: Transport,
    pub realtime: bool,
    pub noise: NoiseOptions,
    pub truth_log: Option<PathBuf>,
    pub controller_log: Option<PathBuf>,
    /// The run's MCAP log: the plant's and the controller's parts, merged here at the end.
    pub mcap: Option<PathBuf>,
    pub quiet: bool,
}

/// The CPU for a lockstep run's children: the last one this process may run on. A lockstep
/// loop is one sequential chain (plant → bridge → controller → plant), so it gains nothing
/// from a second core and pays for every hand-over between cores (≈ 80 µs a hop pair on this
/// kind of machine, against ≈ 10 µs for the hops themselves: issue 12's measurement); on one
/// CPU the hand-overs are plain context switches. The last CPU, because the first is where
/// the kernel's and other work tends to run.
pub fn lockstep_cpu() -> Option<usize> {
    let set = nix::sched::sched_getaffinity(nix::unistd::Pid::from_raw(0)).ok()?;
    (0..nix::sched::CpuSet::count())
        .rev()
        .find(|&c| set.is_set(c).unwrap_or(false))
}

/// Pins process `pid` (0: this one) to `cpu`; a failure (a CPU not allowed here) is logged,
/// not fatal: the run is as correct, only slower.
pub fn pin(pid: Option<u32>, cpu: usize, name: &str) {
    let Some(pid) = pid else { return };
    let mut set = nix::sched::CpuSet::new();
    let r = set
        .set(cpu)
        .and_then(|_| nix::sched::sched_setaffinity(nix::unistd::Pid::from_raw(pid as i32), &set));
    if let Err(e) = r {
        tracing::warn!("cannot pin {name} to CPU {cpu}: {e}");
    }
}

/// A scratch directory removed when dropped.
pub struct Scratch(pub PathBuf);
impl Scratch {
    /// A fresh folder `hil-PID-NANOS` in the temporary directory. Those of `hil` processes that
    /// no longer exist (a `kill -9` leaves its folder) are removed first.
    pub fn new() -> Result<Self> {
        Self::remove_orphans();
        let p = std::env::temp_dir().join(format!(
            "hil-{}-{}",
            std::process::id(),
            std::time::SystemTime::UNIX_EPOCH
                .elapsed()
                .map(|d| d.as_nanos())
                .unwrap_or(0)
        ));
        std::fs::create_dir_all(&p).with_context(|| format!("creating {}", p.display()))?;
        Ok(Self(p))
    }
}
impl Scratch {
    fn remove_orphans() {
        let Ok(entries) = std::fs::read_dir(std::env::temp_dir()) else {
            return;
        };
        for e in entries.flatten() {
            let name = e.file_name();
            let Some(pid) = name
                .to_str()
                .and_then(|n| n.strip_prefix("hil-"))
                .and_then(|n| n.split_once('-'))
                .and_then(|(pid, nanos)| nanos.parse::<u128>().ok().and(pid.parse::<u32>().ok()))
            else {
                continue;
            };
            if !Path::new(&format!("/proc/{pid}")).exists() {
                let _ = std::fs::remove_dir_all(e.path());
            }
        }
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn write_toml<T: serde::Serialize>(dir: &Path, name: &str, v: &T) -> Result<PathBuf> {
    let p = dir.join(name);
    std::fs::write(
        &p,
        toml::to_string(v).context("serialising a configuration")?,
    )
    .with_context(|| format!("writing {}", p.display()))?;
    Ok(p)
}

/// Runs the rig as processes; returns the run's summary (mode "processes").
///
/// The ports are picked free just before the children bind them; should another program take
/// one in between (a child then fails with "address in use" before it is ready), the run starts
/// again on new ports, up to three times.
pub async fn run_processes(
    scenario: &Scenario,
    controller: &ControllerConfig,
    opts: &RunOptions,
    shutdown: impl std::future::Future<Output = ()>,
) -> Result<RunSummary> {
    tokio::pin!(shutdown);
    let mut attempt = 0;
    loop {
        match run_once(scenario, controller, opts, &mut shutdown).await {
            Err(e) if attempt < 2 && format!("{e:#}").contains("in use") => {
                tracing::warn!("a port was taken before a child bound it; starting again: {e:#}");
                attempt += 1;
            }
            r => return r,
        }
    }
}

async fn run_once(
    scenario: &Scenario,
    controller: &ControllerConfig,
    opts: &RunOptions,
    shutdown: impl std::future::Future<Output = ()>,
) -> Result<RunSummary> {
    let scratch = Scratch::new()?;
    let scenario_file = write_toml(&scratch.0, "scenario.toml", &scenario.plant)?;
    let controller_file = write_toml(&scratch.0, "controller.toml", controller)?;
    let faults_file = write_toml(&scratch.0, "faults.toml", &opts.noise.faults)?;
    let (bridge_in, controller_in, commands) =
        (free_udp_port()?, free_udp_port()?, free_udp_port()?);
    // Each link's sender binds a known port and its receiver takes datagrams from that port
    // only: nothing else on the machine can steer the jets or feed the controller fixes.
    let (plant_out, bridge_out, controller_out) =
        (free_udp_port()?, free_udp_port()?, free_udp_port()?);
    let lossy = opts.noise.faults.may_lose_fixes();

    let mut bridge_cmd = program("hil-bridge")?;
    bridge_cmd.args([
        "--from",
        &format!("udp://127.0.0.1:{bridge_in}?from=127.0.0.1:{plant_out}"),
        "--seed",
        &opts.noise.seed.to_string(),
    ]);
    bridge_cmd.args(["--faults", faults_file.to_str().unwrap_or_default()]);
    bridge_cmd.args([
        "--heading-noise-scale",
        &opts.noise.heading_scale.to_string(),
    ]);
    match &opts.noise.noise {
        Some(n) => bridge_cmd.args(["--noise", n.to_str().unwrap_or_default()]),
        None => bridge_cmd.args(["--noise", "none"]),
    };
    if let Some(h) = &opts.noise.heading_noise {
        bridge_cmd.args(["--heading-noise", h.to_str().unwrap_or_default()]);
    }
    let adam = controller.jets_format == controller::config::JetsFormat::Adam4024;
    // The ADAM-4024 line over serial is a second pty pair: the controller's (a real bench has
    // the RS-485 adapter there), which the plant's emulated modules open.
    let jets_pty = adam && opts.transport == Transport::Serial;
    let mut controller_cmd = program("controller")?;
    controller_cmd.args(["--config", controller_file.to_str().unwrap_or_default()]);
    if jets_pty {
        controller_cmd.arg("--jets-pty");
    } else {
        controller_cmd.args([
            "--jets",
            &format!("udp://127.0.0.1:{commands}?bind=127.0.0.1:{controller_out}"),
        ]);
    }
    if let Some(l) = &opts.controller_log {
        controller_cmd.args(["--log", l.to_str().unwrap_or_default()]);
    }
    let mcap_parts = [
        scratch.0.join("plant.mcap"),
        scratch.0.join("controller.mcap"),
    ];
    if opts.mcap.is_some() {
        controller_cmd.arg("--mcap").arg(&mcap_parts[1]);
    }

    let bridge_summary = scratch.0.join("hil-bridge.json");
    let plant_summary = scratch.0.join("plant.json");
    let controller_summary = scratch.0.join("controller.json");
    controller_cmd
        .arg("--summary-file")
        .arg(&controller_summary);
    // --json: the summary goes to the (discarded) stdout rather than the user's terminal.
    bridge_cmd
        .arg("--json")
        .arg("--summary-file")
        .arg(&bridge_summary);
    let mut children: Vec<Managed> = vec![];
    let mut interrupted = false;
    let mut controller_ready = serde_json::Value::Null;
    let result = async {
        match opts.transport {
            Transport::Udp => {
                controller_cmd.args([
                    "--position",
                    &format!("udp://127.0.0.1:{controller_in}?from=127.0.0.1:{bridge_out}"),
                ]);
                let (c, info) = start_controller(controller_cmd, &scratch.0, opts).await?;
                children.push(c);
                controller_ready = info;
                bridge_cmd.args([
                    "--to",
                    &format!("udp://127.0.0.1:{controller_in}?bind=127.0.0.1:{bridge_out}"),
                ]);
                children.push(start_bridge(bridge_cmd, &scratch.0, opts).await?.0);
            }
            Transport::Serial => {
                bridge_cmd.arg("--pty");
                let (b, info) = start_bridge(bridge_cmd, &scratch.0, opts).await?;
                children.push(b);
                let pty = info["pty"]
                    .as_str()
                    .ok_or_else(|| anyhow!("hil-bridge's ready file names no pty: {info}"))?
                    .to_string();
                controller_cmd.args(["--position", &format!("serial://{pty}?baud=115200")]);
                let (c, info) = start_controller(controller_cmd, &scratch.0, opts).await?;
                children.push(c);
                controller_ready = info;
            }
        }
        let mut plant_cmd = program("plant")?;
        plant_cmd.args(["--scenario", scenario_file.to_str().unwrap_or_default()]);
        plant_cmd.arg("--summary-file").arg(&plant_summary);
        if let Some(k) = &controller.auth_key_file {
            plant_cmd.arg("--auth-key-file").arg(k);
        }
        plant_cmd.args([
            "--gps",
            &format!("udp://127.0.0.1:{bridge_in}?bind=127.0.0.1:{plant_out}"),
        ]);
        if jets_pty {
            let pty = controller_ready["jets_pty"].as_str().ok_or_else(|| {
                anyhow!("the controller's ready file names no jets pty: {controller_ready}")
            })?;
            plant_cmd.args(["--commands", &format!("serial://{pty}?baud=115200")]);
        } else {
            plant_cmd.args([
                "--commands",
                &format!("udp://127.0.0.1:{commands}?from=127.0.0.1:{controller_out}"),
            ]);
        }
        if adam {
            plant_cmd.args(["--commands-format", "adam4024"]);
        }
        plant_cmd.args([
            "--clock",
            if opts.realtime {
                "realtime"
            } else {
                "lockstep"
            },
        ]);
        if lossy {
            // A lossy GPS path loses fixes: lockstep keeps the last command and goes on.
            plant_cmd.args(["--unanswered", "hold", "--lockstep-timeout", "0.1"]);
        }
        if let Some(l) = &opts.truth_log {
            plant_cmd.args(["--log", l.to_str().unwrap_or_default()]);
        }
        if opts.mcap.is_some() {
            plant_cmd.arg("--mcap").arg(&mcap_parts[0]);
        }
        let (plant, _) = Managed::start(
            "plant",
            plant_cmd,
            &scratch.0.join("plant.ready"),
            opts.quiet,
            opts.cpu,
        )
        .await?;
        children.push(plant);
        let plant_idx = children.len() - 1;
        tokio::pin!(shutdown);
        let (others, rest) = children.split_at_mut(plant_idx);
        let plant = &mut rest[0];
        let status = loop {
            tokio::select! {
                s = plant.child.wait() => break s.context("waiting for the plant")?,
                _ = &mut shutdown => {
                    interrupted = true;
                    plant.stop().await;
                    break plant.child.wait().await.context("waiting for the plant")?;
                }
                // A dead controller or bridge is a failed run, found within 0.2 s (in real
                // time the plant would otherwise run on to its end with idle jets).
                _ = tokio::time::sleep(Duration::from_millis(200)) => {
                    for c in others.iter_mut() {
                        if let Ok(Some(s)) = c.child.try_wait() {
                            plant.stop().await;
                            bail!("{} exited early ({s}): {}", c.name, c.tail_text());
                        }
                    }
                }
            }
        };
        for c in others.iter_mut() {
            if let Ok(Some(s)) = c.child.try_wait() {
                bail!("{} exited early ({s}): {}", c.name, c.tail_text());
            }
        }
        if !status.success() {
            bail!(
                "plant failed ({status}): {}",
                children[plant_idx].tail_text()
            );
        }
        let out = std::fs::read_to_string(&plant_summary)
            .with_context(|| format!("reading the plant's summary {}", plant_summary.display()))?;
        let v: plant::Summary = serde_json::from_str(&out)
            .with_context(|| format!("the plant's summary is not one: {out:?}"))?;
        Ok(v)
    }
    .await;
    for c in children.iter_mut().rev() {
        c.stop().await;
    }
    let mut plant = result?;
    plant.interrupted |= interrupted;
    // Written by the bridge as it stops (SIGTERM above).
    let text = std::fs::read_to_string(&bridge_summary)
        .with_context(|| format!("reading the bridge's summary {}", bridge_summary.display()))?;
    let bridge = serde_json::from_str(&text)
        .with_context(|| format!("the bridge's summary is not one: {text:?}"))?;
    // Written by the controller as it stops.
    let text = std::fs::read_to_string(&controller_summary).with_context(|| {
        format!(
            "reading the controller's summary {}",
            controller_summary.display()
        )
    })?;
    let controller_counters = serde_json::from_str(&text)
        .with_context(|| format!("the controller's summary is not one: {text:?}"))?;
    if let Some(out) = &opts.mcap {
        record::mcap_log::merge(&mcap_parts, out)
            .with_context(|| format!("merging the processes' MCAP logs into {}", out.display()))?;
    }
    Ok(RunSummary {
        mode: "processes".into(),
        // The plant sees only its own UDP link to the bridge; the rig's transport is the
        // controller's.
        transport: opts.transport.name().into(),
        omega_n: scenario.omega_n,
        plant,
        estimator: controller.estimator.kind.name().into(),
        bridge,
        controller: controller_counters,
    })
}
