//! The controller's part of a run's MCAP log (see `record::mcap_log`): the sentences as it
//! received them, each fix's estimate, demand and allocation with the fix itself for the Map
//! panel, and every command as it was written. Log times are the fixes' UTC (the receivers'
//! clock, on the last RMC's date), so the controller's log and the plant's share one timeline.

use std::path::Path;

use protocol::nmea::LineFramer;
use record::mcap_log::{
    COMMAND_SENT, CONTROLLER, GPS_RECEIVED, GPS_RECEIVED_FIX, McapLog, McapLogError, location_fix,
};

use crate::control_loop::ControlLoop;

/// The controller's MCAP run log: the sentences received, each fix's internals and each
/// command sent, on the receivers' UTC clock.
pub struct ControllerLog {
    log: McapLog,
    framers: [LineFramer; 2],
    fixes: u64,
    frames: u64,
}

impl ControllerLog {
    /// Creates the log file at `path`.
    pub fn create(path: &Path) -> Result<Self, McapLogError> {
        Ok(Self {
            log: McapLog::create(path)?,
            framers: [LineFramer::new(), LineFramer::new()],
            fixes: 0,
            frames: 0,
        })
    }

    /// Logs the sentences of `bytes` from input `input` (0 position, 1 heading), once `core`
    /// has taken them: each at the time of the last fix (its own, for a GGA or RMC that made
    /// one).
    pub fn on_received(
        &mut self,
        core: &ControlLoop,
        input: usize,
        bytes: &[u8],
    ) -> Result<(), McapLogError> {
        let t = core.last_fix_utc_ns();
        let (log, framer) = (&mut self.log, &mut self.framers[input.min(1)]);
        let mut result = Ok(());
        framer.push(bytes, |line| {
            if result.is_ok() {
                let text = String::from_utf8_lossy(line);
                result = log.write(&GPS_RECEIVED, t, &serde_json::json!({ "text": text }));
            }
        });
        result
    }

    /// Logs what `core` produced since the last call: a fix's record, a command (`wire`: the
    /// bytes written for it).
    pub fn after(&mut self, core: &ControlLoop, wire: &[u8]) -> Result<(), McapLogError> {
        let c = core.counters;
        if c.fixes > self.fixes
            && let Some(r) = core.last_record.as_ref()
        {
            let t = core.last_fix_utc_ns();
            let a = &r.allocation;
            self.log.write(
                &CONTROLLER,
                t,
                &serde_json::json!({
                    "fix_time_s": r.fix_time_s,
                    "measured": r.measured.as_slice(),
                    "filtered": r.filtered.as_slice(),
                    "rate": r.rate.as_slice(),
                    "demanded": a.demanded.as_slice(),
                    "achieved": a.achieved.as_slice(),
                    "scale": a.scale,
                }),
            )?;
            self.log.write(
                &GPS_RECEIVED_FIX,
                t,
                &location_fix(t, "antenna", r.lat_deg, r.lon_deg, 0.0, None),
            )?;
        }
        self.fixes = c.fixes;
        if c.frames > self.frames
            && let Some(f) = core.last_command
        {
            let t = core.last_fix_utc_ns();
            let adam = core.config().jets_format == protocol::jets::JetsFormat::Adam4024;
            let text = if adam {
                String::from_utf8_lossy(wire).into_owned()
            } else {
                wire.iter().map(|b| format!("{b:02x}")).collect()
            };
            self.log.write(
                &COMMAND_SENT,
                t,
                &serde_json::json!({
                    "seq": f.seq,
                    "fix_time_ms": f.fix_time_ms,
                    "safe_state": f.flags & protocol::frame::FLAG_SAFE_STATE != 0,
                    "thrust_n": f.thrust_n,
                    "azimuth_rad": f.azimuth_rad,
                    "wire": text,
                }),
            )?;
        }
        self.frames = c.frames;
        Ok(())
    }

    /// Writes the log's summary and closes it; returns the messages written.
    pub fn finish(self) -> Result<u64, McapLogError> {
        self.log.finish()
    }
}
