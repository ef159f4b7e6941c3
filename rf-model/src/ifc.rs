//! The IFC (identification friend code) spreading-code family.
//!
//! Every leader's beacon is BPSK-spread by a code that names its tier T and group G
//! ("IFC_TG", written `T.G` on command lines). The family is the Gold family built from
//! the preferred pair of degree-7 m-sequences with feedback polynomials
//! x⁷ + x³ + 1 and x⁷ + x³ + x² + x + 1: 129 codes of 127 chips whose periodic
//! cross-correlation (and out-of-phase auto-correlation) takes only the values
//! {−1, −17, +15}, so |θ| ≤ 17/127 ≈ 0.134 (−17.5 dB) for any pair at any lag.
//!
//! Degree 7 keeps a code period short (127 µs at 1 Mchip/s), so a 256-snapshot frame at
//! 2 samples per chip holds one full period and the leader can be found at unknown
//! code phase within one frame, while 129 codes name more tiers and groups than a
//! swarm's radio network carries.
//!
//! Mapping (tier, group) → family index (stable; part of the over-the-air contract):
//!
//! | tier | groups | index |
//! |---|---|---|
//! | 1 (swarm leader) | 0 only | 0 |
//! | 2 ..= 9 | 1 ..= 16 | 1 + 16·(T − 2) + (G − 1) |
//!
//! Family index 0 is the first m-sequence u, 1 is the second v, and 2 + k is
//! u ⊕ (v delayed by k chips), k = 0 ..= 126.

use std::fmt;
use std::str::FromStr;

/// Code length in chips (2⁷ − 1).
pub const CODE_LEN: usize = 127;
/// Number of codes in the family (2⁷ + 1).
pub const FAMILY_SIZE: usize = CODE_LEN + 2;
/// Largest magnitude of the un-normalised periodic cross-correlation between two
/// different codes, and of the out-of-phase auto-correlation: 2^((7+1)/2) + 1.
pub const CROSS_CORRELATION_BOUND: i32 = 17;
/// Highest tier the family names.
pub const MAX_TIER: u8 = 9;
/// Groups per tier for tiers 2 ..= [`MAX_TIER`] (numbered 1 ..= `GROUPS_PER_TIER`).
pub const GROUPS_PER_TIER: u8 = 16;

/// Register taps (exponents other than 7 and 0) of the two generator polynomials.
const POLY_U_TAPS: &[usize] = &[3];
const POLY_V_TAPS: &[usize] = &[3, 2, 1];

/// A beacon identity: tier T and group G ("IFC_TG", written `T.G`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct IfcId {
    /// Level in the hierarchy: 1 = swarm leader, 2 = group leaders, 3.. = followers.
    pub tier: u8,
    /// Group number: 0 for the swarm leader, 1 ..= 16 below it.
    pub group: u8,
}

/// What is wrong with an IFC identity.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum IfcError {
    /// The text is not of the form `T.G` with two small non-negative integers.
    #[error("bad IFC `{input}`: {reason}; expected `T.G` such as `1.0` or `2.3`")]
    Parse { input: String, reason: &'static str },
    /// The tier/group pair has no code in the family.
    #[error(
        "IFC {tier}.{group} has no code: tier 1 takes only group 0 (the swarm leader), \
         tiers 2..={MAX_TIER} take groups 1..={GROUPS_PER_TIER}"
    )]
    OutOfFamily { tier: u8, group: u8 },
}

impl IfcId {
    /// The swarm leader's identity, IFC_10.
    pub const SWARM_LEADER: IfcId = IfcId { tier: 1, group: 0 };

    /// A checked identity: an error when the family has no code for it.
    pub fn new(tier: u8, group: u8) -> Result<Self, IfcError> {
        let id = IfcId { tier, group };
        id.code_index()?;
        Ok(id)
    }

    /// Index of this identity's code in the Gold family (see the module table).
    pub fn code_index(&self) -> Result<usize, IfcError> {
        let (t, g) = (self.tier, self.group);
        match (t, g) {
            (1, 0) => Ok(0),
            (2..=MAX_TIER, 1..=GROUPS_PER_TIER) => {
                Ok(1 + GROUPS_PER_TIER as usize * (t as usize - 2) + (g as usize - 1))
            }
            _ => Err(IfcError::OutOfFamily { tier: t, group: g }),
        }
    }

    /// The identity whose code has family index `index`, if any.
    pub fn from_code_index(index: usize) -> Option<Self> {
        match index {
            0 => Some(Self::SWARM_LEADER),
            i if i < FAMILY_SIZE => {
                let j = i - 1;
                let per = GROUPS_PER_TIER as usize;
                Some(IfcId {
                    tier: (2 + j / per) as u8,
                    group: (1 + j % per) as u8,
                })
            }
            _ => None,
        }
    }

    /// This identity's spreading code.
    pub fn code(&self) -> Result<IfcCode, IfcError> {
        let index = self.code_index()?;
        Ok(IfcCode {
            id: *self,
            index,
            chips: gold_code(index).expect("code_index is within the family"),
        })
    }

    /// This identity's chips (±1), [`CODE_LEN`] of them.
    pub fn chips(&self) -> Result<Vec<i8>, IfcError> {
        Ok(self.code()?.chips)
    }
}

impl fmt::Display for IfcId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}.{}", self.tier, self.group)
    }
}

impl FromStr for IfcId {
    type Err = IfcError;

    /// Parses `T.G` (e.g. `1.0`, `2.3`) and checks that the family has a code for it.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let bad = |reason| IfcError::Parse {
            input: s.to_string(),
            reason,
        };
        let text = s.trim();
        let (t, g) = text.split_once('.').ok_or_else(|| bad("no `.`"))?;
        let digits = |x: &str| !x.is_empty() && x.bytes().all(|b| b.is_ascii_digit());
        if !digits(t) {
            return Err(bad("the tier is not a non-negative integer"));
        }
        if !digits(g) {
            return Err(bad("the group is not a non-negative integer"));
        }
        let tier = t.parse::<u8>().map_err(|_| bad("the tier is above 255"))?;
        let group = g.parse::<u8>().map_err(|_| bad("the group is above 255"))?;
        IfcId::new(tier, group)
    }
}

impl serde::Serialize for IfcId {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> serde::Deserialize<'de> for IfcId {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let text = String::deserialize(d)?;
        text.parse().map_err(serde::de::Error::custom)
    }
}

/// One code of the family with the identity it names.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct IfcCode {
    /// Identity the code names.
    pub id: IfcId,
    /// Index in the Gold family.
    pub index: usize,
    /// BPSK chips, ±1 (bit 0 → +1, bit 1 → −1), [`CODE_LEN`] of them.
    pub chips: Vec<i8>,
}

impl IfcCode {
    /// The chips as `f32` (±1.0), ready to correlate against samples.
    pub fn chips_f32(&self) -> Vec<f32> {
        self.chips.iter().map(|&c| f32::from(c)).collect()
    }
}

/// One period of a maximal-length sequence as bits, from an all-ones register.
/// `taps` are the exponents between 0 and 7 of x⁷ + Σ x^t + 1, so
/// a[n+7] = a[n] ⊕ Σ a[n+t].
fn m_sequence(taps: &[usize]) -> [u8; CODE_LEN] {
    let mut a = [0u8; CODE_LEN + 7];
    a[..7].fill(1);
    for n in 0..CODE_LEN {
        let mut bit = a[n];
        for &t in taps {
            bit ^= a[n + t];
        }
        a[n + 7] = bit;
    }
    let mut out = [0u8; CODE_LEN];
    out.copy_from_slice(&a[..CODE_LEN]);
    out
}

/// The family's code number `index` as ±1 chips, or `None` past the family's end.
pub fn gold_code(index: usize) -> Option<Vec<i8>> {
    if index >= FAMILY_SIZE {
        return None;
    }
    let u = m_sequence(POLY_U_TAPS);
    let v = m_sequence(POLY_V_TAPS);
    let bits: Vec<u8> = match index {
        0 => u.to_vec(),
        1 => v.to_vec(),
        k => {
            let shift = k - 2;
            (0..CODE_LEN)
                .map(|n| u[n] ^ v[(n + shift) % CODE_LEN])
                .collect()
        }
    };
    Some(bits.iter().map(|&b| if b == 0 { 1 } else { -1 }).collect())
}

/// Periodic correlation Σₙ a[n]·b[(n + lag) mod L] of two ±1 codes of equal length L.
pub fn periodic_correlation(a: &[i8], b: &[i8], lag: usize) -> i32 {
    let len = a.len();
    a.iter()
        .enumerate()
        .map(|(n, &x)| i32::from(x) * i32::from(b[(n + lag) % len]))
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_generators_give_maximal_length_sequences() {
        // A maximal-length sequence has a two-valued auto-correlation: L at lag 0, −1
        // elsewhere; a non-primitive polynomial would fail this.
        for code in [gold_code(0).unwrap(), gold_code(1).unwrap()] {
            assert_eq!(periodic_correlation(&code, &code, 0), CODE_LEN as i32);
            for lag in 1..CODE_LEN {
                assert_eq!(periodic_correlation(&code, &code, lag), -1, "lag {lag}");
            }
        }
    }

    #[test]
    fn whole_family_cross_correlation_is_three_valued_and_bounded() {
        let codes: Vec<_> = (0..FAMILY_SIZE).map(|i| gold_code(i).unwrap()).collect();
        let mut worst = 0;
        for i in 0..FAMILY_SIZE {
            for j in i + 1..FAMILY_SIZE {
                for lag in 0..CODE_LEN {
                    let c = periodic_correlation(&codes[i], &codes[j], lag);
                    assert!(matches!(c, -17 | -1 | 15), "codes {i},{j} lag {lag}: {c}");
                    worst = worst.max(c.abs());
                }
            }
        }
        assert_eq!(worst, CROSS_CORRELATION_BOUND);
    }

    #[test]
    fn whole_family_out_of_phase_auto_correlation_is_bounded() {
        for i in 0..FAMILY_SIZE {
            let c = gold_code(i).unwrap();
            assert_eq!(periodic_correlation(&c, &c, 0), CODE_LEN as i32);
            for lag in 1..CODE_LEN {
                let r = periodic_correlation(&c, &c, lag);
                assert!(
                    r.abs() <= CROSS_CORRELATION_BOUND,
                    "code {i} lag {lag}: {r}"
                );
            }
        }
    }

    #[test]
    fn mapping_is_injective_and_covers_the_family() {
        let mut seen = [false; FAMILY_SIZE];
        for tier in 0..=255u8 {
            for group in 0..=255u8 {
                if let Ok(idx) = (IfcId { tier, group }).code_index() {
                    assert!(!seen[idx], "index {idx} named twice");
                    seen[idx] = true;
                    assert_eq!(IfcId::from_code_index(idx), Some(IfcId { tier, group }));
                }
            }
        }
        assert!(seen.iter().all(|&s| s), "every code is named");
        assert_eq!(IfcId::from_code_index(FAMILY_SIZE), None);
    }

    #[test]
    fn mapping_matches_the_documented_table() {
        assert_eq!(IfcId::SWARM_LEADER.code_index(), Ok(0));
        assert_eq!(IfcId { tier: 2, group: 1 }.code_index(), Ok(1));
        assert_eq!(IfcId { tier: 2, group: 16 }.code_index(), Ok(16));
        assert_eq!(IfcId { tier: 3, group: 1 }.code_index(), Ok(17));
        assert_eq!(IfcId { tier: 9, group: 16 }.code_index(), Ok(128));
    }

    #[test]
    fn ids_outside_the_family_are_refused_with_the_accepted_ranges() {
        for (t, g) in [(0, 0), (1, 1), (2, 0), (2, 17), (10, 1)] {
            let err = IfcId::new(t, g).unwrap_err();
            assert_eq!(err, IfcError::OutOfFamily { tier: t, group: g });
            let msg = err.to_string();
            assert!(msg.contains(&format!("{t}.{g}")) && msg.contains("groups 1..=16"));
        }
    }

    #[test]
    fn parses_and_displays_t_dot_g() {
        let id: IfcId = "2.3".parse().unwrap();
        assert_eq!(id, IfcId { tier: 2, group: 3 });
        assert_eq!(id.to_string(), "2.3");
        assert_eq!(" 1.0 ".parse::<IfcId>(), Ok(IfcId::SWARM_LEADER));
        for idx in 0..FAMILY_SIZE {
            let id = IfcId::from_code_index(idx).unwrap();
            assert_eq!(id.to_string().parse::<IfcId>(), Ok(id));
        }
    }

    #[test]
    fn bad_strings_are_refused_with_a_reason() {
        let cases = [
            ("", "no `.`"),
            ("12", "no `.`"),
            ("a.1", "tier is not"),
            ("1.", "group is not"),
            ("-1.0", "tier is not"),
            ("2.x", "group is not"),
            ("300.1", "tier is above 255"),
        ];
        for (text, reason) in cases {
            let err = text.parse::<IfcId>().unwrap_err();
            let msg = err.to_string();
            assert!(msg.contains(reason), "`{text}`: {msg}");
            assert!(msg.contains("expected `T.G`"), "`{text}`: {msg}");
        }
        assert!(matches!(
            "1.5".parse::<IfcId>(),
            Err(IfcError::OutOfFamily { tier: 1, group: 5 })
        ));
    }

    #[test]
    fn codes_are_bpsk_chips_of_the_documented_length() {
        let code = IfcId { tier: 2, group: 1 }.code().unwrap();
        assert_eq!(code.index, 1);
        assert_eq!(code.chips.len(), CODE_LEN);
        assert!(code.chips.iter().all(|&c| c == 1 || c == -1));
        assert_eq!(code.chips_f32().len(), CODE_LEN);
    }
}
