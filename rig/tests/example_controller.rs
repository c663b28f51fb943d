//! The independent controller of `examples/python-dp/` (Python, standard library only, written
//! from the README alone: NMEA in, TRC out, its own estimator, law and allocation) run by
//! `hil run --controller-cmd` in lockstep (its real-time run is in `e2e.rs`, beside that
//! binary's build): the proof that the documented interface is enough to keep paper-fig16's
//! station with a controller that is not the rig's.

mod common;
use common::hil;
use common::python_dp::{assert_keeps_station, command, python};

#[test]
fn the_python_controller_keeps_station_in_lockstep_over_udp_and_serial() {
    let Some(py) = python() else {
        eprintln!("no python3 at /usr/bin or /usr/local/bin: skipped");
        return;
    };
    let cmd = command(py);
    let udp = hil(&[
        "run",
        "--json",
        "--quiet",
        "--jets-format",
        "trc",
        "--controller-cmd",
        &cmd,
    ]);
    assert_keeps_station(&udp);
    eprintln!(
        "lockstep: settled at {} s, then within {:.2} m; second half within {:.2} m; Ē {:.0} kJ",
        udp["settle_s"],
        udp["max_pos_error_after_settle_m"],
        udp["max_pos_error_second_half_m"],
        udp["energy_avg_kj"].as_f64().unwrap()
    );
    // Deterministic: the same trajectory again, and from the bridge's pty.
    let again = hil(&[
        "run",
        "--json",
        "--quiet",
        "--jets-format",
        "trc",
        "--transport",
        "serial",
        "--controller-cmd",
        &cmd,
    ]);
    assert_eq!(again["trajectory_sha256"], udp["trajectory_sha256"]);
}
