//! The plant's `--gps tcp-server://` output under connection churn (issue 22, item 5): a
//! reader that stays gets every epoch, the plant's descriptors stay within its connection cap
//! (read from /proc/PID/fd), and its log is a few lines, not two per connection.

// Tests bound their own wall time (a deadline on a real process or socket).
#![allow(clippy::disallowed_methods)]

use std::io::{BufRead, BufReader};
use std::net::{TcpStream, UdpSocket};
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use links::live_input::MAX_CONNECTIONS;

const BIN: &str = env!("CARGO_BIN_EXE_plant");

fn open_fds(pid: u32) -> usize {
    std::fs::read_dir(format!("/proc/{pid}/fd")).map_or(0, |d| d.count())
}

#[test]
fn churn_on_the_gps_output_gives_bounded_descriptors_and_log_lines() {
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let cmd_port = UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let scenario = format!(
        "{}/../fixtures/scenarios/paper-fig14.toml",
        env!("CARGO_MANIFEST_DIR")
    );
    let mut plant = Command::new(BIN)
        .args(["--scenario", &scenario, "--clock", "realtime"])
        .args(["--duration", "10", "--json"])
        .args(["--gps", &format!("tcp-server://127.0.0.1:{port}")])
        .args(["--commands", &format!("udp://127.0.0.1:{cmd_port}")])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pid = plant.id();
    let stderr = plant.stderr.take().unwrap();
    let log = std::thread::spawn(move || {
        BufReader::new(stderr)
            .lines()
            .map_while(Result::ok)
            .collect::<Vec<_>>()
    });
    // The reader that stays (OpenCPN): the time each GGA came.
    let t0 = Instant::now();
    let stream = loop {
        match TcpStream::connect(("127.0.0.1", port)) {
            Ok(s) => break s,
            Err(e) if t0.elapsed() > Duration::from_secs(10) => panic!("no listener: {e}"),
            Err(_) => std::thread::sleep(Duration::from_millis(20)),
        }
    };
    stream
        .set_read_timeout(Some(Duration::from_secs(15)))
        .unwrap();
    let reader = std::thread::spawn(move || {
        BufReader::new(stream)
            .lines()
            .map_while(Result::ok)
            .filter(|l| l.starts_with("$GPGGA"))
            .map(|_| Instant::now())
            .collect::<Vec<_>>()
    });
    std::thread::sleep(Duration::from_millis(500));
    let baseline = open_fds(pid);
    // Churn for 5 s: connect and hang up at once, from 4 threads (at most 8 000 connections,
    // so the client's ports in TIME_WAIT do not run out).
    let (stop, made) = (
        Arc::new(AtomicBool::new(false)),
        Arc::new(AtomicUsize::new(0)),
    );
    let churners: Vec<_> = (0..4)
        .map(|_| {
            let (stop, made) = (stop.clone(), made.clone());
            std::thread::spawn(move || {
                while !stop.load(Ordering::Relaxed) && made.load(Ordering::Relaxed) < 8000 {
                    if TcpStream::connect(("127.0.0.1", port)).is_ok() {
                        made.fetch_add(1, Ordering::Relaxed);
                    }
                }
            })
        })
        .collect();
    let churn_start = Instant::now();
    let mut most = 0;
    while churn_start.elapsed() < Duration::from_secs(5) {
        most = most.max(open_fds(pid));
        std::thread::sleep(Duration::from_millis(20));
    }
    stop.store(true, Ordering::Relaxed);
    for c in churners {
        c.join().unwrap();
    }
    let churn_end = Instant::now();
    let status = plant.wait().unwrap();
    assert!(status.success(), "{status}");
    let lines = log.join().unwrap();
    let ggas = reader.join().unwrap();
    let made = made.load(Ordering::Relaxed);
    eprintln!(
        "{made} connections in 5 s: the plant's descriptors {baseline} before, {most} at most; \
         {} log lines in all; the staying reader {} GGAs",
        lines.len(),
        ggas.len()
    );
    // Enough churn to matter: many times the cap. Not a speed: a loaded CI machine made 902 in
    // these 5 s, an idle one 8 000; the bounds below are what is asserted.
    assert!(made >= 10 * MAX_CONNECTIONS, "only {made} connections made");
    assert!(
        most <= baseline + MAX_CONNECTIONS + 4,
        "descriptors: {baseline} before the churn, {most} during it"
    );
    assert!(
        lines.len() <= 40,
        "{} log lines for {made} connections:\n{}",
        lines.len(),
        lines.join("\n")
    );
    assert!(
        lines.iter().any(|l| l.contains("not said one by one")),
        "{}",
        lines.join("\n")
    );
    // The staying reader lost no epoch to the churn: no gap over a second while it ran.
    let during: Vec<_> = ggas
        .iter()
        .filter(|&&t| t > churn_start && t < churn_end)
        .collect();
    assert!(during.len() >= 20, "{} GGAs during the churn", during.len());
    let gap = during
        .windows(2)
        .map(|w| w[1].duration_since(*w[0]))
        .max()
        .unwrap();
    assert!(
        gap < Duration::from_secs(1),
        "a {gap:?} gap during the churn"
    );
}
