//! Label sanity on parametric tubes (the reference tube, the reference scene): random-trial
//! success in a plausible band; a centred grasp across the tube succeeds; along its axis or
//! beside it fails. Also the Robotiq-mapped gripper lifts the tube with the default solver and
//! its random trials succeed at a plausible rate.

use std::sync::Arc;

use grasp_sim::math::Vec3;
use grasp_sim::objects::{TubeDims, tube_model};
use grasp_sim::scene::{SceneSpec, SimScene, generate_scene};
use grasp_sim::terrain::TerrainSource;
use grasp_trials::gripper::{GripperDrive, GripperGeometry};
use grasp_trials::label::{ImageGrasp, Sampling, label_scene};
use grasp_trials::trial::{GraspCommand, Protocol, SimulatedTo, SolverMode, TrialWorld};

fn scene(index: u64) -> SimScene {
    let mut spec = SceneSpec::reference();
    spec.lighting.shadow_map_px = 0;
    let terrain = TerrainSource::load(&spec.ground, std::path::Path::new(".")).unwrap();
    let tube = Arc::new(tube_model("tube", &TubeDims::default()));
    generate_scene(&spec, &terrain, &tube, 4, index).unwrap()
}

/// The tube's centre and the yaw of its axis (horizontal projection).
fn tube_axis(s: &SimScene) -> (Vec3, f64) {
    let (p, q) = s.world.object_pose(0);
    let a = q * Vec3::Z;
    (p, f64::from(a.y).atan2(f64::from(a.x)))
}

fn world() -> (SimScene, TrialWorld) {
    let s = scene(0);
    let tw = TrialWorld::new(
        &s.snapshot,
        GripperGeometry::reference(),
        GripperDrive::default(),
    );
    (s, tw)
}

#[test]
fn centred_grasp_across_the_tube_succeeds() {
    let (s, tw) = world();
    let (p, axis) = tube_axis(&s);
    let cmd = GraspCommand {
        x_m: f64::from(p.x),
        y_m: f64::from(p.y),
        yaw_rad: axis + std::f64::consts::FRAC_PI_2,
        opening_m: 0.06,
    };
    let o = tw.run(&cmd, &Protocol::default());
    assert!(o.success, "{o:?}");
    assert!(o.lifted_height_m > 0.08 && o.contact_left && o.contact_right);
    // The opening at the end is about the tube's diameter.
    assert!((o.final_opening_m - 0.02).abs() < 0.006, "{o:?}");
}

#[test]
fn grasp_along_the_axis_or_beside_the_tube_fails() {
    let (s, tw) = world();
    let (p, axis) = tube_axis(&s);
    let along = GraspCommand {
        x_m: f64::from(p.x),
        y_m: f64::from(p.y),
        yaw_rad: axis,
        opening_m: 0.085,
    };
    let o = tw.run(&along, &Protocol::default());
    assert!(!o.success, "along the axis: {o:?}");
    let side = axis + std::f64::consts::FRAC_PI_2;
    let beside = GraspCommand {
        x_m: f64::from(p.x) + 0.05 * side.cos(),
        y_m: f64::from(p.y) + 0.05 * side.sin(),
        yaw_rad: side,
        opening_m: 0.03,
    };
    let o = tw.run(&beside, &Protocol::default());
    assert!(!o.success, "beside: {o:?}");
    assert!(!o.contact_left && !o.contact_right);
}

#[test]
fn random_trials_succeed_at_a_plausible_rate() {
    // The reference reports about 30 % for random trials on this scene family.
    let (mut n, mut ok) = (0usize, 0usize);
    for i in 0..4 {
        let s = scene(10 + i);
        let tw = TrialWorld::new(
            &s.snapshot,
            GripperGeometry::reference(),
            GripperDrive::default(),
        );
        let sampling = Sampling {
            trials_per_scene: 8,
            ..Sampling::default()
        };
        for t in label_scene(&s, &tw, &sampling, &Protocol::default(), 1, None) {
            n += 1;
            ok += usize::from(t.outcome.success);
        }
    }
    let rate = ok as f64 / n as f64;
    assert_eq!(n, 32);
    assert!((0.08..=0.6).contains(&rate), "success rate {rate}");
}

#[test]
fn image_grasp_at_the_projected_centre_succeeds() {
    let (s, tw) = world();
    let (p, axis) = tube_axis(&s);
    let (u, v, _) = s.camera.project(p.as_dvec3()).unwrap();
    // Top-down reference camera: world yaw = image θ.
    let g = ImageGrasp {
        x_px: u.round(),
        y_px: v.round(),
        theta_rad: axis + std::f64::consts::FRAC_PI_2,
        opening_m: 0.06,
    };
    let t = label_scene(
        &s,
        &tw,
        &Sampling::default(),
        &Protocol::default(),
        0,
        Some(&[g]),
    );
    assert_eq!(t.len(), 1);
    assert!(t[0].outcome.success, "{:?}", t[0].outcome);
}

#[test]
fn robotiq_mapped_gripper_lifts_the_tube() {
    let urdf = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data/gripper/pick-place-robot/urdf/robotiq_2f_85.urdf");
    if !urdf.is_file() {
        eprintln!("notice: {} missing; skipped", urdf.display());
        return;
    }
    let g = GripperGeometry::from_urdf(&urdf).unwrap();
    let s = scene(0);
    let tw = TrialWorld::new(&s.snapshot, g, GripperDrive::default());
    let (p, axis) = tube_axis(&s);
    let cmd = GraspCommand {
        x_m: f64::from(p.x),
        y_m: f64::from(p.y),
        yaw_rad: axis + std::f64::consts::FRAC_PI_2,
        opening_m: 0.06,
    };
    // With the default one-step `pgs` solve (this failed while the finger joints were
    // anchored at the palm, 0.09 m above the light pads) and with TGS substeps.
    for solver_mode in [SolverMode::Pgs, SolverMode::Substeps] {
        let protocol = Protocol {
            solver_mode,
            ..Protocol::default()
        };
        let o = tw.run(&cmd, &protocol);
        assert!(o.success, "{solver_mode:?} {g:?} {o:?}");
        assert!(o.lifted_height_m > 0.09, "{solver_mode:?} {o:?}");
    }
}

#[test]
fn robotiq_random_trials_succeed_at_a_plausible_rate() {
    let urdf = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data/gripper/pick-place-robot/urdf/robotiq_2f_85.urdf");
    if !urdf.is_file() {
        eprintln!("notice: {} missing; skipped", urdf.display());
        return;
    }
    let g = GripperGeometry::from_urdf(&urdf).unwrap();
    let (mut n, mut ok) = (0usize, 0usize);
    for i in 0..4 {
        let s = scene(10 + i);
        let tw = TrialWorld::new(&s.snapshot, g, GripperDrive::default());
        let sampling = Sampling {
            trials_per_scene: 8,
            ..Sampling::default()
        };
        for t in label_scene(&s, &tw, &sampling, &Protocol::default(), 1, None) {
            n += 1;
            ok += usize::from(t.outcome.success);
        }
    }
    let rate = ok as f64 / n as f64;
    assert!((0.08..=0.6).contains(&rate), "success rate {rate}");
}

#[test]
fn the_shortcuts_keep_the_outcomes() {
    // Same random trials with every step simulated and with the shortcuts (the defaults):
    // the same successes (one knife-edge trial of the 16 may differ), the same descent (within a few steps: the first contact on the round
    // tube depends on the pads' sub-millimetre sag), fewer simulated steps.
    let exact = Protocol::default().exact();
    let sampling = Sampling {
        trials_per_scene: 8,
        ..Sampling::default()
    };
    let (mut simulated, mut counted, mut cut, mut flips) = (0u32, 0u32, 0u32, 0u32);
    for i in [0, 10] {
        let s = scene(i);
        let tw = TrialWorld::new(
            &s.snapshot,
            GripperGeometry::reference(),
            GripperDrive::default(),
        );
        let fast = label_scene(&s, &tw, &sampling, &Protocol::default(), 3, None);
        let slow = label_scene(&s, &tw, &sampling, &exact, 3, None);
        for (f, e) in fast.iter().zip(&slow) {
            let (f, e) = (f.outcome, e.outcome);
            if f.success != e.success {
                // A knife-edge trial: `grasp bench shortcuts` measures how many outcomes a
                // start 0.1 mm higher flips (0.6 % on the realistic scenes); one in these 16
                // is allowed, not more.
                eprintln!("outcome differs: fast {f:?}\nexact {e:?}");
                flips += 1;
                continue;
            }
            assert_eq!(
                f.steps.abs_diff(e.steps),
                f.descend_steps.abs_diff(e.descend_steps)
            );
            assert!(
                f.descend_steps.abs_diff(e.descend_steps) <= 5,
                "{f:?} {e:?}"
            );
            assert_eq!(e.simulated_steps, e.steps);
            // The exact protocol simulates every trial to its end; a shortcut says where it
            // stopped, and only ever ends a failure.
            assert_eq!(e.simulated_to, SimulatedTo::End, "{e:?}");
            if f.simulated_to != SimulatedTo::End {
                assert!(!f.success, "{f:?}");
                cut += 1;
            }
            simulated += f.simulated_steps;
            counted += f.steps;
        }
    }
    assert!(flips <= 1, "{flips} of 16 outcomes differ");
    assert!(simulated < counted * 3 / 4, "{simulated} of {counted}");
    assert!(
        cut > 0,
        "no trial was cut short: the shortcuts were not exercised"
    );
}

/// The shortcuts on the scenes users label (the `HiRISE` DEM with 6 rocks, the tube and the YCB
/// banana, the Robotiq 2F-85 as `label` maps it), against every step simulated: the decided-
/// outcome shortcuts change no outcome; the free-air fast-forward (and so all of them
/// together) at most one in 24, as often as a start 0.1 mm higher changes an outcome (the
/// 2,048-trial figures are `grasp bench shortcuts`'s); all together simulate far fewer steps.
#[test]
fn the_shortcuts_keep_the_outcomes_on_the_realistic_scenes() {
    let Some(data) = grasp_io::sample_data::root_with("terrain/mars_hirise") else {
        return;
    };
    let setup = grasp_trials::bench::BenchSetup::realistic(
        &data,
        grasp_trials::bench::BenchGripper::RobotiqPads,
    )
    .unwrap();
    let rows = grasp_trials::bench::bench_shortcuts(&setup, 3, 8, &Protocol::default()).unwrap();
    let row = |name: &str| {
        rows.iter()
            .find(|r| r.protocol == name)
            .unwrap_or_else(|| panic!("no row {name}"))
    };
    let exact = row("exact");
    assert_eq!(exact.trials, 24);
    assert_eq!(exact.agree, 24);
    assert!(exact.successes > 0, "no exact success: nothing to compare");
    for name in ["shut on nothing", "dropped, at rest"] {
        assert_eq!(row(name).agree, 24, "{:?}", row(name));
    }
    for name in ["free-air fast-forward", "all (the default)"] {
        assert!(row(name).agree >= 23, "{:?}", row(name));
    }
    let all = row("all (the default)");
    assert!(
        all.simulated_steps_per_trial < 0.6 * exact.simulated_steps_per_trial,
        "{all:?} against {exact:?}"
    );
}
