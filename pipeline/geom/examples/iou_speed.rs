//! Single-threaded IoU throughput on the reference benchmark's pair distribution.
//!
//! `CARGO_TARGET_DIR=/tmp/target-geom cargo run --release -p grasp-geom --example iou_speed`
//!
//! Compare with `/work/shared/anchors/bench_iou.py` (Shapely 2 exact on 1,000,000 pairs,
//! skimage raster on 10,000), run in the same sitting on a quiet machine.

use std::hint::black_box;
use std::time::Instant;

use grasp_geom::{bench_pairs, iou_exact, iou_raster};

/// Median pairs/s over `reps` passes of `f` over `pairs`, plus the mean IoU.
fn time<F: Fn(&grasp_geom::GraspRect, &grasp_geom::GraspRect) -> f64>(
    pairs: &[(grasp_geom::GraspRect, grasp_geom::GraspRect)],
    reps: usize,
    f: F,
) -> (f64, f64) {
    let mut rates = Vec::with_capacity(reps);
    let mut mean = 0.0;
    for _ in 0..reps {
        let t0 = Instant::now();
        let mut sum = 0.0;
        for (a, b) in pairs {
            sum += f(black_box(a), black_box(b));
        }
        let dt = t0.elapsed().as_secs_f64();
        mean = black_box(sum) / pairs.len() as f64;
        rates.push(pairs.len() as f64 / dt);
    }
    rates.sort_by(f64::total_cmp);
    (rates[reps / 2], mean)
}

fn main() {
    let reps = 5;
    let pairs = bench_pairs(1_000_000, 0);
    let (rate, mean) = time(&pairs, reps, iou_exact);
    let gt =
        pairs.iter().filter(|(a, b)| iou_exact(a, b) > 0.25).count() as f64 / pairs.len() as f64;
    println!(
        "iou_exact: {rate:.0} pairs per s ({} pairs, median of {reps}; mean IoU {mean:.4}, frac > 0.25 {gt:.4})",
        pairs.len()
    );
    let raster = &pairs[..10_000];
    let (rate, mean) = time(raster, reps, |a, b| iou_raster(a, b, None));
    let mad = raster
        .iter()
        .map(|(a, b)| (iou_raster(a, b, None) - iou_exact(a, b)).abs())
        .sum::<f64>()
        / raster.len() as f64;
    println!(
        "iou_raster: {rate:.0} pairs per s ({} pairs, median of {reps}; mean IoU {mean:.4}, mean |raster − exact| {mad:.4})",
        raster.len()
    );
}
