//! Roles in the swarm: who follows whom, the IFC_TG parameter encoding, and when a
//! vehicle transmits its beacon.
//!
//! The rule (docs/conventions.md, "Roles and codes"): a robot IFC_TG with tier T ≥ 3 follows IFC_(T−1)G, tier 2
//! follows the swarm leader IFC_10, tier 1 follows nobody; an explicit `--follow` /
//! `FOLL_TG` overrides it.

use rf_model::{IfcError, IfcId};

/// Why a parameter value does not name an IFC identity.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RoleError {
    /// NaN or infinite.
    #[error("{param} = {value} is not a finite number; expected tier·100 + group, e.g. 100 or 201")]
    NotFinite { param: &'static str, value: f32 },
    /// Not a whole number.
    #[error("{param} = {value} is not a whole number; expected tier·100 + group, e.g. 100 or 201")]
    NotInteger { param: &'static str, value: f32 },
    /// A whole number, but its tier/group has no code.
    #[error("{param} = {value}: {source}")]
    OutOfFamily {
        param: &'static str,
        value: f32,
        #[source]
        source: IfcError,
    },
}

/// Who `own` follows: `follow_override` when given (and not `own` itself), else the
/// rule: T ≥ 3 → (T−1).G, T = 2 → 1.0, T = 1 → nobody.
pub fn leader_of(own: IfcId, follow_override: Option<IfcId>) -> Option<IfcId> {
    if let Some(id) = follow_override {
        // Following oneself would chase one's own position; treat it as "nobody".
        return (id != own).then_some(id);
    }
    match own.tier {
        0 | 1 => None,
        2 => Some(IfcId::SWARM_LEADER),
        t => Some(IfcId {
            tier: t - 1,
            group: own.group,
        }),
    }
}

/// The IFC_TG parameter value of an identity: tier·100 + group (1.0 → 100, 2.1 → 201).
pub fn tg_param(id: IfcId) -> f32 {
    f32::from(id.tier) * 100.0 + f32::from(id.group)
}

/// The identity an IFC_TG value names; refuses NaN, fractions and values whose
/// tier/group has no code in the family.
pub fn ifc_from_tg(value: f32) -> Result<IfcId, RoleError> {
    tg_decode("IFC_TG", value)
}

/// The FOLL_TG parameter: 0 = follow by the rule (`None`), else the identity to follow.
pub fn follow_from_tg(value: f32) -> Result<Option<IfcId>, RoleError> {
    if value == 0.0 {
        return Ok(None);
    }
    tg_decode("FOLL_TG", value).map(Some)
}

/// The FOLL_TG value for an optional override (`None` → 0).
pub fn follow_tg_param(follow: Option<IfcId>) -> f32 {
    follow.map_or(0.0, tg_param)
}

fn tg_decode(param: &'static str, value: f32) -> Result<IfcId, RoleError> {
    if !value.is_finite() {
        return Err(RoleError::NotFinite { param, value });
    }
    if value.fract() != 0.0 {
        return Err(RoleError::NotInteger { param, value });
    }
    let out_of_family = |tier: u8, group: u8| RoleError::OutOfFamily {
        param,
        value,
        source: IfcError::OutOfFamily { tier, group },
    };
    if !(0.0..=25_599.0).contains(&value) {
        return Err(out_of_family(u8::MAX, u8::MAX));
    }
    let v = value as u32;
    let (tier, group) = ((v / 100) as u8, (v % 100) as u8);
    IfcId::new(tier, group).map_err(|source| RoleError::OutOfFamily {
        param,
        value,
        source,
    })?;
    Ok(IfcId { tier, group })
}

/// BCN_ENABLE: when the vehicle transmits its own IFC beacon.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BeaconMode {
    /// Never (BCN_ENABLE 0).
    Off,
    /// Always (BCN_ENABLE 1).
    On,
    /// While anyone follows this vehicle, or always for the swarm leader (tier 1)
    /// (BCN_ENABLE 2, the default).
    #[default]
    Auto,
}

impl BeaconMode {
    /// From the BCN_ENABLE parameter value (0, 1, 2).
    pub fn from_param(value: f32) -> Option<Self> {
        match value {
            0.0 => Some(Self::Off),
            1.0 => Some(Self::On),
            2.0 => Some(Self::Auto),
            _ => None,
        }
    }

    /// The BCN_ENABLE parameter value.
    pub fn param(self) -> f32 {
        match self {
            Self::Off => 0.0,
            Self::On => 1.0,
            Self::Auto => 2.0,
        }
    }
}

/// Whether the beacon should be on. `followers_heard` = how many vehicles whose
/// ATCC says they follow `own` have been heard recently.
pub fn beacon_wanted(mode: BeaconMode, own: IfcId, followers_heard: usize) -> bool {
    match mode {
        BeaconMode::Off => false,
        BeaconMode::On => true,
        BeaconMode::Auto => own.tier == 1 || followers_heard > 0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn id(t: u8, g: u8) -> IfcId {
        IfcId::new(t, g).expect("valid id")
    }

    #[test]
    fn the_tier_rule_of_the_design() {
        assert_eq!(leader_of(id(1, 0), None), None);
        assert_eq!(leader_of(id(2, 1), None), Some(id(1, 0)));
        assert_eq!(leader_of(id(2, 16), None), Some(id(1, 0)));
        assert_eq!(leader_of(id(3, 4), None), Some(id(2, 4)));
        assert_eq!(leader_of(id(9, 16), None), Some(id(8, 16)));
    }

    #[test]
    fn an_override_wins_except_oneself() {
        // Straight-follow: F2 (3.1) follows F1 (3.2)... any explicit choice is kept.
        assert_eq!(leader_of(id(3, 1), Some(id(3, 2))), Some(id(3, 2)));
        assert_eq!(leader_of(id(1, 0), Some(id(2, 1))), Some(id(2, 1)));
        assert_eq!(leader_of(id(2, 1), Some(id(2, 1))), None);
    }

    #[test]
    fn tg_encoding_round_trips_over_the_family() {
        assert_eq!(tg_param(id(1, 0)), 100.0);
        assert_eq!(tg_param(id(2, 1)), 201.0);
        assert_eq!(tg_param(id(9, 16)), 916.0);
        for t in 1..=9u8 {
            for g in 0..=16u8 {
                if let Ok(i) = IfcId::new(t, g) {
                    assert_eq!(ifc_from_tg(tg_param(i)), Ok(i));
                }
            }
        }
        assert_eq!(follow_from_tg(0.0), Ok(None));
        assert_eq!(follow_from_tg(302.0), Ok(Some(id(3, 2))));
        assert_eq!(follow_tg_param(None), 0.0);
        assert_eq!(follow_tg_param(Some(id(3, 2))), 302.0);
    }

    #[test]
    fn tg_refusals_say_why() {
        let e = ifc_from_tg(f32::NAN).unwrap_err();
        assert!(matches!(e, RoleError::NotFinite { .. }));
        assert!(e.to_string().contains("IFC_TG"), "{e}");
        let e = ifc_from_tg(201.5).unwrap_err();
        assert!(matches!(e, RoleError::NotInteger { .. }), "{e}");
        // Tier 1 has only group 0; group 17 does not exist; tier 10 neither.
        for bad in [101.0, 217.0, 200.0, 1001.0, 0.0, -100.0, 1e9] {
            let e = ifc_from_tg(bad).unwrap_err();
            assert!(matches!(e, RoleError::OutOfFamily { .. }), "{bad}: {e}");
            assert!(e.to_string().contains("has no code"), "{e}");
        }
        assert!(follow_from_tg(117.0).is_err());
    }

    #[test]
    fn beacon_on_when_followed_or_swarm_leader() {
        let gl = id(2, 3);
        assert!(!beacon_wanted(BeaconMode::Auto, gl, 0));
        assert!(beacon_wanted(BeaconMode::Auto, gl, 1));
        assert!(beacon_wanted(BeaconMode::Auto, id(1, 0), 0));
        assert!(beacon_wanted(BeaconMode::On, gl, 0));
        assert!(!beacon_wanted(BeaconMode::Off, id(1, 0), 5));
        assert_eq!(BeaconMode::from_param(2.0), Some(BeaconMode::Auto));
        assert_eq!(BeaconMode::from_param(3.0), None);
        assert_eq!(
            BeaconMode::from_param(BeaconMode::On.param()),
            Some(BeaconMode::On)
        );
    }
}
