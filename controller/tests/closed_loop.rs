//! The controller core against the plant's physics in one process, sentence bytes in and frame
//! bytes out: station keeping under the paper's disturbances (a short form of Fig. 14).

use controller::{ControlLoop, ControllerConfig, Input};
use plant::{JetCommand, Plant, Scenario};
use protocol::nmea::{GgaFields, TimeOfDay, write_gga, write_hdt};
use protocol::{FrameDecoder, LocalFrame};

const FIG14: &str = include_str!("../../fixtures/scenarios/paper-fig14.toml");

type Path = Vec<(f64, f64, f64, f64)>;

/// Runs `seconds` of closed loop; returns (max position error after 600 s, time of the last
/// excursion beyond 5 m or 10°, the path (t, x, y, ψ°)).
pub fn run(scenario: &Scenario, cfg: ControllerConfig, seconds: f64) -> (f64, f64, Path) {
    let mut plant = Plant::new(scenario).unwrap();
    let local = LocalFrame::new(cfg.site.lat_deg, cfg.site.lon_deg, 0.0);
    let mut core = ControlLoop::new(cfg).unwrap();
    let mut decoder = FrameDecoder::new();
    let mut path = vec![];
    let mut last_out = 0.0;
    let mut max_after = 0.0f64;
    let mut t = 0.0;
    while t < seconds {
        let st = *plant.state();
        let (lat, lon, _) = local.to_geodetic(st.pose.x, st.pose.y, 0.0);
        let heading = (90.0 - st.pose.z.to_degrees()).rem_euclid(360.0);
        let gga = GgaFields {
            time: TimeOfDay(43_200.0 + t),
            lat_deg: lat,
            lon_deg: lon,
            quality: 1,
            satellites: 12,
            hdop: 0.8,
            altitude_m: 0.0,
            geoid_separation_m: 0.0,
        };
        let mut bytes = write_hdt("GP", heading).into_bytes();
        bytes.extend(write_gga("GP", &gga).into_bytes());
        core.on_bytes(Input::Position, &bytes, t);
        let out = core.take_output();
        decoder.push(&out, |f| {
            let f = f.unwrap();
            plant.set_command(JetCommand {
                thrust_n: f.thrust_n,
                azimuth_rad: f.azimuth_rad,
            });
        });
        t += 0.2;
        plant.advance_to(t, |_| {});
        let p = plant.state().pose;
        let err = (p.x * p.x + p.y * p.y).sqrt();
        if err > 5.0 || p.z.to_degrees().abs() > 10.0 {
            last_out = t;
        }
        if t > 600.0 {
            max_after = max_after.max(err);
        }
        path.push((t, p.x, p.y, p.z.to_degrees()));
    }
    (max_after, last_out, path)
}

#[test]
fn station_keeping_under_set_a() {
    let s = Scenario::from_toml_str(FIG14, "fig14").unwrap();
    let (max_after, last_out, path) = run(&s, ControllerConfig::default(), 900.0);
    for p in path.iter().step_by(250) {
        println!("{:.0} s: x {:.2} y {:.2} psi {:.2}", p.0, p.1, p.2, p.3);
    }
    assert!(last_out < 600.0, "still outside 5 m / 10° at {last_out} s");
    assert!(max_after < 5.0, "max error after 600 s: {max_after}");
}
