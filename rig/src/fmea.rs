//! `hil fmea`: a DP proving-trial table. One scenario run once per single failure (each
//! sensor × each way it fails, each jet × each failure mode, each link lost), in process and
//! in parallel, each row judged from the run itself: whether the controller raised an alarm
//! after the failure (which, how long after), whether it isolated the failed part (the
//! reference rejected by the vote, the compass refused, the jet taken out of the allocation),
//! the worst position and heading error from the failure on, and whether the station (5 m /
//! 10°) held. A row with no failure (the baseline) says what the sea and the receivers' noise
//! raise alone.
//!
//! The rows are built as data (`plan`), run as a pure function of their index (`run_trial`),
//! so the table does not depend on `--jobs`.

use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};

use controller::alarms::AlarmId;
use controller::config::{ControllerConfig, JetsFormat};
use hil_bridge::sensor_faults::SensorFaultEntry;
use plant::jet_failures::{JetFailure, JetFailureMode};

use crate::harness::{InProcessRig, NoiseOptions, RigOutputs, controller_config_for};
use crate::scenario::RigScenario;

/// The station-keeping limits a row is judged by (the issue's, and the alarms' 102/112).
pub const STATION_LIMIT_M: f64 = 5.0;
/// The heading limit, degrees.
pub const STATION_LIMIT_DEG: f64 = 10.0;

/// What fails in one row.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Failure {
    /// Nothing: the baseline.
    None,
    /// A sensor fault in the bridge (`[[faults.sensor]]`), on the receiver it names.
    Sensor(SensorFaultEntry),
    /// A jet failure in the plant (`[[jet_failures]]`).
    Jet(JetFailure),
    /// The jets link cut for this long, s (commands and replies lost on the way).
    JetsLink {
        /// How long, s.
        for_s: f64,
    },
}

/// One row of the table: what fails, and how the row is named.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Trial {
    /// The failure's kind as the table names it (`drift 0.05 m/s`, `azimuth_stuck`, `link lost`).
    pub failure: String,
    /// What fails: a sensor's name (`gnss2`, `compass`) or a jet (`jet A`), or `-`.
    pub target: String,
    /// The failure itself.
    pub what: Failure,
}

/// The timing every row shares.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Timing {
    /// `[trc] deselect_on_alarm` for every row: a jet whose azimuth does not follow its
    /// demand for `feedback_alarm_s` leaves the allocation (off: the alarm only, as the
    /// controller's default).
    pub deselect_on_alarm: bool,
    /// When the failure starts, s of simulated time: after the approach has settled (paper-fig16
    /// settles at 114 s with noise), so what follows is the failure's.
    pub failure_at_s: f64,
    /// How long each run goes on after it, s.
    pub after_s: f64,
    /// How long a lost link stays lost, s (it comes back: does the controller?).
    pub link_lost_s: f64,
}

impl Default for Timing {
    fn default() -> Self {
        // 600 s: five times the settling time; 600 s after: a drift of 0.05 m/s moves its
        // receiver 30 m, far beyond any vote's limit, and a slowed jet meets every sea state the
        // scenario's hour holds in its first ten minutes. A link is lost for 60 s: thirty times
        // the controller's 2 s fix timeout.
        Self {
            deselect_on_alarm: false,
            failure_at_s: 600.0,
            after_s: 600.0,
            link_lost_s: 60.0,
        }
    }
}

/// The trials for `scenario`'s sensors and jets at `timing`: the baseline, each position
/// receiver (gnss1 and the suite's) drifting at 0.05 m/s, frozen, jumped 10 m, five times as
/// noisy, reporting no fix, and lost; the compass drifting at 0.05 °/s, frozen, jumped 10°,
/// lost; the gyro (with one) frozen and drifting; each jet in each failure mode.
pub fn plan(scenario: &RigScenario, timing: Timing) -> Result<Vec<Trial>> {
    let at = timing.failure_at_s;
    let mut rows = vec![Trial {
        failure: "none (baseline)".into(),
        target: "-".into(),
        what: Failure::None,
    }];
    let mut sensor = |failure: &str, name: &str, flag: String| -> Result<()> {
        let entry = SensorFaultEntry::from_flag(&flag)
            .map_err(|e| anyhow::anyhow!("fmea row {flag:?}: {e}"))?;
        rows.push(Trial {
            failure: failure.into(),
            target: name.into(),
            what: Failure::Sensor(entry),
        });
        Ok(())
    };
    let receivers: Vec<String> = std::iter::once("gnss1".to_string())
        .chain(scenario.sensors.gnss.iter().map(|g| g.name.clone()))
        .collect();
    let lost = timing.link_lost_s;
    for r in &receivers {
        sensor(
            "drift 0.05 m/s",
            r,
            format!("{r}:drift@{at},rate=0.05,dir=0"),
        )?;
        sensor("freeze", r, format!("{r}:freeze@{at}"))?;
        sensor("jump 10 m", r, format!("{r}:offset@{at},m=10,dir=0"))?;
        sensor("noise ×5", r, format!("{r}:noise@{at},factor=5"))?;
        sensor(
            "no fix (quality 0)",
            r,
            format!("{r}:quality@{at}+{lost},quality=0"),
        )?;
        sensor("link lost", r, format!("{r}:loss@{at}+{lost}"))?;
    }
    sensor(
        "drift 0.05 °/s",
        "compass",
        format!("compass:drift@{at},dps=0.05"),
    )?;
    sensor("freeze", "compass", format!("compass:freeze@{at}"))?;
    sensor("jump 10°", "compass", format!("compass:offset@{at},deg=10"))?;
    sensor("link lost", "compass", format!("compass:loss@{at}+{lost}"))?;
    if scenario.sensors.gyro.is_some() {
        // The gyro is the compass's check, not steered by: frozen or drifting it is seen or not.
        sensor("freeze", "gyro", format!("gyro:freeze@{at}"))?;
        sensor(
            "drift 0.05 °/s",
            "gyro",
            format!("gyro:drift@{at},dps=0.05"),
        )?;
    }
    if scenario.sensors.wind.is_some() {
        // The wind sensor steers nothing unless the feed-forward is on (off by default).
        sensor("freeze", "wind", format!("wind:freeze@{at}"))?;
        sensor("link lost", "wind", format!("wind:loss@{at}+{lost}"))?;
    }
    rows.push(Trial {
        failure: "link lost".into(),
        target: "jets".into(),
        what: Failure::JetsLink { for_s: lost },
    });
    for jet in [platform::Jet::A, platform::Jet::B, platform::Jet::C] {
        for mode in JetFailureMode::ALL {
            let mut f = JetFailure::new(jet, mode, at);
            let failure = match mode {
                JetFailureMode::AzimuthSlow | JetFailureMode::ThrustSlow => {
                    // A fifth of the rate: a worn slew gear, a governor fault.
                    f.factor = Some(0.2);
                    format!("{} ×0.2", mode.name())
                }
                JetFailureMode::AzimuthOffset => {
                    // 10°: an encoder off by one tooth of a 36-tooth ring.
                    f.offset_deg = Some(10.0);
                    format!("{} 10°", mode.name())
                }
                _ => mode.name().to_string(),
            };
            rows.push(Trial {
                failure,
                target: format!("jet {jet:?}"),
                what: Failure::Jet(f),
            });
        }
    }
    Ok(rows)
}

/// One row's outcome: the proving-trial table's columns.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrialRow {
    /// The failure's kind.
    pub failure: String,
    /// What failed.
    pub target: String,
    /// An alarm other than an excursion warning was raised after the failure.
    pub detected: bool,
    /// The first such alarm (`202 position reference rejected`), if any.
    pub alarm: Option<String>,
    /// Every alarm raised after the failure, by number, in the order first raised.
    pub alarms: Vec<u16>,
    /// How long after the failure the first alarm came, s.
    pub time_to_alarm_s: Option<f64>,
    /// The failed part was taken out: the vote rejected the receiver, the controller refused
    /// the compass's headings or held without them, the allocation dropped the jet.
    pub isolated: bool,
    /// How long after the failure it was isolated, s.
    pub time_to_isolation_s: Option<f64>,
    /// The largest distance of G from the target from the failure to the end, m.
    pub max_pos_error_m: f64,
    /// The largest heading error over the same time, degrees.
    pub max_heading_error_deg: f64,
    /// Within 5 m and 10° throughout.
    pub station_held: bool,
}

/// Alarms that a receiver's wander crosses alone (101, 111: the warning limits sit inside the
/// station limit by design): not a detection.
fn is_warning(id: AlarmId) -> bool {
    matches!(id, AlarmId::PositionWarning | AlarmId::HeadingWarning)
}

/// The scenario of a row: `base` cut at the failure plus `after_s`, with the failure added.
fn scenario_of(base: &RigScenario, trial: &Trial, timing: Timing) -> Result<RigScenario> {
    let mut s = base.clone();
    s.plant.duration_s = (timing.failure_at_s + timing.after_s).min(base.plant.duration_s);
    match &trial.what {
        Failure::None => {}
        Failure::Sensor(e) => s.faults.sensor.push(e.clone()),
        Failure::Jet(f) => s
            .plant
            .add_jet_failures(&[*f], "hil fmea")
            .context("hil fmea's jet failure")?,
        Failure::JetsLink { .. } => {}
    }
    Ok(s)
}

/// The controller of every row: the scenario's, with the jets on TRC/TRD and the feedback
/// alarm on, so that a jet that does not follow its demand can be seen at all (the frame path
/// has no feedback).
pub fn controller_for(s: &RigScenario, timing: Timing) -> ControllerConfig {
    let mut c = controller_config_for(s);
    c.jets_format = JetsFormat::Trc;
    c.trc.feedback = true;
    c.trc.deselect_on_alarm = timing.deselect_on_alarm;
    c
}

/// Runs one trial to its end and judges it.
pub fn run_trial(
    base: &RigScenario,
    trial: &Trial,
    timing: Timing,
    noise: &NoiseOptions,
) -> Result<TrialRow> {
    let s = scenario_of(base, trial, timing)?;
    let noise = NoiseOptions {
        faults: s.faults.clone(),
        ..noise.clone()
    };
    let mut rig = InProcessRig::new(
        &s,
        controller_for(&s, timing),
        &noise,
        RigOutputs::default(),
    )?;
    let t_f = timing.failure_at_s;
    if let Failure::JetsLink { for_s } = trial.what {
        rig.cut_jets_link(t_f, t_f + for_s);
    }
    let (tx, ty, tpsi) = (
        s.plant.target.x_m,
        s.plant.target.y_m,
        s.plant.target.psi_deg.to_radians(),
    );
    let mut active_before = [false; AlarmId::ALL.len()];
    let mut raised: Vec<(AlarmId, f64)> = vec![];
    let mut isolated_at: Option<f64> = None;
    // The compass's headings refused before the failure: what refusing it adds to.
    let mut headings_refused_before = 0;
    let (mut worst_m, mut worst_deg) = (0.0f64, 0.0f64);
    while rig.step()? {
        let t = rig.time();
        if t < t_f {
            for (i, id) in AlarmId::ALL.iter().enumerate() {
                active_before[i] = rig.controller().alarm_active(*id);
            }
            headings_refused_before = rig.controller().counters.implausible_heading;
            continue;
        }
        let pose = rig.plant().plant().state().pose;
        worst_m = worst_m.max((pose.x - tx).hypot(pose.y - ty));
        worst_deg = worst_deg.max(platform::wrap_pi(pose.z - tpsi).abs().to_degrees());
        for (i, id) in AlarmId::ALL.iter().enumerate() {
            let now = rig.controller().alarm_active(*id);
            if now && !active_before[i] && !raised.iter().any(|(r, _)| r == id) {
                raised.push((*id, t - t_f));
            }
            active_before[i] = now;
        }
        if isolated_at.is_none() && isolated(&rig, trial, headings_refused_before) {
            isolated_at = Some(t - t_f);
        }
    }
    let first = raised.iter().find(|(id, _)| !is_warning(*id));
    Ok(TrialRow {
        failure: trial.failure.clone(),
        target: trial.target.clone(),
        detected: first.is_some(),
        alarm: first.map(|(id, _)| format!("{} {}", id.number(), id.name())),
        alarms: raised.iter().map(|(id, _)| id.number()).collect(),
        time_to_alarm_s: first.map(|(_, t)| round2(*t)),
        isolated: isolated_at.is_some(),
        time_to_isolation_s: isolated_at.map(round2),
        max_pos_error_m: round3(worst_m),
        max_heading_error_deg: round3(worst_deg),
        station_held: worst_m <= STATION_LIMIT_M && worst_deg <= STATION_LIMIT_DEG,
    })
}

/// Whether the controller has taken the trial's failed part out by now.
fn isolated(rig: &InProcessRig, trial: &Trial, headings_refused_before: u64) -> bool {
    let c = rig.controller();
    match &trial.what {
        Failure::None => false,
        Failure::Sensor(e) if e.sensor == "gyro" => false,
        Failure::Sensor(e) if e.sensor == "compass" => {
            // The compass is the heading steered by: the gyro steering in its place (305),
            // refusing its headings (the yaw-rate check), or holding without them (the safe
            // state's no-heading), is isolating it.
            c.alarm_active(AlarmId::CompassIsolated)
                || c.counters.implausible_heading > headings_refused_before
                || c.alarm_active(AlarmId::HeadingLost)
        }
        Failure::Sensor(e) => match c.voting() {
            // Voted out, or out of the vote for want of anything fresh (its link lost: 205;
            // one failure a row, so the silent one is this row's).
            Some(v) => v.rejected(&e.sensor) || c.alarm_active(AlarmId::ReferenceLost),
            // One receiver: its reports refused by the intake's checks, or the safe state.
            None => {
                c.alarm_active(AlarmId::PositionReferenceRejected)
                    || c.alarm_active(AlarmId::LossOfPosition)
            }
        },
        Failure::Jet(f) => c.allocator().failed_jet == Some(f.jet.index()),
        // Nothing can be taken out of a link: held without it (the safe state) is the best.
        Failure::JetsLink { .. } => false,
    }
}

fn round2(v: f64) -> f64 {
    (v * 100.0).round() / 100.0
}

fn round3(v: f64) -> f64 {
    (v * 1000.0).round() / 1000.0
}

/// The markdown proving-trial table.
pub fn markdown(rows: &[TrialRow]) -> String {
    let mut out = String::from(
        "| failure | target | detected | alarm | time to alarm (s) | isolated | max position error (m) | max heading error (°) | station held |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    let opt = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.1}"));
    for r in rows {
        out.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {:.2} | {:.2} | {} |\n",
            r.failure,
            r.target,
            if r.detected { "yes" } else { "no" },
            r.alarm.as_deref().unwrap_or("-"),
            opt(r.time_to_alarm_s),
            match (r.isolated, r.time_to_isolation_s) {
                (true, Some(t)) => format!("yes ({t:.1} s)"),
                _ => "no".into(),
            },
            r.max_pos_error_m,
            r.max_heading_error_deg,
            if r.station_held { "yes" } else { "**no**" },
        ));
    }
    out
}

/// Checks the timing before any run.
pub fn check_timing(t: &Timing, duration_s: f64) -> Result<()> {
    for (name, v) in [
        ("--failure-at", t.failure_at_s),
        ("--after", t.after_s),
        ("--link-lost", t.link_lost_s),
    ] {
        if !(v.is_finite() && v > 0.0) {
            bail!("{name} must be a positive number of seconds, got {v}");
        }
    }
    if t.failure_at_s >= duration_s {
        bail!(
            "--failure-at {} s is not within the scenario's {} s",
            t.failure_at_s,
            duration_s
        );
    }
    Ok(())
}
