//! Allocation properties (23)–(24): exactness and minimum norm within limits, the idle floor
//! checked against the plant's own jet model, and the saturation policy's direction.

use nalgebra::{SVector, Vector3};
use proptest::prelude::*;

use controller::allocation::{Allocation, Allocator};
use plant::actuator::JetModel;
use platform::{Geometry, JetParams, PumpJet, jet_force_body};

fn allocator(null_space: bool) -> Allocator {
    let pump = PumpJet::new(&JetParams::default());
    Allocator::new(
        &Geometry::paper(),
        pump.idle_thrust(),
        pump.max_thrust_n,
        null_space,
    )
}

fn fc_of(a: &Allocation) -> SVector<f64, 6> {
    SVector::<f64, 6>::from_iterator((0..3).flat_map(|i| {
        let (s, c) = a.azimuth_rad[i].sin_cos();
        [a.thrust_n[i] * s, a.thrust_n[i] * c]
    }))
}

fn demand() -> impl Strategy<Value = Vector3<f64>> {
    (-40e3..40e3f64, -40e3..40e3f64, -1.2e6..1.2e6f64).prop_map(|(x, y, n)| Vector3::new(x, y, n))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn within_limits_the_solution_is_exact_and_minimum_norm(d in demand()) {
        let a = allocator(true);
        let r = a.allocate(&d);
        let min_norm = a.j_pinv * d;
        let per_jet: Vec<f64> = (0..3).map(|i| min_norm.fixed_rows::<2>(2 * i).norm()).collect();
        if per_jet.iter().all(|&t| t > a.idle_thrust_n && t < a.max_thrust_n) {
            let f = fc_of(&r);
            prop_assert!((a.j * f - d).norm() <= 1e-9 * d.norm(), "J f = {} vs {}", a.j * f, d);
            prop_assert!((f - min_norm).norm() <= 1e-9 * min_norm.norm(), "not the minimum-norm solution");
        }
    }

    #[test]
    fn below_idle_the_achieved_force_still_equals_the_demand(d in demand().prop_map(|v| v * 0.02)) {
        let a = allocator(true);
        let r = a.allocate(&d);
        prop_assert!(r.thrust_n.iter().all(|&t| t >= a.idle_thrust_n));
        prop_assert!((r.achieved - d).norm() <= 1e-6 * a.idle_thrust_n, "{} vs {d}", r.achieved);
        prop_assert_eq!(r.scale, 1.0);
    }

    #[test]
    fn saturation_keeps_the_demands_direction(d in demand().prop_map(|v| v * 4.0)) {
        let a = allocator(true);
        let r = a.allocate(&d);
        prop_assert!(r.thrust_n.iter().all(|&t| t <= a.max_thrust_n + 1e-9));
        if r.saturated() {
            // In the normalised space of (11b), so torque and force weigh alike.
            let g = Geometry::paper();
            let n = |v: &Vector3<f64>| Vector3::new(v.x, v.y, v.z / g.d_v);
            let (ad, dd) = (n(&r.achieved), n(&d));
            let cos = ad.dot(&dd) / (ad.norm() * dd.norm());
            prop_assert!(cos > 1.0 - 1e-6, "direction changed: cos = {cos}");
            prop_assert!((r.achieved - d * r.scale).norm() <= 1e-6 * d.norm());
        }
    }
}

#[test]
fn idle_floor_holds_against_the_plants_jet_model() {
    // Drive the plant's own actuator model (Fig. 4 chain, azimuth lag) to steady state with
    // the allocated commands, then sum the forces the jets give: they equal the demand. With
    // plain minimum norm, the idle curve makes them differ.
    let g = Geometry::paper();
    let jet = JetModel::new(&JetParams::default());
    let given = |a: &Allocation| -> Vector3<f64> {
        let mut q = Vector3::zeros();
        for i in 0..3 {
            let mut s = jet.idle_state(0.0);
            for _ in 0..20_000 {
                let d = jet.derivative(&s, a.thrust_n[i], a.azimuth_rad[i]);
                s.azimuth_rad += 0.01 * d[0];
                s.engine_torque_nm += 0.01 * d[1];
                s.shaft_speed_radps += 0.01 * d[2];
                jet.enforce_limits(&mut s);
            }
            let f = jet_force_body(jet.pump.thrust(s.shaft_speed_radps, 0.0), s.azimuth_rad);
            let p = g.cylinder_positions[i];
            q += Vector3::new(f.x, f.y, p.x * f.y - p.y * f.x);
        }
        q
    };
    let d = Vector3::new(800.0, -300.0, 5000.0);
    let with_floor = given(&allocator(true).allocate(&d));
    assert!(
        (with_floor - d).norm() < 1.0,
        "jets give {with_floor}, demand {d}"
    );
    let plain = given(&allocator(false).allocate(&d));
    assert!(
        (plain - d).norm() > 500.0,
        "plain minimum norm under idle should miss: {plain}"
    );
}
