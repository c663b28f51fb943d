//! What a live stream input (a `tcp://` client, a `tcp-server://`'s writers, `gpsd://`) holds
//! between its connections and its reader, sans-IO (times are `Duration`s since the link was
//! opened, given by the shell): each connection's bytes cut at line ends ([`LineCutter`]), so
//! no line is ever spliced from two writers; a queue that keeps a reader that fell behind to
//! the newest two epochs, as a pty does ([`FreshQueue`]); writers told apart
//! ([`WriterWatch`]); a server's connection table with its cap and idle rules
//! ([`Connections`]); and connection logs that churn cannot flood ([`ConnectionLog`]).

use std::net::SocketAddr;
use std::time::Duration;

/// Connections a `tcp-server://` takes at once, each direction: 16. An NMEA multiplexer's or
/// a bench's real peers are a few (a receiver, a compass, a backup; OpenCPN and a logger
/// reading), so 16 leaves room for them and for stragglers not yet timed out, and keeps the
/// process far below its descriptor limit (1024 by default: 1 100 idle connections once locked
/// the real source out). At the cap a newcomer takes the place of the oldest idle connection;
/// when every one is live, the newcomer is refused (a live source is never dropped for it).
pub const MAX_CONNECTIONS: usize = 16;

/// The slowest receiver's fix interval the rig takes: 0.2 Hz (README, "Any fix rate").
pub const SLOWEST_FIX_INTERVAL: Duration = Duration::from_secs(5);

/// A writer is live while it has sent within two of the slowest receiver's fix intervals
/// (10 s): a receiver that missed one fix is still the live source, and a second writer
/// sending while it is live is a second source (or a spoofer) on the same input.
pub const LIVE_WINDOW: Duration = Duration::from_secs(2 * SLOWEST_FIX_INTERVAL.as_secs());

/// An input connection that has sent nothing for four of the slowest receiver's fix intervals
/// (20 s) is closed (a `tcp://` or `gpsd://` client reconnects): a receiver that misses a fix
/// or two is not idle; one silent that long is gone, or a half-open connection to a host that
/// rebooted (no FIN ever comes), or never was a source; the controller went to its safe state
/// long before (`fix_timeout_s`, 2 s).
pub const IDLE_TIMEOUT: Duration = Duration::from_secs(4 * SLOWEST_FIX_INTERVAL.as_secs());

/// Least a reader is let hold unread: 512 B, two epochs of the plant's GGA + RMC + HDT
/// (≈ 230 B each), the pty's own rule (the bridge's `PTY_BACKLOG_BYTES`).
pub const MIN_KEEP_BYTES: usize = 512;

/// Most a reader is let hold unread, bytes: 64 KiB, one read's worth ([`READ_BYTES`]), so a
/// flood of bytes costs a bounded queue, not memory.
pub const MAX_KEEP_BYTES: usize = 64 * 1024;

/// Bytes read from a connection at once: 64 KiB, so a backlog the kernel held while the
/// process was stopped (SIGSTOP, a paused VM) comes in one read, and is seen as one.
pub const READ_BYTES: usize = 64 * 1024;

/// Reads of a source whose sizes say what one of its epochs is ([`FreshQueue`]): the last 16
/// (three seconds at 5 Hz, sixteen epochs at any rate).
const RECENT_READS: usize = 16;

/// Reads a link takes whole before it judges a backlog: the first 4 (gpsd's greeting, a
/// multiplexer's first buffered lines), which give the sizes the judgement needs.
const LEARNING_READS: u32 = 4;

/// An unfinished line held per connection, bytes: 32 KiB, twice gpsd's longest report
/// (`protocol::gpsd::MAX_REPORT_BYTES`, 16 KiB); longer is no line, and is dropped to its end.
pub const MAX_HELD_BYTES: usize = 32 * 1024;

/// A line's end: NMEA's and gpsd's `\n` (after `\r`), the ADAM-4024 modules' `\r`, a COBS
/// command frame's 0x00.
fn ends_line(b: u8) -> bool {
    matches!(b, b'\n' | b'\r' | 0)
}

/// Lines (records) in `bytes`: each run of line ends counts once (`\r\n` is one end).
fn count_lines(bytes: &[u8]) -> u64 {
    let mut n = 0;
    let mut prev_end = true;
    for &b in bytes {
        let end = ends_line(b);
        if end && !prev_end {
            n += 1;
        }
        prev_end = end;
    }
    n
}

/// One connection's bytes, passed on in whole lines only: what follows the last line end of a
/// read waits for the rest of its line, so the lines of two writers interleave but are never
/// spliced. An unfinished line longer than [`MAX_HELD_BYTES`] is dropped to its end; what is
/// held when the connection ends is dropped (half a line is no line).
#[derive(Debug, Default)]
pub struct LineCutter {
    held: Vec<u8>,
    discarding: bool,
    /// Bytes dropped: overlong unfinished lines, and what a connection left unfinished.
    pub dropped_bytes: u64,
}

impl LineCutter {
    /// A cutter holding nothing.
    pub fn new() -> Self {
        Self::default()
    }

    /// Feeds one read; appends the lines it completed (each with its line end) to `out`.
    pub fn push(&mut self, bytes: &[u8], out: &mut Vec<u8>) {
        let Some(last) = bytes.iter().rposition(|&b| ends_line(b)) else {
            self.hold(bytes);
            return;
        };
        let mut done = &bytes[..=last];
        if self.discarding {
            // The rest of an overlong line, up to its end, is dropped with it.
            let end = done.iter().position(|&b| ends_line(b)).unwrap_or(0);
            self.dropped_bytes += end as u64;
            done = &done[end..];
            self.discarding = false;
        }
        out.extend_from_slice(&self.held);
        out.extend_from_slice(done);
        self.held.clear();
        self.hold(&bytes[last + 1..]);
    }

    fn hold(&mut self, bytes: &[u8]) {
        if self.discarding {
            self.dropped_bytes += bytes.len() as u64;
        } else if self.held.len() + bytes.len() > MAX_HELD_BYTES {
            self.dropped_bytes += (self.held.len() + bytes.len()) as u64;
            self.held.clear();
            self.discarding = true;
        } else {
            self.held.extend_from_slice(bytes);
        }
    }

    /// The connection ended: an unfinished line is dropped.
    pub fn finish(&mut self) {
        self.dropped_bytes += self.held.len() as u64;
        self.held.clear();
        self.discarding = false;
    }
}

/// What a [`FreshQueue`] dropped.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Backlog {
    /// Times the reader was found behind (each time its older lines were dropped).
    pub times: u64,
    /// Lines dropped.
    pub lines: u64,
    /// Bytes dropped.
    pub bytes: u64,
}

/// The lines a live input's reader has not taken yet, kept fresh: a reader that was busy or
/// stopped must not be handed seconds-old fixes in order, so the queue never holds more than
/// two of the source's epochs (what a pty's reader gets: the bridge discards a pty's backlog
/// beyond two epochs). An epoch's size is learnt from the source's reads (an epoch comes in
/// one read: a receiver writes it at once): the queue keeps at most twice the largest of the
/// last [`RECENT_READS`] reads, and at least [`MIN_KEEP_BYTES`], newest whole lines first, and
/// always the newest line. More means the reader is behind: the older lines are dropped,
/// counted in [`Backlog`]. The first [`LEARNING_READS`] reads are taken whole (of a link, and
/// of each connection of a client: [`Self::new_source`]).
#[derive(Debug, Default)]
pub struct FreshQueue {
    unread: Vec<u8>,
    /// Bytes at the front of `unread` that finish a line already partly handed out: never
    /// dropped, or the reader would splice that line with a later one.
    rest_of_line: usize,
    recent: [usize; RECENT_READS],
    reads: u32,
    /// What was dropped.
    pub backlog: Backlog,
}

impl FreshQueue {
    /// An empty queue that has seen no read.
    pub fn new() -> Self {
        Self::default()
    }

    /// Most bytes the reader may have unread now.
    pub fn keep_bytes(&self) -> usize {
        let largest = self.recent.iter().copied().max().unwrap_or(0);
        (2 * largest).clamp(MIN_KEEP_BYTES, MAX_KEEP_BYTES)
    }

    /// Takes one read's whole lines (a [`LineCutter`]'s output); returns whether older lines
    /// were dropped to make room (the reader was behind).
    pub fn push(&mut self, lines: &[u8]) -> bool {
        if lines.is_empty() {
            return false;
        }
        let learning = self.reads < LEARNING_READS;
        let limit = if learning {
            MAX_KEEP_BYTES
        } else {
            self.keep_bytes()
        };
        // A backlog read counts as at most what was kept, so one stall does not teach the
        // queue that an epoch is the whole backlog; a source whose epochs really grew is
        // learnt within a few reads (the bound doubles each time). A buffered burst taken
        // while learning is forgotten after RECENT_READS reads.
        self.recent[self.reads as usize % RECENT_READS] = lines.len().min(limit);
        self.reads = self.reads.saturating_add(1);
        self.unread.extend_from_slice(lines);
        self.trim(limit)
    }

    /// A new connection of a client (a new source, or one that restarted): its first
    /// [`LEARNING_READS`] reads are taken whole again (what a multiplexer buffered while it
    /// was away). Not for a server's connections: a peer reconnecting over and over would
    /// keep the queue learning.
    pub fn new_source(&mut self) {
        self.reads = 0;
    }

    /// Drops the oldest whole lines until at most `limit` bytes are unread (the newest line
    /// kept whatever its size, and the rest of a line partly handed out).
    fn trim(&mut self, limit: usize) -> bool {
        let len = self.unread.len();
        if len <= limit {
            return false;
        }
        let u = &self.unread;
        let starts_line = |i: usize| i == 0 || (ends_line(u[i - 1]) && !ends_line(u[i]));
        let Some(newest) = (0..len).rev().find(|&i| starts_line(i)) else {
            return false;
        };
        let from = (len - limit).max(self.rest_of_line);
        let cut = (from..newest).find(|&i| starts_line(i)).unwrap_or(newest);
        if cut <= self.rest_of_line {
            return false;
        }
        let dropped = &self.unread[self.rest_of_line..cut];
        self.backlog.times += 1;
        self.backlog.lines += count_lines(dropped);
        self.backlog.bytes += dropped.len() as u64;
        self.unread.drain(self.rest_of_line..cut);
        true
    }

    /// Hands out the oldest unread bytes, as many as fit in `buf`; 0 when none are unread.
    pub fn take(&mut self, buf: &mut [u8]) -> usize {
        let n = self.unread.len().min(buf.len());
        buf[..n].copy_from_slice(&self.unread[..n]);
        self.unread.drain(..n);
        // What is left of the last line handed out, to its line end ("\r\n" whole), if `buf`
        // cut it short.
        let u = &self.unread;
        let line_left = if n == 0 || ends_line(buf[n - 1]) {
            0
        } else {
            u.iter().position(|&b| ends_line(b)).unwrap_or(u.len())
        };
        self.rest_of_line = line_left
            + u[line_left..]
                .iter()
                .take_while(|&&b| n > 0 && ends_line(b))
                .count();
        n
    }

    /// Bytes unread.
    pub fn len(&self) -> usize {
        self.unread.len()
    }

    /// Whether nothing is unread.
    pub fn is_empty(&self) -> bool {
        self.unread.is_empty()
    }
}

/// Two writers on one input: `second` sent while `live` was live.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SecondWriter {
    /// The writer that was live (the one that sent last before `second`).
    pub live: SocketAddr,
    /// How long before `second`'s bytes `live` last sent.
    pub live_sent_ago: Duration,
    /// The writer that sent while `live` was live.
    pub second: SocketAddr,
}

/// Writers that tracked at once: 16, [`MAX_CONNECTIONS`] (a UDP port's senders are as many as
/// send; the oldest is forgotten first).
const TRACKED_WRITERS: usize = MAX_CONNECTIONS;

/// Tells an input's writers apart (a `tcp-server://`'s connections, a `udp://` port's
/// senders): a writer that sends while another is live ([`LIVE_WINDOW`]) starts an episode of
/// two writers, counted once and said once ([`Self::on_data`]); it ends when one writer alone
/// has been live for a [`LIVE_WINDOW`].
#[derive(Debug, Default)]
pub struct WriterWatch {
    recent: Vec<(SocketAddr, Duration)>,
    in_episode: bool,
    /// Episodes of two writers so far.
    pub episodes: u64,
}

impl WriterWatch {
    /// A watch that has seen no writer.
    pub fn new() -> Self {
        Self::default()
    }

    /// `peer` sent at `now`; the start of an episode of two writers, when this is one.
    pub fn on_data(&mut self, peer: SocketAddr, now: Duration) -> Option<SecondWriter> {
        self.recent
            .retain(|&(_, t)| now.saturating_sub(t) < LIVE_WINDOW);
        let other = self
            .recent
            .iter()
            .filter(|(p, _)| *p != peer)
            .max_by_key(|(_, t)| *t)
            .copied();
        match self.recent.iter_mut().find(|(p, _)| *p == peer) {
            Some(entry) => entry.1 = now,
            None => {
                if self.recent.len() >= TRACKED_WRITERS
                    && let Some(oldest) = self
                        .recent
                        .iter()
                        .enumerate()
                        .min_by_key(|(_, (_, t))| *t)
                        .map(|(i, _)| i)
                {
                    self.recent.swap_remove(oldest);
                }
                self.recent.push((peer, now));
            }
        }
        let Some((live, t)) = other else {
            self.in_episode = false;
            return None;
        };
        if std::mem::replace(&mut self.in_episode, true) {
            return None;
        }
        self.episodes += 1;
        Some(SecondWriter {
            live,
            live_sent_ago: now.saturating_sub(t),
            second: peer,
        })
    }

    /// `peer` is gone (its connection closed): it no longer counts as live.
    pub fn forget(&mut self, peer: SocketAddr) {
        self.recent.retain(|(p, _)| *p != peer);
    }
}

/// One connection of a receiving server.
#[derive(Debug, Clone, Copy)]
struct Connection {
    id: u64,
    peer: SocketAddr,
    since: Duration,
    last_data: Option<Duration>,
}

impl Connection {
    /// Idle: it has not sent within [`LIVE_WINDOW`] (one that never sent is idle).
    fn idle(&self, now: Duration) -> bool {
        self.last_data
            .is_none_or(|t| now.saturating_sub(t) >= LIVE_WINDOW)
    }
}

/// What a server does with a connection that came.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Admission {
    /// Taken as `id`; `evicted`, the oldest idle connection, closed to make room for it.
    Admit {
        /// The new connection's id.
        id: u64,
        /// The connection closed for it, at the cap.
        evicted: Option<(u64, SocketAddr)>,
    },
    /// At the cap with every connection live: closed at once.
    Refuse,
}

/// Which of a full server's connections makes room for a newcomer: the oldest of those that
/// may be dropped (`droppable`), none if none may. `conns` are (connected since, droppable).
pub fn oldest_droppable(conns: impl Iterator<Item = (Duration, bool)>) -> Option<usize> {
    conns
        .enumerate()
        .filter(|(_, (_, d))| *d)
        .min_by_key(|(_, (since, _))| *since)
        .map(|(i, _)| i)
}

/// A receiving server's connections: at most [`MAX_CONNECTIONS`]; at the cap the oldest
/// idle one makes room for a newcomer, and with none idle the newcomer is refused; one idle
/// for [`IDLE_TIMEOUT`] is closed.
#[derive(Debug, Default)]
pub struct Connections {
    conns: Vec<Connection>,
    next_id: u64,
}

impl Connections {
    /// A server with no connection.
    pub fn new() -> Self {
        Self::default()
    }

    /// `peer` connected at `now`.
    pub fn admit(&mut self, peer: SocketAddr, now: Duration) -> Admission {
        let mut evicted = None;
        if self.conns.len() >= MAX_CONNECTIONS {
            match oldest_droppable(self.conns.iter().map(|c| (c.since, c.idle(now)))) {
                Some(i) => {
                    let c = self.conns.swap_remove(i);
                    evicted = Some((c.id, c.peer));
                }
                None => return Admission::Refuse,
            }
        }
        let id = self.next_id;
        self.next_id += 1;
        self.conns.push(Connection {
            id,
            peer,
            since: now,
            last_data: None,
        });
        Admission::Admit { id, evicted }
    }

    /// Connection `id` sent at `now`.
    pub fn on_data(&mut self, id: u64, now: Duration) {
        if let Some(c) = self.conns.iter_mut().find(|c| c.id == id) {
            c.last_data = Some(now);
        }
    }

    /// Connection `id` ended.
    pub fn remove(&mut self, id: u64) {
        self.conns.retain(|c| c.id != id);
    }

    /// The connections that have sent nothing for [`IDLE_TIMEOUT`] (since they connected, or
    /// since they last sent), forgotten here; the caller closes them.
    pub fn take_timed_out(&mut self, now: Duration) -> Vec<(u64, SocketAddr)> {
        let (out, keep): (Vec<_>, Vec<_>) = self
            .conns
            .iter()
            .partition(|c| now.saturating_sub(c.last_data.unwrap_or(c.since)) >= IDLE_TIMEOUT);
        self.conns = keep;
        out.into_iter().map(|c| (c.id, c.peer)).collect()
    }

    /// Connections open.
    pub fn len(&self) -> usize {
        self.conns.len()
    }

    /// Whether none is open.
    pub fn is_empty(&self) -> bool {
        self.conns.is_empty()
    }
}

/// Connection logs are said one by one up to 8 events (4 connections and their ends) per
/// [`LOG_WINDOW`]: a peer that reconnects now and then is said line by line; beyond, churn
/// (once 5 000 connections a second, two lines each) is one summary line a window.
const LOG_EVENTS_PER_WINDOW: u32 = 8;
/// The window connection logs are counted over: 10 s.
pub const LOG_WINDOW: Duration = Duration::from_secs(10);

/// What a connection log is told of.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ConnectionEvent {
    /// A connection taken.
    Connected,
    /// A connection refused at the cap.
    Refused,
    /// A connection ended (left, timed out, or closed to make room).
    Left,
}

/// Connections and departures not said one by one over a window, to say in one line.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Unsaid {
    /// Connections taken and not said.
    pub connections: u64,
    /// Connections refused at the cap and not said.
    pub refused: u64,
    /// Connections ended and not said.
    pub departures: u64,
    /// The window they came in.
    pub window: Duration,
}

impl Unsaid {
    fn any(&self) -> bool {
        self.connections + self.refused + self.departures > 0
    }
}

/// Rate-limits a server's connection logs (see [`LOG_EVENTS_PER_WINDOW`]): [`Self::event`]
/// says whether to log an event itself; [`Self::summary`], called at least once a window,
/// what to say of those it did not.
#[derive(Debug, Default)]
pub struct ConnectionLog {
    window_start: Duration,
    said: u32,
    flooded: bool,
    unsaid: Unsaid,
}

impl ConnectionLog {
    /// A log that has said nothing.
    pub fn new() -> Self {
        Self::default()
    }

    /// `event` at `now`: whether to log it on its own line.
    pub fn event(&mut self, now: Duration, event: ConnectionEvent) -> bool {
        if now.saturating_sub(self.window_start) >= LOG_WINDOW && !self.flooded {
            self.window_start = now;
            self.said = 0;
        }
        if !self.flooded && self.said < LOG_EVENTS_PER_WINDOW {
            self.said += 1;
            return true;
        }
        match event {
            ConnectionEvent::Connected => self.unsaid.connections += 1,
            ConnectionEvent::Refused => self.unsaid.refused += 1,
            ConnectionEvent::Left => self.unsaid.departures += 1,
        }
        false
    }

    /// Once a window has passed: what it did not say one by one, if anything (and then the
    /// next window says nothing one by one either, until one passes with nothing unsaid).
    pub fn summary(&mut self, now: Duration) -> Option<Unsaid> {
        let window = now.saturating_sub(self.window_start);
        if window < LOG_WINDOW {
            return None;
        }
        self.window_start = now;
        self.said = 0;
        let unsaid = std::mem::take(&mut self.unsaid);
        self.flooded = unsaid.any();
        self.flooded.then_some(Unsaid { window, ..unsaid })
    }

    /// At the end (the link dropped): what the log did not say one by one since its window
    /// began, if anything.
    pub fn take_unsaid(&mut self, now: Duration) -> Option<Unsaid> {
        let unsaid = std::mem::take(&mut self.unsaid);
        unsaid.any().then(|| Unsaid {
            window: now.saturating_sub(self.window_start),
            ..unsaid
        })
    }
}

/// What a link counted of its traffic and its peers (see [`crate::link::Link::counters`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct LinkCounters {
    /// Datagrams from a sender other than `?from=`, dropped.
    pub foreign: u64,
    /// Episodes of a second writer sending while another was live ([`WriterWatch`]).
    pub second_writers: u64,
    /// Lines dropped because the reader was behind ([`FreshQueue`]).
    pub backlog_lines_dropped: u64,
    /// Bytes in those lines.
    pub backlog_bytes_dropped: u64,
    /// Bytes of unfinished or overlong lines dropped ([`LineCutter`]).
    pub partial_bytes_dropped: u64,
    /// Connections taken (a server's), or made (a client's).
    pub connections: u64,
    /// Connections refused at the cap ([`MAX_CONNECTIONS`]), every one live.
    pub connections_refused: u64,
    /// Idle connections closed to make room for a newcomer at the cap.
    pub connections_evicted: u64,
    /// Input connections closed after [`IDLE_TIMEOUT`] without a byte.
    pub connections_timed_out: u64,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(n: u64) -> Duration {
        Duration::from_secs(n)
    }

    fn peer(port: u16) -> SocketAddr {
        SocketAddr::from(([127, 0, 0, 1], port))
    }

    #[test]
    fn a_line_is_passed_on_only_whole_and_an_endless_one_is_dropped() {
        let mut c = LineCutter::new();
        let mut out = Vec::new();
        c.push(b"$GPGGA,1", &mut out);
        assert!(out.is_empty());
        c.push(b"23*00\r\n$GPHDT,9", &mut out);
        assert_eq!(out, b"$GPGGA,123*00\r\n");
        out.clear();
        c.push(b"0*00\r\n", &mut out);
        assert_eq!(out, b"$GPHDT,90*00\r\n");
        out.clear();
        // ADAM-4024 lines end at '\r', frames at 0x00.
        c.push(b"#01+05.000\r\x01\x02\x00", &mut out);
        assert_eq!(out, b"#01+05.000\r\x01\x02\x00");
        out.clear();
        let endless = vec![b'x'; MAX_HELD_BYTES + 1];
        c.push(&endless, &mut out);
        c.push(b"yyy\n$OK*00\n", &mut out);
        assert_eq!(out, b"\n$OK*00\n", "the endless line dropped to its end");
        assert_eq!(c.dropped_bytes, MAX_HELD_BYTES as u64 + 4);
        c.push(b"$HALF", &mut out);
        c.finish();
        assert_eq!(c.dropped_bytes, MAX_HELD_BYTES as u64 + 9);
    }

    /// An epoch of about the plant's size (221 B): HDT, GGA, RMC.
    fn epoch(k: u32) -> Vec<u8> {
        let pad = " ".repeat(80);
        format!("$GPHDT,{k:03}.0,T*00\r\n$GPGGA,{k:06},{pad}*00\r\n$GPRMC,{k:06},{pad}    *00\r\n")
            .into_bytes()
    }

    #[test]
    fn a_reader_that_keeps_up_loses_nothing_and_one_behind_gets_the_newest_two_epochs() {
        let mut q = FreshQueue::new();
        let mut buf = [0u8; 4096];
        let mut got = Vec::new();
        for k in 0..20 {
            q.push(&epoch(k));
            let n = q.take(&mut buf);
            got.extend_from_slice(&buf[..n]);
        }
        let want: Vec<u8> = (0..20).flat_map(epoch).collect();
        assert_eq!(got, want, "every line, in order");
        assert_eq!(q.backlog, Backlog::default());
        // 50 epochs while the reader was away (read as they came, or in one read after a
        // SIGSTOP): it gets the newest two.
        for whole in [false, true] {
            if whole {
                q.push(&(100..150).flat_map(epoch).collect::<Vec<u8>>());
            } else {
                for k in 100..150 {
                    q.push(&epoch(k));
                }
            }
            let n = q.take(&mut buf);
            let want: Vec<u8> = (148..150).flat_map(epoch).collect();
            assert_eq!(
                String::from_utf8_lossy(&buf[..n]),
                String::from_utf8_lossy(&want)
            );
        }
        assert_eq!(q.backlog.lines, 2 * 48 * 3);
        assert!(
            q.keep_bytes() <= 2 * MIN_KEEP_BYTES,
            "a backlog does not teach the queue that an epoch is the backlog: {}",
            q.keep_bytes()
        );
    }

    #[test]
    fn the_first_reads_are_taken_whole_and_big_epochs_are_learnt() {
        let mut q = FreshQueue::new();
        let burst: Vec<u8> = (0..40).flat_map(epoch).collect();
        q.push(&burst);
        assert_eq!(q.len(), burst.len(), "a first buffered burst is kept");
        let mut buf = vec![0u8; 1 << 16];
        q.take(&mut buf);
        // A source whose epochs are 3 KB (gpsd's SKY and TPV) keeps them whole.
        let big = |k: u32| -> Vec<u8> {
            let mut e = format!("{{\"class\":\"SKY\",\"n\":{k},\"s\":\"").into_bytes();
            e.extend(std::iter::repeat_n(b'x', 3000));
            e.extend_from_slice(b"\"}\n{\"class\":\"TPV\"}\n");
            e
        };
        for k in 0..20 {
            let e = big(k);
            q.push(&e);
            let n = q.take(&mut buf);
            assert_eq!(&buf[..n], &e[..], "epoch {k}");
        }
    }

    #[test]
    fn a_line_partly_handed_out_is_never_cut() {
        let mut q = FreshQueue::new();
        for k in 0..8 {
            q.push(&epoch(k));
            q.take(&mut [0u8; 4096]);
        }
        q.push(&epoch(8));
        let mut small = [0u8; 5];
        assert_eq!(q.take(&mut small), 5);
        for k in 9..60 {
            q.push(&epoch(k));
        }
        let mut rest = [0u8; 4096];
        let n = q.take(&mut rest);
        let text = [&small[..], &rest[..n]].concat();
        let text = String::from_utf8_lossy(&text);
        let newest: Vec<u8> = (58..60).flat_map(epoch).collect();
        assert_eq!(
            text,
            format!("$GPHDT,008.0,T*00\r\n{}", String::from_utf8_lossy(&newest)),
            "the line begun, then the newest two epochs"
        );
    }

    #[test]
    fn a_second_writer_starts_one_episode_said_once() {
        let mut w = WriterWatch::new();
        let (a, b) = (peer(1), peer(2));
        assert_eq!(w.on_data(a, s(0)), None);
        assert_eq!(w.on_data(a, s(1)), None);
        let ep = w.on_data(b, s(2)).expect("b while a is live");
        assert_eq!((ep.live, ep.second, ep.live_sent_ago), (a, b, s(1)));
        for t in 3..8 {
            assert_eq!(w.on_data(a, s(t)), None);
            assert_eq!(w.on_data(b, s(t)), None);
        }
        assert_eq!(w.episodes, 1);
        // b stops; once a alone has been live for the window, a new b is a new episode.
        assert_eq!(w.on_data(a, s(20)), None);
        assert!(w.on_data(b, s(21)).is_some());
        assert_eq!(w.episodes, 2);
        // A writer that hands over (a stops, b starts later) is no episode.
        let mut w = WriterWatch::new();
        w.on_data(a, s(0));
        assert_eq!(w.on_data(b, s(11)), None);
        w.forget(b);
        assert_eq!(w.on_data(a, s(12)), None);
        assert_eq!(w.episodes, 0);
    }

    #[test]
    fn at_the_cap_the_oldest_idle_makes_room_and_a_live_source_is_never_dropped() {
        let mut c = Connections::new();
        let Admission::Admit { id: source, .. } = c.admit(peer(1), s(0)) else {
            panic!()
        };
        let mut idle = Vec::new();
        for k in 0..MAX_CONNECTIONS - 1 {
            match c.admit(peer(100 + k as u16), s(1)) {
                Admission::Admit { id, evicted: None } => idle.push(id),
                a => panic!("{a:?}"),
            }
        }
        c.on_data(source, s(2));
        // Full: the source is live, the others idle; a newcomer evicts the oldest idle one,
        // never the source (which connected first).
        for k in 0..100 {
            match c.admit(peer(500 + k), s(3)) {
                Admission::Admit {
                    evicted: Some((e, _)),
                    ..
                } => assert_ne!(e, source),
                a => panic!("{a:?}"),
            }
            assert_eq!(c.len(), MAX_CONNECTIONS);
        }
        // Every one live: the newcomer is refused.
        let mut c = Connections::new();
        for k in 0..MAX_CONNECTIONS {
            let Admission::Admit { id, .. } = c.admit(peer(k as u16), s(0)) else {
                panic!()
            };
            c.on_data(id, s(1));
        }
        assert_eq!(c.admit(peer(999), s(2)), Admission::Refuse);
        // The idle timeout: silent for 20 s, since connecting or since the last byte.
        let mut c = Connections::new();
        let Admission::Admit { id: talker, .. } = c.admit(peer(1), s(0)) else {
            panic!()
        };
        c.admit(peer(2), s(0));
        c.on_data(talker, s(15));
        let out = c.take_timed_out(s(20));
        assert_eq!(out.iter().map(|o| o.1).collect::<Vec<_>>(), vec![peer(2)]);
        assert!(c.take_timed_out(s(34)).is_empty());
        assert_eq!(c.take_timed_out(s(35)).len(), 1);
        assert!(c.is_empty());
    }

    #[test]
    fn churn_is_one_summary_line_a_window() {
        let mut log = ConnectionLog::new();
        let mut said = 0;
        let mut summaries = Vec::new();
        // 5 000 connections (and their ends) a second for 60 s, in 1 ms steps.
        for ms in 0..60_000u64 {
            let now = Duration::from_millis(ms);
            if let Some(u) = log.summary(now) {
                summaries.push(u);
            }
            for _ in 0..5 {
                said += log.event(now, ConnectionEvent::Connected) as u32;
                said += log.event(now, ConnectionEvent::Left) as u32;
            }
        }
        assert_eq!(
            said, LOG_EVENTS_PER_WINDOW,
            "only the first window's first ones"
        );
        assert_eq!(summaries.len(), 5, "{summaries:?}");
        assert!(summaries[1].connections == 50_000 && summaries[1].departures == 50_000);
        // At the end, what the last window has not said yet.
        let last = log.take_unsaid(Duration::from_millis(60_000)).unwrap();
        assert_eq!((last.connections, last.window), (50_000, s(10)));
        // A quiet window after the churn: events are said one by one again.
        log.event(s(61), ConnectionEvent::Refused);
        assert!(log.summary(s(70)).is_some());
        assert!(log.summary(s(80)).is_none());
        assert!(log.event(s(81), ConnectionEvent::Connected));
    }
}
