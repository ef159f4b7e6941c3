//! The follower's place relative to its leader: ArduPilot's FOLL_OFS_X/Y/Z with
//! FOLL_OFS_TYPE 1 (leader heading frame), or the paper's distance and preset angles.

use nalgebra::Vector3;
use rf_model::geometry::wrap_deg_360;

/// Follower position relative to the leader, metres, in the leader's heading frame
/// (FRD: +x ahead along the leader's heading, +y right, +z down; roll and pitch of
/// the leader are not applied, as FOLL_OFS_TYPE 1).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Offset {
    /// Ahead of the leader, m.
    pub x_m: f64,
    /// Right of the leader, m.
    pub y_m: f64,
    /// Below the leader, m.
    pub z_m: f64,
}

/// The paper's form of an offset (eq. 1a/1b): the direction FROM the follower TO the
/// leader in the leader's heading frame, and the distance.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Preset {
    /// Follower–leader distance, m.
    pub distance_m: f64,
    /// Degrees clockwise from the leader's heading, [0, 360).
    pub az_deg: f64,
    /// Degrees above the horizontal, [−90, 90].
    pub el_deg: f64,
}

impl Offset {
    /// An offset from its three components, m.
    pub fn new(x_m: f64, y_m: f64, z_m: f64) -> Self {
        Self { x_m, y_m, z_m }
    }

    /// The offset whose follower sees the leader at (`az_deg`, `el_deg`) from
    /// `distance_m` away: offset = −d·u(az, el), u = (cos el·cos az, cos el·sin az,
    /// −sin el) (the direction convention of docs/conventions.md).
    pub fn from_preset(distance_m: f64, az_deg: f64, el_deg: f64) -> Self {
        let (az, el) = (az_deg.to_radians(), el_deg.to_radians());
        let u = Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), -el.sin());
        Self::from_vector(&(-distance_m * u))
    }

    /// Distance and preset angles of this offset (the inverse of
    /// [`Offset::from_preset`]); azimuth 0 for an offset straight above or below.
    pub fn preset_angles(&self) -> Preset {
        let to_leader = -self.as_vector();
        let d = to_leader.norm();
        let horiz = to_leader.x.hypot(to_leader.y);
        let az = if horiz > 0.0 {
            wrap_deg_360(to_leader.y.atan2(to_leader.x).to_degrees())
        } else {
            0.0
        };
        let el = if d > 0.0 {
            (-to_leader.z).atan2(horiz).to_degrees()
        } else {
            0.0
        };
        Preset {
            distance_m: d,
            az_deg: az,
            el_deg: el,
        }
    }

    /// As a vector (x, y, z), m.
    pub fn as_vector(&self) -> Vector3<f64> {
        Vector3::new(self.x_m, self.y_m, self.z_m)
    }

    /// The offset as (forward, right, down) m.
    pub fn as_array(&self) -> [f64; 3] {
        [self.x_m, self.y_m, self.z_m]
    }

    /// From a vector (x, y, z), m.
    pub fn from_vector(v: &Vector3<f64>) -> Self {
        Self::new(v.x, v.y, v.z)
    }

    /// True when every component is a finite number.
    pub fn is_finite(&self) -> bool {
        self.as_vector().iter().all(|c| c.is_finite())
    }
}

impl From<Preset> for Offset {
    fn from(p: Preset) -> Self {
        Offset::from_preset(p.distance_m, p.az_deg, p.el_deg)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: Offset, b: (f64, f64, f64)) -> bool {
        (a.as_vector() - Vector3::new(b.0, b.1, b.2)).norm() < 1e-9
    }

    #[test]
    fn the_papers_arrow_offsets() {
        // §5.1: R_d = (2, −2) with R_ang = 135°, L_d = (−2, −2) with L_ang = 45°,
        // both 2√2 m from the leader.
        let d = 8f64.sqrt();
        let r = Offset::from_preset(d, 135.0, 0.0);
        assert!(close(r, (2.0, -2.0, 0.0)), "{r:?}");
        let l = Offset::from_preset(d, 45.0, 0.0);
        assert!(close(l, (-2.0, -2.0, 0.0)), "{l:?}");
        // Behind and to the right (the issue's `--offset -2,2,0`) is the paper's
        // "−45°" reading of the right follower: it sees the leader ahead-left.
        let behind_right = Offset::from_preset(d, -45.0, 0.0);
        assert!(close(behind_right, (-2.0, 2.0, 0.0)), "{behind_right:?}");
    }

    #[test]
    fn straight_behind_and_below() {
        // 1 m straight behind: the leader is dead ahead, az 0.
        assert!(close(Offset::from_preset(1.0, 0.0, 0.0), (-1.0, 0.0, 0.0)));
        // 3 m below the leader: the leader is straight up, el +90.
        assert!(close(Offset::from_preset(3.0, 0.0, 90.0), (0.0, 0.0, 3.0)));
        // 2 m behind and 2 m below: the leader is ahead at 45° up.
        let o = Offset::from_preset(8f64.sqrt(), 0.0, 45.0);
        assert!(close(o, (-2.0, 0.0, 2.0)), "{o:?}");
    }

    #[test]
    fn preset_angles_invert_from_preset() {
        for &(d, az, el) in &[
            (2.8, 135.0, 0.0),
            (5.0, 45.0, 10.0),
            (1.0, 300.0, -30.0),
            (0.5, 0.0, 0.0),
        ] {
            let p = Offset::from_preset(d, az, el).preset_angles();
            assert!((p.distance_m - d).abs() < 1e-9, "{p:?}");
            assert!((p.az_deg - az).abs() < 1e-9, "{p:?}");
            assert!((p.el_deg - el).abs() < 1e-9, "{p:?}");
        }
        let p = Offset::new(-2.0, 2.0, 0.0).preset_angles();
        assert!(
            (p.az_deg - 315.0).abs() < 1e-9 && p.el_deg.abs() < 1e-12,
            "{p:?}"
        );
        let up = Offset::new(0.0, 0.0, 2.0).preset_angles();
        assert_eq!((up.az_deg, up.el_deg), (0.0, 90.0));
    }
}
