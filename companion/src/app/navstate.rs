//! Whether the autopilot's position can be used yet, and where the local frame's
//! origin is.
//!
//! ArduCopter streams GLOBAL_POSITION_INT from boot, with lat = lon = alt = 0 until
//! its EKF has an origin (about 7.5 s in SITL); a companion that takes those zeros
//! as a position anchors its frame at (0°, 0°) and broadcasts its vehicle there. So
//! a position counts only once it is valid: not 0/0, GPS_RAW_INT (when streamed) at
//! a 3D fix or better, EKF_STATUS_REPORT (when streamed) with a good absolute
//! horizontal position and not in constant-position mode.
//!
//! The origin of the local NED frame is the autopilot's EKF origin
//! (GPS_GLOBAL_ORIGIN, which ArduPilot sends only once it has one — it is also the
//! origin of SET_POSITION_TARGET_LOCAL_NED). An autopilot that never sends it (the
//! SITL bridge today) gets a fallback after [`ORIGIN_WAIT_S`] of valid positions:
//! HOME_POSITION carried back by its local x, y, z (the bridge's home is its local
//! origin; ArduPilot sends x = y = z = 0), else the first valid position. An EKF
//! origin that arrives later replaces a fallback.

use mavlink::dialects::ardupilotmega::{
    EkfStatusFlags, GLOBAL_POSITION_INT_DATA, GpsFixType, MavMessage,
};
use nalgebra::Vector3;
use rf_model::geo::{GeoPoint, geo_from_ned};

/// How long valid positions come without a GPS_GLOBAL_ORIGIN before a fallback
/// origin is taken, s (mission clock). ArduPilot sends GPS_GLOBAL_ORIGIN as soon as
/// it is asked once the EKF has an origin, so this only waits for the reply.
pub const ORIGIN_WAIT_S: f64 = 3.0;
/// An origin moved by more than this is a new origin (re-anchor), m.
const ORIGIN_MOVED_M: f64 = 0.05;

/// Where the origin came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OriginSource {
    /// GPS_GLOBAL_ORIGIN: the autopilot's EKF origin (LOCAL_NED's origin).
    Ekf,
    /// HOME_POSITION moved back by its local x, y, z.
    Home,
    /// The first valid GLOBAL_POSITION_INT.
    FirstValid,
}

impl OriginSource {
    pub fn describe(self) -> &'static str {
        match self {
            Self::Ekf => "the EKF origin (GPS_GLOBAL_ORIGIN)",
            Self::Home => "HOME_POSITION (no GPS_GLOBAL_ORIGIN received)",
            Self::FirstValid => {
                "the first valid position (neither GPS_GLOBAL_ORIGIN nor HOME_POSITION received)"
            }
        }
    }
}

/// The local frame's origin.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Origin {
    pub pos: GeoPoint,
    pub source: OriginSource,
}

/// Position validity and origin from the autopilot's messages.
#[derive(Debug, Clone, Default)]
pub struct NavState {
    fix: Option<GpsFixType>,
    ekf_flags: Option<EkfStatusFlags>,
    ekf_origin: Option<GeoPoint>,
    home_origin: Option<GeoPoint>,
    first_valid: Option<(GeoPoint, f64)>,
    origin: Option<Origin>,
    /// GLOBAL_POSITION_INTs not used because they were not valid.
    pub invalid_positions: u64,
}

fn geo_e7(lat: i32, lon: i32, alt_mm: i32) -> GeoPoint {
    GeoPoint::new(
        f64::from(lat) * 1e-7,
        f64::from(lon) * 1e-7,
        f64::from(alt_mm) * 1e-3,
    )
}

impl NavState {
    /// Takes in one of the autopilot's messages at mission time `now_s`; returns the
    /// origin when it was set or moved by this message.
    pub fn on_message(&mut self, msg: &MavMessage, now_s: f64) -> Option<Origin> {
        match msg {
            MavMessage::GPS_RAW_INT(g) => self.fix = Some(g.fix_type),
            MavMessage::EKF_STATUS_REPORT(e) => self.ekf_flags = Some(e.flags),
            MavMessage::GPS_GLOBAL_ORIGIN(o) if o.latitude != 0 || o.longitude != 0 => {
                let p = geo_e7(o.latitude, o.longitude, o.altitude);
                if p.lat_deg.abs() <= 90.0 && p.lon_deg.abs() <= 180.0 {
                    self.ekf_origin = Some(p);
                    return self.set_origin(Origin {
                        pos: p,
                        source: OriginSource::Ekf,
                    });
                }
            }
            MavMessage::HOME_POSITION(h) if h.latitude != 0 || h.longitude != 0 => {
                let home = geo_e7(h.latitude, h.longitude, h.altitude);
                let local = Vector3::new(f64::from(h.x), f64::from(h.y), f64::from(h.z));
                if home.lat_deg.abs() <= 90.0
                    && home.lon_deg.abs() <= 180.0
                    && local.iter().all(|v| v.is_finite())
                {
                    self.home_origin = Some(geo_from_ned(&home, &-local));
                }
            }
            MavMessage::GLOBAL_POSITION_INT(p) => {
                if self.position_valid(p) {
                    if self.first_valid.is_none() {
                        self.first_valid = Some((geo_e7(p.lat, p.lon, p.alt), now_s));
                    }
                } else {
                    self.invalid_positions += 1;
                }
            }
            _ => {}
        }
        None
    }

    /// The fallback once valid positions have come for [`ORIGIN_WAIT_S`] without an
    /// EKF origin; returns the origin when it was set now.
    pub fn poll(&mut self, now_s: f64) -> Option<Origin> {
        if self.origin.is_some() {
            return None;
        }
        let (first, since) = self.first_valid?;
        if now_s - since < ORIGIN_WAIT_S {
            return None;
        }
        let origin = match self.home_origin {
            Some(h) => Origin {
                pos: h,
                source: OriginSource::Home,
            },
            None => Origin {
                pos: first,
                source: OriginSource::FirstValid,
            },
        };
        self.set_origin(origin)
    }

    fn set_origin(&mut self, o: Origin) -> Option<Origin> {
        if let Some(cur) = self.origin {
            let moved = rf_model::geo::ned_from_geo(&cur.pos, &o.pos).norm();
            if cur.source == o.source && moved <= ORIGIN_MOVED_M {
                return None;
            }
        }
        self.origin = Some(o);
        Some(o)
    }

    /// The origin in force, if any yet.
    pub fn origin(&self) -> Option<Origin> {
        self.origin
    }

    /// Whether this GLOBAL_POSITION_INT is a real position.
    pub fn position_valid(&self, p: &GLOBAL_POSITION_INT_DATA) -> bool {
        self.why_invalid(p).is_none()
    }

    /// What makes this position unusable, if anything.
    pub fn why_invalid(&self, p: &GLOBAL_POSITION_INT_DATA) -> Option<String> {
        if let Some(f) = self.fix
            && (f as u8) < GpsFixType::GPS_FIX_TYPE_3D_FIX as u8
        {
            return Some(format!("a 3D GPS fix (GPS_RAW_INT fix_type {})", f as u8));
        }
        if let Some(e) = self.ekf_flags
            && (!e.contains(EkfStatusFlags::EKF_POS_HORIZ_ABS)
                || e.intersects(
                    EkfStatusFlags::EKF_CONST_POS_MODE | EkfStatusFlags::EKF_UNINITIALIZED,
                ))
        {
            return Some(format!(
                "an EKF position (EKF_STATUS_REPORT flags {:#06x})",
                e.bits()
            ));
        }
        if p.lat == 0 && p.lon == 0 {
            return Some("a position (GLOBAL_POSITION_INT is 0°, 0°: no EKF origin yet)".into());
        }
        if p.lat.unsigned_abs() > 900_000_000 || p.lon.unsigned_abs() > 1_800_000_000 {
            return Some(format!(
                "a position on the globe (GLOBAL_POSITION_INT lat {} lon {} degE7)",
                p.lat, p.lon
            ));
        }
        None
    }

    /// What the companion still waits for before it flies (None: nothing), given
    /// the last GLOBAL_POSITION_INT.
    pub fn waiting_for(
        &self,
        last: Option<&GLOBAL_POSITION_INT_DATA>,
        now_s: f64,
    ) -> Option<String> {
        let Some(p) = last else {
            return Some("GLOBAL_POSITION_INT from the autopilot".into());
        };
        if let Some(why) = self.why_invalid(p) {
            return Some(why);
        }
        if self.origin.is_none() {
            let left = self
                .first_valid
                .map_or(ORIGIN_WAIT_S, |(_, t)| ORIGIN_WAIT_S - (now_s - t))
                .max(0.0);
            return Some(format!(
                "the EKF origin (GPS_GLOBAL_ORIGIN; {left:.1} s before falling back to HOME_POSITION)"
            ));
        }
        None
    }

    /// The link dropped: the autopilot may have restarted.
    pub fn on_disconnect(&mut self) {
        *self = Self {
            invalid_positions: self.invalid_positions,
            ..Self::default()
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::ardupilotmega::{
        EKF_STATUS_REPORT_DATA, GPS_GLOBAL_ORIGIN_DATA, GPS_RAW_INT_DATA, HOME_POSITION_DATA,
    };

    fn gpi(lat: i32, lon: i32, alt: i32) -> MavMessage {
        MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
            lat,
            lon,
            alt,
            ..Default::default()
        })
    }

    fn gps(fix: GpsFixType) -> MavMessage {
        MavMessage::GPS_RAW_INT(GPS_RAW_INT_DATA {
            fix_type: fix,
            ..Default::default()
        })
    }

    const LAT: i32 = -353_632_620;
    const LON: i32 = 1_491_652_370;

    #[test]
    fn arducopter_zeros_are_not_a_position_and_the_ekf_origin_anchors_the_frame() {
        let mut n = NavState::default();
        // ArduCopter after boot: no fix, EKF in constant-position mode, zeros.
        n.on_message(&gps(GpsFixType::GPS_FIX_TYPE_NO_FIX), 0.0);
        n.on_message(
            &MavMessage::EKF_STATUS_REPORT(EKF_STATUS_REPORT_DATA {
                flags: EkfStatusFlags::EKF_ATTITUDE | EkfStatusFlags::EKF_CONST_POS_MODE,
                ..Default::default()
            }),
            0.0,
        );
        let zeros = GLOBAL_POSITION_INT_DATA::default();
        for i in 0..375 {
            n.on_message(&gpi(0, 0, 0), i as f64 * 0.02);
        }
        assert!(!n.position_valid(&zeros));
        assert_eq!(n.invalid_positions, 375);
        assert!(n.poll(7.5).is_none() && n.origin().is_none());
        let w = n.waiting_for(Some(&zeros), 7.5).expect("waiting");
        assert!(w.contains("3D GPS fix"), "{w}");
        // The fix comes, the EKF is still in constant-position mode.
        n.on_message(&gps(GpsFixType::GPS_FIX_TYPE_3D_FIX), 7.5);
        let w = n.waiting_for(Some(&zeros), 7.5).expect("waiting");
        assert!(w.contains("EKF position"), "{w}");
        n.on_message(
            &MavMessage::EKF_STATUS_REPORT(EKF_STATUS_REPORT_DATA {
                flags: EkfStatusFlags::EKF_ATTITUDE
                    | EkfStatusFlags::EKF_VELOCITY_HORIZ
                    | EkfStatusFlags::EKF_POS_HORIZ_ABS
                    | EkfStatusFlags::EKF_POS_HORIZ_REL,
                ..Default::default()
            }),
            7.6,
        );
        let w = n.waiting_for(Some(&zeros), 7.6).expect("waiting");
        assert!(w.contains("0°, 0°"), "{w}");
        // Valid positions, then the EKF origin a little away from the first one.
        let first = GLOBAL_POSITION_INT_DATA {
            lat: LAT,
            lon: LON,
            alt: 584_000,
            ..Default::default()
        };
        n.on_message(&MavMessage::GLOBAL_POSITION_INT(first.clone()), 7.7);
        assert!(n.position_valid(&first));
        let w = n.waiting_for(Some(&first), 7.7).expect("waiting");
        assert!(w.contains("GPS_GLOBAL_ORIGIN"), "{w}");
        let o = n
            .on_message(
                &MavMessage::GPS_GLOBAL_ORIGIN(GPS_GLOBAL_ORIGIN_DATA {
                    latitude: LAT + 90,
                    longitude: LON - 50,
                    altitude: 583_500,
                }),
                7.8,
            )
            .expect("the origin is set");
        assert_eq!(o.source, OriginSource::Ekf);
        assert!((o.pos.lat_deg - f64::from(LAT + 90) * 1e-7).abs() < 1e-12);
        assert!((o.pos.alt_m - 583.5).abs() < 1e-9);
        assert_eq!(n.waiting_for(Some(&first), 7.8), None);
        // The same origin again is no change; no fallback replaces it.
        assert!(
            n.on_message(
                &MavMessage::GPS_GLOBAL_ORIGIN(GPS_GLOBAL_ORIGIN_DATA {
                    latitude: LAT + 90,
                    longitude: LON - 50,
                    altitude: 583_500,
                }),
                8.0,
            )
            .is_none()
        );
        assert!(n.poll(20.0).is_none());
        assert_eq!(n.origin().map(|o| o.source), Some(OriginSource::Ekf));
    }

    #[test]
    fn without_an_ekf_origin_home_is_taken_after_the_wait_and_a_late_ekf_origin_wins() {
        let mut n = NavState::default();
        // The bridge: valid positions at once, HOME_POSITION with its local x, y, z.
        n.on_message(&gps(GpsFixType::GPS_FIX_TYPE_3D_FIX), 0.0);
        n.on_message(
            &MavMessage::HOME_POSITION(HOME_POSITION_DATA {
                latitude: LAT,
                longitude: LON,
                altitude: 584_000,
                x: 1.0,
                y: -2.0,
                z: 0.5,
                ..Default::default()
            }),
            0.0,
        );
        n.on_message(&gpi(LAT, LON, 584_000), 0.1);
        assert!(n.poll(0.1 + ORIGIN_WAIT_S - 0.01).is_none());
        let o = n.poll(0.1 + ORIGIN_WAIT_S).expect("fallback");
        assert_eq!(o.source, OriginSource::Home);
        // Home is at (1, −2, 0.5) from the origin: the origin is back by that.
        let home = geo_e7(LAT, LON, 584_000);
        let d = rf_model::geo::ned_from_geo(&o.pos, &home);
        assert!((d - Vector3::new(1.0, -2.0, 0.5)).norm() < 1e-6, "{d}");
        let late = n
            .on_message(
                &MavMessage::GPS_GLOBAL_ORIGIN(GPS_GLOBAL_ORIGIN_DATA {
                    latitude: LAT,
                    longitude: LON,
                    altitude: 584_000,
                }),
                10.0,
            )
            .expect("the EKF origin replaces the fallback");
        assert_eq!(late.source, OriginSource::Ekf);

        // Nothing but positions: the first valid one.
        let mut n = NavState::default();
        n.on_message(&gpi(0, 0, 0), 0.0);
        n.on_message(&gpi(LAT, LON, 584_000), 1.0);
        n.on_message(&gpi(LAT + 100, LON, 584_000), 2.0);
        let o = n.poll(1.0 + ORIGIN_WAIT_S).expect("fallback");
        assert_eq!(o.source, OriginSource::FirstValid);
        assert_eq!(o.pos, geo_e7(LAT, LON, 584_000));
    }
}
