//! Reports: PNG plots and a `summary.md` for a run (the path with the 5 m circle, pose and
//! velocities as Figs. 18/24, jets as Figs. 17/23, disturbances as Figs. 6–9) and for a sweep
//! (Figs. 12–13). Text is drawn with an embedded DejaVu Sans through plotters' `ab_glyph`
//! path, so no system font or fontconfig is needed.

use std::path::Path;
use std::sync::Once;

use anyhow::{Context, Result, anyhow};
use plotters::prelude::*;
use plotters::style::FontStyle;

use plant::truth::TruthRow;

static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");
static REGISTER: Once = Once::new();

fn fonts() {
    REGISTER.call_once(|| {
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

const COLORS: [RGBColor; 4] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
];

type Area<'a> = DrawingArea<BitMapBackend<'a>, plotters::coord::Shift>;
type Curve = Vec<(f64, f64)>;
/// One curve of the capability plot: name, points, colour, line width.
type Envelope<'a> = (&'a str, Curve, RGBColor, u32);
/// A panel: title, y label, named curves.
type Panel<'a> = (&'a str, &'a str, Vec<(&'a str, Curve)>);

/// The finite extent (x0, x1, y0, y1) of some series; the unit square when there is none.
fn bounds(series: &[(&str, Curve)]) -> (f64, f64, f64, f64) {
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for &(x, y) in series.iter().flat_map(|s| s.1.iter()) {
        if x.is_finite() && y.is_finite() {
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
    }
    if x0.is_finite() {
        (x0, x1, y0, y1)
    } else {
        (0.0, 1.0, 0.0, 1.0)
    }
}

/// One panel: named series of (x, y) against each other.
fn panel(
    area: &Area,
    title: &str,
    xlabel: &str,
    ylabel: &str,
    series: &[(&str, Vec<(f64, f64)>)],
) -> Result<()> {
    let (x0, x1, y0, y1) = bounds(series);
    let pad = ((y1 - y0) * 0.08).max(1e-6);
    let (y0, y1) = (y0 - pad, y1 + pad);
    let x1 = if x1 > x0 { x1 } else { x0 + 1.0 };
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 18))
        .margin(8)
        .x_label_area_size(36)
        .y_label_area_size(64)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(|e| anyhow!("{e}"))?;
    chart
        .configure_mesh()
        .x_desc(xlabel)
        .y_desc(ylabel)
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(|e| anyhow!("{e}"))?;
    for (i, (name, data)) in series.iter().enumerate() {
        let c = COLORS[i % COLORS.len()];
        chart
            .draw_series(LineSeries::new(data.iter().copied(), c.stroke_width(1)))
            .map_err(|e| anyhow!("{e}"))?
            .label(*name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(2)));
    }
    if series.len() > 1 || !series.first().is_some_and(|s| s.0.is_empty()) {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font(("sans-serif", 13))
            .draw()
            .map_err(|e| anyhow!("{e}"))?;
    }
    Ok(())
}

/// A time series of at most ~2400 points (a plot is 600 px wide; more only fattens the PNG).
fn ts(rows: &[TruthRow], f: impl Fn(&TruthRow) -> f64) -> Vec<(f64, f64)> {
    let stride = rows.len().div_ceil(2400).max(1);
    rows.iter().step_by(stride).map(|r| (r.t_s, f(r))).collect()
}

/// Azimuths in 0..360°: the jets mostly push near φ = 180°, where ±180° would wrap.
fn deg360(rad: f64) -> f64 {
    rad.to_degrees().rem_euclid(360.0)
}

/// The path with the 5 m station circle, the start and the target.
fn path_plot(file: &Path, rows: &[TruthRow], target: (f64, f64)) -> Result<()> {
    let root = BitMapBackend::new(file, (800, 800)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let r = rows.iter().fold(6.0f64, |m, p| {
        m.max((p.x_m - target.0).abs())
            .max((p.y_m - target.1).abs())
    }) * 1.1;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "Platform path (CM) and the 5 m station circle",
            ("sans-serif", 20),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(56)
        .build_cartesian_2d(
            (target.0 - r)..(target.0 + r),
            (target.1 - r)..(target.1 + r),
        )
        .map_err(|e| anyhow!("{e}"))?;
    chart
        .configure_mesh()
        .x_desc("east x (m)")
        .y_desc("north y (m)")
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|e| anyhow!("{e}"))?;
    let circle: Vec<(f64, f64)> = (0..=360)
        .map(|d| {
            (
                target.0 + 5.0 * (d as f64).to_radians().cos(),
                target.1 + 5.0 * (d as f64).to_radians().sin(),
            )
        })
        .collect();
    chart
        .draw_series(LineSeries::new(circle, BLACK.stroke_width(1)))
        .map_err(|e| anyhow!("{e}"))?
        .label("5 m")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], BLACK));
    chart
        .draw_series(LineSeries::new(
            rows.iter().map(|p| (p.x_m, p.y_m)),
            COLORS[0].stroke_width(2),
        ))
        .map_err(|e| anyhow!("{e}"))?
        .label("path")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], COLORS[0].stroke_width(2)));
    if let Some(s) = rows.first() {
        chart
            .draw_series(std::iter::once(Circle::new(
                (s.x_m, s.y_m),
                6,
                COLORS[1].filled(),
            )))
            .map_err(|e| anyhow!("{e}"))?
            .label("start")
            .legend(|(x, y)| Circle::new((x + 8, y), 5, COLORS[1].filled()));
    }
    chart
        .draw_series(std::iter::once(Cross::new(
            target,
            8,
            BLACK.stroke_width(2),
        )))
        .map_err(|e| anyhow!("{e}"))?
        .label("target")
        .legend(|(x, y)| Cross::new((x + 8, y), 5, BLACK));
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(|e| anyhow!("{e}"))?;
    root.present().map_err(|e| anyhow!("{e}"))?;
    Ok(())
}

fn grid(file: &Path, rows_cols: (usize, usize), panels: Vec<Panel>) -> Result<()> {
    let root = BitMapBackend::new(file, (600 * rows_cols.1 as u32, 300 * rows_cols.0 as u32))
        .into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let areas = root.split_evenly(rows_cols);
    for (a, (title, ylabel, series)) in areas.iter().zip(panels) {
        panel(a, title, "t (s)", ylabel, &series)?;
    }
    root.present().map_err(|e| anyhow!("{e}"))?;
    Ok(())
}

/// A real-time run's timing: the publication jitter and the fix-to-applied-command latency,
/// as histograms (counts per bin; the last bin is everything beyond).
fn timing_plot(file: &Path, h: &plant::run::TimingHistograms) -> Result<()> {
    let root = BitMapBackend::new(file, (1200, 400)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let areas = root.split_evenly((1, 2));
    let steps = |counts: &[u64]| -> Curve {
        counts
            .iter()
            .enumerate()
            .flat_map(|(i, &c)| {
                let (x0, x1) = (i as f64 * h.bin_ms, (i + 1) as f64 * h.bin_ms);
                [(x0, c as f64), (x1, c as f64)]
            })
            .collect()
    };
    panel(
        &areas[0],
        "publication jitter (late by)",
        "ms",
        "fixes",
        &[("", steps(&h.publish_jitter))],
    )?;
    panel(
        &areas[1],
        "fix published → its command applied",
        "ms",
        "fixes",
        &[("", steps(&h.command_latency))],
    )?;
    root.present().map_err(|e| anyhow!("{e}"))?;
    Ok(())
}

/// Plots of one run, and `summary.md` with the summary's figures.
pub fn run_report(
    dir: &Path,
    summary: &crate::summary::RunSummary,
    rows: &[TruthRow],
    target: (f64, f64),
) -> Result<()> {
    fonts();
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    path_plot(&dir.join("path.png"), rows, target)?;
    grid(
        &dir.join("pose_velocities.png"),
        (3, 2),
        vec![
            ("x (Fig. 18a)", "m", vec![("", ts(rows, |r| r.x_m))]),
            (
                "surge u (Fig. 18b)",
                "m/s",
                vec![("", ts(rows, |r| r.u_mps))],
            ),
            ("y (Fig. 18c)", "m", vec![("", ts(rows, |r| r.y_m))]),
            (
                "sway v (Fig. 18d)",
                "m/s",
                vec![("", ts(rows, |r| r.v_mps))],
            ),
            (
                "heading ψ (Fig. 18e)",
                "deg",
                vec![("", ts(rows, |r| r.psi_rad.to_degrees()))],
            ),
            (
                "yaw rate r (Fig. 18f)",
                "deg/s",
                vec![("", ts(rows, |r| r.r_radps.to_degrees()))],
            ),
        ],
    )?;
    let mut jet_panels = vec![];
    for i in 0..3 {
        let thrust = [
            "jet A thrust (Fig. 17a)",
            "jet B thrust (Fig. 17c)",
            "jet C thrust (Fig. 17e)",
        ][i];
        let azimuth = [
            "jet A azimuth φ, 0–360° (Fig. 17b)",
            "jet B azimuth φ, 0–360° (Fig. 17d)",
            "jet C azimuth φ, 0–360° (Fig. 17f)",
        ][i];
        jet_panels.push((
            thrust,
            "kN",
            vec![
                ("commanded", ts(rows, |r| r.jets[i].thrust_cmd_n / 1e3)),
                ("actual", ts(rows, |r| r.jets[i].thrust_n / 1e3)),
            ],
        ));
        jet_panels.push((
            azimuth,
            "deg",
            vec![
                ("commanded", ts(rows, |r| deg360(r.jets[i].azimuth_cmd_rad))),
                ("actual", ts(rows, |r| deg360(r.jets[i].azimuth_rad))),
            ],
        ));
    }
    grid(&dir.join("jets.png"), (3, 2), jet_panels)?;
    grid(
        &dir.join("disturbances.png"),
        (3, 2),
        vec![
            (
                "current speed (Fig. 6)",
                "m/s",
                vec![("", ts(rows, |r| r.current_speed_mps))],
            ),
            (
                "current direction (toward, from east)",
                "deg",
                vec![("", ts(rows, |r| deg360(r.current_direction_rad)))],
            ),
            (
                "wind speed (Fig. 7)",
                "m/s",
                vec![("", ts(rows, |r| r.wind_speed_mps))],
            ),
            (
                "wind direction (toward, from east)",
                "deg",
                vec![("", ts(rows, |r| deg360(r.wind_direction_rad)))],
            ),
            (
                "wave elevation at the CM (Fig. 8)",
                "m",
                vec![("", ts(rows, |r| r.wave_elevation_m))],
            ),
            (
                "wind loads in {B} (Fig. 9)",
                "kN, kN·m/10",
                vec![
                    ("f_x", ts(rows, |r| r.wind_load[0] / 1e3)),
                    ("f_y", ts(rows, |r| r.wind_load[1] / 1e3)),
                    ("n_z / 10 m", ts(rows, |r| r.wind_load[2] / 1e4)),
                ],
            ),
        ],
    )?;
    let mut md = summary.markdown();
    if let Some(h) = &summary.plant.timing {
        timing_plot(&dir.join("timing.png"), h)?;
        md.push_str("\n![real-time timing](timing.png)\n");
    }
    std::fs::write(dir.join("summary.md"), md).context("writing summary.md")?;
    Ok(())
}

/// One row of a sweep: the set and the run's whole summary (flattened, so `omega_n`,
/// `estimator`, `energy_avg_kj`, `settle_s`, `jet_thrust_std_n`, … are keys of the row).
#[derive(Debug, Clone, serde::Serialize)]
pub struct SweepRow {
    /// Which of §5.1's sets (1, 2, 3).
    pub set: u32,
    #[serde(flatten)]
    /// The run (seed 0's with `--seeds`).
    pub run: crate::summary::RunSummary,
    /// With `--seeds N` (N > 1): the metrics over the N seeds (the row's run is seed 0).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub seeds: Option<crate::campaign::CampaignStats>,
}

impl SweepRow {
    /// The controller's ω_n, rad/s.
    pub fn omega_n(&self) -> f64 {
        self.run.omega_n
    }
    /// Ē, kJ.
    pub fn energy_avg_kj(&self) -> f64 {
        self.run.plant.metrics.energy_avg_kj
    }
    /// ē, m.
    pub fn pos_error_avg_m(&self) -> f64 {
        self.run.plant.metrics.pos_error_avg_m
    }
    /// The performance index.
    pub fn pi(&self) -> f64 {
        self.run.plant.metrics.pi
    }
}

/// Figs. 12 and 13 for a sweep, and `summary.md` with the table and the PI argmin per set.
pub fn sweep_report(dir: &Path, rows: &[SweepRow], findings: &str) -> Result<()> {
    fonts();
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let sets: Vec<u32> = {
        let mut s: Vec<u32> = rows.iter().map(|r| r.set).collect();
        s.dedup();
        s.sort();
        s.dedup();
        s
    };
    let by = |f: fn(&SweepRow) -> f64| -> Vec<(String, Vec<(f64, f64)>)> {
        sets.iter()
            .map(|&s| {
                (
                    format!("set {s}"),
                    rows.iter()
                        .filter(|r| r.set == s)
                        .map(|r| (r.omega_n(), f(r)))
                        .collect(),
                )
            })
            .collect()
    };
    // With seeds: the means, and each set's 95 % interval as two thin curves around them.
    let with_interval = |f: fn(&crate::campaign::CampaignStats) -> crate::campaign::Stat,
                         scale: f64,
                         plain: Vec<(String, Vec<(f64, f64)>)>|
     -> Vec<(String, Vec<(f64, f64)>)> {
        if rows.iter().any(|r| r.seeds.is_none()) {
            return plain;
        }
        let mut out = vec![];
        for &s in &sets {
            let of = |g: fn(&crate::campaign::Stat) -> f64| -> Vec<(f64, f64)> {
                rows.iter()
                    .filter(|r| r.set == s)
                    .filter_map(|r| r.seeds.as_ref().map(|st| (r.omega_n(), g(&f(st)) / scale)))
                    .collect()
            };
            out.push((format!("set {s} mean"), of(|x| x.mean)));
            out.push((format!("set {s} 95 % low"), of(|x| x.ci95_low)));
            out.push((format!("set {s} 95 % high"), of(|x| x.ci95_high)));
        }
        out
    };
    let fig12 = dir.join("fig12_energy_error.png");
    let root = BitMapBackend::new(&fig12, (1200, 450)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let (l, r) = root.split_horizontally(600);
    let e = with_interval(|s| s.energy_avg_kj, 1e3, by(|r| r.energy_avg_kj() / 1e3));
    let p = with_interval(|s| s.pos_error_avg_m, 1.0, by(|r| r.pos_error_avg_m()));
    fn as_ref(v: &[(String, Vec<(f64, f64)>)]) -> Vec<(&str, Vec<(f64, f64)>)> {
        v.iter().map(|(n, d)| (n.as_str(), d.clone())).collect()
    }
    panel(
        &l,
        "Fig. 12: mean jet energy Ē",
        "ω_n (rad/s)",
        "MJ",
        &as_ref(&e),
    )?;
    panel(
        &r,
        "Fig. 12: mean position error ē",
        "ω_n (rad/s)",
        "m",
        &as_ref(&p),
    )?;
    root.present().map_err(|e| anyhow!("{e}"))?;
    let fig13 = dir.join("fig13_pi.png");
    let root = BitMapBackend::new(&fig13, (700, 450)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let pi = with_interval(|s| s.pi, 1.0, by(|r| r.pi()));
    panel(
        &root,
        "Fig. 13: PI = Ē/2·10⁵ + ē/8 (Ē in kJ)",
        "ω_n (rad/s)",
        "PI",
        &as_ref(&pi),
    )?;
    root.present().map_err(|e| anyhow!("{e}"))?;
    let mut md = String::from(
        "# Sweep (§5.1)\n\n| set | estimator | ω_n (rad/s) | Ē (kJ) | ē (m) | PI | second-half max (m) | thrust σ (N) |\n|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        let m = &r.run.plant.metrics;
        md.push_str(&format!(
            "| {} | {} | {:.2} | {:.0} | {:.3} | {:.4} | {:.3} | {:.0} |\n",
            r.set,
            r.run.estimator,
            r.omega_n(),
            r.energy_avg_kj(),
            r.pos_error_avg_m(),
            r.pi(),
            m.max_pos_error_second_half_m,
            m.jet_thrust_std_n
        ));
    }
    md.push_str(&format!(
        "\n{findings}\n\n![Fig. 12](fig12_energy_error.png)\n\n![Fig. 13](fig13_pi.png)\n"
    ));
    std::fs::write(dir.join("summary.md"), md).context("writing summary.md")?;
    Ok(())
}

/// `hil analyze --report`: the slow closed-loop poles against ω_n (real part and damping),
/// a Bode plot of each axis's loop at the chosen ω_n, and `summary.md` with the table.
pub fn analysis_report(
    dir: &Path,
    rows: &[controller::loop_analysis::AnalysisRow],
    bode: &controller::loop_analysis::LinearLoop,
) -> Result<()> {
    fonts();
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let poles = dir.join("poles.png");
    let root = BitMapBackend::new(&poles, (1200, 450)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let (l, r) = root.split_horizontally(600);
    // The poles that decide the loop: slower than 10 ω_n (jets' and filters' own fast poles
    // are in the JSON).
    let mut re = vec![];
    let mut im = vec![];
    for row in rows {
        for p in row
            .poles
            .iter()
            .filter(|p| p[0].hypot(p[1]) < 10.0 * row.omega_n)
        {
            re.push((row.omega_n, p[0] / row.omega_n));
            im.push((row.omega_n, p[1] / row.omega_n));
        }
    }
    let damping: Curve = rows.iter().map(|r| (r.omega_n, r.damping)).collect();
    let design: Curve = rows.iter().map(|r| (r.omega_n, -1.0)).collect();
    scatter_panel(
        &l,
        &format!(
            "slow closed-loop poles / ω_n ({})",
            rows.first().map_or("", |r| r.estimator)
        ),
        &[("Re s/ω_n", re), ("Im s/ω_n", im), ("design −1", design)],
    )?;
    panel(
        &r,
        "smallest damping ratio of the closed loop",
        "ω_n (rad/s)",
        "ζ",
        &[("ζ", damping)],
    )?;
    root.present().map_err(|e| anyhow!("{e}"))?;

    let bode_png = dir.join("bode.png");
    let root = BitMapBackend::new(&bode_png, (1200, 450)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let (l, r) = root.split_horizontally(600);
    let nyq = std::f64::consts::PI / bode.sample_s;
    let omegas: Vec<f64> = (0..400)
        .map(|i| 1e-3 * (nyq * 0.999 / 1e-3).powf(i as f64 / 399.0))
        .collect();
    let names = ["surge", "sway", "yaw"];
    let mut mags = vec![];
    let mut phases = vec![];
    for (axis, name) in names.iter().enumerate() {
        let g = bode.loop_gain(axis, &omegas);
        mags.push((
            *name,
            omegas
                .iter()
                .zip(&g)
                .map(|(w, g)| (w.log10(), 20.0 * g.norm().log10()))
                .collect::<Curve>(),
        ));
        let mut prev = -270.0;
        let ph: Curve = omegas
            .iter()
            .zip(&g)
            .map(|(w, g)| {
                let mut p = g.arg().to_degrees();
                while p - prev > 180.0 {
                    p -= 360.0;
                }
                while p - prev < -180.0 {
                    p += 360.0;
                }
                prev = p;
                (w.log10(), p)
            })
            .collect();
        phases.push((*name, ph));
    }
    let title = format!("loop gain |L| at ω_n = {}", bode.omega_n);
    panel(&l, &title, "log10 ω (rad/s)", "dB", &mags)?;
    panel(&r, "phase of L", "log10 ω (rad/s)", "°", &phases)?;
    root.present().map_err(|e| anyhow!("{e}"))?;

    let mut md = format!("# Closed-loop analysis\n\n{}", analysis_table(rows));
    md.push_str("\n![poles](poles.png)\n\n![Bode](bode.png)\n");
    std::fs::write(dir.join("summary.md"), md).context("writing summary.md")?;
    Ok(())
}

/// The analysis rows as a Markdown table (for `summary.md` and the terminal).
pub fn analysis_table(rows: &[controller::loop_analysis::AnalysisRow]) -> String {
    let o =
        |v: Option<f64>, digits: usize| v.map_or("—".to_string(), |x| format!("{x:.digits$}"));
    let mut md = String::from(
        "| ω_n (rad/s) | estimator | stable | ζ min | PM (°) | GM (dB) | ω_c (rad/s) |\n|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        md.push_str(&format!(
            "| {:.3} | {} | {} | {:.3} | {} | {} | {} |\n",
            r.omega_n,
            r.estimator,
            r.stable,
            r.damping,
            o(r.phase_margin_deg, 1),
            o(r.gain_margin_db, 1),
            o(r.crossover_radps, 3)
        ));
    }
    md
}

/// Points, not lines: several poles share each ω_n.
fn scatter_panel(area: &Area, title: &str, series: &[(&str, Curve)]) -> Result<()> {
    let (x0, x1, y0, y1) = bounds(series);
    let pad = |a: f64, b: f64| ((b - a).abs() * 0.05).max(1e-6);
    let (px, py) = (pad(x0, x1), pad(y0, y1));
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d((x0 - px)..(x1 + px), (y0 - py)..(y1 + py))
        .map_err(|e| anyhow!("{e}"))?;
    chart
        .configure_mesh()
        .x_desc("ω_n (rad/s)")
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(|e| anyhow!("{e}"))?;
    for (i, (name, pts)) in series.iter().enumerate() {
        let c = COLORS[i % COLORS.len()];
        chart
            .draw_series(pts.iter().map(|&p| Circle::new(p, 3, c.filled())))
            .map_err(|e| anyhow!("{e}"))?
            .label(*name)
            .legend(move |(x, y)| Circle::new((x + 10, y), 3, c.filled()));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 13))
        .draw()
        .map_err(|e| anyhow!("{e}"))?;
    Ok(())
}

/// `capability.png`, in the manner of a DNV-ST-0111 capability plot: the largest wind held
/// (kn, radially) against the direction it comes from (0°, the bow, at the top;
/// counter-clockwise to port as the angles are in {B}), intact and after the worst single
/// jet lost, time-domain (thick) and quasi-static (thin); and `summary.md`.
pub fn capability_report(
    dir: &Path,
    rows: &[crate::capability::CapabilityRow],
    opts: &crate::capability::CapabilityOptions,
    wall_s: f64,
) -> Result<()> {
    fonts();
    let file = dir.join("capability.png");
    let root = BitMapBackend::new(&file, (860, 900)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let r_max = rows
        .iter()
        .flat_map(|r| [r.max_wind_kn, r.quasi_static_max_wind_kn])
        .fold(10.0f64, f64::max);
    let r_max = (r_max / 10.0).ceil() * 10.0;
    let to_xy = |deg: f64, r: f64| {
        let a = deg.to_radians();
        // 0° up, counter-clockwise (to port) to the left.
        (-r * a.sin(), r * a.cos())
    };
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "DP capability: largest wind held within 5 m and ±10° (kn)",
            ("sans-serif", 20),
        )
        .margin(16)
        .build_cartesian_2d(-r_max * 1.4..r_max * 1.4, -r_max * 1.4..r_max * 1.4)
        .map_err(|e| anyhow!("{e}"))?;
    // Rings every 10 kn, spokes every 30°.
    let mut ring = 10.0;
    while ring <= r_max + 1e-9 {
        let pts: Vec<(f64, f64)> = (0..=360).map(|d| to_xy(d as f64, ring)).collect();
        chart
            .draw_series(LineSeries::new(
                pts,
                RGBColor(200, 200, 200).stroke_width(1),
            ))
            .map_err(|e| anyhow!("{e}"))?;
        let (x, y) = to_xy(0.0, ring);
        chart
            .draw_series(std::iter::once(Text::new(
                format!("{ring:.0}"),
                (x + r_max * 0.01, y),
                ("sans-serif", 13),
            )))
            .map_err(|e| anyhow!("{e}"))?;
        ring += 10.0;
    }
    for d in (0..360).step_by(30) {
        chart
            .draw_series(LineSeries::new(
                [(0.0, 0.0), to_xy(d as f64, r_max)],
                RGBColor(220, 220, 220).stroke_width(1),
            ))
            .map_err(|e| anyhow!("{e}"))?;
        let (x, y) = to_xy(d as f64, r_max * 1.08);
        chart
            .draw_series(std::iter::once(Text::new(
                format!("{d}°"),
                (x - r_max * 0.03, y + r_max * 0.02),
                ("sans-serif", 14),
            )))
            .map_err(|e| anyhow!("{e}"))?;
    }
    let closed = |f: &dyn Fn(&crate::capability::CapabilityRow) -> f64| -> Vec<(f64, f64)> {
        let mut v: Vec<(f64, f64)> = rows.iter().map(|r| to_xy(r.heading_deg, f(r))).collect();
        if let Some(&p) = v.first() {
            v.push(p);
        }
        v
    };
    let curves: [Envelope; 4] = [
        (
            "intact, time domain",
            closed(&|r| r.max_wind_kn),
            COLORS[0],
            3,
        ),
        (
            "worst jet lost, time domain",
            closed(&|r| r.max_wind_kn_one_jet_failed),
            COLORS[1],
            3,
        ),
        (
            "intact, quasi-static",
            closed(&|r| r.quasi_static_max_wind_kn),
            COLORS[0],
            1,
        ),
        (
            "worst jet lost, quasi-static",
            closed(&|r| r.quasi_static_max_wind_kn_one_jet_failed),
            COLORS[1],
            1,
        ),
    ];
    for (name, pts, color, width) in curves {
        chart
            .draw_series(LineSeries::new(pts, color.stroke_width(width)))
            .map_err(|e| anyhow!("{e}"))?
            .label(name)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(width))
            });
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(|e| anyhow!("{e}"))?;
    root.present().map_err(|e| anyhow!("{e}"))?;
    let md = format!(
        "# DP capability\n\n\
         Largest steady wind at 10 m held within 5 m and ±10° over the second half of {:.0} s \
         runs, with its fully developed Pierson–Moskowitz sea (40 components) and a steady \
         {} kn current, all from the direction given (° counter-clockwise from the bow, x_b), \
         bisected to {} kn between 0 and {} kn. Quasi-static: the mean wind and current loads \
         against the allocation's limits (no saturation). Allocation {}; GPS noise {}. {} \
         directions in {:.1} s.\n\n![capability](capability.png)\n\n{}",
        opts.duration_s,
        opts.current_kn,
        opts.resolution_kn,
        opts.max_wind_kn,
        opts.allocation.name(),
        opts.noise
            .noise
            .as_ref()
            .map_or("none (exact fixes)".to_string(), |p| p
                .display()
                .to_string()),
        rows.len(),
        wall_s,
        capability_table(rows)
    );
    std::fs::write(dir.join("summary.md"), md).context("writing summary.md")?;
    Ok(())
}

/// The capability rows as a Markdown table.
pub fn capability_table(rows: &[crate::capability::CapabilityRow]) -> String {
    let mut s = String::from(
        "| from (°) | intact (kn) | worst jet lost (kn) | jet | A, B, C lost (kn) | quasi-static intact | quasi-static jet lost |\n|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        let j = r.max_wind_kn_jet_failed;
        s.push_str(&format!(
            "| {:.0} | {:.1} | {:.1} | {} | {:.1}, {:.1}, {:.1} | {:.1} | {:.1} |\n",
            r.heading_deg,
            r.max_wind_kn,
            r.max_wind_kn_one_jet_failed,
            r.failed_jet_worst,
            j[0],
            j[1],
            j[2],
            r.quasi_static_max_wind_kn,
            r.quasi_static_max_wind_kn_one_jet_failed
        ));
    }
    s
}

/// `histograms.png` (ē, Ē and the second half's largest position error over the runs, one
/// colour per group) and `summary.md` of a campaign.
pub fn campaign_report(
    dir: &Path,
    scenario: &str,
    groups: &[crate::campaign::CampaignStats],
    wall_s: f64,
) -> Result<()> {
    fonts();
    let file = dir.join("histograms.png");
    let root = BitMapBackend::new(&file, (1200, 420)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let areas = root.split_evenly((1, 3));
    type Metric = fn(&plant::metrics::MetricSummary) -> f64;
    let metrics: [(&str, Metric); 3] = [
        ("ē, mean position error (m)", |m| m.pos_error_avg_m),
        ("Ē (kJ)", |m| m.energy_avg_kj),
        ("2nd half max position error (m)", |m| {
            m.max_pos_error_second_half_m
        }),
    ];
    for (area, (title, f)) in areas.iter().zip(metrics) {
        let all: Vec<f64> = groups
            .iter()
            .flat_map(|g| g.per_run.iter().map(f))
            .filter(|v| v.is_finite())
            .collect();
        let (lo, hi) = all
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
                (a.min(v), b.max(v))
            });
        let (lo, hi) = if lo.is_finite() && hi > lo {
            (lo, hi)
        } else {
            (lo.min(0.0), lo.max(0.0) + 1.0)
        };
        const BINS: usize = 12;
        let width = (hi - lo) / BINS as f64;
        let counts: Vec<Vec<usize>> = groups
            .iter()
            .map(|g| {
                let mut c = vec![0usize; BINS];
                for v in g.per_run.iter().map(f) {
                    let b = (((v - lo) / width) as usize).min(BINS - 1);
                    c[b] += 1;
                }
                c
            })
            .collect();
        let top = counts.iter().flatten().copied().max().unwrap_or(1).max(1);
        let mut chart = ChartBuilder::on(area)
            .caption(title, ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(36)
            .y_label_area_size(40)
            .build_cartesian_2d(lo..hi + width * 1e-9, 0..top + 1)
            .map_err(|e| anyhow!("{e}"))?;
        chart
            .configure_mesh()
            .y_desc("runs")
            .x_labels(5)
            .label_style(("sans-serif", 12))
            .draw()
            .map_err(|e| anyhow!("{e}"))?;
        for (k, (g, c)) in groups.iter().zip(&counts).enumerate() {
            let color = COLORS[k % COLORS.len()];
            let share = width / groups.len() as f64;
            chart
                .draw_series(c.iter().enumerate().map(|(b, &n)| {
                    let x0 = lo + b as f64 * width + k as f64 * share;
                    Rectangle::new([(x0, 0), (x0 + share * 0.9, n)], color.mix(0.7).filled())
                }))
                .map_err(|e| anyhow!("{e}"))?
                .label(format!("ω_n {} {}", g.omega_n, g.estimator))
                .legend(move |(x, y)| {
                    Rectangle::new([(x, y - 5), (x + 12, y + 5)], color.filled())
                });
        }
        if groups.len() > 1 {
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .label_font(("sans-serif", 12))
                .draw()
                .map_err(|e| anyhow!("{e}"))?;
        }
    }
    root.present().map_err(|e| anyhow!("{e}"))?;
    let md = format!(
        "# Campaign `{scenario}`\n\n{} group(s) of {} runs (seed k moves the noise and the \
         disturbances on by k), {wall_s:.1} s.\n\n{}\n![histograms](histograms.png)\n",
        groups.len(),
        groups.first().map_or(0, |g| g.runs),
        campaign_table(groups)
    );
    std::fs::write(dir.join("summary.md"), md).context("writing summary.md")?;
    Ok(())
}

/// A campaign's groups as a Markdown table: mean [95 % interval] of each metric.
pub fn campaign_table(groups: &[crate::campaign::CampaignStats]) -> String {
    let f = |s: &crate::campaign::Stat, d: usize| {
        format!("{:.d$} [{:.d$}, {:.d$}]", s.mean, s.ci95_low, s.ci95_high)
    };
    let mut out = String::from(
        "| ω_n | estimator | runs | ē (m) | Ē (kJ) | PI | 2nd-half max (m) | azimuth travel (°/h) | settled |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    for g in groups {
        out.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            g.omega_n,
            g.estimator,
            g.runs,
            f(&g.pos_error_avg_m, 3),
            f(&g.energy_avg_kj, 0),
            f(&g.pi, 4),
            f(&g.max_pos_error_second_half_m, 2),
            f(&g.azimuth_travel_deg_per_h, 0),
            g.settled
        ));
    }
    out
}
