//! WGS84 geodetic coordinates ⇄ a local east-north-up tangent plane at a site origin.
//!
//! Exact formulas, not a flat-earth approximation: geodetic → ECEF (the ellipsoid's prime
//! vertical radius N), ECEF → ENU by the origin's rotation, and back; ECEF → geodetic by
//! Bowring's iteration, which converges to well below a micrometre in three rounds near the
//! surface. The rig's {I} frame is this ENU plane: x east, y north.

use serde::{Deserialize, Serialize};

/// The site {I} is anchored at: its origin's latitude, longitude (degrees, WGS84) and
/// ellipsoidal height. Default: the NESTOR deployment area off Pylos, Greece.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Site {
    /// Latitude of the origin, degrees north (WGS84, negative south); default 36.62.
    pub lat_deg: f64,
    /// Longitude of the origin, degrees east (WGS84, negative west); default 21.58.
    pub lon_deg: f64,
    /// Height of the origin above the WGS84 ellipsoid (not MSL), m; default 0.
    pub height_m: f64,
    /// The geoid's height above the WGS84 ellipsoid here, m: what a receiver writes in GGA's
    /// separation field (MSL altitude + separation = ellipsoidal height). The default, 26.7 m, is
    /// gpsd's own `wgs84_separation()` at the NESTOR site (EGM2008 on a 5° grid, bilinear), so
    /// gpsd, given the plant's GGA, reports the same altHAE as it would compute itself.
    pub geoid_separation_m: f64,
    /// The controller's: whether the site is taken from the receivers instead (a plant's
    /// scenario refuses anything but `none`: its site is where the sea is).
    pub capture: SiteCapture,
}

/// Where a controller's site comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SiteCapture {
    /// The configured latitude and longitude (the default).
    #[default]
    None,
    /// The first believed fix becomes the site, and the pose there the target: a DP
    /// console's "present position". Once a run; the configured latitude and longitude are
    /// not used.
    FirstFix,
}

impl Default for Site {
    fn default() -> Self {
        Self {
            lat_deg: 36.62,
            lon_deg: 21.58,
            height_m: 0.0,
            geoid_separation_m: NESTOR_GEOID_SEPARATION_M,
            capture: SiteCapture::None,
        }
    }
}

/// gpsd 3.x `wgs84_separation(36.62, 21.58)`: its EGM2008 5°-grid nodes around the site
/// (22.99, 20.57, 33.95, 40.32 m at 35/40° N, 20/25° E), interpolated bilinearly (see the test).
pub const NESTOR_GEOID_SEPARATION_M: f64 = 26.7;

impl Site {
    /// The ENU tangent plane at this site's origin: the rig's {I}.
    pub fn frame(&self) -> LocalFrame {
        LocalFrame::new(self.lat_deg, self.lon_deg, self.height_m)
    }
}

const A: f64 = 6_378_137.0;
const F: f64 = 1.0 / 298.257_223_563;
const E2: f64 = F * (2.0 - F);

fn to_ecef(lat_deg: f64, lon_deg: f64, h: f64) -> [f64; 3] {
    let (sl, cl) = lat_deg.to_radians().sin_cos();
    let (so, co) = lon_deg.to_radians().sin_cos();
    let n = A / (1.0 - E2 * sl * sl).sqrt();
    [
        (n + h) * cl * co,
        (n + h) * cl * so,
        (n * (1.0 - E2) + h) * sl,
    ]
}

fn from_ecef(p: [f64; 3]) -> (f64, f64, f64) {
    let [x, y, z] = p;
    let lon = y.atan2(x);
    let r = x.hypot(y);
    let mut lat = z.atan2(r * (1.0 - E2));
    let mut h = 0.0;
    // The fixed-point iteration: each pass shrinks the error by ≈ e²h/N (≈ 1e-8 near the
    // surface), so it reaches its floating-point fixed point in two or three passes. Stopping
    // there, not after a fixed five, returns the same bits (a pass is a function of `lat`
    // alone, so once `lat` repeats every later pass would too) at half the cost: the bridge
    // converts every position sentence.
    for _ in 0..5 {
        let (s, c) = lat.sin_cos();
        let n = A / (1.0 - E2 * s * s).sqrt();
        h = if c.abs() > 1e-9 {
            r / c - n
        } else {
            z.abs() - n * (1.0 - E2)
        };
        let next = z.atan2(r * (1.0 - E2 * n / (n + h)));
        if next == lat {
            break;
        }
        lat = next;
    }
    (lat.to_degrees(), lon.to_degrees(), h)
}

/// The Earth's mean radius (IUGG R₁), m: the sphere surface distances are measured on.
pub const MEAN_EARTH_RADIUS_M: f64 = 6_371_008.8;

/// The distance between two points along the Earth's surface, m: the great circle on the
/// mean-radius sphere (haversine), within 0.5 % of the WGS84 geodesic anywhere. What a person
/// means by "how far away" (Dunedin is 17 242 km from NESTOR this way, 12 441 km through the
/// Earth). Latitudes and longitudes in degrees.
pub fn surface_distance_m(lat1_deg: f64, lon1_deg: f64, lat2_deg: f64, lon2_deg: f64) -> f64 {
    let (p1, p2) = (lat1_deg.to_radians(), lat2_deg.to_radians());
    let dp = p2 - p1;
    let dl = (lon2_deg - lon1_deg).to_radians();
    let h = (dp / 2.0).sin().powi(2) + p1.cos() * p2.cos() * (dl / 2.0).sin().powi(2);
    2.0 * MEAN_EARTH_RADIUS_M * h.sqrt().min(1.0).asin()
}

/// A distance for a person: metres below 10 km, kilometres above.
pub fn human_distance(m: f64) -> String {
    if m.is_nan() {
        "an unknown distance".into()
    } else if m < 10_000.0 {
        format!("{m:.0} m")
    } else {
        format!("{:.0} km", m / 1000.0)
    }
}

/// A local ENU frame anchored at a geodetic origin.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalFrame {
    origin_ecef: [f64; 3],
    /// Rows: east, north, up unit vectors in ECEF.
    rot: [[f64; 3]; 3],
}

impl LocalFrame {
    /// The ENU frame at a geodetic origin: latitude and longitude in degrees (WGS84), height
    /// above the ellipsoid in m.
    pub fn new(lat_deg: f64, lon_deg: f64, height_m: f64) -> Self {
        let (sl, cl) = lat_deg.to_radians().sin_cos();
        let (so, co) = lon_deg.to_radians().sin_cos();
        Self {
            origin_ecef: to_ecef(lat_deg, lon_deg, height_m),
            rot: [
                [-so, co, 0.0],
                [-sl * co, -sl * so, cl],
                [cl * co, cl * so, sl],
            ],
        }
    }

    /// (east, north, up) in metres of a geodetic point.
    pub fn to_local(&self, lat_deg: f64, lon_deg: f64, height_m: f64) -> [f64; 3] {
        let p = to_ecef(lat_deg, lon_deg, height_m);
        let d = [
            p[0] - self.origin_ecef[0],
            p[1] - self.origin_ecef[1],
            p[2] - self.origin_ecef[2],
        ];
        self.rot.map(|r| r[0] * d[0] + r[1] * d[1] + r[2] * d[2])
    }

    /// (lat°, lon°, height m) of a local point.
    pub fn to_geodetic(&self, east: f64, north: f64, up: f64) -> (f64, f64, f64) {
        let l = [east, north, up];
        let r = &self.rot;
        let d: [f64; 3] = std::array::from_fn(|i| r[0][i] * l[0] + r[1][i] * l[1] + r[2][i] * l[2]);
        from_ecef([
            self.origin_ecef[0] + d[0],
            self.origin_ecef[1] + d[1],
            self.origin_ecef[2] + d[2],
        ])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn far_points_are_far_by_both_measures_and_the_antipode_is_not_near() {
        let nestor = Site::default();
        let f = nestor.frame();
        // Through the Earth: the length of the local (east, north, up) vector, as the
        // controller's site check takes it.
        let straight = |lat, lon| {
            let [e, n, u] = f.to_local(lat, lon, 0.0);
            e.hypot(n).hypot(u)
        };
        // Dunedin, New Zealand: 17 242 km along the surface.
        let d = surface_distance_m(nestor.lat_deg, nestor.lon_deg, -45.8788, 170.5028);
        assert!((d / 17_242e3 - 1.0).abs() < 0.01, "{d}");
        // The antipode, 1 km off it: half the Earth round, and a diameter through it.
        let (alat, alon) = (-nestor.lat_deg + 0.009, nestor.lon_deg - 180.0);
        assert!(straight(alat, alon) > 12_700e3);
        assert!(surface_distance_m(nestor.lat_deg, nestor.lon_deg, alat, alon) > 19_900e3);
        // Near, both agree with the plane's metres.
        let (lat, lon, _) = f.to_geodetic(300.0, -400.0, 0.0);
        assert!((straight(lat, lon) - 500.0).abs() < 0.1);
        assert!((surface_distance_m(nestor.lat_deg, nestor.lon_deg, lat, lon) - 500.0).abs() < 2.0);
        assert_eq!(human_distance(499.6), "500 m");
        assert_eq!(human_distance(17_242_400.0), "17242 km");
    }

    #[test]
    fn the_nestor_geoid_separation_is_gpsds_bilinear_egm2008_grid() {
        // gpsd/geoid.c geoid_delta (cm), rows 35° and 40° N, columns 20° and 25° E.
        let (n35_20, n35_25, n40_20, n40_25) = (22.99, 20.57, 33.95, 40.32);
        let s = Site::default();
        let (fx, fy) = ((s.lon_deg - 20.0) / 5.0, (s.lat_deg - 35.0) / 5.0);
        let south = n35_20 + fx * (n35_25 - n35_20);
        let north = n40_20 + fx * (n40_25 - n40_20);
        let n = south + fy * (north - south);
        assert!((n - NESTOR_GEOID_SEPARATION_M).abs() < 0.05, "{n}");
        assert_eq!(s.geoid_separation_m, NESTOR_GEOID_SEPARATION_M);
    }

    #[test]
    fn round_trip_is_sub_millimetre_and_scale_is_right() {
        let f = LocalFrame::new(36.62, 21.58, 0.0);
        for (e, n, u) in [
            (0.0, 0.0, 0.0),
            (5.0, 5.0, 0.0),
            (-1234.5, 987.6, 3.0),
            (40_000.0, -20_000.0, 0.0),
        ] {
            let (lat, lon, h) = f.to_geodetic(e, n, u);
            let back = f.to_local(lat, lon, h);
            assert!(
                (back[0] - e).abs() < 1e-6
                    && (back[1] - n).abs() < 1e-6
                    && (back[2] - u).abs() < 1e-6
            );
        }
        // One arc-minute of latitude at 36.6° N is 1849.6 m on WGS84 (meridian radius of
        // curvature M = a(1−e²)/(1−e² sin²φ)^1.5).
        let north = f.to_local(36.62 + 1.0 / 60.0, 21.58, 0.0)[1];
        let s = 36.62f64.to_radians().sin();
        let m = A * (1.0 - E2) / (1.0 - E2 * s * s).powf(1.5);
        assert!(
            (north - m * (1.0 / 60.0f64).to_radians()).abs() < 0.01,
            "{north}"
        );
    }
}
