//! `grasp bench trials`: labelled trials per second with the reference protocol, on one core
//! and on all cores, measured like `grasp-sim`'s benchmarks.
//!
//! The work timed is the reference benchmark's "attempt": restore the settled scene, sample
//! (w, pixel, θ), run every phase, test success. Scene making (drop, settle, render) is not
//! timed, as in the reference (`attempts_per_s` = attempts / time in attempts).

use std::sync::Arc;
use std::time::Instant;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use grasp_sim::bench::thread_cpu_s;
use grasp_sim::objects::{TubeDims, tube_model};
use grasp_sim::scene::{SceneSpec, SimScene, generate_scene};
use grasp_sim::terrain::TerrainSource;

use crate::gripper::{GripperDrive, GripperGeometry};
use crate::label::{Sampling, image_to_world, mask_bbox, sample_grasp, trial_seed};
use crate::trial::{Protocol, TrialWorld};

/// Why the benchmark could not run.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    #[error("bench scene {index}: {message}")]
    Scene { index: u64, message: String },
}

/// The figures.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialsBench {
    /// Trials per second on one core (a sequential loop), wall clock.
    pub one_core_per_s: f64,
    /// Trials per CPU-second of that loop's thread (Linux `schedstat`), when available.
    pub one_core_per_cpu_s: Option<f64>,
    /// Trials per second on all cores (scenes spread over threads).
    pub all_cores_per_s: f64,
    pub threads: usize,
    /// Trials timed in each run.
    pub trials: usize,
    /// Random-trial success rate over the one-core run.
    pub success_rate: f64,
    /// Mean physics steps per trial (the protocol's count, as the reference counts them).
    pub steps_per_trial: f64,
    /// Mean physics steps per trial actually simulated (less the free-air fast-forward and
    /// skipped lifts, see [`Protocol::free_air_margin_m`]).
    pub simulated_steps_per_trial: f64,
    /// Simulated physics steps per second on one core.
    pub steps_per_s: f64,
}

/// Prepared scenes: settled, rendered, gripper added.
fn scenes(n: usize) -> Result<Vec<(SimScene, TrialWorld)>, BenchError> {
    let spec = SceneSpec::reference();
    let terrain = TerrainSource::load(&spec.ground, std::path::Path::new(".")).map_err(|e| {
        BenchError::Scene {
            index: 0,
            message: e.to_string(),
        }
    })?;
    let tube = Arc::new(tube_model("tube_ref", &TubeDims::default()));
    (0..n as u64)
        .into_par_iter()
        .map(|i| {
            let s =
                generate_scene(&spec, &terrain, &tube, 11, i).map_err(|e| BenchError::Scene {
                    index: i,
                    message: e.to_string(),
                })?;
            let tw = TrialWorld::new(
                &s.snapshot,
                GripperGeometry::reference(),
                GripperDrive::default(),
            );
            Ok((s, tw))
        })
        .collect()
}

/// One random trial on a prepared scene: (success, protocol steps, simulated steps).
fn one(scene: &SimScene, tw: &TrialWorld, t: u32, protocol: &Protocol) -> (bool, u32, u32) {
    let sampling = Sampling::default();
    let bbox = mask_bbox(&scene.frame, 1).expect("the bench tube is visible");
    let mut rng = ChaCha8Rng::seed_from_u64(trial_seed(5, &scene.scene_id, t));
    let g = sample_grasp(&sampling, bbox, &mut rng);
    match image_to_world(&g, &scene.camera, &scene.frame.depth_m) {
        Ok((cmd, _)) => {
            let o = tw.run(&cmd, protocol);
            (o.success, o.steps, o.simulated_steps)
        }
        Err(_) => (false, 0, 0),
    }
}

/// Runs `trials_per_scene` random trials on each of `scenes` reference scenes (Mars, plane,
/// reference tube and camera, 480-step settle), first in one thread, then on all threads of
/// the current rayon pool.
pub fn bench_trials(scenes_n: usize, trials_per_scene: u32) -> Result<TrialsBench, BenchError> {
    bench_trials_with(scenes_n, trials_per_scene, &Protocol::default())
}

/// [`bench_trials`] with another protocol (e.g. without the free-air fast-forward).
pub fn bench_trials_with(
    scenes_n: usize,
    trials_per_scene: u32,
    protocol: &Protocol,
) -> Result<TrialsBench, BenchError> {
    let prepared = scenes(scenes_n.max(1))?;
    let work: Vec<(usize, u32)> = (0..prepared.len())
        .flat_map(|s| (0..trials_per_scene).map(move |t| (s, t)))
        .collect();
    // Warm-up: one trial per thread.
    (0..rayon::current_num_threads())
        .into_par_iter()
        .for_each(|k| {
            let (s, tw) = &prepared[k % prepared.len()];
            std::hint::black_box(one(s, tw, 10_000, protocol));
        });
    let t0 = Instant::now();
    let cpu0 = thread_cpu_s();
    let (mut ok, mut steps, mut simulated) = (0usize, 0u64, 0u64);
    for &(s, t) in &work {
        let (scene, tw) = &prepared[s];
        let (good, n, m) = one(scene, tw, t, protocol);
        ok += usize::from(good);
        steps += u64::from(n);
        simulated += u64::from(m);
    }
    let wall = t0.elapsed().as_secs_f64();
    let cpu = cpu0.zip(thread_cpu_s()).map(|(a, b)| (b - a).max(1e-9));
    let t1 = Instant::now();
    work.par_iter().for_each(|&(s, t)| {
        let (scene, tw) = &prepared[s];
        std::hint::black_box(one(scene, tw, t, protocol));
    });
    let all = t1.elapsed().as_secs_f64();
    let n = work.len() as f64;
    Ok(TrialsBench {
        one_core_per_s: n / wall,
        one_core_per_cpu_s: cpu.map(|c| n / c),
        all_cores_per_s: n / all,
        threads: rayon::current_num_threads(),
        trials: work.len(),
        success_rate: ok as f64 / n,
        steps_per_trial: steps as f64 / n,
        simulated_steps_per_trial: simulated as f64 / n,
        steps_per_s: simulated as f64 / wall,
    })
}
