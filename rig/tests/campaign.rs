//! `hil campaign` and `hil sweep --seeds`: every metric's mean, spread and 95 % interval over
//! seeds that really differ, the same figures from the same seeds, and seed 0 the scenario's
//! own run.

mod common;
use common::hil;

#[test]
fn a_campaign_reports_each_metric_with_its_interval_and_repeats_itself() {
    let args = ["campaign", "--seeds", "20", "--json", "--duration", "600"];
    let v = hil(&args);
    assert_eq!(v["runs"], 20);
    for k in [
        "pos_error_avg_m",
        "energy_avg_kj",
        "pi",
        "max_pos_error_second_half_m",
        "max_heading_error_second_half_deg",
        "jet_thrust_std_n",
        "azimuth_travel_deg_per_h",
        "azimuth_reversals_per_h",
    ] {
        let s = &v[k];
        let (mean, std, lo, hi) = (
            s["mean"].as_f64().unwrap(),
            s["std"].as_f64().unwrap(),
            s["ci95_low"].as_f64().unwrap(),
            s["ci95_high"].as_f64().unwrap(),
        );
        assert!(std > 0.0, "{k}: the seeds give different runs: {s}");
        assert!(lo < mean && mean < hi, "{k}: {s}");
        // t₀.₉₇₅,₁₉ = 2.093.
        assert!(((hi - mean) - 2.093 * std / 20f64.sqrt()).abs() < 1e-9 * mean.abs().max(1.0));
    }
    assert_eq!(hil(&args), v, "deterministic by seed");
    // Seed 0 is the scenario itself: one seed's mean is `hil sim`'s figure.
    let one = hil(&["campaign", "--seeds", "1", "--json", "--duration", "600"]);
    let sim = hil(&["sim", "--json", "--duration", "600"]);
    assert_eq!(one["pos_error_avg_m"]["mean"], sim["pos_error_avg_m"]);
    // A grid gives one group per (ω_n, estimator).
    let g = hil(&[
        "campaign",
        "--seeds",
        "3",
        "--json",
        "--duration",
        "300",
        "--omega-n",
        "0.03,0.05",
        "--estimators",
        "kalman,butterworth",
    ]);
    let groups = g["groups"].as_array().unwrap();
    assert_eq!(groups.len(), 4);
    assert!(groups.iter().all(|x| x["runs"] == 3));
}

#[test]
fn a_sweep_over_seeds_keeps_seed_0_and_adds_the_intervals() {
    let plain = hil(&["sweep", "--json", "--sets", "2", "--omega-n", "0.04,0.08"]);
    let seeded = hil(&[
        "sweep",
        "--json",
        "--sets",
        "2",
        "--omega-n",
        "0.04,0.08",
        "--seeds",
        "4",
    ]);
    let (p, s) = (
        plain["rows"].as_array().unwrap(),
        seeded["rows"].as_array().unwrap(),
    );
    assert_eq!(p.len(), 2);
    for (a, b) in p.iter().zip(s) {
        assert_eq!(
            a["trajectory_sha256"], b["trajectory_sha256"],
            "seed 0 is the set itself"
        );
        assert!(a.get("seeds").is_none());
        assert_eq!(b["seeds"]["runs"], 4);
        let e = &b["seeds"]["pos_error_avg_m"];
        assert!(e["ci95_low"].as_f64().unwrap() < e["ci95_high"].as_f64().unwrap());
    }
}
