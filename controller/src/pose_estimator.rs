//! The seam between the fixes and the law: what a 3-DOF pose estimator must do for the loop to
//! steer by it and for the loop analysis to linearise it.
//!
//! The estimator turns each believed fix (x, y of G and the unwrapped ψ, at the fix's own
//! time) into the pose η and pose rate η̇ the law (19)–(20) feeds back, and may take the
//! acceleration the last command asked for as its known input. [`PerAxis`] is today's
//! estimator: one [`AxisEstimator`] per axis, independent. Another estimator (the
//! wave-filtering observer, [`crate::wave_filter::WaveFilter`]) implements [`PoseEstimator`]
//! and is built by [`build`] or handed to [`crate::ControlLoop::with_estimator`]; neither the
//! loop nor the analysis changes.

use nalgebra::Vector3;

use crate::config::{EstimatorConfig, EstimatorKind};
use crate::estimator::{self, AxisEstimator};

/// A 3-DOF pose estimator as the control step uses it (see [`crate::control_step`]).
pub trait PoseEstimator: Send {
    /// Takes a fix's pose `measured` (x, y of G, unwrapped ψ) at `t_s` (the fixes' own clock,
    /// unwrapped seconds) and returns the estimated pose η and its rate η̇ in {I}.
    fn update(&mut self, t_s: f64, measured: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>);

    /// After a gap of fixes longer than `gap_s`: the next fix takes up the track again (the
    /// differencing forgets its history; a model-based filter keeps its state but trusts the
    /// next fix more).
    fn reset(&mut self);

    /// Starts again from the next fix on every axis: the time base or the position was believed
    /// again after a run of refusals, so what came before is of another track.
    fn restart(&mut self);

    /// Starts the heading estimate again from the next fix: the heading was re-anchored after
    /// a run of implausible jumps (a dual-antenna flip the receivers kept).
    fn restart_heading(&mut self);

    /// Whether [`Self::set_input`] is used (the loop computes the input only then).
    fn uses_input(&self) -> bool;

    /// The receivers' fix interval in force changed to `interval_s` (see
    /// [`crate::fix_rate`]): whatever is designed for a sample rate follows it. Returns whether
    /// the estimator changed (the next fix then starts its track afresh). By default nothing
    /// depends on the rate: an estimator working on the fixes' own times needs no redesign.
    fn follow_fix_interval(&mut self, interval_s: f64) -> bool {
        let _ = interval_s;
        false
    }

    /// The acceleration of {I} the command just sent asks for, held until the next fix: the
    /// thrust model fed back, (19) solved for η̈ with the allocation's achieved force.
    fn set_input(&mut self, commanded_acceleration: &Vector3<f64>);

    /// The dynamic state as a flat vector, for the loop analysis (its layout is the
    /// implementation's; the analysis only perturbs and compares it).
    fn state(&self) -> Vec<f64>;

    /// Sets the state from [`Self::state`]'s layout, as if the last fix came at `t_s`.
    fn set_state(&mut self, state: &[f64], t_s: f64);

    /// The state at rest at the origin with fixes every `sample_s` (the last at `t_s`), the
    /// commanded acceleration `commanded_acceleration` held by the jets and balanced by the
    /// environment: the point the analysis linearises about. Any covariance is frozen at its
    /// steady state for that rate.
    fn equilibrium(
        &mut self,
        t_s: f64,
        sample_s: f64,
        commanded_acceleration: &Vector3<f64>,
    ) -> Vec<f64>;

    /// A copy, for the analysis's probes (each starts from the same estimator).
    fn boxed_clone(&self) -> Box<dyn PoseEstimator>;
}

/// One independent [`AxisEstimator`] per axis (x, y, unwrapped ψ): the estimators of §6.1
/// (differencing, Butterworth) and the per-axis Kalman filter.
#[derive(Debug, Clone, PartialEq)]
pub struct PerAxis(pub [AxisEstimator; 3]);

impl PerAxis {
    /// The length of one axis's state in [`PoseEstimator::state`].
    fn axis_len(&self) -> usize {
        self.0[0].state().len()
    }
}

impl PoseEstimator for PerAxis {
    fn update(&mut self, t_s: f64, measured: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
        let mut pose = Vector3::zeros();
        let mut rate = Vector3::zeros();
        for i in 0..3 {
            let (y, r) = self.0[i].update(t_s, measured[i]);
            pose[i] = y;
            rate[i] = r;
        }
        (pose, rate)
    }

    fn reset(&mut self) {
        for e in &mut self.0 {
            e.reset();
        }
    }

    fn restart(&mut self) {
        for e in &mut self.0 {
            e.restart();
        }
    }

    fn restart_heading(&mut self) {
        self.0[2].restart();
    }

    fn uses_input(&self) -> bool {
        self.0[0].uses_input()
    }

    fn follow_fix_interval(&mut self, interval_s: f64) -> bool {
        // Every axis, not the first that changes: `|` does not short-circuit.
        self.0.iter_mut().fold(false, |changed, e| {
            e.follow_fix_interval(interval_s) | changed
        })
    }

    fn set_input(&mut self, commanded_acceleration: &Vector3<f64>) {
        for i in 0..3 {
            self.0[i].set_input(commanded_acceleration[i]);
        }
    }

    /// The three axes' states one after the other (x, y, ψ).
    fn state(&self) -> Vec<f64> {
        self.0.iter().flat_map(AxisEstimator::state).collect()
    }

    fn set_state(&mut self, state: &[f64], t_s: f64) {
        let n = self.axis_len();
        for (e, s) in self.0.iter_mut().zip(state.chunks(n)) {
            e.set_state(s, t_s);
        }
    }

    fn equilibrium(
        &mut self,
        t_s: f64,
        sample_s: f64,
        commanded_acceleration: &Vector3<f64>,
    ) -> Vec<f64> {
        let mut out = Vec::new();
        for (i, e) in self.0.iter_mut().enumerate() {
            e.update(t_s, 0.0);
            e.settle(sample_s);
            let mut s = e.state();
            if e.uses_input() {
                // (p, v, b, a_eff, a_cmd): the commanded acceleration balanced by the bias.
                let a = commanded_acceleration[i];
                s[2] = -a;
                s[3] = a;
                s[4] = a;
            }
            out.extend(s);
        }
        out
    }

    fn boxed_clone(&self) -> Box<dyn PoseEstimator> {
        Box::new(self.clone())
    }
}

/// The pose estimator a configuration asks for, at the loop's ω_n and the jets' thrust lag:
/// the one place an [`EstimatorKind`] is matched: the per-axis kinds are [`PerAxis`], the
/// wave-filtering observer is [`crate::wave_filter::WaveFilter`].
pub fn build(cfg: &EstimatorConfig, omega_n: f64, actuator_lag_s: f64) -> Box<dyn PoseEstimator> {
    let axes = match cfg.kind {
        EstimatorKind::None => estimator::differencing(cfg),
        EstimatorKind::Butterworth => estimator::butterworth(cfg, omega_n),
        EstimatorKind::Kalman => estimator::kalman(cfg, omega_n, actuator_lag_s),
        EstimatorKind::WaveFilter => {
            return Box::new(crate::wave_filter::WaveFilter::new(
                cfg,
                omega_n,
                actuator_lag_s,
            ));
        }
    };
    Box::new(PerAxis(axes))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{EstimatorConfig, EstimatorKind};

    #[test]
    fn restart_heading_restarts_psi_alone() {
        let cfg = EstimatorConfig {
            kind: EstimatorKind::Kalman,
            ..Default::default()
        };
        let mut e = PerAxis(estimator::kalman(&cfg, 0.04, 1.0));
        e.update(0.0, &Vector3::new(1.0, 2.0, 0.5));
        e.update(0.2, &Vector3::new(1.1, 2.1, 0.6));
        e.restart_heading();
        // Restarted, ψ starts from the fix itself with no rate; x and y go on filtering.
        let (pose, rate) = e.update(0.4, &Vector3::new(1.2, 2.2, 3.0));
        assert_eq!((pose.z, rate.z), (3.0, 0.0));
        assert!(pose.x != 1.2 && rate.x != 0.0, "{pose} {rate}");
    }

    #[test]
    fn the_flat_state_round_trips() {
        let cfg = EstimatorConfig::default();
        let mut e = PerAxis(estimator::kalman(&cfg, 0.04, 1.0));
        e.update(0.0, &Vector3::new(1.0, 2.0, 0.5));
        e.set_input(&Vector3::new(0.01, -0.02, 0.001));
        e.update(0.2, &Vector3::new(1.1, 2.1, 0.6));
        let mut other = PerAxis(estimator::kalman(&cfg, 0.04, 1.0));
        other.update(0.0, &Vector3::zeros());
        other.set_state(&e.state(), 0.2);
        // Axis by axis: the flat layout is x's state, then y's, then ψ's.
        for i in 0..3 {
            assert_eq!(other.0[i].state(), e.0[i].state(), "axis {i}");
        }
        assert!(e.0[0].state() != e.0[1].state());
    }
}
