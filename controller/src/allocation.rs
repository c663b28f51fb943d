//! Thrust allocation, §4.2: the minimum-norm solution of (7a) by the pseudo-inverse (23),
//! each jet's thrust and azimuth (24), the saturation policy, and the idle floor.
//!
//! Saturation policy: when the minimum-norm solution asks a jet for more than its maximum,
//! the whole demand q_c is scaled by the largest factor s ≤ 1 that brings every jet within its
//! maximum. The solution is linear in q_c, so the achieved force/torque is s·q_c: the direction
//! of the demand in (f_x, f_y, n_z) is kept, only its size is lost.
//!
//! Idle floor: a diesel-driven jet never pushes less than its idle thrust (400 rpm). Where
//! the minimum-norm solution asks a jet for less, the null-space term of (23),
//! (I − J⁺J) f₀, adds a set of jet forces that sum to no force and no torque: each jet pushes
//! along the line from G through its own cylinder, with magnitudes a_i such that Σ a_i ê_i = 0
//! (possible because G is inside the triangle; forces through G have no moment about it).
//! The smallest such λ on the side (outward or inward) that adds less total thrust and lifts
//! every jet to its idle thrust is taken, so J·f still equals the demand exactly and the extra thrust is
//! the least this one-parameter family can do. Should that lift push a jet past its maximum
//! (a saturated demand with one jet nearly idle), the scale s is reduced further until floor
//! and ceiling hold together.

use nalgebra::{SMatrix, SVector, Vector2, Vector3};

use platform::{AllocationMatrix, Geometry, allocation_matrix};

/// The allocation of §4.2 for one platform: J of (7a) and its pseudo-inverse J⁺ (23), the jets'
/// limits, and the idle floor's null-space pattern.
#[derive(Debug, Clone)]
pub struct Allocator {
    /// J of (7a): body force and torque from the six jet-force components.
    pub j: AllocationMatrix,
    /// J⁺ = Jᵀ(JJᵀ)⁻¹ of (23): the minimum-norm jet forces for a demand.
    pub j_pinv: SMatrix<f64, 6, 3>,
    /// The radial null-space pattern, one 2-vector (f sin φ, f cos φ) per jet.
    radial: [Vector2<f64>; 3],
    /// Each jet's idle thrust (its diesel at 400 rpm), N: the floor no jet is told to go under.
    pub idle_thrust_n: f64,
    /// Each jet's maximum thrust, N: the ceiling of the saturation policy.
    pub max_thrust_n: f64,
    /// Whether the idle floor is met through the null space of J (off: plain minimum norm).
    pub idle_null_space: bool,
    /// A jet lost: it is given no thrust, and the others meet the demand alone.
    pub failed_jet: Option<usize>,
}

/// The allocation of one demand.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Allocation {
    /// Each jet's thrust f_i of (24), N (jets A, B, C).
    pub thrust_n: [f64; 3],
    /// Each jet's azimuth φ_i of (24), rad.
    pub azimuth_rad: [f64; 3],
    /// The demand q_c allocated (body force x, y, N, and torque, N m).
    pub demanded: Vector3<f64>,
    /// J·f of the thrusts and azimuths returned, with every thrust at least idle.
    pub achieved: Vector3<f64>,
    /// The saturation scale s (1 when within limits).
    pub scale: f64,
    /// Which way the idle lift pushed (the side asked for when none was needed).
    pub idle_side: IdleSide,
    /// Total thrust the other side would save, N (≤ 0 when it costs more, 0 without a lift).
    pub other_side_saving_n: f64,
}

/// The sign of the idle floor's radial lift.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum IdleSide {
    /// The lift pushes each jet outward, from G through its cylinder.
    #[default]
    Outward,
    /// The lift pushes each jet inward, toward G.
    Inward,
}

impl IdleSide {
    /// The opposite side.
    pub fn other(self) -> Self {
        match self {
            Self::Outward => Self::Inward,
            Self::Inward => Self::Outward,
        }
    }
}

impl Allocation {
    /// Whether the demand was scaled down to bring every jet within its maximum (s < 1).
    pub fn saturated(&self) -> bool {
        self.scale < 1.0
    }
}

/// (f sin φ, f cos φ) of (7c) for a body-frame jet force (F_x, F_y) = (f sin φ, −f cos φ).
fn fc_of_force(force: Vector2<f64>) -> Vector2<f64> {
    Vector2::new(force.x, -force.y)
}

impl Allocator {
    /// The allocator and geometry a controller configuration implies: its own model's
    /// geometry, its jets' idle and maximum thrust, its idle-floor choice.
    pub fn for_config(
        cfg: &crate::ControllerConfig,
    ) -> Result<(Geometry, Self), crate::config::ConfigError> {
        let geometry = Geometry::new(&cfg.model)
            .map_err(|e| crate::config::ConfigError::Invalid(format!("model: {e}")))?;
        let pump = platform::PumpJet::new(&cfg.jets);
        let allocator = Self::new(
            &geometry,
            pump.idle_thrust(),
            pump.max_thrust_n,
            cfg.idle_null_space,
        );
        Ok((geometry, allocator))
    }

    /// The allocator for `geometry`'s J with the jets' idle and maximum thrust; `idle_null_space`
    /// keeps every jet at or above idle through the null space of J.
    pub fn new(
        geometry: &Geometry,
        idle_thrust_n: f64,
        max_thrust_n: f64,
        idle_null_space: bool,
    ) -> Self {
        let j = allocation_matrix(geometry);
        let jjt = j * j.transpose();
        let j_pinv = j.transpose()
            * jjt
                .try_inverse()
                .expect("J has full row rank for any CM inside the triangle");
        // Σ a_i ê_i = 0: solve [ê_B ê_C] [a_B a_C]ᵀ = −ê_A with a_A = 1.
        let e: [Vector2<f64>; 3] = geometry.cylinder_positions.map(|s| s.normalize());
        let m = nalgebra::Matrix2::from_columns(&[e[1], e[2]]);
        let bc = m
            .try_inverse()
            .map(|mi| mi * -e[0])
            .unwrap_or(Vector2::new(1.0, 1.0));
        let a = [1.0, bc.x, bc.y];
        let norm = a.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let radial = std::array::from_fn(|i| fc_of_force(e[i] * (a[i] / norm)));
        Self {
            j,
            j_pinv,
            radial,
            idle_thrust_n,
            max_thrust_n,
            idle_null_space,
            failed_jet: None,
        }
    }

    /// This allocator re-derived for jet `lost` gone (the platform is over-actuated so that it
    /// can lose one): the minimum-norm solution over the four remaining thrust components, J's
    /// two columns of the lost jet zeroed before the pseudo-inverse, so (23) gives it nothing
    /// and J_r J_rᵀ stays invertible (two jets at different places span the three DOF). The
    /// idle floor's null space is then one-dimensional: the two jets pushing against each
    /// other along the line through their cylinders (no net force, and no moment, for forces
    /// on one line), on the outward side (apart) or inward (together).
    pub fn without_jet(&self, geometry: &Geometry, lost: usize) -> Self {
        let mut j_r = self.j;
        for c in [2 * lost, 2 * lost + 1] {
            j_r.set_column(c, &Vector3::zeros());
        }
        let jjt = j_r * j_r.transpose();
        let j_pinv = j_r.transpose()
            * jjt
                .try_inverse()
                .expect("two jets at different places span the three DOF");
        let live: Vec<usize> = (0..3).filter(|&i| i != lost).collect();
        let (p, q) = (live[0], live[1]);
        let s = &geometry.cylinder_positions;
        // Outward: jet p pushes away from q, q away from p.
        let along = (s[p] - s[q]).normalize();
        let mut radial = [Vector2::zeros(); 3];
        radial[p] = fc_of_force(along);
        radial[q] = fc_of_force(-along);
        Self {
            j: self.j,
            j_pinv,
            radial,
            failed_jet: Some(lost),
            ..self.clone()
        }
    }

    fn live(&self, i: usize) -> bool {
        self.failed_jet != Some(i)
    }

    /// Every working jet at or above idle.
    fn all_at_idle(&self, pairs: &[Vector2<f64>; 3]) -> bool {
        pairs
            .iter()
            .enumerate()
            .all(|(i, p)| !self.live(i) || p.norm() >= self.idle_thrust_n)
    }

    /// J·f (7a): the body force and moment of the jets at these thrusts and azimuths.
    pub fn force_of(&self, thrust_n: &[f64; 3], azimuth_rad: &[f64; 3]) -> Vector3<f64> {
        let mut fc = SVector::<f64, 6>::zeros();
        for i in 0..3 {
            let (s, c) = azimuth_rad[i].sin_cos();
            fc[2 * i] = thrust_n[i] * s;
            fc[2 * i + 1] = thrust_n[i] * c;
        }
        self.j * fc
    }

    /// The radial null-space vector as a 6-vector (for tests: J times it is zero).
    pub fn null_pattern(&self) -> SVector<f64, 6> {
        SVector::<f64, 6>::from_iterator(self.radial.iter().flat_map(|v| [v.x, v.y]))
    }

    /// Allocates `demand` = q_c with the idle lift on whichever side adds less thrust.
    pub fn allocate(&self, demand: &Vector3<f64>) -> Allocation {
        self.allocate_impl(demand, None)
    }

    /// Allocates `demand` with the idle lift on `side` (see the module's doc).
    pub fn allocate_on(&self, demand: &Vector3<f64>, side: IdleSide) -> Allocation {
        self.allocate_impl(demand, Some(side))
    }

    fn allocate_impl(&self, demand: &Vector3<f64>, side: Option<IdleSide>) -> Allocation {
        let demanded = if demand.iter().all(|v| v.is_finite()) {
            *demand
        } else {
            Vector3::zeros()
        };
        let f = self.j_pinv * demanded;
        let base: [Vector2<f64>; 3] = std::array::from_fn(|i| Vector2::new(f[2 * i], f[2 * i + 1]));
        let biggest = base.iter().fold(0.0f64, |m, p| m.max(p.norm()));
        let mut scale = if biggest > self.max_thrust_n {
            self.max_thrust_n / biggest
        } else {
            1.0
        };
        let (side, other_side_saving_n) = self.idle_side(&base.map(|p| p * scale), side);
        let mut pairs = self.floored(&base, scale, side);
        if scale < 1.0
            && pairs
                .iter()
                .any(|p| p.norm() > self.max_thrust_n * (1.0 + 1e-12))
        {
            // The idle lift pushed a jet past its maximum: shrink the scale (bisection) until
            // floor and ceiling hold together, keeping the demand's direction.
            let (mut lo, mut hi) = (0.0, scale);
            for _ in 0..60 {
                let mid = 0.5 * (lo + hi);
                if self
                    .floored(&base, mid, side)
                    .iter()
                    .all(|p| p.norm() <= self.max_thrust_n)
                {
                    lo = mid
                } else {
                    hi = mid
                }
            }
            scale = lo;
            pairs = self.floored(&base, scale, side);
        }
        let mut thrust_n = [0.0; 3];
        let mut azimuth_rad = [0.0; 3];
        for (i, p) in pairs.iter().enumerate() {
            if !self.live(i) {
                // A lost jet is told nothing: no thrust (its azimuth is the caller's to hold).
                continue;
            }
            // (24); a jet asked for less than idle (possible only without the null-space
            // floor) still gives idle thrust along its azimuth, which `achieved` reports.
            thrust_n[i] = p.norm().clamp(self.idle_thrust_n, self.max_thrust_n);
            azimuth_rad[i] = if p.norm() > 0.0 { p.x.atan2(p.y) } else { 0.0 };
        }
        Allocation {
            thrust_n,
            azimuth_rad,
            demanded,
            achieved: self.force_of(&thrust_n, &azimuth_rad),
            scale,
            idle_side: side,
            other_side_saving_n,
        }
    }

    /// The scaled minimum-norm pairs with the idle floor applied (when enabled).
    fn floored(&self, base: &[Vector2<f64>; 3], scale: f64, side: IdleSide) -> [Vector2<f64>; 3] {
        let mut pairs = base.map(|p| p * scale);
        if self.idle_null_space {
            let lambda = self.idle_lambda(&pairs, side);
            for (p, r) in pairs.iter_mut().zip(&self.radial) {
                *p += r * lambda;
            }
        }
        pairs
    }

    /// The side of the lift for these pairs (`given`, or the one adding less total thrust),
    /// and what the other side would save.
    fn idle_side(&self, pairs: &[Vector2<f64>; 3], given: Option<IdleSide>) -> (IdleSide, f64) {
        if !self.idle_null_space || self.all_at_idle(pairs) {
            return (given.unwrap_or_default(), 0.0);
        }
        let total = |side: IdleSide| {
            let lambda = self.idle_lambda(pairs, side);
            pairs
                .iter()
                .zip(&self.radial)
                .enumerate()
                .filter(|(i, _)| self.live(*i))
                .map(|(_, (p, r))| (p + r * lambda).norm())
                .sum::<f64>()
        };
        let (out, inward) = (total(IdleSide::Outward), total(IdleSide::Inward));
        let side = given.unwrap_or(if out <= inward {
            IdleSide::Outward
        } else {
            IdleSide::Inward
        });
        match side {
            IdleSide::Outward => (side, out - inward),
            IdleSide::Inward => (side, inward - out),
        }
    }

    /// A λ ≥ 0 with ‖p_i + σλ r_i‖ ≥ idle for every jet, for the side σ = ±1.
    ///
    /// For one sign σ and jet i, ‖p_i + σλ r_i‖² − idle² is a parabola in λ opening upward, so
    /// it is non-negative beyond its larger root (everywhere, if it has none). The largest of
    /// those roots over the jets is therefore feasible for all of them at once. Where a jet is
    /// above idle at λ = 0 and the others need only a little, this can overshoot the true
    /// minimum by the width of that jet's dip; it never undershoots.
    fn lift(&self, pairs: &[Vector2<f64>; 3], sigma: f64) -> f64 {
        let idle = self.idle_thrust_n;
        pairs
            .iter()
            .zip(&self.radial)
            .enumerate()
            .filter(|(i, _)| self.live(*i))
            .map(|(_, (p, r))| {
                let (a, b, c) = (
                    r.norm_squared(),
                    2.0 * sigma * p.dot(r),
                    p.norm_squared() - idle * idle,
                );
                let disc = b * b - 4.0 * a * c;
                if disc < 0.0 {
                    0.0
                } else {
                    ((-b + disc.sqrt()) / (2.0 * a)).max(0.0)
                }
            })
            .fold(0.0, f64::max)
    }

    /// The signed λ of the floor on `side` (0 when every jet is at or above idle already).
    fn idle_lambda(&self, pairs: &[Vector2<f64>; 3], side: IdleSide) -> f64 {
        if self.all_at_idle(pairs) {
            return 0.0;
        }
        // A hair beyond the root, so rounding never leaves a jet a micronewton under idle.
        let margin = 1.0 + 1e-9;
        match side {
            IdleSide::Outward => self.lift(pairs, 1.0) * margin,
            IdleSide::Inward => -self.lift(pairs, -1.0) * margin,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use platform::{JetParams, PumpJet};

    fn allocator(null_space: bool) -> Allocator {
        let pump = PumpJet::new(&JetParams::default());
        Allocator::new(
            &Geometry::paper(),
            pump.idle_thrust(),
            pump.max_thrust_n,
            null_space,
        )
    }

    #[test]
    fn with_a_jet_lost_the_other_two_meet_the_demand_above_idle() {
        let full = allocator(true);
        let g = Geometry::paper();
        for lost in 0..3 {
            let a = full.without_jet(&g, lost);
            assert!(
                (a.j * a.null_pattern()).norm() < 1e-9,
                "the lift adds no force"
            );
            for d in [
                Vector3::new(3000.0, -2000.0, 10_000.0),
                Vector3::new(-8000.0, 500.0, -4000.0),
                Vector3::new(20.0, 10.0, 0.0),
            ] {
                let r = a.allocate(&d);
                assert_eq!(r.thrust_n[lost], 0.0, "jet {lost} is told nothing");
                for i in (0..3).filter(|&i| i != lost) {
                    assert!(r.thrust_n[i] >= a.idle_thrust_n - 1e-6, "{r:?}");
                }
                assert!(!r.saturated(), "{d} is within two jets' reach: {r:?}");
                assert!((r.achieved - d).norm() < 1e-6 * d.norm().max(1.0), "{r:?}");
            }
        }
    }

    #[test]
    fn radial_pattern_is_in_the_null_space_of_j() {
        let a = allocator(true);
        let n = a.null_pattern();
        assert!((a.j * n).norm() < 1e-12 * n.norm());
        assert!(n.norm() > 0.5);
    }

    #[test]
    fn a_small_demand_is_met_exactly_with_every_jet_at_or_above_idle() {
        let a = allocator(true);
        let d = Vector3::new(300.0, -200.0, 1000.0);
        let r = a.allocate(&d);
        assert!(
            r.thrust_n.iter().all(|&t| t >= a.idle_thrust_n - 1e-9),
            "{:?}",
            r.thrust_n
        );
        assert!(
            (r.achieved - d).norm() < 1e-6,
            "achieved {} vs {d}",
            r.achieved
        );
        // Without the floor the plant's idle thrust would spoil it.
        let plain = allocator(false).allocate(&d);
        assert!((plain.achieved - d).norm() > 100.0);
    }

    #[test]
    fn allocation_on_a_side_stays_there_and_says_what_the_other_saves() {
        // 10 N demands in every direction round zero (calm water at the target).
        let a = allocator(true);
        let demands: Vec<Vector3<f64>> = (0..72)
            .map(|k| {
                let t = k as f64 * 5f64.to_radians();
                Vector3::new(10.0 * t.cos(), 10.0 * t.sin(), 50.0 * (3.0 * t).sin())
            })
            .collect();
        // The cheaper side changes with the demand's direction…
        let sides: Vec<IdleSide> = demands.iter().map(|d| a.allocate(d).idle_side).collect();
        assert!(sides.contains(&IdleSide::Outward) && sides.contains(&IdleSide::Inward));
        // …which would turn every jet round; on one side the jets barely move.
        let mut last = a.allocate_on(&demands[0], IdleSide::Outward).azimuth_rad;
        for d in &demands {
            let r = a.allocate_on(d, IdleSide::Outward);
            assert_eq!(r.idle_side, IdleSide::Outward);
            assert!((r.achieved - d).norm() < 1e-6, "still exact");
            for i in 0..3 {
                let turn = platform::wrap_pi(r.azimuth_rad[i] - last[i]).abs();
                assert!(turn < 5f64.to_radians(), "jet {i} turned {turn} rad");
            }
            last = r.azimuth_rad;
            // What the other side saves is what it costs less, by the totals.
            let o = a.allocate_on(d, IdleSide::Inward);
            let (t_out, t_in): (f64, f64) = (r.thrust_n.iter().sum(), o.thrust_n.iter().sum());
            assert!((r.other_side_saving_n - (t_out - t_in)).abs() < 1e-3);
            assert!((o.other_side_saving_n + r.other_side_saving_n).abs() < 1e-3);
        }
    }
}
