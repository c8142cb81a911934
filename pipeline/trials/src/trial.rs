//! One grasp trial: the reference's attempt protocol on a restored, settled world.
//!
//! Phases (every constant a field of [`Protocol`], defaults = `bench_pybullet_grasp.py`):
//! teleport the gripper above the target with the fingers open to `w` and hold `pre_steps`;
//! descend at `descend_speed_mps` until the gripper touches anything or the fingertips reach
//! `z_limit_tip_m`; close both fingers (target 0, force limit) for `close_steps`; lift at
//! `lift_speed_mps` for `lift_steps`; hold `hold_steps` (optionally shaking); success = the
//! object's centre of mass rose at least `success_min_lift_m` above its settled height and it
//! touches both pads.
//!
//! Heights are measured from the ground under the target (the terrain height at its x, y), so
//! on the reference's plane at z = 0 they are the reference's absolute heights.

use rapier3d::prelude::RigidBodyHandle;
use serde::{Deserialize, Serialize};

use grasp_sim::SimWorld;
use grasp_sim::math::Vec3;

use crate::gripper::{Gripper, GripperBodies, GripperDrive};

/// The attempt protocol. Defaults are the reference's constants.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Protocol {
    /// Fingertip height above the ground at the start of the descent, m (default 0.15,
    /// `APPROACH_TIP_Z`).
    #[serde(default = "d_approach")]
    pub approach_tip_height_m: f64,
    /// Steps holding the approach pose with the fingers opened (default 24, `PRE_STEPS`).
    #[serde(default = "d_pre")]
    pub pre_steps: u32,
    /// Descent speed, m/s (default 0.2, `DESCEND_SPEED`).
    #[serde(default = "d_speed")]
    pub descend_speed_mps: f64,
    /// The descent stops when the fingertips' target height reaches this, m (default 0.003,
    /// `Z_LIMIT_TIP`).
    #[serde(default = "d_zlimit")]
    pub z_limit_tip_m: f64,
    /// Which fingertips `z_limit_tip_m` holds for: `closing` (default: the lowest the
    /// fingertips reach as the fingers close, so the descent stops that much higher) or
    /// `open` (the reference's: the fingertips as they are during the descent). The same for
    /// level pads; for the articulated 2F-85, whose pads swing about 11 mm down as they close,
    /// `open` drives the closing fingertips into the ground under any grasp that descends to
    /// the limit, in PyBullet as here. Measured on 2,048 random reference trials replayed in
    /// PyBullet driving the same URDF, each engine under the same rule
    /// (`examples/agreement_export_robotiq.rs`, `benches/replay_pybullet_robotiq.py`): with
    /// `open` PyBullet lifts 10.6 % and the articulated model 14.7 %, agreeing on 93.1 %; with
    /// `closing` 22.8 % and 23.0 %, agreeing on 95.6 %. `closing` is also how a controller
    /// that knows its gripper's kinematics would set the limit.
    #[serde(default)]
    pub z_limit_tips: ZLimitTips,
    /// Steps closing the fingers (default 120, `CLOSE_STEPS`).
    #[serde(default = "d_close")]
    pub close_steps: u32,
    /// Lift speed, m/s (default 0.2, `LIFT_SPEED`).
    #[serde(default = "d_speed")]
    pub lift_speed_mps: f64,
    /// Lift steps (default 120, `LIFT_STEPS`: +0.1 m).
    #[serde(default = "d_lift")]
    pub lift_steps: u32,
    /// Steps holding at the top (default 60, `HOLD_STEPS`).
    #[serde(default = "d_hold")]
    pub hold_steps: u32,
    /// Shake during the hold: `null` (default, the reference does not shake).
    #[serde(default)]
    pub shake: Option<Shake>,
    /// Least rise of the object's centre of mass for a success, m (default 0.05,
    /// `SUCCESS_MIN_LIFT`).
    #[serde(default = "d_min_lift")]
    pub success_min_lift_m: f64,
    /// A contact point counts when its distance is at most this, m (default 0.002: every point of rapier's
    /// manifolds, whose prediction distance is 0.002 m at `length_unit` 0.1; Bullet's
    /// `getContactPoints` likewise reports points up to its breaking threshold).
    #[serde(default = "d_tol")]
    pub contact_tolerance_m: f64,
    /// How the world's `solver_iterations` (50, the reference's) run during a trial: `pgs`
    /// as Bullet runs them with `numSubSteps = 0`, all as Gauss–Seidel iterations of one step
    /// (rapier: 1 substep × N internal PGS iterations); `substeps` as the settle runs them (N
    /// rapier TGS substeps, each one PGS iteration); `auto` (default) `pgs` for the pads and
    /// `substeps` for the articulated gripper, whose 7 g inner fingers, driven through a
    /// chain of joints and pins, pass through a lying tube under one step's Gauss–Seidel
    /// sweeps (the joint impulses do not converge) and hold it with substeps.
    #[serde(default)]
    pub solver_mode: SolverMode,
    /// TGS substeps per step when the solver runs `substeps` (so for the articulated gripper
    /// by default): `null` (default) the world's `solver_iterations` (50) of one PGS iteration
    /// each, or [`MULTIBODY_SUBSTEPS`] for the articulated gripper as a multibody; a count k runs ⌈`solver_iterations` / k⌉ PGS iterations in each of k substeps, which
    /// is cheaper per step (`grasp bench models` measures what it changes: 25 and 10 substeps
    /// agree with 50 on 98 % of the realistic trials but lose about 11 % of the successes).
    /// Left out of the params when null, so that fingerprints from before it stay valid.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub substeps: Option<u32>,
    /// Natural frequency of contact constraints during trials, Hz (default 240; rapier's
    /// default 30 lets the 10 N pads of 20 g sink about 14 mm into the object, since its
    /// soft contacts scale with the body's mass: a / ω²). `null` keeps the world's.
    #[serde(default = "d_contact_hz")]
    pub contact_natural_frequency_hz: Option<f64>,
    /// Free-air fast-forward (default 0.005 m; `null` simulates every step). The pre-steps
    /// and the descent move the gripper through free air: nothing touches it, and it touches
    /// nothing. A downward shape cast of the palm and pads finds how far the gripper can
    /// descend before it comes within this margin of anything; the pre-steps and the descent
    /// steps up to one step before that point are not simulated, the gripper is placed where
    /// the reference's motion puts it (fingers at the opening, moving down at the descent
    /// speed) and the descent goes on step by step from there, so the contact test (and the
    /// z-limit) still decide where it stops. The skipped steps count in `steps` and
    /// `descend_steps` as if taken. Honest only if the scene is at rest, so the
    /// fast-forward is used only when every object's speed over the skipped time would move
    /// it less than 0.5 mm (the settled snapshot; otherwise every step is simulated). Used
    /// with the pads only: with the articulated gripper it flipped about twice as many
    /// outcomes as the noise-floor controls of `grasp bench shortcuts`.
    #[serde(default = "d_free_air")]
    pub free_air_margin_m: Option<f64>,
    /// End the trial after the close when it closed on nothing (default true): both fingers
    /// shut (opening under 1 mm), and no part of the gripper touches the object or the
    /// object lies wholly below the fingertips (the pads came down on top of it). Rising
    /// closed pads cannot raise an object they do not touch or that lies under them, nor put
    /// it between them, so the outcome (failure) is decided; the lift and hold steps are counted in
    /// `steps` but not simulated, and `lifted_height_m` is the object's rise at that point.
    /// The close itself ends as soon as that holds with the object at rest on two steps
    /// running (the palm holds still and shut pads stay shut, so the close's remaining steps
    /// change nothing), and is not simulated at all when the descent already ended with the
    /// object wholly below the fingertips (the pads came down on top of it: closing sideways
    /// and rising, they can push it down or aside but neither get it between them nor raise
    /// it). The steps left out are counted in `steps` too.
    #[serde(default = "d_true")]
    pub skip_lift_when_empty: bool,
    /// End the lift or the hold once the object is out of the gripper's reach for good
    /// (default true): no part of the gripper touches it, and the highest its top can still
    /// get lies below the fingertips by more than 5 mm. That height is the top of the
    /// object's bounding box plus the rise its kinetic energy can buy against gravity
    /// (E / m·g), plus, when it turns, the most a rotation can lift its top (its bounding
    /// radius about the centre of mass less the box's current reach above it). The
    /// fingertips only rise or stay during the lift and the hold (a shake moves them
    /// sideways), so the pads cannot touch the object again and the trial fails; the steps
    /// left are counted in `steps` but not simulated, and `lifted_height_m` is the object's
    /// rise at that point.
    #[serde(default = "d_true")]
    pub skip_rest_when_dropped: bool,
    /// Each trial starts with the scene's objects asleep (default true): at rest where the
    /// settle left them, as Bullet deactivates a body that has been still, until the gripper
    /// (or anything moving) touches them. The settle stops once an object is calm (under 5
    /// mm/s and 0.1 rad/s), not still, so without this it creeps on a slope during the
    /// approach, while the free-air fast-forward keeps the world as the snapshot left it.
    /// Starting awake instead changes about 1 % of outcomes on the realistic scenes, and the
    /// fast-forward's agreement with every step simulated is about the same either way
    /// (`grasp bench shortcuts`). Not a shortcut: [`Protocol::exact`] keeps it, since it
    /// defines the trial's starting state.
    #[serde(default = "d_true")]
    pub settled_objects_asleep: bool,
}

/// See [`Protocol::z_limit_tips`].
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum ZLimitTips {
    Open,
    #[default]
    Closing,
}

/// TGS substeps per step for the articulated gripper as a multibody
/// ([`crate::gripper::LinkageJoints::Multibody`]) when `substeps` is null (of the world's 50
/// solver iterations, ⌈50 / 4⌉ PGS iterations in each). On 2,048 random reference trials, 4
/// substeps agree with 50 on 99.0 % of the outcomes (z-limit for the open fingertips) and
/// with PyBullet on 91.6 % against 92.5 % (for the closing ones), at 5× the speed (27.4
/// against 5.5 trials/s on the realistic scenes).
pub const MULTIBODY_SUBSTEPS: u32 = 4;

/// See [`Protocol::solver_mode`].
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum SolverMode {
    #[default]
    Auto,
    Pgs,
    Substeps,
}

/// A sideways shake of the palm during the hold.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Shake {
    /// Amplitude along the palm's closing axis, m (default 0.01).
    #[serde(default = "d_amp")]
    pub amplitude_m: f64,
    /// Frequency, Hz (default 2).
    #[serde(default = "d_freq")]
    pub frequency_hz: f64,
}

fn d_approach() -> f64 {
    0.15
}
fn d_pre() -> u32 {
    24
}
fn d_speed() -> f64 {
    0.2
}
fn d_zlimit() -> f64 {
    0.003
}
fn d_close() -> u32 {
    120
}
fn d_lift() -> u32 {
    120
}
fn d_hold() -> u32 {
    60
}
fn d_min_lift() -> f64 {
    0.05
}
fn d_tol() -> f64 {
    0.002
}
#[allow(clippy::unnecessary_wraps)] // A serde default for an optional field.
fn d_contact_hz() -> Option<f64> {
    Some(240.0)
}
#[allow(clippy::unnecessary_wraps)] // A serde default for an optional field.
fn d_free_air() -> Option<f64> {
    Some(0.005)
}
fn d_true() -> bool {
    true
}
fn d_amp() -> f64 {
    0.01
}
fn d_freq() -> f64 {
    2.0
}

impl Default for Protocol {
    fn default() -> Self {
        serde_json::from_str("{}").expect("every field has a default")
    }
}

impl Protocol {
    /// This protocol with every step simulated: no free-air fast-forward, no skipped lift
    /// (the reference's way, for checking that the shortcuts keep the outcomes).
    pub fn exact(&self) -> Protocol {
        Protocol {
            free_air_margin_m: None,
            skip_lift_when_empty: false,
            skip_rest_when_dropped: false,
            ..*self
        }
    }

    /// Checks ranges.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.approach_tip_height_m > self.z_limit_tip_m
            && self.descend_speed_mps > 0.0
            && self.lift_speed_mps >= 0.0
            && self.success_min_lift_m >= 0.0
            && self.contact_tolerance_m >= 0.0)
        {
            return Err("protocol: need approach_tip_height_m > z_limit_tip_m, positive speeds and non-negative thresholds".into());
        }
        if self.substeps == Some(0) {
            return Err(
                "protocol: substeps must be at least 1 (null: the world's solver_iterations)"
                    .into(),
            );
        }
        Ok(())
    }

    /// The most descent steps (the reference's `DESCEND_MAX_STEPS`, 177 at the defaults).
    pub fn descend_max_steps(&self, dt_s: f64) -> u32 {
        ((self.approach_tip_height_m - self.z_limit_tip_m) / (self.descend_speed_mps * dt_s)).ceil()
            as u32
    }
}

/// What to do: a grasp in world terms.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GraspCommand {
    /// The target's x and y, m (the depth pixel's 3-D point).
    pub x_m: f64,
    pub y_m: f64,
    /// Yaw of the closing axis about world +z, radians.
    pub yaw_rad: f64,
    /// Opening before closing, m.
    pub opening_m: f64,
}

/// What happened.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrialOutcome {
    pub success: bool,
    /// Rise of the object's centre of mass over its settled height, m.
    pub lifted_height_m: f64,
    pub contact_left: bool,
    pub contact_right: bool,
    /// Opening between the pads when the close began, m.
    pub opening_at_close_m: f64,
    /// Opening at the end, m.
    pub final_opening_m: f64,
    /// Descent steps taken (the reference's `n_desc`).
    pub descend_steps: u32,
    /// Every physics step of the trial.
    pub steps: u32,
    /// Fingertip height above the ground when the descent stopped, m.
    pub stop_tip_height_m: f64,
    /// Physics steps actually simulated (`steps` less the free-air fast-forward and a
    /// skipped lift, see [`Protocol::free_air_margin_m`]).
    pub simulated_steps: u32,
    /// How far the trial was simulated: the lift, the contacts and the final opening are
    /// measured there, not at the end of the hold, when a decided-outcome shortcut ended it.
    pub simulated_to: SimulatedTo,
}

/// The phase a trial was simulated to (see [`Protocol::skip_lift_when_empty`] and
/// [`Protocol::skip_rest_when_dropped`]): `End` when every step of every phase ran.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum SimulatedTo {
    /// The pads came down on top of the object: close, lift and hold not simulated.
    Descent,
    /// Shut on nothing: the rest of the close (if any), the lift and the hold not simulated.
    Close,
    /// The object fell out of reach during the lift.
    Lift,
    /// The object fell out of reach during the hold.
    Hold,
    /// Every step simulated.
    End,
}

impl SimulatedTo {
    /// Its name in the tables (`grasps.trial.simulated_to`, `executions.simulated_to`).
    pub fn as_str(self) -> &'static str {
        match self {
            SimulatedTo::Descent => "descent",
            SimulatedTo::Close => "close",
            SimulatedTo::Lift => "lift",
            SimulatedTo::Hold => "hold",
            SimulatedTo::End => "end",
        }
    }
}

/// Called after every step with the world and the gripper (debug recording).
pub type StepHook<'a> = &'a mut dyn FnMut(&SimWorld, &GripperBodies, u32);

/// A world ready for trials: the settled scene with the gripper added, parked.
#[derive(Debug, Clone)]
pub struct TrialWorld {
    /// The settled world with the parked gripper, restorable any number of times.
    pub snapshot: grasp_sim::Snapshot,
    pub gripper: GripperBodies,
    /// The object trials grasp.
    pub object: RigidBodyHandle,
    /// Its settled centre-of-mass height, m.
    pub object_z0_m: f64,
}

/// Where the gripper waits between trials (the reference's `GRIPPER_PARK`): 2 m up.
pub const PARK_HEIGHT_M: f32 = 2.0;

impl TrialWorld {
    /// Adds the gripper, parked, to a restored copy of `scene_snapshot`; object 0 is the
    /// target.
    pub fn new(
        scene_snapshot: &grasp_sim::Snapshot,
        gripper: impl Into<Gripper>,
        drive: GripperDrive,
    ) -> TrialWorld {
        let gripper: Gripper = gripper.into();
        let geometry = gripper.geometry;
        let mut w = scene_snapshot.restore();
        let gripper = GripperBodies::add(
            &mut w.physics,
            &gripper,
            drive,
            Vec3::new(0.0, 0.0, PARK_HEIGHT_M),
            0.0,
            geometry.max_opening_m as f32,
        );
        let object = w.objects[0].body;
        let object_z0_m = f64::from(w.physics.bodies[object].center_of_mass().z);
        TrialWorld {
            snapshot: w.snapshot(),
            gripper,
            object,
            object_z0_m,
        }
    }

    /// Runs one trial on a fresh restore of the settled state.
    pub fn run(&self, cmd: &GraspCommand, protocol: &Protocol) -> TrialOutcome {
        self.run_with(cmd, protocol, None)
    }

    /// [`TrialWorld::run`] with a hook called after every step. With a hook (a debug
    /// recording) every step is simulated: the free-air fast-forward and the skipped lift
    /// are off, so the frames show the whole attempt.
    pub fn run_with(
        &self,
        cmd: &GraspCommand,
        protocol: &Protocol,
        mut hook: Option<StepHook<'_>>,
    ) -> TrialOutcome {
        let mut world = self.snapshot.restore();
        if protocol.settled_objects_asleep {
            for o in &world.objects {
                if let Some(b) = world.physics.bodies.get_mut(o.body) {
                    b.sleep();
                }
            }
        }
        let g = &self.gripper;
        let full = protocol.exact();
        let pr = if hook.is_some() { &full } else { protocol };
        let n = world.spec.solver_iterations as usize;
        let ip = &mut world.physics.integration_parameters;
        let mode = match (pr.solver_mode, g.model()) {
            (SolverMode::Auto, crate::gripper::GripperModel::Articulated) => SolverMode::Substeps,
            (SolverMode::Auto, crate::gripper::GripperModel::Pads) => SolverMode::Pgs,
            (m, _) => m,
        };
        match mode {
            SolverMode::Auto | SolverMode::Pgs => {
                ip.num_solver_iterations = 1;
                ip.num_internal_pgs_iterations = n;
            }
            SolverMode::Substeps => {
                let default_k = match g.linkage_joints() {
                    Some(crate::gripper::LinkageJoints::Multibody) => MULTIBODY_SUBSTEPS as usize,
                    _ => n,
                };
                let k = pr
                    .substeps
                    .map_or(default_k, |k| k as usize)
                    .clamp(1, n.max(1));
                ip.num_solver_iterations = k;
                ip.num_internal_pgs_iterations = n.div_ceil(k);
            }
        }
        if let Some(hz) = pr.contact_natural_frequency_hz {
            ip.contact_softness.natural_frequency = hz as f32;
        }
        let dt = world.physics.integration_parameters.dt;
        let ground = world.scene.terrain.height_at(cmd.x_m, cmd.y_m);
        let yaw = cmd.yaw_rad as f32;
        let w = cmd.opening_m.clamp(0.0, g.geometry.max_opening_m) as f32;
        // The fingertips at this opening (the articulated 2F-85's sit lower the less it opens).
        let tip = g.tip_offset_at_m(f64::from(w));
        // How far below the fingertips at this opening the closing fingers can still reach
        // (the 2F-85's pads swing down up to 11 mm as they close; 0 for the pads model): the
        // decided-outcome tests below measure "below the fingertips" from there.
        let drop = f64::from(g.close_drop_m(f64::from(w)));
        // What the z-limit holds for (see [`Protocol::z_limit_tips`]).
        let reach = match pr.z_limit_tips {
            ZLimitTips::Open => 0.0,
            ZLimitTips::Closing => drop,
        };
        let mut zb = ground + pr.approach_tip_height_m + tip;
        let at = |z: f64| Vec3::new(cmd.x_m as f32, cmd.y_m as f32, z as f32);
        g.teleport(&mut world.physics, at(zb), yaw, w);
        let mut steps = 0u32;
        let mut simulated = 0u32;
        let step = |world: &mut SimWorld,
                    steps: &mut u32,
                    simulated: &mut u32,
                    hook: &mut Option<StepHook<'_>>| {
            world.step();
            *steps += 1;
            *simulated += 1;
            if let Some(h) = hook.as_mut() {
                h(world, g, *steps);
            }
        };
        let dz = pr.descend_speed_mps * f64::from(dt);
        let max_desc = pr.descend_max_steps(f64::from(dt));
        let mut descend_steps = 0;
        let mut pre_left = pr.pre_steps;
        // Not with the articulated gripper: it flipped 15 of 512 outcomes on the realistic
        // scenes against 6 to 9 for the controls (`grasp bench shortcuts --gripper
        // robotiq-articulated`), with or without its pre-steps simulated first.
        let free_air = match g.model() {
            crate::gripper::GripperModel::Pads => pr.free_air_margin_m,
            crate::gripper::GripperModel::Articulated => None,
        };
        if let Some(margin) = free_air {
            // The descent's last step: at the z-limit or the most steps, whichever comes first.
            let to_limit = ((pr.approach_tip_height_m - pr.z_limit_tip_m - reach) / dz)
                .ceil()
                .max(1.0) as u32;
            let skip = free_air_steps(
                &world,
                g,
                pr,
                dz,
                max_desc.min(to_limit),
                margin,
                f64::from(dt),
            );
            if let Some(n) = skip {
                // The state the reference's motion reaches after the pre-steps and `n`
                // descent steps: the palm `n·dz` lower, the fingers at the opening moving
                // down with it; the rest of the world as it was (at rest).
                zb -= f64::from(n) * dz;
                g.teleport(&mut world.physics, at(zb), yaw, w);
                let v = Vec3::new(0.0, 0.0, -(pr.descend_speed_mps as f32));
                g.set_moving_velocity(&mut world.physics, v);
                steps += pr.pre_steps + n;
                descend_steps += n;
                pre_left = 0;
                if let Some(h) = hook.as_mut() {
                    h(&world, g, steps);
                }
            }
        }
        for _ in 0..pre_left {
            g.move_palm(&mut world.physics, at(zb), yaw);
            g.drive_fingers(&mut world.physics, w / 2.0);
            step(&mut world, &mut steps, &mut simulated, &mut hook);
        }
        let tol = pr.contact_tolerance_m as f32;
        while descend_steps < max_desc {
            zb -= dz;
            g.move_palm(&mut world.physics, at(zb), yaw);
            g.drive_fingers(&mut world.physics, w / 2.0);
            step(&mut world, &mut steps, &mut simulated, &mut hook);
            descend_steps += 1;
            if g.any_contact(&world.physics, tol) {
                break;
            }
            if zb - tip - reach - ground <= pr.z_limit_tip_m {
                break;
            }
        }
        let stop_tip_height_m = zb - tip - ground;
        let opening_at_close_m = f64::from(g.opening_m(&world.physics));
        let gravity = f64::from(world.physics.gravity.z.abs());
        // Shut on nothing, and the object either untouched or wholly below the fingertips
        // (the pads came down on top of it): rising closed pads cannot carry it.
        let shut = g.shut_opening_m() + EMPTY_OPENING_M;
        let shut_empty = |world: &SimWorld| {
            g.opening_m(&world.physics) < shut
                && (!g.touches_body(&world.physics, self.object, tol)
                    || body_top_z(world, self.object) <= (zb - tip - drop) as f32 + EMPTY_OPENING_M)
        };
        // The pads came down on top of the object: it lies wholly below the fingertips, so
        // the pads, closing sideways and then rising, can push it down or aside but never get
        // it between them nor raise it; the trial fails whatever the close does.
        let on_top = pr.skip_lift_when_empty
            && body_top_z(&world, self.object) <= (zb - tip - drop) as f32 + EMPTY_OPENING_M;
        let mut empty = on_top;
        let mut simulated_to = SimulatedTo::End;
        if on_top {
            steps += pr.close_steps;
            simulated_to = SimulatedTo::Descent;
        }
        let mut rested = false;
        for k in 0..if on_top { 0 } else { pr.close_steps } {
            g.move_palm(&mut world.physics, at(zb), yaw);
            g.drive_fingers(&mut world.physics, 0.0);
            step(&mut world, &mut steps, &mut simulated, &mut hook);
            // Shut on nothing with the object at rest (two steps running): the palm holds
            // still and the shut pads stay shut, so the rest of the close changes nothing.
            if pr.skip_lift_when_empty && k + 1 < pr.close_steps {
                let resting =
                    g.opening_m(&world.physics) < shut && reach_of(&world, self.object, gravity).1;
                let settled = resting && rested;
                rested = resting;
                if settled && shut_empty(&world) {
                    steps += pr.close_steps - (k + 1);
                    empty = true;
                    break;
                }
            }
        }
        let empty = empty || (pr.skip_lift_when_empty && shut_empty(&world));
        if empty {
            steps += pr.lift_steps + pr.hold_steps;
            if simulated_to == SimulatedTo::End {
                simulated_to = SimulatedTo::Close;
            }
        } else {
            let dl = pr.lift_speed_mps * f64::from(dt);
            let (c, s) = (f64::from(yaw.cos()), f64::from(yaw.sin()));
            let mut rested = false;
            // Phase steps: the lift's, then the hold's.
            let total = pr.lift_steps + pr.hold_steps;
            for k in 0..total {
                let p = if k < pr.lift_steps {
                    zb += dl;
                    at(zb)
                } else {
                    let mut p = at(zb);
                    if let Some(sh) = pr.shake {
                        let t = f64::from(k - pr.lift_steps + 1) * f64::from(dt);
                        let off =
                            sh.amplitude_m * (std::f64::consts::TAU * sh.frequency_hz * t).sin();
                        p += Vec3::new((off * c) as f32, (off * s) as f32, 0.0);
                    }
                    p
                };
                g.move_palm(&mut world.physics, p, yaw);
                g.drive_fingers(&mut world.physics, 0.0);
                step(&mut world, &mut steps, &mut simulated, &mut hook);
                if pr.skip_rest_when_dropped && k + 1 < total {
                    let (reach_z, resting) = reach_of(&world, self.object, gravity);
                    let settled = resting && rested;
                    rested = resting;
                    if (settled || !resting)
                        && reach_z + DROPPED_MARGIN_M < g.bottom_z_m(&world.physics) - drop
                        && !g.touches_body(&world.physics, self.object, tol)
                    {
                        steps += total - (k + 1);
                        simulated_to = if k < pr.lift_steps {
                            SimulatedTo::Lift
                        } else {
                            SimulatedTo::Hold
                        };
                        break;
                    }
                }
            }
        }
        let z = f64::from(world.physics.bodies[self.object].center_of_mass().z);
        let lifted_height_m = z - self.object_z0_m;
        let contact_left = g.pad_touches(&world.physics, 0, self.object, tol);
        let contact_right = g.pad_touches(&world.physics, 1, self.object, tol);
        TrialOutcome {
            success: lifted_height_m >= pr.success_min_lift_m && contact_left && contact_right,
            lifted_height_m,
            contact_left,
            contact_right,
            opening_at_close_m,
            final_opening_m: f64::from(g.opening_m(&world.physics)),
            descend_steps,
            steps,
            stop_tip_height_m,
            simulated_steps: simulated,
            simulated_to,
        }
    }
}

/// Below this opening the fingers are shut on nothing (see [`Protocol::skip_lift_when_empty`]).
const EMPTY_OPENING_M: f32 = 0.001;

/// Highest point of a body's colliders (their bounding boxes), m.
fn body_top_z(world: &SimWorld, body: RigidBodyHandle) -> f32 {
    world.physics.bodies[body]
        .colliders()
        .iter()
        .filter_map(|c| world.physics.colliders.get(*c))
        .map(|c| c.compute_aabb().maxs.z)
        .fold(f32::NEG_INFINITY, f32::max)
}

/// How far below the fingertips the object's highest reachable point must lie for
/// [`Protocol::skip_rest_when_dropped`], m.
const DROPPED_MARGIN_M: f64 = 0.005;

/// Below this speed (of its centre of mass, and of its farthest point by turning) an object
/// is at rest, m/s. Free flight changes a speed by g·dt a step (15 mm/s on Mars at 240 Hz),
/// so an object under this on two steps in a row is not in flight.
const REST_SPEED_MPS: f64 = 0.001;

/// The highest the top of `object` can still get, m, and whether it is at rest now (see
/// [`Protocol::skip_rest_when_dropped`]).
fn reach_of(world: &SimWorld, object: RigidBodyHandle, gravity_mps2: f64) -> (f64, bool) {
    let ph = &world.physics;
    let rb = &ph.bodies[object];
    let com = rb.center_of_mass();
    // Bounding radius about the centre of mass (of the colliders' boxes).
    let radius = f64::from(
        rb.colliders()
            .iter()
            .filter_map(|c| ph.colliders.get(*c))
            .map(|c| {
                let a = c.compute_aabb();
                (a.maxs - com).abs().max((a.mins - com).abs()).length()
            })
            .fold(0.0f32, f32::max),
    );
    let top_z = f64::from(body_top_z(world, object));
    let (v, w) = (
        f64::from(rb.linvel().length()),
        f64::from(rb.angvel().length()),
    );
    // Kinetic energy per unit mass, the rotational part bounded by I ≤ m·r² about any axis.
    let e_per_kg = 0.5 * v * v + 0.5 * (w * radius) * (w * radius);
    let rise = if gravity_mps2 > 0.0 {
        e_per_kg / gravity_mps2
    } else {
        f64::INFINITY
    };
    let resting = v < REST_SPEED_MPS && w * radius < REST_SPEED_MPS;
    // At rest it stays as it lies (nothing else in the scene moves it); moving, a collision
    // may turn it, lifting its top up to a bounding radius above its centre of mass.
    let bound = if resting {
        top_z + rise
    } else {
        f64::from(com.z) + rise + radius
    };
    (bound, resting)
}

/// The most an object at rest may drift over the fast-forwarded time, m.
const FREE_AIR_MAX_DRIFT_M: f64 = 0.0005;

/// Descent steps the free-air fast-forward skips (the pre-steps are skipped with them), or
/// `None` to simulate every step: something is already within the margin, or an object is
/// still moving (see [`Protocol::free_air_margin_m`]).
fn free_air_steps(
    world: &SimWorld,
    g: &GripperBodies,
    pr: &Protocol,
    dz: f64,
    max_desc: u32,
    margin_m: f64,
    dt: f64,
) -> Option<u32> {
    let reach = f64::from(max_desc) * dz;
    let travel = f64::from(g.free_travel_down_m(&world.physics, reach as f32, margin_m as f32));
    if travel <= 0.0 {
        return None;
    }
    // Leave the last step before the margin is reached, and the descent's last step, to
    // the simulation.
    let n = ((travel / dz).floor() as u32)
        .saturating_sub(1)
        .min(max_desc.saturating_sub(1));
    let t = f64::from(pr.pre_steps + n) * dt;
    for o in &world.objects {
        let rb = &world.physics.bodies[o.body];
        if rb.is_sleeping() {
            continue;
        }
        let r = f64::from((o.model.bbox_max_m - o.model.bbox_min_m).length()) / 2.0;
        let speed = f64::from(rb.linvel().length()) + f64::from(rb.angvel().length()) * r;
        if speed * t > FREE_AIR_MAX_DRIFT_M {
            return None;
        }
    }
    Some(n)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_reference_constants() {
        let p = Protocol::default();
        assert_eq!(p.pre_steps, 24);
        assert_eq!(p.close_steps, 120);
        assert_eq!(p.lift_steps, 120);
        assert_eq!(p.hold_steps, 60);
        // DESCEND_MAX_STEPS = ceil((0.15 − 0.003) / (0.2 / 240)) = 177.
        assert_eq!(p.descend_max_steps(1.0 / 240.0), 177);
        assert!(p.shake.is_none());
    }
}
