//! The one summary of a rig run: the plant's figures, the controller's estimator, the bridge's
//! noise and counters. `--json` prints it as is (every key flat but `bridge` and `commands`);
//! [`RunSummary::human`] and [`RunSummary::markdown`] are its only two renderings, with numbers
//! rounded to what they mean (0.1 s, 0.01 m, 0.1°, three significant digits of kJ) and no
//! `Some`, `None` or `null` in them.

use hil_bridge::process::BridgeSummary;
use serde::{Deserialize, Serialize};

/// A run's one summary, whichever way it ran (`hil sim` or `hil run`): what `--json` prints
/// and the report's table, so the two modes compare key for key.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunSummary {
    /// `sim` (one process) or `processes`.
    pub mode: String,
    /// How the controller got its GPS: `udp`, `serial`, or `none` in one process.
    pub transport: String,
    /// The controller's ω_n, rad/s.
    pub omega_n: f64,
    /// The plant's summary: the metrics, counters and the trajectory's hash.
    #[serde(flatten)]
    pub plant: plant::Summary,
    /// The controller's estimator (`kalman`, `butterworth`, `none`).
    pub estimator: String,
    /// The GPS path's noise and counters.
    pub bridge: BridgeSummary,
    /// The controller's counters: what it took and refused, and why.
    #[serde(default)]
    pub controller: controller::Counters,
    /// `hil run`: the CPU its three children were pinned to, if they were.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cpu: Option<usize>,
    /// The acceptance criteria's verdict (`--accept`, a scenario's `[acceptance]`), when any
    /// were given: what failed and by how much.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub acceptance: Option<crate::acceptance::Verdict>,
    /// `hil run --controller-cmd`: the user's program that was the controller (its counters,
    /// then, are its own: `controller` holds none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub controller_cmd: Option<String>,
    /// With a sensor suite (`[sensors]`): each position reference accepted or rejected, with
    /// times, and the disagreements (see `controller::voting`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub references: Option<controller::voting::ReferencesSummary>,
}

pub use plant::metrics::significant3;

/// A run that failed part-way (a child that stopped, a jets link that did not drain, an
/// output that could not be written), with its summary as far as it went: the command prints
/// the summary, then fails with the error.
#[derive(Debug)]
pub struct RunFailed {
    /// The run's summary as far as it went.
    pub summary: Box<RunSummary>,
    /// What failed.
    pub error: anyhow::Error,
}

impl std::fmt::Display for RunFailed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:#}", self.error)
    }
}

impl std::error::Error for RunFailed {}

/// The file name of a recording, not the build machine's path to it.
fn source(path: &Option<String>) -> String {
    match path {
        Some(p) => std::path::Path::new(p)
            .file_name()
            .map_or(p.clone(), |n| n.to_string_lossy().into_owned()),
        None => "none".into(),
    }
}

impl RunSummary {
    fn noise(&self) -> String {
        let n = &self.bridge.noise;
        let sigma = |v: Option<f64>, unit: &str, digits: usize| {
            v.map_or(String::new(), |v| format!(" (σ {v:.digits$}{unit})"))
        };
        format!(
            "GPS noise: position {}{}, heading {}{}",
            source(&n.position_source),
            sigma(n.position_std_m, " m", 2),
            source(&n.heading_source),
            sigma(n.heading_std_deg, "°", 2),
        )
    }

    /// Peak resident memory of each process that reported it ("" when none did).
    fn memory(&self) -> String {
        let parts: Vec<String> = [
            (
                if self.mode == "sim" { "hil" } else { "plant" },
                self.plant.peak_rss_mb,
            ),
            ("controller", self.controller.peak_rss_mb),
            ("hil-bridge", self.bridge.peak_rss_mb),
        ]
        .iter()
        .filter_map(|(n, m)| m.map(|m| format!("{n} {m:.1} MB")))
        .collect();
        if parts.is_empty() {
            String::new()
        } else {
            format!("\npeak memory: {}", parts.join(", "))
        }
    }

    /// The controller's line: its counters, or the user's program that was the controller.
    fn controller_line(&self) -> String {
        match &self.controller_cmd {
            Some(cmd) => format!("`{cmd}` (--controller-cmd: its counters are its own)"),
            None => self.controller.human(),
        }
    }

    /// A few lines for the terminal: the rig's, then the plant's own rendering.
    pub fn human(&self) -> String {
        format!(
            "{}, {}, ω_n {} rad/s, estimator {}\n{}\n{}\ncontroller: {}{}{}",
            self.mode,
            self.transport,
            self.omega_n,
            self.estimator,
            self.plant.human(),
            self.noise(),
            self.controller_line(),
            self.references
                .as_ref()
                .map_or(String::new(), |r| format!("\n{}", r.human())),
            self.memory()
        )
    }

    /// `summary.md` of a run report (the plots beside it).
    pub fn markdown(&self) -> String {
        let p = &self.plant;
        let m = &p.metrics;
        format!(
            "# Run `{}`\n\n{}, {}, {}; ω_n {} rad/s, estimator {}, seed {}\n\n\
             | figure | value |\n|---|---|\n\
             | simulated time | {:.1} s (wall {:.2} s) |\n\
             | fixes sent / commands applied / rejected | {} / {} / {} |\n\
             | Ē (mean over the jets of ∫\\|p_i\\| dt) | {} kJ |\n\
             | ē (mean position error) | {:.2} m |\n\
             | PI = Ē/2·10⁵ + ē/8 (Ē in kJ) | {:.3} |\n\
             | station keeping (5 m, ±10°) | {} |\n\
             | max position / heading error in the second half | {:.2} m / {:.1}° |\n\
             | jets' thrust σ in the second half | {} N |\n\
             | {} |  |\n\
             | controller | {} |\n\
             | trajectory SHA-256 | `{}` |\n\n\
             ![path](path.png)\n\n![pose and velocities](pose_velocities.png)\n\n![jets](jets.png)\n\n![disturbances](disturbances.png)\n",
            p.scenario,
            self.mode,
            self.transport,
            p.clock,
            self.omega_n,
            self.estimator,
            p.seed,
            p.sim_s,
            p.wall_s,
            p.fixes_sent,
            p.commands_applied,
            p.commands_rejected,
            significant3(m.energy_avg_kj),
            m.pos_error_avg_m,
            m.pi,
            p.settled(),
            m.max_pos_error_second_half_m,
            m.max_heading_error_second_half_deg,
            significant3(m.jet_thrust_std_n),
            self.noise(),
            self.controller_line(),
            p.trajectory_sha256
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_renderings_have_no_raw_floats_nor_options() {
        let json = r#"{"scenario":"s","mode":"sim","transport":"none","clock":"lockstep",
            "omega_n":0.04,"seed":1,"sim_s":5.0,"wall_s":0.0004,"fixes_sent":25,
            "commands_applied":25,"commands_rejected":0,"energy_avg_kj":349.529811,
            "pos_error_avg_m":6.92006,"pi":0.86675578,"settle_s":null,
            "max_pos_error_after_settle_m":null,"max_heading_error_after_settle_deg":null,
            "max_pos_error_second_half_m":6.969083385,"max_heading_error_second_half_deg":9.8928588,
            "jet_thrust_std_n":357.1234,"trajectory_sha256":"ab",
            "commands":{"applied":25,"bad_crc":0,"bad_layout":0,"clamped":0,"non_finite":0,"stale":0,"unknown_fix":0},
            "commands_clamped":0,"fixes_unanswered":0,"publish_jitter_p50_ms":null,
            "publish_jitter_p99_ms":null,"estimator":"kalman",
            "bridge":{"noise":{"position_source":"/build/tree/fixtures/x.log","position_std_m":1.4241842,
            "position_offset_s":1.0,"heading_source":null,"heading_std_deg":null,"heading_scale":1.0,
            "heading_offset_s":0.0},"gps":{"lines_in":0,"lines_out":0,"epochs_dropped":0,
            "lines_dropped":0,"chunks_out":0,"bytes_corrupted":0,"lines_corrupted":0,"duplicated":0,
            "reordered":0},"commands":null,"queue_dropped_chunks":0,"queue_dropped_bytes":0,
            "latency_dropped_chunks":0,"injector":{"positions_rewritten":0,"headings_rewritten":0,
            "passed_unchanged":0}}}"#;
        let v: RunSummary = serde_json::from_str(json).unwrap();
        for text in [v.human(), v.markdown()] {
            for bad in [
                "Some",
                "None",
                "null",
                "0.86675",
                "6.9200",
                "349.5",
                "/build/tree",
            ] {
                assert!(!text.contains(bad), "{bad:?} in {text}");
            }
            assert!(text.contains("never settled"), "{text}");
            assert!(text.contains("350 kJ") && text.contains("6.92 m"), "{text}");
            assert!(text.contains("x.log (σ 1.42 m)"), "{text}");
        }
        // And it round-trips: what `--json` prints is what the launcher reads back.
        let again: RunSummary = serde_json::from_str(&serde_json::to_string(&v).unwrap()).unwrap();
        assert_eq!(again.human(), v.human());
    }

    #[test]
    fn three_significant_digits_without_exponents() {
        assert_eq!(significant3(193053.446), "193000");
        assert_eq!(significant3(1514.7), "1510");
        assert_eq!(significant3(52.557), "52.6");
        assert_eq!(significant3(0.012345), "0.0123");
        assert_eq!(significant3(-999.6), "-1000");
        assert_eq!(significant3(0.0), "0");
        assert_eq!(significant3(f64::NAN), "—");
    }
}
