//! The controller's shell over real links: the same NMEA stream through UDP and through a
//! pty serial pair (tokio-serial) yields the same command frames, byte for byte.

use std::time::Duration;

use controller::ControllerConfig;
use controller::process::{Links, run};
use links::Link;
use protocol::LocalFrame;
use protocol::nmea::{GgaFields, TimeOfDay, write_gga, write_hdt};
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
    let jets = Link::udp(jets_tx, Some(jets_addr), format!("udp://{jets_addr}"));
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let links = Links {
        position,
        heading: None,
        jets,
        jets_pty: None,
        position_carries: links::address::Carries::Bytes,
        heading_carries: links::address::Carries::Bytes,
        inputs: Default::default(),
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

/// The reference: the stream over UDP.
async fn frames_via_udp() -> Vec<Vec<u8>> {
    let rx = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let addr = rx.local_addr().unwrap();
    let position = Link::udp(rx, None, format!("udp://{addr}"));
    let sender = std::sync::Arc::new(UdpSocket::bind("127.0.0.1:0").await.unwrap());
    frames_through(position, |e| {
        let s = sender.clone();
        async move {
            s.send_to(&e, addr).await.unwrap();
        }
    })
    .await
}

#[tokio::test(flavor = "current_thread")]
async fn udp_and_pty_serial_give_identical_frames() {
    // UDP.
    let via_udp = frames_via_udp().await;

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

async fn frames_via(addr: &str, feed_to: impl FnOnce(u16) -> Feed) -> Vec<Vec<u8>> {
    let port = addr
        .rsplit_once(':')
        .and_then(|(_, p)| p.parse().ok())
        .unwrap_or(0);
    let feed = feed_to(port);
    let position = Link::open(&addr.parse().unwrap(), links::link::Role::Receive)
        .await
        .unwrap();
    frames_through(position, move |e| feed.send(e)).await
}

/// Where a test writes each epoch: a TCP connection it accepted or made, or nowhere (the
/// controller reads a file).
#[derive(Clone)]
struct Feed(std::sync::Arc<tokio::sync::Mutex<FeedState>>);

enum FeedState {
    /// A listener the controller connects to; the connection is dropped after `reconnect_at`
    /// epochs and the next one accepted.
    Server {
        listener: tokio::net::TcpListener,
        conn: Option<tokio::net::TcpStream>,
        sent: usize,
        reconnect_at: usize,
    },
    /// The controller listens; the test connects.
    Client {
        port: u16,
        conn: Option<tokio::net::TcpStream>,
    },
    Nothing,
}

impl Feed {
    fn new(s: FeedState) -> Self {
        Feed(std::sync::Arc::new(tokio::sync::Mutex::new(s)))
    }

    fn send(&self, epoch: Vec<u8>) -> impl std::future::Future<Output = ()> + use<> {
        let me = self.0.clone();
        async move {
            let mut st = me.lock().await;
            match &mut *st {
                FeedState::Server {
                    listener,
                    conn,
                    sent,
                    reconnect_at,
                } => {
                    if *sent == *reconnect_at {
                        *conn = None;
                    }
                    if conn.is_none() {
                        let (c, _) =
                            tokio::time::timeout(Duration::from_secs(10), listener.accept())
                                .await
                                .expect("the controller connects (again)")
                                .unwrap();
                        *conn = Some(c);
                    }
                    conn.as_mut().unwrap().write_all(&epoch).await.unwrap();
                    *sent += 1;
                }
                FeedState::Client { port, conn } => {
                    if conn.is_none() {
                        *conn = Some(
                            tokio::net::TcpStream::connect(("127.0.0.1", *port))
                                .await
                                .unwrap(),
                        );
                    }
                    conn.as_mut().unwrap().write_all(&epoch).await.unwrap();
                }
                FeedState::Nothing => {}
            }
        }
    }
}

#[tokio::test(flavor = "current_thread")]
async fn tcp_both_ways_and_a_replayed_log_give_the_frames_udp_gives() {
    let via_udp = frames_via_udp().await;

    // tcp://: the controller connects to an NMEA server, which drops it halfway through.
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let port = listener.local_addr().unwrap().port();
    let feed = Feed::new(FeedState::Server {
        listener,
        conn: None,
        sent: 0,
        reconnect_at: 30,
    });
    let via_tcp = frames_via(&format!("tcp://127.0.0.1:{port}"), |_| feed).await;
    assert_eq!(via_tcp, via_udp, "tcp://, reconnected once");

    // tcp-server://: a multiplexer connects to the controller and writes.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let via_server = frames_via(&format!("tcp-server://127.0.0.1:{port}"), |p| {
        Feed::new(FeedState::Client {
            port: p,
            conn: None,
        })
    })
    .await;
    assert_eq!(via_server, via_udp, "tcp-server://");

    // file://…?rate=0: the same epochs from a log, as fast as they can be read.
    let path = std::env::temp_dir().join(format!("controller-links-{}.nmea", std::process::id()));
    std::fs::write(&path, stream().concat()).unwrap();
    let via_file = frames_via(&format!("file://{}?rate=0", path.display()), |_| {
        Feed::new(FeedState::Nothing)
    })
    .await;
    let _ = std::fs::remove_file(&path);
    assert_eq!(via_file, via_udp, "file://");
}
