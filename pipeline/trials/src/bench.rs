//! `grasp bench trials`: labelled trials per second with the reference protocol, on one core
//! and on all cores, measured like `grasp-sim`'s benchmarks.
//!
//! The work timed is the reference benchmark's "attempt": restore the settled scene, sample
//! (w, pixel, θ), run every phase, test success. Scene making (drop, settle, render) is not
//! timed, as in the reference (`attempts_per_s` = attempts / time in attempts).

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use grasp_sim::bench::thread_cpu_s;
use grasp_sim::objects::{
    MeshConvert, MeshScale, ObjectModel, TubeDims, VhacdSpec, ViewFit, convert_mesh, tube_model,
};
use grasp_sim::scene::{SceneSpec, SimScene, generate_scene};
use grasp_sim::terrain::TerrainSource;

use crate::gripper::{
    Gripper, GripperDrive, GripperGeometry, GripperModel, GripperSpec, LinkageJoints,
};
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

/// What the trials run on: the scene, the objects (scene `i` drops object `i mod n`) and the
/// gripper.
#[derive(Debug, Clone)]
pub struct BenchSetup {
    pub spec: SceneSpec,
    /// Resolves the ground's relative paths.
    pub base_dir: PathBuf,
    pub objects: Vec<Arc<ObjectModel>>,
    pub gripper: Gripper,
    /// Name in the report line.
    pub name: &'static str,
}

/// The gripper of a realistic bench setup.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BenchGripper {
    /// The reference's two-box gripper (the anchor's).
    Box,
    /// The Robotiq 2F-85 URDF mapped to two pads.
    RobotiqPads,
    /// The Robotiq 2F-85 URDF's own linkage, its loops pinned by impulse joints.
    RobotiqArticulated,
    /// The Robotiq 2F-85 URDF's own linkage as one reduced-coordinate multibody.
    RobotiqMultibody,
}

impl BenchSetup {
    /// The reference benchmark's scene: plain plane, the reference tube and camera, a fixed
    /// 480-step settle, the reference's two-box gripper.
    pub fn reference() -> BenchSetup {
        BenchSetup {
            spec: SceneSpec::reference(),
            base_dir: PathBuf::from("."),
            objects: vec![Arc::new(tube_model("tube_ref", &TubeDims::default()))],
            gripper: GripperGeometry::reference().into(),
            name: "reference",
        }
    }

    /// The scenes users label (the quickstart's `sim` stage): the `HiRISE` DTM crop of
    /// `data_dir` at the scale-model settings (cell 0.01 m, heights × 0.25), 6 rocks, a low
    /// sun; the reference tube and the YCB banana (V-HACD parts) in turn; the Robotiq 2F-85
    /// (mapped to two pads, or articulated) or the reference's box gripper.
    pub fn realistic(data_dir: &Path, gripper: BenchGripper) -> Result<BenchSetup, BenchError> {
        let err = |message: String| BenchError::Scene { index: 0, message };
        let spec: SceneSpec = serde_json::from_value(serde_json::json!({
            "ground": { "type": "dem", "path": "terrain/mars_hirise/examples/data/mars_dtm.npy",
                        "metres_per_px": 1.01, "cell_m": 0.01, "vertical_scale": 0.25 },
            "rocks": { "count": 6, "radius_m": [0.004, 0.02] },
            "lighting": { "sun_elevation_deg": [10, 35] },
        }))
        .map_err(|e| err(e.to_string()))?;
        let view = ViewFit {
            intrinsics: spec.camera.intrinsics.intrinsics(),
            height_m: spec.camera.height_m,
        };
        let banana = convert_mesh(
            "ycb_banana",
            &data_dir.join(
                "ycb/pybullet_object_models/ycb_objects/YcbBanana/textured_simple_reoriented.obj",
            ),
            &MeshConvert {
                scale: MeshScale::Factor(1.0),
                view,
                mass_kg: None,
                density_kg_m3: 600.0,
                vhacd: VhacdSpec::default(),
            },
        )
        .map_err(|e| err(e.to_string()))?;
        let urdf =
            GripperSpec::Urdf(data_dir.join("gripper/pick-place-robot/urdf/robotiq_2f_85.urdf"));
        let (gripper_built, name) = match gripper {
            BenchGripper::Box => (
                GripperGeometry::reference().into(),
                "realistic (DEM, 6 rocks, tube + banana, box gripper)",
            ),
            BenchGripper::RobotiqPads => (
                urdf.build(Path::new("."), GripperModel::Pads)
                    .map_err(|e| err(e.to_string()))?,
                "realistic (DEM, 6 rocks, tube + banana, 2F-85 as pads)",
            ),
            BenchGripper::RobotiqArticulated => (
                urdf.build(Path::new("."), GripperModel::Articulated)
                    .map_err(|e| err(e.to_string()))?,
                "realistic (DEM, 6 rocks, tube + banana, 2F-85 articulated)",
            ),
            BenchGripper::RobotiqMultibody => (
                Gripper {
                    linkage_joints: LinkageJoints::Multibody,
                    ..urdf
                        .build(Path::new("."), GripperModel::Articulated)
                        .map_err(|e| err(e.to_string()))?
                },
                "realistic (DEM, 6 rocks, tube + banana, 2F-85 articulated multibody)",
            ),
        };
        Ok(BenchSetup {
            spec,
            base_dir: data_dir.to_owned(),
            objects: vec![
                Arc::new(tube_model("tube_ref", &TubeDims::default())),
                Arc::new(banana.model),
            ],
            gripper: gripper_built,
            name,
        })
    }
}

/// Prepared scenes: settled, rendered, gripper added. Scenes that do not settle in view are
/// passed over (their index is not reused), as `simulate` passes them over.
fn scenes(setup: &BenchSetup, n: usize) -> Result<Vec<(SimScene, TrialWorld)>, BenchError> {
    Ok(settled_scenes(setup, n)?
        .into_par_iter()
        .map(|s| {
            let tw = TrialWorld::new(&s.snapshot, &setup.gripper, GripperDrive::default());
            (s, tw)
        })
        .collect())
}

/// The settled scenes alone (see [`scenes`]).
fn settled_scenes(setup: &BenchSetup, n: usize) -> Result<Vec<SimScene>, BenchError> {
    let terrain = TerrainSource::load(&setup.spec.ground, &setup.base_dir).map_err(|e| {
        BenchError::Scene {
            index: 0,
            message: e.to_string(),
        }
    })?;
    let made: Vec<SimScene> = (0..(n as u64) * 2)
        .into_par_iter()
        .filter_map(|i| {
            let object = &setup.objects[i as usize % setup.objects.len()];
            generate_scene(&setup.spec, &terrain, object, 11, i).ok()
        })
        .collect();
    if made.len() < n {
        return Err(BenchError::Scene {
            index: made.len() as u64,
            message: format!(
                "only {} of {} bench scenes settled in view",
                made.len(),
                n * 2
            ),
        });
    }
    Ok(made.into_iter().take(n).collect())
}

/// Every (scene, trial) pair: `trials_per_scene` trials on each of `scenes` scenes.
fn trial_list(scenes: usize, trials_per_scene: u32) -> Vec<(usize, u32)> {
    (0..scenes)
        .flat_map(|s| (0..trials_per_scene).map(move |t| (s, t)))
        .collect()
}

/// One random trial on a prepared scene: (success, protocol steps, simulated steps).
fn one(scene: &SimScene, tw: &TrialWorld, t: u32, protocol: &Protocol) -> (bool, u32, u32) {
    let sampling = Sampling::default();
    let Some(bbox) = mask_bbox(&scene.frame, 1) else {
        return (false, 0, 0);
    };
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
    bench_trials_with(
        &BenchSetup::reference(),
        scenes_n,
        trials_per_scene,
        &Protocol::default(),
    )
}

/// [`bench_trials`] with another protocol (e.g. without the free-air fast-forward).
pub fn bench_trials_with(
    setup: &BenchSetup,
    scenes_n: usize,
    trials_per_scene: u32,
    protocol: &Protocol,
) -> Result<TrialsBench, BenchError> {
    let prepared = scenes(setup, scenes_n.max(1))?;
    let work = trial_list(prepared.len(), trials_per_scene);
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

/// One protocol's outcomes against the exact protocol's on the same trials.
#[derive(Debug, Clone, PartialEq)]
pub struct Agreement {
    /// Which shortcuts were on.
    pub protocol: &'static str,
    pub trials: usize,
    /// Trials whose outcome (success or failure) equals the exact protocol's.
    pub agree: usize,
    pub successes: usize,
    /// Exact failures this protocol calls successes.
    pub to_success: usize,
    /// Exact successes this protocol calls failures.
    pub to_failure: usize,
    /// Trials per second on all cores.
    pub trials_per_s: f64,
    /// Mean physics steps simulated per trial.
    pub simulated_steps_per_trial: f64,
}

impl Agreement {
    /// Trials that agree with the exact protocol, percent.
    pub fn agree_percent(&self) -> f64 {
        100.0 * self.agree as f64 / self.trials.max(1) as f64
    }
}

/// One timed run of a trial list on all threads: each trial's outcome and simulated steps.
struct Timed {
    success: Vec<bool>,
    simulated: Vec<u32>,
    secs: f64,
}

impl Timed {
    /// Runs `trial(scene, t)` (returning [`one`]'s figures) for every pair of `work`.
    fn run(work: &[(usize, u32)], trial: impl Fn(usize, u32) -> (bool, u32, u32) + Sync) -> Timed {
        let t0 = Instant::now();
        let out: Vec<(bool, u32)> = work
            .par_iter()
            .map(|&(s, t)| {
                let (ok, _, simulated) = trial(s, t);
                (ok, simulated)
            })
            .collect();
        let secs = t0.elapsed().as_secs_f64();
        let (success, simulated) = out.into_iter().unzip();
        Timed {
            success,
            simulated,
            secs,
        }
    }

    /// Trials whose outcome equals `reference`'s.
    fn agree(&self, reference: &[bool]) -> usize {
        self.success
            .iter()
            .zip(reference)
            .filter(|(o, e)| o == e)
            .count()
    }

    fn successes(&self) -> usize {
        self.success.iter().filter(|o| **o).count()
    }

    fn trials_per_s(&self) -> f64 {
        self.success.len() as f64 / self.secs
    }

    fn simulated_steps_per_trial(&self) -> f64 {
        self.simulated.iter().map(|s| f64::from(*s)).sum::<f64>()
            / self.simulated.len().max(1) as f64
    }
}

/// Runs the same random trials (`trials_per_scene` on each of `scenes_n` scenes of `setup`)
/// with the exact protocol (every step simulated) and with each decided-outcome shortcut of
/// `base` on its own and all together, and counts how often each agrees with the exact
/// outcome. The first row is the exact protocol itself; three controls follow it: one more
/// still step before the descent and a start 0.1 mm higher, which should change nothing
/// physically (the noise floor of the comparison: how far a trial's outcome hangs on
/// perturbations that small), and the objects starting awake instead of as `base` has them.
pub fn bench_shortcuts(
    setup: &BenchSetup,
    scenes_n: usize,
    trials_per_scene: u32,
    base: &Protocol,
) -> Result<Vec<Agreement>, BenchError> {
    let prepared = scenes(setup, scenes_n.max(1))?;
    let work = trial_list(prepared.len(), trials_per_scene);
    let exact = base.exact();
    let variants: [(&'static str, Protocol); 8] = [
        ("exact", exact),
        // Controls: how much outcomes move when nothing that should matter changes (one more
        // still step before the descent), and how much the objects' starting state matters.
        (
            "exact, 1 more pre-step",
            Protocol {
                pre_steps: exact.pre_steps + 1,
                ..exact
            },
        ),
        (
            "exact, 0.1 mm higher",
            Protocol {
                approach_tip_height_m: exact.approach_tip_height_m + 1e-4,
                ..exact
            },
        ),
        (
            "exact, objects awake",
            Protocol {
                settled_objects_asleep: !exact.settled_objects_asleep,
                ..exact
            },
        ),
        (
            "free-air fast-forward",
            Protocol {
                free_air_margin_m: base.free_air_margin_m,
                ..exact
            },
        ),
        (
            "shut on nothing",
            Protocol {
                skip_lift_when_empty: base.skip_lift_when_empty,
                ..exact
            },
        ),
        (
            "dropped, at rest",
            Protocol {
                skip_rest_when_dropped: base.skip_rest_when_dropped,
                ..exact
            },
        ),
        ("all (the default)", *base),
    ];
    let mut reference: Vec<bool> = Vec::new();
    let mut rows = Vec::new();
    for (name, protocol) in variants {
        let run = Timed::run(&work, |s, t| {
            let (scene, tw) = &prepared[s];
            one(scene, tw, t, &protocol)
        });
        if reference.is_empty() {
            reference.clone_from(&run.success);
        }
        let count = |f: fn(bool, bool) -> bool| {
            run.success
                .iter()
                .zip(&reference)
                .filter(|(o, e)| f(**o, **e))
                .count()
        };
        rows.push(Agreement {
            protocol: name,
            trials: run.success.len(),
            agree: run.agree(&reference),
            successes: run.successes(),
            to_success: count(|o, e| o && !e),
            to_failure: count(|o, e| !o && e),
            trials_per_s: run.trials_per_s(),
            simulated_steps_per_trial: run.simulated_steps_per_trial(),
        });
    }
    Ok(rows)
}

/// One gripper model's outcomes against the first model's exact outcomes on the same trials.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelAgreement {
    /// Gripper and protocol.
    pub name: String,
    pub trials: usize,
    /// Trials whose outcome equals the first row's (the first gripper, exact protocol).
    pub agree: usize,
    /// Trials whose outcome equals this gripper's own exact protocol's (the shortcuts'
    /// agreement with the model in use).
    pub agree_own_exact: usize,
    pub successes: usize,
    pub trials_per_s: f64,
    pub simulated_steps_per_trial: f64,
}

impl ModelAgreement {
    pub fn agree_percent(&self) -> f64 {
        100.0 * self.agree as f64 / self.trials.max(1) as f64
    }
    pub fn agree_own_exact_percent(&self) -> f64 {
        100.0 * self.agree_own_exact as f64 / self.trials.max(1) as f64
    }
}

/// The substep counts `bench_models` tries for the articulated multibody beside its default
/// ([`crate::trial::MULTIBODY_SUBSTEPS`], 4).
/// For the impulse-joint linkage (the default) 25 and 10 were measured and rejected (10: −11 %
/// successes).
const SUBSTEP_VARIANTS: [u32; 2] = [10, 2];

/// Runs the same random trials (`trials_per_scene` on each of `scenes_n` scenes of `setup`;
/// its own gripper is not used) with each of `grippers`, each with the exact protocol and
/// with `base` (the shortcuts), and counts agreements: with the first gripper's exact
/// outcomes (which model changes outcomes, and how many) and with the gripper's own exact
/// outcomes (whether the shortcuts keep that model's outcomes). A control row (the first
/// gripper, exact, starting 0.1 mm higher) gives the comparison's noise floor.
pub fn bench_models(
    setup: &BenchSetup,
    grippers: &[(&str, Gripper)],
    scenes_n: usize,
    trials_per_scene: u32,
    base: &Protocol,
) -> Result<Vec<ModelAgreement>, BenchError> {
    let settled = settled_scenes(setup, scenes_n.max(1))?;
    let work = trial_list(settled.len(), trials_per_scene);
    let exact = base.exact();
    let control = Protocol {
        approach_tip_height_m: exact.approach_tip_height_m + 1e-4,
        ..exact
    };
    let mut first: Vec<bool> = Vec::new();
    let mut rows = Vec::new();
    for (gi, (gname, gripper)) in grippers.iter().enumerate() {
        let worlds: Vec<TrialWorld> = settled
            .par_iter()
            .map(|s| TrialWorld::new(&s.snapshot, gripper, GripperDrive::default()))
            .collect();
        let mut own: Vec<bool> = Vec::new();
        let mut variants = vec![("exact".to_owned(), exact), ("shortcuts".to_owned(), *base)];
        if gi == 0 {
            variants.insert(1, ("exact, 0.1 mm higher".to_owned(), control));
        }
        // Other substep counts for the multibody: what they change in outcomes and speed.
        if gripper.linkage.is_some() && gripper.linkage_joints == LinkageJoints::Multibody {
            for k in SUBSTEP_VARIANTS {
                variants.push((
                    format!("exact, {k} substeps"),
                    Protocol {
                        substeps: Some(k),
                        ..exact
                    },
                ));
                variants.push((
                    format!("shortcuts, {k} substeps"),
                    Protocol {
                        substeps: Some(k),
                        ..*base
                    },
                ));
            }
        }
        for (pname, protocol) in variants {
            let run = Timed::run(&work, |s, t| one(&settled[s], &worlds[s], t, &protocol));
            if first.is_empty() {
                first.clone_from(&run.success);
            }
            if own.is_empty() {
                own.clone_from(&run.success);
            }
            rows.push(ModelAgreement {
                name: format!("{gname}, {pname}"),
                trials: run.success.len(),
                agree: run.agree(&first),
                agree_own_exact: run.agree(&own),
                successes: run.successes(),
                trials_per_s: run.trials_per_s(),
                simulated_steps_per_trial: run.simulated_steps_per_trial(),
            });
        }
    }
    Ok(rows)
}
