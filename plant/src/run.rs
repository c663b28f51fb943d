//! A whole plant run as a sans-IO core: the physics, the emulated receivers, the command
//! intake, the truth record and the metrics. The process shell (or an in-process rig) calls
//! [`PlantRun::publish`] at each fix time, feeds command bytes to [`PlantRun::on_command_bytes`],
//! and steps the physics with [`PlantRun::step`].

use std::io::Write;

use serde::Serialize;

use crate::actuator::JetCommand;
use crate::commands::{CommandCounters, CommandIntake};
use crate::gps::{Epoch, GpsEmulator};
use crate::metrics::{MetricSummary, Metrics};
use crate::scenario::Scenario;
use crate::simulation::{Plant, PlantError};
use crate::truth::TruthRecorder;

/// The end-of-run summary, printed by the plant (and by `hil`). Units: SI, Ē in kJ.
#[derive(Debug, Clone, Serialize, serde::Deserialize)]
pub struct Summary {
    pub scenario: String,
    pub mode: String,
    pub transport: String,
    pub clock: String,
    pub omega_n: f64,
    pub seed: u64,
    pub sim_s: f64,
    pub wall_s: f64,
    pub fixes_sent: u64,
    pub commands_applied: u64,
    pub commands_rejected: u64,
    /// Ē, ē, PI, settling and the errors after it, as top-level keys.
    #[serde(flatten)]
    pub metrics: MetricSummary,
    pub trajectory_sha256: String,
    pub commands: CommandCounters,
    pub commands_clamped: u64,
    pub fixes_unanswered: u64,
    /// Publication jitter in real time, ms (p50, p99); absent in lockstep.
    pub publish_jitter_p50_ms: Option<f64>,
    pub publish_jitter_p99_ms: Option<f64>,
}

impl Summary {
    /// A few readable lines.
    pub fn human(&self) -> String {
        let opt = |v: Option<f64>, unit: &str| {
            v.map_or("never".to_string(), |v| format!("{v:.2} {unit}"))
        };
        format!(
            "scenario {} ({} / {} / {}), ω_n = {} rad/s, seed {}\n\
             simulated {:.1} s in {:.2} s wall; {} fixes sent, {} commands applied, {} rejected, {} clamped\n\
             Ē = {:.1} kJ per jet, ē = {:.3} m, PI = {:.4}\n\
             settled at {}; after that max position error {}, max heading error {}; in the second half {:.2} m, {:.2}°\n\
             trajectory sha256 {}",
            self.scenario,
            self.mode,
            self.transport,
            self.clock,
            self.omega_n,
            self.seed,
            self.sim_s,
            self.wall_s,
            self.fixes_sent,
            self.commands_applied,
            self.commands_rejected,
            self.commands_clamped,
            self.metrics.energy_avg_kj,
            self.metrics.pos_error_avg_m,
            self.metrics.pi,
            opt(self.metrics.settle_s, "s"),
            opt(self.metrics.max_pos_error_after_settle_m, "m"),
            opt(self.metrics.max_heading_error_after_settle_deg, "°"),
            self.metrics.max_pos_error_second_half_m,
            self.metrics.max_heading_error_second_half_deg,
            self.trajectory_sha256
        )
    }
}

pub struct PlantRun {
    pub scenario: Scenario,
    plant: Plant,
    gps: GpsEmulator,
    intake: CommandIntake,
    recorder: TruthRecorder,
    metrics: Metrics,
    steps_per_fix: u64,
    steps: u64,
    total_steps: u64,
    pending_fix_ms: Option<u32>,
    pub fixes_sent: u64,
    pub fixes_unanswered: u64,
}

impl PlantRun {
    pub fn new(
        scenario: &Scenario,
        truth_csv: Option<Box<dyn Write + Send>>,
    ) -> Result<Self, PlantError> {
        let plant = Plant::new(scenario)?;
        let h = plant.step_s();
        let recorder = TruthRecorder::new(truth_csv).map_err(PlantError::Io)?;
        Ok(Self {
            gps: GpsEmulator::new(&scenario.gps, &scenario.site),
            intake: CommandIntake::new(plant.model().jet.pump.max_thrust_n),
            metrics: Metrics::new(
                scenario.target.x_m,
                scenario.target.y_m,
                scenario.target.psi_deg.to_radians(),
                h,
                scenario.duration_s,
            ),
            steps_per_fix: scenario.steps_per_fix(),
            total_steps: (scenario.duration_s / h).round() as u64,
            steps: 0,
            pending_fix_ms: None,
            fixes_sent: 0,
            fixes_unanswered: 0,
            recorder,
            plant,
            scenario: scenario.clone(),
        })
    }

    pub fn plant(&self) -> &Plant {
        &self.plant
    }

    pub fn time(&self) -> f64 {
        self.plant.time()
    }

    pub fn done(&self) -> bool {
        self.steps >= self.total_steps
    }

    /// True when the current time is a fix time (every 1/rate s).
    pub fn is_fix_time(&self) -> bool {
        self.steps.is_multiple_of(self.steps_per_fix)
    }

    pub fn steps_per_fix(&self) -> u64 {
        self.steps_per_fix
    }

    /// The sentences for now; the run then expects the command answering this fix.
    pub fn publish(&mut self) -> Epoch {
        let e = self.gps.epoch(self.plant.time(), self.plant.state());
        if self.pending_fix_ms.is_some() {
            self.fixes_unanswered += 1;
        }
        self.pending_fix_ms = Some(e.fix_time_ms);
        self.intake.published(e.fix_time_ms);
        self.fixes_sent += 1;
        e
    }

    /// Has the last published fix been answered?
    pub fn answered(&self) -> bool {
        self.pending_fix_ms.is_none()
    }

    /// Decodes command bytes and applies what is accepted; returns true when one of them
    /// answered the pending fix.
    pub fn on_command_bytes(&mut self, bytes: &[u8]) -> bool {
        let mut answered = false;
        let (plant, pending) = (&mut self.plant, &mut self.pending_fix_ms);
        self.intake.push(bytes, |a| {
            plant.set_command(a.command);
            if *pending == Some(a.fix_time_ms) && !a.safe_state {
                *pending = None;
                answered = true;
            }
        });
        answered
    }

    /// The jets' watchdog: command every jet to idle (keeping azimuths).
    pub fn idle_jets(&mut self) {
        let c = *self.plant.command();
        self.plant.set_command(JetCommand {
            thrust_n: [0.0; 3],
            azimuth_rad: c.azimuth_rad,
        });
    }

    /// One physics step, recorded; returns the row recorded (the state the step started from).
    pub fn step(&mut self) -> std::io::Result<crate::truth::TruthRow> {
        let row = self.plant.step();
        self.metrics.record(&row);
        self.recorder.record(&row)?;
        self.steps += 1;
        Ok(row)
    }

    pub fn metrics(&self) -> MetricSummary {
        self.metrics.summary()
    }

    pub fn command_counters(&self) -> CommandCounters {
        self.intake.counters
    }

    /// Closes the truth record (its last row at the final time) and builds the summary.
    pub fn finish(
        mut self,
        mode: &str,
        transport: &str,
        clock: &str,
        wall_s: f64,
    ) -> std::io::Result<Summary> {
        self.recorder.record(&self.plant.truth_row())?;
        let m = self.metrics.summary();
        let c = self.intake.counters;
        Ok(Summary {
            scenario: self.scenario.name.clone(),
            mode: mode.into(),
            transport: transport.into(),
            clock: clock.into(),
            omega_n: self.scenario.omega_n,
            seed: self.scenario.seed,
            sim_s: self.plant.time(),
            wall_s,
            fixes_sent: self.fixes_sent,
            commands_applied: c.applied,
            commands_rejected: c.rejected(),
            metrics: m,
            trajectory_sha256: self.recorder.finish()?,
            commands: c,
            commands_clamped: c.clamped,
            fixes_unanswered: self.fixes_unanswered + u64::from(self.pending_fix_ms.is_some()),
            publish_jitter_p50_ms: None,
            publish_jitter_p99_ms: None,
        })
    }
}
