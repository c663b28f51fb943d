//! The truth record: one row per integration step, optionally written as CSV, always hashed so
//! runs can be compared for bit-identity. The hash is SHA-256 over the header line and then
//! every value of every row as its IEEE-754 bits, little-endian (formatting floats as text
//! for the hash cost more than the physics). The CSV writes floats in Rust's shortest
//! round-trip form, so the CSV holds the same bits.

use sha2::{Digest, Sha256};
use std::fmt::Write as _;
use std::io::{self, Write};

/// One jet's columns.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct JetRow {
    /// Thrust commanded f_des, N (the command held during the step).
    pub thrust_cmd_n: f64,
    /// Thrust developed f, N (after the Fig. 4 chain and the inflow; 0 for a lost jet).
    pub thrust_n: f64,
    /// Azimuth commanded φ_des, rad (the command held during the step).
    pub azimuth_cmd_rad: f64,
    /// Azimuth φ reached, rad, wrapped to (−π, π].
    pub azimuth_rad: f64,
    /// Shaft speed n_sh, rpm (the edge unit of Table 1; the state holds rad/s).
    pub shaft_speed_rpm: f64,
    /// Diesel engine torque T_eng, N m.
    pub engine_torque_nm: f64,
    /// Input (engine) power p_i, kW.
    pub power_kw: f64,
    /// ∫|p_i| dt since the start, kJ (the jet's share of Ē, (25)).
    pub energy_kj: f64,
}

/// One row of the truth record. Pose in {I}, velocities in {B}, loads in {B}.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct TruthRow {
    /// Simulated time, s.
    pub t_s: f64,
    /// x of the CM G in {I}, m.
    pub x_m: f64,
    /// y of the CM G in {I}, m.
    pub y_m: f64,
    /// ψ wrapped to (−π, π].
    pub psi_rad: f64,
    /// Surge velocity u, m/s.
    pub u_mps: f64,
    /// Sway velocity v, m/s.
    pub v_mps: f64,
    /// Yaw rate r, rad/s.
    pub r_radps: f64,
    /// The jets A, B, C.
    pub jets: [JetRow; 3],
    /// q_wind of (8d) from (15), in {B}: (f_x N, f_y N, n_z N m).
    pub wind_load: [f64; 3],
    /// q_wat of (8a) from (5)–(6), in {B}: (f_x N, f_y N, n_z N m).
    pub water_load: [f64; 3],
    /// True wind speed, m/s.
    pub wind_speed_mps: f64,
    /// Direction the wind blows toward, rad from east counter-clockwise, in {I}.
    pub wind_direction_rad: f64,
    /// Sea current speed, m/s.
    pub current_speed_mps: f64,
    /// Direction the current flows toward, rad from east counter-clockwise, in {I}.
    pub current_direction_rad: f64,
    /// Wave elevation ζ of (14) at the CM's position, m.
    pub wave_elevation_m: f64,
}

/// The CSV header line (with its newline): the columns of [`TruthRow::values`] in order, the
/// jets' columns prefixed `A_`, `B_`, `C_`. It is hashed first, so a change of columns changes
/// every trajectory hash.
pub fn csv_header() -> String {
    let mut h = String::from("t_s,x_m,y_m,psi_rad,u_mps,v_mps,r_radps");
    for j in platform::JETS {
        for c in [
            "thrust_cmd_n",
            "thrust_n",
            "azimuth_cmd_rad",
            "azimuth_rad",
            "shaft_speed_rpm",
            "engine_torque_nm",
            "power_kw",
            "energy_kj",
        ] {
            let _ = write!(h, ",{j}_{c}");
        }
    }
    h.push_str(",wind_fx_n,wind_fy_n,wind_nz_nm,water_fx_n,water_fy_n,water_nz_nm");
    h.push_str(",wind_speed_mps,wind_direction_rad,current_speed_mps,current_direction_rad,wave_elevation_m\n");
    h
}

/// Number of columns of a row.
pub const COLUMNS: usize = 7 + 3 * 8 + 6 + 5;

impl TruthRow {
    /// The row's values in column order (see [`csv_header`]).
    pub fn values(&self) -> [f64; COLUMNS] {
        let mut v = [0.0; COLUMNS];
        v[..7].copy_from_slice(&[
            self.t_s,
            self.x_m,
            self.y_m,
            self.psi_rad,
            self.u_mps,
            self.v_mps,
            self.r_radps,
        ]);
        for (i, j) in self.jets.iter().enumerate() {
            v[7 + 8 * i..15 + 8 * i].copy_from_slice(&[
                j.thrust_cmd_n,
                j.thrust_n,
                j.azimuth_cmd_rad,
                j.azimuth_rad,
                j.shaft_speed_rpm,
                j.engine_torque_nm,
                j.power_kw,
                j.energy_kj,
            ]);
        }
        v[31..34].copy_from_slice(&self.wind_load);
        v[34..37].copy_from_slice(&self.water_load);
        v[37..].copy_from_slice(&[
            self.wind_speed_mps,
            self.wind_direction_rad,
            self.current_speed_mps,
            self.current_direction_rad,
            self.wave_elevation_m,
        ]);
        v
    }

    /// The inverse of [`TruthRow::values`] (for reading a truth CSV back); None when `v`
    /// has the wrong number of columns.
    pub fn from_values(v: &[f64]) -> Option<Self> {
        if v.len() != COLUMNS {
            return None;
        }
        let jet = |i: usize| {
            let j = &v[7 + 8 * i..15 + 8 * i];
            JetRow {
                thrust_cmd_n: j[0],
                thrust_n: j[1],
                azimuth_cmd_rad: j[2],
                azimuth_rad: j[3],
                shaft_speed_rpm: j[4],
                engine_torque_nm: j[5],
                power_kw: j[6],
                energy_kj: j[7],
            }
        };
        Some(Self {
            t_s: v[0],
            x_m: v[1],
            y_m: v[2],
            psi_rad: v[3],
            u_mps: v[4],
            v_mps: v[5],
            r_radps: v[6],
            jets: [jet(0), jet(1), jet(2)],
            wind_load: [v[31], v[32], v[33]],
            water_load: [v[34], v[35], v[36]],
            wind_speed_mps: v[37],
            wind_direction_rad: v[38],
            current_speed_mps: v[39],
            current_direction_rad: v[40],
            wave_elevation_m: v[41],
        })
    }

    /// Appends the row to `out` as one CSV line, floats in shortest round-trip form.
    pub fn write_csv(&self, out: &mut String) {
        for (i, v) in self.values().iter().enumerate() {
            let _ = write!(out, "{}{v}", if i == 0 { "" } else { "," });
        }
        out.push('\n');
    }
}

/// Hashes every row and, optionally, writes it. A write that fails (a full disk) stops the
/// file there and is kept ([`TruthRecorder::sink_error`]): the record and its hash go on, as
/// the run does (a log is not the run).
pub struct TruthRecorder {
    hasher: Sha256,
    sink: Option<Box<dyn Write + Send>>,
    sink_error: Option<io::Error>,
    line: String,
    rows: u64,
}

impl TruthRecorder {
    /// Starts a record: hashes the header and, with a `sink`, writes it there.
    pub fn new(sink: Option<Box<dyn Write + Send>>) -> io::Result<Self> {
        let mut r = Self {
            hasher: Sha256::new(),
            sink,
            sink_error: None,
            line: String::with_capacity(1024),
            rows: 0,
        };
        let header = csv_header();
        r.hasher.update(header.as_bytes());
        if let Some(s) = r.sink.as_mut() {
            s.write_all(header.as_bytes())?;
        }
        Ok(r)
    }

    /// Adds one row to the hash and, with a sink, writes it as CSV.
    pub fn record(&mut self, row: &TruthRow) -> io::Result<()> {
        let mut bytes = [0u8; COLUMNS * 8];
        for (chunk, v) in bytes.chunks_exact_mut(8).zip(row.values()) {
            chunk.copy_from_slice(&v.to_bits().to_le_bytes());
        }
        self.hasher.update(bytes);
        self.rows += 1;
        if let Some(s) = self.sink.as_mut() {
            self.line.clear();
            row.write_csv(&mut self.line);
            if let Err(e) = s.write_all(self.line.as_bytes()) {
                self.stop_sink(e);
            }
        }
        Ok(())
    }

    fn stop_sink(&mut self, e: io::Error) {
        tracing::error!("the truth log: {e}: it stops here; the run goes on");
        self.sink = None;
        self.sink_error.get_or_insert(e);
    }

    /// The first write to the sink that failed, if one did (the file holds what came before).
    pub fn sink_error(&self) -> Option<&io::Error> {
        self.sink_error.as_ref()
    }

    /// Rows recorded so far (the header not counted).
    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// Flushes the sink; returns the hex SHA-256 of everything recorded and the first write
    /// to the sink that failed, if one did.
    pub fn finish(mut self) -> (String, Option<io::Error>) {
        if let Some(Err(e)) = self.sink.as_mut().map(|s| s.flush()) {
            self.stop_sink(e);
        }
        let hash = self
            .hasher
            .finalize()
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect();
        (hash, self.sink_error)
    }
}

/// A buffered file for the truth record's CSV.
pub fn csv_file(path: &std::path::Path) -> io::Result<Box<dyn io::Write + Send>> {
    Ok(Box::new(io::BufWriter::new(std::fs::File::create(path)?)))
}
