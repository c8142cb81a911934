//! Small statistics for the report's figures.

/// The two-sided 95 % normal quantile.
pub const Z95: f64 = 1.959_964;

/// The Wilson score interval of `k` successes in `n` trials at normal quantile `z` (e.g.
/// [`Z95`]): `(k + z²/2 ± z·sqrt(k(n − k)/n + z²/4)) / (n + z²)`, clamped to [0, 1]. `None`
/// for `n = 0` or `k > n`. `sql/closed_loop_summary.sql` and `sql/closed_loop_baseline.sql`
/// compute the same in SQL.
pub fn wilson_interval(k: u64, n: u64, z: f64) -> Option<(f64, f64)> {
    if n == 0 || k > n {
        return None;
    }
    let (k, n) = (k as f64, n as f64);
    let z2 = z * z;
    let centre = k + z2 / 2.0;
    let half = z * (k * (n - k) / n + z2 / 4.0).sqrt();
    Some((
        ((centre - half) / (n + z2)).max(0.0),
        ((centre + half) / (n + z2)).min(1.0),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: (f64, f64), b: (f64, f64)) -> bool {
        (a.0 - b.0).abs() < 5e-4 && (a.1 - b.1).abs() < 5e-4
    }

    #[test]
    fn known_wilson_intervals() {
        // The 400-scene study's closed loop: 48 of 92 lifted.
        let i = wilson_interval(48, 92, Z95).unwrap();
        assert!(close(i, (0.4209, 0.6209)), "{i:?}");
        // Standard values (statsmodels' proportion_confint(k, n, method="wilson") agrees).
        assert!(close(wilson_interval(0, 10, Z95).unwrap(), (0.0, 0.2775)));
        assert!(close(wilson_interval(10, 10, Z95).unwrap(), (0.7225, 1.0)));
        assert!(close(wilson_interval(1, 2, Z95).unwrap(), (0.0945, 0.9055)));
        assert!(close(
            wilson_interval(81, 263, Z95).unwrap(),
            (0.2553, 0.3662)
        ));
        // The interval holds the point estimate and narrows with n.
        let (a, b) = wilson_interval(30, 100, Z95).unwrap();
        let (c, d) = wilson_interval(300, 1000, Z95).unwrap();
        assert!(a < 0.3 && 0.3 < b && c > a && d < b);
        assert_eq!(wilson_interval(0, 0, Z95), None);
        assert_eq!(wilson_interval(3, 2, Z95), None);
    }
}
