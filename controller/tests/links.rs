//! The controller's shell over real links: the same NMEA stream through UDP and through a
//! pty serial pair (tokio-serial) yields the same command frames, byte for byte.

use std::time::Duration;

use controller::ControllerConfig;
use controller::process::{Links, run};
use protocol::nmea::{GgaFields, TimeOfDay, write_gga, write_hdt};
use protocol::{Link, LocalFrame};
use tokio::io::AsyncWriteExt;
use tokio::net::UdpSocket;
use tokio_serial::SerialStream;

fn stream() -> Vec<Vec<u8>> {
    let cfg = ControllerConfig::default();
    let local = LocalFrame::new(cfg.site.lat_deg, cfg.site.lon_deg, 0.0);
    (0..60)
        .map(|k| {
            let t = 36_000.0 + 0.2 * k as f64;
            let (lat, lon, _) =
                local.to_geodetic(4.0 - 0.01 * k as f64, 3.0 + 0.02 * k as f64, 0.0);
            let mut s = write_hdt("GP", 85.0 + 0.05 * k as f64);
            s.push_str(&write_gga(
                "GP",
                &GgaFields {
                    time: TimeOfDay(t),
                    lat_deg: lat,
                    lon_deg: lon,
                    quality: 1,
                    satellites: 9,
                    hdop: 1.0,
                    altitude_m: 0.0,
                    geoid_separation_m: 0.0,
                },
            ));
            s.into_bytes()
        })
        .collect()
}

/// Runs the controller with `position` as its input; `feed` sends one epoch. Returns the
/// frames received on the jets socket, one per epoch, in order.
async fn frames_through<F, Fut>(position: Link, mut feed: F) -> Vec<Vec<u8>>
where
    F: FnMut(Vec<u8>) -> Fut,
    Fut: std::future::Future<Output = ()>,
{
    let jets_rx = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let jets_addr = jets_rx.local_addr().unwrap();
    let jets_tx = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let jets = Link::Udp {
        socket: jets_tx,
        peer: Some(jets_addr),
        name: format!("udp://{jets_addr}"),
    };
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let links = Links {
        position,
        heading: None,
        jets,
    };
    let task = tokio::spawn(run(ControllerConfig::default(), links, None, async {
        let _ = stop_rx.await;
    }));
    let mut got = vec![];
    let mut buf = [0u8; 256];
    for epoch in stream() {
        feed(epoch).await;
        let n = tokio::time::timeout(Duration::from_secs(5), jets_rx.recv(&mut buf))
            .await
            .expect("a frame per fix")
            .unwrap();
        got.push(buf[..n].to_vec());
    }
    let _ = stop_tx.send(());
    let counters = tokio::time::timeout(Duration::from_secs(5), task)
        .await
        .unwrap()
        .unwrap()
        .unwrap();
    assert_eq!(counters.fixes, 60);
    got
}

#[tokio::test(flavor = "current_thread")]
async fn udp_and_pty_serial_give_identical_frames() {
    // UDP.
    let rx = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let addr = rx.local_addr().unwrap();
    let position = Link::Udp {
        socket: rx,
        peer: None,
        name: format!("udp://{addr}"),
    };
    let sender = std::sync::Arc::new(UdpSocket::bind("127.0.0.1:0").await.unwrap());
    let via_udp = frames_through(position, |e| {
        let s = sender.clone();
        async move {
            s.send_to(&e, addr).await.unwrap();
        }
    })
    .await;

    // A pty pair: the controller reads one end as a serial port, the test writes the other.
    let (ours, theirs) = SerialStream::pair().expect("pty pair");
    let position = Link::from_serial(theirs, "pty");
    let writer = std::sync::Arc::new(tokio::sync::Mutex::new(ours));
    let via_serial = frames_through(position, |e| {
        let w = writer.clone();
        async move {
            let mut w = w.lock().await;
            // Split each epoch in two writes: a serial line delivers bytes, not sentences.
            let mid = e.len() / 3;
            w.write_all(&e[..mid]).await.unwrap();
            w.write_all(&e[mid..]).await.unwrap();
            w.flush().await.unwrap();
        }
    })
    .await;

    assert_eq!(via_udp.len(), 60);
    assert_eq!(
        via_udp, via_serial,
        "the link must not change a single byte of the commands"
    );
    assert!(via_udp.iter().all(|f| f.last() == Some(&0)));
}
