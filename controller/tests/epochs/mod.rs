//! The receivers' lines the replay and output tests feed the controller: HDT + GGA epochs at
//! (2, 1) m from the default site.

use controller::ControllerConfig;
use protocol::LocalFrame;
use protocol::nmea::{GgaFields, write_gga, write_hdt};

/// `n` epochs of HDT (true heading 090°) then GGA, from `from_s` of the day, `step_s` apart.
pub fn epochs(from_s: f64, step_s: f64, n: usize) -> String {
    let cfg = ControllerConfig::default();
    let local = LocalFrame::new(cfg.site.lat_deg, cfg.site.lon_deg, 0.0);
    let (lat, lon, _) = local.to_geodetic(2.0, 1.0, 0.0);
    (0..n)
        .map(|k| {
            let gga = GgaFields::fix(from_s + step_s * k as f64, lat, lon);
            write_hdt("GP", 90.0) + &write_gga("GP", &gga)
        })
        .collect()
}
