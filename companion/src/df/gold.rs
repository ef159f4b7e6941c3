//! Every code of the IFC Gold family at every code phase at once, on every channel:
//! the fast m-sequence transform (Cohn & Lempel, "On fast M-sequence transforms",
//! IEEE Trans. IT 23(1), 1977) applied to the Gold structure.
//!
//! Input: per channel, a block of K samples at `s` (integer) samples per chip. Code c
//! at sample phase j (chips j/s, as `identify::CodeCorrelator` counts them) puts chip
//! ⌊(n + j)/s⌋ mod 127 on sample n. Writing j = s·l + q (q < s), sample n sees chip
//! ⌊(n + q)/s⌋ + l, so with the *chip sums* `A_q(m) = Σ_{n : ⌊(n+q)/s⌋ ≡ m} x(n)` the
//! correlation is the chip-rate circular correlation `Σ_m A_q(m)·c(m + l)`, exact for
//! any K (a block that is not a whole number of periods included).
//!
//! An m-sequence v is a linear function of its own 7-chip window: chip v(m + t) is
//! `σ_t·(−1)^⟨b_t, w(m)⟩` with w(m) the window at m (as a 7-bit number). Scattering
//! z(m) to position w(m) of a 128-point vector and taking its Walsh–Hadamard transform
//! gives `Σ_m z(m)·v(m + t)` for all 127 lags t at once, at entry b_t. A Gold code is
//! `u(n)·v(n + d)`: for lag l, z_l(m) = A(m)·u(m + l) and one transform gives every
//! Gold code of the family at that lag. So 129 transforms per sub-chip offset q give
//! all 129 codes × 127 lags, with 7·128 additions each instead of 127·127
//! multiply-adds.
//!
//! The channels ride along in the transform's lanes (re and im of every channel), and
//! what comes out is, per code and phase, the energy `Σ_channels |corr|²`: on whitened
//! channels that is the detection statistic of `coded`.

use super::DfError;
use rf_model::ifc::{CODE_LEN, FAMILY_SIZE, gold_code};

/// Transform length: 2⁷.
const WHT_LEN: usize = 128;

/// How an m-sequence maps onto the Walsh–Hadamard transform.
#[derive(Debug, Clone)]
struct MSeqTables {
    /// Input position of chip-time m: its 7-chip window as a number.
    pos: [u8; CODE_LEN],
    /// Output entry holding lag t.
    out: [u8; CODE_LEN],
}

impl MSeqTables {
    /// Tables of the ±1 m-sequence `chips`, or `None` when it is not one.
    fn new(chips: &[i8]) -> Option<Self> {
        let bit = |n: usize| u32::from(chips[n % CODE_LEN] < 0);
        let mut pos = [0u8; CODE_LEN];
        let mut seen = [false; WHT_LEN];
        for (m, p) in pos.iter_mut().enumerate() {
            let w = (0..7).fold(0u32, |acc, i| acc | (bit(m + i) << i)) as usize;
            if seen[w] {
                return None;
            }
            seen[w] = true;
            *p = w as u8;
        }
        let mut out = [0u8; CODE_LEN];
        for (t, o) in out.iter_mut().enumerate() {
            // The linear functional of the window that yields chip m + t (with +1 ↔ bit
            // 0, so no sign: the windows of an m-sequence are its linear state).
            let b = (0..WHT_LEN).find(|&b| {
                (0..CODE_LEN)
                    .all(|m| ((b as u32 & u32::from(pos[m])).count_ones() & 1) == bit(m + t))
            })?;
            *o = b as u8;
        }
        Some(Self { pos, out })
    }
}

/// The best phase of one code.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CodePeak {
    /// `Σ_channels |Σₙ x(n)·c(n + j)|²` at the best phase.
    pub energy: f64,
    /// The best phase, samples (chips × samples per chip), in [0, 127·s).
    pub phase_samples: usize,
}

/// Lanes per transform row: the re and im parts of 16 channels.
pub const LANES: usize = 32;
type Row = [f32; LANES];

/// All-codes, all-phases correlator for blocks at an integer number of samples per chip.
#[derive(Debug, Clone)]
pub struct GoldBank {
    s: usize,
    u: MSeqTables,
    v: MSeqTables,
    /// u's chips as ±1, twice over (index m + l without a modulo).
    u_chips: [f32; 2 * CODE_LEN],
    /// Gold code 2 + k is ±u(n)·v(n + delay[k]).
    delay: [u8; CODE_LEN],
    /// The row of v's transform input no chip-time maps to (it must stay zero).
    v_unused: usize,
    u_unused: usize,
    /// The transform's work area.
    work: Vec<Row>,
    /// Row energies of the transform's output, summed over lane blocks.
    energy: [f32; WHT_LEN],
    peaks: Vec<CodePeak>,
}

impl GoldBank {
    /// A bank for `samples_per_chip` (an integer ≥ 1).
    pub fn new(samples_per_chip: usize) -> Result<Self, DfError> {
        let broken = |what: &str| DfError::Geometry {
            operation: "code-aided acquisition",
            needed: "the Gold family of rf_model::ifc",
            reason: what.to_string(),
        };
        if samples_per_chip == 0 {
            return Err(DfError::Config {
                name: "samples_per_chip",
                value: "0".into(),
                expected: "an integer >= 1 for code-aided direction finding",
            });
        }
        let code = |i| gold_code(i).ok_or_else(|| broken("a family index has no code"));
        let (uc, vc) = (code(0)?, code(1)?);
        let u = MSeqTables::new(&uc).ok_or_else(|| broken("code 0 is not an m-sequence"))?;
        let v = MSeqTables::new(&vc).ok_or_else(|| broken("code 1 is not an m-sequence"))?;
        let mut delay = [0u8; CODE_LEN];
        for (k, d) in delay.iter_mut().enumerate() {
            let c = code(2 + k)?;
            let found = (0..CODE_LEN).find(|&dl| {
                let p = |n: usize| i32::from(uc[n]) * i32::from(vc[(n + dl) % CODE_LEN]);
                let first = p(0) * i32::from(c[0]);
                (0..CODE_LEN).all(|n| p(n) * i32::from(c[n]) == first)
            });
            *d = found.ok_or_else(|| broken("a code is not u times a delayed v"))? as u8;
        }
        let mut u_chips = [0f32; 2 * CODE_LEN];
        for (i, o) in u_chips.iter_mut().enumerate() {
            *o = f32::from(uc[i % CODE_LEN]);
        }
        let unused = |t: &MSeqTables| {
            (0..WHT_LEN)
                .find(|r| !t.pos.iter().any(|&p| p as usize == *r))
                .expect("127 chip-times fill 127 of 128 rows")
        };
        Ok(Self {
            s: samples_per_chip,
            v_unused: unused(&v),
            u_unused: unused(&u),
            u,
            v,
            u_chips,
            delay,
            work: vec![[0.0; LANES]; WHT_LEN],
            energy: [0.0; WHT_LEN],
            peaks: vec![
                CodePeak {
                    energy: 0.0,
                    phase_samples: 0
                };
                FAMILY_SIZE
            ],
        })
    }

    /// Samples per chip.
    pub fn samples_per_chip(&self) -> usize {
        self.s
    }

    /// Phases searched per code: one per sample of a period.
    pub fn num_phases(&self) -> usize {
        CODE_LEN * self.s
    }

    /// The best phase of every code (family index order) over chip sums `sums`, in
    /// blocks of [`LANES`] lanes (re and im of the channels, any order, unused lanes
    /// zero): `sums[((q·127 + m)·blocks + b)·LANES + c]` is lane c of block b of
    /// `A_q(m)`, q < samples per chip.
    pub fn search(&mut self, sums: &[f32], blocks: usize) -> &[CodePeak] {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
            {
                // SAFETY: the CPU supports AVX2 and FMA (checked just above).
                unsafe { self.search_avx2(sums, blocks) };
                return &self.peaks;
            }
        }
        self.search_impl(sums, blocks);
        &self.peaks
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn search_avx2(&mut self, sums: &[f32], blocks: usize) {
        self.search_impl(sums, blocks)
    }

    #[inline(always)]
    fn search_impl(&mut self, sums: &[f32], blocks: usize) {
        let per_q = CODE_LEN * blocks * LANES;
        assert_eq!(sums.len(), self.s * per_q, "chip sums");
        for p in self.peaks.iter_mut() {
            *p = CodePeak {
                energy: -1.0,
                phase_samples: 0,
            };
        }
        for q in 0..self.s {
            let a = &sums[q * per_q..(q + 1) * per_q];
            // Code 0 (u) and code 1 (v): the plain sums through each one's tables.
            for index in 0..2 {
                let (t, unused) = if index == 0 {
                    (&self.u, self.u_unused)
                } else {
                    (&self.v, self.v_unused)
                };
                self.energy = [0.0; WHT_LEN];
                for b in 0..blocks {
                    self.work[unused] = [0.0; LANES];
                    for m in 0..CODE_LEN {
                        let src = &a[(m * blocks + b) * LANES..(m * blocks + b + 1) * LANES];
                        self.work[t.pos[m] as usize].copy_from_slice(src);
                    }
                    wht_energy(&mut self.work, &mut self.energy);
                }
                for l in 0..CODE_LEN {
                    let e = f64::from(self.energy[t.out[l] as usize]);
                    let p = &mut self.peaks[index];
                    if e > p.energy {
                        *p = CodePeak {
                            energy: e,
                            phase_samples: l * self.s + q,
                        };
                    }
                }
            }
            // Codes 2 + k at lag l: the sums times u(m + l), through v's tables.
            for l in 0..CODE_LEN {
                self.energy = [0.0; WHT_LEN];
                for b in 0..blocks {
                    self.work[self.v_unused] = [0.0; LANES];
                    for m in 0..CODE_LEN {
                        let g = self.u_chips[m + l];
                        let src = &a[(m * blocks + b) * LANES..(m * blocks + b + 1) * LANES];
                        let row = &mut self.work[self.v.pos[m] as usize];
                        for (d, s) in row.iter_mut().zip(src) {
                            *d = g * s;
                        }
                    }
                    wht_energy(&mut self.work, &mut self.energy);
                }
                for k in 0..CODE_LEN {
                    let t = l + self.delay[k] as usize;
                    let t = if t >= CODE_LEN { t - CODE_LEN } else { t };
                    let e = f64::from(self.energy[self.v.out[t] as usize]);
                    let p = &mut self.peaks[2 + k];
                    if e > p.energy {
                        *p = CodePeak {
                            energy: e,
                            phase_samples: l * self.s + q,
                        };
                    }
                }
            }
        }
    }
}

/// Sum of a row's lanes, as 8-lane partial sums (vectorisable) then 8 scalars.
#[inline(always)]
fn hsum(r: &Row) -> f32 {
    let mut v = [0f32; 8];
    for chunk in r.chunks_exact(8) {
        for (vi, c) in v.iter_mut().zip(chunk) {
            *vi += c;
        }
    }
    v.iter().sum()
}

/// Unnormalised Walsh–Hadamard transform over the rows of `work`
/// (`Ŵ(b) = Σ_x W(x)·(−1)^popcount(b & x)`), every lane at once, adding each output
/// row's energy `Σ_lanes Ŵ(b)²` to `energy[b]` (the last pass is not stored). One
/// radix-2 pass and three radix-4 passes: 7 stages in 4 sweeps of the rows.
#[inline(always)]
fn wht_energy(work: &mut [Row], energy: &mut [f32; WHT_LEN]) {
    for i in (0..WHT_LEN).step_by(2) {
        let (a, b) = (work[i], work[i + 1]);
        for c in 0..LANES {
            work[i][c] = a[c] + b[c];
            work[i + 1][c] = a[c] - b[c];
        }
    }
    for h in [2usize, 8] {
        for base in (0..WHT_LEN).step_by(4 * h) {
            for j in base..base + h {
                let (a, b, c, d) = (work[j], work[j + h], work[j + 2 * h], work[j + 3 * h]);
                for x in 0..LANES {
                    let (s0, s1) = (a[x] + b[x], a[x] - b[x]);
                    let (s2, s3) = (c[x] + d[x], c[x] - d[x]);
                    work[j][x] = s0 + s2;
                    work[j + h][x] = s1 + s3;
                    work[j + 2 * h][x] = s0 - s2;
                    work[j + 3 * h][x] = s1 - s3;
                }
            }
        }
    }
    let h = 32;
    for j in 0..h {
        let (a, b, c, d) = (work[j], work[j + h], work[j + 2 * h], work[j + 3 * h]);
        let mut sq = [[0f32; LANES]; 4];
        for x in 0..LANES {
            let (s0, s1) = (a[x] + b[x], a[x] - b[x]);
            let (s2, s3) = (c[x] + d[x], c[x] - d[x]);
            let o = [s0 + s2, s1 + s3, s0 - s2, s1 - s3];
            for (sqi, oi) in sq.iter_mut().zip(o) {
                sqi[x] = oi * oi;
            }
        }
        for (i, sqi) in sq.iter().enumerate() {
            energy[j + i * h] += hsum(sqi);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every code at every phase against the direct sum `Σₙ x(n)·c(⌊(n + j)/s⌋)`, on
    /// random complex data of 3 channels at 2 samples per chip, K = 300 (not a whole
    /// number of periods): the same best phase and energy (to 1e-4 relative, f32).
    #[test]
    #[allow(clippy::needless_range_loop)]
    fn the_transform_matches_the_direct_correlation_for_every_code() {
        use rand::{RngExt, SeedableRng};
        let (s, k, ch) = (2usize, 300usize, 3usize);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let x: Vec<Vec<(f64, f64)>> = (0..ch)
            .map(|_| {
                (0..k)
                    .map(|_| (rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)))
                    .collect()
            })
            .collect();
        let mut sums = vec![0f32; s * CODE_LEN * LANES];
        for q in 0..s {
            for n in 0..k {
                let m = ((n + q) / s) % CODE_LEN;
                for c in 0..ch {
                    sums[(q * CODE_LEN + m) * LANES + c] += x[c][n].0 as f32;
                    sums[(q * CODE_LEN + m) * LANES + ch + c] += x[c][n].1 as f32;
                }
            }
        }
        let mut bank = GoldBank::new(s).expect("bank");
        let peaks = bank.search(&sums, 1).to_vec();
        for (index, peak) in peaks.iter().enumerate() {
            let chips = gold_code(index).expect("code");
            let energy_at = |j: usize| -> f64 {
                (0..ch)
                    .map(|c| {
                        let (mut re, mut im) = (0.0, 0.0);
                        for n in 0..k {
                            let chip = f64::from(chips[((n + j) / s) % CODE_LEN]);
                            re += x[c][n].0 * chip;
                            im += x[c][n].1 * chip;
                        }
                        re * re + im * im
                    })
                    .sum()
            };
            let (best_j, best) = (0..s * CODE_LEN)
                .map(|j| (j, energy_at(j)))
                .max_by(|a, b| a.1.total_cmp(&b.1))
                .expect("phases");
            assert!(
                (peak.energy - best).abs() < 1e-4 * best,
                "code {index}: {} vs {best}",
                peak.energy
            );
            assert!(
                peak.phase_samples == best_j
                    || (energy_at(peak.phase_samples) - best).abs() < 1e-4 * best,
                "code {index}: phase {} vs {best_j}",
                peak.phase_samples
            );
        }
    }
}
