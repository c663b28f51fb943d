//! TCP both ways for request-response protocols (Modbus TCP): a server that accepts clients and
//! answers each on its own connection, and a client that connects, and reconnects with the
//! links' back-off. Unlike the line-cutting TCP inputs of [`crate::tcp`], bytes are handed
//! over as they came, each chunk tagged with its connection, so a reader keeps one parser per
//! client and its answer goes back on the connection the request came on.

use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::mpsc;
use tokio::task::{JoinHandle, JoinSet};

use crate::tcp::{BACKOFF_MAX, BACKOFF_MIN};

/// Clients a server holds at once: a drive's Modbus TCP port serves a PLC and an engineering
/// tool or two (the same as `protocol::modbus::server::MAX_PEERS`); a newcomer beyond is
/// refused (closed at once) and counted.
pub const MAX_CONNECTIONS: usize = 8;
/// Chunks read and not yet taken before the readers wait (back-pressure, never growth).
const INCOMING_CHUNKS: usize = 64;
/// Chunks queued for one connection's writer; beyond, what is sent is dropped and counted.
const OUTGOING_CHUNKS: usize = 64;
const READ_CHUNK: usize = 1024;

type Writers = Arc<Mutex<HashMap<u64, mpsc::Sender<Vec<u8>>>>>;

fn lock(w: &Writers) -> std::sync::MutexGuard<'_, HashMap<u64, mpsc::Sender<Vec<u8>>>> {
    w.lock().unwrap_or_else(|e| e.into_inner())
}

/// One side of a duplex TCP link: a server's clients, or a client's connection.
pub struct Duplex {
    rx: mpsc::Receiver<(u64, Vec<u8>)>,
    writers: Writers,
    client: bool,
    last_peer: Option<u64>,
    pending: Vec<u8>,
    at: usize,
    name: String,
    /// Sends dropped: no connection to the peer, or its queue full.
    pub dropped: u64,
    /// Connections refused at [`MAX_CONNECTIONS`].
    pub refused: Arc<Mutex<u64>>,
    task: JoinHandle<()>,
}

impl Drop for Duplex {
    fn drop(&mut self) {
        self.task.abort();
    }
}

/// Reads `stream` into `tx` as connection `id` and writes what comes on `out` to it, until
/// either side ends.
async fn serve(
    stream: TcpStream,
    id: u64,
    tx: mpsc::Sender<(u64, Vec<u8>)>,
    mut out: mpsc::Receiver<Vec<u8>>,
) {
    let _ = stream.set_nodelay(true);
    let (mut r, mut w) = stream.into_split();
    let reading = async {
        let mut buf = vec![0u8; READ_CHUNK];
        loop {
            match r.read(&mut buf).await {
                Ok(0) | Err(_) => break,
                Ok(n) => {
                    if tx.send((id, buf[..n].to_vec())).await.is_err() {
                        break;
                    }
                }
            }
        }
    };
    let writing = async {
        while let Some(bytes) = out.recv().await {
            if w.write_all(&bytes).await.is_err() {
                break;
            }
        }
    };
    tokio::select! {
        _ = reading => {}
        _ = writing => {}
    }
}

impl Duplex {
    /// A server on `listener`: each client's bytes tagged with its connection's id.
    pub fn server(listener: TcpListener, name: String) -> Self {
        let (tx, rx) = mpsc::channel(INCOMING_CHUNKS);
        let writers: Writers = Arc::default();
        let refused = Arc::new(Mutex::new(0u64));
        let (w, rf, n) = (writers.clone(), refused.clone(), name.clone());
        let task = tokio::spawn(async move {
            // The connections' tasks end with the accepting one (the link dropped).
            let mut connections = JoinSet::new();
            let mut next_id = 1u64;
            loop {
                tokio::select! {
                    a = listener.accept() => {
                        let Ok((stream, peer)) = a else {
                            tokio::time::sleep(Duration::from_millis(100)).await;
                            continue;
                        };
                        let live = lock(&w).len();
                        if live >= MAX_CONNECTIONS {
                            let mut r = rf.lock().unwrap_or_else(|e| e.into_inner());
                            *r += 1;
                            if r.is_power_of_two() {
                                tracing::warn!("{n}: {peer} refused: {MAX_CONNECTIONS} clients connected already ({r} refused so far)");
                            }
                            continue;
                        }
                        let id = next_id;
                        next_id += 1;
                        let (otx, orx) = mpsc::channel(OUTGOING_CHUNKS);
                        lock(&w).insert(id, otx);
                        tracing::info!("{n}: client {peer} connected");
                        let (tx, w, n) = (tx.clone(), w.clone(), n.clone());
                        connections.spawn(async move {
                            serve(stream, id, tx, orx).await;
                            lock(&w).remove(&id);
                            tracing::info!("{n}: client {peer} left");
                        });
                    }
                    Some(_) = connections.join_next(), if !connections.is_empty() => {}
                }
            }
        });
        Self::with(rx, writers, false, name, refused, task)
    }

    /// A client of `target`, connecting in the background and again whenever the connection
    /// ends (0.1 s doubling to 5 s between attempts); what is sent while it is away is
    /// dropped (a request the server never saw times out at the protocol's level), but for
    /// what is sent before the first connection, which waits for it.
    pub fn client(target: SocketAddr, name: String) -> Self {
        let (tx, rx) = mpsc::channel(INCOMING_CHUNKS);
        let writers: Writers = Arc::default();
        // Until the first connection what is sent waits for it (at most OUTGOING_CHUNKS): a
        // client started beside its server (`hil run`) writes its first answer before it has
        // connected. Attempts are then every 20 ms (a refused loopback connect costs nothing).
        let (first_tx, first_rx) = mpsc::channel(OUTGOING_CHUNKS);
        lock(&writers).insert(1, first_tx);
        let (w, n) = (writers.clone(), name.clone());
        let task = tokio::spawn(async move {
            let mut delay = BACKOFF_MIN;
            let mut first = Some(first_rx);
            let mut id = 1u64;
            let mut warned = false;
            loop {
                match TcpStream::connect(target).await {
                    Ok(stream) => {
                        tracing::info!("{n}: connected");
                        warned = false;
                        delay = BACKOFF_MIN;
                        let orx = match first.take() {
                            Some(r) => r,
                            None => {
                                id += 1;
                                let (otx, orx) = mpsc::channel(OUTGOING_CHUNKS);
                                lock(&w).insert(id, otx);
                                orx
                            }
                        };
                        serve(stream, id, tx.clone(), orx).await;
                        lock(&w).remove(&id);
                        tracing::warn!("{n}: the connection ended; reconnecting");
                    }
                    Err(e) => {
                        if !warned && first.is_none() {
                            tracing::warn!(
                                "{n}: cannot connect ({e}); retrying, at most every {} s",
                                BACKOFF_MAX.as_secs()
                            );
                            warned = true;
                        }
                    }
                }
                if first.is_some() {
                    tokio::time::sleep(Duration::from_millis(20)).await;
                    continue;
                }
                tokio::time::sleep(delay).await;
                delay = (delay * 2).min(BACKOFF_MAX);
            }
        });
        Self::with(rx, writers, true, name, Arc::default(), task)
    }

    fn with(
        rx: mpsc::Receiver<(u64, Vec<u8>)>,
        writers: Writers,
        client: bool,
        name: String,
        refused: Arc<Mutex<u64>>,
        task: JoinHandle<()>,
    ) -> Self {
        Self {
            rx,
            writers,
            client,
            last_peer: None,
            pending: Vec::new(),
            at: 0,
            name,
            dropped: 0,
            refused,
            task,
        }
    }

    /// The link's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The connection the bytes `recv` returned last came on (what `send` answers).
    pub fn last_peer(&self) -> u64 {
        self.last_peer.unwrap_or(0)
    }

    /// Connections open now.
    pub fn connections(&self) -> usize {
        lock(&self.writers).len()
    }

    /// The next bytes from any connection, all from one; never 0 (clients come and go, the
    /// link stays).
    pub async fn recv(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        if self.at >= self.pending.len() {
            match self.rx.recv().await {
                Some((peer, bytes)) => {
                    self.last_peer = Some(peer);
                    self.pending = bytes;
                    self.at = 0;
                }
                None => {
                    return Err(std::io::Error::other(format!(
                        "{}: the link's task ended",
                        self.name
                    )));
                }
            }
        }
        let n = (self.pending.len() - self.at).min(buf.len());
        buf[..n].copy_from_slice(&self.pending[self.at..self.at + n]);
        self.at += n;
        Ok(n)
    }

    /// Sends to the connection the last bytes came on (a server), or to the server (a
    /// client); dropped and counted when there is none, or its queue is full.
    pub fn send(&mut self, bytes: &[u8]) {
        let writers = lock(&self.writers);
        let to = if self.client {
            writers.values().next()
        } else {
            self.last_peer.and_then(|p| writers.get(&p))
        };
        let sent = to.is_some_and(|tx| tx.try_send(bytes.to_vec()).is_ok());
        drop(writers);
        if !sent {
            self.dropped += 1;
            if self.dropped.is_power_of_two() {
                tracing::warn!(
                    "{}: {} write(s) dropped: no connection to send them on",
                    self.name,
                    self.dropped
                );
            }
        }
    }
}
