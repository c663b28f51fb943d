//! The plant's part of a run's MCAP log (see `record::mcap_log`): every integration step's
//! truth and pose, the sentences as published with the antenna's true position, and every
//! command as applied. Log times: the scenario's UTC date and time plus simulated time.

use std::path::Path;

use protocol::nmea::LineFramer;
use record::mcap_log::{
    COMMAND_APPLIED, GPS_PUBLISHED, GPS_PUBLISHED_FIX, McapLog, McapLogError, TRUTH, TRUTH_POSE,
    location_fix, planar_pose,
};

use crate::gps::Epoch;
use crate::run::PlantRun;
use crate::truth::TruthRow;

/// The MCAP log of one plant run, being written: truth rows, published sentences and applied
/// commands on the topics of `record::mcap_log`.
pub struct PlantLog {
    log: McapLog,
    applied: u64,
}

/// A truth row as the `dp_hil.TruthState` message.
pub fn truth_message(r: &TruthRow) -> serde_json::Value {
    let jets: Vec<serde_json::Value> = r
        .jets
        .iter()
        .map(|j| {
            serde_json::json!({
                "thrust_cmd_n": j.thrust_cmd_n,
                "thrust_n": j.thrust_n,
                "azimuth_cmd_rad": j.azimuth_cmd_rad,
                "azimuth_rad": j.azimuth_rad,
                "shaft_speed_rpm": j.shaft_speed_rpm,
                "engine_torque_nm": j.engine_torque_nm,
                "power_kw": j.power_kw,
                "energy_kj": j.energy_kj,
            })
        })
        .collect();
    serde_json::json!({
        "t_s": r.t_s,
        "x_m": r.x_m,
        "y_m": r.y_m,
        "psi_rad": r.psi_rad,
        "u_mps": r.u_mps,
        "v_mps": r.v_mps,
        "r_radps": r.r_radps,
        "jets": jets,
        "disturbances": {
            "wind_load": r.wind_load,
            "water_load": r.water_load,
            "wind_speed_mps": r.wind_speed_mps,
            "wind_direction_rad": r.wind_direction_rad,
            "current_speed_mps": r.current_speed_mps,
            "current_direction_rad": r.current_direction_rad,
            "wave_elevation_m": r.wave_elevation_m,
        },
    })
}

impl PlantLog {
    /// Creates the MCAP file at `path` (replacing one there).
    pub fn create(path: &Path) -> Result<Self, McapLogError> {
        Ok(Self {
            log: McapLog::create(path)?,
            applied: 0,
        })
    }

    /// One step's row (at UTC `t_ns`); and, when `applied` holds the fix a command applied
    /// since the last row answered, that command (the row's commanded thrusts and azimuths
    /// are what the jets now hold).
    pub fn on_step(
        &mut self,
        t_ns: u64,
        row: &TruthRow,
        applied: Option<Option<u32>>,
    ) -> Result<(), McapLogError> {
        self.log.write(&TRUTH, t_ns, &truth_message(row))?;
        self.log.write(
            &TRUTH_POSE,
            t_ns,
            &planar_pose(t_ns, "local", row.x_m, row.y_m, row.psi_rad),
        )?;
        if let Some(fix_time_ms) = applied {
            self.log.write(
                &COMMAND_APPLIED,
                t_ns,
                &serde_json::json!({
                    "fix_time_ms": fix_time_ms,
                    "thrust_n": row.jets.map(|j| j.thrust_cmd_n),
                    "azimuth_rad": row.jets.map(|j| j.azimuth_cmd_rad),
                }),
            )?;
        }
        Ok(())
    }

    /// [`Self::on_step`] for a run's shell: the time and the applied command from `run`.
    pub fn on_run_step(&mut self, run: &PlantRun, row: &TruthRow) -> Result<(), McapLogError> {
        let applied = run.command_counters().applied;
        let new = (applied > self.applied).then(|| run.last_applied_fix_ms());
        self.applied = applied;
        self.on_step(run.utc_ns(row.t_s), row, new)
    }

    /// A published epoch (at UTC `t_ns`): each sentence, and the antenna's true position.
    pub fn on_publish(&mut self, t_ns: u64, epoch: &Epoch) -> Result<(), McapLogError> {
        let t = t_ns;
        let mut result = Ok(());
        let log = &mut self.log;
        let mut framer = LineFramer::new();
        for part in [&epoch.position, &epoch.heading] {
            framer.push(part, |line| {
                if result.is_ok() {
                    let text = String::from_utf8_lossy(line);
                    result = log.write(&GPS_PUBLISHED, t, &serde_json::json!({ "text": text }));
                }
            });
        }
        result?;
        self.log.write(
            &GPS_PUBLISHED_FIX,
            t,
            &location_fix(
                t,
                "antenna",
                epoch.lat_deg,
                epoch.lon_deg,
                epoch.altitude_m,
                None,
            ),
        )
    }

    /// Writes the summary and index and closes the file; returns the number of messages written.
    pub fn finish(self) -> Result<u64, McapLogError> {
        self.log.finish()
    }
}
