//! WGS-84 geodesy: geodetic ⇄ ECEF ⇄ local NED about a home point.
//!
//! The conversion is exact (no flat-earth shortcut): a geodetic point goes to
//! Earth-centred Earth-fixed (ECEF) coordinates, and NED is the tangent plane at the
//! home point (north, east, and down along the home's ellipsoid normal). The inverse
//! uses Bowring's method with three iterations, which is sub-millimetre for altitudes
//! from −10 km to 1000 km. So the round trip is exact to well below 1 mm at any
//! range, and distances agree with the ellipsoid's geometry.
//!
//! Note on "down": in a true tangent plane, a point at the home's altitude 1 km away
//! lies 7.8 cm *below* the plane (d²/2R): its NED down is +0.078 m. ArduPilot's
//! flat-earth `Location` arithmetic instead takes down = −(alt − home alt) and so
//! differs from this by that amount at 1 km (0.3 m at 2 km). Horizontally ArduPilot
//! scales degrees on a sphere (111 319 m per degree), 0.2 % (45° latitude) to 0.7 %
//! (equator) off the ellipsoid used here.

use nalgebra::{Matrix3, Vector3};

/// WGS-84 semi-major axis, m.
pub const WGS84_A_M: f64 = 6_378_137.0;
/// WGS-84 flattening.
pub const WGS84_F: f64 = 1.0 / 298.257_223_563;

const E2: f64 = WGS84_F * (2.0 - WGS84_F);
const B_M: f64 = WGS84_A_M * (1.0 - WGS84_F);
const EP2: f64 = E2 / (1.0 - E2);

/// A WGS-84 position.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct GeoPoint {
    /// Latitude, degrees, north positive.
    pub lat_deg: f64,
    /// Longitude, degrees, east positive.
    pub lon_deg: f64,
    /// Altitude above mean sea level, m (the ellipsoid stands in for the geoid:
    /// the geoid offset is constant over a local area and cancels in NED).
    pub alt_m: f64,
}

impl GeoPoint {
    /// A point from degrees and metres.
    pub fn new(lat_deg: f64, lon_deg: f64, alt_m: f64) -> Self {
        Self {
            lat_deg,
            lon_deg,
            alt_m,
        }
    }

    /// ECEF position, m.
    pub fn to_ecef_m(&self) -> Vector3<f64> {
        let (lat, lon) = (self.lat_deg.to_radians(), self.lon_deg.to_radians());
        let (sl, cl) = lat.sin_cos();
        let n = WGS84_A_M / (1.0 - E2 * sl * sl).sqrt();
        let (so, co) = lon.sin_cos();
        Vector3::new(
            (n + self.alt_m) * cl * co,
            (n + self.alt_m) * cl * so,
            (n * (1.0 - E2) + self.alt_m) * sl,
        )
    }

    /// The geodetic point of an ECEF position.
    pub fn from_ecef_m(p: &Vector3<f64>) -> Self {
        let lon = p.y.atan2(p.x);
        let r = (p.x * p.x + p.y * p.y).sqrt();
        // Bowring: iterate on the parametric latitude (converges to < 1e-12 rad).
        let mut beta = (p.z * WGS84_A_M).atan2(r * B_M);
        let mut lat = 0.0;
        for _ in 0..3 {
            let (sb, cb) = beta.sin_cos();
            lat = (p.z + EP2 * B_M * sb * sb * sb).atan2(r - E2 * WGS84_A_M * cb * cb * cb);
            beta = ((1.0 - WGS84_F) * lat.tan()).atan();
        }
        let (sl, cl) = lat.sin_cos();
        // Height along the normal; well conditioned at every latitude.
        let alt = r * cl + p.z * sl - WGS84_A_M * (1.0 - E2 * sl * sl).sqrt();
        Self {
            lat_deg: lat.to_degrees(),
            lon_deg: lon.to_degrees(),
            alt_m: alt,
        }
    }
}

/// Rotation from ECEF to NED at a geodetic point (rows: north, east, down).
fn ecef_to_ned(origin: &GeoPoint) -> Matrix3<f64> {
    let (sl, cl) = origin.lat_deg.to_radians().sin_cos();
    let (so, co) = origin.lon_deg.to_radians().sin_cos();
    #[rustfmt::skip]
    let m = Matrix3::new(
        -sl * co, -sl * so,  cl,
        -so,       co,       0.0,
        -cl * co, -cl * so, -sl,
    );
    m
}

/// Local NED of `p` about `origin`, metres.
pub fn ned_from_geo(origin: &GeoPoint, p: &GeoPoint) -> Vector3<f64> {
    ecef_to_ned(origin) * (p.to_ecef_m() - origin.to_ecef_m())
}

/// The WGS-84 point at local NED `ned_m` about `origin`.
pub fn geo_from_ned(origin: &GeoPoint, ned_m: &Vector3<f64>) -> GeoPoint {
    let ecef = origin.to_ecef_m() + ecef_to_ned(origin).transpose() * ned_m;
    GeoPoint::from_ecef_m(&ecef)
}

/// A home point with its rotation cached, for converting many points.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalFrame {
    origin: GeoPoint,
    origin_ecef_m: Vector3<f64>,
    rot: Matrix3<f64>,
}

impl LocalFrame {
    /// The NED frame about `origin`.
    pub fn new(origin: GeoPoint) -> Self {
        Self {
            origin,
            origin_ecef_m: origin.to_ecef_m(),
            rot: ecef_to_ned(&origin),
        }
    }

    /// The home point.
    pub fn origin(&self) -> &GeoPoint {
        &self.origin
    }

    /// Local NED of `p`, m.
    pub fn ned_of(&self, p: &GeoPoint) -> Vector3<f64> {
        self.rot * (p.to_ecef_m() - self.origin_ecef_m)
    }

    /// WGS-84 point at local NED `ned_m`.
    pub fn geo_of(&self, ned_m: &Vector3<f64>) -> GeoPoint {
        GeoPoint::from_ecef_m(&(self.origin_ecef_m + self.rot.transpose() * ned_m))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const CMAC: GeoPoint = GeoPoint {
        lat_deg: -35.363261,
        lon_deg: 149.165230,
        alt_m: 584.0,
    };

    #[test]
    fn round_trip_within_a_millimetre_at_a_kilometre() {
        let frame = LocalFrame::new(CMAC);
        for &ned in &[
            Vector3::new(1000.0, 0.0, 0.0),
            Vector3::new(0.0, -1000.0, -50.0),
            Vector3::new(-707.0, 707.0, 20.0),
            Vector3::new(3.0, 4.0, -10.0),
        ] {
            let back = frame.ned_of(&frame.geo_of(&ned));
            assert!((back - ned).norm() < 1e-3, "{ned} → {back}");
        }
        // And the other way, for points given as latitude/longitude.
        let p = GeoPoint::new(-35.36, 149.17, 600.0);
        let q = geo_from_ned(&CMAC, &ned_from_geo(&CMAC, &p));
        assert!((q.lat_deg - p.lat_deg).abs() < 1e-10 && (q.lon_deg - p.lon_deg).abs() < 1e-10);
        assert!((q.alt_m - p.alt_m).abs() < 1e-3);
    }

    #[test]
    fn ecef_inverse_is_exact_over_altitudes_and_latitudes() {
        for &lat in &[-89.9, -60.0, -35.0, 0.0, 20.0, 51.5, 89.9] {
            for &alt in &[-100.0, 0.0, 584.0, 10_000.0] {
                let p = GeoPoint::new(lat, 12.3, alt);
                let q = GeoPoint::from_ecef_m(&p.to_ecef_m());
                assert!((q.lat_deg - lat).abs() < 1e-9, "{lat} {alt}: {q:?}");
                assert!((q.alt_m - alt).abs() < 1e-4, "{lat} {alt}: {q:?}");
            }
        }
    }

    #[test]
    fn distances_match_the_ellipsoid() {
        // 0.001° of latitude at 45° N is 111.132 m (meridian arc length, WGS-84).
        let o = GeoPoint::new(44.9995, 0.0, 0.0);
        let n = ned_from_geo(&o, &GeoPoint::new(45.0005, 0.0, 0.0));
        assert!((n.x - 111.132).abs() < 0.002, "{n}");
        // 0.001° of longitude at 45° is 78.847 m east.
        let e = ned_from_geo(
            &GeoPoint::new(45.0, 0.0, 0.0),
            &GeoPoint::new(45.0, 0.001, 0.0),
        );
        assert!((e.y - 78.847).abs() < 0.002, "{e}");
        // Curvature: 1 km away at the same altitude is 7.8 cm below the tangent plane.
        assert!((e.z - 78.847f64.powi(2) / (2.0 * 6_378_137.0)).abs() < 1e-4);
        // Up is −down.
        let up = ned_from_geo(
            &CMAC,
            &GeoPoint {
                alt_m: CMAC.alt_m + 10.0,
                ..CMAC
            },
        );
        assert!((up - Vector3::new(0.0, 0.0, -10.0)).norm() < 1e-6);
    }
}
