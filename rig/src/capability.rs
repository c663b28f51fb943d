//! `hil capability`: the DP capability envelope in the manner of DNV-ST-0111, for 36
//! environment directions, intact and after each single jet lost: the largest wind (with its
//! sea and a current, by the relation below) at which the platform keeps station, found by
//! bisection on time-domain runs of the real controller (level 3); and the quasi-static
//! envelope (level 1) from the static balance of the mean loads against the allocation's
//! limits, the bound the time-domain one must not exceed.
//!
//! The environment relation: a steady wind of U at 10 m; the fully developed Pierson–Moskowitz
//! sea of that wind (H_s = 0.21 U₁₉.₅²/g, the plant's own `SeaState::fully_developed`; 1.54 m at
//! 15 kn), 40 components, travelling with it; a steady current of `current_kn` (the paper's
//! Table 2 current, 1 kn, by default) on the same line. All three come *from* the direction
//! `heading_deg`, measured counter-clockwise from the platform's x_b axis (the target heading
//! is 0, so x_b is east): 0° is on the bow. DNV-ST-0111 also holds the current fixed and puts
//! wind, waves and current on one line.
//!
//! Keeping station: the largest position error ≤ 5 m and heading error ≤ 10° over the run's
//! second half (the first half is the transient from rest at the target).

use anyhow::{Result, bail};
use nalgebra::Vector3;
use serde::Serialize;

use controller::ControllerConfig;
use controller::allocation::Allocator;
use plant::environment::{EnvironmentConfig, NoiseChannel, Weather};
use platform::{Geometry, JETS, KNOT_MPS};

use crate::harness::{NoiseOptions, controller_config_for, simulate};
use crate::scenario::RigScenario as Scenario;

/// What the analysis runs.
#[derive(Debug, Clone, Serialize)]
pub struct CapabilityOptions {
    /// Each time-domain run, s (station judged over the second half).
    pub duration_s: f64,
    /// The steady current, kn.
    pub current_kn: f64,
    /// The bisection's bracket top and its resolution, kn.
    pub max_wind_kn: f64,
    /// The bisection's resolution, kn.
    pub resolution_kn: f64,
    /// Directions: every `step_deg` from 0.
    pub step_deg: f64,
    /// The controller's allocation (its quasi-static envelope is that allocator's too).
    pub allocation: controller::config::AllocationKind,
    /// GPS noise for the time-domain runs (none: exact fixes).
    #[serde(skip)]
    pub noise: NoiseOptions,
}

impl Default for CapabilityOptions {
    fn default() -> Self {
        Self {
            // 900 s: the slowest mode of the loop at ω_n = 0.04 has a period near 160 s, so
            // the second half (450 s) holds more than two of its periods past the transient.
            duration_s: 900.0,
            current_kn: 1.0,
            // 80 kn: past any wind the jets could hold (the quasi-static limit here is below
            // 40 kn); 0.5 kn: 8 bisection steps, finer than the wind's Beaufort steps.
            max_wind_kn: 80.0,
            resolution_kn: 0.5,
            step_deg: 10.0,
            allocation: controller::config::AllocationKind::Pinv,
            noise: NoiseOptions::none(),
        }
    }
}

/// One direction's envelope.
#[derive(Debug, Clone, Serialize)]
pub struct CapabilityRow {
    /// The environment's direction, ° (where wind, sea and current come from).
    pub heading_deg: f64,
    /// Time domain, intact: the largest wind held, kn.
    pub max_wind_kn: f64,
    /// Time domain, the worst single jet lost.
    pub max_wind_kn_one_jet_failed: f64,
    /// Which jet's loss that was (A, B or C).
    pub failed_jet_worst: &'static str,
    /// Each jet lost, A, B, C.
    pub max_wind_kn_jet_failed: [f64; 3],
    /// Quasi-static (level 1): intact, and the worst single jet lost.
    pub quasi_static_max_wind_kn: f64,
    /// See `quasi_static_max_wind_kn`.
    pub quasi_static_max_wind_kn_one_jet_failed: f64,
}

/// The scenario of one run: `base`'s platform and controller, starting at rest on the target,
/// in the steady environment of wind `wind_kn` from `heading_deg`; jet `lost` gone from the
/// start.
pub fn scenario_for(
    base: &Scenario,
    opts: &CapabilityOptions,
    heading_deg: f64,
    wind_kn: f64,
    lost: Option<usize>,
) -> Scenario {
    let mut s = base.clone();
    let p = &mut s.plant;
    p.duration_s = opts.duration_s;
    p.start = plant::scenario::StartPose {
        x_m: p.target.x_m,
        y_m: p.target.y_m,
        psi_deg: p.target.psi_deg,
        u_mps: 0.0,
        v_mps: 0.0,
        r_radps: 0.0,
        jet_azimuth_deg: p.start.jet_azimuth_deg,
    };
    // Toward = from + 180°, in {I} (the target heading turns the body's angles into {I}'s).
    let toward = (heading_deg + p.target.psi_deg + 180.0).rem_euclid(360.0);
    let steady = |initial: f64, upper: f64, wraps: bool| NoiseChannel {
        initial,
        lower: 0.0,
        upper,
        variance: 0.0,
        wraps,
    };
    p.environment = Some(EnvironmentConfig {
        current_speed_kn: steady(opts.current_kn, opts.current_kn.max(1e-9), false),
        current_direction_deg: steady(toward, 360.0, true),
        wind_speed_kn: steady(wind_kn, wind_kn.max(1e-9), false),
        wind_direction_deg: steady(toward, 360.0, true),
        wave_components: 40,
    });
    p.failure = lost.map(|i| plant::scenario::Failure {
        jet: platform::Jet::ALL[i],
        at_s: 0.0,
    });
    s
}

fn keeps_station(
    base: &Scenario,
    opts: &CapabilityOptions,
    controller: &ControllerConfig,
    heading_deg: f64,
    wind_kn: f64,
    lost: Option<usize>,
) -> Result<bool> {
    let s = scenario_for(base, opts, heading_deg, wind_kn, lost);
    // The scenario's failure (at t = 0) reaches the controller through it too.
    let c = crate::harness::controller_config_from(controller.clone(), &s);
    let r = simulate(&s, c, &opts.noise, None, false)?;
    let m = &r.summary.metrics;
    Ok(m.max_pos_error_second_half_m <= 5.0 && m.max_heading_error_second_half_deg <= 10.0)
}

/// The largest x in [0, hi] with `holds(x)`, to `resolution`, assuming it holds below its
/// limit and not above (0 if it fails at 0, `hi` if it holds there).
fn bisect(hi: f64, resolution: f64, mut holds: impl FnMut(f64) -> Result<bool>) -> Result<f64> {
    if !holds(0.0)? {
        return Ok(0.0);
    }
    if holds(hi)? {
        return Ok(hi);
    }
    let (mut lo, mut hi) = (0.0, hi);
    while hi - lo > resolution {
        let mid = 0.5 * (lo + hi);
        if holds(mid)? {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Ok(lo)
}

/// The mean environmental load on the platform at rest on the target, in {B}: the wind's (15)
/// and the current's drag (5), with no waves (their first-order loads average to nothing).
pub fn static_load(
    base: &Scenario,
    heading_deg: f64,
    wind_kn: f64,
    current_kn: f64,
) -> Result<Vector3<f64>> {
    let mut calm = base.plant.clone();
    let mut e = EnvironmentConfig::calm();
    e.wave_components = 0;
    calm.environment = Some(e);
    let plant = plant::Plant::new(&calm)?;
    let toward = (heading_deg + calm.target.psi_deg + 180.0).to_radians();
    let weather = Weather {
        current_speed_mps: current_kn * KNOT_MPS,
        current_direction_rad: toward,
        wind_speed_mps: wind_kn * KNOT_MPS,
        wind_direction_rad: toward,
    };
    let mut state = *plant.state();
    state.pose = Vector3::new(
        calm.target.x_m,
        calm.target.y_m,
        calm.target.psi_deg.to_radians(),
    );
    state.nu = Vector3::zeros();
    let loads = plant
        .model()
        .loads(&state, &weather, &plant::waves::WavePhasors::default());
    Ok(loads.wind + loads.water)
}

/// Quasi-static limit: the largest wind whose mean load the allocation can balance without
/// saturating (the same allocator as the controller's, intact or with jet `lost` gone; the
/// QP's with every azimuth free, as a static balance has all the time it needs to turn).
pub fn quasi_static_limit(
    base: &Scenario,
    opts: &CapabilityOptions,
    allocator: &Allocator,
    heading_deg: f64,
) -> Result<f64> {
    let lever_m = Geometry::new(&base.plant.platform)?.max_cylinder_distance();
    bisect(opts.max_wind_kn, opts.resolution_kn / 8.0, |u| {
        let load = static_load(base, heading_deg, u, opts.current_kn)?;
        Ok(match opts.allocation {
            controller::config::AllocationKind::Pinv => !allocator.allocate(&-load).saturated(),
            controller::config::AllocationKind::Qp => {
                let ctx = controller::qp_allocation::QpContext {
                    azimuth_rad: None,
                    max_turn_rad: std::f64::consts::PI,
                    lever_m,
                };
                !controller::qp_allocation::allocate_qp(allocator, &-load, &ctx).saturated()
            }
        })
    })
}

/// The analysis's time-domain work, in the order one machine runs it: each direction's four
/// bisections (intact, then A, B, C lost) are four runs of the plan. A bisection is sequential
/// (each step's wind depends on the last step's verdict), so it is the unit the cores and the
/// shards of `--shard` share: 36 directions × 4 cases at the default step.
pub struct Plan<'a> {
    base: &'a Scenario,
    opts: &'a CapabilityOptions,
    controller: ControllerConfig,
    geometry: Geometry,
    intact: Allocator,
    /// The directions, °.
    pub headings: Vec<f64>,
    /// (direction, the jet lost) per bisection.
    pub runs: Vec<(f64, Option<usize>)>,
}

/// The plan of [`capability`], once the options are checked.
pub fn plan<'a>(base: &'a Scenario, opts: &'a CapabilityOptions) -> Result<Plan<'a>> {
    if !(opts.step_deg > 0.0 && opts.step_deg <= 360.0) {
        bail!("the direction step must be in (0, 360] degrees");
    }
    if !(opts.duration_s >= 60.0 && opts.duration_s <= 86_400.0) {
        bail!("--duration must be 60 s to a day (station is judged over its second half)");
    }
    if !(opts.current_kn.is_finite() && opts.current_kn >= 0.0 && opts.current_kn <= 10.0) {
        bail!("--current-kn must be within 0..=10");
    }
    if !(opts.resolution_kn > 0.0
        && opts.max_wind_kn > opts.resolution_kn
        && opts.max_wind_kn <= 200.0)
    {
        bail!("--max-wind-kn must be above the resolution and at most 200 kn");
    }
    let mut controller = controller_config_for(base);
    controller.allocation = opts.allocation;
    let (geometry, intact) = Allocator::for_config(&controller)?;
    let n = (360.0 / opts.step_deg).round() as usize;
    let headings: Vec<f64> = (0..n).map(|k| k as f64 * opts.step_deg).collect();
    let runs = headings
        .iter()
        .flat_map(|&h| [None, Some(0), Some(1), Some(2)].map(|l| (h, l)))
        .collect();
    Ok(Plan {
        base,
        opts,
        controller,
        geometry,
        intact,
        headings,
        runs,
    })
}

impl Plan<'_> {
    /// Bisection `i`: the largest wind held, kn.
    pub fn run(&self, i: usize) -> Result<f64> {
        let (h, lost) = self.runs[i];
        bisect(self.opts.max_wind_kn, self.opts.resolution_kn, |u| {
            keeps_station(self.base, self.opts, &self.controller, h, u, lost)
        })
    }

    /// The rows from every bisection's limit, in run order, beside the quasi-static envelope.
    pub fn rows(&self, limits: &[f64]) -> Result<Vec<CapabilityRow>> {
        let (base, opts) = (self.base, self.opts);
        let without: Vec<Allocator> = (0..3)
            .map(|i| self.intact.without_jet(&self.geometry, i))
            .collect();
        self.headings
            .iter()
            .enumerate()
            .map(|(k, &h)| {
                let l = &limits[4 * k..4 * k + 4];
                let per_jet = [l[1], l[2], l[3]];
                let worst = (0..3)
                    .min_by(|&a, &b| per_jet[a].total_cmp(&per_jet[b]))
                    .unwrap_or(0);
                let qs_failed = without
                    .iter()
                    .map(|a| quasi_static_limit(base, opts, a, h))
                    .collect::<Result<Vec<f64>>>()?;
                Ok(CapabilityRow {
                    heading_deg: h,
                    max_wind_kn: l[0],
                    max_wind_kn_one_jet_failed: per_jet[worst],
                    failed_jet_worst: JETS[worst],
                    max_wind_kn_jet_failed: per_jet,
                    quasi_static_max_wind_kn: quasi_static_limit(base, opts, &self.intact, h)?,
                    quasi_static_max_wind_kn_one_jet_failed: qs_failed
                        .iter()
                        .copied()
                        .fold(f64::INFINITY, f64::min),
                })
            })
            .collect()
    }
}

/// The whole analysis, the time-domain bisections spread over `workers` threads; `progress`
/// is told each finished bisection (36 directions × 4 cases).
pub fn capability(
    base: &Scenario,
    opts: &CapabilityOptions,
    workers: usize,
    progress: impl Fn() + Sync,
) -> Result<Vec<CapabilityRow>> {
    let p = plan(base, opts)?;
    let runs: Vec<usize> = (0..p.runs.len()).collect();
    let limits = crate::parallel::map(&runs, workers, |&i| p.run(i), progress)?;
    p.rows(&limits)
}
