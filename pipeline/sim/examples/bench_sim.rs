//! Prints the render and scene benchmarks (run with `--release`):
//! `cargo run --release -p grasp-sim --example bench_sim -- [frames] [scenes]`.

use grasp_sim::bench::{BenchScene, bench_render, bench_scene, bench_scene_spec};

fn main() {
    let mut args = std::env::args().skip(1);
    let frames: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(200);
    let scenes: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(40);
    // Optional: solver iterations to compare with the default 50.
    if let Some(iters) = args.next().and_then(|a| a.parse::<u32>().ok()) {
        for which in [BenchScene::Reference, BenchScene::Default] {
            let mut spec = which.spec();
            spec.physics.solver_iterations = iters;
            let s = bench_scene_spec(scenes, &spec);
            println!(
                "scene  {which:?} with {iters} solver iterations: {:.1} scenes/s on 1 core ({:.1} per CPU-s)",
                s.one_core_per_s,
                s.one_core_per_cpu_s.unwrap_or(f64::NAN)
            );
        }
    }
    for which in [
        BenchScene::Reference,
        BenchScene::ReferenceUnshadowed,
        BenchScene::Default,
    ] {
        let r = bench_render(frames, which);
        println!(
            "render {which:?}: {:.1} frames/s on 1 core ({:.1} per CPU-s), {:.1} frames/s on {} threads ({} frames)",
            r.one_core_per_s,
            r.one_core_per_cpu_s.unwrap_or(f64::NAN),
            r.all_cores_per_s,
            r.threads,
            r.items
        );
        let s = bench_scene(scenes, which);
        println!(
            "scene  {which:?}: {:.1} scenes/s on 1 core ({:.1} per CPU-s), {:.1} scenes/s on {} threads ({} scenes)",
            s.one_core_per_s,
            s.one_core_per_cpu_s.unwrap_or(f64::NAN),
            s.all_cores_per_s,
            s.threads,
            s.items
        );
    }
}
