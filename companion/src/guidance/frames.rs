//! Frame rotations and the free-space range of a received beacon.

use nalgebra::{Rotation3, UnitQuaternion, Vector3};
use rf_model::SPEED_OF_LIGHT_MPS;

/// Rotation body FRD → local NED for Euler angles (ZYX: yaw, then pitch, then roll,
/// as MAVLink ATTITUDE and ArduPilot), radians.
pub fn body_to_ned(roll_rad: f64, pitch_rad: f64, yaw_rad: f64) -> Rotation3<f64> {
    Rotation3::from_euler_angles(roll_rad, pitch_rad, yaw_rad)
}

/// A body-frame vector (e.g. the unit vector towards the leader) in NED.
pub fn rotate_body_to_ned(
    v_body: &Vector3<f64>,
    roll_rad: f64,
    pitch_rad: f64,
    yaw_rad: f64,
) -> Vector3<f64> {
    body_to_ned(roll_rad, pitch_rad, yaw_rad) * v_body
}

/// Rotates x/y of a heading-frame vector into north/east by `yaw_rad` (z untouched):
/// FOLL_OFS_TYPE 1 and ArduCopter's `rotate_body_frame_to_NE`.
pub fn heading_to_ned(v: &Vector3<f64>, yaw_rad: f64) -> Vector3<f64> {
    let (s, c) = yaw_rad.sin_cos();
    Vector3::new(v.x * c - v.y * s, v.x * s + v.y * c, v.z)
}

/// Yaw (radians, (−π, π]) of a MAVLink attitude quaternion [w, x, y, z]; `None`
/// when it is all zeros ("unknown") or not finite.
pub fn yaw_of_quaternion(q: [f32; 4]) -> Option<f64> {
    let [w, x, y, z] = q.map(f64::from);
    let n = (w * w + x * x + y * y + z * z).sqrt();
    if !n.is_finite() || n < 1e-6 {
        return None;
    }
    let uq = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
    Some(uq.euler_angles().2)
}

/// The MAVLink quaternion [w, x, y, z] of Euler angles (ZYX), radians.
pub fn quaternion_of_euler(roll_rad: f64, pitch_rad: f64, yaw_rad: f64) -> [f32; 4] {
    let q = UnitQuaternion::from_euler_angles(roll_rad, pitch_rad, yaw_rad);
    [q.w as f32, q.i as f32, q.j as f32, q.k as f32]
}

/// Free-space range from a beacon's transmitted and received power (Friis with
/// isotropic antennas): ρ = λ/(4π)·10^((P_tx + G − P_rx)/20), G = the sum of the
/// antenna gains (dB), λ = c/f.
pub fn free_space_range_m(tx_dbm: f64, rx_dbm: f64, gain_db: f64, freq_hz: f64) -> f64 {
    let lambda_m = SPEED_OF_LIGHT_MPS / freq_hz;
    lambda_m / (4.0 * std::f64::consts::PI) * 10f64.powf((tx_dbm + gain_db - rx_dbm) / 20.0)
}

/// The received power (dBm) a free-space link gives at `range_m` (inverse of
/// [`free_space_range_m`]).
pub fn free_space_rx_dbm(tx_dbm: f64, range_m: f64, gain_db: f64, freq_hz: f64) -> f64 {
    let lambda_m = SPEED_OF_LIGHT_MPS / freq_hz;
    tx_dbm + gain_db - 20.0 * (4.0 * std::f64::consts::PI * range_m / lambda_m).log10()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rf_model::Direction;

    fn near(a: Vector3<f64>, b: (f64, f64, f64)) -> bool {
        (a - Vector3::new(b.0, b.1, b.2)).norm() < 1e-9
    }

    #[test]
    fn a_body_bearing_in_ned_with_known_attitudes() {
        let ahead = Direction::new(0.0, 0.0).unit_vector();
        let right = Direction::new(90.0, 0.0).unit_vector();
        let d = 90f64.to_radians();
        // Level, heading north: body = NED.
        assert!(near(
            rotate_body_to_ned(&ahead, 0.0, 0.0, 0.0),
            (1.0, 0.0, 0.0)
        ));
        // Heading east (yaw 90°): straight ahead is east, the right is south.
        assert!(near(
            rotate_body_to_ned(&ahead, 0.0, 0.0, d),
            (0.0, 1.0, 0.0)
        ));
        assert!(near(
            rotate_body_to_ned(&right, 0.0, 0.0, d),
            (-1.0, 0.0, 0.0)
        ));
        // Heading south-west (yaw 225°), source at body az 45°: due west.
        let az45 = Direction::new(45.0, 0.0).unit_vector();
        let w = rotate_body_to_ned(&az45, 0.0, 0.0, 225f64.to_radians());
        assert!(near(w, (0.0, -1.0, 0.0)), "{w}");
        // Nose up 10°: a source dead ahead in the body is 10° above the horizon.
        let v = rotate_body_to_ned(&ahead, 0.0, 10f64.to_radians(), 0.0);
        let up = Direction::from_vector(&v);
        assert!(
            (up.el_deg - 10.0).abs() < 1e-9 && up.az_deg.abs() < 1e-9,
            "{up:?}"
        );
        // Rolled right 20°: a source on the body's right (az 90°, el 0) is 20° below
        // the horizon, still due east at yaw 0.
        let r = Direction::from_vector(&rotate_body_to_ned(&right, 20f64.to_radians(), 0.0, 0.0));
        assert!(
            (r.el_deg + 20.0).abs() < 1e-9 && (r.az_deg - 90.0).abs() < 1e-9,
            "{r:?}"
        );
    }

    #[test]
    fn heading_rotation_of_an_offset() {
        let behind_right = Vector3::new(-2.0, 2.0, 0.5);
        // Leader heading east: behind is west, right is south.
        let v = heading_to_ned(&behind_right, 90f64.to_radians());
        assert!(near(v, (-2.0, -2.0, 0.5)), "{v}");
    }

    #[test]
    fn quaternion_yaw_round_trip() {
        for yaw_deg in [-170.0f64, -90.0, 0.0, 33.0, 179.0] {
            let q = quaternion_of_euler(0.1, -0.05, yaw_deg.to_radians());
            let y = yaw_of_quaternion(q).expect("a rotation").to_degrees();
            assert!((y - yaw_deg).abs() < 1e-4, "{yaw_deg} → {y}");
        }
        assert_eq!(yaw_of_quaternion([0.0; 4]), None);
        assert_eq!(yaw_of_quaternion([f32::NAN, 0.0, 0.0, 1.0]), None);
    }

    #[test]
    fn free_space_range_at_2_4_ghz() {
        // FSPL at 2.4 GHz and 10 m is 60.05 dB: 0 dBm in, −60.05 dBm out.
        let rx = free_space_rx_dbm(0.0, 10.0, 0.0, 2.4e9);
        assert!((rx + 60.05).abs() < 0.01, "{rx}");
        let r = free_space_range_m(0.0, rx, 0.0, 2.4e9);
        assert!((r - 10.0).abs() < 1e-9, "{r}");
        // 6 dB weaker is twice as far.
        let r2 = free_space_range_m(0.0, rx - 6.0206, 0.0, 2.4e9);
        assert!((r2 - 20.0).abs() < 1e-3, "{r2}");
    }
}
