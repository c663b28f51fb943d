//! One control step, the composition the loop runs at each fix and the loop analysis
//! linearises: pose estimator → law (19)–(22) → the wind feed-forward taken off the demand →
//! allocation (23)–(24) → the thrust asked for fed back as the estimator's input.
//!
//! [`crate::ControlLoop`] and [`crate::loop_analysis`] both call [`ControlStep::run`], so the
//! analysis cannot drift from how the loop joins its parts, only from what it holds around
//! them (the loop's allocation remembers its idle side and a lost jet; the analysis holds the
//! operating point's).

use nalgebra::Vector3;

use platform::Geometry;

use crate::allocation::Allocation;
use crate::config::ControllerConfig;
use crate::law::{Gains, LawInput, LawState, NominalModel, commanded_acceleration, control_law};
use crate::pose_estimator::PoseEstimator;

/// The law's fixed part: the nominal model (8), the gains (22) and the target pose.
#[derive(Debug, Clone)]
pub struct ControlStep {
    /// M (8f) and q(r) (8b) from the controller's own platform parameters.
    pub model: NominalModel,
    /// The triple-pole gains (22) at the configured ω_n.
    pub gains: Gains,
    /// The target pose η_d (x, y in the site's local frame, ψ), rad for ψ.
    pub target: Vector3<f64>,
    /// Whether (19) keeps the paper's ṙ term (see [`ControllerConfig::paper_rdot_term`]).
    pub paper_rdot_term: bool,
    /// Whether the integral is held while the allocation saturates (see
    /// [`ControllerConfig::anti_windup`]).
    pub anti_windup: bool,
}

/// What one step needs besides the stages' state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepInput {
    /// The fix's time on the fixes' own clock (unwrapped UTC seconds).
    pub t_s: f64,
    /// The measured pose of G (x, y) and the unwrapped ψ.
    pub measured: Vector3<f64>,
    /// The interval the law integrates its error over: 0 at a fresh start.
    pub dt_s: f64,
    /// The last allocation scaled its demand down (the law's anti-windup holds the integral).
    pub saturated: bool,
    /// The wind load the jets take up besides the law's demand, in {B} (the wind
    /// feed-forward's, [`crate::wind_feedforward`]; zero without it, and in the loop analysis:
    /// it is fed by the wind, not by the pose, so it is outside the loop).
    pub wind_load: Vector3<f64>,
}

/// What one step produced.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepOutput {
    /// The estimated pose η.
    pub pose: Vector3<f64>,
    /// The estimated pose rate η̇.
    pub pose_rate: Vector3<f64>,
    /// The law's output q_c (19), body frame (before the wind feed-forward: the allocation's
    /// `demanded` is q_c less [`StepInput::wind_load`]).
    pub demand: Vector3<f64>,
    /// The jets' thrusts and azimuths for it.
    pub allocation: Allocation,
}

impl ControlStep {
    /// The step `cfg` configures, on the controller's platform `geometry`, steering to
    /// `target`.
    pub fn new(cfg: &ControllerConfig, geometry: Geometry, target: Vector3<f64>) -> Self {
        Self {
            model: NominalModel::new(geometry),
            gains: Gains::from_omega_n(cfg.omega_n),
            target,
            paper_rdot_term: cfg.paper_rdot_term,
            anti_windup: cfg.anti_windup,
        }
    }

    /// One fix through the stages: the estimate, the law's demand (integrating into `law`),
    /// `allocate`'s jets for it, and the estimator told what those jets will do.
    pub fn run(
        &self,
        estimator: &mut dyn PoseEstimator,
        law: &mut LawState,
        input: &StepInput,
        allocate: impl FnOnce(&Vector3<f64>) -> Allocation,
    ) -> StepOutput {
        let (pose, pose_rate) = estimator.update(input.t_s, &input.measured);
        let law_input = LawInput {
            pose,
            pose_rate,
            target: self.target,
            dt_s: input.dt_s,
            saturated: self.anti_windup && input.saturated,
        };
        let demand = control_law(
            &self.model,
            &self.gains,
            law,
            &law_input,
            self.paper_rdot_term,
        );
        // The feed-forward opposes the wind estimate at once; the integral, whose error the
        // jets' response then shrinks, learns only what the estimate leaves (the current, the
        // model's error). Exactly q_c without it (x − 0 is x, so the shipped runs are unchanged).
        let allocation = allocate(&(demand - input.wind_load));
        self.feed_back(estimator, &pose, &pose_rate, &allocation.achieved);
        StepOutput {
            pose,
            pose_rate,
            demand,
            allocation,
        }
    }

    /// The estimator's input is what the jets are told: the acceleration of {I} that `achieved`
    /// (J·f of the command) gives at the estimate (`pose`, `pose_rate`), by (19) inverted.
    pub fn feed_back(
        &self,
        estimator: &mut dyn PoseEstimator,
        pose: &Vector3<f64>,
        pose_rate: &Vector3<f64>,
        achieved: &Vector3<f64>,
    ) {
        if estimator.uses_input() {
            let a = commanded_acceleration(&self.model, pose, pose_rate, achieved);
            estimator.set_input(&a);
        }
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;
    use std::sync::atomic::{AtomicUsize, Ordering};

    use protocol::nmea::write_hdt;

    use super::*;
    use crate::allocation::{Allocator, IdleSide};
    use crate::intake::tests::gga;
    use crate::pose_estimator::{self, PerAxis};
    use crate::{ControlLoop, Input};

    /// One epoch of a receiver pair: HDT then GGA at time of day `t`, G at (x, y) m.
    fn epoch(core: &mut ControlLoop, t: f64, x: f64, y: f64, heading_deg: f64) {
        let s = write_hdt("GP", heading_deg) + &gga(core.config(), t, x, y, 4);
        core.on_bytes(Input::Position, s.as_bytes(), t - 43_000.0);
    }

    #[test]
    fn the_loop_answers_each_fix_with_the_step_the_analysis_runs() {
        let cfg = ControllerConfig::default();
        let mut core = ControlLoop::new(cfg.clone()).unwrap();
        let (geometry, allocator) = Allocator::for_config(&cfg).unwrap();
        let target = Vector3::new(
            cfg.target.x_m,
            cfg.target.y_m,
            cfg.target.psi_deg.to_radians(),
        );
        let step = ControlStep::new(&cfg, geometry, target);
        let mut estimator =
            pose_estimator::build(&cfg.estimator, cfg.omega_n, cfg.jets.thrust_lag_s());
        let mut law = LawState::default();
        let mut last: Option<(f64, bool)> = None;
        // Under the 3.7 s the idle side is held for: the loop keeps the default side.
        for k in 0..15 {
            let t = 43_200.0 + 0.2 * f64::from(k);
            epoch(&mut core, t, 3.0 - 0.05 * f64::from(k), -2.0, 80.0);
            let r = core.last_record.expect("a fix taken");
            let input = StepInput {
                t_s: r.fix_time_s,
                measured: r.measured,
                dt_s: last.map_or(0.0, |(t0, _)| r.fix_time_s - t0),
                saturated: last.is_some_and(|(_, s)| s),
                wind_load: Vector3::zeros(),
            };
            let out = step.run(estimator.as_mut(), &mut law, &input, |q| {
                allocator.allocate_on(q, IdleSide::default())
            });
            assert_eq!((out.pose, out.pose_rate), (r.filtered, r.rate), "fix {k}");
            assert_eq!(out.allocation, r.allocation, "fix {k}");
            last = Some((r.fix_time_s, out.allocation.saturated()));
        }
    }

    /// The per-axis estimator, its pose moved by `shift` and its updates counted.
    struct Shifted {
        inner: PerAxis,
        shift: Vector3<f64>,
        updates: Arc<AtomicUsize>,
    }

    impl PoseEstimator for Shifted {
        fn update(&mut self, t_s: f64, measured: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
            self.updates.fetch_add(1, Ordering::Relaxed);
            let (pose, rate) = self.inner.update(t_s, measured);
            (pose + self.shift, rate)
        }
        fn reset(&mut self) {
            self.inner.reset();
        }
        fn restart(&mut self) {
            self.inner.restart();
        }
        fn restart_heading(&mut self) {
            self.inner.restart_heading();
        }
        fn uses_input(&self) -> bool {
            self.inner.uses_input()
        }
        fn set_input(&mut self, a: &Vector3<f64>) {
            self.inner.set_input(a);
        }
        fn state(&self) -> Vec<f64> {
            self.inner.state()
        }
        fn set_state(&mut self, state: &[f64], t_s: f64) {
            self.inner.set_state(state, t_s);
        }
        fn equilibrium(&mut self, t_s: f64, sample_s: f64, a: &Vector3<f64>) -> Vec<f64> {
            self.inner.equilibrium(t_s, sample_s, a)
        }
        fn boxed_clone(&self) -> Box<dyn PoseEstimator> {
            Box::new(Shifted {
                inner: self.inner.clone(),
                shift: self.shift,
                updates: self.updates.clone(),
            })
        }
    }

    #[test]
    fn the_loop_steers_by_the_pose_estimator_it_is_given() {
        let cfg = ControllerConfig::default();
        let updates = Arc::new(AtomicUsize::new(0));
        let shift = Vector3::new(5.0, -4.0, 0.1);
        let shifted = Shifted {
            inner: PerAxis(crate::estimator::kalman(
                &cfg.estimator,
                cfg.omega_n,
                cfg.jets.thrust_lag_s(),
            )),
            shift,
            updates: updates.clone(),
        };
        let mut swapped = ControlLoop::with_estimator(cfg.clone(), Box::new(shifted)).unwrap();
        let mut plain = ControlLoop::new(cfg).unwrap();
        for core in [&mut swapped, &mut plain] {
            epoch(core, 43_200.0, 1.0, 1.0, 90.0);
        }
        let (s, p) = (swapped.last_record.unwrap(), plain.last_record.unwrap());
        assert_eq!(s.measured, p.measured);
        // A first fix is its own estimate: the swapped-in one's is moved by its shift, and the
        // command answers that estimate, not the plain one's.
        assert_eq!(s.filtered, p.filtered + shift);
        assert!(s.allocation.demanded != p.allocation.demanded);
        for k in 1..5 {
            epoch(&mut swapped, 43_200.0 + 0.2 * f64::from(k), 1.0, 1.0, 90.0);
        }
        assert_eq!(
            updates.load(Ordering::Relaxed) as u64,
            swapped.counters.fixes
        );
        assert_eq!(swapped.counters.fixes, 5);
    }
}
