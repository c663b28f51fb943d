//! `hil analyze`: the linearised, sampled closed loop per ω_n.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use controller::ControllerConfig;
use controller::config::EstimatorKind;
use controller::loop_analysis::{LinearLoop, OperatingPoint, analyze};

use super::{OutputArgs, out, outln};
use crate::sweep::parse_grid;

/// `hil analyze`'s options.
#[derive(Args, Debug)]
pub struct AnalyzeArgs {
    /// ω_n values: START:END:STEP (inclusive) or a comma list.
    #[arg(long, default_value = "0.02:0.11:0.01")]
    pub omega_n: String,
    /// The estimator to analyse (default: the configuration's).
    #[arg(long)]
    pub estimator: Option<EstimatorKind>,
    /// A controller configuration (TOML); default: the controller's defaults.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Analyse the loop sampled at this fix rate, Hz (default: the configuration's
    /// `[estimator] fix_rate_hz`, 5): a slower receiver's loop, as the controller steers it
    /// once it has measured the rate (the Butterworth designed for it, the azimuth step
    /// longer).
    #[arg(long)]
    pub fix_rate_hz: Option<f64>,
    /// Linearise about this mean body force and moment the jets hold, "FX,FY,NZ" in N, N, N m
    /// (default 0,0,0: calm water).
    #[arg(long, default_value = "0,0,0")]
    pub operating_force: String,
    /// Linearise the cylinders' quadratic drag about this relative current speed, m/s
    /// (default 0: no hydrodynamic damping, the least damped case).
    #[arg(long, default_value_t = 0.0)]
    pub current_mps: f64,
    /// `--report` and `--json`.
    #[command(flatten)]
    pub output: OutputArgs,
    /// ω_n of the report's Bode plot (default 0.04).
    #[arg(long, default_value_t = 0.04)]
    pub bode_omega_n: f64,
}

impl AnalyzeArgs {
    /// `--operating-force` and `--current-mps`, checked.
    fn operating_point(&self) -> Result<OperatingPoint> {
        let f: Vec<f64> = self
            .operating_force
            .split(',')
            .map(|x| x.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .with_context(|| format!("--operating-force {:?}", self.operating_force))?;
        anyhow::ensure!(
            f.len() == 3 && f.iter().all(|v| v.is_finite()),
            "--operating-force takes three finite numbers FX,FY,NZ"
        );
        anyhow::ensure!(
            self.current_mps.is_finite() && self.current_mps >= 0.0,
            "--current-mps must be 0 or more, got {}",
            self.current_mps
        );
        Ok(OperatingPoint {
            force_body: nalgebra::Vector3::new(f[0], f[1], f[2]),
            current_mps: self.current_mps,
        })
    }
}

/// `hil analyze`.
pub fn run(a: &AnalyzeArgs) -> Result<()> {
    let grid = parse_grid(&a.omega_n)?;
    let mut cfg = match &a.config {
        Some(p) => ControllerConfig::load(p)?,
        None => ControllerConfig::default(),
    };
    if let Some(k) = a.estimator {
        cfg.estimator.kind = k;
    }
    if let Some(r) = a.fix_rate_hz {
        anyhow::ensure!(
            r.is_finite() && r > 0.0 && r <= 50.0,
            "--fix-rate-hz must lie in (0, 50], got {r}"
        );
        cfg.estimator.fix_rate_hz = r;
        cfg.validate()
            .with_context(|| format!("the configuration at --fix-rate-hz {r}"))?;
    }
    let op = a.operating_point()?;
    a.output.check()?;
    let rows = analyze(&cfg, &grid, op)?;
    if let Some(dir) = &a.output.report {
        let mut c = cfg.clone();
        c.omega_n = a.bode_omega_n;
        let l = LinearLoop::new(&c, op)?;
        crate::report::analysis_report(dir, &rows, &l)?;
    }
    if a.output.json {
        outln(&serde_json::json!({ "rows": rows }).to_string())
    } else {
        out(&crate::report::analysis_table(&rows))
    }
}
