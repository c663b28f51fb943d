//! Opening link addresses ([`crate::address`]) as byte pipes, the same API for every scheme:
//! `recv` the next chunk, `send` bytes. What the bytes mean (NMEA lines, gpsd reports, command
//! frames) is the framers' business.
//!
//! UDP and serial are read and written directly (the lockstep loop's fast path). The
//! connection-keeping schemes run in background tasks that this link owns and stops when
//! dropped ([`crate::tcp`]): a TCP client reconnects with back-off ([`BACKOFF_MIN`] doubling
//! to [`BACKOFF_MAX`]) and drops what is sent while it is away, since old GPS data is worse
//! than none; a TCP server gives each reader its own bounded queue and drops a reader that
//! lets it fill rather than wait for it; a live TCP input hands out whole lines, at most two
//! epochs behind ([`crate::live_input`]); a replayed file ends the link (`recv` returns 0) at
//! its end.

use std::net::{IpAddr, Ipv4Addr, Ipv6Addr, SocketAddr};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use thiserror::Error;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, UdpSocket};
use tokio::sync::mpsc;
use tokio::task::JoinHandle;
use tokio_serial::{SerialPortBuilderExt, SerialStream};

pub use crate::address::{AddressError, Carries, DEFAULT_BAUD, LinkAddress};
pub use crate::live_input::LinkCounters;
use crate::live_input::WriterWatch;
use crate::replay::{LineTime, LogReplay};
pub use crate::tcp::{BACKOFF_MAX, BACKOFF_MIN, BACKOFF_RESET_AFTER, WRITER_QUEUE_CHUNKS};
use crate::tcp::{Clock, LiveInput, Readers, UnsaidOnDrop};

/// Chunks queued from a replay before it waits for `recv`.
const READER_QUEUE_CHUNKS: usize = 64;
const READ_CHUNK: usize = 4096;

/// Why a link could not be opened; every variant but `Address` names the link's address.
#[derive(Debug, Error)]
pub enum LinkError {
    /// The address itself does not parse.
    #[error(transparent)]
    Address(#[from] AddressError),
    /// A `udp://` host that does not resolve, or a socket that cannot be made, bound, joined
    /// to its group or set for broadcast.
    #[error("link {addr}: cannot resolve or bind: {error}")]
    Udp {
        /// The link's address, as printed.
        addr: String,
        /// The resolver's or the socket call's error.
        error: std::io::Error,
    },
    /// A `tcp://`, `tcp-server://` or `gpsd://` host that does not resolve, or a server
    /// address that cannot be listened on. (A client's failed connection is no error: it
    /// retries in the background.)
    #[error("link {addr}: cannot resolve or listen: {error}")]
    Tcp {
        /// The link's address, as printed.
        addr: String,
        /// The resolver's or the listener's error.
        error: std::io::Error,
    },
    /// A serial device that cannot be opened (missing, busy, not a tty, no permission).
    #[error("link {addr}: cannot open the serial device: {error}")]
    Serial {
        /// The link's address, as printed.
        addr: String,
        /// The serial port library's error.
        error: tokio_serial::Error,
    },
    /// A log file that cannot be opened for replay or created for writing.
    #[error("link {addr}: {error}")]
    File {
        /// The link's address, as printed.
        addr: String,
        /// The file system's error.
        error: std::io::Error,
    },
    /// A scheme opened the way it cannot work, e.g. `gpsd://` for sending.
    #[error("link {addr}: {what}")]
    Unsupported {
        /// The link's address, as printed.
        addr: String,
        /// Why the scheme cannot be opened this way.
        what: &'static str,
    },
}

/// Which way a link faces.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// The process reads from the link: UDP binds (or joins), a TCP server accepts writers,
    /// a file is replayed.
    Receive,
    /// The process writes to the link: UDP sends to the address, a TCP server accepts
    /// readers, a file is created.
    Send,
}

/// Background tasks, stopped when the link is dropped.
#[derive(Default)]
pub struct Tasks(Vec<JoinHandle<()>>);

impl Drop for Tasks {
    fn drop(&mut self) {
        for t in &self.0 {
            t.abort();
        }
    }
}

type Chunk = Arc<[u8]>;

/// Bytes from a background reader, with the log's clock at them when a replay read them.
pub struct Received {
    bytes: Vec<u8>,
    log_s: Option<f64>,
}

/// Where the bytes of an [`Link::Outgoing`] go.
pub enum Sink {
    /// A TCP client's connection task.
    Connection(mpsc::Sender<Chunk>),
    /// A TCP server's readers (and the last word of its connection log, said when dropped).
    Readers(Arc<Mutex<Readers>>, UnsaidOnDrop),
    /// A log file.
    File(std::fs::File),
}

/// An open link.
pub enum Link {
    /// A UDP socket, read and written directly: one `send` is one datagram.
    Udp {
        /// The bound socket.
        socket: UdpSocket,
        /// Sending: where every datagram goes; `None` for a receiving link, which answers
        /// `last_sender` instead.
        peer: Option<SocketAddr>,
        /// The only sender accepted (`?from=`).
        from: Option<SocketAddr>,
        /// Datagrams from anyone else, dropped.
        foreign: u64,
        /// Who sent the last datagram taken: where a receiving link's replies go (the
        /// ADAM-4024 modules answer the host that wrote).
        last_sender: Option<SocketAddr>,
        /// A receiving link without `from`: its senders told apart (two at once are warned
        /// of, and counted).
        writers: WriterWatch,
        /// The link's clock, for `writers`.
        clock: Clock,
        /// The link's name for logs (its address as printed).
        name: String,
    },
    /// A serial device or pty, read and written directly.
    Serial {
        /// The open port.
        port: SerialStream,
        /// The link's name for logs (its address as printed).
        name: String,
    },
    /// Whole lines from a live TCP input's tasks (a `tcp://` or `gpsd://` client, a
    /// `tcp-server://`'s writers), at most two epochs behind.
    Live {
        /// What the tasks share with the link: the queue, the writers, the counters.
        input: Arc<LiveInput>,
        /// The reading or accepting tasks, stopped when the link is dropped.
        tasks: Tasks,
        /// A server's: the last word of its connection log, said when the link is dropped.
        unsaid: Option<UnsaidOnDrop>,
    },
    /// Bytes from a background task (a replayed file).
    Incoming {
        /// Chunks from the tasks, or the error that ended them; closed when the source has
        /// ended (`recv` then returns 0).
        rx: mpsc::Receiver<std::io::Result<Received>>,
        /// The chunk being handed out, when a caller's buffer was smaller than it.
        pending: Vec<u8>,
        /// How much of `pending` has been handed out, bytes.
        at: usize,
        /// The log's clock at `pending`, for a replayed file (see [`Link::log_time_s`]).
        pending_log_s: Option<f64>,
        /// Whether the source is a replayed file.
        replays: bool,
        /// The link's name for logs (its address as printed).
        name: String,
        /// The reading tasks, stopped when the link is dropped.
        tasks: Tasks,
    },
    /// TCP both ways, bytes as they came, answered on their connection (Modbus TCP; see
    /// [`Link::open_duplex`]).
    Duplex(Box<crate::duplex::Duplex>),
    /// Bytes to background writers or a file.
    Outgoing {
        /// Where sent bytes go.
        sink: Sink,
        /// The link's name for logs (its address as printed).
        name: String,
        /// Chunks not delivered (no connection, a full queue), for the logs.
        dropped: u64,
        /// The writing or accepting tasks, stopped when the link is dropped.
        tasks: Tasks,
    },
}

async fn resolve(host: &str, port: u16) -> std::io::Result<SocketAddr> {
    tokio::net::lookup_host((host, port))
        .await?
        .next()
        .ok_or_else(|| std::io::Error::other("the name has no address"))
}

/// A UDP socket for the role: multicast groups joined (on `iface`), broadcast allowed on
/// sending sockets, several listeners sharing a broadcast or multicast port.
fn udp_socket(
    target: SocketAddr,
    iface: Option<IpAddr>,
    bind: Option<SocketAddr>,
    role: Role,
) -> std::io::Result<UdpSocket> {
    use socket2::{Domain, Protocol, Socket, Type};
    let domain = if target.is_ipv4() {
        Domain::IPV4
    } else {
        Domain::IPV6
    };
    let s = Socket::new(domain, Type::DGRAM, Some(Protocol::UDP))?;
    let ip = target.ip();
    let shared = ip.is_multicast() || ip == IpAddr::V4(Ipv4Addr::BROADCAST);
    match role {
        Role::Receive => {
            let bind = if shared {
                s.set_reuse_address(true)?;
                let any: IpAddr = if target.is_ipv4() {
                    Ipv4Addr::UNSPECIFIED.into()
                } else {
                    Ipv6Addr::UNSPECIFIED.into()
                };
                SocketAddr::new(any, target.port())
            } else {
                target
            };
            s.bind(&bind.into())?;
            match (ip, iface) {
                (IpAddr::V4(g), i) if g.is_multicast() => {
                    let i = match i {
                        Some(IpAddr::V4(i)) => i,
                        _ => Ipv4Addr::UNSPECIFIED,
                    };
                    s.join_multicast_v4(&g, &i)?;
                }
                (IpAddr::V6(g), _) if g.is_multicast() => s.join_multicast_v6(&g, 0)?,
                _ => {}
            }
        }
        Role::Send => {
            let any: SocketAddr = if target.is_ipv4() {
                (Ipv4Addr::UNSPECIFIED, 0).into()
            } else {
                (Ipv6Addr::UNSPECIFIED, 0).into()
            };
            s.bind(&bind.unwrap_or(any).into())?;
            if target.is_ipv4() {
                s.set_broadcast(true)?;
            }
            if let (IpAddr::V4(g), Some(IpAddr::V4(i))) = (ip, iface)
                && g.is_multicast()
            {
                s.set_multicast_if_v4(&i)?;
            }
        }
    }
    s.set_nonblocking(true)?;
    UdpSocket::from_std(s.into())
}

fn incoming(
    name: String,
    replays: bool,
) -> (
    mpsc::Sender<std::io::Result<Received>>,
    impl FnOnce(Tasks) -> Link,
) {
    let (tx, rx) = mpsc::channel(READER_QUEUE_CHUNKS);
    (tx, move |tasks| Link::Incoming {
        rx,
        pending: Vec::new(),
        at: 0,
        pending_log_s: None,
        replays,
        name,
        tasks,
    })
}

/// What a replay reads: a file opened, or a FIFO to open once a writer does.
enum ReplaySource {
    Open(tokio::fs::File),
    Fifo(std::path::PathBuf),
}

/// Read without a line end, bytes, before a replay says its source is not a log: 1 MiB, 250
/// times the longest line a replay keeps.
const NO_LINES_WARNING_BYTES: usize = 1 << 20;

/// Sends `batch` (if any) when `due_s` after `start` comes, with the log's clock `log_s` at
/// it; false once the reader is gone.
async fn send_when_due(
    tx: &mpsc::Sender<std::io::Result<Received>>,
    start: tokio::time::Instant,
    at: LineTime,
    batch: &mut Vec<u8>,
) -> bool {
    if batch.is_empty() {
        return true;
    }
    // The address bounds the rate, so a due time is at most a log's span over a thousandth;
    // one past any clock is sent at once rather than panicking a task.
    if let Some(due) = Duration::try_from_secs_f64(at.due_s)
        .ok()
        .and_then(|d| start.checked_add(d))
    {
        tokio::time::sleep_until(due).await;
    }
    let chunk = Received {
        bytes: std::mem::take(batch),
        log_s: Some(at.log_s),
    };
    tx.send(Ok(chunk)).await.is_ok()
}

/// Replays a log at its own pace ([`LogReplay`]), then ends. Lines go out in chunks of one
/// log time each (an epoch's sentences together, even at rate 0), so the reader can judge
/// every fix by the log's clock ([`Link::log_time_s`]).
// A replay is paced on the monotonic clock: the log's own timing, in real time.
#[allow(clippy::disallowed_methods)]
async fn replay_file(
    source: ReplaySource,
    rate: f64,
    name: String,
    tx: mpsc::Sender<std::io::Result<Received>>,
) {
    let mut file = match source {
        ReplaySource::Open(f) => f,
        ReplaySource::Fifo(path) => {
            tracing::info!("{name}: a FIFO; replaying once a writer opens it");
            match tokio::fs::File::open(&path).await {
                Ok(f) => f,
                Err(e) => {
                    let _ = tx.send(Err(e)).await;
                    return;
                }
            }
        }
    };
    let mut replay = LogReplay::new(rate);
    // Bytes read since the last complete line: a source that never yields one (/dev/zero, a
    // binary file) is said once, not read in silence for ever.
    let (mut since_line, mut said_no_lines) = (0usize, false);
    let start = tokio::time::Instant::now();
    let mut buf = vec![0u8; 64 * 1024];
    // The lines of one read, end to end, and where each ends and when it is.
    let (mut text, mut ends) = (Vec::new(), Vec::<(usize, LineTime)>::new());
    // Lines of the same time go out as one chunk.
    let mut batch: Vec<u8> = Vec::new();
    let mut batch_at = LineTime {
        due_s: 0.0,
        log_s: 0.0,
    };
    loop {
        let n = match file.read(&mut buf).await {
            Ok(n) => n,
            Err(e) => {
                let _ = tx.send(Err(e)).await;
                return;
            }
        };
        let mut take = |l: &[u8], at: LineTime| {
            text.extend_from_slice(l);
            ends.push((text.len(), at));
        };
        if n == 0 {
            replay.finish(&mut take);
        } else {
            replay.push(&buf[..n], &mut take);
        }
        since_line = if ends.is_empty() { since_line + n } else { 0 };
        if since_line > NO_LINES_WARNING_BYTES && !std::mem::replace(&mut said_no_lines, true) {
            tracing::warn!(
                "{name}: {} MiB read without a single line end: not a log of NMEA sentences \
                 (a device such as /dev/zero, or a binary file)?",
                NO_LINES_WARNING_BYTES >> 20
            );
        }
        let mut from = 0;
        for &(end, at) in &ends {
            if at != batch_at && !send_when_due(&tx, start, batch_at, &mut batch).await {
                return;
            }
            batch_at = at;
            batch.extend_from_slice(&text[from..end]);
            from = end;
            if batch.len() >= READ_CHUNK && !send_when_due(&tx, start, batch_at, &mut batch).await {
                return;
            }
        }
        text.clear();
        ends.clear();
        if n == 0 {
            break;
        }
        // What this read completed goes out now, not with the next read's first line: a FIFO
        // fed live would otherwise hand every epoch over one epoch late.
        if !send_when_due(&tx, start, batch_at, &mut batch).await {
            return;
        }
    }
    let _ = send_when_due(&tx, start, batch_at, &mut batch).await;
    let s = replay.stats;
    tracing::info!(
        lines = s.lines,
        timed = s.timed,
        comments = s.comments,
        overlong = s.overlong,
        jumps = s.jumps,
        "{name}: end of the log"
    );
}

impl Link {
    /// Opens `addr` facing `role`. UDP, serial and a file to write are ready on return; the
    /// other schemes start background tasks (connecting, accepting, replaying) that the link
    /// stops when dropped. A TCP client does not wait for its server: it connects, and
    /// reconnects, in the background.
    pub async fn open(addr: &LinkAddress, role: Role) -> Result<Link, LinkError> {
        let name = addr.to_string();
        let tcp_err = |error| LinkError::Tcp {
            addr: name.clone(),
            error,
        };
        match addr {
            LinkAddress::Udp {
                host,
                port,
                iface,
                bind,
                from,
            } => {
                let udp_err = |error| LinkError::Udp {
                    addr: name.clone(),
                    error,
                };
                let target = resolve(host, *port).await.map_err(udp_err)?;
                let iface = iface.as_deref().and_then(|i| i.parse().ok());
                let socket = udp_socket(target, iface, *bind, role).map_err(udp_err)?;
                let peer = (role == Role::Send).then_some(target);
                Ok(Link::Udp {
                    socket,
                    peer,
                    from: *from,
                    foreign: 0,
                    last_sender: None,
                    writers: WriterWatch::new(),
                    clock: Clock::start(),
                    name,
                })
            }
            LinkAddress::Serial { path, baud } => {
                let port = tokio_serial::new(path.to_string_lossy(), *baud)
                    .open_native_async()
                    .map_err(|error| LinkError::Serial {
                        addr: name.clone(),
                        error,
                    })?;
                Ok(Link::Serial { port, name })
            }
            LinkAddress::Tcp { host, port } => {
                let target = resolve(host, *port).await.map_err(tcp_err)?;
                Ok(match role {
                    Role::Receive => {
                        let input = LiveInput::new(name);
                        let task = tokio::spawn(crate::tcp::read_reconnecting(
                            target,
                            None,
                            input.clone(),
                        ));
                        Link::Live {
                            input,
                            tasks: Tasks(vec![task]),
                            unsaid: None,
                        }
                    }
                    Role::Send => {
                        let (tx, rx) = mpsc::channel(WRITER_QUEUE_CHUNKS);
                        let task =
                            tokio::spawn(crate::tcp::write_reconnecting(target, name.clone(), rx));
                        Link::Outgoing {
                            sink: Sink::Connection(tx),
                            name,
                            dropped: 0,
                            tasks: Tasks(vec![task]),
                        }
                    }
                })
            }
            LinkAddress::TcpServer { host, port } => {
                let at = resolve(host, *port).await.map_err(tcp_err)?;
                let listener = TcpListener::bind(at).await.map_err(tcp_err)?;
                Ok(match role {
                    Role::Receive => {
                        let input = LiveInput::new(name);
                        let task =
                            tokio::spawn(crate::tcp::accept_writers(listener, input.clone()));
                        Link::Live {
                            unsaid: Some(UnsaidOnDrop::input(&input)),
                            input,
                            tasks: Tasks(vec![task]),
                        }
                    }
                    Role::Send => {
                        let readers = Arc::new(Mutex::new(Readers::default()));
                        let clock = Clock::start();
                        let task = tokio::spawn(crate::tcp::accept_readers(
                            listener,
                            name.clone(),
                            readers.clone(),
                            clock,
                        ));
                        let unsaid = UnsaidOnDrop::readers(name.clone(), &readers, clock);
                        Link::Outgoing {
                            sink: Sink::Readers(readers, unsaid),
                            name,
                            dropped: 0,
                            tasks: Tasks(vec![task]),
                        }
                    }
                })
            }
            LinkAddress::Gpsd {
                host,
                port,
                nmea,
                device,
            } => {
                if role == Role::Send {
                    return Err(LinkError::Unsupported {
                        addr: name,
                        what: "gpsd:// is a source; nothing can be sent to it",
                    });
                }
                let target = resolve(host, *port).await.map_err(tcp_err)?;
                let hello = protocol::gpsd::watch_command(*nmea, device.as_deref());
                let input = LiveInput::new(name);
                let task = tokio::spawn(crate::tcp::read_reconnecting(
                    target,
                    Some(hello),
                    input.clone(),
                ));
                Ok(Link::Live {
                    input,
                    tasks: Tasks(vec![task]),
                    unsaid: None,
                })
            }
            LinkAddress::File { path, rate } => {
                let file_err = |error| LinkError::File {
                    addr: name.clone(),
                    error,
                };
                match role {
                    Role::Receive => {
                        // A FIFO's open waits for its writer: opened by the replay's task, so
                        // the program is ready (and says so) before anyone writes. Anything
                        // else is opened here, so a missing file is an error at start.
                        let meta = std::fs::metadata(path).map_err(file_err)?;
                        let source = if std::os::unix::fs::FileTypeExt::is_fifo(&meta.file_type()) {
                            ReplaySource::Fifo(path.clone())
                        } else {
                            let file = tokio::fs::File::open(path).await.map_err(file_err)?;
                            ReplaySource::Open(file)
                        };
                        let (tx, link) = incoming(name.clone(), true);
                        Ok(link(Tasks(vec![tokio::spawn(replay_file(
                            source, *rate, name, tx,
                        ))])))
                    }
                    Role::Send => {
                        let file = std::fs::File::create(path).map_err(file_err)?;
                        Ok(Link::Outgoing {
                            sink: Sink::File(file),
                            name,
                            dropped: 0,
                            tasks: Tasks::default(),
                        })
                    }
                }
            }
        }
    }

    /// Opens `addr` for a request-response protocol (Modbus): `tcp://` connects and
    /// `tcp-server://` listens with [`crate::duplex::Duplex`] (bytes both ways, as they came,
    /// each answer on its request's connection); any other address as [`Link::open`] with
    /// `role` (a serial line is both ways already; UDP answers its last sender).
    pub async fn open_duplex(addr: &LinkAddress, role: Role) -> Result<Link, LinkError> {
        let name = addr.to_string();
        let tcp_err = |error| LinkError::Tcp {
            addr: name.clone(),
            error,
        };
        match addr {
            LinkAddress::Tcp { host, port } => {
                let target = resolve(host, *port).await.map_err(tcp_err)?;
                Ok(Link::Duplex(Box::new(crate::duplex::Duplex::client(
                    target, name,
                ))))
            }
            LinkAddress::TcpServer { host, port } => {
                let at = resolve(host, *port).await.map_err(tcp_err)?;
                let listener = TcpListener::bind(at).await.map_err(tcp_err)?;
                Ok(Link::Duplex(Box::new(crate::duplex::Duplex::server(
                    listener, name,
                ))))
            }
            _ => Link::open(addr, role).await,
        }
    }

    /// Which connection the bytes `recv` returned last came on: a duplex server's client (see
    /// [`Link::open_duplex`]); 0 for every other link, which has one peer.
    pub fn last_peer(&self) -> u64 {
        match self {
            Link::Duplex(d) => d.last_peer(),
            _ => 0,
        }
    }

    /// Wraps an open UDP socket: sending to `peer`, or (without one) receiving from anyone.
    pub fn udp(socket: UdpSocket, peer: Option<SocketAddr>, name: impl Into<String>) -> Link {
        Link::Udp {
            socket,
            peer,
            from: None,
            foreign: 0,
            last_sender: None,
            writers: WriterWatch::new(),
            clock: Clock::start(),
            name: name.into(),
        }
    }

    /// Datagrams dropped for coming from a sender other than `?from=`.
    pub fn foreign(&self) -> u64 {
        self.counters().foreign
    }

    /// Episodes of a second writer sending while another was live: a `tcp-server://` input's
    /// connections, a receiving `udp://` link's senders (without `?from=`).
    pub fn second_writers(&self) -> u64 {
        self.counters().second_writers
    }

    /// What the link counted of its traffic and its peers (zeros where a scheme counts none).
    pub fn counters(&self) -> LinkCounters {
        match self {
            Link::Udp {
                foreign, writers, ..
            } => LinkCounters {
                foreign: *foreign,
                second_writers: writers.episodes,
                ..Default::default()
            },
            Link::Live { input, .. } => input.counters(),
            Link::Outgoing {
                sink: Sink::Readers(r, _),
                ..
            } => r
                .lock()
                .map_or_else(|e| e.into_inner().counters(), |r| r.counters()),
            _ => LinkCounters::default(),
        }
    }

    /// Wraps an already open serial stream (e.g. one end of a pty pair).
    pub fn from_serial(port: SerialStream, name: impl Into<String>) -> Link {
        Link::Serial {
            port,
            name: name.into(),
        }
    }

    /// The link's name for logs and errors: its address as printed, or the name it was wrapped
    /// with.
    pub fn name(&self) -> &str {
        match self {
            Link::Udp { name, .. }
            | Link::Serial { name, .. }
            | Link::Incoming { name, .. }
            | Link::Outgoing { name, .. } => name,
            Link::Live { input, .. } => input.name(),
            Link::Duplex(d) => d.name(),
        }
    }

    /// Whether each `send` is one datagram (so a reader sees message boundaries).
    pub fn is_datagram(&self) -> bool {
        matches!(self, Link::Udp { .. })
    }

    /// The local address of a UDP link (to learn an ephemeral port).
    pub fn local_addr(&self) -> Option<SocketAddr> {
        match self {
            Link::Udp { socket, .. } => socket.local_addr().ok(),
            _ => None,
        }
    }

    /// How many TCP readers a sending `tcp-server://` link has now.
    pub fn readers(&self) -> usize {
        match self {
            Link::Outgoing {
                sink: Sink::Readers(r, _),
                ..
            } => r.lock().map_or_else(|e| e.into_inner().len(), |r| r.len()),
            _ => 0,
        }
    }

    /// For a replayed file (`file://…` read), the log's clock at the bytes `recv` returned
    /// last: the receivers' time elapsed since the log's first timed sentence, s, gaps counted
    /// (see [`crate::replay::LineTime::log_s`]); None for every other link, and before the
    /// first bytes.
    pub fn log_time_s(&self) -> Option<f64> {
        match self {
            Link::Incoming { pending_log_s, .. } => *pending_log_s,
            _ => None,
        }
    }

    /// Whether this link replays a log (its bytes carry [`Self::log_time_s`]).
    pub fn is_replay(&self) -> bool {
        matches!(self, Link::Incoming { replays: true, .. })
    }

    /// Receives the next chunk of bytes (one datagram, or what a stream has). Returns 0 only
    /// when the source has ended for good: a serial stream's end, a replayed file's end.
    pub async fn recv(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        match self {
            // An empty datagram is legal and carries nothing: it is skipped, not taken for
            // the end of the link (0 means the end to every caller; anyone could send one).
            Link::Udp {
                socket,
                from: None,
                last_sender,
                writers,
                clock,
                name,
                ..
            } => loop {
                let (n, sender) = socket.recv_from(buf).await?;
                if n > 0 {
                    if let Some(w) = writers.on_data(sender, clock.now()) {
                        tracing::warn!(
                            "{name}: a second sender: {} sends while {} is live (it sent {:.1} s \
                             ago); the datagrams of both are taken. Add ?from=IP:PORT naming the \
                             receiver's address to take it alone (counted as second_writers)",
                            w.second,
                            w.live,
                            w.live_sent_ago.as_secs_f64()
                        );
                    }
                    *last_sender = Some(sender);
                    return Ok(n);
                }
            },
            Link::Udp {
                socket,
                from: Some(from),
                foreign,
                last_sender,
                name,
                ..
            } => loop {
                let (n, sender) = socket.recv_from(buf).await?;
                if sender == *from {
                    if n > 0 {
                        *last_sender = Some(sender);
                        return Ok(n);
                    }
                    continue;
                }
                *foreign += 1;
                if foreign.is_power_of_two() {
                    tracing::warn!(
                        "{name}: {foreign} datagram(s) from {sender}, not {from}: dropped"
                    );
                }
            },
            Link::Serial { port, .. } => port.read(buf).await,
            Link::Live { input, .. } => Ok(input.recv(buf).await),
            Link::Duplex(d) => d.recv(buf).await,
            Link::Incoming {
                rx,
                pending,
                at,
                pending_log_s,
                ..
            } => {
                if *at >= pending.len() {
                    match rx.recv().await {
                        None => return Ok(0),
                        Some(Err(e)) => return Err(e),
                        Some(Ok(chunk)) => {
                            *pending = chunk.bytes;
                            *pending_log_s = chunk.log_s;
                            *at = 0;
                        }
                    }
                }
                let n = (pending.len() - *at).min(buf.len());
                buf[..n].copy_from_slice(&pending[*at..*at + n]);
                *at += n;
                Ok(n)
            }
            Link::Outgoing { name, .. } => {
                let name = name.clone();
                std::future::pending::<()>().await;
                Err(std::io::Error::other(format!("link {name} only sends")))
            }
        }
    }

    /// A datagram already waiting in a UDP link's socket, taken without waiting: `Ok(None)`
    /// when none is (and always for the other kinds of link, whose bytes come as `recv` gives
    /// them). The socket itself is asked (a duplicate of its descriptor, read non-blocking),
    /// not tokio's readiness, which learns of a datagram only when the runtime next polls the
    /// kernel: a shell that must take every datagram sent before the one it is handling (the
    /// sensor suite's, before the primary's fix of their epoch) reads them here. Datagrams from
    /// a sender other than `?from=` are dropped and counted, as by `recv`.
    pub fn try_recv(&mut self, buf: &mut [u8]) -> std::io::Result<Option<usize>> {
        let Link::Udp {
            socket,
            from,
            foreign,
            last_sender,
            ..
        } = self
        else {
            return Ok(None);
        };
        use std::os::fd::AsFd as _;
        // The duplicate shares the socket's open file and its O_NONBLOCK: a real recvfrom that
        // answers WouldBlock when nothing waits.
        let dup = std::net::UdpSocket::from(socket.as_fd().try_clone_to_owned()?);
        loop {
            match dup.recv_from(buf) {
                Ok((0, _)) => continue,
                Ok((n, sender)) => {
                    if from.is_some_and(|f| f != sender) {
                        *foreign += 1;
                        continue;
                    }
                    *last_sender = Some(sender);
                    return Ok(Some(n));
                }
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => return Ok(None),
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                Err(e) => return Err(e),
            }
        }
    }

    /// Sends bytes: one datagram to the peer, written whole to a serial port or a file, or
    /// queued for the background writers (never waiting for a slow or absent reader).
    pub async fn send(&mut self, bytes: &[u8]) -> std::io::Result<()> {
        match self {
            Link::Udp {
                socket,
                peer: Some(p),
                ..
            } => socket.send_to(bytes, *p).await.map(|_| ()),
            // A receiving link answers whoever wrote last (the ADAM-4024 modules' replies).
            Link::Udp {
                socket,
                peer: None,
                last_sender: Some(to),
                ..
            } => socket.send_to(bytes, *to).await.map(|_| ()),
            Link::Udp {
                peer: None, name, ..
            } => Err(std::io::Error::other(format!(
                "link {name} was opened for receiving and nobody has written to it yet"
            ))),
            Link::Serial { port, .. } => port.write_all(bytes).await,
            Link::Duplex(d) => {
                d.send(bytes);
                Ok(())
            }
            Link::Incoming { name, .. } => Err(std::io::Error::other(format!(
                "link {name} was opened for receiving"
            ))),
            Link::Live { input, .. } => Err(std::io::Error::other(format!(
                "link {} was opened for receiving",
                input.name()
            ))),
            Link::Outgoing {
                sink,
                name,
                dropped,
                ..
            } => {
                use std::io::Write;
                match sink {
                    Sink::File(f) => f.write_all(bytes),
                    Sink::Connection(tx) => {
                        if tx.try_send(bytes.into()).is_err() {
                            *dropped += 1;
                            if *dropped == 1 {
                                tracing::warn!(
                                    "{name}: the connection is not keeping up; dropping what it cannot take"
                                );
                            }
                        }
                        Ok(())
                    }
                    Sink::Readers(readers, _) => {
                        let chunk: Chunk = bytes.into();
                        readers
                            .lock()
                            .unwrap_or_else(|e| e.into_inner())
                            .send(name, &chunk);
                        Ok(())
                    }
                }
            }
        }
    }
}

/// Waits until one of `links` has bytes: returns its index and what its [`Link::recv`] gave,
/// into `bufs[index]` (one buffer a link). Never resolves when `links` is empty. Cancel-safe as
/// `recv` is: the links not chosen keep what they have.
pub async fn recv_any(links: &mut [Link], bufs: &mut [Vec<u8>]) -> (usize, std::io::Result<usize>) {
    let mut waits: Vec<_> = links
        .iter_mut()
        .zip(bufs.iter_mut())
        .map(|(l, b)| Box::pin(l.recv(b)))
        .collect();
    if waits.is_empty() {
        std::future::pending::<()>().await;
    }
    std::future::poll_fn(|cx| {
        for (i, w) in waits.iter_mut().enumerate() {
            if let std::task::Poll::Ready(r) = w.as_mut().poll(cx) {
                return std::task::Poll::Ready((i, r));
            }
        }
        std::task::Poll::Pending
    })
    .await
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn try_recv_takes_a_waiting_datagram_at_once_and_nothing_else() {
        let rx = UdpSocket::bind("127.0.0.1:0").await.unwrap();
        let at = rx.local_addr().unwrap();
        let mut link = Link::udp(rx, None, "rx");
        let tx = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        let mut buf = [0u8; 64];
        assert_eq!(link.try_recv(&mut buf).unwrap(), None, "nothing sent yet");
        // Loopback delivers before send returns: the datagram is there, though tokio's
        // readiness has not been polled since.
        tx.send_to(b"one", at).unwrap();
        tx.send_to(b"two", at).unwrap();
        assert_eq!(link.try_recv(&mut buf).unwrap(), Some(3));
        assert_eq!(&buf[..3], b"one");
        let mut links = [link];
        let mut bufs = [vec![0u8; 64]];
        let (i, n) = recv_any(&mut links, &mut bufs).await;
        assert_eq!((i, n.unwrap()), (0, 3));
        assert_eq!(&bufs[0][..3], b"two");
        assert_eq!(links[0].try_recv(&mut buf).unwrap(), None, "both taken");
    }

    #[tokio::test]
    async fn missing_device_or_file_is_a_clear_error() {
        for a in [
            "serial:///dev/does-not-exist?baud=9600",
            "file:///does/not/exist.nmea",
        ] {
            let addr: LinkAddress = a.parse().unwrap();
            let e = Link::open(&addr, Role::Receive)
                .await
                .err()
                .unwrap()
                .to_string();
            assert!(e.contains("/does"), "{e}");
        }
        let addr: LinkAddress = "gpsd://127.0.0.1".parse().unwrap();
        let e = Link::open(&addr, Role::Send)
            .await
            .err()
            .unwrap()
            .to_string();
        assert!(
            e.contains("gpsd://127.0.0.1:2947") && e.contains("source"),
            "{e}"
        );
    }
}
