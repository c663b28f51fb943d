//! `hil run`: plant, bridge and controller as three OS processes with their links wired,
//! started in the order that lets each find its peer listening, stopped together. A child
//! that fails stops the others, and its error is the launcher's.
//! What each child is started with is data first ([`plan`]: a [`LaunchPlan`], tested without
//! starting anything); a spawner then runs the plan.

use std::collections::{HashMap, VecDeque};
use std::ffi::OsString;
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
use crate::summary::{RunFailed, RunSummary};

/// How the controller gets its GPS in `hil run`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Transport {
    /// Every link on loopback UDP.
    Udp,
    /// The controller reads its GPS from the bridge's pty, as from a serial port.
    Serial,
}

impl Transport {
    /// Its name in summaries and on the command line.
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
    name: String,
    child: Child,
    /// Stopped as a process group (an external controller: a shell script's children too).
    group: bool,
    tail: Arc<Mutex<VecDeque<String>>>,
}

impl Managed {
    /// Spawns `cmd` in its own process group, ending with hil (see
    /// `links::supervision::exit_with_parent`), its stderr forwarded with `[name]` before each
    /// line (unless `quiet`) and its last lines kept.
    fn spawn(
        name: String,
        mut cmd: Command,
        quiet: bool,
        cpu: Option<usize>,
        group: bool,
    ) -> Result<Self> {
        cmd.stdin(Stdio::null())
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
            pin(child.id(), cpu, &name);
        }
        let stderr = child
            .stderr
            .take()
            .ok_or_else(|| anyhow!("{name}: no stderr"))?;
        let tail = Arc::new(Mutex::new(VecDeque::new()));
        let t2 = tail.clone();
        let prefix = format!("[{name}] ");
        tokio::spawn(async move {
            let mut lines = BufReader::new(stderr).lines();
            while let Ok(Some(l)) = lines.next_line().await {
                if !quiet {
                    // Drained whether or not hil's own stderr is still open.
                    links::supervision::say(&format!("{prefix}{l}"));
                }
                let mut t = t2.lock().unwrap_or_else(|e| e.into_inner());
                t.push_back(l);
                if t.len() > 200 {
                    t.pop_front();
                }
            }
        });
        Ok(Managed {
            name,
            child,
            group,
            tail,
        })
    }

    /// Spawns one of hil's own programs with `--ready-file` and waits until it writes it (once
    /// its links are open); returns what it wrote. Readiness is a file, not a log line, so it
    /// holds whatever `RUST_LOG` says.
    async fn start(
        name: String,
        mut cmd: Command,
        ready_file: &Path,
        quiet: bool,
        cpu: Option<usize>,
    ) -> Result<(Self, serde_json::Value)> {
        cmd.arg("--ready-file").arg(ready_file);
        let mut m = Self::spawn(name, cmd, quiet, cpu, false)?;
        let info = m.ready(ready_file).await?;
        Ok((m, info))
    }

    /// Waits for the child's ready file (20 s at most, or until it dies); returns what it holds
    /// as JSON (any text that is not JSON, or an empty file: null).
    async fn ready(&mut self, ready_file: &Path) -> Result<serde_json::Value> {
        let name = self.name.clone();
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
            s = self.child.wait() => match std::fs::read_to_string(ready_file) {
                // Ready, and already done (a short lockstep run): its exit status is read later.
                Ok(t) => t,
                Err(_) => {
                    // Let the stderr reader catch the child's last words.
                    tokio::time::sleep(Duration::from_millis(50)).await;
                    bail!("{name} exited ({}) before it was ready: {}", s.map(|s| s.to_string()).unwrap_or_default(), self.tail_text())
                }
            },
            _ = tokio::time::sleep(Duration::from_secs(20)) => bail!("{name} was not ready within 20 s: {}", self.tail_text()),
        };
        if self.group {
            // A user's program may write anything, or nothing, to say it is ready.
            return Ok(serde_json::from_str(&text).unwrap_or(serde_json::Value::Null));
        }
        serde_json::from_str(&text)
            .with_context(|| format!("{name} wrote {text:?} as its ready file"))
    }

    /// The child's error for a report: from its last "error:" line (what
    /// `links::supervision::exit_status` says; "Error:", anyhow's own), without a backtrace;
    /// else its last lines.
    fn tail_text(&self) -> String {
        let t = self.tail.lock().unwrap_or_else(|e| e.into_inner());
        let lines: Vec<&String> = t.iter().collect();
        match lines
            .iter()
            .rposition(|l| l.starts_with("Error:") || l.starts_with("error: "))
        {
            Some(i) => lines[i..]
                .iter()
                .take_while(|l| !l.contains("backtrace"))
                .map(|l| l.trim_start_matches("error: ").trim())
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

    /// SIGTERM (and SIGCONT, so a stopped child acts on it), then SIGKILL after a grace
    /// period; returns how it ended.
    async fn stop(&mut self) -> Option<std::process::ExitStatus> {
        if let Some(pid) = self.child.id() {
            // A group is its leader's pid, negated (the child leads its own: `process_group(0)`).
            let target = if self.group {
                format!("-{pid}")
            } else {
                pid.to_string()
            };
            for signal in ["-TERM", "-CONT"] {
                let _ = std::process::Command::new("kill")
                    .args([signal, "--", &target])
                    .status();
            }
        }
        match tokio::time::timeout(Duration::from_secs(3), self.child.wait()).await {
            Ok(s) => s.ok(),
            Err(_) => {
                if self.group
                    && let Some(pid) = self.child.id()
                {
                    let _ = std::process::Command::new("kill")
                        .args(["-KILL", "--", &format!("-{pid}")])
                        .status();
                }
                let _ = self.child.kill().await;
                self.child.wait().await.ok()
            }
        }
    }
}

/// How `hil run` runs the three: the CPU they share, the links, the clock, the bridge's
/// noise and the files the run keeps.
pub struct RunOptions {
    /// The CPU every child is pinned to (see [`lockstep_cpu`]); none: the OS places them.
    pub cpu: Option<usize>,
    /// How the controller gets its GPS.
    pub transport: Transport,
    /// Paced by the wall clock (else lockstep).
    pub realtime: bool,
    /// The bridge's noise, seed and faults.
    pub noise: NoiseOptions,
    /// The plant's truth record (CSV).
    pub truth_log: Option<PathBuf>,
    /// The controller's own log (its `--log`).
    pub controller_log: Option<PathBuf>,
    /// The run's MCAP log: the plant's and the controller's parts, merged here at the end.
    pub mcap: Option<PathBuf>,
    /// Where the controller sends its ALR alarm sentences (its `--alerts`).
    pub alerts: Option<links::LinkAddress>,
    /// Do not forward the children's logs.
    pub quiet: bool,
    /// A program of the user's in the controller's place (`--controller-cmd`); None: hil's own.
    pub external: Option<ExternalController>,
}

/// How the rig knows an external controller is ready for the first fix.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ControllerReady {
    /// It answers the first fix: the plant sends that fix again every 0.5 s until a command
    /// answers it (20 s at most), and only then goes on (in real time, starts its clock).
    Answer,
    /// It writes the file named by `{ready_file}` (`DP_HIL_READY_FILE`) once its links are
    /// open; the bridge and the plant start after that (20 s at most).
    File,
}

/// A controller program of the user's run in the place of hil's own (`hil run
/// --controller-cmd`): its command line with the placeholders still in, how it says it is
/// ready, and how long the plant waits in lockstep for its answer to a fix.
#[derive(Debug, Clone, PartialEq)]
pub struct ExternalController {
    /// The command line as the user gave it (for the summary).
    pub text: String,
    /// The command line as words (split as a POSIX shell would, no shell run), with
    /// [`PLACEHOLDERS`] in them.
    pub words: Vec<String>,
    /// How it says it is ready.
    pub ready: ControllerReady,
    /// Lockstep: wall-clock seconds the plant waits for the command answering a fix before it
    /// holds the last one (counted as `fixes_unanswered`).
    pub answer_timeout_s: f64,
}

/// What `--controller-cmd` replaces in its words, and the environment variable each is also
/// given as: the links are addresses in hil's syntax (README, "Links").
pub const PLACEHOLDERS: [(&str, &str, &str); 9] = [
    (
        "{position}",
        "DP_HIL_POSITION",
        "where the GPS sentences (GGA, RMC, HDT) arrive",
    ),
    (
        "{heading}",
        "DP_HIL_HEADING",
        "where the heading sentences arrive (in hil run, the position link)",
    ),
    (
        "{jets}",
        "DP_HIL_JETS",
        "where the jet commands go, in --jets-format",
    ),
    (
        "{feedback}",
        "DP_HIL_FEEDBACK",
        "where the jets' answers come back (the jets link for trc, modbus, adam4024; none for frame)",
    ),
    (
        "{jets_format}",
        "DP_HIL_JETS_FORMAT",
        "frame, adam4024, trc or modbus",
    ),
    (
        "{ready_file}",
        "DP_HIL_READY_FILE",
        "the file to write once ready (with --controller-ready file)",
    ),
    (
        "{config}",
        "DP_HIL_CONFIG",
        "the configuration hil's own controller would be given (TOML)",
    ),
    (
        "{scenario}",
        "DP_HIL_SCENARIO",
        "the scenario being run (TOML)",
    ),
    ("{hil}", "DP_HIL_EXE", "the running hil executable"),
];

/// The links and files an external controller is given, by placeholder (see [`PLACEHOLDERS`]).
#[derive(Debug, Clone, PartialEq)]
pub struct ExternalLaunch {
    /// The command line as the user gave it.
    pub text: String,
    /// The user's words, placeholders in.
    pub words: Vec<String>,
    /// How it says it is ready.
    pub ready: ControllerReady,
    /// Each placeholder's value but `{position}` and `{heading}` over serial (the bridge's pty,
    /// known once the bridge is ready: [`ExternalLaunch::values`] takes it then).
    pub values: Vec<(&'static str, String)>,
    /// The station, for the program's environment: `DP_HIL_TARGET_*`, `DP_HIL_SITE_*`, the fix
    /// rate and ω_n.
    pub station: Vec<(&'static str, String)>,
}

impl ExternalLaunch {
    /// Every placeholder's value, `position` filling `{position}` and `{heading}` when the plan
    /// left them open.
    fn values(&self, position: Option<&str>) -> Vec<(&'static str, String)> {
        let mut v = self.values.clone();
        if let Some(p) = position {
            v.retain(|(k, _)| *k != "{position}" && *k != "{heading}");
            v.push(("{position}", p.to_string()));
            v.push(("{heading}", p.to_string()));
        }
        v
    }

    /// The program and its arguments, placeholders replaced (`position`: see
    /// [`ExternalLaunch::values`]).
    pub fn argv(&self, position: Option<&str>) -> Vec<String> {
        let values = self.values(position);
        self.words
            .iter()
            .map(|w| values.iter().fold(w.clone(), |w, (k, v)| w.replace(k, v)))
            .collect()
    }

    /// The variables added to its environment: each placeholder's, and the station's.
    pub fn env(&self, position: Option<&str>) -> Vec<(String, String)> {
        let values = self.values(position);
        PLACEHOLDERS
            .iter()
            .filter_map(|(k, var, _)| {
                let v = values.iter().find(|(p, _)| p == k)?;
                Some((var.to_string(), v.1.clone()))
            })
            .chain(self.station.iter().map(|(k, v)| (k.to_string(), v.clone())))
            .collect()
    }

    /// How it is named in logs and errors: `controller (PROGRAM)`.
    pub fn label(&self) -> String {
        let argv = self.argv(None);
        let program = argv.first().map(String::as_str).unwrap_or("?");
        let base = Path::new(program)
            .file_name()
            .and_then(|n| n.to_str())
            .unwrap_or(program);
        format!("controller ({base})")
    }
}

/// Splits `--controller-cmd`'s text into words as a POSIX shell would (quotes and
/// backslashes; no expansion, no shell run: the addresses carry `?` and `&`).
pub fn controller_words(text: &str) -> Result<Vec<String>> {
    let words = shlex::split(text).ok_or_else(|| {
        anyhow!("--controller-cmd {text:?}: an unclosed quote or a trailing backslash")
    })?;
    if words.is_empty() {
        bail!("--controller-cmd is empty: give the program to run and its arguments");
    }
    for w in &words {
        let mut rest = w.as_str();
        while let Some(i) = rest.find('{') {
            let tail = &rest[i..];
            let end = tail.find('}').map_or(tail.len(), |j| j + 1);
            let p = &tail[..end];
            // Only `{name}` is taken for a placeholder: other braces (a shell snippet's `{}`,
            // awk's `{print $1}`) are the program's own.
            let named = p.len() > 2
                && p.ends_with('}')
                && p[1..p.len() - 1]
                    .chars()
                    .all(|c| c.is_ascii_lowercase() || c == '_');
            if named && !PLACEHOLDERS.iter().any(|(k, _, _)| *k == p) {
                let known: Vec<_> = PLACEHOLDERS.iter().map(|(k, _, _)| *k).collect();
                bail!(
                    "--controller-cmd: {p:?} is no placeholder (they are {})",
                    known.join(", ")
                );
            }
            rest = &tail[1..];
        }
    }
    Ok(words)
}

/// The CPU for a lockstep run's children: the last one this process may run on. A lockstep
/// loop is one sequential chain (plant → bridge → controller → plant), so it gains nothing
/// from a second core and pays for every hand-over between cores (≈ 80 µs a hop pair on this
/// kind of machine, against ≈ 10 µs for the hops themselves: issue 12's measurement); on one
/// CPU the hand-overs are plain context switches. The last CPU, because the first is where
/// the kernel's and other work tends to run.
pub fn lockstep_cpu() -> Option<usize> {
    allowed_cpus().first().copied()
}

/// The CPUs this process may run on, the last first (the order [`lockstep_cpu`] prefers).
pub fn allowed_cpus() -> Vec<usize> {
    let Ok(set) = nix::sched::sched_getaffinity(nix::unistd::Pid::from_raw(0)) else {
        return vec![];
    };
    (0..nix::sched::CpuSet::count())
        .rev()
        .filter(|&c| set.is_set(c).unwrap_or(false))
        .collect()
}

/// A CPU for one lockstep run's children, held for as long as the value lives: other `hil
/// run`s then pick another (ten runs at once on one CPU took 17.7 s each against 1.4 s alone).
#[derive(Debug)]
pub struct CpuLease {
    /// The CPU.
    pub cpu: usize,
    /// The CPU's slot's lock file, locked (none: shared, every slot being held by other runs,
    /// or chosen by the user). The kernel drops the lock when the file is closed, however the run
    /// ends (`kill -9` too), so a lock never outlives its run.
    _lock: Option<std::fs::File>,
}

impl CpuLease {
    /// `cpu`, not held against other runs (`--cpu N`: the user's choice).
    pub fn shared(cpu: usize) -> Self {
        Self { cpu, _lock: None }
    }

    /// Whether this run holds the CPU against other runs.
    pub fn is_held(&self) -> bool {
        self._lock.is_some()
    }
}

/// Lock files a CPU has, one per run pinned there: runs fill the CPUs round-robin (a slot on
/// every CPU before a second slot on any), so ten runs on two CPUs are five and five. 16: past
/// that many lockstep runs a CPU, the machine is far beyond what pinning is for.
const SLOTS_PER_CPU: usize = 16;

/// A CPU from `cpus` (in order of preference) for a run: the first slot no other run holds,
/// slot 0 of every CPU before slot 1 of any, each a lock file `dp-hil-cpu-N-SLOT.lock` in `dir`
/// locked with `flock` (never waited for). A run alone takes the first CPU, [`lockstep_cpu`]'s;
/// a second at the same time the next. When every slot is held, or `dir` takes no file, the
/// first CPU, shared (pinning changes a run's speed, never its result). None when `cpus` is
/// empty.
pub fn lease_cpu(dir: &Path, cpus: &[usize]) -> Option<CpuLease> {
    let first = *cpus.first()?;
    for slot in 0..SLOTS_PER_CPU {
        for &cpu in cpus {
            let path = dir.join(format!("dp-hil-cpu-{cpu}-{slot}.lock"));
            let Ok(file) = std::fs::OpenOptions::new()
                .create(true)
                .truncate(false)
                .write(true)
                .open(&path)
            else {
                tracing::debug!("cannot open {}: CPU {first} shared", path.display());
                return Some(CpuLease::shared(first));
            };
            if file.try_lock().is_ok() {
                return Some(CpuLease {
                    cpu,
                    _lock: Some(file),
                });
            }
        }
    }
    tracing::info!(
        "every CPU hil may use has {SLOTS_PER_CPU} lockstep runs: CPU {first} shared (slower, \
         the same result)"
    );
    Some(CpuLease::shared(first))
}

/// [`lease_cpu`] over the CPUs this process may use, in the temporary directory.
pub fn lockstep_cpu_lease() -> Option<CpuLease> {
    lease_cpu(&std::env::temp_dir(), &allowed_cpus())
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

/// One of the three programs `hil run` starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ChildKind {
    /// The plant (`hil plant`).
    Plant,
    /// The bridge (`hil hil-bridge`).
    Bridge,
    /// The controller (`hil controller`).
    Controller,
}

impl ChildKind {
    /// Its subcommand of `hil`, and its name in logs.
    pub fn name(self) -> &'static str {
        match self {
            ChildKind::Plant => "plant",
            ChildKind::Bridge => "hil-bridge",
            ChildKind::Controller => "controller",
        }
    }
}

/// An argument only known once another child is ready: the pty that child opened, named in
/// its ready file, as a serial link `serial://PTY?baud=115200`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PtyInput {
    /// The flag that takes the link.
    pub flag: &'static str,
    /// The child whose ready file names the pty (started before this one).
    pub from: ChildKind,
    /// The ready file's key for it.
    pub key: &'static str,
}

/// One child as data: what it is started with, where it says it is ready.
#[derive(Debug, Clone, PartialEq)]
pub struct ChildPlan {
    /// Which program.
    pub kind: ChildKind,
    /// Its arguments after the program's name, but for `pty_input` and `--ready-file`.
    pub args: Vec<OsString>,
    /// A pty another child opens, passed once that one is ready.
    pub pty_input: Option<PtyInput>,
    /// Where it writes its ready file (with `--ready-file`).
    pub ready_file: PathBuf,
    /// A program of the user's in this child's place (the controller's): `args` are then its
    /// whole command line as far as the plan knows it.
    pub external: Option<ExternalLaunch>,
}

impl ChildPlan {
    /// The value that follows `flag` in the arguments, if the flag is there.
    pub fn arg(&self, flag: &str) -> Option<&OsString> {
        let i = self.args.iter().position(|a| a == flag)?;
        self.args.get(i + 1)
    }

    /// True when `flag` is among the arguments.
    pub fn has(&self, flag: &str) -> bool {
        self.args.iter().any(|a| a == flag)
    }
}

/// One suite sensor's two links (plant → bridge → controller), as [`Ports`]' pairs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SuitePorts {
    /// The bridge's input for the sensor.
    pub bridge_in: u16,
    /// The plant's sending port for it.
    pub plant_out: u16,
    /// The controller's input for it.
    pub controller_in: u16,
    /// The bridge's sending port for it.
    pub bridge_out: u16,
}

impl SuitePorts {
    /// Four ports free now (see [`Ports::free`]).
    pub fn free() -> Result<Self> {
        Ok(Self {
            bridge_in: free_udp_port()?,
            plant_out: free_udp_port()?,
            controller_in: free_udp_port()?,
            bridge_out: free_udp_port()?,
        })
    }
}

/// The loopback ports of one attempt: each link's receiver and the sender's bound port (each
/// link's receiver takes datagrams from that port only: nothing else on the machine can steer
/// the jets or feed the controller fixes).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Ports {
    /// The bridge's input (the plant's sentences).
    pub bridge_in: u16,
    /// The controller's position input (UDP transport).
    pub controller_in: u16,
    /// The plant's command input.
    pub commands: u16,
    /// The plant's sending port.
    pub plant_out: u16,
    /// The bridge's sending port.
    pub bridge_out: u16,
    /// The controller's sending port.
    pub controller_out: u16,
    /// Each suite sensor's links, in the order of the scenario's `[sensors]`
    /// (`SensorSuite::names`); empty without a suite.
    pub suite: Vec<SuitePorts>,
}

impl Ports {
    /// Six ports free now, and four for each of `suite` sensors (taken again by the children a
    /// moment later; see [`run_processes`] for the race).
    pub fn free(suite: usize) -> Result<Self> {
        Ok(Self {
            suite: (0..suite)
                .map(|_| SuitePorts::free())
                .collect::<Result<_>>()?,
            bridge_in: free_udp_port()?,
            controller_in: free_udp_port()?,
            commands: free_udp_port()?,
            plant_out: free_udp_port()?,
            bridge_out: free_udp_port()?,
            controller_out: free_udp_port()?,
        })
    }
}

/// A whole `hil run` as data: the files to write, the children in the order they start, the
/// files they leave. Built by [`plan`] without touching anything.
#[derive(Debug, Clone, PartialEq)]
pub struct LaunchPlan {
    /// Configuration files the children read, with their contents.
    pub files: Vec<(PathBuf, String)>,
    /// In start order: each child's peer is listening, or its pty open, before it starts; the
    /// plant, which drives the loop, last.
    pub children: Vec<ChildPlan>,
    /// Where each child writes its summary as it stops.
    pub plant_summary: PathBuf,
    /// The bridge's summary.
    pub bridge_summary: PathBuf,
    /// The controller's summary.
    pub controller_summary: PathBuf,
    /// The plant's and the controller's MCAP parts, merged into `--mcap` at the end.
    pub mcap_parts: Option<[PathBuf; 2]>,
}

impl LaunchPlan {
    /// The plan of one child.
    pub fn child(&self, kind: ChildKind) -> &ChildPlan {
        self.children
            .iter()
            .find(|c| c.kind == kind)
            .expect("a plan has all three children")
    }
}

/// Arguments from string literals and paths alike.
fn args<const N: usize>(a: [&dyn AsRef<std::ffi::OsStr>; N]) -> Vec<OsString> {
    a.iter().map(|x| x.as_ref().to_os_string()).collect()
}

/// A link's sending end: to loopback port `to`, from port `bind` (which the receiver checks).
fn sender(to: u16, bind: u16) -> OsString {
    format!("udp://127.0.0.1:{to}?bind=127.0.0.1:{bind}").into()
}

/// A link's receiving end: on loopback port `on`, taking datagrams from port `from` only.
fn receiver(on: u16, from: u16) -> OsString {
    format!("udp://127.0.0.1:{on}?from=127.0.0.1:{from}").into()
}

/// The plan of a `hil run` in scratch folder `dir` on `ports`.
pub fn plan(
    scenario: &Scenario,
    controller: &ControllerConfig,
    opts: &RunOptions,
    ports: &Ports,
    dir: &Path,
) -> Result<LaunchPlan> {
    crate::harness::check_sensor_fault_names(scenario, &opts.noise.faults)?;
    // The suite: each sensor on links of its own through the one bridge (see
    // `hil_bridge::suite` for why one), in the scenario's order.
    let suite_names = scenario.plant.sensors.names();
    anyhow::ensure!(
        ports.suite.len() == suite_names.len(),
        "the plan has {} suite port sets for {} suite sensors",
        ports.suite.len(),
        suite_names.len()
    );
    // A receiver's freeze is the in-process rig's (after its GPS path, `FrozenOutput`): the
    // bridge process does not repeat a frozen solution yet.
    anyhow::ensure!(
        !scenario
            .plant
            .sensors
            .errors
            .iter()
            .any(|e| e.kind == plant::sensors::ReceiverErrorKind::Freeze),
        "scenario {}: a receiver's freeze ([[sensors.errors]] kind = \"freeze\") is applied by \
         the in-process rig only: run it with `hil sim --scenario` (or freeze the sensor on the \
         bridge: --sensor-fault NAME:freeze@AT)",
        scenario.plant.name
    );
    anyhow::ensure!(
        suite_names.is_empty() || opts.external.is_none(),
        "scenario {}: --controller-cmd is given no links for the sensor suite ([sensors]); run \
         hil's own controller, or a scenario without [sensors]",
        scenario.plant.name
    );
    let toml_file = |name: &str, text: Result<String, toml::ser::Error>| -> Result<_> {
        Ok((dir.join(name), text.context("serialising a configuration")?))
    };
    let files = vec![
        toml_file("scenario.toml", toml::to_string(&scenario.plant))?,
        toml_file("controller.toml", toml::to_string(controller))?,
        toml_file("faults.toml", toml::to_string(&opts.noise.faults))?,
    ];
    let [scenario_file, controller_file, faults_file] =
        [0, 1, 2].map(|i| files[i].0.clone().into_os_string());
    let p = ports;
    let serial = opts.transport == Transport::Serial;
    // A jets line that answers (the ADAM-4024 bus) over serial is a second pty pair: the
    // controller's (a real bench has the RS-485 adapter there), which the plant's emulated
    // devices open.
    let jets_format = controller.jets_format;
    let external = opts.external.as_ref();
    // A program of the user's is not asked to open a pty: its jets stay on loopback.
    let jets_pty = jets_format.answers() && serial && external.is_none();
    // Modbus off the pty is Modbus TCP: the plant the server, the controller its client.
    let modbus_tcp = jets_format == controller::config::JetsFormat::Modbus && !jets_pty;
    // Where the controller's commands go, when not on the pty: the plant's Modbus TCP server,
    // or its UDP port (sent from the port it takes commands from).
    let jets_link: OsString = if modbus_tcp {
        format!("tcp://127.0.0.1:{}", p.commands).into()
    } else {
        sender(p.commands, p.controller_out)
    };
    let mcap_parts = opts
        .mcap
        .as_ref()
        .map(|_| [dir.join("plant.mcap"), dir.join("controller.mcap")]);
    let plant_summary = dir.join("plant.json");
    let bridge_summary = dir.join("hil-bridge.json");
    let controller_summary = dir.join("controller.json");

    let mut bridge = args([
        &"--from",
        &receiver(p.bridge_in, p.plant_out),
        &"--seed",
        &opts.noise.seed.to_string(),
        &"--faults",
        &faults_file,
        &"--heading-noise-scale",
        &opts.noise.heading_scale.to_string(),
        &"--noise",
    ]);
    bridge.push(match &opts.noise.noise {
        Some(n) => n.clone().into_os_string(),
        None => "none".into(),
    });
    if let Some(h) = &opts.noise.heading_noise {
        bridge.extend(args([&"--heading-noise", h]));
    }
    for (name, sp) in suite_names.iter().zip(&ports.suite) {
        let path = format!(
            "{name}={},{}",
            receiver(sp.bridge_in, sp.plant_out).to_string_lossy(),
            sender(sp.controller_in, sp.bridge_out).to_string_lossy()
        );
        bridge.extend(args([&"--path", &path]));
    }
    // --json: the summary goes to the (discarded) stdout rather than the user's terminal.
    bridge.extend(args([&"--json", &"--summary-file", &bridge_summary]));
    if serial {
        bridge.push("--pty".into());
    } else {
        bridge.extend(args([&"--to", &sender(p.controller_in, p.bridge_out)]));
    }

    // A jets line that does not drain has stopped the rig: the controller ends the run naming
    // it (and its summary says what it dropped), which ends the others.
    let mut control = args([&"--config", &controller_file, &"--stop-on-jets-stall"]);
    if jets_pty {
        control.push("--jets-pty".into());
    } else {
        control.extend(args([&"--jets", &jets_link]));
    }
    if let Some(l) = &opts.controller_log {
        control.extend(args([&"--log", l]));
    }
    if let Some(parts) = &mcap_parts {
        control.extend(args([&"--mcap", &parts[1]]));
    }
    if let Some(a) = &opts.alerts {
        control.extend(args([&"--alerts", &a.to_string()]));
    }
    control.extend(args([&"--summary-file", &controller_summary]));
    for (name, sp) in suite_names.iter().zip(&ports.suite) {
        let input = receiver(sp.controller_in, sp.bridge_out);
        match name.as_str() {
            plant::sensors::GYRO => control.extend(args([&"--gyro", &input])),
            plant::sensors::WIND => control.extend(args([&"--wind", &input])),
            _ => {
                let mut r = OsString::from(format!("{name}="));
                r.push(&input);
                control.extend(args([&"--reference", &r]));
            }
        }
    }
    if !serial {
        control.extend(args([
            &"--position",
            &receiver(p.controller_in, p.bridge_out),
        ]));
    }

    let mut plant = args([
        &"--scenario",
        &scenario_file,
        &"--summary-file",
        &plant_summary,
    ]);
    if let Some(k) = &controller.auth_key_file {
        plant.extend(args([&"--auth-key-file", k]));
    }
    plant.extend(args([&"--gps", &sender(p.bridge_in, p.plant_out)]));
    for (name, sp) in suite_names.iter().zip(&ports.suite) {
        let mut s = OsString::from(format!("{name}="));
        s.push(sender(sp.bridge_in, sp.plant_out));
        plant.extend(args([&"--sensor", &s]));
    }
    if modbus_tcp {
        plant.extend(args([
            &"--commands",
            &format!("tcp-server://127.0.0.1:{}", p.commands),
        ]));
    } else if !jets_pty {
        plant.extend(args([
            &"--commands",
            &receiver(p.commands, p.controller_out),
        ]));
    }
    if jets_format != controller::config::JetsFormat::default() {
        plant.extend(args([&"--commands-format", &jets_format.name()]));
    }
    let clock = if opts.realtime {
        "realtime"
    } else {
        "lockstep"
    };
    plant.extend(args([&"--clock", &clock]));
    // A lossy GPS path loses fixes: lockstep keeps the last command and goes on. So does a
    // program of the user's that leaves a fix unanswered, after its own timeout.
    let lossy = opts.noise.faults.may_lose_fixes().then_some(0.1);
    let hold_after = match (external.map(|e| e.answer_timeout_s), lossy) {
        (Some(a), Some(l)) => Some(a.min(l)),
        (a, l) => a.or(l),
    };
    if let Some(t) = hold_after {
        plant.extend(args([
            &"--unanswered",
            &"hold",
            &"--lockstep-timeout",
            &t.to_string(),
        ]));
    }
    if external.is_some_and(|e| e.ready == ControllerReady::Answer) {
        plant.extend(args([&"--first-answer-within", &"20"]));
    }
    if let Some(l) = &opts.truth_log {
        plant.extend(args([&"--log", l]));
    }
    if let Some(parts) = &mcap_parts {
        plant.extend(args([&"--mcap", &parts[0]]));
    }

    let child = |kind: ChildKind, args, pty_input| ChildPlan {
        kind,
        args,
        pty_input,
        ready_file: dir.join(format!("{}.ready", kind.name())),
        external: None,
    };
    let bridge = child(ChildKind::Bridge, bridge, None);
    let controller_pty = serial.then_some(PtyInput {
        flag: "--position",
        from: ChildKind::Bridge,
        key: "pty",
    });
    let mut control = child(ChildKind::Controller, control, controller_pty);
    if let Some(e) = external {
        let jets = jets_link.to_string_lossy().into_owned();
        let path = |f: &OsString| f.to_string_lossy().into_owned();
        let mut values = vec![
            ("{jets}", jets.clone()),
            (
                "{feedback}",
                if jets_format.answers() {
                    jets
                } else {
                    "none".into()
                },
            ),
            ("{jets_format}", jets_format.name().into()),
            ("{ready_file}", control.ready_file.display().to_string()),
            ("{config}", path(&controller_file)),
            ("{scenario}", path(&scenario_file)),
            (
                "{hil}",
                std::env::current_exe()
                    .map(|p| p.display().to_string())
                    .unwrap_or_else(|_| "hil".into()),
            ),
        ];
        if !serial {
            let position = receiver(p.controller_in, p.bridge_out)
                .to_string_lossy()
                .into_owned();
            values.push(("{position}", position.clone()));
            values.push(("{heading}", position));
        }
        let launch = ExternalLaunch {
            text: e.text.clone(),
            words: e.words.clone(),
            ready: e.ready,
            values,
            station: station(scenario, controller, clock),
        };
        control.args = launch.argv(None).into_iter().map(OsString::from).collect();
        control.external = Some(launch);
    }
    let plant_pty = jets_pty.then_some(PtyInput {
        flag: "--commands",
        from: ChildKind::Controller,
        key: "jets_pty",
    });
    let plant = child(ChildKind::Plant, plant, plant_pty);
    // Over UDP the controller listens first so the bridge's first sentence finds it; over
    // serial the bridge's pty must exist before the controller opens it.
    let children = if serial {
        vec![bridge, control, plant]
    } else {
        vec![control, bridge, plant]
    };
    Ok(LaunchPlan {
        files,
        children,
        plant_summary,
        bridge_summary,
        controller_summary,
        mcap_parts,
    })
}

/// The station and the receivers' rate, for an external controller's environment: the target
/// in {I} (east and north of the site, m) and on the globe, its heading as a compass gives it
/// (degrees clockwise from true north: 90° − ψ), the site, the fix rate, the rig's ω_n and
/// clock.
fn station(
    scenario: &Scenario,
    controller: &ControllerConfig,
    clock: &str,
) -> Vec<(&'static str, String)> {
    let t = &controller.target;
    let site = &controller.site;
    let (lat, lon, _) = site.frame().to_geodetic(t.x_m, t.y_m, 0.0);
    let jet = &scenario.plant.jets;
    vec![
        ("DP_HIL_TARGET_X_M", t.x_m.to_string()),
        ("DP_HIL_TARGET_Y_M", t.y_m.to_string()),
        (
            "DP_HIL_TARGET_HEADING_DEG",
            (90.0 - t.psi_deg).rem_euclid(360.0).to_string(),
        ),
        ("DP_HIL_TARGET_LAT_DEG", format!("{lat:.9}")),
        ("DP_HIL_TARGET_LON_DEG", format!("{lon:.9}")),
        ("DP_HIL_SITE_LAT_DEG", site.lat_deg.to_string()),
        ("DP_HIL_SITE_LON_DEG", site.lon_deg.to_string()),
        (
            "DP_HIL_FIX_RATE_HZ",
            controller.estimator.fix_rate_hz.to_string(),
        ),
        ("DP_HIL_OMEGA_N", controller.omega_n.to_string()),
        ("DP_HIL_CLOCK", clock.to_string()),
        (
            "DP_HIL_JET_MAX_THRUST_N",
            jet.bollard_thrust_at_max_speed_n.to_string(),
        ),
        ("DP_HIL_JET_MIN_RPM", jet.min_shaft_speed_rpm.to_string()),
        ("DP_HIL_JET_MAX_RPM", jet.max_shaft_speed_rpm.to_string()),
        ("DP_HIL_ANTENNA_X_M", controller.antenna.x_m.to_string()),
        ("DP_HIL_ANTENNA_Y_M", controller.antenna.y_m.to_string()),
    ]
}

/// A child's ready file's `key`, as a pty path.
fn pty_of(ready: &HashMap<ChildKind, serde_json::Value>, input: &PtyInput) -> Result<String> {
    let info = ready.get(&input.from).unwrap_or(&serde_json::Value::Null);
    let pty = info[input.key].as_str().ok_or_else(|| {
        anyhow!(
            "{}'s ready file names no {}: {info}",
            input.from.name(),
            input.key
        )
    })?;
    Ok(pty.to_string())
}

/// How a plan's children ended: the plant's summary if it wrote one, whether the run was
/// interrupted, and what failed first, if anything did.
struct Ended {
    plant: Option<plant::Summary>,
    interrupted: bool,
    failure: Option<anyhow::Error>,
}

/// Starts a plan's children in order, waits for the plant (or a shutdown, or a child that
/// dies), stops them all. A child that ends non-zero after it was stopped fails the run too
/// (a controller whose jets link did not drain or whose modules stopped answering, a log that
/// filled its disk), unless the run was interrupted.
async fn spawn(
    plan: &LaunchPlan,
    opts: &RunOptions,
    shutdown: impl std::future::Future<Output = ()>,
) -> Ended {
    let mut children: Vec<Managed> = vec![];
    let mut interrupted = false;
    let result: Result<()> = async {
        let mut ready = HashMap::new();
        for c in &plan.children {
            let pty = match &c.pty_input {
                Some(input) => Some(format!("serial://{}?baud=115200", pty_of(&ready, input)?)),
                None => None,
            };
            if let Some(e) = &c.external {
                let (m, info) = start_external(e, pty.as_deref(), &c.ready_file, opts).await?;
                children.push(m);
                ready.insert(c.kind, info);
                continue;
            }
            let mut cmd = program(c.kind.name())?;
            cmd.args(&c.args);
            if let (Some(input), Some(pty)) = (&c.pty_input, &pty) {
                cmd.arg(input.flag).arg(pty);
            }
            let (m, info) = Managed::start(
                c.kind.name().into(),
                cmd,
                &c.ready_file,
                opts.quiet,
                opts.cpu,
            )
            .await?;
            children.push(m);
            ready.insert(c.kind, info);
        }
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
                // time the plant would otherwise run on to its end with idle jets); the plant
                // is stopped below, and its summary is the run as far as it went.
                _ = tokio::time::sleep(Duration::from_millis(200)) => {
                    for c in others.iter_mut() {
                        if let Ok(Some(s)) = c.child.try_wait() {
                            // Let the stderr reader catch the child's last words.
                            tokio::time::sleep(Duration::from_millis(50)).await;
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
            tokio::time::sleep(Duration::from_millis(50)).await;
            bail!(
                "plant failed ({status}): {}",
                children[plant_idx].tail_text()
            );
        }
        Ok(())
    }
    .await;
    let mut failure = result.err();
    for c in children.iter_mut().rev() {
        let status = c.stop().await;
        // A program of the user's that the stop's SIGTERM ends (its default action) ended as
        // asked; hil's own children catch it and exit 0.
        let stopped_as_asked = |s: &std::process::ExitStatus| {
            use std::os::unix::process::ExitStatusExt;
            c.group && s.signal() == Some(15)
        };
        if let Some(s) = status.filter(|s| !s.success() && !stopped_as_asked(s))
            && failure.is_none()
            && !interrupted
        {
            tokio::time::sleep(Duration::from_millis(50)).await;
            failure = Some(anyhow!("{} failed ({s}): {}", c.name, c.tail_text()));
        }
    }
    Ended {
        plant: read_json(&plan.plant_summary, "the plant's summary").ok(),
        interrupted,
        failure,
    }
}

/// Starts a user's controller program: through `hil exec-supervised` (which asks the kernel
/// to end it with hil, then becomes the program), in its own process group, its links in its
/// arguments and environment; waits for its ready file if it writes one.
async fn start_external(
    e: &ExternalLaunch,
    position: Option<&str>,
    ready_file: &Path,
    opts: &RunOptions,
) -> Result<(Managed, serde_json::Value)> {
    let argv = e.argv(position);
    let mut cmd = program("exec-supervised")?;
    cmd.arg("--").args(&argv).envs(e.env(position));
    tracing::info!(
        "starting {}: {}",
        e.label(),
        shlex::try_join(argv.iter().map(String::as_str)).unwrap_or_default()
    );
    // Not pinned: the user's program may want more than the lockstep chain's CPU.
    let _ = std::fs::remove_file(ready_file);
    let mut m = Managed::spawn(e.label(), cmd, opts.quiet, None, true)?;
    let info = match e.ready {
        ControllerReady::File => m.ready(ready_file).await?,
        ControllerReady::Answer => serde_json::Value::Null,
    };
    Ok((m, info))
}

/// The controller's summary's `references` (the voting's record, with a sensor suite).
#[derive(serde::Deserialize)]
struct ControllerReferences {
    references: Option<controller::voting::ReferencesSummary>,
}

/// A JSON file a child wrote.
fn read_json<T: serde::de::DeserializeOwned>(path: &Path, what: &str) -> Result<T> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("reading {what} {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{what} is not one: {text:?}"))
}

/// One attempt of [`run_processes`]: a plan on ports free now, run.
async fn run_once(
    scenario: &Scenario,
    controller: &ControllerConfig,
    opts: &RunOptions,
    shutdown: impl std::future::Future<Output = ()>,
) -> Result<RunSummary> {
    let scratch = Scratch::new()?;
    let ports = Ports::free(scenario.plant.sensors.names().len())?;
    let plan = plan(scenario, controller, opts, &ports, &scratch.0)?;
    for (p, text) in &plan.files {
        std::fs::write(p, text).with_context(|| format!("writing {}", p.display()))?;
    }
    let ended = spawn(&plan, opts, shutdown).await;
    let Some(mut plant) = ended.plant else {
        return Err(ended
            .failure
            .unwrap_or_else(|| anyhow!("the plant wrote no summary")));
    };
    plant.interrupted |= ended.interrupted;
    // Written by the bridge and the controller as they stop (SIGTERM in `spawn`); a failed
    // run's summary takes what there is.
    let external = opts.external.is_some();
    let (bridge, controller_counters) = match &ended.failure {
        // A program of the user's writes no summary: its counters are its own business.
        None if external => (
            read_json(&plan.bridge_summary, "the bridge's summary")?,
            controller::Counters::default(),
        ),
        None => (
            read_json(&plan.bridge_summary, "the bridge's summary")?,
            read_json(&plan.controller_summary, "the controller's summary")?,
        ),
        Some(_) => (
            read_json(&plan.bridge_summary, "the bridge's summary").unwrap_or_default(),
            read_json(&plan.controller_summary, "the controller's summary").unwrap_or_default(),
        ),
    };
    let summary = RunSummary {
        mode: "processes".into(),
        // The plant sees only its own UDP link to the bridge; the rig's transport is the
        // controller's.
        transport: opts.transport.name().into(),
        omega_n: scenario.omega_n,
        plant,
        estimator: controller.estimator.kind.name().into(),
        bridge,
        controller: controller_counters,
        cpu: opts.cpu,
        acceptance: None,
        controller_cmd: plan
            .child(ChildKind::Controller)
            .external
            .as_ref()
            .map(|e| e.text.clone()),
        references: read_json::<ControllerReferences>(
            &plan.controller_summary,
            "the controller's summary",
        )
        .ok()
        .and_then(|r| r.references),
    };
    let mut failure = ended.failure;
    if let (Some(out), Some(parts), None) = (&opts.mcap, &plan.mcap_parts, &failure) {
        // A program of the user's leaves no part: the log is the plant's (and what it applied).
        let parts = if external { &parts[..1] } else { &parts[..] };
        failure = record::mcap_log::merge(parts, out)
            .with_context(|| format!("merging the processes' MCAP logs into {}", out.display()))
            .err();
    }
    match failure {
        None => Ok(summary),
        Some(error) => Err(RunFailed {
            summary: Box::new(summary),
            error,
        }
        .into()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::harness::{controller_config_for, fixtures_dir};

    fn scenario() -> Scenario {
        Scenario::load(&fixtures_dir().join("scenarios/calm-short.toml")).unwrap()
    }

    fn options(transport: Transport) -> RunOptions {
        RunOptions {
            cpu: None,
            transport,
            realtime: false,
            noise: NoiseOptions::none(),
            truth_log: None,
            controller_log: None,
            mcap: None,
            alerts: None,
            quiet: true,
            external: None,
        }
    }

    const PORTS: Ports = Ports {
        bridge_in: 1001,
        controller_in: 1002,
        commands: 1003,
        plant_out: 1004,
        bridge_out: 1005,
        controller_out: 1006,
        suite: Vec::new(),
    };

    fn plan_of(c: &ControllerConfig, o: &RunOptions) -> LaunchPlan {
        plan(&scenario(), c, o, &PORTS, Path::new("/scratch")).unwrap()
    }

    /// The default run's plan over `transport`.
    fn plan_for(transport: Transport) -> LaunchPlan {
        plan_of(&controller_config_for(&scenario()), &options(transport))
    }

    fn order(p: &LaunchPlan) -> Vec<ChildKind> {
        p.children.iter().map(|c| c.kind).collect()
    }

    #[test]
    fn over_udp_each_link_is_a_port_pair_and_the_controller_listens_first() {
        let p = plan_for(Transport::Udp);
        use ChildKind::*;
        assert_eq!(order(&p), [Controller, Bridge, Plant]);
        let c = p.child(Controller);
        assert_eq!(
            c.arg("--position").unwrap(),
            "udp://127.0.0.1:1002?from=127.0.0.1:1005"
        );
        assert_eq!(
            p.child(Bridge).arg("--to").unwrap(),
            "udp://127.0.0.1:1002?bind=127.0.0.1:1005"
        );
        assert_eq!(
            p.child(Plant).arg("--commands").unwrap(),
            "udp://127.0.0.1:1003?from=127.0.0.1:1006"
        );
        assert!(p.children.iter().all(|c| c.pty_input.is_none()));
        assert_eq!(c.ready_file, Path::new("/scratch/controller.ready"));
    }

    #[test]
    fn with_serial_the_controllers_input_is_the_bridges_pty() {
        let p = plan_for(Transport::Serial);
        use ChildKind::*;
        assert_eq!(order(&p), [Bridge, Controller, Plant]);
        assert!(p.child(Bridge).has("--pty"));
        let c = p.child(Controller);
        assert!(!c.has("--position"));
        assert_eq!(
            c.pty_input,
            Some(PtyInput {
                flag: "--position",
                from: Bridge,
                key: "pty"
            })
        );
        // Frames still go over UDP: only ADAM-4024 takes a second pty.
        assert!(p.child(Plant).pty_input.is_none());
    }

    #[test]
    fn adam4024_over_serial_gives_the_plant_the_controllers_jets_pty() {
        let mut c = controller_config_for(&scenario());
        c.jets_format = controller::config::JetsFormat::Adam4024;
        let p = plan_of(&c, &options(Transport::Serial));
        assert!(p.child(ChildKind::Controller).has("--jets-pty"));
        let plant = p.child(ChildKind::Plant);
        assert_eq!(
            plant.pty_input.as_ref().unwrap().from,
            ChildKind::Controller
        );
        assert_eq!(plant.arg("--commands-format").unwrap(), "adam4024");
        assert!(!plant.has("--commands"));
    }

    #[test]
    fn modbus_is_tcp_to_the_plants_server_or_rtu_on_the_jets_pty() {
        let mut c = controller_config_for(&scenario());
        c.jets_format = controller::config::JetsFormat::Modbus;
        let p = plan_of(&c, &options(Transport::Udp));
        let (plant, control) = (p.child(ChildKind::Plant), p.child(ChildKind::Controller));
        let server = plant
            .arg("--commands")
            .unwrap()
            .to_string_lossy()
            .into_owned();
        let port = server.strip_prefix("tcp-server://127.0.0.1:").unwrap();
        assert_eq!(
            control.arg("--jets").unwrap().to_string_lossy(),
            format!("tcp://127.0.0.1:{port}")
        );
        assert_eq!(plant.arg("--commands-format").unwrap(), "modbus");
        let p = plan_of(&c, &options(Transport::Serial));
        assert!(p.child(ChildKind::Controller).has("--jets-pty"));
        assert_eq!(
            p.child(ChildKind::Plant).pty_input.as_ref().unwrap().key,
            "jets_pty"
        );
    }

    #[test]
    fn lockstep_or_realtime_is_the_plants_clock() {
        let c = controller_config_for(&scenario());
        let mut o = options(Transport::Udp);
        let p = plan_of(&c, &o);
        assert_eq!(
            p.child(ChildKind::Plant).arg("--clock").unwrap(),
            "lockstep"
        );
        assert!(!p.child(ChildKind::Plant).has("--unanswered"));
        o.realtime = true;
        let p = plan_of(&c, &o);
        assert_eq!(
            p.child(ChildKind::Plant).arg("--clock").unwrap(),
            "realtime"
        );
    }

    #[test]
    fn a_frame_key_reaches_both_plant_and_controller() {
        let mut c = controller_config_for(&scenario());
        c.auth_key_file = Some(PathBuf::from("/keys/frame.key"));
        let p = plan_of(&c, &options(Transport::Udp));
        assert_eq!(
            p.child(ChildKind::Plant).arg("--auth-key-file").unwrap(),
            "/keys/frame.key"
        );
        // The controller's is in its configuration file.
        let config = p.child(ChildKind::Controller).arg("--config").unwrap();
        let (_, text) = p.files.iter().find(|(f, _)| f == config).unwrap();
        assert!(text.contains("/keys/frame.key"), "{text}");
    }

    #[test]
    fn alerts_go_to_the_controller_alone_and_nowhere_without_them() {
        let mut o = options(Transport::Udp);
        let cfg = controller_config_for(&scenario());
        let none = plan_of(&cfg, &o);
        assert!(none.child(ChildKind::Controller).arg("--alerts").is_none());
        o.alerts = Some("udp://127.0.0.1:10110".parse().unwrap());
        let p = plan_of(&cfg, &o);
        assert_eq!(
            p.child(ChildKind::Controller).arg("--alerts").unwrap(),
            "udp://127.0.0.1:10110"
        );
        for other in [ChildKind::Plant, ChildKind::Bridge] {
            assert!(p.child(other).arg("--alerts").is_none());
        }
    }

    #[test]
    fn the_noise_seed_and_recording_go_to_the_bridge_and_mcap_to_both_logs() {
        let mut o = options(Transport::Udp);
        o.noise.seed = 42;
        o.mcap = Some(PathBuf::from("/out/run.mcap"));
        let p = plan_of(&controller_config_for(&scenario()), &o);
        let b = p.child(ChildKind::Bridge);
        assert_eq!(b.arg("--seed").unwrap(), "42");
        assert_eq!(b.arg("--noise").unwrap(), "none");
        let parts = p.mcap_parts.clone().unwrap();
        assert_eq!(
            p.child(ChildKind::Plant).arg("--mcap").unwrap(),
            parts[0].as_os_str()
        );
        assert_eq!(
            p.child(ChildKind::Controller).arg("--mcap").unwrap(),
            parts[1].as_os_str()
        );
    }

    #[test]
    fn a_lossy_path_lets_lockstep_hold_the_last_command() {
        let mut o = options(Transport::Udp);
        o.noise.faults = scenario_with_faults();
        let p = plan_of(&controller_config_for(&scenario()), &o);
        assert_eq!(
            p.child(ChildKind::Plant).arg("--unanswered").unwrap(),
            "hold"
        );
    }

    fn external(transport: Transport, ready: ControllerReady) -> RunOptions {
        let text = "my-dp --gps {position} --out {jets} --back {feedback} -f {jets_format}";
        RunOptions {
            external: Some(ExternalController {
                text: text.into(),
                words: controller_words(text).unwrap(),
                ready,
                answer_timeout_s: 0.5,
            }),
            ..options(transport)
        }
    }

    #[test]
    fn an_external_controller_gets_the_links_hils_own_would_and_the_plant_holds_for_it() {
        let mut adam = controller_config_for(&scenario());
        adam.jets_format = controller::config::JetsFormat::Adam4024;
        let p = plan_of(&adam, &external(Transport::Udp, ControllerReady::Answer));
        let c = p.child(ChildKind::Controller);
        let e = c.external.as_ref().unwrap();
        assert_eq!(
            e.argv(None),
            [
                "my-dp",
                "--gps",
                "udp://127.0.0.1:1002?from=127.0.0.1:1005",
                "--out",
                "udp://127.0.0.1:1003?bind=127.0.0.1:1006",
                "--back",
                "udp://127.0.0.1:1003?bind=127.0.0.1:1006",
                "-f",
                "adam4024"
            ]
        );
        assert_eq!(e.label(), "controller (my-dp)");
        let env = e.env(None);
        let var = |k: &str| env.iter().find(|(n, _)| n == k).map(|(_, v)| v.as_str());
        assert_eq!(
            var("DP_HIL_JETS"),
            Some("udp://127.0.0.1:1003?bind=127.0.0.1:1006")
        );
        assert_eq!(var("DP_HIL_READY_FILE"), Some("/scratch/controller.ready"));
        assert_eq!(var("DP_HIL_CONFIG"), Some("/scratch/controller.toml"));
        assert_eq!(var("DP_HIL_TARGET_X_M"), Some("0"));
        // No pty for a program of the user's: its jets stay on UDP, answered there.
        let plant = p.child(ChildKind::Plant);
        assert_eq!(
            plant.arg("--commands").unwrap(),
            "udp://127.0.0.1:1003?from=127.0.0.1:1006"
        );
        assert_eq!(plant.arg("--unanswered").unwrap(), "hold");
        assert_eq!(plant.arg("--lockstep-timeout").unwrap(), "0.5");
        assert_eq!(plant.arg("--first-answer-within").unwrap(), "20");
        // Over serial its position is the bridge's pty, filled in once the bridge is ready.
        let p = plan_of(&adam, &external(Transport::Serial, ControllerReady::File));
        let c = p.child(ChildKind::Controller);
        assert_eq!(c.pty_input.as_ref().unwrap().from, ChildKind::Bridge);
        let e = c.external.as_ref().unwrap();
        assert_eq!(e.argv(None)[2], "{position}");
        let pty = "serial:///dev/pts/7?baud=115200";
        assert_eq!(e.argv(Some(pty))[2], pty);
        assert!(
            e.env(Some(pty))
                .contains(&("DP_HIL_HEADING".into(), pty.into()))
        );
        assert!(!p.child(ChildKind::Plant).has("--first-answer-within"));
    }

    #[test]
    fn controller_words_are_a_shells_words_and_unknown_placeholders_are_refused() {
        assert_eq!(
            controller_words("python3 'my dp.py' --gps \"{position}\" awk '{print $1}' {}")
                .unwrap(),
            [
                "python3",
                "my dp.py",
                "--gps",
                "{position}",
                "awk",
                "{print $1}",
                "{}"
            ]
        );
        let e = controller_words("dp --gps {gps}").unwrap_err().to_string();
        assert!(e.contains("\"{gps}\" is no placeholder"), "{e}");
        assert!(controller_words("  ").is_err());
        assert!(controller_words("dp 'open").is_err());
    }

    /// The arguments a child is started with, as `spawn` assembles them.
    fn argv(c: &ChildPlan) -> Vec<OsString> {
        let mut v = vec![OsString::from(c.kind.name())];
        v.extend(c.args.iter().cloned());
        if let Some(input) = &c.pty_input {
            v.push(input.flag.into());
            v.push("serial:///dev/pts/99?baud=115200".into());
        }
        v.push("--ready-file".into());
        v.push(c.ready_file.clone().into());
        v
    }

    fn three_gnss() -> Scenario {
        Scenario::load(&fixtures_dir().join("scenarios/three-gnss.toml")).unwrap()
    }

    /// The default ports with four more for each of three-gnss's sensors (gnss2, gnss3, gyro,
    /// wind), from 2001 on: (bridge in, plant out, controller in, bridge out).
    fn suite_ports() -> Ports {
        let mut p = PORTS.clone();
        p.suite = (0..4u16)
            .map(|k| SuitePorts {
                bridge_in: 2001 + 4 * k,
                plant_out: 2002 + 4 * k,
                controller_in: 2003 + 4 * k,
                bridge_out: 2004 + 4 * k,
            })
            .collect();
        p
    }

    fn suite_plan(transport: Transport) -> LaunchPlan {
        let s = three_gnss();
        plan(
            &s,
            &controller_config_for(&s),
            &options(transport),
            &suite_ports(),
            Path::new("/scratch"),
        )
        .unwrap()
    }

    /// Every value of `flag` in a child's arguments.
    fn all(c: &ChildPlan, flag: &str) -> Vec<String> {
        c.args
            .windows(2)
            .filter(|w| w[0] == flag)
            .map(|w| w[1].to_string_lossy().into_owned())
            .collect()
    }

    #[test]
    fn a_suite_sensor_is_a_link_from_the_plant_through_the_bridge_to_the_controller() {
        let p = suite_plan(Transport::Udp);
        let (plant, bridge, control) = (
            p.child(ChildKind::Plant),
            p.child(ChildKind::Bridge),
            p.child(ChildKind::Controller),
        );
        // gnss2: the plant sends from 2002 to the bridge's 2001, which takes only 2002's and
        // sends from 2004 to the controller's 2003, which takes only 2004's.
        assert_eq!(
            all(plant, "--sensor"),
            [
                "gnss2=udp://127.0.0.1:2001?bind=127.0.0.1:2002",
                "gnss3=udp://127.0.0.1:2005?bind=127.0.0.1:2006",
                "gyro=udp://127.0.0.1:2009?bind=127.0.0.1:2010",
                "wind=udp://127.0.0.1:2013?bind=127.0.0.1:2014",
            ]
        );
        assert_eq!(
            all(bridge, "--path")[0],
            "gnss2=udp://127.0.0.1:2001?from=127.0.0.1:2002,udp://127.0.0.1:2003?bind=127.0.0.1:2004"
        );
        assert_eq!(all(bridge, "--path").len(), 4);
        assert_eq!(
            all(control, "--reference"),
            [
                "gnss2=udp://127.0.0.1:2003?from=127.0.0.1:2004",
                "gnss3=udp://127.0.0.1:2007?from=127.0.0.1:2008",
            ]
        );
        assert_eq!(
            all(control, "--gyro"),
            ["udp://127.0.0.1:2011?from=127.0.0.1:2012"]
        );
        assert_eq!(
            all(control, "--wind"),
            ["udp://127.0.0.1:2015?from=127.0.0.1:2016"]
        );
        // The controller's configuration votes with the references it is given.
        let config = control.arg("--config").unwrap();
        let (_, text) = p.files.iter().find(|(f, _)| f == config).unwrap();
        let cfg = ControllerConfig::from_toml_str(text, "plan").unwrap();
        let names: Vec<_> = cfg
            .voting
            .references
            .iter()
            .map(|r| r.name.as_str())
            .collect();
        assert_eq!(names, ["gnss2", "gnss3"]);
        assert!(cfg.voting.gyro);
        // Without a suite, none of it.
        let p = plan_for(Transport::Udp);
        assert!(all(p.child(ChildKind::Plant), "--sensor").is_empty());
        assert!(all(p.child(ChildKind::Bridge), "--path").is_empty());
    }

    #[test]
    fn what_the_processes_cannot_carry_of_a_suite_is_refused_by_name() {
        let mut s = three_gnss();
        s.plant.sensors.errors.push(plant::sensors::ReceiverError {
            sensor: "gnss2".into(),
            kind: plant::sensors::ReceiverErrorKind::Freeze,
            at_s: 10.0,
            for_s: None,
            rate_mps: 0.0,
            offset_m: 0.0,
            direction_deg: 0.0,
        });
        let c = controller_config_for(&s);
        let e = plan(
            &s,
            &c,
            &options(Transport::Udp),
            &suite_ports(),
            Path::new("/s"),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("freeze") && e.contains("hil sim"), "{e}");
        let s = three_gnss();
        let e = plan(
            &s,
            &c,
            &external(Transport::Udp, ControllerReady::File),
            &suite_ports(),
            Path::new("/s"),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("--controller-cmd"), "{e}");
    }

    #[test]
    fn every_childs_planned_command_line_is_one_its_own_parser_takes() {
        let mut adam = controller_config_for(&scenario());
        adam.jets_format = controller::config::JetsFormat::Adam4024;
        adam.auth_key_file = Some(PathBuf::from("/keys/frame.key"));
        let mut lossy = options(Transport::Udp);
        lossy.noise.faults = scenario_with_faults();
        lossy.noise.seed = 7;
        lossy.mcap = Some(PathBuf::from("/out/run.mcap"));
        lossy.truth_log = Some(PathBuf::from("/out/truth.csv"));
        lossy.controller_log = Some(PathBuf::from("/out/fixes.csv"));
        let mut realtime = options(Transport::Serial);
        realtime.realtime = true;
        let plans = [
            plan_of(&adam, &external(Transport::Serial, ControllerReady::Answer)),
            plan_of(&adam, &external(Transport::Udp, ControllerReady::File)),
            plan_for(Transport::Udp),
            plan_for(Transport::Serial),
            plan_of(&adam, &options(Transport::Serial)),
            plan_of(&adam, &options(Transport::Udp)),
            plan_of(&controller_config_for(&scenario()), &lossy),
            plan_of(&controller_config_for(&scenario()), &realtime),
            suite_plan(Transport::Udp),
            suite_plan(Transport::Serial),
        ];
        for (i, p) in plans.iter().enumerate() {
            for c in p.children.iter().filter(|c| c.external.is_none()) {
                let args = argv(c);
                let parsed = match c.kind {
                    ChildKind::Plant => plant::cli::check_args(&args),
                    ChildKind::Bridge => hil_bridge::cli::check_args(&args),
                    ChildKind::Controller => controller::cli::check_args(&args),
                };
                if let Err(e) = parsed {
                    panic!("plan {i}: {} {args:?}:\n{e}", c.kind.name());
                }
            }
        }
    }

    #[test]
    fn concurrent_runs_fill_the_cpus_round_robin_and_a_lock_ends_with_its_lease() {
        let dir = std::env::temp_dir().join(format!("hil-lease-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let cpus = [3, 2];
        let lease = || lease_cpu(&dir, &cpus).unwrap();
        let a = lease();
        let b = lease();
        let c = lease();
        assert_eq!(
            (a.cpu, b.cpu, c.cpu),
            (3, 2, 3),
            "one a CPU before two on any"
        );
        assert!(a.is_held() && b.is_held() && c.is_held());
        drop(a);
        let d = lease();
        assert_eq!(d.cpu, 3, "a finished run's slot is free again");
        let rest: Vec<_> = std::iter::from_fn(|| Some(lease()))
            .take_while(|l| l.is_held())
            .collect();
        assert_eq!(rest.len(), 2 * SLOTS_PER_CPU - 3);
        let shared = lease();
        assert_eq!(
            (shared.cpu, shared.is_held()),
            (3, false),
            "all held: shared"
        );
        assert!(lease_cpu(&dir, &[]).is_none());
        drop((b, c, d, rest));
        let _ = std::fs::remove_dir_all(&dir);
    }

    fn scenario_with_faults() -> hil_bridge::faults::FaultConfig {
        Scenario::load(&fixtures_dir().join("scenarios/faults-dropout.toml"))
            .unwrap()
            .faults
    }
}
