//! The loop's allocation stage: the allocation (23)–(24) or the QP with what the loop
//! remembers between fixes (the idle side held against short savings, the last azimuths, a
//! lost jet's two-jet allocator from its time).

use nalgebra::Vector3;

use platform::Geometry;

use crate::allocation::{Allocation, Allocator, IdleSide};
use crate::config::{AllocationKind, ControllerConfig};
use crate::qp_allocation::{QpContext, allocate_qp};

/// The allocation as the loop runs it, fix after fix.
#[derive(Debug, Clone)]
pub struct AllocationStage {
    allocator: Allocator,
    /// With `failed_jet`: the lost jet and the fix time from which the allocator without it
    /// (`without_each`'s) takes over.
    without: Option<(usize, f64)>,
    /// The allocator without each jet: a lost jet's, or one deselected on its feedback alarm.
    without_each: [Allocator; 3],
    /// The jet lost, once it is (for the alarms: see [`crate::alarms`]).
    lost: Option<usize>,
    kind: AllocationKind,
    max_azimuth_rate_radps: f64,
    /// The fix rate in force: the jets have its inverse to turn between two commands.
    fix_rate_hz: f64,
    /// The cylinders' largest distance from the CM: the QP's scale of moments.
    lever_m: f64,
    idle_side: IdleSide,
    /// Since when (fix time) the other idle side has saved more than one idle thrust.
    other_side_cheaper_since: Option<f64>,
    /// The azimuths last commanded (held by the safe state and by a lost jet).
    pub last_azimuth: [f64; 3],
    /// The last allocation scaled its demand down (the law's anti-windup).
    pub last_saturated: bool,
}

impl AllocationStage {
    /// The stage `cfg` configures, around `allocator` on `geometry`.
    pub fn new(cfg: &ControllerConfig, geometry: &Geometry, allocator: Allocator) -> Self {
        let without = cfg.failed_jet.map(|f| (f.jet.index(), f.from_time_s));
        let without_each = std::array::from_fn(|j| allocator.without_jet(geometry, j));
        Self {
            without_each,
            allocator,
            without,
            lost: None,
            kind: cfg.allocation,
            max_azimuth_rate_radps: cfg.jets.max_azimuth_rate_radps,
            fix_rate_hz: cfg.estimator.fix_rate_hz,
            lever_m: geometry.max_cylinder_distance(),
            idle_side: IdleSide::default(),
            other_side_cheaper_since: None,
            last_azimuth: [0.0; 3],
            last_saturated: false,
        }
    }

    /// The receivers' fix interval in force changed (see [`crate::fix_rate`]): a slower
    /// receiver gives the jets longer to turn between commands.
    pub fn set_fix_interval(&mut self, interval_s: f64) {
        self.fix_rate_hz = 1.0 / interval_s;
    }

    /// Deselects jet `jet` (its feedback alarm, with `[trc] deselect_on_alarm`): from now on
    /// the allocation is over the two others, as for a lost jet. Only one jet can go (two
    /// cannot hold three degrees of freedom); returns whether this call deselected it.
    pub fn deselect(&mut self, jet: usize) -> bool {
        if self.allocator.failed_jet.is_some() || jet > 2 {
            return false;
        }
        tracing::warn!(
            "jet {} deselected on its thruster fault: allocating over the two others",
            platform::JETS[jet]
        );
        self.allocator = self.without_each[jet].clone();
        self.without = None;
        true
    }

    /// The allocator of the moment (the two-jet one once a lost jet is lost).
    pub fn allocator(&self) -> &Allocator {
        &self.allocator
    }

    /// At fix time `t_s`: a lost jet is lost from its time on (the two others take its share).
    pub fn lose_jet_at(&mut self, t_s: f64) {
        if let Some((lost, from)) = self.without
            && t_s >= from
        {
            self.without = None;
            tracing::warn!(
                "jet {} lost from t = {from} s: allocating over the two others",
                platform::JETS[lost]
            );
            self.allocator = self.without_each[lost].clone();
            self.lost = Some(lost);
        }
    }

    /// The jet the allocation has lost (0 A, 1 B, 2 C), once its time has come.
    pub fn lost_jet(&self) -> Option<usize> {
        self.lost
    }

    /// The jets for `demand` at fix time `t_s`; `commanded_before` says whether the jets have
    /// been told an azimuth yet (the QP limits the turn from it). A lost jet's azimuth stays
    /// where it was.
    pub fn allocate(
        &mut self,
        demand: &Vector3<f64>,
        t_s: f64,
        commanded_before: bool,
    ) -> Allocation {
        let mut allocation = self.allocate_holding_side(demand, t_s, commanded_before);
        if let Some(lost) = self.allocator.failed_jet {
            allocation.azimuth_rad[lost] = self.last_azimuth[lost];
        }
        allocation
    }

    /// Remembers what was commanded: the azimuths and whether the demand was scaled down.
    pub fn commanded(&mut self, allocation: &Allocation) {
        self.last_saturated = allocation.saturated();
        self.last_azimuth = allocation.azimuth_rad;
    }

    /// The idle lift stays on its side until the other has saved more than one idle thrust
    /// for as long as a jet takes to turn round (π / φ̇_max, 3.7 s): a shorter saving costs
    /// less than the turn, during which the jets push the wrong way (see [`crate::allocation`]).
    fn allocate_holding_side(
        &mut self,
        demand: &Vector3<f64>,
        t: f64,
        commanded_before: bool,
    ) -> Allocation {
        if self.kind == AllocationKind::Qp {
            let ctx = QpContext {
                azimuth_rad: commanded_before.then_some(self.last_azimuth),
                max_turn_rad: self.max_azimuth_rate_radps / self.fix_rate_hz,
                lever_m: self.lever_m,
            };
            return allocate_qp(&self.allocator, demand, &ctx);
        }
        let a = self.allocator.allocate_on(demand, self.idle_side);
        if a.other_side_saving_n <= self.allocator.idle_thrust_n {
            self.other_side_cheaper_since = None;
            return a;
        }
        let since = *self.other_side_cheaper_since.get_or_insert(t);
        let turn_s = std::f64::consts::PI / self.max_azimuth_rate_radps.max(1e-6);
        if t - since < turn_s {
            return a;
        }
        self.other_side_cheaper_since = None;
        self.idle_side = self.idle_side.other();
        self.allocator.allocate_on(demand, self.idle_side)
    }
}
