//! Single-thread augmentation throughput: a 1024×1024 Jacquard-like view → 224×224 RGB-D
//! sample with labels, with and without anti-aliasing.
//!
//! ```text
//! CARGO_TARGET_DIR=/tmp/target-augment cargo run --release -p grasp-augment --example bench_augment [N]
//! ```

use grasp_augment::{AugmentConfig, bench_augment};

fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(300);
    let cpu = |r: Option<f64>| r.map_or_else(|| "n/a".to_owned(), |v| format!("{v:.0}"));
    println!("samples/s on one thread, wall (per CPU-second of the thread); n = {n}");
    for antialias in [true, false] {
        let cfg = AugmentConfig {
            antialias,
            ..AugmentConfig::default()
        };
        let r = bench_augment(n, &cfg);
        println!(
            "antialias={antialias:<5}  decoded view → sample {:.0} ({})  |  scene rows → sample (PNG + depth decode) {:.1} ({})  |  stage copy (augment + PNG encode) {:.0} ({})",
            r.decoded_per_s,
            cpu(r.decoded_per_cpu_s),
            r.from_records_per_s,
            cpu(r.from_records_per_cpu_s),
            r.stage_copy_per_s,
            cpu(r.stage_copy_per_cpu_s),
        );
    }
}
