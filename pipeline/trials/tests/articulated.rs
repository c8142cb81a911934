//! The articulated Robotiq 2F-85 (its URDF's links, the four-bar loops pinned, the sides
//! geared) in a rapier world: the pins hold, the sides stay together, the pads follow the
//! linkage's arc, and it lifts the reference tube.

use std::sync::Arc;

use grasp_sim::math::Vec3;
use grasp_sim::objects::{TubeDims, tube_model};
use grasp_sim::scene::{SceneSpec, SimScene, generate_scene};
use grasp_sim::terrain::TerrainSource;
use grasp_trials::gripper::{Gripper, GripperDrive, GripperModel, GripperSpec, LinkageJoints};
use grasp_trials::trial::{GraspCommand, Protocol, TrialWorld};

fn robotiq() -> Option<Gripper> {
    robotiq_as(LinkageJoints::ImpulseLoops)
}

fn robotiq_as(joints: LinkageJoints) -> Option<Gripper> {
    let p = grasp_io::sample_data::find("gripper/pick-place-robot/urdf/robotiq_2f_85.urdf")?;
    Some(Gripper {
        linkage_joints: joints,
        ..GripperSpec::Urdf(p)
            .build(std::path::Path::new("."), GripperModel::Articulated)
            .unwrap()
    })
}

fn scene(index: u64) -> SimScene {
    let mut spec = SceneSpec::reference();
    spec.lighting.shadow_map_px = 0;
    let terrain = TerrainSource::load(&spec.ground, std::path::Path::new(".")).unwrap();
    let tube = Arc::new(tube_model("tube", &TubeDims::default()));
    generate_scene(&spec, &terrain, &tube, 4, index).unwrap()
}

#[test]
fn closing_on_nothing_the_pins_hold_the_sides_stay_geared_and_the_pads_follow_the_arc() {
    let Some(g) = robotiq() else { return };
    let lk = g.linkage.clone().unwrap();
    let s = scene(0);
    let tw = TrialWorld::new(&s.snapshot, &g, GripperDrive::default());
    let mut w = tw.snapshot.restore();
    let gb = &tw.gripper;
    let at = Vec3::new(0.0, 0.0, 0.4);
    let open = g.geometry.max_opening_m as f32;
    gb.teleport(&mut w.physics, at, 0.3, open);
    let (mut worst_pin, mut worst_side, mut worst_arc) = (0.0f32, 0.0f32, 0.0f32);
    let mut openings = Vec::new();
    for k in 0..160 {
        gb.move_palm(&mut w.physics, at, 0.3);
        gb.drive_fingers(&mut w.physics, if k < 20 { open / 2.0 } else { 0.0 });
        w.step();
        for c in &lk.closures {
            let pa = *w.physics.bodies[gb.moving[c.a]].position() * c.anchor_a.as_vec3();
            let pb = *w.physics.bodies[gb.moving[c.b]].position() * c.anchor_b.as_vec3();
            worst_pin = worst_pin.max((pa - pb).length());
        }
        let (l, r) = (gb.finger_q(&w.physics, 0), gb.finger_q(&w.physics, 1));
        worst_side = worst_side.max((l - r).abs());
        // The pad's height in the palm frame against the linkage's at this opening.
        let o = gb.opening_m(&w.physics);
        let want = lk.pad_points(lk.s_for_opening(f64::from(o)))[0].z as f32;
        let palm = *w.physics.bodies[gb.palm].position();
        let pad = *w.physics.bodies[gb.fingers[0]].position() * lk.pads[0].1.as_vec3();
        worst_arc = worst_arc.max(((palm.inverse() * pad).z - want).abs());
        openings.push(o);
    }
    assert!(worst_pin < 5e-4, "a pin opened by {worst_pin} m");
    assert!(worst_side < 2e-3, "the sides parted by {worst_side} m");
    assert!(worst_arc < 1e-3, "the pad left its arc by {worst_arc} m");
    // Held open for 20 steps, then shut at the drive's 0.1 m/s per pad within the close.
    assert!((openings[19] - open).abs() < 1e-3, "{:?}", &openings[..20]);
    let shut = openings.last().unwrap();
    assert!(*shut < gb.shut_opening_m() + 1e-3, "{openings:?}");
    let half = openings.iter().position(|o| *o < open / 2.0).unwrap();
    // 42 mm of travel per pad at 0.1 m/s is 0.21 s (50 steps) to half closed.
    assert!(
        (40..=75).contains(&(half - 20)),
        "half closed after {} steps",
        half - 20
    );
}

#[test]
fn the_articulated_2f85_lifts_the_tube_across_its_middle_and_fails_along_it() {
    let Some(g) = robotiq() else { return };
    lifts_across_fails_along(&g);
}

#[test]
fn the_multibody_2f85_lifts_the_tube_across_its_middle_and_fails_along_it() {
    let Some(g) = robotiq_as(LinkageJoints::Multibody) else {
        return;
    };
    lifts_across_fails_along(&g);
}

fn lifts_across_fails_along(g: &Gripper) {
    let s = scene(0);
    let tw = TrialWorld::new(&s.snapshot, g, GripperDrive::default());
    let (p, q) = s.world.object_pose(0);
    let a = q * Vec3::Z;
    let axis = f64::from(a.y).atan2(f64::from(a.x));
    let across = GraspCommand {
        x_m: f64::from(p.x),
        y_m: f64::from(p.y),
        yaw_rad: axis + std::f64::consts::FRAC_PI_2,
        opening_m: 0.06,
    };
    let o = tw.run(&across, &Protocol::default().exact());
    assert!(o.success, "{o:?}");
    assert!((o.final_opening_m - 0.02).abs() < 0.006, "{o:?}");
    let along = GraspCommand {
        yaw_rad: axis,
        opening_m: 0.085,
        ..across
    };
    let o = tw.run(&along, &Protocol::default().exact());
    assert!(!o.success, "along the axis: {o:?}");
}

#[test]
fn both_models_read_the_same_opening_and_reach_from_the_urdf() {
    let Some(g) = robotiq() else { return };
    let p =
        grasp_io::sample_data::find("gripper/pick-place-robot/urdf/robotiq_2f_85.urdf").unwrap();
    let mapped = grasp_trials::gripper::GripperGeometry::from_urdf(&p).unwrap();
    let lk = g.linkage.unwrap();
    let (open, shut) = lk.opening_range_m();
    assert!(
        (open - mapped.max_opening_m).abs() < 1e-9,
        "{open} vs {mapped:?}"
    );
    assert!((0.0..0.002).contains(&shut), "{shut}");
    // The pads' mid-height, open, is the mapped pads' (the tip offset less half a pad).
    let z = lk.pad_points(0.0)[0].z;
    assert!(
        (z - mapped.pad_centre_z_m()).abs() < 1e-9,
        "{z} vs {}",
        mapped.pad_centre_z_m()
    );
    // One hull per collision mesh: 2 for each outer knuckle with its finger, 1 per other link.
    let parts: Vec<usize> = lk.bodies.iter().map(|b| b.parts.len()).collect();
    assert_eq!(parts.iter().sum::<usize>(), 8, "{parts:?}");
}

/// The shortcuts with the articulated 2F-85 on the scenes users label (the `HiRISE` DEM, 6
/// rocks, the tube and the YCB banana), against every step simulated: the decided-outcome
/// shortcuts change no outcome (they measure "below the fingertips" from the lowest the
/// closing fingers reach), and the free-air fast-forward is not used with this gripper (it
/// flipped 16 of 512 outcomes against 6 to 9 for the controls, `grasp bench shortcuts
/// --gripper robotiq-articulated`), so its row equals the exact one.
#[test]
fn the_shortcuts_keep_the_articulated_outcomes_on_the_realistic_scenes() {
    use grasp_trials::bench::{BenchGripper, BenchSetup, bench_shortcuts};
    let Some(data) = grasp_io::sample_data::root_with("terrain/mars_hirise") else {
        return;
    };
    let setup = BenchSetup::realistic(&data, BenchGripper::RobotiqArticulated).unwrap();
    let rows = bench_shortcuts(&setup, 4, 12, &Protocol::default()).unwrap();
    let row = |name: &str| {
        rows.iter()
            .find(|r| r.protocol == name)
            .unwrap_or_else(|| panic!("no row {name}"))
    };
    let exact = row("exact");
    assert_eq!(exact.trials, 48);
    assert!(exact.successes > 0, "no exact success: nothing to compare");
    for name in [
        "shut on nothing",
        "dropped, at rest",
        "free-air fast-forward",
        "all (the default)",
    ] {
        assert_eq!(row(name).agree, 48, "{:?}", row(name));
    }
    assert!(
        row("all (the default)").simulated_steps_per_trial < exact.simulated_steps_per_trial,
        "the shortcuts save nothing"
    );
}

#[test]
fn closing_on_nothing_the_multibody_keeps_its_couplings_and_the_pads_follow_the_arc() {
    let Some(g) = robotiq_as(LinkageJoints::Multibody) else {
        return;
    };
    let lk = g.linkage.clone().unwrap();
    let s = scene(0);
    let tw = TrialWorld::new(&s.snapshot, &g, GripperDrive::default());
    let mut w = tw.snapshot.restore();
    let gb = &tw.gripper;
    let at = Vec3::new(0.0, 0.0, 0.4);
    let open = g.geometry.max_opening_m as f32;
    gb.teleport(&mut w.physics, at, 0.3, open);
    let (mut worst_coupling, mut worst_side, mut worst_arc, mut worst_palm) =
        (0.0f64, 0.0f32, 0.0f32, 0.0f32);
    let mut openings = Vec::new();
    for k in 0..160 {
        gb.move_palm(&mut w.physics, at, 0.3);
        gb.drive_fingers(&mut w.physics, if k < 20 { open / 2.0 } else { 0.0 });
        w.step();
        let q = gb.joint_coordinates(&w.physics);
        for (j, qj) in lk.joints.iter().zip(&q) {
            let want = j.multiplier * q[j.source] + j.offset;
            worst_coupling = worst_coupling.max((qj - want).abs());
        }
        let (l, r) = (gb.finger_q(&w.physics, 0), gb.finger_q(&w.physics, 1));
        worst_side = worst_side.max((l - r).abs());
        let o = gb.opening_m(&w.physics);
        let want = lk.pad_points(lk.s_for_opening(f64::from(o)))[0].z as f32;
        let palm = *w.physics.bodies[gb.palm].position();
        let pad = *w.physics.bodies[gb.fingers[0]].position() * lk.pads[0].1.as_vec3();
        worst_arc = worst_arc.max(((palm.inverse() * pad).z - want).abs());
        worst_palm = worst_palm.max((palm.translation - at).length());
        openings.push(o);
    }
    assert!(
        worst_coupling < 1e-4,
        "a coupling drifted by {worst_coupling} rad"
    );
    // The URDF's two sides differ by 0.6 mm over the close (the impulse model's 0.6 mm too).
    assert!(worst_side < 1e-3, "the sides parted by {worst_side} m");
    assert!(worst_arc < 1e-4, "the pad left its arc by {worst_arc} m");
    assert!(worst_palm < 1e-4, "the palm strayed {worst_palm} m");
    assert!((openings[19] - open).abs() < 1e-3, "{:?}", &openings[..20]);
    let shut = openings.last().unwrap();
    assert!(*shut < gb.shut_opening_m() + 1e-3, "{openings:?}");
    let half = openings.iter().position(|o| *o < open / 2.0).unwrap();
    // 42 mm of travel per pad at 0.1 m/s is 0.21 s (50 steps) to half closed.
    assert!(
        (40..=60).contains(&(half - 20)),
        "half closed after {} steps",
        half - 20
    );
}
