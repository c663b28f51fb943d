//! The jets' Modbus client (the controller's side): one write of the demands and the heartbeat
//! a command, a read of the feedback after it, and the bookkeeping of the responses
//! (acknowledged, refused by an exception, timed out, unexpected). On RTU one request is on
//! the line at a time (the serial line's rule); on TCP they are pipelined and matched by
//! transaction id.

use std::collections::VecDeque;

use super::server::{azimuth_counts, to_u16};
use super::*;

/// What the client counts of its server's responses.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default)]
pub struct ClientCounters {
    /// Requests sent.
    pub requests: u64,
    /// Answered with a normal response.
    pub acknowledged: u64,
    /// Answered with an exception.
    pub refused: u64,
    /// No response within `reply_timeout_s` (or dropped from a full RTU queue unsent).
    pub timeouts: u64,
    /// Responses matching no request, for another unit, or malformed.
    pub unexpected: u64,
    /// Reads of the input registers answered: the feedback.
    pub feedback_reads: u64,
    /// Bytes written.
    pub bytes_written: u64,
    /// Bytes read.
    pub bytes_read: u64,
}

/// The jets as the server last reported them (its input registers).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Feedback {
    /// Shaft speed per jet, rpm.
    pub shaft_rpm: [f64; 3],
    /// Azimuth per jet, rad in [0, 2π).
    pub azimuth_rad: [f64; 3],
    /// Thrust developed per jet, N.
    pub thrust_n: [f64; 3],
    /// The status bits (see the map).
    pub status: u16,
    /// When it was read, s.
    pub at_s: f64,
}

#[derive(Debug, Clone)]
struct Waiting {
    transaction: u16,
    request: Request,
    deadline_s: f64,
}

/// Requests queued behind the one on an RTU line beyond which the oldest is dropped (counted
/// as a timeout): a fix's write and read, four times over.
const MAX_QUEUED: usize = 8;
/// Requests awaiting a response on TCP beyond which the oldest is timed out at once.
const MAX_WAITING: usize = 32;

/// The client's side of the jets' Modbus.
#[derive(Debug, Clone)]
pub struct ModbusClient {
    cfg: ModbusConfig,
    framer: Framer,
    next_transaction: u16,
    heartbeat: u16,
    waiting: VecDeque<Waiting>,
    queued: VecDeque<Request>,
    line_free_at_s: f64,
    unanswered_in_a_row: u64,
    answered_at_s: Option<f64>,
    feedback: Option<Feedback>,
    /// What the client has counted since it was made.
    pub counters: ClientCounters,
}

impl ModbusClient {
    /// A client of the server `cfg` describes (its framing set by the shell).
    pub fn new(cfg: &ModbusConfig) -> Self {
        Self {
            framer: Framer::new(cfg.framing, RtuReads::Responses, cfg),
            cfg: cfg.clone(),
            next_transaction: 1,
            heartbeat: 0,
            waiting: VecDeque::new(),
            queued: VecDeque::new(),
            line_free_at_s: 0.0,
            unanswered_in_a_row: 0,
            answered_at_s: None,
            feedback: None,
            counters: ClientCounters::default(),
        }
    }

    /// Its configuration.
    pub fn config(&self) -> &ModbusConfig {
        &self.cfg
    }

    /// The feedback last read, if any.
    pub fn feedback(&self) -> Option<&Feedback> {
        self.feedback.as_ref()
    }

    /// The heartbeat last written.
    pub fn heartbeat(&self) -> u16 {
        self.heartbeat
    }

    /// How long the server has answered nothing while requests to it timed out, s; None while
    /// the last request due a response got one.
    pub fn unanswered_for_s(&self, now_s: f64) -> Option<f64> {
        (self.unanswered_in_a_row > 0).then(|| now_s - self.answered_at_s.unwrap_or(now_s))
    }

    /// Requests timed out since the last one answered.
    pub fn unanswered_in_a_row(&self) -> u64 {
        self.unanswered_in_a_row
    }

    /// Requests awaiting a response, and queued behind them.
    pub fn waiting(&self) -> usize {
        self.waiting.len() + self.queued.len()
    }

    /// One command: the six demands and the heartbeat (+1) in one write-multiple from holding
    /// register 0, then (with `feedback`) a read of the input registers. Thrust in 10 N,
    /// azimuth in 0.01° of [0°, 360°).
    pub fn write_demands(
        &mut self,
        thrust_n: [f64; 3],
        azimuth_rad: [f64; 3],
        now_s: f64,
        out: &mut Vec<u8>,
    ) {
        self.heartbeat = self.heartbeat.wrapping_add(1);
        let mut values = Vec::with_capacity(7);
        for j in 0..3 {
            values.push(to_u16(thrust_n[j] / 10.0));
            values.push(azimuth_counts(azimuth_rad[j]));
        }
        values.push(self.heartbeat);
        self.request(
            Request::WriteMultiple {
                address: hr::thrust(0),
                values,
            },
            now_s,
            out,
        );
        if self.cfg.feedback {
            self.request(
                Request::Read {
                    function: READ_INPUT,
                    address: 0,
                    count: INPUT_COUNT,
                },
                now_s,
                out,
            );
        }
    }

    /// Sends `r` now (TCP, or an idle RTU line) or queues it behind the request on the line.
    pub fn request(&mut self, r: Request, now_s: f64, out: &mut Vec<u8>) {
        self.answered_at_s.get_or_insert(now_s);
        if self.cfg.framing == Framing::Rtu && !self.waiting.is_empty() {
            if self.queued.len() >= MAX_QUEUED {
                self.queued.pop_front();
                self.timed_out(1);
            }
            self.queued.push_back(r);
            return;
        }
        if self.waiting.len() >= MAX_WAITING {
            self.waiting.pop_front();
            self.timed_out(1);
        }
        self.transmit(r, now_s, out);
    }

    fn transmit(&mut self, r: Request, now_s: f64, out: &mut Vec<u8>) {
        let mut pdu = Vec::with_capacity(MAX_PDU);
        r.encode_into(&mut pdu);
        let transaction = self.next_transaction;
        self.next_transaction = self.next_transaction.wrapping_add(1);
        let before = out.len();
        encode_adu(self.cfg.framing, transaction, self.cfg.unit_id, &pdu, out);
        let n = out.len() - before;
        self.counters.bytes_written += n as u64;
        self.counters.requests += 1;
        let deadline_s = match self.cfg.framing {
            Framing::Tcp => now_s + self.cfg.reply_timeout_s,
            Framing::Rtu => {
                // The request and the longest response this map sends (a 13-register read,
                // 31 bytes), at 11 bits a character, plus the silences between.
                let per_byte = 11.0 / f64::from(self.cfg.baud.max(1));
                self.line_free_at_s = self.line_free_at_s.max(now_s)
                    + (n + 31) as f64 * per_byte
                    + 2.0 * self.cfg.t35_s();
                self.line_free_at_s + self.cfg.reply_timeout_s
            }
        };
        self.waiting.push_back(Waiting {
            transaction,
            request: r,
            deadline_s,
        });
    }

    fn timed_out(&mut self, n: u64) {
        self.counters.timeouts += n;
        self.unanswered_in_a_row += n;
    }

    fn answered(&mut self, now_s: f64) {
        self.unanswered_in_a_row = 0;
        self.answered_at_s = Some(now_s);
    }

    /// RTU: the next queued request onto the line, once nothing waits.
    fn next_queued(&mut self, now_s: f64, out: &mut Vec<u8>) {
        if self.waiting.is_empty()
            && let Some(r) = self.queued.pop_front()
        {
            self.transmit(r, now_s, out);
        }
    }

    /// Responses from the line at `now_s` (an RTU line's next request, if any, goes to `out`);
    /// returns the requests refused, each with the exception, for the log.
    pub fn on_bytes(
        &mut self,
        bytes: &[u8],
        now_s: f64,
        out: &mut Vec<u8>,
    ) -> Vec<(String, String)> {
        self.counters.bytes_read += bytes.len() as u64;
        self.expire(now_s, out);
        let mut adus = Vec::new();
        let before = self.framer.counters();
        self.framer.push(bytes, now_s, |a| adus.push(a));
        let after = self.framer.counters();
        self.counters.unexpected +=
            (after.bad_headers - before.bad_headers) + (after.bad_crc - before.bad_crc);
        let mut refused = Vec::new();
        for adu in adus {
            self.on_adu(adu, now_s, &mut refused);
        }
        self.next_queued(now_s, out);
        refused
    }

    fn on_adu(&mut self, adu: Adu, now_s: f64, refused: &mut Vec<(String, String)>) {
        let i = match self.cfg.framing {
            Framing::Tcp => self
                .waiting
                .iter()
                .position(|w| w.transaction == adu.transaction),
            Framing::Rtu => (!self.waiting.is_empty()).then_some(0),
        };
        let (Some(i), true) = (i, adu.unit == self.cfg.unit_id) else {
            self.counters.unexpected += 1;
            return;
        };
        let function = self.waiting[i].request.function();
        match Response::decode(&adu.pdu) {
            Some(Response::Exception {
                function: f,
                exception,
            }) if f == function => {
                let w = self.waiting.remove(i).expect("index found above");
                self.counters.refused += 1;
                self.answered(now_s);
                refused.push((describe(&w.request), exception.to_string()));
            }
            Some(Response::Registers {
                function: f,
                values,
            }) if f == function => {
                self.waiting.remove(i);
                self.counters.acknowledged += 1;
                self.answered(now_s);
                if f == READ_INPUT && values.len() == usize::from(INPUT_COUNT) {
                    self.counters.feedback_reads += 1;
                    let v = |a: u16| f64::from(values[usize::from(a)]);
                    self.feedback = Some(Feedback {
                        shaft_rpm: std::array::from_fn(|j| v(ir::shaft_speed(j))),
                        azimuth_rad: std::array::from_fn(|j| {
                            (v(ir::azimuth(j)) / 100.0).to_radians()
                        }),
                        thrust_n: std::array::from_fn(|j| v(ir::thrust(j)) * 10.0),
                        status: values[usize::from(ir::STATUS)],
                        at_s: now_s,
                    });
                }
            }
            Some(Response::Written { function: f, .. }) if f == function => {
                self.waiting.remove(i);
                self.counters.acknowledged += 1;
                self.answered(now_s);
            }
            _ => self.counters.unexpected += 1,
        }
    }

    /// Counts as timeouts the requests unanswered past their deadline at `now_s` (an RTU
    /// line's next request then goes to `out`); returns how many timed out now.
    pub fn expire(&mut self, now_s: f64, out: &mut Vec<u8>) -> u64 {
        let before = self.waiting.len();
        self.waiting.retain(|w| now_s <= w.deadline_s);
        let n = (before - self.waiting.len()) as u64;
        self.timed_out(n);
        if n > 0 {
            self.next_queued(now_s, out);
        }
        n
    }
}

/// A request in words, for the log of its refusal.
fn describe(r: &Request) -> String {
    match r {
        Request::Read {
            function,
            address,
            count,
        } => {
            let t = if *function == READ_HOLDING {
                "holding"
            } else {
                "input"
            };
            format!("read of {count} {t} register(s) from {address}")
        }
        Request::WriteSingle { address, value } => {
            format!("write of {value} to holding register {address}")
        }
        Request::WriteMultiple { address, values } => {
            format!("write of {values:?} to holding registers from {address}")
        }
    }
}
