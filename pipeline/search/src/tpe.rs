//! The tree-structured Parzen estimator (Bergstra et al. 2011), as Optuna's `TPESampler`
//! does it by default (independent per parameter).
//!
//! Why not a crate: crates.io's `tpe` (0.2) is per-parameter ask/tell with a fixed γ fraction,
//! no `n_startup_trials`, no prior weight, no log or integer ranges and no notion of pruned
//! trials, and it pins `rand` 0.8 (the tree uses 0.9). Larger study frameworks there bring
//! their own study, storage and pruning, which overlap with the `trials` table and the
//! engine's resume. The estimator itself is short, so it is written here, following Optuna:
//!
//! * the finished trials (complete and pruned; failed ones are ignored) are split into a good
//!   set of the `n_below = min(⌈γ·n⌉, 25)` best (γ = 0.1, Optuna's `default_gamma`) and the
//!   rest. Complete trials rank by objective; pruned trials rank after every complete one, the
//!   ones that got further first, then by their last value;
//! * observation weights are 1, except that with more than 25 observations the older ones
//!   ramp linearly from 1/n up to 1 (Optuna's `default_weights`);
//! * numeric parameters: a mixture of truncated normals on `[low, high]` (log scale for log
//!   ranges, integers as continuous over ±½ step), one per observation plus a prior component
//!   (centre of the range, σ = the range, weight `prior_weight`), each σ the larger distance
//!   to its neighbours among the sorted centres (the prior's included) and the bounds — the
//!   outermost centres use their inner neighbour only (`consider_endpoints = False`) —
//!   clipped to `[range / min(100, 1 + n), range]` ("magic clip");
//! * categorical parameters: weighted counts plus `prior_weight` spread evenly over the
//!   choices;
//! * `n_ei_candidates` draws from the good mixture l(x); the one of largest log l(x) − log g(x)
//!   is taken (the expected-improvement criterion of the paper).

use rand::Rng;

use crate::space::{Coord, Distribution};

/// TPE settings (defaults: Optuna's).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TpeSettings {
    pub n_startup_trials: usize,
    pub n_ei_candidates: usize,
    pub prior_weight: f64,
    pub gamma: f64,
}

impl Default for TpeSettings {
    fn default() -> Self {
        TpeSettings {
            n_startup_trials: 10,
            n_ei_candidates: 24,
            prior_weight: 1.0,
            gamma: 0.1,
        }
    }
}

/// One past observation of a parameter: its coordinate and whether it is in the good set,
/// in trial order.
#[derive(Debug, Clone, Copy)]
pub struct Observation {
    pub coord: Coord,
    pub good: bool,
}

/// `min(⌈γ·n⌉, 25)`.
pub fn n_below(gamma: f64, n: usize) -> usize {
    ((gamma * n as f64).ceil() as usize).min(25)
}

/// Optuna's `default_weights`: 1 for up to 25 observations, else a ramp from 1/n to 1 over
/// the oldest n − 25 and 1 for the newest 25.
pub fn weights(n: usize) -> Vec<f64> {
    if n < 25 {
        return vec![1.0; n];
    }
    let ramp = n - 25;
    let mut w: Vec<f64> = (0..ramp)
        .map(|i| {
            if ramp == 1 {
                1.0 / n as f64
            } else {
                1.0 / n as f64 + (1.0 - 1.0 / n as f64) * i as f64 / (ramp - 1) as f64
            }
        })
        .collect();
    w.extend(std::iter::repeat_n(1.0, 25));
    w
}

/// A mixture of normals truncated to `[low, high]`.
#[derive(Debug, Clone)]
struct Mixture {
    weights: Vec<f64>,
    mus: Vec<f64>,
    sigmas: Vec<f64>,
    low: f64,
    high: f64,
}

impl Mixture {
    fn new(obs: &[f64], obs_w: &[f64], low: f64, high: f64, prior_weight: f64) -> Mixture {
        let range = high - low;
        let prior_mu = 0.5 * (low + high);
        let mut mus: Vec<f64> = obs.to_vec();
        let mut ws: Vec<f64> = obs_w.to_vec();
        mus.push(prior_mu);
        ws.push(prior_weight);
        // σ from the neighbours among the sorted centres and the bounds.
        let mut order: Vec<usize> = (0..mus.len()).collect();
        order.sort_by(|&a, &b| mus[a].total_cmp(&mus[b]));
        let sorted: Vec<f64> = order.iter().map(|&i| mus[i]).collect();
        let mut sigmas = vec![0.0; mus.len()];
        for (k, &i) in order.iter().enumerate() {
            let left = if k == 0 { low } else { sorted[k - 1] };
            let right = if k + 1 == sorted.len() {
                high
            } else {
                sorted[k + 1]
            };
            sigmas[i] = (sorted[k] - left).max(right - sorted[k]);
        }
        // Optuna's `consider_endpoints = False`: the outermost centres take the distance to
        // their inner neighbour only.
        if sorted.len() >= 2 {
            let last = sorted.len() - 1;
            sigmas[order[0]] = sorted[1] - sorted[0];
            sigmas[order[last]] = sorted[last] - sorted[last - 1];
        }
        let n = obs.len();
        let min_sigma = range / (100f64.min(1.0 + n as f64));
        for s in &mut sigmas {
            *s = s.clamp(min_sigma, range);
        }
        // The prior's σ is the range.
        let last = sigmas.len() - 1;
        sigmas[last] = range;
        let total: f64 = ws.iter().sum();
        for w in &mut ws {
            *w /= total;
        }
        Mixture {
            weights: ws,
            mus,
            sigmas,
            low,
            high,
        }
    }

    fn sample(&self, rng: &mut impl Rng) -> f64 {
        let k = pick(&self.weights, rng);
        let (mu, sigma) = (self.mus[k], self.sigmas[k]);
        // Inverse-CDF draw from the truncated normal.
        let a = norm_cdf((self.low - mu) / sigma);
        let b = norm_cdf((self.high - mu) / sigma);
        let u: f64 = rng.random_range(0.0..1.0);
        let p = (a + u * (b - a)).clamp(1e-12, 1.0 - 1e-12);
        (mu + sigma * norm_ppf(p)).clamp(self.low, self.high)
    }

    fn log_pdf(&self, x: f64) -> f64 {
        let mut terms = Vec::with_capacity(self.mus.len());
        for ((&w, &mu), &sigma) in self.weights.iter().zip(&self.mus).zip(&self.sigmas) {
            let z = norm_cdf((self.high - mu) / sigma) - norm_cdf((self.low - mu) / sigma);
            let t = (x - mu) / sigma;
            terms.push(
                w.ln()
                    - 0.5 * t * t
                    - sigma.ln()
                    - 0.5 * (2.0 * std::f64::consts::PI).ln()
                    - z.max(1e-300).ln(),
            );
        }
        log_sum_exp(&terms)
    }
}

fn log_sum_exp(xs: &[f64]) -> f64 {
    let m = xs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if m == f64::NEG_INFINITY {
        return m;
    }
    m + xs.iter().map(|x| (x - m).exp()).sum::<f64>().ln()
}

fn pick(weights: &[f64], rng: &mut impl Rng) -> usize {
    let total: f64 = weights.iter().sum();
    let mut u = rng.random_range(0.0..total);
    for (i, w) in weights.iter().enumerate() {
        if u < *w {
            return i;
        }
        u -= w;
    }
    weights.len() - 1
}

/// Φ(x) through the complementary error function of Numerical Recipes' `erfcc` (a
/// Chebyshev fit, fractional error < 1.2e-7).
pub fn norm_cdf(x: f64) -> f64 {
    0.5 * erfc(-x / std::f64::consts::SQRT_2)
}

fn erfc(x: f64) -> f64 {
    let z = x.abs();
    let t = 1.0 / (1.0 + 0.5 * z);
    let r = t
        * (-z * z - 1.265_512_23
            + t * (1.000_023_68
                + t * (0.374_091_96
                    + t * (0.096_784_18
                        + t * (-0.186_288_06
                            + t * (0.278_868_07
                                + t * (-1.135_203_98
                                    + t * (1.488_515_87
                                        + t * (-0.822_152_23 + t * 0.170_872_77)))))))))
            .exp();
    if x >= 0.0 { r } else { 2.0 - r }
}

/// Φ⁻¹(p) (Acklam's rational approximation, relative error < 1.2e-9), refined by one Newton
/// step on [`norm_cdf`].
pub fn norm_ppf(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] = [
        -5.447_609_879_822_406e1,
        1.615_858_368_580_409e2,
        -1.556_989_798_598_866e2,
        6.680_131_188_771_972e1,
        -1.328_068_155_288_572e1,
    ];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] = [
        7.784_695_709_041_462e-3,
        3.224_671_290_700_398e-1,
        2.445_134_137_142_996,
        3.754_408_661_907_416,
    ];
    let plow = 0.024_25;
    let x = if p < plow {
        let q = (-2.0 * p.ln()).sqrt();
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    } else if p <= 1.0 - plow {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    } else {
        let q = (-2.0 * (1.0 - p).ln()).sqrt();
        -(((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    let e = norm_cdf(x) - p;
    let pdf = (-0.5 * x * x).exp() / (2.0 * std::f64::consts::PI).sqrt();
    if pdf > 1e-300 { x - e / pdf } else { x }
}

/// Draws one parameter by TPE from its observations (in trial order).
pub fn suggest(
    dist: &Distribution,
    obs: &[Observation],
    settings: &TpeSettings,
    rng: &mut impl Rng,
) -> Coord {
    let w_all = weights(obs.len());
    let (mut good, mut bad) = (Vec::new(), Vec::new());
    for (o, w) in obs.iter().zip(&w_all) {
        if o.good {
            good.push((o.coord, *w));
        } else {
            bad.push((o.coord, *w));
        }
    }
    let n_cand = settings.n_ei_candidates.max(1);
    if let Some((low, high)) = dist.real_bounds() {
        let real = |v: &[(Coord, f64)]| -> (Vec<f64>, Vec<f64>) {
            v.iter()
                .filter_map(|(c, w)| match c {
                    Coord::Real(x) => Some((*x, *w)),
                    Coord::Index(_) => None,
                })
                .unzip()
        };
        let (gx, gw) = real(&good);
        let (bx, bw) = real(&bad);
        let l = Mixture::new(&gx, &gw, low, high, settings.prior_weight);
        let g = Mixture::new(&bx, &bw, low, high, settings.prior_weight);
        let mut best = (f64::NEG_INFINITY, Coord::Real(0.5 * (low + high)));
        for _ in 0..n_cand {
            let x = dist.snap(Coord::Real(l.sample(rng)));
            let Coord::Real(xv) = x else { continue };
            let score = l.log_pdf(xv) - g.log_pdf(xv);
            if score > best.0 {
                best = (score, x);
            }
        }
        best.1
    } else {
        let k = dist.n_choices();
        let probs = |v: &[(Coord, f64)]| -> Vec<f64> {
            let mut p = vec![settings.prior_weight / k as f64; k];
            for (c, w) in v {
                if let Coord::Index(i) = c
                    && *i < k
                {
                    p[*i] += w;
                }
            }
            let s: f64 = p.iter().sum();
            p.iter().map(|x| x / s).collect()
        };
        let (pl, pg) = (probs(&good), probs(&bad));
        let mut best = (f64::NEG_INFINITY, 0usize);
        for _ in 0..n_cand {
            let i = pick(&pl, rng);
            let score = pl[i].ln() - pg[i].ln();
            if score > best.0 {
                best = (score, i);
            }
        }
        Coord::Index(best.1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normal_helpers_match_tables() {
        // scipy.stats.norm.cdf(1.0) = 0.8413447460685429, norm.ppf(0.975) = 1.959963984540054
        assert!((norm_cdf(1.0) - 0.841_344_746_068_542_9).abs() < 2e-7);
        assert!((norm_ppf(0.975) - 1.959_963_984_540_054).abs() < 1e-6);
        assert!((norm_ppf(0.01) + 2.326_347_874_040_841).abs() < 1e-6);
        assert_eq!(weights(3), vec![1.0; 3]);
        let w = weights(30);
        assert_eq!(w.len(), 30);
        assert!(w[0] < w[4] && w[4] <= 1.0 && w[29] == 1.0);
        assert_eq!(n_below(0.1, 7), 1);
        assert_eq!(n_below(0.1, 1000), 25);
    }

    #[test]
    fn mixture_density_integrates_to_one() {
        let m = Mixture::new(&[0.2, 0.25, 0.9], &[1.0; 3], 0.0, 1.0, 1.0);
        let n = 20_000;
        let integral: f64 = (0..n)
            .map(|i| m.log_pdf((i as f64 + 0.5) / n as f64).exp() / n as f64)
            .sum();
        assert!((integral - 1.0).abs() < 1e-3, "{integral}");
    }
}
