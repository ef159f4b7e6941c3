//! Property tests (proptest, fixed seed, a stated number of cases each) of the pure
//! maths: geodesy round trips, az/el ↔ unit vector, and the Gold family's
//! correlation bound.

use nalgebra::Vector3;
use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};
use rf_model::Direction;
use rf_model::geo::{GeoPoint, LocalFrame, geo_from_ned, ned_from_geo};
use rf_model::ifc::{
    CODE_LEN, CROSS_CORRELATION_BOUND, FAMILY_SIZE, IfcId, gold_code, periodic_correlation,
};

fn config(cases: u32) -> Config {
    Config {
        cases,
        rng_seed: RngSeed::Fixed(0x5eed_0012),
        failure_persistence: None,
        ..Config::default()
    }
}

/// Metres per degree of latitude at most (the meridian at the poles, ~111.7 km).
const M_PER_DEG: f64 = 111_700.0;

proptest! {
    #![proptest_config(config(2000))]

    /// LLA → ECEF → LLA within 1 mm (angles as metres on the ground) and 1 mm of
    /// altitude, from the Dead Sea shore to airliner altitude, poles included.
    #[test]
    fn ecef_round_trip(lat in -90.0f64..=90.0, lon in -180.0f64..180.0, alt in -500.0f64..12_000.0) {
        let p = GeoPoint::new(lat, lon, alt);
        let q = GeoPoint::from_ecef_m(&p.to_ecef_m());
        prop_assert!((q.lat_deg - lat).abs() * M_PER_DEG < 1e-3, "lat {lat} → {}", q.lat_deg);
        prop_assert!((q.alt_m - alt).abs() < 1e-3, "alt {alt} → {}", q.alt_m);
        // Longitude is undefined at a pole; elsewhere 1 mm along the parallel.
        if lat.abs() < 89.999 {
            let dlon = (q.lon_deg - lon + 540.0).rem_euclid(360.0) - 180.0;
            prop_assert!(dlon.abs() * M_PER_DEG * lat.to_radians().cos() < 1e-3, "lon {lon} → {}", q.lon_deg);
        }
    }

    /// NED offsets up to 20 km about any origin off the poles: NED → LLA → NED
    /// within 1 mm, and the local frame (cached rotation) agrees with the functions.
    #[test]
    fn ned_round_trip(
        lat in -89.0f64..=89.0, lon in -180.0f64..180.0, alt in -100.0f64..3000.0,
        n in -20_000.0f64..20_000.0, e in -20_000.0f64..20_000.0, d in -2000.0f64..500.0,
    ) {
        let origin = GeoPoint::new(lat, lon, alt);
        let ned = Vector3::new(n, e, d);
        let p = geo_from_ned(&origin, &ned);
        let back = ned_from_geo(&origin, &p);
        prop_assert!((back - ned).norm() < 1e-3, "{ned:?} → {back:?}");
        let f = LocalFrame::new(origin);
        prop_assert!((f.ned_of(&p) - back).norm() < 1e-6);
        let q = f.geo_of(&ned);
        prop_assert!(((q.lat_deg - p.lat_deg).abs() + (q.lon_deg - p.lon_deg).abs()) * M_PER_DEG < 1e-6);
        // Down is down: a point straight below the origin is that far lower.
        let below = geo_from_ned(&origin, &Vector3::new(0.0, 0.0, d));
        prop_assert!((origin.alt_m - below.alt_m - d).abs() < 1e-3);
    }

    /// az/el → unit vector → az/el: a unit vector, the same direction back within
    /// 1e-9° (azimuth is undefined straight up or down, so |el| < 89.99°), and any
    /// positive scaling of the vector gives the same direction.
    #[test]
    fn az_el_unit_vector_round_trip(az in -720.0f64..720.0, el in -89.99f64..=89.99, scale in 1e-6f64..1e6) {
        let d = Direction::new(az, el);
        prop_assert!((0.0..360.0).contains(&d.az_deg));
        let u = d.unit_vector();
        prop_assert!((u.norm() - 1.0).abs() < 1e-12);
        let back = Direction::from_vector(&(u * scale));
        prop_assert!((back.el_deg - el).abs() < 1e-9, "el {el} → {}", back.el_deg);
        let daz = (back.az_deg - d.az_deg + 540.0).rem_euclid(360.0) - 180.0;
        prop_assert!(daz.abs() < 1e-9, "az {} → {}", d.az_deg, back.az_deg);
        prop_assert!(d.angle_to_deg(&back) < 1e-6);
    }
}

proptest! {
    #![proptest_config(config(3000))]

    /// Any two different codes of the family, at any lag: the periodic
    /// cross-correlation is one of Gold's three values −1, −t(n), t(n) − 2 with
    /// t(7) = 2^((7+1)/2) + 1 = 17, so |θ| ≤ 17; a code against itself peaks at 127
    /// at lag 0 only, its side lobes within the same bound.
    #[test]
    fn gold_correlation_bound(a in 0..FAMILY_SIZE, b in 0..FAMILY_SIZE, lag in 0..CODE_LEN) {
        let t = 1 + (1 << ((7 + 1) / 2));
        prop_assert_eq!(t, CROSS_CORRELATION_BOUND);
        let (ca, cb) = (gold_code(a).unwrap(), gold_code(b).unwrap());
        let c = periodic_correlation(&ca, &cb, lag);
        if a == b && lag == 0 {
            prop_assert_eq!(c, CODE_LEN as i32);
        } else {
            prop_assert!([-1, -t, t - 2].contains(&c), "codes {a}, {b} lag {lag}: {c}");
        }
    }

    /// Every identity of the family maps to a code index and back.
    #[test]
    fn ifc_identity_round_trip(index in 0..FAMILY_SIZE) {
        if let Some(id) = IfcId::from_code_index(index) {
            prop_assert_eq!(id.code_index().unwrap(), index);
            prop_assert_eq!(IfcId::new(id.tier, id.group).unwrap(), id);
        }
    }
}
