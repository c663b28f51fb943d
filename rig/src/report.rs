//! Reports: PNG plots and a `summary.md` for a run (the path with the 5 m circle as Fig. 16,
//! pose and velocities as Fig. 18, jets as Fig. 17, disturbances as Figs. 6–9), a sweep
//! (Figs. 12–13), the loop analysis (an s-plane pole map, damping, Bode with margins), the
//! capability envelope and a campaign's histograms. What each panel shows is decided here;
//! how a panel is laid out and drawn (legends off the data, envelopes, ticks) is
//! [`crate::plot`]'s. Text is drawn with an embedded DejaVu Sans through plotters' `ab_glyph`
//! path, so no system font or fontconfig is needed.

use std::path::Path;
use std::sync::Once;

use anyhow::{Context, Result, anyhow};
use plotters::prelude::*;
use plotters::style::FontStyle;

use plant::truth::TruthRow;

use crate::plot::{self, Axis, COLORS, Curve, GREY, Item, Kind, Layout, Panel};

static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");
static REGISTER: Once = Once::new();

fn fonts() {
    REGISTER.call_once(|| {
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

/// One PNG as drawn: its file name and its panels' layouts.
#[derive(Debug, Clone)]
pub struct Image {
    /// The file's name in the report's folder.
    pub file: String,
    /// Each panel as laid out and drawn.
    pub panels: Vec<Layout>,
}

/// Draws `panels` on a `size` px PNG split evenly into `grid` (rows, columns).
fn image(
    dir: &Path,
    file: &str,
    size: (u32, u32),
    grid: (usize, usize),
    panels: &[Panel],
) -> Result<Image> {
    let path = dir.join(file);
    let root = BitMapBackend::new(&path, size).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let areas = root.split_evenly(grid);
    let mut out = vec![];
    for (a, p) in areas.iter().zip(panels) {
        out.push(plot::panel(a, p).with_context(|| format!("{file}: {}", p.title))?);
    }
    root.present()
        .map_err(|e| anyhow!("{e}"))
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(Image {
        file: file.into(),
        panels: out,
    })
}

/// Every row's (t, f(row)): the layout decimates long ones to envelopes.
fn ts(rows: &[TruthRow], f: impl Fn(&TruthRow) -> f64) -> Curve {
    rows.iter().map(|r| (r.t_s, f(r))).collect()
}

/// Azimuths in 0..360°: the jets mostly push near φ = 180°, where ±180° would wrap.
fn deg360(rad: f64) -> f64 {
    rad.to_degrees().rem_euclid(360.0)
}

/// A time-series panel: one trace per named curve.
fn time_panel(title: &str, unit: &str, curves: Vec<(&str, Curve)>) -> Panel {
    let mut p = Panel::new(title, Axis::new("t (s)"), Axis::new(unit));
    for (i, (name, c)) in curves.into_iter().enumerate() {
        p.items.push(Item::trace(name, COLORS[i % COLORS.len()], c));
    }
    p
}

/// Fig. 16: the path with the 5 m station circle, the start and the target.
fn path_panel(rows: &[TruthRow], target: (f64, f64)) -> Panel {
    let r = rows.iter().fold(6.0f64, |m, p| {
        m.max((p.x_m - target.0).abs())
            .max((p.y_m - target.1).abs())
    }) * 1.1;
    let circle: Curve = (0..=360)
        .map(|d| {
            let a = (d as f64).to_radians();
            (target.0 + 5.0 * a.cos(), target.1 + 5.0 * a.sin())
        })
        .collect();
    let mut p = Panel::new(
        "Fig. 16: platform path (CM) and the 5 m station circle",
        Axis::over("east x (m)", target.0 - r, target.0 + r),
        Axis::over("north y (m)", target.1 - r, target.1 + r),
    );
    p.equal_aspect = true;
    p.title_px = 20;
    p.with(Item::data(
        "5 m circle",
        BLACK,
        Kind::Line {
            pts: circle,
            width: 1,
            marked: false,
        },
    ))
    .with(Item::data(
        "path",
        COLORS[0],
        Kind::Line {
            pts: rows.iter().map(|p| (p.x_m, p.y_m)).collect(),
            width: 2,
            marked: false,
        },
    ))
    .with(Item::data(
        "start",
        COLORS[1],
        Kind::Points {
            pts: rows.first().map(|s| (s.x_m, s.y_m)).into_iter().collect(),
            size: 6,
        },
    ))
    .with(Item::data(
        "target",
        BLACK,
        Kind::Crosses {
            pts: vec![target],
            size: 8,
        },
    ))
}

/// A real-time run's timing: the publication jitter and the fix-to-applied-command latency,
/// as histograms (counts per bin; the last bin is everything beyond).
fn timing_panels(h: &plant::run::TimingHistograms) -> Vec<Panel> {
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
    let line = |pts| Kind::Line {
        pts,
        width: 1,
        marked: false,
    };
    vec![
        Panel::new(
            "publication jitter (late by)",
            Axis::new("ms"),
            Axis::new("fixes"),
        )
        .with(Item::data("", COLORS[0], line(steps(&h.publish_jitter)))),
        Panel::new(
            "fix published → its command applied",
            Axis::new("ms"),
            Axis::new("fixes"),
        )
        .with(Item::data("", COLORS[0], line(steps(&h.command_latency)))),
    ]
}

/// Plots of one run, and `summary.md` with the summary's figures.
pub fn run_report(
    dir: &Path,
    summary: &crate::summary::RunSummary,
    rows: &[TruthRow],
    target: (f64, f64),
) -> Result<()> {
    run_images(dir, summary, rows, target).map(drop)
}

/// [`run_report`], giving back what each image's panels are.
pub fn run_images(
    dir: &Path,
    summary: &crate::summary::RunSummary,
    rows: &[TruthRow],
    target: (f64, f64),
) -> Result<Vec<Image>> {
    fonts();
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut images = vec![image(
        dir,
        "path.png",
        (800, 800),
        (1, 1),
        &[path_panel(rows, target)],
    )?];
    let pose = vec![
        time_panel("Fig. 18a: position x", "m", vec![("", ts(rows, |r| r.x_m))]),
        time_panel(
            "Fig. 18b: surge velocity u",
            "m/s",
            vec![("", ts(rows, |r| r.u_mps))],
        ),
        time_panel("Fig. 18c: position y", "m", vec![("", ts(rows, |r| r.y_m))]),
        time_panel(
            "Fig. 18d: sway velocity v",
            "m/s",
            vec![("", ts(rows, |r| r.v_mps))],
        ),
        time_panel(
            "Fig. 18e: heading ψ",
            "deg",
            vec![("", ts(rows, |r| r.psi_rad.to_degrees()))],
        ),
        time_panel(
            "Fig. 18f: yaw rate r",
            "deg/s",
            vec![("", ts(rows, |r| r.r_radps.to_degrees()))],
        ),
    ];
    images.push(image(
        dir,
        "pose_velocities.png",
        (1200, 900),
        (3, 2),
        &pose,
    )?);
    let mut jets = vec![];
    for (i, jet) in ["A", "B", "C"].iter().enumerate() {
        let (ft, fa) = [("17a", "17b"), ("17c", "17d"), ("17e", "17f")][i];
        jets.push(time_panel(
            &format!("Fig. {ft}: jet {jet} thrust"),
            "kN",
            vec![
                ("commanded", ts(rows, |r| r.jets[i].thrust_cmd_n / 1e3)),
                ("actual", ts(rows, |r| r.jets[i].thrust_n / 1e3)),
            ],
        ));
        jets.push(time_panel(
            &format!("Fig. {fa}: jet {jet} angle φ, 0–360°"),
            "deg",
            vec![
                ("commanded", ts(rows, |r| deg360(r.jets[i].azimuth_cmd_rad))),
                ("actual", ts(rows, |r| deg360(r.jets[i].azimuth_rad))),
            ],
        ));
    }
    images.push(image(dir, "jets.png", (1200, 900), (3, 2), &jets)?);
    let dist = vec![
        time_panel(
            "Fig. 6: sea current speed",
            "m/s",
            vec![("", ts(rows, |r| r.current_speed_mps))],
        ),
        time_panel(
            "Fig. 6: current direction (toward, from east)",
            "deg",
            vec![("", ts(rows, |r| deg360(r.current_direction_rad)))],
        ),
        time_panel(
            "Fig. 7: wind speed",
            "m/s",
            vec![("", ts(rows, |r| r.wind_speed_mps))],
        ),
        time_panel(
            "Fig. 7: wind direction (toward, from east)",
            "deg",
            vec![("", ts(rows, |r| deg360(r.wind_direction_rad)))],
        ),
        time_panel(
            "Fig. 8: wave elevation at the CM",
            "m",
            vec![("", ts(rows, |r| r.wave_elevation_m))],
        ),
        time_panel(
            "Fig. 9: wind loads in {B}",
            "kN, kN·m/10",
            vec![
                ("f_x", ts(rows, |r| r.wind_load[0] / 1e3)),
                ("f_y", ts(rows, |r| r.wind_load[1] / 1e3)),
                ("n_z / 10 m", ts(rows, |r| r.wind_load[2] / 1e4)),
            ],
        ),
    ];
    images.push(image(dir, "disturbances.png", (1200, 900), (3, 2), &dist)?);
    let mut md = summary.markdown();
    if let Some(h) = &summary.plant.timing {
        images.push(image(
            dir,
            "timing.png",
            (1200, 400),
            (1, 2),
            &timing_panels(h),
        )?);
        md.push_str("\n![real-time timing](timing.png)\n");
    }
    std::fs::write(dir.join("summary.md"), md).context("writing summary.md")?;
    Ok(images)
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
    sweep_images(dir, rows, findings).map(drop)
}

/// [`sweep_report`], giving back what each image's panels are.
pub fn sweep_images(dir: &Path, rows: &[SweepRow], findings: &str) -> Result<Vec<Image>> {
    fonts();
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut sets: Vec<u32> = rows.iter().map(|r| r.set).collect();
    sets.sort();
    sets.dedup();
    let seeded = !rows.is_empty() && rows.iter().all(|r| r.seeds.is_some());
    // Each set's curve with a marker at every sampled ω_n; with seeds, the means and each
    // set's 95 % interval as a band around them.
    let curves = |plain: fn(&SweepRow) -> f64,
                  stat: fn(&crate::campaign::CampaignStats) -> crate::campaign::Stat,
                  scale: f64|
     -> Vec<Item> {
        let mut out = vec![];
        for (k, &s) in sets.iter().enumerate() {
            let c = COLORS[k % COLORS.len()];
            let of = rows.iter().filter(|r| r.set == s);
            if seeded {
                let st = |r: &SweepRow| r.seeds.as_ref().map(stat);
                out.push(Item::data(
                    &format!("set {s} 95 %"),
                    c,
                    Kind::Band(
                        of.clone()
                            .filter_map(|r| {
                                st(r)
                                    .map(|x| (r.omega_n(), x.ci95_low / scale, x.ci95_high / scale))
                            })
                            .collect(),
                    ),
                ));
                out.push(Item::marked(
                    &format!("set {s} mean"),
                    c,
                    of.filter_map(|r| st(r).map(|x| (r.omega_n(), x.mean / scale)))
                        .collect(),
                ));
            } else {
                out.push(Item::marked(
                    &format!("set {s}"),
                    c,
                    of.map(|r| (r.omega_n(), plain(r))).collect(),
                ));
            }
        }
        out
    };
    let w = || Axis::new("ω_n (rad/s)");
    let mut energy = Panel::new("Fig. 12: mean jet energy Ē", w(), Axis::new("MJ"));
    energy.items = curves(|r| r.energy_avg_kj() / 1e3, |s| s.energy_avg_kj, 1e3);
    let mut error = Panel::new("Fig. 12: mean position error ē", w(), Axis::new("m"));
    error.items = curves(|r| r.pos_error_avg_m(), |s| s.pos_error_avg_m, 1.0);
    let mut pi = Panel::new(
        "Fig. 13: PI = Ē/2·10⁵ + ē/8 (Ē in kJ)",
        w(),
        Axis::new("PI"),
    );
    pi.items = curves(|r| r.pi(), |s| s.pi, 1.0);
    let images = vec![
        image(
            dir,
            "fig12_energy_error.png",
            (1200, 450),
            (1, 2),
            &[energy, error],
        )?,
        image(dir, "fig13_pi.png", (700, 450), (1, 1), &[pi])?,
    ];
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
    Ok(images)
}

/// A colour per ω_n, dark (slow) to light (fast), the way a colour map reads.
fn ramp(f: f64) -> RGBColor {
    const STOPS: [(u8, u8, u8); 5] = [
        (68, 1, 84),
        (59, 82, 139),
        (33, 145, 140),
        (94, 181, 78),
        (222, 160, 20),
    ];
    let f = f.clamp(0.0, 1.0) * (STOPS.len() - 1) as f64;
    let (i, t) = (
        (f.floor() as usize).min(STOPS.len() - 2),
        f - f.floor().min(3.0),
    );
    let mix = |a: u8, b: u8| (a as f64 + (b as f64 - a as f64) * t).round() as u8;
    let (a, b) = (STOPS[i], STOPS[i + 1]);
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// The damping ratio of a pole s.
fn zeta(p: [f64; 2]) -> f64 {
    -p[0] / p[0].hypot(p[1])
}

/// `poles.png`: the s-plane map of the slow poles (s = ln z / T, scaled by ω_n) with lines of
/// constant ζ, beside ζ against ω_n.
fn pole_panels(rows: &[controller::loop_analysis::AnalysisRow]) -> Vec<Panel> {
    // The poles that decide the loop: slower than 10 ω_n (jets' and filters' own fast poles
    // are in the JSON).
    let slow = |row: &controller::loop_analysis::AnalysisRow| -> Vec<[f64; 2]> {
        row.poles
            .iter()
            .filter(|p| p[0].hypot(p[1]) < 10.0 * row.omega_n)
            .map(|p| [p[0] / row.omega_n, p[1] / row.omega_n])
            .collect()
    };
    let all: Vec<[f64; 2]> = rows.iter().flat_map(slow).collect();
    let re_min = all.iter().map(|p| p[0]).fold(-1.5f64, f64::min) * 1.08;
    let im_max = all.iter().map(|p| p[1].abs()).fold(1.0f64, f64::max) * 1.1;
    let re_max = -re_min * 0.12;
    let mut map = Panel::new(
        format!(
            "slow closed-loop poles s/ω_n, s = ln z / T ({})",
            rows.first().map_or("", |r| r.estimator)
        ),
        Axis::over("Re s/ω_n", re_min, re_max),
        Axis::over("Im s/ω_n", -im_max, im_max),
    );
    map.equal_aspect = true;
    map.items.push(Item::furniture(GREY, Kind::VLine(0.0)));
    map.items.push(Item::furniture(GREY, Kind::HLine(0.0)));
    // |s| = ω_n: where (22) puts the design's triple pole, at −1.
    let unit: Curve = (90..=270)
        .map(|d| {
            let a = (d as f64).to_radians();
            (a.cos(), a.sin())
        })
        .collect();
    map.items.push(Item::furniture(
        RGBColor(200, 200, 200),
        Kind::Line {
            pts: unit,
            width: 1,
            marked: false,
        },
    ));
    for z in [0.3, 0.5, 0.7, 0.9] {
        let s = (1.0f64 - z * z).sqrt();
        // Out to the range's edge: the ray (−ζ, ±√(1−ζ²)) t.
        let t = (-re_min / z).min(im_max / s);
        for sign in [1.0, -1.0] {
            map.items.push(Item::furniture(
                GREY,
                Kind::Line {
                    pts: vec![(0.0, 0.0), (-z * t, sign * s * t)],
                    width: 1,
                    marked: false,
                },
            ));
        }
        map.items.push(Item::furniture(
            RGBColor(90, 90, 90),
            Kind::Text {
                at: (-z * t, s * t),
                offset: (2, 2),
                text: format!("ζ {z}"),
            },
        ));
    }
    let n = rows.len().max(2) - 1;
    for (k, row) in rows.iter().enumerate() {
        let pts: Curve = slow(row)
            .iter()
            .flat_map(|p| [(p[0], p[1]), (p[0], -p[1])])
            .collect();
        map.items.push(Item::data(
            &format!("ω_n {}", row.omega_n),
            ramp(k as f64 / n as f64),
            Kind::Points { pts, size: 4 },
        ));
    }
    map.items.push(Item::data(
        "design −ω_n (22)",
        BLACK,
        Kind::Crosses {
            pts: vec![(-1.0, 0.0)],
            size: 7,
        },
    ));
    let damping = Panel::new(
        "damping ratio ζ of the closed loop",
        Axis::new("ω_n (rad/s)"),
        Axis::new("ζ"),
    )
    .with(Item::data(
        "each slow complex pole",
        GREY,
        Kind::Points {
            pts: rows
                .iter()
                .flat_map(|r| {
                    slow(r)
                        .into_iter()
                        .filter(|p| p[1] > 1e-9)
                        .map(move |p| (r.omega_n, zeta(p)))
                })
                .collect(),
            size: 3,
        },
    ))
    .with(Item::marked(
        "smallest ζ (all poles)",
        COLORS[0],
        rows.iter().map(|r| (r.omega_n, r.damping)).collect(),
    ));
    vec![map, damping]
}

/// The loop's phase in degrees, unwrapped, referred as `LinearLoop::margins` refers it (the
/// low-frequency triple integrator's −270°).
fn unwrapped_phase(g: &[nalgebra::Complex<f64>]) -> Vec<f64> {
    let mut out = Vec::with_capacity(g.len());
    let mut prev = f64::NAN;
    for z in g {
        let mut p = z.arg().to_degrees();
        if prev.is_nan() {
            if p > -90.0 {
                p -= 360.0;
            }
        } else {
            while p - prev > 180.0 {
                p -= 360.0;
            }
            while p - prev < -180.0 {
                p += 360.0;
            }
        }
        out.push(p);
        prev = p;
    }
    out
}

/// The first crossing of −180° (mod 360°) above `from` rad/s: (ω, |L| in dB there).
fn phase_crossing(omegas: &[f64], phase: &[f64], mag_db: &[f64], from: f64) -> Option<(f64, f64)> {
    (1..omegas.len())
        .filter(|&i| omegas[i] > from)
        .find_map(|i| {
            let k0 = ((phase[i - 1] + 180.0) / 360.0).floor();
            let k1 = ((phase[i] + 180.0) / 360.0).floor();
            (k0 != k1).then(|| {
                let level = k0.max(k1) * 360.0 - 180.0;
                let f = ((level - phase[i - 1]) / (phase[i] - phase[i - 1])).clamp(0.0, 1.0);
                let w = omegas[i - 1] * (omegas[i] / omegas[i - 1]).powf(f);
                (w, mag_db[i - 1] + f * (mag_db[i] - mag_db[i - 1]))
            })
        })
}

/// `bode.png`: |L| in dB and its phase on logarithmic frequency axes, each axis's loop
/// broken at the law's output, with the worst axis's phase margin (at the gain crossover
/// ω_c) and gain margin (at the phase crossover ω₁₈₀ above it) marked.
fn bode_panels(bode: &controller::loop_analysis::LinearLoop) -> Vec<Panel> {
    let nyq = std::f64::consts::PI / bode.sample_s;
    let (lo, hi) = (1e-3, nyq * 0.999);
    let omegas: Vec<f64> = (0..400)
        .map(|i| lo * (hi / lo).powf(i as f64 / 399.0))
        .collect();
    let mut mag = Panel::new(
        format!("loop gain |L(e^jωT)| at ω_n = {}", bode.omega_n),
        Axis::log("ω (rad/s)", lo, hi),
        Axis::new("dB"),
    );
    let mut phase = Panel::new(
        "phase of L",
        Axis::log("ω (rad/s)", lo, hi),
        Axis::new("deg"),
    );
    mag.items.push(Item::furniture(GREY, Kind::HLine(0.0)));
    phase.items.push(Item::furniture(GREY, Kind::HLine(-180.0)));
    let mut curves = vec![];
    for (axis, name) in ["surge", "sway", "yaw"].iter().enumerate() {
        let g = bode.loop_gain(axis, &omegas);
        let db: Vec<f64> = g.iter().map(|g| 20.0 * g.norm().log10()).collect();
        let ph = unwrapped_phase(&g);
        // Widest first: the three loops nearly coincide, and each stays visible.
        let line = |v: &[f64]| Kind::Line {
            pts: omegas.iter().copied().zip(v.iter().copied()).collect(),
            width: 3 - axis as u32,
            marked: false,
        };
        mag.items.push(Item::data(name, COLORS[axis], line(&db)));
        phase.items.push(Item::data(name, COLORS[axis], line(&ph)));
        curves.push((bode.margins(axis), db, ph));
    }
    let worst = |f: fn(&controller::loop_analysis::AxisMargins) -> Option<f64>| {
        curves
            .iter()
            .filter(|c| f(&c.0).is_some())
            .min_by(|a, b| f(&a.0).unwrap_or(0.0).total_cmp(&f(&b.0).unwrap_or(0.0)))
    };
    let mark = BLACK;
    if let Some((m, _, ph)) = worst(|m| m.phase_margin_deg) {
        let (wc, pm) = (
            m.crossover_radps.unwrap_or(f64::NAN),
            m.phase_margin_deg.unwrap_or(0.0),
        );
        let text = format!("PM {pm:.1}° at ω_c {wc:.3} rad/s ({})", m.axis);
        let top = ph.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        for p in [&mut mag, &mut phase] {
            p.items.push(Item::data("", mark, Kind::VLine(wc)));
        }
        phase.items.push(Item::data(
            &text,
            mark,
            Kind::Line {
                pts: vec![(wc, -180.0), (wc, -180.0 + pm)],
                width: 4,
                marked: false,
            },
        ));
        phase.items.push(Item::data(
            "",
            mark,
            Kind::Text {
                at: (wc, top),
                offset: (5, -18),
                text: format!("ω_c, PM {pm:.1}°"),
            },
        ));
    }
    if curves.iter().all(|c| c.0.gain_margin_db.is_none()) {
        // Said, not left out: no gain margin below Nyquist is a finding, not a gap.
        let end = curves
            .iter()
            .filter_map(|c| c.1.last().copied())
            .fold(f64::NEG_INFINITY, f64::max);
        mag.items.push(Item::data(
            "",
            mark,
            Kind::Text {
                at: (hi, end),
                offset: (-400, -40),
                text: format!(
                    "no −180° crossing below π/T = {nyq:.1} rad/s (|L| {end:.0} dB there)"
                ),
            },
        ));
    }
    if let Some((m, db, ph)) = worst(|m| m.gain_margin_db) {
        let gm = m.gain_margin_db.unwrap_or(0.0);
        let from = m.crossover_radps.unwrap_or(0.0);
        if let Some((w180, at_db)) = phase_crossing(&omegas, ph, db, from) {
            let text = format!("GM {gm:.1} dB at ω₁₈₀ {w180:.2} rad/s ({})", m.axis);
            for p in [&mut mag, &mut phase] {
                p.items.push(Item::data("", mark, Kind::VLine(w180)));
            }
            mag.items.push(Item::data(
                &text,
                mark,
                Kind::Line {
                    pts: vec![(w180, at_db), (w180, 0.0)],
                    width: 4,
                    marked: false,
                },
            ));
            mag.items.push(Item::data(
                "",
                mark,
                Kind::Text {
                    at: (w180, 0.0),
                    offset: (-110, -22),
                    text: format!("ω₁₈₀, GM {gm:.1} dB"),
                },
            ));
        }
    }
    vec![mag, phase]
}

/// `hil analyze --report`: the slow closed-loop poles as an s-plane map and their damping
/// against ω_n, a Bode plot of each axis's loop at the chosen ω_n with its margins, and
/// `summary.md` with the table.
pub fn analysis_report(
    dir: &Path,
    rows: &[controller::loop_analysis::AnalysisRow],
    bode: &controller::loop_analysis::LinearLoop,
) -> Result<()> {
    analysis_images(dir, rows, bode).map(drop)
}

/// [`analysis_report`], giving back what each image's panels are.
pub fn analysis_images(
    dir: &Path,
    rows: &[controller::loop_analysis::AnalysisRow],
    bode: &controller::loop_analysis::LinearLoop,
) -> Result<Vec<Image>> {
    fonts();
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let images = vec![
        image(dir, "poles.png", (1300, 560), (1, 2), &pole_panels(rows))?,
        image(dir, "bode.png", (1300, 500), (1, 2), &bode_panels(bode))?,
    ];
    let mut md = format!("# Closed-loop analysis\n\n{}", analysis_table(rows));
    md.push_str("\n![poles](poles.png)\n\n![Bode](bode.png)\n");
    std::fs::write(dir.join("summary.md"), md).context("writing summary.md")?;
    Ok(images)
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
    capability_images(dir, rows, opts, wall_s).map(drop)
}

fn capability_panel(rows: &[crate::capability::CapabilityRow]) -> Panel {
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
    let e = r_max * 1.25;
    let mut p = Panel::new(
        "DP capability: largest wind held within 5 m and ±10° (kn)",
        Axis::over("", -e, e),
        Axis::over("", -e, e),
    );
    p.no_mesh = true;
    p.equal_aspect = true;
    p.title_px = 20;
    let line = |pts: Curve, width: u32| Kind::Line {
        pts,
        width,
        marked: false,
    };
    // Rings every 10 kn, spokes every 30°.
    let mut ring = 10.0;
    while ring <= r_max + 1e-9 {
        let pts: Curve = (0..=360).map(|d| to_xy(d as f64, ring)).collect();
        p.items
            .push(Item::furniture(RGBColor(200, 200, 200), line(pts, 1)));
        p.items.push(Item::furniture(
            BLACK,
            Kind::Text {
                at: to_xy(0.0, ring),
                offset: (3, -15),
                text: format!("{ring:.0}"),
            },
        ));
        ring += 10.0;
    }
    for d in (0..360).step_by(30) {
        p.items.push(Item::furniture(
            RGBColor(220, 220, 220),
            line(vec![(0.0, 0.0), to_xy(d as f64, r_max)], 1),
        ));
        p.items.push(Item::furniture(
            BLACK,
            Kind::Text {
                at: to_xy(d as f64, r_max * 1.1),
                offset: (-12, -7),
                text: format!("{d}°"),
            },
        ));
    }
    let closed = |f: &dyn Fn(&crate::capability::CapabilityRow) -> f64| -> Curve {
        let mut v: Curve = rows.iter().map(|r| to_xy(r.heading_deg, f(r))).collect();
        if let Some(&q) = v.first() {
            v.push(q);
        }
        v
    };
    type Of = fn(&crate::capability::CapabilityRow) -> f64;
    let curves: [(&str, Of, RGBColor, u32); 4] = [
        ("intact, time domain", |r| r.max_wind_kn, COLORS[0], 3),
        (
            "worst jet lost, time domain",
            |r| r.max_wind_kn_one_jet_failed,
            COLORS[1],
            3,
        ),
        (
            "intact, quasi-static",
            |r| r.quasi_static_max_wind_kn,
            COLORS[0],
            1,
        ),
        (
            "worst jet lost, quasi-static",
            |r| r.quasi_static_max_wind_kn_one_jet_failed,
            COLORS[1],
            1,
        ),
    ];
    for (name, f, color, width) in curves {
        p.items
            .push(Item::data(name, color, line(closed(&f), width)));
    }
    p
}

/// [`capability_report`], giving back what its image's panel is.
pub fn capability_images(
    dir: &Path,
    rows: &[crate::capability::CapabilityRow],
    opts: &crate::capability::CapabilityOptions,
    wall_s: f64,
) -> Result<Vec<Image>> {
    fonts();
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let images = vec![image(
        dir,
        "capability.png",
        (860, 900),
        (1, 1),
        &[capability_panel(rows)],
    )?];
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
    Ok(images)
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
    campaign_images(dir, scenario, groups, wall_s).map(drop)
}

/// [`campaign_report`], giving back what its image's panels are.
pub fn campaign_images(
    dir: &Path,
    scenario: &str,
    groups: &[crate::campaign::CampaignStats],
    wall_s: f64,
) -> Result<Vec<Image>> {
    fonts();
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    type Metric = fn(&plant::metrics::MetricSummary) -> f64;
    let metrics: [(&str, &str, Metric); 3] = [
        ("ē, mean position error", "m", |m| m.pos_error_avg_m),
        ("Ē, mean jet energy", "MJ", |m| m.energy_avg_kj / 1e3),
        ("2nd half max position error", "m", |m| {
            m.max_pos_error_second_half_m
        }),
    ];
    let mut panels = vec![];
    for (title, unit, f) in metrics {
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
            let c = if lo.is_finite() { lo } else { 0.0 };
            (c - 0.5, c + 0.5)
        };
        const BINS: usize = 12;
        let width = (hi - lo) / BINS as f64;
        let mut p = Panel::new(title, Axis::over(unit, lo, hi), Axis::new("runs"));
        p.title_px = 16;
        // A third of the width each: fewer labels, or they run into each other.
        p.x.labels = Some(6);
        for (k, g) in groups.iter().enumerate() {
            let mut c = [0usize; BINS];
            for v in g.per_run.iter().map(f).filter(|v| v.is_finite()) {
                c[(((v - lo) / width) as usize).min(BINS - 1)] += 1;
            }
            let share = width / groups.len() as f64;
            let bars = c
                .iter()
                .enumerate()
                .filter(|(_, n)| **n > 0)
                .map(|(b, &n)| {
                    let x0 = lo + b as f64 * width + k as f64 * share;
                    [(x0, 0.0), (x0 + share * 0.9, n as f64)]
                })
                .collect();
            let label = if groups.len() > 1 {
                format!("ω_n {} {}", g.omega_n, g.estimator)
            } else {
                String::new()
            };
            p.items.push(Item::data(
                &label,
                COLORS[k % COLORS.len()],
                Kind::Bars(bars),
            ));
        }
        // Counts from zero, with room above the tallest bar.
        let top = p
            .items
            .iter()
            .flat_map(|i| match &i.kind {
                Kind::Bars(b) => b.iter().map(|r| r[1].1).collect::<Vec<_>>(),
                _ => vec![],
            })
            .fold(1.0f64, f64::max);
        p.y.range = Some((0.0, top * 1.15));
        p.y.labels = Some((top as usize + 1).min(10));
        panels.push(p);
    }
    let images = vec![image(dir, "histograms.png", (1200, 420), (1, 3), &panels)?];
    let md = format!(
        "# Campaign `{scenario}`\n\n{} group(s) of {} runs (seed k moves the noise and the \
         disturbances on by k), {wall_s:.1} s.\n\n{}\n![histograms](histograms.png)\n",
        groups.len(),
        groups.first().map_or(0, |g| g.runs),
        campaign_table(groups)
    );
    std::fs::write(dir.join("summary.md"), md).context("writing summary.md")?;
    Ok(images)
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::harness::{NoiseOptions, controller_config_for, fixtures_dir, simulate};
    use crate::scenario::RigScenario;
    use controller::config::EstimatorKind;
    use controller::loop_analysis::{LinearLoop, OperatingPoint, analyze};

    fn scratch(name: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("report-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    fn fig16(duration_s: f64) -> RigScenario {
        let mut s = RigScenario::load(&fixtures_dir().join("scenarios/paper-fig16.toml")).unwrap();
        s.plant.duration_s = duration_s;
        s
    }

    /// What every panel of every report must keep: no plotted point under its legend, no
    /// "-0" tick label, something plotted.
    fn assert_readable(images: &[Image]) {
        for im in images {
            for p in &im.panels {
                let what = format!("{}: {:?}", im.file, p.title);
                assert!(!p.points.is_empty(), "{what}: nothing plotted");
                if let Some(b) = p.legend {
                    let under: Vec<_> = p.points.iter().filter(|q| b.contains(**q)).collect();
                    assert!(
                        under.is_empty(),
                        "{what}: legend {b:?} ({:?}) covers {} plotted points, e.g. {:?}",
                        p.legend_place,
                        under.len(),
                        under.first()
                    );
                }
                for t in &p.tick_labels {
                    let negative_zero = t
                        .strip_prefix('-')
                        .is_some_and(|r| r.chars().all(|c| c == '0' || c == '.'));
                    assert!(!negative_zero, "{what}: tick label {t:?}");
                }
            }
        }
    }

    fn panel<'a>(images: &'a [Image], file: &str, title: &str) -> &'a Layout {
        images
            .iter()
            .find(|i| i.file == file)
            .and_then(|i| i.panels.iter().find(|p| p.title.starts_with(title)))
            .unwrap_or_else(|| panic!("{file}: no panel {title:?}"))
    }

    #[test]
    fn every_panel_of_a_runs_report_keeps_its_legend_off_the_data() {
        let s = fig16(900.0);
        let r = simulate(
            &s,
            controller_config_for(&s),
            &NoiseOptions::none(),
            None,
            true,
        )
        .unwrap();
        let dir = scratch("run");
        let images = run_images(
            &dir,
            &r.run_summary(),
            &r.rows,
            (s.plant.target.x_m, s.plant.target.y_m),
        )
        .unwrap();
        assert_readable(&images);
        let files: Vec<&str> = images.iter().map(|i| i.file.as_str()).collect();
        assert_eq!(
            files,
            [
                "path.png",
                "pose_velocities.png",
                "jets.png",
                "disturbances.png"
            ]
        );
        // 900 s of fixes at 5 Hz is several samples per pixel column: envelopes, whose
        // legends (two or three series) had sat on the data.
        for (file, title) in [
            ("pose_velocities.png", "Fig. 18b: surge velocity u"),
            ("pose_velocities.png", "Fig. 18d: sway velocity v"),
            ("pose_velocities.png", "Fig. 18f: yaw rate r"),
            ("disturbances.png", "Fig. 8: wave elevation"),
            ("jets.png", "Fig. 17a: jet A thrust"),
            ("jets.png", "Fig. 17f: jet C angle"),
        ] {
            assert!(panel(&images, file, title).envelopes > 0, "{file}: {title}");
        }
        for (file, title) in [
            ("jets.png", "Fig. 17a"),
            ("jets.png", "Fig. 17d"),
            ("disturbances.png", "Fig. 9: wind loads"),
        ] {
            assert!(
                panel(&images, file, title).legend.is_some(),
                "{file}: {title}"
            );
        }
        assert!(
            panel(&images, "path.png", "Fig. 16: platform path")
                .legend
                .is_some()
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn the_analysis_draws_log_frequency_bode_plots_and_an_s_plane_map() {
        let grid = [0.02, 0.04, 0.07, 0.11];
        for kind in [EstimatorKind::Kalman, EstimatorKind::Butterworth] {
            let mut cfg = controller::ControllerConfig::default();
            cfg.estimator.kind = kind;
            let rows = analyze(&cfg, &grid, OperatingPoint::default()).unwrap();
            let mut c = cfg.clone();
            c.omega_n = 0.04;
            let l = LinearLoop::new(&c, OperatingPoint::default()).unwrap();
            let dir = scratch(&format!("analysis-{}", kind.name()));
            let images = analysis_images(&dir, &rows, &l).unwrap();
            assert_readable(&images);
            let bode = &images.iter().find(|i| i.file == "bode.png").unwrap().panels;
            assert_eq!(bode.len(), 2);
            for p in bode {
                assert!(
                    p.x_log && !p.y_log,
                    "{}: the frequency axis is logarithmic",
                    p.title
                );
                for decade in ["0.01", "0.1", "1", "10"] {
                    assert!(
                        p.tick_labels.iter().any(|t| t == decade),
                        "{}: {:?}",
                        p.title,
                        p.tick_labels
                    );
                }
                assert!(p.legend.is_some());
            }
            let entries = |i: usize| -> Vec<&str> {
                bode[i]
                    .legend_entries
                    .iter()
                    .map(|e| e.0.as_str())
                    .collect()
            };
            assert!(
                entries(1).iter().any(|e| e.starts_with("PM ")),
                "{:?}",
                entries(1)
            );
            // The Kalman loop's phase never falls through −180° below Nyquist; the
            // Butterworth loop's does, and its gain margin is marked there.
            let gm = entries(0).iter().any(|e| e.starts_with("GM "));
            assert_eq!(gm, kind == EstimatorKind::Butterworth, "{:?}", entries(0));
            let map = panel(&images, "poles.png", "slow closed-loop poles");
            assert!(!map.x_log && !map.y_log);
            // Equal scales, so the lines of constant ζ have their true angles.
            let upp_x = (map.x_range.1 - map.x_range.0) / map.plot.width() as f64;
            let upp_y = (map.y_range.1 - map.y_range.0) / map.plot.height() as f64;
            assert!((upp_x / upp_y - 1.0).abs() < 1e-9, "{upp_x} vs {upp_y}");
            assert_eq!(
                map.legend_entries.len(),
                grid.len() + 1,
                "a colour per ω_n and the design"
            );
            let _ = std::fs::remove_dir_all(&dir);
        }
    }

    #[test]
    fn a_sweep_a_campaign_and_the_capability_keep_their_legends_off_the_data() {
        let sets = crate::sweep::load_sets(&fixtures_dir().join("scenarios"), &[1, 3]).unwrap();
        let sets: Vec<_> = sets
            .into_iter()
            .map(|(k, mut s)| {
                s.plant.duration_s = 300.0;
                (k, s)
            })
            .collect();
        let grid = [0.03, 0.05, 0.08];
        let rows = crate::sweep::sweep(
            &sets,
            &grid,
            &NoiseOptions::none(),
            EstimatorKind::None,
            || {},
        )
        .unwrap();
        let dir = scratch("sweep");
        let images = sweep_images(&dir, &rows, "").unwrap();
        assert_readable(&images);
        // A marker at every sampled ω_n.
        let fig13 = panel(&images, "fig13_pi.png", "Fig. 13");
        assert_eq!(fig13.legend_entries.len(), 2);
        assert!(
            fig13
                .legend_entries
                .iter()
                .all(|e| matches!(e.2, plot::Glyph::MarkedLine))
        );

        let s = fig16(300.0);
        let stats =
            crate::campaign::campaign(&s, 3, &[0.03, 0.06], &[], &NoiseOptions::none(), 2, || {})
                .unwrap();
        let dir = scratch("campaign");
        let images = campaign_images(&dir, "paper-fig16", &stats, 0.0).unwrap();
        assert_readable(&images);
        assert!(images[0].panels.iter().all(|p| p.legend.is_some()));

        let opts = crate::capability::CapabilityOptions {
            duration_s: 60.0,
            current_kn: 1.0,
            max_wind_kn: 40.0,
            resolution_kn: 5.0,
            step_deg: 120.0,
            allocation: controller::config::AllocationKind::Pinv,
            noise: NoiseOptions::none(),
        };
        let caps = crate::capability::capability(&s, &opts, 2, || {}).unwrap();
        let dir = scratch("capability");
        let images = capability_images(&dir, &caps, &opts, 0.0).unwrap();
        assert_readable(&images);
        assert!(images[0].panels[0].legend.is_some());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
