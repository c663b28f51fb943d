//! Modbus, both sides, sans-IO: the PDU of the four functions the jets use (0x03 read holding
//! registers, 0x04 read input registers, 0x06 write single register, 0x10 write multiple
//! registers) and the exceptions 0x01–0x03, the two framings (Modbus TCP's MBAP header; RTU's
//! unit id + PDU + CRC-16/MODBUS, its frames ended by 3.5 characters of silence over the times
//! it is fed), the jets' register map (`map.rs`, the one table the README's is checked
//! against), the plant's server (`server.rs`) and the controller's client (`client.rs`).
//!
//! Sources: *MODBUS Application Protocol Specification V1.1b3* (the PDU, §6.3, 6.4, 6.6, 6.12,
//! the exceptions §7, the 253-byte PDU §4.1), *MODBUS Messaging on TCP/IP Implementation Guide
//! V1.0b* (MBAP, §3.1.3: 7 bytes, protocol id 0, length = unit id + PDU), *MODBUS over Serial
//! Line V1.02* (RTU framing §2.5.1.1, t3.5 and its fixed 1.75 ms above 19 200 baud, the CRC
//! §6.2.2). Limits: 125 registers a read, 123 a write, 260 bytes a TCP ADU, 256 an RTU one.
//!
//! Every decoder here is fed bytes it may not trust: it never panics, holds at most one ADU
//! (plus what one read can bring), and counts what it drops.

use serde::{Deserialize, Serialize};

mod client;
mod map;
mod server;
#[cfg(test)]
mod tests;

pub use client::{ClientCounters, Feedback, ModbusClient};
pub use map::{
    Access, HOLDING_COUNT, INPUT_COUNT, REGISTERS, Range, Register, Table, hr, ir, markdown_table,
};
pub use server::{ModbusServer, ServerCounters, ServerEvent};

/// Why a frame key cannot go with the Modbus path (refused at start by the controller and the
/// plant): Modbus has no field for a MAC and no server checks one; anyone who reaches the port
/// or the bus can write the demands.
pub const NO_AUTHENTICATION: &str = "a frame key (auth_key_file, --auth-key-file) cannot \
    authenticate the Modbus path: Modbus TCP and RTU carry no MAC and a drive could not check \
    one. Keep the Modbus network or bus inside the platform (a VLAN or a firewall for TCP), and \
    drop the key, or use jets_format = \"frame\" (HMAC-SHA-256 tagged) to a gateway";

/// Read holding registers.
pub const READ_HOLDING: u8 = 0x03;
/// Read input registers.
pub const READ_INPUT: u8 = 0x04;
/// Write single register.
pub const WRITE_SINGLE: u8 = 0x06;
/// Write multiple registers.
pub const WRITE_MULTIPLE: u8 = 0x10;
/// Most registers one read may ask for (§6.3: 1 to 125).
pub const MAX_READ: u16 = 125;
/// Most registers one write-multiple may carry (§6.12: 1 to 123).
pub const MAX_WRITE: u16 = 123;
/// Longest PDU: 256-byte serial ADU less address and CRC (§4.1).
pub const MAX_PDU: usize = 253;
/// Longest Modbus TCP ADU: the 7-byte MBAP header and the PDU.
pub const MAX_TCP_ADU: usize = 7 + MAX_PDU;
/// Longest RTU ADU: unit id, PDU, CRC.
pub const MAX_RTU_ADU: usize = 1 + MAX_PDU + 2;

/// How the ADUs are framed on the line: chosen by the shells from the link (a serial line or
/// pty is RTU, anything else Modbus TCP's MBAP), never configured.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Framing {
    /// Modbus TCP: the MBAP header (transaction id, protocol 0, length, unit id), then the PDU.
    #[default]
    Tcp,
    /// Modbus RTU on a serial line: unit id, PDU, CRC-16/MODBUS low byte first.
    Rtu,
}

/// The `[modbus]` table, shared by the plant's scenario and the controller's configuration
/// (`hil` gives the controller the scenario's).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ModbusConfig {
    /// The server's unit (slave) id, 1–247 (Modbus's unicast range): 1, as most drives ship.
    pub unit_id: u8,
    /// The heartbeat watchdog at power-up, s (the server's holding register 7, in 0.1 s):
    /// heartbeat unchanged that long → thrust to zero on the held azimuths. 3 s: above the
    /// controller's own `fix_timeout_s` (2 s) plus its 0.1 s tick, so a live controller without
    /// fixes goes safe itself first and only a dead one or a cut line trips it.
    pub watchdog_s: f64,
    /// The client's: how long a request may go unanswered once the line could have carried it
    /// and its response, s. 0.1 s: half a 5 Hz fix interval, so a dead server on RTU (one
    /// request at a time) does not push a fix's write behind the next fix.
    pub reply_timeout_s: f64,
    /// RTU: the line's rate, for its t3.5 and the line time of each request. 19 200 baud, the
    /// serial line specification's default.
    pub baud: u32,
    /// The client reads the input registers (the jets' achieved speed, azimuth and thrust) after
    /// each write.
    pub feedback: bool,
    /// Set by the shells from the link (serial → RTU), not by a configuration.
    #[serde(skip)]
    pub framing: Framing,
}

impl Default for ModbusConfig {
    fn default() -> Self {
        Self {
            unit_id: 1,
            watchdog_s: 3.0,
            reply_timeout_s: 0.1,
            baud: 19_200,
            feedback: true,
            framing: Framing::Tcp,
        }
    }
}

/// A `[modbus]` table no server could take.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ModbusConfigError {
    /// Unit id 0 (broadcast) or above 247 (reserved).
    #[error("[modbus] unit_id must be 1-247 (0 is broadcast, 248-255 reserved), got {0}")]
    UnitId(u8),
    /// A watchdog the register cannot hold.
    #[error("[modbus] watchdog_s must be 0.1-60 s (holding register 7, 1-600 × 0.1 s), got {0}")]
    Watchdog(f64),
    /// A reply timeout outside (0, 1] s.
    #[error("[modbus] reply_timeout_s must be in (0, 1] s, got {0}")]
    ReplyTimeout(f64),
    /// Baud zero.
    #[error("[modbus] baud must be positive")]
    Baud,
}

impl ModbusConfig {
    /// Checks the table.
    pub fn validate(&self) -> Result<(), ModbusConfigError> {
        if !(1..=247).contains(&self.unit_id) {
            return Err(ModbusConfigError::UnitId(self.unit_id));
        }
        let w = (self.watchdog_s * 10.0).round();
        if !(w.is_finite() && (1.0..=600.0).contains(&w)) {
            return Err(ModbusConfigError::Watchdog(self.watchdog_s));
        }
        if !(self.reply_timeout_s > 0.0 && self.reply_timeout_s <= 1.0) {
            return Err(ModbusConfigError::ReplyTimeout(self.reply_timeout_s));
        }
        if self.baud == 0 {
            return Err(ModbusConfigError::Baud);
        }
        Ok(())
    }

    /// RTU's t3.5: 3.5 characters of 11 bits at `baud`, fixed at 1.75 ms above 19 200 baud
    /// (the serial line specification, §2.5.1.1).
    pub fn t35_s(&self) -> f64 {
        if self.baud > 19_200 {
            1.75e-3
        } else {
            3.5 * 11.0 / f64::from(self.baud.max(1))
        }
    }
}

/// An exception code (§7).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Exception {
    /// 0x01: the function is not one the server does.
    IllegalFunction,
    /// 0x02: an address (or address + quantity) outside the register map.
    IllegalDataAddress,
    /// 0x03: a quantity out of its range, a byte count that disagrees, or a value out of the
    /// register's range.
    IllegalDataValue,
    /// Any other code a server sent (read from the wire, never sent here).
    Other(u8),
}

impl Exception {
    /// Its code on the wire.
    pub fn code(self) -> u8 {
        match self {
            Self::IllegalFunction => 1,
            Self::IllegalDataAddress => 2,
            Self::IllegalDataValue => 3,
            Self::Other(c) => c,
        }
    }

    /// The code read from the wire.
    pub fn from_code(c: u8) -> Self {
        match c {
            1 => Self::IllegalFunction,
            2 => Self::IllegalDataAddress,
            3 => Self::IllegalDataValue,
            c => Self::Other(c),
        }
    }
}

impl std::fmt::Display for Exception {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::IllegalFunction => f.write_str("exception 0x01 illegal function"),
            Self::IllegalDataAddress => f.write_str("exception 0x02 illegal data address"),
            Self::IllegalDataValue => f.write_str("exception 0x03 illegal data value"),
            Self::Other(c) => write!(f, "exception 0x{c:02X}"),
        }
    }
}

/// A request PDU the server understood.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Request {
    /// 0x03 or 0x04: `count` registers from `address` of the holding or input table.
    Read {
        /// [`READ_HOLDING`] or [`READ_INPUT`].
        function: u8,
        /// The first register's address (0-based, as on the wire).
        address: u16,
        /// 1–125.
        count: u16,
    },
    /// 0x06: one holding register.
    WriteSingle {
        /// Its address.
        address: u16,
        /// Its new value.
        value: u16,
    },
    /// 0x10: consecutive holding registers.
    WriteMultiple {
        /// The first one's address.
        address: u16,
        /// 1–123 values.
        values: Vec<u16>,
    },
}

impl Request {
    /// Decodes a request PDU; a malformed one is the exception its server answers (function
    /// code, exception), per §6: an unknown function 0x01, a wrong quantity or byte count 0x03.
    pub fn decode(pdu: &[u8]) -> Result<Self, (u8, Exception)> {
        let Some(&function) = pdu.first() else {
            return Err((0, Exception::IllegalFunction));
        };
        let word = |i: usize| -> Option<u16> {
            Some(u16::from_be_bytes([*pdu.get(i)?, *pdu.get(i + 1)?]))
        };
        let bad = Err((function, Exception::IllegalDataValue));
        match function {
            READ_HOLDING | READ_INPUT => {
                let (Some(address), Some(count), 5) = (word(1), word(3), pdu.len()) else {
                    return bad;
                };
                if !(1..=MAX_READ).contains(&count) {
                    return bad;
                }
                Ok(Self::Read {
                    function,
                    address,
                    count,
                })
            }
            WRITE_SINGLE => {
                let (Some(address), Some(value), 5) = (word(1), word(3), pdu.len()) else {
                    return bad;
                };
                Ok(Self::WriteSingle { address, value })
            }
            WRITE_MULTIPLE => {
                let (Some(address), Some(count), Some(&bytes)) = (word(1), word(3), pdu.get(5))
                else {
                    return bad;
                };
                if !(1..=MAX_WRITE).contains(&count)
                    || usize::from(bytes) != 2 * usize::from(count)
                    || pdu.len() != 6 + usize::from(bytes)
                {
                    return bad;
                }
                let values = (0..usize::from(count))
                    .filter_map(|i| word(6 + 2 * i))
                    .collect();
                Ok(Self::WriteMultiple { address, values })
            }
            f => Err((f, Exception::IllegalFunction)),
        }
    }

    /// Appends the PDU; a request beyond the spec's quantities is cut to them.
    pub fn encode_into(&self, out: &mut Vec<u8>) {
        match self {
            Self::Read {
                function,
                address,
                count,
            } => {
                out.push(*function);
                out.extend_from_slice(&address.to_be_bytes());
                out.extend_from_slice(&(*count).clamp(1, MAX_READ).to_be_bytes());
            }
            Self::WriteSingle { address, value } => {
                out.push(WRITE_SINGLE);
                out.extend_from_slice(&address.to_be_bytes());
                out.extend_from_slice(&value.to_be_bytes());
            }
            Self::WriteMultiple { address, values } => {
                let values = &values[..values.len().min(usize::from(MAX_WRITE))];
                out.push(WRITE_MULTIPLE);
                out.extend_from_slice(&address.to_be_bytes());
                out.extend_from_slice(&(values.len() as u16).to_be_bytes());
                out.push((2 * values.len()) as u8);
                for v in values {
                    out.extend_from_slice(&v.to_be_bytes());
                }
            }
        }
    }

    /// Its function code.
    pub fn function(&self) -> u8 {
        match self {
            Self::Read { function, .. } => *function,
            Self::WriteSingle { .. } => WRITE_SINGLE,
            Self::WriteMultiple { .. } => WRITE_MULTIPLE,
        }
    }
}

/// A response PDU, as the client reads it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Response {
    /// 0x03/0x04: the registers read.
    Registers {
        /// The function answered.
        function: u8,
        /// The values, in address order.
        values: Vec<u16>,
    },
    /// 0x06 or 0x10: the write's echo (address, and value or quantity).
    Written {
        /// The function answered.
        function: u8,
        /// The address written.
        address: u16,
        /// 0x06: the value; 0x10: the quantity.
        value: u16,
    },
    /// The function code with its high bit set, and the exception.
    Exception {
        /// The function refused (high bit cleared).
        function: u8,
        /// Why.
        exception: Exception,
    },
}

impl Response {
    /// Decodes a response PDU; None when it is none a server of these functions sends.
    pub fn decode(pdu: &[u8]) -> Option<Self> {
        let &function = pdu.first()?;
        let word = |i: usize| -> Option<u16> {
            Some(u16::from_be_bytes([*pdu.get(i)?, *pdu.get(i + 1)?]))
        };
        match function {
            READ_HOLDING | READ_INPUT => {
                let n = usize::from(*pdu.get(1)?);
                if n % 2 != 0 || pdu.len() != 2 + n || n > 2 * usize::from(MAX_READ) {
                    return None;
                }
                let values = (0..n / 2).filter_map(|i| word(2 + 2 * i)).collect();
                Some(Self::Registers { function, values })
            }
            WRITE_SINGLE | WRITE_MULTIPLE if pdu.len() == 5 => Some(Self::Written {
                function,
                address: word(1)?,
                value: word(3)?,
            }),
            f if f & 0x80 != 0 && pdu.len() == 2 => Some(Self::Exception {
                function: f & 0x7F,
                exception: Exception::from_code(pdu[1]),
            }),
            _ => None,
        }
    }

    /// Appends the PDU.
    pub fn encode_into(&self, out: &mut Vec<u8>) {
        match self {
            Self::Registers { function, values } => {
                let values = &values[..values.len().min(usize::from(MAX_READ))];
                out.push(*function);
                out.push((2 * values.len()) as u8);
                for v in values {
                    out.extend_from_slice(&v.to_be_bytes());
                }
            }
            Self::Written {
                function,
                address,
                value,
            } => {
                out.push(*function);
                out.extend_from_slice(&address.to_be_bytes());
                out.extend_from_slice(&value.to_be_bytes());
            }
            Self::Exception {
                function,
                exception,
            } => {
                out.push(function | 0x80);
                out.push(exception.code());
            }
        }
    }
}

/// CRC-16/MODBUS (poly 0xA001 reflected, init 0xFFFF), sent low byte first.
pub fn crc16(bytes: &[u8]) -> u16 {
    const CRC: crc::Crc<u16> = crc::Crc::<u16>::new(&crc::CRC_16_MODBUS);
    CRC.checksum(bytes)
}

/// One ADU taken off the line: its unit id, its PDU, and (TCP) its transaction id.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Adu {
    /// MBAP's transaction id (0 on RTU, which has none).
    pub transaction: u16,
    /// The unit (slave) addressed, or answering.
    pub unit: u8,
    /// The PDU: function code and data.
    pub pdu: Vec<u8>,
}

/// Appends an ADU in `framing`.
pub fn encode_adu(framing: Framing, transaction: u16, unit: u8, pdu: &[u8], out: &mut Vec<u8>) {
    let pdu = &pdu[..pdu.len().min(MAX_PDU)];
    match framing {
        Framing::Tcp => {
            out.extend_from_slice(&transaction.to_be_bytes());
            out.extend_from_slice(&[0, 0]);
            out.extend_from_slice(&(pdu.len() as u16 + 1).to_be_bytes());
            out.push(unit);
            out.extend_from_slice(pdu);
        }
        Framing::Rtu => {
            let start = out.len();
            out.push(unit);
            out.extend_from_slice(pdu);
            let crc = crc16(&out[start..]);
            out.extend_from_slice(&crc.to_le_bytes());
        }
    }
}

/// What a framer dropped.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default)]
pub struct FramerCounters {
    /// TCP: headers with a protocol id other than 0 or a length outside 2–254 (the stream's
    /// framing is lost: everything buffered is dropped).
    pub bad_headers: u64,
    /// RTU: frames whose CRC did not check (at a silence, or at the length their function
    /// implies).
    pub bad_crc: u64,
    /// Bytes dropped finding the next frame (after a bad header or CRC, or too short to be
    /// one).
    pub dropped_bytes: u64,
}

/// Modbus TCP's ADUs out of one connection's byte stream: the MBAP length says where each
/// ends. A header no ADU has loses the stream's framing; the buffer is dropped and counted (a
/// TCP peer that sends one is broken, and what follows cannot be trusted either).
#[derive(Debug, Clone, Default)]
pub struct TcpFramer {
    buf: Vec<u8>,
    /// What was dropped.
    pub counters: FramerCounters,
}

impl TcpFramer {
    /// Feeds bytes; calls `on_adu` with each complete ADU. Holds at most one ADU's bytes.
    pub fn push(&mut self, mut bytes: &[u8], mut on_adu: impl FnMut(Adu)) {
        while !bytes.is_empty() {
            let room = MAX_TCP_ADU - self.buf.len();
            let (now, later) = bytes.split_at(bytes.len().min(room));
            self.buf.extend_from_slice(now);
            bytes = later;
            loop {
                if self.buf.len() < 7 {
                    break;
                }
                let protocol = u16::from_be_bytes([self.buf[2], self.buf[3]]);
                let length = usize::from(u16::from_be_bytes([self.buf[4], self.buf[5]]));
                if protocol != 0 || !(2..=MAX_PDU + 1).contains(&length) {
                    self.counters.bad_headers += 1;
                    self.counters.dropped_bytes += self.buf.len() as u64;
                    self.buf.clear();
                    break;
                }
                let total = 6 + length;
                if self.buf.len() < total {
                    break;
                }
                on_adu(Adu {
                    transaction: u16::from_be_bytes([self.buf[0], self.buf[1]]),
                    unit: self.buf[6],
                    pdu: self.buf[7..total].to_vec(),
                });
                self.buf.drain(..total);
            }
        }
    }

    /// Bytes of an unfinished ADU held.
    pub fn buffered(&self) -> usize {
        self.buf.len()
    }
}

/// Which side of the line an [`RtuFramer`] is on: what the frames it reads are, which decides
/// the length a function code implies.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RtuReads {
    /// A server's framer: requests.
    Requests,
    /// A client's framer: responses.
    Responses,
}

/// RTU's frames out of a serial line's bytes and the times they came. A frame ends at 3.5
/// characters of silence (the specification's rule, judged on the times fed: bytes fed at
/// `now_s` more than t3.5 after the last ones start a new frame, and [`RtuFramer::poll`] ends
/// one when nothing came for t3.5), or as soon as it holds the length its function code implies
/// with a CRC that checks: a pty or a USB adapter hands over bytes in chunks whose times say
/// little, and a lockstep rig has no silence to wait for. A frame whose CRC fails is dropped
/// whole at a silence; one found by its length that fails loses its first byte and the rest is
/// tried again (bounded: at most [`MAX_RTU_ADU`] bytes are held).
#[derive(Debug, Clone)]
pub struct RtuFramer {
    reads: RtuReads,
    t35_s: f64,
    buf: Vec<u8>,
    last_byte_s: Option<f64>,
    /// After a CRC failure and until a good frame or a silence: bytes that start no frame of a
    /// known length are dropped one by one (the line's framing is being found again).
    resyncing: bool,
    /// What was dropped.
    pub counters: FramerCounters,
}

impl RtuFramer {
    /// A framer for `reads` with the silence `t35_s` (see [`ModbusConfig::t35_s`]).
    pub fn new(reads: RtuReads, t35_s: f64) -> Self {
        Self {
            reads,
            t35_s,
            buf: Vec::with_capacity(MAX_RTU_ADU),
            last_byte_s: None,
            resyncing: false,
            counters: FramerCounters::default(),
        }
    }

    /// The frame's length its first bytes imply, when they say it.
    fn implied_len(&self) -> Option<usize> {
        let f = *self.buf.get(1)?;
        match (self.reads, f) {
            (RtuReads::Requests, READ_HOLDING | READ_INPUT | WRITE_SINGLE) => Some(8),
            (RtuReads::Requests, WRITE_MULTIPLE) => Some(9 + usize::from(*self.buf.get(6)?)),
            (RtuReads::Responses, READ_HOLDING | READ_INPUT) => {
                Some(5 + usize::from(*self.buf.get(2)?))
            }
            (RtuReads::Responses, WRITE_SINGLE | WRITE_MULTIPLE) => Some(8),
            (RtuReads::Responses, f) if f & 0x80 != 0 => Some(5),
            _ => None,
        }
    }

    fn crc_ok(frame: &[u8]) -> bool {
        frame.len() >= 4 && {
            let (body, crc) = frame.split_at(frame.len() - 2);
            crc16(body).to_le_bytes() == [crc[0], crc[1]]
        }
    }

    fn emit(frame: &[u8], on_adu: &mut impl FnMut(Adu)) {
        on_adu(Adu {
            transaction: 0,
            unit: frame[0],
            pdu: frame[1..frame.len() - 2].to_vec(),
        });
    }

    /// The frame held ends here (a silence): taken if its CRC checks, else dropped and counted.
    fn end_frame(&mut self, on_adu: &mut impl FnMut(Adu)) {
        if self.buf.is_empty() {
            return;
        }
        if Self::crc_ok(&self.buf) {
            Self::emit(&self.buf, on_adu);
        } else {
            self.counters.bad_crc += 1;
            self.counters.dropped_bytes += self.buf.len() as u64;
        }
        self.buf.clear();
        self.resyncing = false;
    }

    /// Takes the frames the buffer holds by their implied lengths.
    fn take_by_length(&mut self, on_adu: &mut impl FnMut(Adu)) {
        loop {
            let Some(n) = self.implied_len() else {
                if self.resyncing && self.buf.len() >= 2 {
                    self.counters.dropped_bytes += 1;
                    self.buf.remove(0);
                    continue;
                }
                return;
            };
            if !(4..=MAX_RTU_ADU).contains(&n) {
                self.counters.dropped_bytes += 1;
                self.buf.remove(0);
                continue;
            }
            if self.buf.len() < n {
                return;
            }
            if Self::crc_ok(&self.buf[..n]) {
                Self::emit(&self.buf[..n], on_adu);
                self.buf.drain(..n);
                self.resyncing = false;
            } else {
                if !self.resyncing {
                    self.counters.bad_crc += 1;
                }
                self.resyncing = true;
                self.counters.dropped_bytes += 1;
                self.buf.remove(0);
            }
        }
    }

    /// Ends the frame held if nothing has come for t3.5 by `now_s`.
    pub fn poll(&mut self, now_s: f64, mut on_adu: impl FnMut(Adu)) {
        if self
            .last_byte_s
            .is_some_and(|t| now_s - t > self.t35_s && !self.buf.is_empty())
        {
            self.end_frame(&mut on_adu);
        }
    }

    /// Feeds bytes that came at `now_s`; calls `on_adu` with each complete frame.
    pub fn push(&mut self, bytes: &[u8], now_s: f64, mut on_adu: impl FnMut(Adu)) {
        self.poll(now_s, &mut on_adu);
        for &b in bytes {
            if self.buf.len() >= MAX_RTU_ADU {
                // Longer than any frame and no silence: the start of it is no frame's.
                self.counters.dropped_bytes += 1;
                self.buf.remove(0);
                self.take_by_length(&mut on_adu);
            }
            self.buf.push(b);
            if self.buf.len() >= 4 {
                self.take_by_length(&mut on_adu);
            }
        }
        if !bytes.is_empty() {
            self.last_byte_s = Some(now_s);
        }
    }

    /// When the frame held ends by silence, if one is held (for a shell's timer).
    pub fn silence_due_s(&self) -> Option<f64> {
        (!self.buf.is_empty())
            .then_some(self.last_byte_s.map(|t| t + self.t35_s))
            .flatten()
    }

    /// Bytes of an unfinished frame held.
    pub fn buffered(&self) -> usize {
        self.buf.len()
    }
}

/// Either framing's framer, as one side of a link uses it.
#[derive(Debug, Clone)]
pub enum Framer {
    /// MBAP.
    Tcp(TcpFramer),
    /// RTU.
    Rtu(RtuFramer),
}

impl Framer {
    /// The framer of `framing`, reading `reads` (RTU's lengths), with `cfg`'s t3.5.
    pub fn new(framing: Framing, reads: RtuReads, cfg: &ModbusConfig) -> Self {
        match framing {
            Framing::Tcp => Self::Tcp(TcpFramer::default()),
            Framing::Rtu => Self::Rtu(RtuFramer::new(reads, cfg.t35_s())),
        }
    }

    /// Feeds bytes that came at `now_s`.
    pub fn push(&mut self, bytes: &[u8], now_s: f64, on_adu: impl FnMut(Adu)) {
        match self {
            Self::Tcp(f) => f.push(bytes, on_adu),
            Self::Rtu(f) => f.push(bytes, now_s, on_adu),
        }
    }

    /// What it dropped.
    pub fn counters(&self) -> FramerCounters {
        match self {
            Self::Tcp(f) => f.counters,
            Self::Rtu(f) => f.counters,
        }
    }
}
