//! The jets' Modbus server (the plant's side): requests in, responses out, by the register map;
//! the demands the plant applies, the feedback it reports, and the heartbeat watchdog.

use super::map::{STATUS_COMMANDED, STATUS_WATCHDOG_TRIPPED, register};
use super::*;

/// What the server counts.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default)]
pub struct ServerCounters {
    /// ADUs for this unit (or broadcast) taken off the line.
    pub requests: u64,
    /// Responses sent (exceptions included).
    pub responses: u64,
    /// Reads answered (0x03, 0x04).
    pub reads: u64,
    /// Writes applied (0x06, 0x10).
    pub writes: u64,
    /// Writes applied that included the heartbeat.
    pub heartbeats: u64,
    /// Exception 0x01 sent: a function the server does not do.
    pub illegal_function: u64,
    /// Exception 0x02 sent: an address outside the map (a write to an input register too).
    pub illegal_address: u64,
    /// Exception 0x03 sent: a quantity, byte count or value out of range (nothing written).
    pub illegal_value: u64,
    /// ADUs for another unit id: not answered (another drive's on a shared bus).
    pub other_unit: u64,
    /// MBAP headers no ADU has (the connection's buffer dropped).
    pub bad_headers: u64,
    /// RTU frames failing their CRC: not answered.
    pub bad_crc: u64,
    /// Bytes dropped finding frames.
    pub dropped_bytes: u64,
    /// Watchdog trips: the heartbeat unchanged for the watchdog's time, thrust to zero.
    pub watchdog_trips: u64,
    /// TCP: connections' framers forgotten to make room for a newer one (more than
    /// [`MAX_PEERS`] clients).
    pub peers_evicted: u64,
    /// Bytes received.
    pub bytes_in: u64,
    /// Bytes sent back.
    pub bytes_out: u64,
}

/// A change the plant acts on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ServerEvent {
    /// Holding registers were written. `heartbeat`: the write included the heartbeat (in
    /// lockstep it answers the fix published last).
    Written {
        /// The write included the heartbeat register.
        heartbeat: bool,
    },
    /// The watchdog tripped: the jets' thrust is to go to zero, azimuths held.
    WatchdogTripped,
}

/// TCP clients whose partial ADUs are kept apart: beyond, the least recently heard is
/// forgotten. A drive's Modbus TCP port serves a PLC and an engineering tool or two.
pub const MAX_PEERS: usize = 8;

/// The jets' Modbus server: the register map's values, the framers of its clients, the
/// watchdog.
#[derive(Debug, Clone)]
pub struct ModbusServer {
    cfg: ModbusConfig,
    holding: [u16; HOLDING_COUNT as usize],
    input: [u16; INPUT_COUNT as usize],
    /// Each client's framer (its id from the shell), with when it was last heard.
    framers: Vec<(u64, Framer, f64)>,
    /// When the heartbeat last changed; None before the first (the watchdog is armed by it).
    heartbeat_changed_s: Option<f64>,
    tripped: bool,
    /// What the server has counted since power-up.
    pub counters: ServerCounters,
}

impl ModbusServer {
    /// Powered up: demands zero, the watchdog `cfg.watchdog_s` (disarmed until the first
    /// heartbeat), the rated thrust `rated_thrust_n` (N) in its input register.
    pub fn new(cfg: &ModbusConfig, rated_thrust_n: f64) -> Self {
        let mut input = [0; INPUT_COUNT as usize];
        input[usize::from(ir::RATED_THRUST)] = to_u16(rated_thrust_n / 10.0);
        let mut holding = [0; HOLDING_COUNT as usize];
        holding[usize::from(hr::WATCHDOG)] = to_u16(cfg.watchdog_s * 10.0).clamp(1, 600);
        Self {
            cfg: cfg.clone(),
            holding,
            input,
            framers: Vec::new(),
            heartbeat_changed_s: None,
            tripped: false,
            counters: ServerCounters::default(),
        }
    }

    /// Its configuration.
    pub fn config(&self) -> &ModbusConfig {
        &self.cfg
    }

    /// A holding register's value (0 outside the map).
    pub fn holding(&self, address: u16) -> u16 {
        self.holding.get(usize::from(address)).copied().unwrap_or(0)
    }

    /// An input register's value (0 outside the map).
    pub fn input(&self, address: u16) -> u16 {
        self.input.get(usize::from(address)).copied().unwrap_or(0)
    }

    /// Whether the watchdog has tripped (and no heartbeat has changed since).
    pub fn tripped(&self) -> bool {
        self.tripped
    }

    /// The demands the holding registers hold: thrust, N, and azimuth, rad in (−π, π].
    pub fn demands(&self) -> ([f64; 3], [f64; 3]) {
        let t = std::array::from_fn(|j| f64::from(self.holding[usize::from(hr::thrust(j))]) * 10.0);
        let a = std::array::from_fn(|j| {
            let deg = f64::from(self.holding[usize::from(hr::azimuth(j))]) / 100.0;
            let r = deg.to_radians();
            if r > std::f64::consts::PI {
                r - std::f64::consts::TAU
            } else {
                r
            }
        });
        (t, a)
    }

    /// The jets as they are now, into the input registers: shaft speed, rpm; azimuth, rad (any
    /// turn); thrust developed, N.
    pub fn set_feedback(&mut self, shaft_rpm: [f64; 3], azimuth_rad: [f64; 3], thrust_n: [f64; 3]) {
        for j in 0..3 {
            self.input[usize::from(ir::shaft_speed(j))] = to_u16(shaft_rpm[j]);
            self.input[usize::from(ir::azimuth(j))] = azimuth_counts(azimuth_rad[j]);
            self.input[usize::from(ir::thrust(j))] = to_u16(thrust_n[j] / 10.0);
        }
    }

    fn status(&self) -> u16 {
        let mut s = 0;
        if self.tripped {
            s |= STATUS_WATCHDOG_TRIPPED;
        }
        if self.heartbeat_changed_s.is_some() || self.counters.writes > 0 {
            s |= STATUS_COMMANDED;
        }
        s
    }

    /// Runs the watchdog at `now_s`.
    pub fn tick(&mut self, now_s: f64, mut on_event: impl FnMut(ServerEvent)) {
        let w = f64::from(self.holding[usize::from(hr::WATCHDOG)]) / 10.0;
        if let Some(t) = self.heartbeat_changed_s
            && !self.tripped
            && now_s - t > w
        {
            self.tripped = true;
            self.counters.watchdog_trips += 1;
            let i = usize::from(ir::WATCHDOG_TRIPS);
            self.input[i] = self.input[i].wrapping_add(1);
            on_event(ServerEvent::WatchdogTripped);
        }
    }

    /// Bytes from client `peer` (a TCP connection's id from the shell; 0 for the serial line)
    /// at `now_s`; responses are appended to `replies`.
    pub fn feed(
        &mut self,
        peer: u64,
        bytes: &[u8],
        now_s: f64,
        replies: &mut Vec<u8>,
        mut on_event: impl FnMut(ServerEvent),
    ) {
        self.counters.bytes_in += bytes.len() as u64;
        let i = match self.framers.iter().position(|f| f.0 == peer) {
            Some(i) => i,
            None => {
                if self.framers.len() >= MAX_PEERS {
                    let oldest = (0..self.framers.len())
                        .min_by(|&a, &b| self.framers[a].2.total_cmp(&self.framers[b].2))
                        .unwrap_or(0);
                    let (_, f, _) = self.framers.swap_remove(oldest);
                    self.drop_framer(&f);
                    self.counters.peers_evicted += 1;
                }
                let f = Framer::new(self.cfg.framing, RtuReads::Requests, &self.cfg);
                self.framers.push((peer, f, now_s));
                self.framers.len() - 1
            }
        };
        let mut adus = Vec::new();
        let before = self.framers[i].1.counters();
        self.framers[i].1.push(bytes, now_s, |a| adus.push(a));
        self.framers[i].2 = now_s;
        let after = self.framers[i].1.counters();
        self.add_framer_delta(before, after);
        let start = replies.len();
        for adu in adus {
            self.on_adu(adu, now_s, replies, &mut on_event);
        }
        self.counters.bytes_out += (replies.len() - start) as u64;
    }

    /// RTU: ends a frame that the line's silence ends by `now_s` (the shell's timer calls it at
    /// [`Self::silence_due_s`]).
    pub fn poll(
        &mut self,
        now_s: f64,
        replies: &mut Vec<u8>,
        mut on_event: impl FnMut(ServerEvent),
    ) {
        let mut adus = Vec::new();
        for i in 0..self.framers.len() {
            if let Framer::Rtu(f) = &mut self.framers[i].1 {
                let before = f.counters;
                f.poll(now_s, |a| adus.push(a));
                let after = f.counters;
                self.add_framer_delta(before, after);
            }
        }
        let start = replies.len();
        for adu in adus {
            self.on_adu(adu, now_s, replies, &mut on_event);
        }
        self.counters.bytes_out += (replies.len() - start) as u64;
    }

    /// When an RTU frame held ends by silence, if one is held.
    pub fn silence_due_s(&self) -> Option<f64> {
        self.framers
            .iter()
            .filter_map(|(_, f, _)| match f {
                Framer::Rtu(r) => r.silence_due_s(),
                Framer::Tcp(_) => None,
            })
            .reduce(f64::min)
    }

    fn add_framer_delta(&mut self, before: FramerCounters, after: FramerCounters) {
        self.counters.bad_headers += after.bad_headers - before.bad_headers;
        self.counters.bad_crc += after.bad_crc - before.bad_crc;
        self.counters.dropped_bytes += after.dropped_bytes - before.dropped_bytes;
    }

    /// A forgotten client's unfinished ADU is dropped with it.
    fn drop_framer(&mut self, f: &Framer) {
        let held = match f {
            Framer::Tcp(t) => t.buffered(),
            Framer::Rtu(r) => r.buffered(),
        };
        self.counters.dropped_bytes += held as u64;
    }

    fn on_adu(
        &mut self,
        adu: Adu,
        now_s: f64,
        replies: &mut Vec<u8>,
        on_event: &mut impl FnMut(ServerEvent),
    ) {
        let broadcast = adu.unit == 0;
        let ours = adu.unit == self.cfg.unit_id
            || broadcast
            || (self.cfg.framing == Framing::Tcp && adu.unit == 0xFF);
        if !ours {
            self.counters.other_unit += 1;
            return;
        }
        self.counters.requests += 1;
        let response = match Request::decode(&adu.pdu) {
            Ok(r) => self.on_request(r, now_s, on_event),
            Err((function, exception)) => Response::Exception {
                function,
                exception,
            },
        };
        if let Response::Exception { exception, .. } = &response {
            match exception {
                Exception::IllegalFunction => self.counters.illegal_function += 1,
                Exception::IllegalDataAddress => self.counters.illegal_address += 1,
                _ => self.counters.illegal_value += 1,
            }
            let i = usize::from(ir::REFUSED);
            self.input[i] = self.input[i].wrapping_add(1);
        }
        // A broadcast is never answered (the serial line specification, §2.1).
        if broadcast {
            return;
        }
        let mut pdu = Vec::with_capacity(MAX_PDU);
        response.encode_into(&mut pdu);
        encode_adu(self.cfg.framing, adu.transaction, adu.unit, &pdu, replies);
        self.counters.responses += 1;
    }

    fn in_range(address: u16, value: u16, rated: u16) -> bool {
        match register(Table::Holding, address).map(|r| r.range) {
            Some(Range::Fixed(lo, hi)) => (lo..=hi).contains(&value),
            Some(Range::UpToRated) => value <= rated,
            None => false,
        }
    }

    fn on_request(
        &mut self,
        r: Request,
        now_s: f64,
        on_event: &mut impl FnMut(ServerEvent),
    ) -> Response {
        let exception = |function, exception| Response::Exception {
            function,
            exception,
        };
        let function = r.function();
        match r {
            Request::Read {
                function,
                address,
                count,
            } => {
                let size = if function == READ_HOLDING {
                    HOLDING_COUNT
                } else {
                    INPUT_COUNT
                };
                if u32::from(address) + u32::from(count) > u32::from(size) {
                    return exception(function, Exception::IllegalDataAddress);
                }
                self.input[usize::from(ir::STATUS)] = self.status();
                let (a, n) = (usize::from(address), usize::from(count));
                let values = if function == READ_HOLDING {
                    self.holding[a..a + n].to_vec()
                } else {
                    self.input[a..a + n].to_vec()
                };
                self.counters.reads += 1;
                Response::Registers { function, values }
            }
            Request::WriteSingle { address, value } => {
                match self.write(address, &[value], now_s, on_event) {
                    Ok(()) => Response::Written {
                        function,
                        address,
                        value,
                    },
                    Err(e) => exception(function, e),
                }
            }
            Request::WriteMultiple { address, values } => {
                match self.write(address, &values, now_s, on_event) {
                    Ok(()) => Response::Written {
                        function,
                        address,
                        value: values.len() as u16,
                    },
                    Err(e) => exception(function, e),
                }
            }
        }
    }

    /// Writes `values` from `address`, all or none.
    fn write(
        &mut self,
        address: u16,
        values: &[u16],
        now_s: f64,
        on_event: &mut impl FnMut(ServerEvent),
    ) -> Result<(), Exception> {
        let end = u32::from(address) + values.len() as u32;
        if end > u32::from(HOLDING_COUNT) {
            return Err(Exception::IllegalDataAddress);
        }
        let rated = self.input[usize::from(ir::RATED_THRUST)];
        if !values
            .iter()
            .zip(address..)
            .all(|(&v, a)| Self::in_range(a, v, rated))
        {
            return Err(Exception::IllegalDataValue);
        }
        let heartbeat = (u32::from(address)..end).contains(&u32::from(hr::HEARTBEAT));
        if heartbeat {
            let new = values[usize::from(hr::HEARTBEAT - address)];
            if new != self.holding[usize::from(hr::HEARTBEAT)] || self.heartbeat_changed_s.is_none()
            {
                self.heartbeat_changed_s = Some(now_s);
                self.tripped = false;
            }
            self.counters.heartbeats += 1;
        }
        let a = usize::from(address);
        self.holding[a..a + values.len()].copy_from_slice(values);
        self.counters.writes += 1;
        on_event(ServerEvent::Written { heartbeat });
        Ok(())
    }
}

/// A value rounded into a register (negative or not a number: 0; beyond: 65 535).
pub(crate) fn to_u16(x: f64) -> u16 {
    if x.is_finite() {
        x.round().clamp(0.0, 65_535.0) as u16
    } else {
        0
    }
}

/// An angle, rad (any turn), as 0.01° in 0–35 999.
pub(crate) fn azimuth_counts(rad: f64) -> u16 {
    if !rad.is_finite() {
        return 0;
    }
    let c = (rad.to_degrees().rem_euclid(360.0) * 100.0).round();
    (c as u32 % 36_000) as u16
}
