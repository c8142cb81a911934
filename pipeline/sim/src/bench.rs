//! Benchmarks for `grasp bench render` and `grasp bench scene`: frames per second (RGB +
//! depth + mask) and settled scenes per second, on one core and on all cores.

use std::sync::Arc;
use std::time::Instant;

use rayon::prelude::*;

use crate::objects::{ObjectModel, TubeDims, tube_model};
use crate::raster::{Frame, Renderer};
use crate::scene::{SceneSpec, generate_scene};
use crate::terrain::TerrainSource;

/// Throughput on one core and on all cores.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Throughput {
    /// Items per second on one core (a sequential loop), wall clock.
    pub one_core_per_s: f64,
    /// Items per CPU-second of that loop's thread (Linux `schedstat`; `None` elsewhere): the
    /// figure that other processes' load on a shared machine does not distort.
    pub one_core_per_cpu_s: Option<f64>,
    /// Items per second on all cores (one item per thread at a time).
    pub all_cores_per_s: f64,
    /// Threads used for the all-cores figure.
    pub threads: usize,
    /// Items timed in each of the two runs.
    pub items: usize,
}

/// Which scene the benchmarks use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BenchScene {
    /// Like the reference benchmark: plain plane, the reference tube and camera, a fixed
    /// 480-step settle, no rocks (shadows still drawn).
    Reference,
    /// [`BenchScene::Reference`] without shadows, like the reference's `TinyRenderer` frame
    /// (whose `getCameraImage` draws none by default).
    ReferenceUnshadowed,
    /// Our defaults: regolith, 8 rocks, D435 camera, shadows, settle until calm.
    Default,
}

impl BenchScene {
    pub fn spec(self) -> SceneSpec {
        match self {
            BenchScene::Reference => SceneSpec::reference(),
            BenchScene::ReferenceUnshadowed => {
                let mut s = SceneSpec::reference();
                s.lighting.shadow_map_px = 0;
                s
            }
            BenchScene::Default => SceneSpec::default(),
        }
    }
}

fn reference_tube() -> Arc<ObjectModel> {
    Arc::new(tube_model("tube_ref", &TubeDims::default()))
}

/// CPU time of the calling thread, seconds (Linux: the first field of `schedstat`, ns).
pub fn thread_cpu_s() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    let ns: f64 = s.split_whitespace().next()?.parse().ok()?;
    Some(ns * 1e-9)
}

fn time_both<F: Fn(usize) + Sync>(items: usize, f: F) -> Throughput {
    // Warm-up: fill buffers and lazy tables on every thread.
    (0..rayon::current_num_threads())
        .into_par_iter()
        .for_each(&f);
    let t = Instant::now();
    let cpu0 = thread_cpu_s();
    for i in 0..items {
        f(i);
    }
    let one = items as f64 / t.elapsed().as_secs_f64();
    let one_cpu = cpu0
        .zip(thread_cpu_s())
        .map(|(a, b)| items as f64 / (b - a).max(1e-9));
    let t = Instant::now();
    (0..items).into_par_iter().for_each(&f);
    let all = items as f64 / t.elapsed().as_secs_f64();
    Throughput {
        one_core_per_s: one,
        one_core_per_cpu_s: one_cpu,
        all_cores_per_s: all,
        threads: rayon::current_num_threads(),
        items,
    }
}

/// Renders `frames` 640×480 frames (RGB + depth + mask, shadows) of a settled scene.
pub fn bench_render(frames: usize, which: BenchScene) -> Throughput {
    let spec = which.spec();
    let terrain =
        TerrainSource::load(&spec.ground, std::path::Path::new(".")).expect("built-in ground");
    let scene =
        generate_scene(&spec, &terrain, &reference_tube(), 1, 0).expect("the bench scene settles");
    let instances = scene.world.render_instances();
    let (camera, lighting) = (scene.camera, scene.lighting);
    thread_local! {
        static R: std::cell::RefCell<(Renderer, Frame)> = std::cell::RefCell::new((Renderer::new(), Frame::default()));
    }
    time_both(frames, |_| {
        R.with(|r| {
            let (renderer, frame) = &mut *r.borrow_mut();
            renderer.render(&camera, &instances, &lighting, frame);
            std::hint::black_box(&frame.rgb);
        });
    })
}

/// Makes `scenes` scenes (build, drop, settle, render, snapshot) with the reference tube.
pub fn bench_scene(scenes: usize, which: BenchScene) -> Throughput {
    bench_scene_spec(scenes, &which.spec())
}

/// [`bench_scene`] for any scene spec (built-in grounds only).
pub fn bench_scene_spec(scenes: usize, spec: &SceneSpec) -> Throughput {
    let spec = spec.clone();
    let terrain =
        TerrainSource::load(&spec.ground, std::path::Path::new(".")).expect("built-in ground");
    let tube = reference_tube();
    time_both(scenes, |i| {
        let s = generate_scene(&spec, &terrain, &tube, 7, i as u64);
        std::hint::black_box(s.ok());
    })
}
