//! WGS-84 positions and their local NED offsets from home, as the autopilot's
//! MAVLink globals (lat/lon in degE7, altitudes in mm) need them. The
//! conversions are rf-model's (the same ones the simulated GPS uses), so what
//! the autopilot reports and what the GPS measures agree to the millimetre.

pub use rf_model::geo::{GeoPoint, geo_from_ned, ned_from_geo};

/// Degrees to MAVLink's degE7 integers.
pub fn deg_e7(deg: f64) -> i32 {
    (deg * 1e7).round().clamp(i32::MIN as f64, i32::MAX as f64) as i32
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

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
