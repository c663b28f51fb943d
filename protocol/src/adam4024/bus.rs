//! The emulated ADAM-4024 modules on one RS-485 bus (the plant's side): commands in, replies
//! out, each channel's output, the communication watchdog and the emergency-stop values.

use super::*;

/// What the emulated modules count.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default)]
pub struct BusCounters {
    /// Lines with a good checksum for an address on the bus.
    pub commands: u64,
    /// `#AACn` writes applied.
    pub writes: u64,
    /// Values out of the range (answered `?AA`, the nearest value in range output).
    pub out_of_range: u64,
    /// Commands a module parsed but does not do (answered `?AA`).
    pub invalid: u64,
    /// Lines with a wrong or missing checksum: no reply.
    pub bad_checksum: u64,
    /// Lines for no module on the bus: no reply (another module's, on a real bus).
    pub unknown_address: u64,
    /// Lines that are not a command at all, or longer than any: no reply.
    pub garbage: u64,
    /// Watchdog trips: every channel of a module to its emergency-stop value.
    pub watchdog_trips: u64,
    /// Bytes on the line: received, and sent back (the load's two halves).
    pub bytes_in: u64,
    /// Bytes the modules sent back: their replies, checksum and CR included.
    pub bytes_out: u64,
    /// Real time with `pace_line`: command lines dropped because the line was more than
    /// `links::serial_line::MAX_LAG_S` behind.
    pub paced_lines_dropped: u64,
}

/// One emulated module.
#[derive(Debug, Clone)]
struct Module {
    address: u8,
    /// What each channel outputs now (after the DAC's quantisation).
    output: [f64; 4],
    /// The last value written by `#AACn` (what `$AA6Cn` reads back).
    written: [f64; 4],
    emergency: [f64; 4],
    /// Watchdog cycle, s (None: off).
    watchdog_s: Option<f64>,
    last_heard_s: f64,
    tripped: bool,
}

/// A change on the bus the plant acts on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BusEvent {
    /// A channel's output changed by a data command.
    Written(ChannelRef),
    /// A module's watchdog fired: its channels are at their emergency-stop values.
    WatchdogTripped(u8),
}

/// The modules of a [`Adam4024Config`] on one RS-485 line, as the plant emulates them.
#[derive(Debug, Clone)]
pub struct Adam4024Bus {
    cfg: Adam4024Config,
    modules: Vec<Module>,
    framer: CrFramer,
    /// What the modules have counted since power-up.
    pub counters: BusCounters,
}

impl Adam4024Bus {
    /// Powered up: every channel at the bottom of its range, watchdogs off, emergency values
    /// the bottom of the range too (until the host sets them).
    pub fn new(cfg: &Adam4024Config) -> Self {
        let lo = cfg.range.span().0;
        Self {
            modules: cfg
                .modules()
                .into_iter()
                .map(|address| Module {
                    address,
                    output: [lo; 4],
                    written: [lo; 4],
                    emergency: [lo; 4],
                    watchdog_s: None,
                    last_heard_s: 0.0,
                    tripped: false,
                })
                .collect(),
            framer: CrFramer::default(),
            counters: BusCounters::default(),
            cfg: cfg.clone(),
        }
    }

    /// The modules' configuration: addresses, channels, output range, checksum.
    pub fn config(&self) -> &Adam4024Config {
        &self.cfg
    }

    /// What channel `c` outputs now (the range's bottom for a channel no module has).
    pub fn output(&self, c: ChannelRef) -> f64 {
        self.modules
            .iter()
            .find(|m| m.address == c.address)
            .map_or(self.cfg.range.span().0, |m| {
                m.output[usize::from(c.channel & 3)]
            })
    }

    /// The jet command the outputs stand for now.
    pub fn jets(&self) -> JetSignals {
        self.cfg.decode_signals(|c| self.output(c))
    }

    /// Feeds bytes from the line at time `now_s`; replies are appended to `replies`.
    pub fn feed(
        &mut self,
        bytes: &[u8],
        now_s: f64,
        replies: &mut Vec<u8>,
        mut on_event: impl FnMut(BusEvent),
    ) {
        let mut framer = std::mem::take(&mut self.framer);
        let (before, replied) = (framer.overlong_lines, replies.len());
        framer.push(bytes, |line| {
            self.on_line(line, now_s, replies, &mut on_event)
        });
        self.counters.garbage += framer.overlong_lines - before;
        self.counters.bytes_in += bytes.len() as u64;
        self.counters.bytes_out += (replies.len() - replied) as u64;
        self.framer = framer;
    }

    /// Runs the watchdogs at `now_s`; calls `on_event` for each module that trips now.
    pub fn tick(&mut self, now_s: f64, mut on_event: impl FnMut(BusEvent)) {
        for m in &mut self.modules {
            if let Some(w) = m.watchdog_s
                && !m.tripped
                && now_s - m.last_heard_s > w
            {
                m.tripped = true;
                m.output = m.emergency;
                self.counters.watchdog_trips += 1;
                on_event(BusEvent::WatchdogTripped(m.address));
            }
        }
    }

    fn on_line(
        &mut self,
        line: &[u8],
        now_s: f64,
        replies: &mut Vec<u8>,
        on_event: &mut impl FnMut(BusEvent),
    ) {
        let cs = self.cfg.checksum;
        let Some(text) = strip_checksum(line, cs) else {
            self.counters.bad_checksum += 1;
            return;
        };
        let Some(text) = std::str::from_utf8(text).ok().filter(|t| t.is_ascii()) else {
            self.counters.garbage += 1;
            return;
        };
        let (delim, rest) = match text.as_bytes().first() {
            Some(b'#' | b'$') => text.split_at(1),
            _ => {
                self.counters.garbage += 1;
                return;
            }
        };
        let Some(address) = rest.get(..2).and_then(|a| u8::from_str_radix(a, 16).ok()) else {
            self.counters.garbage += 1;
            return;
        };
        let Some(mi) = self.modules.iter().position(|m| m.address == address) else {
            self.counters.unknown_address += 1;
            return;
        };
        self.counters.commands += 1;
        let body = &rest[2..];
        let aa = format!("{address:02X}");
        let range = self.cfg.range;
        let m = &mut self.modules[mi];
        m.last_heard_s = now_s;
        let channel = |s: &str| -> Option<usize> {
            let d = s.as_bytes().first()?;
            (b'0'..=b'3').contains(d).then(|| usize::from(d - b'0'))
        };
        let reply: String = match (delim, body) {
            ("#", b) if b.starts_with('C') || b.starts_with("EC") => {
                let emergency = b.starts_with("EC");
                let b = if emergency { &b[2..] } else { &b[1..] };
                match (channel(b), parse_value(b.get(1..).unwrap_or(""))) {
                    (Some(n), Some(v)) => {
                        let (q, out_of_range) = range.quantise(v);
                        if emergency {
                            m.emergency[n] = q;
                        } else {
                            m.written[n] = q;
                            m.output[n] = q;
                            if m.tripped {
                                // A data command after a trip brings the module back; the
                                // channels not written yet stay at their emergency values.
                                m.tripped = false;
                            }
                            self.counters.writes += 1;
                            on_event(BusEvent::Written(ChannelRef {
                                address,
                                channel: n as u8,
                            }));
                        }
                        if out_of_range {
                            self.counters.out_of_range += 1;
                            format!("?{aa}")
                        } else {
                            ">".into()
                        }
                    }
                    _ => {
                        self.counters.invalid += 1;
                        format!("?{aa}")
                    }
                }
            }
            ("$", "X1") => format!(
                "!{aa}{:04}",
                m.watchdog_s.map_or(0, |w| (w * 10.0).round() as u32)
            ),
            ("$", b) if b.starts_with("X0") && b.len() == 6 => match b[2..].parse::<u32>() {
                Ok(n) if n <= 9999 => {
                    m.watchdog_s = (n > 0).then(|| f64::from(n) / 10.0);
                    format!("!{aa}")
                }
                _ => {
                    self.counters.invalid += 1;
                    format!("?{aa}")
                }
            },
            ("$", "M") => format!("!{aa}4024"),
            ("$", b) if b.starts_with("6C") && b.len() == 3 => match channel(&b[2..]) {
                Some(n) => {
                    let mut s = format!("!{aa}");
                    push_value(&mut s, m.written[n]);
                    s
                }
                None => {
                    self.counters.invalid += 1;
                    format!("?{aa}")
                }
            },
            _ => {
                self.counters.invalid += 1;
                format!("?{aa}")
            }
        };
        wire(&reply, cs, replies);
    }
}
