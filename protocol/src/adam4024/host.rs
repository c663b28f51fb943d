//! The host's side (the controller): the commands one fix's signals become, and the
//! bookkeeping of the modules' replies (acknowledged, refused, timed out, unexpected).

use std::collections::VecDeque;

use super::*;

/// What the host (the controller) counts of its modules' replies.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default)]
pub struct HostCounters {
    /// Commands written.
    pub commands: u64,
    /// Answered `>` or `!AA…`.
    pub acknowledged: u64,
    /// Answered `?AA`: out of range or not done.
    pub refused: u64,
    /// No answer within `reply_timeout_s` (a wrong checksum, a dead module, a cut line).
    pub timeouts: u64,
    /// Replies that match no command or fail their checksum.
    pub unexpected: u64,
    /// Bytes the host wrote on the line: commands, checksums and CRs.
    pub bytes_written: u64,
    /// Bytes the host read from the line: replies and anything else on it.
    pub bytes_read: u64,
}

/// The host's side: writes the commands, matches each reply to the oldest command waiting
/// (the modules answer in order on a half-duplex line), counts refusals and timeouts.
#[derive(Debug, Clone)]
pub struct Adam4024Host {
    cfg: Adam4024Config,
    /// Commands awaiting their reply, with the time after which none is coming.
    waiting: VecDeque<(String, f64)>,
    /// When the line will have carried everything written so far and its replies: a command
    /// written behind others goes out only then, so its reply's deadline counts from there.
    line_free_at_s: f64,
    framer: CrFramer,
    /// Commands timed out since the last reply that matched one (`>`, `!` or `?`).
    unanswered_in_a_row: u64,
    /// When a module last answered (or, before any answer, when the first command went out):
    /// what [`Adam4024Host::unanswered_for_s`] counts from.
    answered_at_s: Option<f64>,
    /// What the host has counted since it was made.
    pub counters: HostCounters,
}

/// Commands awaiting a reply beyond which the oldest are timed out at once (a line nobody
/// answers must not grow the queue: two fixes' worth at the most channels a table can use).
const MAX_WAITING: usize = 32;

impl Adam4024Host {
    /// A host for the modules of `cfg`, nothing written yet and nothing waiting.
    pub fn new(cfg: &Adam4024Config) -> Self {
        Self {
            cfg: cfg.clone(),
            waiting: VecDeque::new(),
            line_free_at_s: 0.0,
            framer: CrFramer::default(),
            unanswered_in_a_row: 0,
            answered_at_s: None,
            counters: HostCounters::default(),
        }
    }

    /// How long the modules have answered nothing while commands to them timed out, s; None
    /// while the last command due an answer got one (or none was due yet). The controller
    /// escalates on it (a dead module, a cut line, a wrong address or checksum setting).
    pub fn unanswered_for_s(&self, now_s: f64) -> Option<f64> {
        (self.unanswered_in_a_row > 0).then(|| now_s - self.answered_at_s.unwrap_or(now_s))
    }

    /// Commands timed out since the last one answered.
    pub fn unanswered_in_a_row(&self) -> u64 {
        self.unanswered_in_a_row
    }

    /// The channel table and line settings it writes by.
    pub fn config(&self) -> &Adam4024Config {
        &self.cfg
    }

    fn send(&mut self, text: String, now_s: f64, out: &mut Vec<u8>) {
        let before = out.len();
        wire(&text, self.cfg.checksum, out);
        let n = out.len() - before;
        self.counters.bytes_written += n as u64;
        // The command's own characters, then a reply of up to "!AAnnnn" and its checksum.
        let per_byte = 10.0 / f64::from(self.cfg.baud.max(1));
        let reply = if self.cfg.checksum { 10 } else { 8 };
        self.line_free_at_s = self.line_free_at_s.max(now_s) + (n + reply) as f64 * per_byte;
        let deadline = self.line_free_at_s + self.cfg.reply_timeout_s;
        self.counters.commands += 1;
        self.answered_at_s.get_or_insert(now_s);
        if self.waiting.len() >= MAX_WAITING {
            self.waiting.pop_front();
            self.counters.timeouts += 1;
            self.unanswered_in_a_row += 1;
        }
        self.waiting.push_back((text, deadline));
    }

    /// The set-up: watchdogs and emergency-stop values (`idle`).
    pub fn setup(&mut self, idle: &JetSignals, now_s: f64, out: &mut Vec<u8>) {
        for c in self.cfg.setup_commands(idle) {
            self.send(c, now_s, out);
        }
    }

    /// One command to the jets: a data write per channel, in [`Adam4024Config::channels`]
    /// order.
    pub fn write(&mut self, jets: &JetSignals, now_s: f64, out: &mut Vec<u8>) {
        for (c, s) in self.cfg.encode_signals(jets) {
            self.send(data_command("C", c, s), now_s, out);
        }
    }

    /// Replies from the line; returns the refusals (`(command, reply)`) seen in them, for the
    /// log.
    pub fn on_replies(&mut self, bytes: &[u8], now_s: f64) -> Vec<(String, String)> {
        self.counters.bytes_read += bytes.len() as u64;
        self.expire(now_s);
        let mut refused = Vec::new();
        let mut framer = std::mem::take(&mut self.framer);
        framer.push(bytes, |line| {
            let Some(text) = strip_checksum(line, self.cfg.checksum) else {
                self.counters.unexpected += 1;
                return;
            };
            let text = String::from_utf8_lossy(text).into_owned();
            match (text.as_bytes().first(), self.waiting.pop_front()) {
                (Some(b'>' | b'!'), Some(_)) => {
                    self.counters.acknowledged += 1;
                    self.answered(now_s);
                }
                (Some(b'?'), Some((cmd, _))) => {
                    self.counters.refused += 1;
                    self.answered(now_s);
                    refused.push((cmd, text));
                }
                (_, w) => {
                    if let Some(w) = w {
                        self.waiting.push_front(w);
                    }
                    self.counters.unexpected += 1;
                }
            }
        });
        self.counters.unexpected += framer.overlong_lines;
        framer.overlong_lines = 0;
        self.framer = framer;
        refused
    }

    /// Counts as timeouts the commands unanswered `reply_timeout_s` after the line could have
    /// carried them and their reply (at `baud`, behind what was written before them); returns
    /// how many timed out now.
    pub fn expire(&mut self, now_s: f64) -> u64 {
        let mut n = 0;
        while self
            .waiting
            .front()
            .is_some_and(|(_, deadline)| now_s > *deadline)
        {
            self.waiting.pop_front();
            n += 1;
        }
        self.counters.timeouts += n;
        self.unanswered_in_a_row += n;
        n
    }

    /// A module answered a command (a refusal is an answer too: the line and the module work).
    fn answered(&mut self, now_s: f64) {
        self.unanswered_in_a_row = 0;
        self.answered_at_s = Some(now_s);
    }

    /// Commands still waiting for a reply.
    pub fn waiting(&self) -> usize {
        self.waiting.len()
    }
}
