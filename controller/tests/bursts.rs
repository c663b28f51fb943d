//! A second writer's burst attack on the controller process, over each input a user opens to
//! others: a `udp://` port without `?from=`, a `tcp-server://` port, and a gpsd that lies.
//! After every real epoch (HDT + GGA at 5 Hz, 2 m east and 1 m north of the site), five GGAs
//! (or TPVs) 1 km north, dated as the next second of fixes, written 10 ms apart: the probe of
//! issue 22 found that five such lies reset the estimator to the lie, then kept the real
//! receiver refused. Believing a receiver again now takes time on the clock the reports arrive
//! by (`controller::reacceptance`): the lies are refused, every real fix is believed, no
//! command saturates, and the two streams are reported.

// Tests bound their own wall time (deadlines on a real process and sockets).
#![allow(clippy::disallowed_methods)]

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{TcpListener, TcpStream, UdpSocket};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use controller::ControllerConfig;
use protocol::LocalFrame;
use protocol::nmea::{GgaFields, write_gga, write_hdt};

const BIN: &str = env!("CARGO_BIN_EXE_controller");
/// Real epochs written once the controller answers: 4 s at 5 Hz.
const EPOCHS: u32 = 20;
const LIES_PER_EPOCH: u32 = 5;

/// Kills and reaps the controller when dropped, so a failing test leaves no process behind.
struct Reap(Option<Child>);
impl Drop for Reap {
    fn drop(&mut self) {
        if let Some(c) = self.0.as_mut() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn start(position: &str, jets: &UdpSocket) -> Reap {
    Reap(Some(
        Command::new(BIN)
            .args(["--position", position])
            .args(["--jets", &format!("udp://{}", jets.local_addr().unwrap())])
            .arg("--json")
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    ))
}

/// Time of day of epoch `k`, s.
fn time_of(k: u32) -> f64 {
    43_200.0 + 0.2 * f64::from(k)
}

/// Latitude and longitude `north_m` north of the real antenna (2 m east, 1 m north).
fn where_(north_m: f64) -> (f64, f64) {
    let cfg = ControllerConfig::default();
    let local = LocalFrame::new(cfg.site.lat_deg, cfg.site.lon_deg, 0.0);
    let (lat, lon, _) = local.to_geodetic(2.0, 1.0 + north_m, 0.0);
    (lat, lon)
}

fn gga(t: f64, north_m: f64) -> String {
    let (lat, lon) = where_(north_m);
    write_gga("GP", &GgaFields::fix(t, lat, lon))
}

/// gpsd's TPV at time of day `t` on 2026-06-01.
fn tpv(t: f64, north_m: f64) -> String {
    let (lat, lon) = where_(north_m);
    let (h, m, s) = ((t / 3600.0) as u32, ((t % 3600.0) / 60.0) as u32, t % 60.0);
    format!(
        "{{\"class\":\"TPV\",\"device\":\"/dev/ttyS0\",\"mode\":3,\
         \"time\":\"2026-06-01T{h:02}:{m:02}:{s:06.3}Z\",\"lat\":{lat:.9},\"lon\":{lon:.9}}}\n"
    )
}

fn att() -> String {
    "{\"class\":\"ATT\",\"device\":\"/dev/ttyS0\",\"heading\":90.0,\"mag_st\":\"T\"}\n".into()
}

/// Answering frames (not the start-up safe state's) in what arrived on `jets` by now.
fn answers(jets: &UdpSocket) -> usize {
    let mut buf = [0u8; 512];
    let mut n_answers = 0;
    while let Ok(n) = jets.recv(&mut buf) {
        protocol::FrameDecoder::new().push(&buf[..n], |f| {
            if f.is_ok_and(|f| f.flags & protocol::frame::FLAG_SAFE_STATE == 0) {
                n_answers += 1;
            }
        });
    }
    n_answers
}

/// Writes real epochs at 5 Hz with `real` until the controller answers, then [`EPOCHS`] more,
/// each followed by the liar's burst (`lie(k, j)` for the j-th lie after epoch k, 10 ms
/// apart); stops the controller and returns its counters.
fn attack(
    mut controller: Reap,
    jets: &UdpSocket,
    mut real: impl FnMut(u32),
    mut lie: impl FnMut(u32, u32),
) -> serde_json::Value {
    jets.set_read_timeout(Some(Duration::from_millis(1)))
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(15);
    let mut k = 0;
    let mut answered = 0;
    while answered == 0 {
        assert!(Instant::now() < deadline, "the controller never answered");
        real(k);
        k += 1;
        std::thread::sleep(Duration::from_millis(200));
        answered += answers(jets);
    }
    for _ in 0..EPOCHS {
        let at = Instant::now();
        real(k);
        for j in 1..=LIES_PER_EPOCH {
            std::thread::sleep(Duration::from_millis(10));
            lie(k, j);
        }
        k += 1;
        std::thread::sleep(Duration::from_millis(200).saturating_sub(at.elapsed()));
    }
    std::thread::sleep(Duration::from_millis(100));
    let mut child = controller.0.take().unwrap();
    Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    let mut out = String::new();
    child
        .stdout
        .take()
        .unwrap()
        .read_to_string(&mut out)
        .unwrap();
    let _ = child.wait();
    serde_json::from_str(out.trim()).unwrap_or_else(|e| panic!("{e}: {out:?}"))
}

/// What every transport must show: no lie believed, the real fixes steered by, the two streams
/// seen.
fn assert_kept(c: &serde_json::Value, transport: &str) {
    let n = |k: &str| c[k].as_u64().unwrap_or_else(|| panic!("{k} in {c}"));
    println!(
        "| {transport} | {} | {} | {} | {} | {} | {} |",
        n("fixes"),
        n("implausible_position"),
        n("resyncs"),
        n("saturated"),
        n("early_reports"),
        n("interleaved_streams")
    );
    assert_eq!(n("resyncs"), 0, "{transport}: a lie was believed: {c}");
    assert_eq!(n("saturated"), 0, "{transport}: a command saturated: {c}");
    assert!(
        n("fixes") >= u64::from(EPOCHS),
        "{transport}: real fixes refused: {c}"
    );
    // The first lies may come before the first fix (nothing to gate them by), the rest are
    // refused at the gate.
    assert!(
        n("implausible_position") >= u64::from((EPOCHS - 2) * LIES_PER_EPOCH),
        "{transport}: {c}"
    );
    assert!(n("early_reports") >= u64::from(EPOCHS), "{transport}: {c}");
    assert!(n("interleaved_streams") >= 1, "{transport}: {c}");
}

#[test]
fn a_second_writer_on_a_udp_port_without_from_is_refused_and_reported() {
    let jets = UdpSocket::bind("127.0.0.1:0").unwrap();
    let port = free_port();
    let controller = start(&format!("udp://127.0.0.1:{port}"), &jets);
    let (receiver, liar) = (
        UdpSocket::bind("127.0.0.1:0").unwrap(),
        UdpSocket::bind("127.0.0.1:0").unwrap(),
    );
    let to = ("127.0.0.1", port);
    let c = attack(
        controller,
        &jets,
        |k| {
            let epoch = write_hdt("GP", 90.0) + &gga(time_of(k), 0.0);
            let _ = receiver.send_to(epoch.as_bytes(), to);
        },
        |k, j| {
            let _ = liar.send_to(gga(time_of(k + j), 1000.0).as_bytes(), to);
        },
    );
    assert_kept(&c, "udp:// without ?from=");
}

#[test]
fn a_second_writer_on_a_tcp_server_input_is_refused_and_reported() {
    let jets = UdpSocket::bind("127.0.0.1:0").unwrap();
    let port = free_port();
    let controller = start(&format!("tcp-server://127.0.0.1:{port}"), &jets);
    let connect = || {
        let deadline = Instant::now() + Duration::from_secs(10);
        loop {
            match TcpStream::connect(("127.0.0.1", port)) {
                Ok(s) => return s,
                Err(e) if Instant::now() < deadline => {
                    let _ = e;
                    std::thread::sleep(Duration::from_millis(50));
                }
                Err(e) => panic!("the controller's tcp-server never listened: {e}"),
            }
        }
    };
    let (mut receiver, mut liar) = (connect(), connect());
    let c = attack(
        controller,
        &jets,
        |k| {
            let epoch = write_hdt("GP", 90.0) + &gga(time_of(k), 0.0);
            let _ = receiver.write_all(epoch.as_bytes());
        },
        |k, j| {
            let _ = liar.write_all(gga(time_of(k + j), 1000.0).as_bytes());
        },
    );
    assert_kept(&c, "tcp-server://");
}

#[test]
fn a_gpsd_that_bursts_lies_between_its_reports_is_not_believed() {
    let jets = UdpSocket::bind("127.0.0.1:0").unwrap();
    let gpsd = TcpListener::bind("127.0.0.1:0").unwrap();
    let port = gpsd.local_addr().unwrap().port();
    let controller = start(&format!("gpsd://127.0.0.1:{port}"), &jets);
    let (mut stream, _) = gpsd.accept().unwrap();
    // The client's ?WATCH first; then gpsd's reports, which the test writes.
    stream
        .set_read_timeout(Some(Duration::from_secs(10)))
        .unwrap();
    let mut watch = String::new();
    BufReader::new(stream.try_clone().unwrap())
        .read_line(&mut watch)
        .unwrap();
    assert!(watch.contains("WATCH"), "{watch:?}");
    let mut liar = stream.try_clone().unwrap();
    let c = attack(
        controller,
        &jets,
        |k| {
            let _ = stream.write_all((att() + &tpv(time_of(k), 0.0)).as_bytes());
        },
        |k, j| {
            let _ = liar.write_all(tpv(time_of(k + j), 1000.0).as_bytes());
        },
    );
    assert_kept(&c, "gpsd://");
}
