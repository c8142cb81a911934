//! `cargo run --release -p grasp-train --example bench -- [train|infer|all] [batch] [size] [arch]`:
//! the figures of `grasp bench train` (ResNet-50, 224×224, batch 32 by default).

use grasp_train::bench::{bench_infer, bench_train};
use grasp_train::model::Arch;

// The allocator of the `grasp` binary, set up as its `main` does (see there), so the figures
// match it.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() {
    #[allow(unsafe_code)]
    // SAFETY: sets one of mimalloc's global options (purge delay, index 15 of v3's `mi_option_e`).
    unsafe {
        libmimalloc_sys::mi_option_set(15, -1);
    }
    let args: Vec<String> = std::env::args().collect();
    let what = args.get(1).map_or("all", String::as_str);
    let batch: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(32);
    let size: usize = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(224);
    let arch = match args.get(4).map(String::as_str) {
        Some("resnet18") => Arch::Resnet18,
        Some("resnet34") => Arch::Resnet34,
        _ => Arch::Resnet50,
    };
    if what == "train" || what == "all" {
        let f = bench_train(arch, batch, size, 2, 5).expect("train bench");
        println!(
            "train: {f}\n  steps: {:?}\n  forward / backward / update: {:?} s",
            f.all_s, f.phases_s
        );
    }
    if what == "infer" || what == "all" {
        let f = bench_infer(arch, 1, size, 3, 30).expect("infer bench");
        println!("infer batch 1 (latency {:.1} ms): {f}", f.median_s * 1e3);
        let f = bench_infer(arch, batch, size, 2, 5).expect("infer bench");
        println!("infer: {f}");
    }
}
