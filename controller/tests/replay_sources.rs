//! Replay sources that are not plain logs: a FIFO (opened once a writer does, the program
//! ready before), a device that never yields a line (`/dev/zero`: said, and still stopped by
//! SIGTERM), and rates no clock can wait on (refused with the address named).

// Tests bound their own wall time (a deadline on a real process).
#![allow(clippy::disallowed_methods)]

use std::io::{BufRead, BufReader, Write};
use std::net::UdpSocket;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

mod epochs;

const BIN: &str = env!("CARGO_BIN_EXE_controller");

/// The controller replaying `source`, its stderr lines arriving on the receiver.
fn spawn(source: &str) -> (Child, mpsc::Receiver<String>, UdpSocket) {
    let jets = UdpSocket::bind("127.0.0.1:0").unwrap();
    let mut child = Command::new(BIN)
        .args(["--position", source])
        .args(["--jets", &format!("udp://{}", jets.local_addr().unwrap())])
        .arg("--json")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let (tx, rx) = mpsc::channel();
    let err = child.stderr.take().unwrap();
    std::thread::spawn(move || {
        for line in BufReader::new(err).lines().map_while(Result::ok) {
            if tx.send(line).is_err() {
                return;
            }
        }
    });
    (child, rx, jets)
}

/// Waits up to `within` for a stderr line containing `what`.
fn wait_for(rx: &mpsc::Receiver<String>, what: &str, within: Duration) -> Result<(), String> {
    let t0 = Instant::now();
    let mut seen = String::new();
    while let Some(left) = within.checked_sub(t0.elapsed()) {
        match rx.recv_timeout(left) {
            Ok(l) if l.contains(what) => return Ok(()),
            Ok(l) => seen += &(l + "\n"),
            Err(_) => break,
        }
    }
    Err(format!("no {what:?} within {within:?}; stderr:\n{seen}"))
}

fn stop(mut child: Child) -> std::process::ExitStatus {
    Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    let t0 = Instant::now();
    loop {
        if let Some(s) = child.try_wait().unwrap() {
            return s;
        }
        if t0.elapsed() > Duration::from_secs(5) {
            let _ = child.kill();
            let _ = child.wait();
            panic!("the controller did not stop on SIGTERM");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn a_fifo_is_replayed_once_written_and_the_controller_is_ready_before() {
    let dir = std::env::temp_dir().join(format!("controller-fifo-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let fifo = dir.join("gps.fifo");
    assert!(
        Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap()
            .success()
    );
    let (child, rx, _jets) = spawn(&format!("file://{}?rate=0", fifo.display()));
    // Ready (it says so) with nobody writing yet.
    let ready = wait_for(&rx, "controller running", Duration::from_secs(10));
    let log = epochs::epochs(1000.0, 0.2, 20);
    // The writer opens (which the reader's open was waiting for), writes, closes: the end of
    // the log, so the controller stops by itself with its summary.
    std::fs::OpenOptions::new()
        .write(true)
        .open(&fifo)
        .unwrap()
        .write_all(log.as_bytes())
        .unwrap();
    let out = {
        let t0 = Instant::now();
        let mut child = child;
        while child.try_wait().unwrap().is_none() && t0.elapsed() < Duration::from_secs(10) {
            std::thread::sleep(Duration::from_millis(20));
        }
        if child.try_wait().unwrap().is_none() {
            let _ = stop(child);
            panic!("the replay did not end at the FIFO's end");
        }
        child.wait_with_output().unwrap()
    };
    let _ = std::fs::remove_dir_all(&dir);
    ready.unwrap();
    assert!(out.status.success(), "{}", out.status);
    let c: serde_json::Value =
        serde_json::from_str(String::from_utf8_lossy(&out.stdout).trim()).unwrap();
    assert_eq!(c["fixes"], 20, "{c}");
}

#[test]
fn a_source_without_lines_is_said_and_sigterm_still_stops_it() {
    let (child, rx, _jets) = spawn("file:///dev/zero?rate=0");
    let said = wait_for(&rx, "without a single line end", Duration::from_secs(10));
    let status = stop(child);
    said.unwrap();
    // Stopped in order, but a run that steered no fix is a failed one, and says why.
    assert_eq!(status.code(), Some(1), "{status}");
    wait_for(&rx, "error: no fix was steered", Duration::from_secs(2)).unwrap();
}

#[test]
fn a_replay_rate_no_clock_can_wait_on_is_refused_naming_the_address() {
    for rate in ["1e-300", "inf", "-1"] {
        let out = Command::new(BIN)
            .args(["--position", &format!("file:///dev/null?rate={rate}")])
            .args(["--jets", "udp://127.0.0.1:9"])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{rate}: {err}");
        assert!(
            err.contains(&format!("rate={rate}")) && err.contains("0.001"),
            "{err}"
        );
    }
}
