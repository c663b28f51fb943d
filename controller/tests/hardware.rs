//! Opt-in: the controller's core reading a real receiver. Enabled by the `hardware` feature;
//! the port comes from `DP_HIL_GPS_PORT` (e.g. `serial:///dev/ttyUSB0?baud=38400`, or a bare
//! device path at 9600 baud), `DP_HIL_GPS_MAX_CHARS` raises the sentence limit for
//! high-precision receivers. The receiver needs a fix and a heading (HDT/THS) on that port,
//! or set `DP_HIL_HEADING_PORT` for a second receiver.
#![cfg(feature = "hardware")]

use std::time::{Duration, Instant};

use controller::{ControlLoop, ControllerConfig, Input};
use links::link::Role;
use links::{Link, LinkAddress};

fn address(var: &str) -> Option<LinkAddress> {
    let v = std::env::var(var).ok()?;
    let a = if v.starts_with("serial://") {
        v
    } else {
        format!("serial://{v}?baud=9600")
    };
    Some(a.parse().unwrap_or_else(|e| panic!("{var}: {e}")))
}

#[tokio::test(flavor = "current_thread")]
async fn a_real_receiver_gives_fixes_and_command_frames() {
    let gps = address("DP_HIL_GPS_PORT").expect("set DP_HIL_GPS_PORT to the receiver's port");
    let mut cfg = ControllerConfig::default();
    if let Ok(n) = std::env::var("DP_HIL_GPS_MAX_CHARS") {
        cfg.max_sentence_chars = n.parse().expect("DP_HIL_GPS_MAX_CHARS is a number");
    }
    let mut core = ControlLoop::new(cfg).unwrap();
    let mut pos = Link::open(&gps, Role::Receive).await.unwrap();
    let mut head = match address("DP_HIL_HEADING_PORT") {
        Some(h) => Some(Link::open(&h, Role::Receive).await.unwrap()),
        None => None,
    };
    let (start, mut buf, mut hbuf) = (Instant::now(), vec![0u8; 4096], vec![0u8; 4096]);
    while start.elapsed() < Duration::from_secs(30) && core.counters.frames < 10 {
        tokio::select! {
            r = pos.recv(&mut buf) => core.on_bytes(Input::Position, &buf[..r.unwrap()], start.elapsed().as_secs_f64()),
            r = async { match head.as_mut() { Some(h) => h.recv(&mut hbuf).await, None => std::future::pending().await } } => {
                core.on_bytes(Input::Heading, &hbuf[..r.unwrap()], start.elapsed().as_secs_f64());
            }
            _ = tokio::time::sleep(Duration::from_millis(100)) => {}
        }
        core.take_output();
    }
    let c = core.counters;
    assert!(
        c.fixes >= 10,
        "fewer than 10 fixes in 30 s from the receiver: {c:?}"
    );
    assert!(c.frames >= 10, "{c:?}");
}
