//! `hil bench-ipc`: the floor under `hil run`'s lockstep speed, measured on the same machine
//! and transport: three processes passing the rig's messages round a UDP ring as fast as
//! they can (plant → bridge: one epoch of GGA + RMC + HDT, 230 B; bridge → controller, the
//! same; controller → plant: one command frame, 70 B), with blocking std sockets and nothing
//! else. `hil run`'s time over `hil sim`'s is the IPC's; this is the IPC with no work in it.
//!
//! With `--transport serial` the bridge → controller hop is a pty, as in `hil run --transport
//! serial`: the bridge node creates the pair and writes each epoch to its master, the
//! controller node reads it from the slave (raw, unpaced: lockstep does not pace the line).
//!
//! Each node is this program again (`hil bench-ipc-node`), placed as `hil run` places its
//! children (pinned to one CPU unless `--no-pin`).

use std::io::{BufRead, BufReader, Read, Write};
use std::net::UdpSocket;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};

/// Bytes of one epoch (the plant's GGA + RMC + HDT) and of one command frame.
pub const EPOCH_BYTES: usize = 230;
/// One command frame's bytes (the controller's answer to a fix).
pub const FRAME_BYTES: usize = 70;

/// The result: round trips and their wall time.
#[derive(Debug, Clone, serde::Serialize)]
pub struct BenchIpc {
    /// Round trips made.
    pub round_trips: u64,
    /// Their wall time, s.
    pub wall_s: f64,
    /// Wall time per round trip, µs: the floor under one lockstep fix of `hil run`.
    pub us_per_round_trip: f64,
    /// The CPU the three relays shared, if pinned.
    pub pinned_cpu: Option<usize>,
    /// "udp", or "serial" (the bridge → controller hop over a pty).
    pub transport: &'static str,
}

/// What a relay node passes its messages through.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum NodeMode {
    /// Datagram in, datagram out.
    Udp,
    /// Datagram in, written to a new pty's master (its slave's path first on stdout).
    PtyWriter,
    /// Read from this pty (a whole epoch), datagram out.
    PtyReader(String),
}

/// A relay node: receives on `listen` (or its pty), sends `reply_bytes` to `to` (or its pty)
/// for each message, until a zero-length datagram (passed on) or 10 s without traffic.
pub fn relay(listen: u16, to: u16, reply_bytes: usize, mode: &NodeMode) -> Result<()> {
    let out = vec![0x55u8; reply_bytes];
    let mut buf = [0u8; 2048];
    let bind = || -> Result<UdpSocket> {
        let sock = UdpSocket::bind(("127.0.0.1", listen)).context("binding a relay port")?;
        sock.set_read_timeout(Some(Duration::from_secs(10)))?;
        Ok(sock)
    };
    match mode {
        NodeMode::Udp => {
            let sock = bind()?;
            loop {
                let n = sock
                    .recv(&mut buf)
                    .context("a relay waited 10 s for nothing")?;
                if n == 0 {
                    sock.send_to(&[], ("127.0.0.1", to))?;
                    return Ok(());
                }
                sock.send_to(&out, ("127.0.0.1", to))?;
            }
        }
        NodeMode::PtyWriter => {
            let sock = bind()?;
            let (mut master, slave) = serialport::TTYPort::pair().context("creating a pty")?;
            let path = serialport::SerialPort::name(&slave).context("the pty has no name")?;
            // The parent reads the path from this pipe (not a log line: the one place stdout is a
            // protocol).
            std::io::stdout().write_all(format!("{path}\n").as_bytes())?;
            std::io::stdout().flush()?;
            loop {
                let n = sock
                    .recv(&mut buf)
                    .context("a relay waited 10 s for nothing")?;
                if n == 0 {
                    // The reader stops at the end of its stream or by its parent's kill.
                    return Ok(());
                }
                master.write_all(&out).context("writing the pty")?;
            }
        }
        NodeMode::PtyReader(path) => {
            let sock = UdpSocket::bind("127.0.0.1:0").context("binding a relay's socket")?;
            let mut port = serialport::new(path, 115_200)
                .timeout(Duration::from_secs(10))
                .open_native()
                .with_context(|| format!("opening {path}"))?;
            let mut epoch = vec![0u8; EPOCH_BYTES];
            loop {
                if port.read_exact(&mut epoch).is_err() {
                    return Ok(());
                }
                sock.send_to(&out, ("127.0.0.1", to))?;
            }
        }
    }
}

struct Reap(Child);
impl Drop for Reap {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Runs `round_trips` round the ring of three processes (this one is the plant); `serial`
/// puts a pty between bridge and controller.
// reason: timing the ring on the wall clock is what the bench is for.
#[allow(clippy::disallowed_methods)]
pub fn run(round_trips: u64, cpu: Option<usize>, serial: bool) -> Result<BenchIpc> {
    let ports: Vec<u16> = (0..3)
        .map(|_| -> Result<u16> { Ok(UdpSocket::bind("127.0.0.1:0")?.local_addr()?.port()) })
        .collect::<Result<_>>()?;
    let (plant_in, bridge_in, controller_in) = (ports[0], ports[1], ports[2]);
    let plant = UdpSocket::bind(("127.0.0.1", plant_in)).context("binding the plant's port")?;
    plant.set_read_timeout(Some(Duration::from_secs(10)))?;
    let exe = std::env::current_exe().context("locating hil")?;
    let spawn = |listen: u16, to: u16, bytes: usize, mode: &[&str]| -> Result<Reap> {
        let child = Command::new(&exe)
            .args([
                "bench-ipc-node",
                &listen.to_string(),
                &to.to_string(),
                &bytes.to_string(),
            ])
            .args(mode)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .spawn()
            .context("starting a bench node")?;
        if let Some(c) = cpu {
            crate::launcher::pin(Some(child.id()), c, "a bench node");
        }
        Ok(Reap(child))
    };
    // The bridge forwards an epoch, the controller answers with a frame.
    let (_bridge, _controller) = if serial {
        let mut bridge = spawn(bridge_in, controller_in, EPOCH_BYTES, &["--pty-writer"])?;
        let mut path = String::new();
        let stdout = bridge.0.stdout.take().context("the bridge node's stdout")?;
        BufReader::new(stdout)
            .read_line(&mut path)
            .context("reading the bench pty's name")?;
        let path = path.trim();
        if path.is_empty() {
            bail!("the bridge node named no pty");
        }
        let controller = spawn(
            controller_in,
            plant_in,
            FRAME_BYTES,
            &["--pty-reader", path],
        )?;
        (bridge, controller)
    } else {
        (
            spawn(bridge_in, controller_in, EPOCH_BYTES, &[])?,
            spawn(controller_in, plant_in, FRAME_BYTES, &[])?,
        )
    };
    if let Some(c) = cpu {
        crate::launcher::pin(Some(0), c, "hil bench-ipc");
    }
    let epoch = vec![0xAAu8; EPOCH_BYTES];
    let mut buf = [0u8; 2048];
    // Until the ring answers (the nodes are starting), then the measured round trips.
    let started = Instant::now();
    loop {
        plant.send_to(&epoch, ("127.0.0.1", bridge_in))?;
        plant.set_read_timeout(Some(Duration::from_millis(50)))?;
        if plant.recv(&mut buf).is_ok() {
            break;
        }
        if started.elapsed() > Duration::from_secs(10) {
            bail!("the bench nodes did not answer within 10 s");
        }
    }
    plant.set_read_timeout(Some(Duration::from_secs(10)))?;
    let t0 = Instant::now();
    for _ in 0..round_trips {
        plant.send_to(&epoch, ("127.0.0.1", bridge_in))?;
        let n = plant
            .recv(&mut buf)
            .context("a round trip took over 10 s")?;
        if n != FRAME_BYTES {
            bail!("a {n}-byte answer, not a frame's {FRAME_BYTES}");
        }
    }
    let wall_s = t0.elapsed().as_secs_f64();
    plant.send_to(&[], ("127.0.0.1", bridge_in))?;
    Ok(BenchIpc {
        round_trips,
        wall_s,
        us_per_round_trip: wall_s * 1e6 / round_trips.max(1) as f64,
        pinned_cpu: cpu,
        transport: if serial { "serial" } else { "udp" },
    })
}
