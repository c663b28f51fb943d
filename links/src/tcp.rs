//! The TCP shells behind [`crate::link`]: the client that reconnects with back-off (also
//! gpsd's), the two accept loops of `tcp-server://` (writers in, readers out) with their
//! connection cap, idle rules and rate-limited logs, and what a live input's tasks share with
//! its reader. The rules themselves are [`crate::live_input`]'s, sans-IO.

use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex, Weak};
use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{Notify, mpsc};
use tokio::task::AbortHandle;

use crate::live_input::{
    Admission, ConnectionEvent, ConnectionLog, Connections, FreshQueue, IDLE_TIMEOUT, LIVE_WINDOW,
    LineCutter, LinkCounters, MAX_CONNECTIONS, READ_BYTES, WriterWatch, oldest_droppable,
};

/// First reconnection delay; doubled after each failure up to [`BACKOFF_MAX`].
pub const BACKOFF_MIN: Duration = Duration::from_millis(100);
/// 5 s: a receiver or multiplexer that restarts is back within one retry of coming up, and a
/// dead one costs one connection attempt per 5 s.
pub const BACKOFF_MAX: Duration = Duration::from_secs(5);
/// A connection that lasted this long (the longest back-off, 5 s) was a working one, and the
/// back-off starts again from [`BACKOFF_MIN`] after it. One that ends sooner (a server that
/// accepts and closes at once, once met ≈ 10 times a second) keeps doubling the delay.
pub const BACKOFF_RESET_AFTER: Duration = BACKOFF_MAX;
/// Chunks queued for one TCP reader (or the TCP client's connection) before it counts as
/// slow: 256 publications, 51 s of the plant's 5 Hz epochs, after the kernel's socket buffer.
pub const WRITER_QUEUE_CHUNKS: usize = 256;
/// A reader whose queue holds this many chunks its connection has not taken (a second of the
/// plant's 5 Hz epochs, the kernel's socket buffer already full) is not reading: at the cap it
/// makes room for a newcomer.
const BEHIND_CHUNKS: usize = 5;
/// How often a server looks for idle connections and says what its logs left out: 1 s, a
/// twentieth of [`IDLE_TIMEOUT`] and a tenth of the log window.
const SERVER_TICK: Duration = Duration::from_secs(1);

/// A link's monotonic clock: the time since it was opened, what the sans-IO rules take.
#[derive(Debug, Clone, Copy)]
pub struct Clock(tokio::time::Instant);

impl Clock {
    /// A clock at 0 now.
    // The shell's clock for the links' liveness and idle rules; nothing of control reads it.
    #[allow(clippy::disallowed_methods)]
    pub fn start() -> Self {
        Self(tokio::time::Instant::now())
    }

    /// The time since [`Self::start`].
    pub fn now(&self) -> Duration {
        self.0.elapsed()
    }
}

/// When a server's link is dropped (its program ends), says what its connection log has not
/// said yet: the last window's churn is not lost with it.
pub struct UnsaidOnDrop(Option<Box<dyn FnOnce() + Send + Sync>>);

impl UnsaidOnDrop {
    /// For a receiving server's `input`.
    pub fn input(input: &Arc<LiveInput>) -> Self {
        let input = input.clone();
        Self(Some(Box::new(move || {
            let now = input.clock.now();
            let unsaid = input.lock().log.take_unsaid(now);
            tell_unsaid(&input.name, unsaid);
        })))
    }

    /// For a sending server's `readers`, opened at `clock`'s start.
    pub fn readers(name: String, readers: &Arc<Mutex<Readers>>, clock: Clock) -> Self {
        let readers = readers.clone();
        Self(Some(Box::new(move || {
            let unsaid = lock_readers(&readers).log.take_unsaid(clock.now());
            tell_unsaid(&name, unsaid);
        })))
    }
}

impl Drop for UnsaidOnDrop {
    fn drop(&mut self) {
        if let Some(say) = self.0.take() {
            say();
        }
    }
}

/// Tasks aborted when this is dropped (a server's connections, with its accept loop).
#[derive(Default)]
struct ConnectionTasks(HashMap<u64, AbortHandle>);

impl Drop for ConnectionTasks {
    fn drop(&mut self) {
        for t in self.0.values() {
            t.abort();
        }
    }
}

/// What a live input's reading tasks share with the [`crate::Link`] that hands its lines
/// out: the fresh queue, the writers seen, a server's connection table and logs, the counters.
pub struct LiveInput {
    state: Mutex<LiveState>,
    ready: Notify,
    clock: Clock,
    name: String,
}

struct LiveState {
    queue: FreshQueue,
    writers: WriterWatch,
    conns: Connections,
    log: ConnectionLog,
    counters: LinkCounters,
}

impl LiveInput {
    /// An input named `name` (its address, for logs) with nothing read yet.
    pub fn new(name: String) -> Arc<Self> {
        Arc::new(Self {
            state: Mutex::new(LiveState {
                queue: FreshQueue::new(),
                writers: WriterWatch::new(),
                conns: Connections::new(),
                log: ConnectionLog::new(),
                counters: LinkCounters::default(),
            }),
            ready: Notify::new(),
            clock: Clock::start(),
            name,
        })
    }

    /// The input's name (its address as printed).
    pub fn name(&self) -> &str {
        &self.name
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, LiveState> {
        // A task that panicked holding the lock left counters at worst: keep going.
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// What the input counted so far.
    pub fn counters(&self) -> LinkCounters {
        let s = self.lock();
        let mut c = s.counters;
        c.second_writers = s.writers.episodes;
        c.backlog_lines_dropped = s.queue.backlog.lines;
        c.backlog_bytes_dropped = s.queue.backlog.bytes;
        c
    }

    /// One read of `peer` (connection `conn` of a server): `lines`, its whole lines, queued
    /// for the reader; `partial`, bytes its cutter dropped since the last read.
    fn deliver(&self, peer: SocketAddr, conn: Option<u64>, lines: &[u8], partial: u64) {
        let now = self.clock.now();
        let name = &self.name;
        let mut s = self.lock();
        if let Some(id) = conn {
            s.conns.on_data(id, now);
        }
        s.counters.partial_bytes_dropped += partial;
        if let Some(w) = s.writers.on_data(peer, now) {
            tracing::warn!(
                "{name}: a second writer: {} sends while {} is live (it sent {:.1} s ago); the \
                 lines of both are taken, each whole. A second source, a spoofer, or the source \
                 reconnected from a new port? (counted as second_writers)",
                w.second,
                w.live,
                w.live_sent_ago.as_secs_f64()
            );
        }
        if !lines.is_empty() && s.queue.push(lines) {
            let b = s.queue.backlog;
            if b.times.is_power_of_two() {
                tracing::warn!(
                    "{name}: {} time(s) the reader was more than two epochs behind: {} older \
                     line(s) dropped so far, so it gets new fixes, not old ones",
                    b.times,
                    b.lines
                );
            }
        }
        drop(s);
        self.ready.notify_one();
    }

    /// Hands out unread bytes into `buf`, waiting for some.
    pub async fn recv(&self, buf: &mut [u8]) -> usize {
        loop {
            let n = self.lock().queue.take(buf);
            if n > 0 || buf.is_empty() {
                return n;
            }
            self.ready.notified().await;
        }
    }
}

/// Why a connection's reading ended.
enum End {
    Closed,
    Idle,
    Error(std::io::Error),
}

/// Reads one connection of `input` in whole lines until it ends, or sends nothing for
/// `idle` (a client's timeout; a server's connections are timed out by its accept loop).
async fn read_connection(
    stream: &mut TcpStream,
    peer: SocketAddr,
    conn: Option<u64>,
    input: &LiveInput,
    idle: Option<Duration>,
) -> End {
    let mut cutter = LineCutter::new();
    let mut buf = vec![0u8; READ_BYTES];
    let mut lines = Vec::new();
    let mut reported = 0;
    let mut partial = |c: &LineCutter| {
        let new = c.dropped_bytes - reported;
        reported = c.dropped_bytes;
        new
    };
    loop {
        let read = match idle {
            Some(t) => match tokio::time::timeout(t, stream.read(&mut buf)).await {
                Ok(r) => r,
                Err(_) => return End::Idle,
            },
            None => stream.read(&mut buf).await,
        };
        match read {
            Ok(0) => {
                cutter.finish();
                input.deliver(peer, conn, &[], partial(&cutter));
                return End::Closed;
            }
            Ok(n) => {
                cutter.push(&buf[..n], &mut lines);
                input.deliver(peer, conn, &lines, partial(&cutter));
                lines.clear();
            }
            Err(e) => return End::Error(e),
        }
    }
}

/// Waits `delay`, then doubles it up to [`BACKOFF_MAX`].
async fn back_off(delay: &mut Duration) {
    tokio::time::sleep(*delay).await;
    *delay = (*delay * 2).min(BACKOFF_MAX);
}

/// After a connection that began at `since`: the back-off starts again only if it lasted
/// [`BACKOFF_RESET_AFTER`].
fn after_connection(clock: &Clock, since: Duration, delay: &mut Duration) {
    if clock.now().saturating_sub(since) >= BACKOFF_RESET_AFTER {
        *delay = BACKOFF_MIN;
    }
}

/// Connects to `target` until it works, logging the first failure of each outage; the
/// back-off `delay` is the caller's to reset (see [`after_connection`]).
async fn connect(target: SocketAddr, name: &str, delay: &mut Duration) -> TcpStream {
    let mut warned = false;
    loop {
        match TcpStream::connect(target).await {
            Ok(s) => {
                let _ = s.set_nodelay(true);
                tracing::info!("{name}: connected");
                return s;
            }
            Err(e) => {
                if !warned {
                    tracing::warn!(
                        "{name}: cannot connect ({e}); retrying, at most every {} s",
                        BACKOFF_MAX.as_secs()
                    );
                    warned = true;
                }
                back_off(delay).await;
            }
        }
    }
}

/// Reads a TCP connection (re-established whenever it ends, or is silent for
/// [`IDLE_TIMEOUT`]) into `input`; `hello` is written first on each connection (gpsd's
/// `?WATCH`).
pub async fn read_reconnecting(target: SocketAddr, hello: Option<String>, input: Arc<LiveInput>) {
    let name = input.name.clone();
    let mut delay = BACKOFF_MIN;
    loop {
        let mut stream = connect(target, &name, &mut delay).await;
        let since = input.clock.now();
        {
            let mut s = input.lock();
            s.counters.connections += 1;
            s.queue.new_source();
        }
        let end = match &hello {
            Some(h) => match stream.write_all(h.as_bytes()).await {
                Ok(()) => None,
                Err(e) => Some(End::Error(e)),
            },
            None => None,
        };
        let end = match end {
            Some(e) => e,
            None => read_connection(&mut stream, target, None, &input, Some(IDLE_TIMEOUT)).await,
        };
        match end {
            End::Closed => tracing::warn!("{name}: the server closed the connection; reconnecting"),
            End::Idle => {
                input.lock().counters.connections_timed_out += 1;
                tracing::warn!(
                    "{name}: nothing received for {} s; reconnecting",
                    IDLE_TIMEOUT.as_secs()
                );
            }
            End::Error(e) => tracing::warn!("{name}: {e}; reconnecting"),
        }
        drop(stream);
        after_connection(&input.clock, since, &mut delay);
        back_off(&mut delay).await;
    }
}

/// Writes what arrives on `rx` to a TCP connection, re-established whenever it fails; what
/// arrives while there is none is dropped.
pub async fn write_reconnecting(
    target: SocketAddr,
    name: String,
    mut rx: mpsc::Receiver<Arc<[u8]>>,
) {
    let clock = Clock::start();
    let mut delay = BACKOFF_MIN;
    loop {
        let mut stream = tokio::select! {
            s = connect(target, &name, &mut delay) => s,
            // Drained while away: the chunks are stale by the time a connection exists.
            c = async { while rx.recv().await.is_some() {} } => return c,
        };
        let since = clock.now();
        loop {
            let Some(chunk) = rx.recv().await else { return };
            if let Err(e) = stream.write_all(&chunk).await {
                tracing::warn!("{name}: {e}; reconnecting");
                break;
            }
        }
        after_connection(&clock, since, &mut delay);
        back_off(&mut delay).await;
    }
}

/// The next connection; a failed accept (out of descriptors, say) is logged and retried.
async fn accept(listener: &TcpListener, name: &str) -> (TcpStream, SocketAddr) {
    loop {
        match listener.accept().await {
            Ok(c) => return c,
            Err(e) => {
                tracing::warn!("{name}: accept: {e}");
                tokio::time::sleep(BACKOFF_MIN).await;
            }
        }
    }
}

/// Says what a server's connection log left out over its last window, if anything.
fn say_unsaid(name: &str, log: &mut ConnectionLog, now: Duration) {
    tell_unsaid(name, log.summary(now));
}

fn tell_unsaid(name: &str, unsaid: Option<crate::live_input::Unsaid>) {
    if let Some(u) = unsaid {
        tracing::info!(
            "{name}: {} connection(s), {} refused at the cap of {MAX_CONNECTIONS}, and {} \
             departure(s) in the last {:.0} s, not said one by one",
            u.connections,
            u.refused,
            u.departures,
            u.window.as_secs_f64()
        );
    }
}

/// Accepts TCP writers for a receiving server into `input`: at most [`MAX_CONNECTIONS`], the
/// oldest idle one closed for a newcomer at the cap (the newcomer refused when every one is
/// live), one silent for [`IDLE_TIMEOUT`] closed; their lines queued whole.
pub async fn accept_writers(listener: TcpListener, input: Arc<LiveInput>) {
    let name = input.name.clone();
    let mut tasks = ConnectionTasks::default();
    let mut tick = tokio::time::interval(SERVER_TICK);
    loop {
        tokio::select! {
            (stream, peer) = accept(&listener, &name) => {
                tasks.0.retain(|_, t| !t.is_finished());
                let now = input.clock.now();
                let mut s = input.lock();
                match s.conns.admit(peer, now) {
                    Admission::Refuse => {
                        s.counters.connections_refused += 1;
                        if s.log.event(now, ConnectionEvent::Refused) {
                            tracing::warn!(
                                "{name}: writer {peer} refused: {MAX_CONNECTIONS} connections, \
                                 every one live (sent within {} s)",
                                LIVE_WINDOW.as_secs()
                            );
                        }
                        drop(stream);
                    }
                    Admission::Admit { id, evicted } => {
                        s.counters.connections += 1;
                        if let Some((old, old_peer)) = evicted {
                            if let Some(t) = tasks.0.remove(&old) {
                                t.abort();
                            }
                            s.writers.forget(old_peer);
                            s.counters.connections_evicted += 1;
                            if s.log.event(now, ConnectionEvent::Left) {
                                tracing::info!(
                                    "{name}: writer {old_peer} closed: idle, and the \
                                     {MAX_CONNECTIONS} connections taken"
                                );
                            }
                        }
                        if s.log.event(now, ConnectionEvent::Connected) {
                            tracing::info!("{name}: writer {peer} connected");
                        }
                        let task = tokio::spawn(serve_writer(stream, peer, id, input.clone()));
                        tasks.0.insert(id, task.abort_handle());
                    }
                }
            }
            _ = tick.tick() => {
                let now = input.clock.now();
                let mut s = input.lock();
                for (id, peer) in s.conns.take_timed_out(now) {
                    if let Some(t) = tasks.0.remove(&id) {
                        t.abort();
                    }
                    s.writers.forget(peer);
                    s.counters.connections_timed_out += 1;
                    if s.log.event(now, ConnectionEvent::Left) {
                        tracing::info!(
                            "{name}: writer {peer} closed: nothing sent for {} s",
                            IDLE_TIMEOUT.as_secs()
                        );
                    }
                }
                say_unsaid(&name, &mut s.log, now);
            }
        }
    }
}

/// One writer of a receiving server, until it leaves (its accept loop closes it when idle).
async fn serve_writer(mut stream: TcpStream, peer: SocketAddr, id: u64, input: Arc<LiveInput>) {
    let end = read_connection(&mut stream, peer, Some(id), &input, None).await;
    drop(stream);
    let now = input.clock.now();
    let mut s = input.lock();
    s.conns.remove(id);
    s.writers.forget(peer);
    if s.log.event(now, ConnectionEvent::Left) {
        let name = &input.name;
        match end {
            End::Error(e) => tracing::info!("{name}: writer {peer} left ({e})"),
            End::Closed | End::Idle => tracing::info!("{name}: writer {peer} left"),
        }
    }
}

/// A sending server's readers, their logs and counters.
#[derive(Default)]
pub struct Readers {
    readers: Vec<Reader>,
    next_id: u64,
    log: ConnectionLog,
    counters: LinkCounters,
}

/// One connected reader of a sending `tcp-server://` link: its address and its queue, which
/// a writer task drains into its connection (stopped when this is dropped).
pub struct Reader {
    id: u64,
    peer: SocketAddr,
    since: Duration,
    tx: mpsc::Sender<Arc<[u8]>>,
    task: AbortHandle,
}

impl Drop for Reader {
    fn drop(&mut self) {
        self.task.abort();
    }
}

impl Reader {
    /// Whether its connection has stopped taking the stream (see [`BEHIND_CHUNKS`]).
    fn behind(&self) -> bool {
        self.tx.max_capacity() - self.tx.capacity() >= BEHIND_CHUNKS
    }
}

impl Readers {
    /// Readers connected now.
    pub fn len(&self) -> usize {
        self.readers.len()
    }

    /// Whether none is.
    pub fn is_empty(&self) -> bool {
        self.readers.is_empty()
    }

    /// What the server counted.
    pub fn counters(&self) -> LinkCounters {
        self.counters
    }

    /// Queues `chunk` for every reader, never waiting; a reader [`WRITER_QUEUE_CHUNKS`]
    /// behind is dropped.
    pub fn send(&mut self, name: &str, chunk: &Arc<[u8]>) {
        self.readers
            .retain(|reader| match reader.tx.try_send(chunk.clone()) {
                Ok(()) => true,
                Err(mpsc::error::TrySendError::Full(_)) => {
                    tracing::warn!(
                        "{name}: reader {} is too slow ({} chunks behind): dropped",
                        reader.peer,
                        WRITER_QUEUE_CHUNKS
                    );
                    false
                }
                Err(mpsc::error::TrySendError::Closed(_)) => false,
            });
    }
}

fn lock_readers(r: &Mutex<Readers>) -> std::sync::MutexGuard<'_, Readers> {
    r.lock().unwrap_or_else(|e| e.into_inner())
}

/// Accepts TCP readers for a sending server; each gets a writer task with its own queue. At
/// [`MAX_CONNECTIONS`] the oldest reader that is not reading makes room for a newcomer; when
/// every one is reading, the newcomer is refused.
pub async fn accept_readers(
    listener: TcpListener,
    name: String,
    readers: Arc<Mutex<Readers>>,
    clock: Clock,
) {
    let mut tick = tokio::time::interval(SERVER_TICK);
    loop {
        tokio::select! {
            (stream, peer) = accept(&listener, &name) => {
                let now = clock.now();
                let mut r = lock_readers(&readers);
                if r.readers.len() >= MAX_CONNECTIONS {
                    match oldest_droppable(r.readers.iter().map(|x| (x.since, x.behind()))) {
                        Some(i) => {
                            let old = r.readers.swap_remove(i);
                            r.counters.connections_evicted += 1;
                            if r.log.event(now, ConnectionEvent::Left) {
                                tracing::info!(
                                    "{name}: reader {} closed: not reading, and the \
                                     {MAX_CONNECTIONS} connections taken",
                                    old.peer
                                );
                            }
                        }
                        None => {
                            r.counters.connections_refused += 1;
                            if r.log.event(now, ConnectionEvent::Refused) {
                                tracing::warn!(
                                    "{name}: reader {peer} refused: {MAX_CONNECTIONS} readers, \
                                     every one reading"
                                );
                            }
                            continue;
                        }
                    }
                }
                let _ = stream.set_nodelay(true);
                r.counters.connections += 1;
                if r.log.event(now, ConnectionEvent::Connected) {
                    tracing::info!("{name}: reader {peer} connected");
                }
                let (tx, rx) = mpsc::channel::<Arc<[u8]>>(WRITER_QUEUE_CHUNKS);
                let id = r.next_id;
                r.next_id += 1;
                let task = tokio::spawn(feed_reader(
                    stream,
                    peer,
                    id,
                    rx,
                    Arc::downgrade(&readers),
                    name.clone(),
                    clock,
                ));
                r.readers.push(Reader { id, peer, since: now, tx, task: task.abort_handle() });
            }
            _ = tick.tick() => say_unsaid(&name, &mut lock_readers(&readers).log, clock.now()),
        }
    }
}

/// Drains one reader's queue into its connection until it leaves (a reader sends nothing, so
/// a read that ends is its departure, noticed at once: its descriptor is not held until the
/// next write fails).
async fn feed_reader(
    mut stream: TcpStream,
    peer: SocketAddr,
    id: u64,
    mut rx: mpsc::Receiver<Arc<[u8]>>,
    readers: Weak<Mutex<Readers>>,
    name: String,
    clock: Clock,
) {
    let mut scratch = [0u8; 512];
    let why = loop {
        tokio::select! {
            chunk = rx.recv() => match chunk {
                Some(c) => {
                    if let Err(e) = stream.write_all(&c).await {
                        break Some(e);
                    }
                }
                None => return,
            },
            r = stream.read(&mut scratch) => match r {
                Ok(0) => break None,
                Ok(_) => {}
                Err(e) => break Some(e),
            },
        }
    };
    drop(stream);
    if let Some(readers) = readers.upgrade() {
        let mut r = lock_readers(&readers);
        let gone = r
            .readers
            .iter()
            .position(|x| x.id == id)
            .map(|i| r.readers.swap_remove(i));
        if r.log.event(clock.now(), ConnectionEvent::Left) {
            match why {
                Some(e) => tracing::info!("{name}: reader {peer} left ({e})"),
                None => tracing::info!("{name}: reader {peer} left"),
            }
        }
        drop(r);
        // Dropped last: its Drop aborts this task.
        drop(gone);
    }
}
