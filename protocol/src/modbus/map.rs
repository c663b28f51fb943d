//! The jets' register map: the one table of every register's address, unit, scaling, range
//! and access. The server answers by it, the client writes by it, and README's table ("Standard
//! jet interfaces: Modbus") is [`markdown_table`]'s output, checked by a test.
//!
//! Why these units: thrust in units of 10 N is a physical quantity both ends read alike with
//! no full scale to agree on (a % of maximum would change meaning with a bigger jet), 10 N is
//! 0.05 % of the paper's 20 kN bollard thrust, and a u16 holds up to 655 kN. Azimuth in 0.01°,
//! unsigned 0–35 999: one convention for demand and feedback, no two's complement for a PLC to
//! get wrong, and 0.01° is finer than any azimuth drive's encoder.

/// Which table a register is in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Table {
    /// Holding registers (0x03 read, 0x06 and 0x10 write).
    Holding,
    /// Input registers (0x04 read).
    Input,
}

/// Who may write it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Access {
    /// Read and write.
    ReadWrite,
    /// Read only.
    Read,
}

/// The values a register takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Range {
    /// Fixed bounds, inclusive.
    Fixed(u16, u16),
    /// 0 to the jets' rated thrust in 10 N (input register 12: 2000 for Table 1's 20 kN).
    UpToRated,
}

/// One register.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Register {
    /// Its table.
    pub table: Table,
    /// Its address on the wire (0-based; mbpoll's and most PLCs' reference is this + 1).
    pub address: u16,
    /// Its name.
    pub name: &'static str,
    /// The unit of one count.
    pub unit: &'static str,
    /// SI value of one count (N, degrees, rpm, s; 1 for counts and bits).
    pub scale: f64,
    /// Its values.
    pub range: Range,
    /// Who may write it.
    pub access: Access,
    /// What it means.
    pub what: &'static str,
}

const fn reg(
    table: Table,
    address: u16,
    name: &'static str,
    unit: &'static str,
    scale: f64,
    range: Range,
    what: &'static str,
) -> Register {
    Register {
        table,
        address,
        name,
        unit,
        scale,
        range,
        access: match table {
            Table::Holding => Access::ReadWrite,
            Table::Input => Access::Read,
        },
        what,
    }
}

use Range::{Fixed, UpToRated};
use Table::{Holding, Input};

/// Holding registers' addresses.
pub mod hr {
    /// Jet `j`'s (0 A, 1 B, 2 C) thrust demand.
    pub const fn thrust(j: usize) -> u16 {
        2 * j as u16
    }
    /// Jet `j`'s azimuth demand.
    pub const fn azimuth(j: usize) -> u16 {
        2 * j as u16 + 1
    }
    /// The heartbeat.
    pub const HEARTBEAT: u16 = 6;
    /// The watchdog's time.
    pub const WATCHDOG: u16 = 7;
}

/// Input registers' addresses.
pub mod ir {
    /// Jet `j`'s shaft speed.
    pub const fn shaft_speed(j: usize) -> u16 {
        3 * j as u16
    }
    /// Jet `j`'s azimuth.
    pub const fn azimuth(j: usize) -> u16 {
        3 * j as u16 + 1
    }
    /// Jet `j`'s thrust.
    pub const fn thrust(j: usize) -> u16 {
        3 * j as u16 + 2
    }
    /// Status bits.
    pub const STATUS: u16 = 9;
    /// Watchdog trips.
    pub const WATCHDOG_TRIPS: u16 = 10;
    /// Requests refused.
    pub const REFUSED: u16 = 11;
    /// The rated thrust.
    pub const RATED_THRUST: u16 = 12;
}

/// Status bit: the watchdog has tripped and the jets are at zero thrust until the heartbeat
/// changes.
pub const STATUS_WATCHDOG_TRIPPED: u16 = 1;
/// Status bit: a demand has been written since power-up.
pub const STATUS_COMMANDED: u16 = 2;

/// Holding registers in the map: addresses 0 to this − 1.
pub const HOLDING_COUNT: u16 = 8;
/// Input registers in the map.
pub const INPUT_COUNT: u16 = 13;

const AZ: Range = Fixed(0, 35_999);
const DEMAND_T: &str = "thrust demand; more than rated: exception 0x03";
const DEMAND_A: &str = "azimuth demand φ of (7c), 0° along the jet's own x axis";

/// Every register, holding then input, by address.
pub const REGISTERS: [Register; (HOLDING_COUNT + INPUT_COUNT) as usize] = [
    reg(
        Holding,
        0,
        "A thrust demand",
        "10 N",
        10.0,
        UpToRated,
        DEMAND_T,
    ),
    reg(Holding, 1, "A azimuth demand", "0.01°", 0.01, AZ, DEMAND_A),
    reg(
        Holding,
        2,
        "B thrust demand",
        "10 N",
        10.0,
        UpToRated,
        DEMAND_T,
    ),
    reg(Holding, 3, "B azimuth demand", "0.01°", 0.01, AZ, DEMAND_A),
    reg(
        Holding,
        4,
        "C thrust demand",
        "10 N",
        10.0,
        UpToRated,
        DEMAND_T,
    ),
    reg(Holding, 5, "C azimuth demand", "0.01°", 0.01, AZ, DEMAND_A),
    reg(
        Holding,
        6,
        "heartbeat",
        "count",
        1.0,
        Fixed(0, 65_535),
        "the client changes it with every command (+1, wrapping); unchanged for the watchdog's time: zero thrust. A write that includes it answers the fix in lockstep",
    ),
    reg(
        Holding,
        7,
        "watchdog",
        "0.1 s",
        0.1,
        Fixed(1, 600),
        "the heartbeat watchdog's time (`[modbus] watchdog_s` at power-up, 30); 0 (off) is refused",
    ),
    reg(
        Input,
        0,
        "A shaft speed",
        "rpm",
        1.0,
        Fixed(0, 65_535),
        "achieved n_sh",
    ),
    reg(Input, 1, "A azimuth", "0.01°", 0.01, AZ, "achieved φ"),
    reg(
        Input,
        2,
        "A thrust",
        "10 N",
        10.0,
        Fixed(0, 65_535),
        "achieved f (negative reads 0)",
    ),
    reg(
        Input,
        3,
        "B shaft speed",
        "rpm",
        1.0,
        Fixed(0, 65_535),
        "achieved n_sh",
    ),
    reg(Input, 4, "B azimuth", "0.01°", 0.01, AZ, "achieved φ"),
    reg(
        Input,
        5,
        "B thrust",
        "10 N",
        10.0,
        Fixed(0, 65_535),
        "achieved f (negative reads 0)",
    ),
    reg(
        Input,
        6,
        "C shaft speed",
        "rpm",
        1.0,
        Fixed(0, 65_535),
        "achieved n_sh",
    ),
    reg(Input, 7, "C azimuth", "0.01°", 0.01, AZ, "achieved φ"),
    reg(
        Input,
        8,
        "C thrust",
        "10 N",
        10.0,
        Fixed(0, 65_535),
        "achieved f (negative reads 0)",
    ),
    reg(
        Input,
        9,
        "status",
        "bits",
        1.0,
        Fixed(0, 3),
        "bit 0: watchdog tripped (zero thrust until the heartbeat changes); bit 1: commanded since power-up",
    ),
    reg(
        Input,
        10,
        "watchdog trips",
        "count",
        1.0,
        Fixed(0, 65_535),
        "since power-up, wrapping",
    ),
    reg(
        Input,
        11,
        "requests refused",
        "count",
        1.0,
        Fixed(0, 65_535),
        "exceptions sent since power-up, wrapping",
    ),
    reg(
        Input,
        12,
        "rated thrust",
        "10 N",
        10.0,
        Fixed(0, 65_535),
        "the most a thrust demand may be (2000: Table 1's 20 kN)",
    ),
];

/// The register `address` of `table`, if the map has it.
pub fn register(table: Table, address: u16) -> Option<&'static Register> {
    REGISTERS
        .iter()
        .find(|r| r.table == table && r.address == address)
}

/// The map as README's Markdown table (one row a register).
pub fn markdown_table() -> String {
    let mut s = String::from(
        "| table | address | mbpoll ref | register | unit | range | access | what |\n\
         |---|---|---|---|---|---|---|---|\n",
    );
    for r in &REGISTERS {
        let table = match r.table {
            Table::Holding => "holding",
            Table::Input => "input",
        };
        let range = match r.range {
            Range::Fixed(a, b) => format!("{a}–{b}"),
            Range::UpToRated => "0–rated".into(),
        };
        let access = match r.access {
            Access::ReadWrite => "R/W",
            Access::Read => "R",
        };
        s += &format!(
            "| {table} | {} | {} | {} | {} | {range} | {access} | {} |\n",
            r.address,
            r.address + 1,
            r.name,
            r.unit,
            r.what
        );
    }
    s
}
