//! `hil bench-ipc` and its relays (`hil bench-ipc-node`, started by it).

use anyhow::Result;
use clap::Args;

use super::outln;
use crate::bench_ipc::NodeMode;

/// `hil bench-ipc`'s options.
#[derive(Args, Debug)]
pub struct BenchIpcArgs {
    /// Round trips (18 000: the fixes of paper-fig16's 3600 s).
    #[arg(long, default_value_t = 18_000)]
    pub round_trips: u64,
    /// Pin the three processes to this CPU (default: the one `hil run` would use).
    #[arg(long, conflicts_with = "no_pin")]
    pub cpu: Option<usize>,
    /// Leave placement to the OS.
    #[arg(long)]
    pub no_pin: bool,
    /// `udp`, or `serial`: the bridge → controller hop over a pty, as `hil run --transport
    /// serial` has it.
    #[arg(long, default_value = "udp", value_parser = ["udp", "serial"])]
    pub transport: String,
    /// One JSON object on stdout.
    #[arg(long)]
    pub json: bool,
}

/// One relay of `hil bench-ipc` (LISTEN_PORT TO_PORT REPLY_BYTES).
#[derive(Args, Debug)]
pub struct NodeArgs {
    /// The UDP port it receives on.
    pub listen: u16,
    /// The UDP port it sends to.
    pub to: u16,
    /// The size of what it sends on.
    pub reply_bytes: usize,
    /// Write each message to a new pty (its path first on stdout).
    #[arg(long)]
    pub pty_writer: bool,
    /// Read each message from this pty.
    #[arg(long)]
    pub pty_reader: Option<String>,
}

/// `hil bench-ipc`.
pub fn run(a: &BenchIpcArgs) -> Result<()> {
    let cpu = match (a.cpu, a.no_pin) {
        (Some(c), _) => Some(c),
        (None, true) => None,
        (None, false) => crate::launcher::lockstep_cpu(),
    };
    let r = crate::bench_ipc::run(a.round_trips, cpu, a.transport == "serial")?;
    if a.json {
        return outln(&serde_json::to_string(&r)?);
    }
    outln(&format!(
        "{} round trips over {} in {:.3} s: {:.1} µs each ({})",
        r.round_trips,
        r.transport,
        r.wall_s,
        r.us_per_round_trip,
        cpu.map_or("placed by the OS".to_string(), |c| format!(
            "pinned to CPU {c}"
        ))
    ))
}

/// `hil bench-ipc-node`: one relay, until its ring is stopped.
pub fn node(a: NodeArgs) -> Result<()> {
    let mode = match (a.pty_writer, a.pty_reader) {
        (true, _) => NodeMode::PtyWriter,
        (false, Some(p)) => NodeMode::PtyReader(p),
        (false, None) => NodeMode::Udp,
    };
    crate::bench_ipc::relay(a.listen, a.to, a.reply_bytes, &mode)
}
