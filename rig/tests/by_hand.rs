//! The README's "three processes by hand" block, as a user types it: controller and bridge in
//! the background, then the plant, with nobody waiting for anybody to be ready. Whatever the
//! order the three come up in, the plant's first fix must find its way (issue 21: it was sent
//! once, before the bridge listened, and the run failed after the lockstep timeout).

// Each try is bounded by its own deadline on the wall clock.
#![allow(clippy::disallowed_methods)]

mod common;

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use common::HIL;

fn free_udp_ports<const N: usize>() -> [u16; N] {
    let sockets: Vec<_> = (0..N)
        .map(|_| std::net::UdpSocket::bind("127.0.0.1:0").unwrap())
        .collect();
    std::array::from_fn(|i| sockets[i].local_addr().unwrap().port())
}

fn fixture(rel: &str) -> String {
    format!("{}/../fixtures/{rel}", env!("CARGO_MANIFEST_DIR"))
}

/// Kills a background child when the try ends, however it ends.
struct Background(Child);

impl Drop for Background {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn spawn(args: &[String]) -> Background {
    Background(
        Command::new(HIL)
            .args(args)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    )
}

#[test]
fn the_readmes_by_hand_block_succeeds_twenty_times_in_twenty_whatever_starts_first() {
    let mut hashes = std::collections::BTreeSet::new();
    for attempt in 0..20 {
        // As the README: each receiving port hears only its peer, sending from a bound port.
        let [gps, bridged, jets, bridge_out, jets_out] = free_udp_ports::<5>();
        let controller = [
            "controller".to_string(),
            "--position".into(),
            format!("udp://127.0.0.1:{bridged}?from=127.0.0.1:{bridge_out}"),
            "--jets".into(),
            format!("udp://127.0.0.1:{jets}?bind=127.0.0.1:{jets_out}"),
        ];
        let bridge = [
            "hil-bridge".to_string(),
            "--from".into(),
            format!("udp://127.0.0.1:{gps}"),
            "--to".into(),
            format!("udp://127.0.0.1:{bridged}?bind=127.0.0.1:{bridge_out}"),
            "--noise".into(),
            fixture("gps-noise/gpsd_ublox-zed-f9p_hpg1.11.log"),
            "--seed".into(),
            "16".into(),
        ];
        let plant = [
            "plant".to_string(),
            "--scenario".into(),
            fixture("scenarios/paper-fig16.toml"),
            "--duration".into(),
            "20".into(),
            "--gps".into(),
            format!("udp://127.0.0.1:{gps}"),
            "--commands".into(),
            format!("udp://127.0.0.1:{jets}?from=127.0.0.1:{jets_out}"),
            "--json".into(),
        ];
        // Every other try the plant goes first and its first fix surely finds nobody; the
        // others start the way the README lists them, with no wait in between.
        let plant_first = attempt % 2 == 0;
        let start_plant = || {
            Command::new(HIL)
                .args(&plant)
                .stdout(Stdio::piped())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap()
        };
        let plant_child = plant_first.then(start_plant);
        if plant_first {
            std::thread::sleep(Duration::from_millis(150));
        }
        let _c = spawn(&controller);
        let _b = spawn(&bridge);
        let mut plant_child = plant_child.unwrap_or_else(start_plant);
        let deadline = Instant::now() + Duration::from_secs(30);
        while plant_child.try_wait().unwrap().is_none() {
            if Instant::now() > deadline {
                let _ = plant_child.kill();
                panic!("try {attempt}: the plant did not finish within 30 s");
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let out = plant_child.wait_with_output().unwrap();
        assert!(
            out.status.success(),
            "try {attempt} (plant first: {plant_first}): {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        hashes.insert(v["trajectory_sha256"].as_str().unwrap().to_string());
    }
    // And the start order changes nothing of the run: one trajectory.
    assert_eq!(hashes.len(), 1, "{hashes:?}");
}
