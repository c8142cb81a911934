//! Benchmark pairs drawn like the reference IoU benchmark (`bench_iou.py`).

use std::f64::consts::{FRAC_PI_2, PI};

use crate::rect::GraspRect;

/// `SplitMix64` (Steele, Lea & Flood 2014): a tiny, fast, well-mixed 64-bit generator.
///
/// A local generator instead of the `rand` crates keeps this crate dependency-free (it is a
/// leaf under the SQL UDFs and every other crate) and makes `bench_pairs(n, seed)` a fixed
/// stream that cannot change under a `rand` upgrade. Statistical quality far beyond what
/// drawing benchmark rectangles needs; not for anything security-related.
pub(crate) struct SplitMix64(u64);

impl SplitMix64 {
    pub(crate) fn new(seed: u64) -> Self {
        Self(seed)
    }

    pub(crate) fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `[0, 1)` with 53 random bits.
    pub(crate) fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in `[lo, hi)`.
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next_f64()
    }

    /// Normal(0, σ) by Box–Muller (one of the pair is used; speed is irrelevant here).
    fn normal(&mut self, sigma: f64) -> f64 {
        let u1 = 1.0 - self.next_f64(); // (0, 1]: ln is finite
        let u2 = self.next_f64();
        sigma * (-2.0 * u1.ln()).sqrt() * (2.0 * PI * u2).cos()
    }
}

/// `n` random overlapping rectangle pairs `(A, B)`, deterministic in `seed`, from the same
/// distribution as the reference benchmark `bench_iou.py` (a 224×224 image):
///
/// * A: centre ~ U\[40, 184\]² px, width (along the opening axis) ~ U\[10, 80\],
///   jaw ~ U\[5, 40\], θ ~ U\[−π/2, π/2);
/// * B = A perturbed: centre + N(0, 8 px) per axis, width × U\[0.7, 1.3\],
///   jaw × U\[0.7, 1.3\], θ + N(0, 0.3 rad) (wrapped, which does not change the shape).
///
/// Same distribution, not the same numbers: the reference draws with numpy's PCG64.
pub fn bench_pairs(n: usize, seed: u64) -> Vec<(GraspRect, GraspRect)> {
    let mut rng = SplitMix64::new(seed);
    (0..n)
        .map(|_| {
            let ax = rng.uniform(40.0, 184.0);
            let ay = rng.uniform(40.0, 184.0);
            let aw = rng.uniform(10.0, 80.0);
            let aj = rng.uniform(5.0, 40.0);
            let at = rng.uniform(-FRAC_PI_2, FRAC_PI_2);
            let bx = ax + rng.normal(8.0);
            let by = ay + rng.normal(8.0);
            let bw = aw * rng.uniform(0.7, 1.3);
            let bj = aj * rng.uniform(0.7, 1.3);
            let bt = at + rng.normal(0.3);
            (
                GraspRect::new(ax, ay, aw, aj, at),
                GraspRect::new(bx, by, bw, bj, bt),
            )
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splitmix_reference_values() {
        // First outputs for seed 0 from the published reference implementation.
        let mut s = SplitMix64::new(0);
        assert_eq!(s.next_u64(), 0xE220_A839_7B1D_CDAF);
        assert_eq!(s.next_u64(), 0x6E78_9E6A_A1B9_65F4);
    }

    #[test]
    fn pairs_deterministic_and_in_range() {
        let p = bench_pairs(2000, 42);
        assert_eq!(p, bench_pairs(2000, 42));
        assert_ne!(p, bench_pairs(2000, 43));
        let (mut sum_dx, mut sum_dx2) = (0.0, 0.0);
        for (a, b) in &p {
            assert!((40.0..184.0).contains(&a.x_px) && (40.0..184.0).contains(&a.y_px));
            assert!((10.0..80.0).contains(&a.width_px) && (5.0..40.0).contains(&a.jaw_px));
            assert!((-FRAC_PI_2..FRAC_PI_2).contains(&b.theta_rad));
            assert!(b.width_px >= 0.7 * a.width_px && b.width_px < 1.3 * a.width_px);
            let dx = b.x_px - a.x_px;
            sum_dx += dx;
            sum_dx2 += dx * dx;
        }
        let n = p.len() as f64;
        let sd = (sum_dx2 / n - (sum_dx / n).powi(2)).sqrt();
        assert!((sd - 8.0).abs() < 0.5, "σ of centre jitter {sd}");
        assert!((sum_dx / n).abs() < 0.6);
    }
}
