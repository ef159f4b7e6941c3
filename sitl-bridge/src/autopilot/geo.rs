//! WGS-84 positions and their local NED offsets from home, as the autopilot's
//! MAVLink globals (lat/lon in degE7, altitudes in mm) need them.

use nalgebra::Vector3;

/// A WGS-84 position: latitude and longitude in degrees, altitude in metres
/// above mean sea level.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GeoPoint {
    pub lat_deg: f64,
    pub lon_deg: f64,
    pub alt_m: f64,
}

const WGS84_A_M: f64 = 6_378_137.0;
const WGS84_E2: f64 = 6.694_379_990_14e-3;

/// Meridian and prime-vertical radii of curvature at `lat_deg`, metres.
fn radii_m(lat_deg: f64) -> (f64, f64) {
    let s = lat_deg.to_radians().sin();
    let w = (1.0 - WGS84_E2 * s * s).sqrt();
    let n = WGS84_A_M / w;
    let m = WGS84_A_M * (1.0 - WGS84_E2) / (w * w * w);
    (m, n)
}

/// Local NED offset of `p` from `origin`, metres (tangent plane at the origin;
/// good to centimetres over the few kilometres a swarm flies).
pub fn ned_from_geo(origin: &GeoPoint, p: &GeoPoint) -> Vector3<f64> {
    let (m, n) = radii_m(origin.lat_deg);
    let north = (p.lat_deg - origin.lat_deg).to_radians() * m;
    let east = (p.lon_deg - origin.lon_deg).to_radians() * n * origin.lat_deg.to_radians().cos();
    Vector3::new(north, east, origin.alt_m - p.alt_m)
}

/// The position at local NED offset `ned_m` from `origin`.
pub fn geo_from_ned(origin: &GeoPoint, ned_m: &Vector3<f64>) -> GeoPoint {
    let (m, n) = radii_m(origin.lat_deg);
    let coslat = origin.lat_deg.to_radians().cos().max(1e-9);
    GeoPoint {
        lat_deg: origin.lat_deg + (ned_m.x / m).to_degrees(),
        lon_deg: origin.lon_deg + (ned_m.y / (n * coslat)).to_degrees(),
        alt_m: origin.alt_m - ned_m.z,
    }
}

/// Degrees to MAVLink's degE7 integers.
pub fn deg_e7(deg: f64) -> i32 {
    (deg * 1e7).round().clamp(i32::MIN as f64, i32::MAX as f64) as i32
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ned_round_trip_within_a_millimetre() {
        let home = GeoPoint {
            lat_deg: -35.363262,
            lon_deg: 149.165237,
            alt_m: 584.0,
        };
        let ned = Vector3::new(1234.5, -678.9, -42.0);
        let p = geo_from_ned(&home, &ned);
        let back = ned_from_geo(&home, &p);
        assert!((back - ned).norm() < 1e-3, "{back:?}");
        // One degree of latitude is about 110.9 km at 35° S.
        let one_deg = GeoPoint {
            lat_deg: home.lat_deg + 1.0,
            ..home
        };
        let d = ned_from_geo(&home, &one_deg).x;
        assert!((d - 110_950.0).abs() < 200.0, "{d}");
    }
}
