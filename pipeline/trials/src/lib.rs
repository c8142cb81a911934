//! Grasp trials in simulation: the second half of the simulator. It turns `simulate` scenes
//! into labelled grasps and lets trained models be tested by actually grasping.
//!
//! - [`gripper`]: the floating parallel-jaw gripper. A **mapped two-pad model**: kinematic
//!   palm, two dynamic pads (rotations locked) on prismatic joints with force- and speed-limited motors,
//!   opening 0–85 mm. Its dimensions come from a URDF read with `urdf-rs`: the real Robotiq
//!   2F-85 (`shared/data/gripper/pick-place-robot/urdf/robotiq_2f_85.urdf`; forward
//!   kinematics at the open position, inner-finger STL meshes with their `scale`, mapped to
//!   pad size, opening and tip offset — the four-bar linkage itself is not simulated) or a
//!   two-pad URDF such as the reference's `anchors/gripper.urdf`, whose dimensions are the
//!   built-in default ([`gripper::GripperGeometry::reference`]).
//! - [`trial`]: one attempt with the reference's phases and constants ([`trial::Protocol`]);
//!   every trial restores the same settled snapshot ([`trial::TrialWorld`]). Three shortcuts,
//!   on by default and off in debug recordings and with [`trial::Protocol::exact`]: the
//!   free-air fast-forward (a downward shape cast skips the pre-steps and the descent until
//!   5 mm before anything, only when the scene is at rest; `Protocol::free_air_margin_m`),
//!   the skipped lift when the pads shut on nothing (`Protocol::skip_lift_when_empty`) and
//!   the rest of the lift and hold skipped once the object is out of the pads' reach for good
//!   (`Protocol::skip_rest_when_dropped`). All count the skipped steps in `steps` as the
//!   reference does; `TrialOutcome::simulated_steps` has the steps really taken. Each trial
//!   starts with the settled objects asleep (`Protocol::settled_objects_asleep`). How often
//!   each shortcut keeps the exact protocol's outcome on the scenes users label is measured
//!   by `grasp bench shortcuts` ([`bench::bench_shortcuts`]).
//! - [`label`]: the reference's Monte-Carlo sampling (w, pixel ~ N(bbox centre, σ), θ) and
//!   the `grasps` rows (`label_source = "sim_trial"`, with the `trial` details).
//! - [`catalog`]: scenes are **regenerated** from the `simulate` stage's params and index
//!   (deterministic), not stored as physics.
//! - [`execute`]: closed-loop evaluation of a `predictions` table ([`execute::execute`],
//!   the `executions` table of [`execute::EXECUTIONS`]).
//! - [`record`]: debug recording of a trial as PNG frames from an oblique camera.
//! - [`stage`]: the `label` and `execute` stage kinds.
//! - [`bench`]: trials per second for `grasp bench trials` (the reference's bench scene, or
//!   the realistic one: DEM, rocks, a tube and a YCB banana, the 2F-85), and the shortcuts'
//!   agreement with the exact protocol for `grasp bench shortcuts`.
//!
//! A pipeline:
//!
//! ```yaml
//! stages:
//!   simulate:
//!     kind: simulate
//!     params: { scenes: 500, seed: 7, physics: { gravity: mars } }
//!   label:
//!     kind: label
//!     inputs: [simulate]
//!     params:
//!       sampling: { trials_per_scene: 10, opening_m: [0.02, 0.085], pixel_sigma_frac: 0.25 }
//!       protocol: { pre_steps: 24, close_steps: 120, lift_steps: 120, hold_steps: 60,
//!                   success_min_lift_m: 0.05, shake: null }
//!       gripper: { urdf: ../shared/data/gripper/pick-place-robot/urdf/robotiq_2f_85.urdf }
//!       seed: 1
//!       record: { scenes: [0], trials: [0, 1] }     # PNG frames under debug/
//!   # manual mode: params: { manual: [ { x_px: 320, y_px: 240, theta_rad: 0.0, opening_m: 0.06 } ] }
//!   execute:
//!     kind: execute
//!     inputs: [simulate, train]        # train's predictions table
//!     params: { subset: test }       # checkpoint: best (default when present), last, all…
//! ```
//!
//! `execute` runs one prediction per scene by default: a `train` stage predicts every scene
//! at each checkpoint (`first`, `middle`, `last`, `best`), and `ExecuteParams::checkpoint`
//! keeps `best` unless another checkpoint (or `all`) is named.
//!
//! Determinism: trial t of scene s draws from `(seed, scene_id, t)` alone and every trial
//! starts from the same restored state, so the tables are byte-identical whatever the thread
//! count or shard split.

pub mod bench;
pub mod catalog;
pub mod execute;
pub mod gripper;
pub mod label;
pub mod linkage;
pub mod record;
pub mod stage;
pub mod trial;

pub use bench::{TrialsBench, bench_trials};
pub use execute::{EXECUTIONS, ExecutionRecord, execute};
pub use stage::{ExecuteStage, LabelStage};
