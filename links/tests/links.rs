//! Every link scheme over loopback, as the processes use them: TCP client and server (readers
//! fanned out, a slow one dropped without blocking the sender, reconnection after the server
//! goes away), UDP broadcast and multicast, and log files replayed at their own pace or at once.

// Tests bound their own wall time (a deadline on a real process or socket).
#![allow(clippy::disallowed_methods)]

use std::time::{Duration, Instant};

use links::Link;
use links::address::LinkAddress;
use links::link::Role;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tokio::time::timeout;

const T: Duration = Duration::from_secs(10);

async fn open(addr: &str, role: Role) -> Link {
    Link::open(&addr.parse::<LinkAddress>().unwrap(), role)
        .await
        .unwrap_or_else(|e| panic!("{addr}: {e}"))
}

fn free_tcp_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn free_udp_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// Reads from `link` until `want` bytes have come.
async fn recv_exactly(link: &mut Link, want: usize) -> Vec<u8> {
    let mut got = Vec::new();
    let mut buf = [0u8; 512];
    while got.len() < want {
        let n = timeout(T, link.recv(&mut buf))
            .await
            .expect("bytes in time")
            .unwrap();
        assert!(n > 0, "the link ended after {} bytes", got.len());
        got.extend_from_slice(&buf[..n]);
    }
    got
}

async fn wait_for_readers(link: &Link, n: usize) {
    let t0 = Instant::now();
    while link.readers() < n {
        assert!(t0.elapsed() < T, "{} of {n} readers", link.readers());
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}

#[tokio::test]
async fn a_tcp_server_gives_every_reader_the_stream_and_drops_a_slow_one() {
    let port = free_tcp_port();
    let mut server = open(&format!("tcp-server://127.0.0.1:{port}"), Role::Send).await;
    let mut fast: Vec<TcpStream> = Vec::new();
    for _ in 0..3 {
        fast.push(TcpStream::connect(("127.0.0.1", port)).await.unwrap());
    }
    // This one connects and never reads.
    let slow = TcpStream::connect(("127.0.0.1", port)).await.unwrap();
    wait_for_readers(&server, 4).await;
    let chunk = vec![b'x'; 4096];
    let readers = fast.into_iter().map(|mut s| {
        tokio::spawn(async move {
            let mut total = 0usize;
            let mut buf = vec![0u8; 65536];
            loop {
                match s.read(&mut buf).await {
                    Ok(0) | Err(_) => return total,
                    Ok(n) => total += n,
                }
            }
        })
    });
    let readers: Vec<_> = readers.collect();
    // 64 MiB: far beyond the slow reader's socket buffers and queue. Each send returns at once.
    let sends = 16 * 1024;
    let t0 = Instant::now();
    for i in 0..sends {
        timeout(Duration::from_secs(1), server.send(&chunk))
            .await
            .expect("a send never waits for a reader")
            .unwrap();
        if i % 64 == 0 {
            tokio::task::yield_now().await;
        }
        // Let the fast readers keep up, as a 5 Hz stream would.
        if i % 256 == 0 {
            tokio::time::sleep(Duration::from_millis(1)).await;
        }
    }
    assert!(t0.elapsed() < Duration::from_secs(60));
    assert_eq!(
        server.readers(),
        3,
        "the slow reader was dropped, the others kept"
    );
    drop(server);
    for r in readers {
        let total = timeout(T, r).await.expect("readers end").unwrap();
        assert_eq!(total, sends * chunk.len(), "a fast reader got every byte");
    }
    drop(slow);
}

#[tokio::test]
async fn a_tcp_client_reconnects_when_the_server_goes_away() {
    let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let port = listener.local_addr().unwrap().port();
    let mut link = open(&format!("tcp://127.0.0.1:{port}"), Role::Receive).await;
    let (mut s, _) = timeout(T, listener.accept()).await.unwrap().unwrap();
    s.write_all(b"$GPHDT,1.0,T*hh\r\n").await.unwrap();
    assert_eq!(recv_exactly(&mut link, 17).await, b"$GPHDT,1.0,T*hh\r\n");
    drop(s);
    // The link connects again (after its back-off) and reads the new connection.
    let (mut s, _) = timeout(T, listener.accept()).await.unwrap().unwrap();
    s.write_all(b"second\n").await.unwrap();
    assert_eq!(recv_exactly(&mut link, 7).await, b"second\n");

    // A sending client: what is sent while the server is down is dropped, then it goes on.
    let port = free_tcp_port();
    let mut out = open(&format!("tcp://127.0.0.1:{port}"), Role::Send).await;
    out.send(b"lost\n").await.unwrap();
    tokio::time::sleep(Duration::from_millis(300)).await;
    let listener = TcpListener::bind(("127.0.0.1", port)).await.unwrap();
    let (mut s, _) = timeout(T, listener.accept()).await.unwrap().unwrap();
    // Sent until it arrives: the connection task may take the first ones before it is up.
    let mut buf = [0u8; 64];
    let got = timeout(T, async {
        loop {
            out.send(b"kept\n").await.unwrap();
            if let Ok(Ok(n)) = timeout(Duration::from_millis(100), s.read(&mut buf)).await {
                return buf[..n].to_vec();
            }
        }
    })
    .await
    .unwrap();
    assert!(
        got.starts_with(b"kept\n"),
        "{}",
        String::from_utf8_lossy(&got)
    );
}

#[tokio::test]
async fn a_receiving_tcp_server_merges_its_writers() {
    let port = free_tcp_port();
    let mut link = open(&format!("tcp-server://127.0.0.1:{port}"), Role::Receive).await;
    let mut a = TcpStream::connect(("127.0.0.1", port)).await.unwrap();
    a.write_all(b"from a\n").await.unwrap();
    assert_eq!(recv_exactly(&mut link, 7).await, b"from a\n");
    let mut b = TcpStream::connect(("127.0.0.1", port)).await.unwrap();
    b.write_all(b"from b\n").await.unwrap();
    assert_eq!(recv_exactly(&mut link, 7).await, b"from b\n");
}

#[tokio::test]
async fn udp_broadcast_and_multicast_reach_their_listeners() {
    // Broadcast on loopback's 127.255.255.255 (the kernel refuses it without SO_BROADCAST).
    let port = free_udp_port();
    let mut rx1 = open(&format!("udp://255.255.255.255:{port}"), Role::Receive).await;
    let mut rx2 = open(&format!("udp://255.255.255.255:{port}"), Role::Receive).await;
    let mut tx = open(&format!("udp://127.255.255.255:{port}"), Role::Send).await;
    tx.send(b"$GPHDT,2.0,T*hh\r\n").await.unwrap();
    for rx in [&mut rx1, &mut rx2] {
        assert_eq!(recv_exactly(rx, 17).await, b"$GPHDT,2.0,T*hh\r\n");
    }
    // Multicast, joined and sent on the loopback interface; two listeners share the group.
    let port = free_udp_port();
    let group = format!("udp://239.255.10.110:{port}?iface=127.0.0.1");
    let mut rx1 = open(&group, Role::Receive).await;
    let mut rx2 = open(&group, Role::Receive).await;
    let mut tx = open(&group, Role::Send).await;
    tx.send(b"group\n").await.unwrap();
    for rx in [&mut rx1, &mut rx2] {
        assert_eq!(recv_exactly(rx, 6).await, b"group\n");
    }
}

fn gga(t: f64) -> String {
    protocol::nmea::write_gga("GP", &protocol::nmea::GgaFields::fix(t, 36.62, 21.58))
}

#[tokio::test]
async fn a_log_replays_at_its_own_pace_or_at_once_and_then_ends() {
    let dir = std::env::temp_dir().join(format!("links-file-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("log.nmea");
    // 2 s of a 5 Hz receiver, written through a sending file link.
    let mut w = open(&format!("file://{}", path.display()), Role::Send).await;
    let mut sent = String::new();
    for k in 0..11 {
        let line = gga(43_200.0 + 0.2 * k as f64);
        w.send(line.as_bytes()).await.unwrap();
        sent.push_str(&line);
    }
    drop(w);
    assert_eq!(std::fs::read_to_string(&path).unwrap(), sent);
    for (rate, min_s) in [(4.0, 0.5), (0.0, 0.0)] {
        let mut r = open(
            &format!("file://{}?rate={rate}", path.display()),
            Role::Receive,
        )
        .await;
        let t0 = Instant::now();
        let mut got = Vec::new();
        let mut buf = [0u8; 100];
        loop {
            let n = timeout(T, r.recv(&mut buf)).await.unwrap().unwrap();
            if n == 0 {
                break;
            }
            got.extend_from_slice(&buf[..n]);
        }
        let took = t0.elapsed().as_secs_f64();
        assert_eq!(
            String::from_utf8(got).unwrap(),
            std::fs::read_to_string(&path).unwrap()
        );
        // 2 s of log at 4× takes at least 0.5 s (a floor only: the machine may be slower).
        assert!(took >= min_s, "rate {rate}: {took} s");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[tokio::test]
async fn a_udp_link_with_from_takes_only_that_sender_and_counts_the_rest() {
    let port = free_udp_port();
    let legit_port = free_udp_port();
    let mut rx = open(
        &format!("udp://127.0.0.1:{port}?from=127.0.0.1:{legit_port}"),
        Role::Receive,
    )
    .await;
    let mut legit = open(
        &format!("udp://127.0.0.1:{port}?bind=127.0.0.1:{legit_port}"),
        Role::Send,
    )
    .await;
    let mut other = open(&format!("udp://127.0.0.1:{port}"), Role::Send).await;
    for _ in 0..3 {
        other.send(b"spoof\n").await.unwrap();
    }
    legit.send(b"real\n").await.unwrap();
    assert_eq!(recv_exactly(&mut rx, 5).await, b"real\n");
    assert_eq!(rx.foreign(), 3);
}

#[tokio::test]
async fn an_empty_datagram_is_skipped_and_replies_go_to_the_last_sender() {
    let port = free_udp_port();
    let mut link = open(&format!("udp://127.0.0.1:{port}"), Role::Receive).await;
    let peer = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    // Nothing, then a command: the link takes the command, not the end of the stream.
    peer.send_to(&[], ("127.0.0.1", port)).await.unwrap();
    peer.send_to(b"#01C0+04.000\r", ("127.0.0.1", port))
        .await
        .unwrap();
    let mut buf = [0u8; 64];
    let n = timeout(T, link.recv(&mut buf)).await.unwrap().unwrap();
    assert_eq!(&buf[..n], b"#01C0+04.000\r");
    // A receiving link answers whoever wrote (the ADAM-4024 modules' replies).
    link.send(b">\r").await.unwrap();
    let mut back = [0u8; 8];
    let (m, _) = timeout(T, peer.recv_from(&mut back))
        .await
        .unwrap()
        .unwrap();
    assert_eq!(&back[..m], b">\r");
}
