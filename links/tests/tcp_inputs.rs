//! Live TCP inputs bounded and fresh, over loopback (issue 22, item 5): a `tcp-server://`
//! full of idle connections still takes the real source, and refuses a newcomer only when
//! every connection is live; two writers' lines are never spliced and the second is counted
//! (on UDP too); a reader that was busy gets the newest two epochs, not the backlog; the
//! back-off against a server that accepts and closes at once keeps growing; a sending server
//! frees a reader that left at once.

// Tests bound their own wall time (a deadline on a real socket).
#![allow(clippy::disallowed_methods)]

use std::time::{Duration, Instant};

use links::Link;
use links::address::LinkAddress;
use links::link::Role;
use links::live_input::{IDLE_TIMEOUT, MAX_CONNECTIONS};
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

/// An epoch of about the plant's size (221 B): HDT, GGA, RMC, numbered `k`.
fn epoch(k: u32) -> Vec<u8> {
    let pad = " ".repeat(80);
    format!("$GPHDT,{k:03}.0,T*00\r\n$GPGGA,{k:06},{pad}*00\r\n$GPRMC,{k:06},{pad}    *00\r\n")
        .into_bytes()
}

/// The lines `link` hands out until none comes for `quiet`.
async fn lines_until_quiet(link: &mut Link, quiet: Duration) -> Vec<String> {
    let mut got = Vec::new();
    let mut buf = [0u8; 4096];
    while let Ok(r) = timeout(quiet, link.recv(&mut buf)).await {
        let n = r.unwrap();
        assert!(n > 0, "a live input never ends");
        got.extend_from_slice(&buf[..n]);
    }
    String::from_utf8_lossy(&got)
        .split_inclusive('\n')
        .map(str::to_string)
        .collect()
}

/// `want` lines from `link`, within [`T`].
async fn lines(link: &mut Link, want: usize) -> Vec<String> {
    let mut got = String::new();
    let mut buf = [0u8; 4096];
    while got.matches('\n').count() < want {
        let n = timeout(T, link.recv(&mut buf))
            .await
            .expect("lines in time")
            .unwrap();
        got.push_str(&String::from_utf8_lossy(&buf[..n]));
    }
    got.split_inclusive('\n').map(str::to_string).collect()
}

/// Polls `cond` every 10 ms until it holds, within [`T`].
async fn until(what: &str, mut cond: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !cond() {
        assert!(t0.elapsed() < T, "{what}");
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}

/// Whether the server closed `s` (a read ends) within `within`.
async fn closed_by_server(s: &mut TcpStream, within: Duration) -> bool {
    let mut b = [0u8; 16];
    matches!(timeout(within, s.read(&mut b)).await, Ok(Ok(0) | Err(_)))
}

#[tokio::test]
async fn a_full_tcp_server_closes_its_oldest_idle_connections_and_takes_the_real_source() {
    let port = free_tcp_port();
    let mut link = open(&format!("tcp-server://127.0.0.1:{port}"), Role::Receive).await;
    // 200 connections that never send (the probe's 1 100 exhausted the 1 024 descriptors).
    let mut idle = Vec::new();
    for _ in 0..200 {
        idle.push(TcpStream::connect(("127.0.0.1", port)).await.unwrap());
    }
    let evicted = 200 - MAX_CONNECTIONS as u64;
    until("the idle connections beyond the cap closed", || {
        link.counters().connections_evicted >= evicted
    })
    .await;
    // The oldest went first: the first 184 see their end, the newest 16 are still open.
    for (i, s) in idle.iter_mut().enumerate() {
        let closed = closed_by_server(s, Duration::from_millis(if i < 184 { 2000 } else { 20 }));
        assert_eq!(closed.await, i < 184, "idle connection {i}");
    }
    // The real source connects after them, and every line it sends arrives.
    let mut source = TcpStream::connect(("127.0.0.1", port)).await.unwrap();
    for k in 0..10 {
        source.write_all(&epoch(k)).await.unwrap();
        assert_eq!(lines(&mut link, 3).await.concat().into_bytes(), epoch(k));
    }
    // 100 more idle connections while it is live: it is never the one closed.
    for _ in 0..100 {
        idle.push(TcpStream::connect(("127.0.0.1", port)).await.unwrap());
    }
    until("the newcomers made room for", || {
        link.counters().connections_evicted >= evicted + 100
    })
    .await;
    for k in 10..20 {
        source.write_all(&epoch(k)).await.unwrap();
        assert_eq!(lines(&mut link, 3).await.concat().into_bytes(), epoch(k));
    }
    // Every slot live (the source and 15 writers that each send a line): a newcomer is
    // refused, and the live ones keep their connections.
    let mut live = Vec::new();
    for i in 0..MAX_CONNECTIONS - 1 {
        let mut w = TcpStream::connect(("127.0.0.1", port)).await.unwrap();
        w.write_all(format!("$W{i}*00\r\n").as_bytes())
            .await
            .unwrap();
        lines(&mut link, 1).await;
        live.push(w);
    }
    let mut late = TcpStream::connect(("127.0.0.1", port)).await.unwrap();
    assert!(closed_by_server(&mut late, T).await, "the newcomer refused");
    let c = link.counters();
    assert_eq!(c.connections_refused, 1, "{c:?}");
    source.write_all(&epoch(99)).await.unwrap();
    assert_eq!(lines(&mut link, 3).await.concat().into_bytes(), epoch(99));
    assert!(c.second_writers >= 1, "15 writers beside the source: {c:?}");
    assert!(
        IDLE_TIMEOUT >= Duration::from_secs(20),
        "four 0.2 Hz fix intervals"
    );
}

#[tokio::test]
async fn two_writers_lines_are_never_spliced_and_the_second_is_counted() {
    let port = free_tcp_port();
    let mut link = open(&format!("tcp-server://127.0.0.1:{port}"), Role::Receive).await;
    let mut a = TcpStream::connect(("127.0.0.1", port)).await.unwrap();
    let mut b = TcpStream::connect(("127.0.0.1", port)).await.unwrap();
    let pause = || tokio::time::sleep(Duration::from_millis(50));
    // a's line comes in three pieces, b's whole lines between them.
    a.write_all(b"$GPGGA,real,").await.unwrap();
    pause().await;
    b.write_all(b"$GPGGA,lie1*00\r\n").await.unwrap();
    pause().await;
    a.write_all(b"fix").await.unwrap();
    pause().await;
    b.write_all(b"$GPGGA,lie2*00\r\n").await.unwrap();
    pause().await;
    a.write_all(b"*00\r\n").await.unwrap();
    let got = lines(&mut link, 3).await;
    assert_eq!(
        got,
        [
            "$GPGGA,lie1*00\r\n",
            "$GPGGA,lie2*00\r\n",
            "$GPGGA,real,fix*00\r\n"
        ]
    );
    assert_eq!(link.second_writers(), 1, "one episode, however many lines");
    // A line cut off by its writer leaving is dropped, not spliced with the next.
    b.write_all(b"$GPGGA,half").await.unwrap();
    pause().await;
    drop(b);
    pause().await;
    a.write_all(b"$GPGGA,next*00\r\n").await.unwrap();
    assert_eq!(lines(&mut link, 1).await, ["$GPGGA,next*00\r\n"]);
    assert_eq!(link.counters().partial_bytes_dropped, 11);

    // A receiving udp:// without ?from= that hears two senders counts them too.
    let port = std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let mut rx = open(&format!("udp://127.0.0.1:{port}"), Role::Receive).await;
    let (s1, s2) = (
        tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap(),
        tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap(),
    );
    let mut buf = [0u8; 64];
    for k in 0..6 {
        let s = if k % 2 == 0 { &s1 } else { &s2 };
        s.send_to(b"$GPGGA*00\r\n", ("127.0.0.1", port))
            .await
            .unwrap();
        timeout(T, rx.recv(&mut buf)).await.unwrap().unwrap();
    }
    assert_eq!(rx.second_writers(), 1);
}

#[tokio::test]
async fn a_reader_that_was_busy_gets_the_newest_two_epochs_not_the_backlog() {
    let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let port = listener.local_addr().unwrap().port();
    let mut link = open(&format!("tcp://127.0.0.1:{port}"), Role::Receive).await;
    let (mut s, _) = timeout(T, listener.accept()).await.unwrap().unwrap();
    // A reader that keeps up gets every epoch.
    for k in 0..10 {
        s.write_all(&epoch(k)).await.unwrap();
        assert_eq!(lines(&mut link, 3).await.concat().into_bytes(), epoch(k));
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    // Busy for 1 s while 50 epochs come (20 ms apart), then it reads.
    for k in 100..150 {
        s.write_all(&epoch(k)).await.unwrap();
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let got = lines_until_quiet(&mut link, Duration::from_millis(300)).await;
    let newest: Vec<String> = [epoch(148), epoch(149)]
        .iter()
        .flat_map(|e| {
            String::from_utf8_lossy(e)
                .split_inclusive('\n')
                .map(str::to_string)
                .collect::<Vec<_>>()
        })
        .collect();
    assert_eq!(got, newest, "the newest two epochs, whole");
    let c = link.counters();
    assert_eq!(c.backlog_lines_dropped, 48 * 3, "{c:?}");
    // And then every new one again.
    for k in 200..205 {
        s.write_all(&epoch(k)).await.unwrap();
        assert_eq!(lines(&mut link, 3).await.concat().into_bytes(), epoch(k));
    }
}

/// Connections a client link makes in `window` to a server that accepts and closes each at
/// once.
async fn accepts_against_a_closing_server(scheme: &str, window: Duration) -> usize {
    let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let port = listener.local_addr().unwrap().port();
    let _link = open(&format!("{scheme}://127.0.0.1:{port}"), Role::Receive).await;
    let t0 = Instant::now();
    let mut n = 0;
    while let Ok(Ok((s, _))) = timeout(window.saturating_sub(t0.elapsed()), listener.accept()).await
    {
        drop(s);
        n += 1;
    }
    n
}

#[tokio::test]
async fn the_back_off_keeps_growing_against_a_server_that_closes_at_once() {
    // 0.1 s doubling: connections at 0, 0.1, 0.3, 0.7, 1.5 and 3.1 s, then every 5 s (when
    // every connection reset the back-off: one each 0.1 s, 40 in 4 s).
    let window = Duration::from_secs(4);
    let (tcp, gpsd) = tokio::join!(
        accepts_against_a_closing_server("tcp", window),
        accepts_against_a_closing_server("gpsd", window),
    );
    for (what, n) in [("tcp://", tcp), ("gpsd://", gpsd)] {
        // 6 at 0.1 s doubling; a loaded machine may make fewer, never the ~40 of no back-off.
        assert!((2..=8).contains(&n), "{what}: {n} connections in 4 s");
    }
}

#[tokio::test]
async fn a_sending_server_frees_a_reader_that_left_and_refuses_one_beyond_its_readers() {
    let port = free_tcp_port();
    let mut server = open(&format!("tcp-server://127.0.0.1:{port}"), Role::Send).await;
    let mut gone = Vec::new();
    for _ in 0..3 {
        gone.push(TcpStream::connect(("127.0.0.1", port)).await.unwrap());
    }
    until("3 readers", || server.readers() == 3).await;
    drop(gone);
    // Nothing is sent: a departure is seen by reading, not at the next write.
    until("the readers that left freed", || server.readers() == 0).await;
    let mut readers = Vec::new();
    for _ in 0..MAX_CONNECTIONS {
        readers.push(TcpStream::connect(("127.0.0.1", port)).await.unwrap());
    }
    until("16 readers", || server.readers() == MAX_CONNECTIONS).await;
    let mut late = TcpStream::connect(("127.0.0.1", port)).await.unwrap();
    assert!(closed_by_server(&mut late, T).await, "refused: all read");
    assert_eq!(server.counters().connections_refused, 1);
    server.send(b"$GPHDT,1.0,T*00\r\n").await.unwrap();
    let mut buf = [0u8; 64];
    for r in &mut readers {
        let n = timeout(T, r.read(&mut buf)).await.unwrap().unwrap();
        assert_eq!(&buf[..n], b"$GPHDT,1.0,T*00\r\n");
    }
}
