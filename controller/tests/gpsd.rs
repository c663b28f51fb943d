//! `--position gpsd://…` against the real gpsd of `scripts/setup`: gpsd reads a receiver's
//! NMEA on a pty and the controller steers by its TPV and ATT reports and the heading
//! sentences it relays, one frame per fix, each echoing the time of a fix that was published.
//! gpsd 3.22 reports HDT as ATT but THS and `$PTNL,AVR` only relayed, and drops a
//! gyrocompass's `$HEHDT` altogether (README, "Headings through gpsd").

// Tests bound their own wall time (a deadline on a real process or socket).
#![allow(clippy::disallowed_methods)]

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use controller::ControllerConfig;
use controller::process::{Links, run};
use links::Link;
use links::address::Carries;
use protocol::nmea::{Date, GgaFields, RmcFields, TimeOfDay, write_gga, write_hdt, write_rmc};
use protocol::{FrameDecoder, LocalFrame};
use tokio::io::AsyncWriteExt;
use tokio::net::UdpSocket;

/// Kills and reaps gpsd when dropped, so a failing test leaves no process behind.
struct Reap(Child, std::path::PathBuf);
impl Drop for Reap {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
        let _ = std::fs::remove_file(&self.1);
    }
}

/// The heading sentence of epoch `k` at time of day `t`.
type HeadingOf = fn(u32, f64) -> String;

fn hdt(k: u32, _: f64) -> String {
    write_hdt("GP", 80.0 + 0.1 * f64::from(k))
}

fn epoch(k: u32, local: &LocalFrame, heading: HeadingOf) -> (Vec<u8>, u32) {
    let t = 36_000.0 + 0.2 * f64::from(k);
    let (lat, lon, _) = local.to_geodetic(2.0 + 0.01 * f64::from(k), -1.0, 0.0);
    let mut s = heading(k, t);
    s.push_str(&write_gga(
        "GP",
        &GgaFields {
            time: TimeOfDay(t),
            lat_deg: lat,
            lon_deg: lon,
            quality: 1,
            satellites: 10,
            hdop: 0.8,
            altitude_m: 3.0,
            geoid_separation_m: 26.7,
        },
    ));
    s.push_str(&write_rmc(
        "GP",
        &RmcFields {
            time: TimeOfDay(t),
            valid: true,
            lat_deg: lat,
            lon_deg: lon,
            sog_kn: 0.1,
            cog_deg: 90.0,
            date: Date {
                year: 2026,
                month: 6,
                day: 1,
            },
            mode: 'A',
        },
    ));
    (s.into_bytes(), TimeOfDay(t).millis())
}

/// A real gpsd reading a fresh pty, on a free loopback port.
struct Gpsd {
    /// The pty's master: what the receiver writes.
    master: tokio_serial::SerialStream,
    /// The pty's slave, held open for as long as gpsd reads it.
    _slave: tokio_serial::SerialStream,
    port: u16,
    /// gpsd, reaped when dropped.
    _gpsd: Reap,
}

fn start_gpsd() -> Gpsd {
    let installed = Command::new("sh")
        .args(["-c", "command -v gpsd"])
        .output()
        .is_ok_and(|o| o.status.success());
    assert!(installed, "gpsd is not installed: run ./scripts/setup");
    let (master, slave) = tokio_serial::SerialStream::pair().expect("pty pair");
    let path = tokio_serial::SerialPort::name(&slave).expect("pty name");
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let pid_file = std::env::temp_dir().join(format!("gpsd-controller-{port}.pid"));
    let reap = Reap(
        Command::new("gpsd")
            .args(["-N", "-n", "-b", "-S", &port.to_string(), "-P"])
            .arg(&pid_file)
            .arg(&path)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("gpsd starts"),
        pid_file,
    );
    Gpsd {
        master,
        _slave: slave,
        port,
        _gpsd: reap,
    }
}

/// Feeds epochs of `heading` + GGA + RMC at 10× real time to a real gpsd on a pty, the
/// controller on `gpsd://` to it, until `want` frames answered fixes or `max_epochs` were fed.
/// Returns the fixes' published times, the frames and the controller's counters.
async fn through_gpsd(
    heading: HeadingOf,
    want: usize,
    max_epochs: u32,
) -> (
    Vec<u32>,
    Vec<protocol::JetCommandFrame>,
    controller::Counters,
) {
    let Gpsd {
        mut master,
        port,
        _slave,
        _gpsd,
    } = start_gpsd();
    // The controller connects (retrying while gpsd starts) and asks for JSON and the NMEA.
    let addr = format!("gpsd://127.0.0.1:{port}").parse().unwrap();
    let position = Link::open(&addr, links::link::Role::Receive).await.unwrap();
    let jets_rx = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let jets_tx = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let links = Links {
        position,
        heading: None,
        jets: Link::udp(jets_tx, Some(jets_rx.local_addr().unwrap()), "jets"),
        jets_pty: None,
        position_carries: Carries::GpsdJson,
        heading_carries: Carries::Bytes,
        inputs: Default::default(),
    };
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let task = tokio::spawn(run(ControllerConfig::default(), links, None, async {
        let _ = stop_rx.await;
    }));
    let cfg = ControllerConfig::default();
    let local = LocalFrame::new(cfg.site.lat_deg, cfg.site.lon_deg, 0.0);
    let mut published = vec![];
    let mut frames = vec![];
    let mut buf = [0u8; 256];
    let t0 = Instant::now();
    let mut k = 0;
    // gpsd needs a moment to open the pty and learn the date; feed at 10× real time.
    while frames.len() < want && k < max_epochs && t0.elapsed() < Duration::from_secs(30) {
        let (bytes, ms) = epoch(k, &local, heading);
        master.write_all(&bytes).await.unwrap();
        master.flush().await.unwrap();
        published.push(ms);
        k += 1;
        if let Ok(Ok(n)) =
            tokio::time::timeout(Duration::from_millis(20), jets_rx.recv(&mut buf)).await
        {
            // The start-up safe state's idle frames answer no fix.
            FrameDecoder::new().push(&buf[..n], |f| {
                let f = f.unwrap();
                if f.flags & protocol::frame::FLAG_SAFE_STATE == 0 {
                    frames.push(f);
                }
            });
        }
    }
    let _ = stop_tx.send(());
    let counters = tokio::time::timeout(Duration::from_secs(5), task)
        .await
        .unwrap()
        .unwrap()
        .unwrap();
    (published, frames, counters)
}

#[tokio::test(flavor = "current_thread")]
async fn the_controller_steers_by_a_real_gpsds_reports() {
    let (published, frames, counters) = through_gpsd(hdt, 20, 10_000).await;
    assert!(
        frames.len() >= 20,
        "{} frames; counters {counters:?}",
        frames.len()
    );
    for f in &frames {
        assert!(
            published.contains(&f.fix_time_ms),
            "frame for {} ms, never published",
            f.fix_time_ms
        );
    }
    assert!(
        counters.headings >= 20 && counters.malformed == 0 && counters.refused_quality == 0,
        "{counters:?}"
    );
}

/// Which gpsd is installed (`gpsd -V`: "gpsd: 3.22 (revision 3.22)").
fn gpsd_version() -> String {
    Command::new("gpsd")
        .arg("-V")
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).into_owned())
        .unwrap_or_default()
}

#[tokio::test(flavor = "current_thread")]
async fn the_heading_sentences_gpsd_relays_but_does_not_report_steer_the_controller() {
    // gpsd 3.22 makes no ATT of these: they reach the controller as relayed NMEA only.
    fn ths(k: u32, _: f64) -> String {
        protocol::nmea::write_ths("GP", 80.0 + 0.1 * f64::from(k), 'A')
    }
    fn avr(k: u32, t: f64) -> String {
        let hhmmss = protocol::nmea::format_time(TimeOfDay(t));
        protocol::nmea::sentence(&format!(
            "PTNL,AVR,{hhmmss},+{:.4},Yaw,-0.6458,Tilt,,,0.314,3,2.0,12",
            80.0 + 0.1 * f64::from(k)
        ))
    }
    for (name, heading) in [("THS", ths as HeadingOf), ("PTNL,AVR", avr)] {
        let (published, frames, c) = through_gpsd(heading, 20, 10_000).await;
        assert!(frames.len() >= 20, "{name}: {} frames; {c:?}", frames.len());
        assert!(frames.iter().all(|f| published.contains(&f.fix_time_ms)));
        assert!(c.headings >= 20 && c.malformed == 0, "{name}: {c:?}");
    }
}

#[tokio::test(flavor = "current_thread")]
async fn a_gyrocompass_hehdt_never_reaches_the_controller_through_gpsd_3_22() {
    fn hehdt(k: u32, _: f64) -> String {
        write_hdt("HE", 80.0 + 0.1 * f64::from(k))
    }
    let version = gpsd_version();
    // 150 epochs: 30 s of the receiver's time, 3 s here.
    let (_, frames, c) = through_gpsd(hehdt, 1, 150).await;
    if version.contains("3.22") {
        // gpsd's lexer knows no HE talker: no ATT, nothing relayed, every fix no_heading.
        assert_eq!((frames.len(), c.headings), (0, 0), "{c:?}");
        assert!(c.no_heading >= 10, "{c:?}");
    } else {
        println!("{version}: HEHDT gave {} frames, {c:?}", frames.len());
    }
}

/// Waits (up to 10 s) until gpsd on `port` answers a client's `?WATCH`: what a receiver
/// writes before then is lost.
async fn gpsd_answers(port: u16) {
    use tokio::io::AsyncReadExt;
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(10) {
        if let Ok(mut c) = tokio::net::TcpStream::connect(("127.0.0.1", port)).await {
            c.write_all(b"?WATCH={\"enable\":true,\"json\":true}\n")
                .await
                .unwrap();
            let mut got = Vec::new();
            let mut buf = [0u8; 4096];
            while t0.elapsed() < Duration::from_secs(10) {
                match tokio::time::timeout(Duration::from_millis(200), c.read(&mut buf)).await {
                    Ok(Ok(0)) | Ok(Err(_)) => break,
                    Ok(Ok(n)) => got.extend_from_slice(&buf[..n]),
                    Err(_) => {}
                }
                if got.windows(15).any(|w| w == b"\"class\":\"WATCH\"") {
                    return;
                }
            }
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    panic!("gpsd on port {port} did not answer ?WATCH within 10 s");
}

#[tokio::test(flavor = "current_thread")]
async fn the_saab_logs_gyrocompass_steers_on_its_own_link_not_through_gpsd() {
    // gpsd's own regression log of a Saab R4: 12 epochs at 1 Hz, each GGA followed by the
    // gyrocompass's $HEHDT,4.0,T (the "0 of 12 fixes steered").
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../fixtures/replays/gpsd_saab-r4.log"
    );
    let text = std::fs::read_to_string(path).unwrap();
    let mut epochs: Vec<String> = vec![];
    for line in text
        .lines()
        .filter(|l| !l.is_empty() && !l.starts_with('#'))
    {
        if line.starts_with("$PFEC") || epochs.is_empty() {
            epochs.push(String::new());
        }
        let e = epochs.last_mut().unwrap();
        e.push_str(line);
        e.push_str("\r\n");
    }
    let cfg = ControllerConfig {
        site: protocol::Site {
            lat_deg: 50.21318,
            lon_deg: -8.11466,
            ..Default::default()
        },
        ..Default::default()
    };
    let version = gpsd_version();
    for direct in [false, true] {
        let mut g = start_gpsd();
        // The same stream on a second pty, read by the controller itself: --heading serial://.
        let (mut heading_master, heading_slave) =
            tokio_serial::SerialStream::pair().expect("pty pair");
        let addr = format!("gpsd://127.0.0.1:{}", g.port).parse().unwrap();
        let position = Link::open(&addr, links::link::Role::Receive).await.unwrap();
        let jets_tx = UdpSocket::bind("127.0.0.1:0").await.unwrap();
        let links = Links {
            position,
            heading: direct.then(|| Link::from_serial(heading_slave, "pty heading")),
            jets: Link::udp(jets_tx, Some("127.0.0.1:9".parse().unwrap()), "jets"),
            jets_pty: None,
            position_carries: Carries::GpsdJson,
            heading_carries: Carries::Bytes,
            inputs: Default::default(),
        };
        let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
        let task = tokio::spawn(run(cfg.clone(), links, None, async {
            let _ = stop_rx.await;
        }));
        gpsd_answers(g.port).await;
        // The controller's own connection, made alongside, is answered by now too.
        tokio::time::sleep(Duration::from_millis(300)).await;
        for e in &epochs {
            g.master.write_all(e.as_bytes()).await.unwrap();
            g.master.flush().await.unwrap();
            if direct {
                heading_master.write_all(e.as_bytes()).await.unwrap();
                heading_master.flush().await.unwrap();
            }
            // 10× the log's 1 Hz.
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        tokio::time::sleep(Duration::from_millis(300)).await;
        let _ = stop_tx.send(());
        let c = tokio::time::timeout(Duration::from_secs(5), task)
            .await
            .unwrap()
            .unwrap()
            .unwrap();
        if direct {
            // gpsd keeps the position; the gyrocompass, on its own link, steers every fix
            // but a first that may come before any heading.
            assert!(c.fixes >= 11 && c.headings >= 11, "{c:?}");
        } else if version.contains("3.22") {
            assert_eq!((c.fixes, c.headings), (0, 0), "{c:?}");
            assert!(c.no_heading >= 11, "{c:?}");
        }
    }
}
