//! The articulated Robotiq 2F-85 (its URDF's links, the four-bar loops pinned, the sides
//! geared) in a rapier world: the pins hold, the sides stay together, the pads follow the
//! linkage's arc, and it lifts the reference tube.

use std::sync::Arc;

use grasp_sim::math::Vec3;
use grasp_sim::objects::{TubeDims, tube_model};
use grasp_sim::scene::{SceneSpec, SimScene, generate_scene};
use grasp_sim::terrain::TerrainSource;
use grasp_trials::gripper::{
    Gripper, GripperBodies, GripperDrive, GripperModel, GripperSpec, LinkageJoints,
};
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

/// What closing on nothing gave: the fingers held open for 20 steps, then shut, 160 steps
/// in all, the palm held at 0.4 m; `each_step` sees the world after every step.
struct Close {
    open: f32,
    shut: f32,
    openings: Vec<f32>,
    /// Largest difference between the two sides' pad coordinates, m.
    worst_side: f32,
    /// Largest distance of the left pad from the linkage's arc at its opening, m.
    worst_arc: f32,
    /// Largest distance of the palm from its command, m.
    worst_palm: f32,
}

fn close_on_nothing(
    g: &Gripper,
    mut each_step: impl FnMut(&grasp_sim::SimWorld, &GripperBodies),
) -> Close {
    let lk = g.linkage.clone().unwrap();
    let s = scene(0);
    let tw = TrialWorld::new(&s.snapshot, g, GripperDrive::default());
    let mut w = tw.snapshot.restore();
    let gb = &tw.gripper;
    let at = Vec3::new(0.0, 0.0, 0.4);
    let open = g.geometry.max_opening_m as f32;
    gb.teleport(&mut w.physics, at, 0.3, open);
    let mut c = Close {
        open,
        shut: gb.shut_opening_m(),
        openings: Vec::new(),
        worst_side: 0.0,
        worst_arc: 0.0,
        worst_palm: 0.0,
    };
    for k in 0..160 {
        gb.move_palm(&mut w.physics, at, 0.3);
        gb.drive_fingers(&mut w.physics, if k < 20 { open / 2.0 } else { 0.0 });
        w.step();
        each_step(&w, gb);
        let (l, r) = (gb.finger_q(&w.physics, 0), gb.finger_q(&w.physics, 1));
        c.worst_side = c.worst_side.max((l - r).abs());
        // The pad's height in the palm frame against the linkage's at this opening.
        let o = gb.opening_m(&w.physics);
        let want = lk.pad_points(lk.s_for_opening(f64::from(o)))[0].z as f32;
        let palm = *w.physics.bodies[gb.palm].position();
        let pad = *w.physics.bodies[gb.fingers[0]].position() * lk.pads[0].1.as_vec3();
        c.worst_arc = c.worst_arc.max(((palm.inverse() * pad).z - want).abs());
        c.worst_palm = c.worst_palm.max((palm.translation - at).length());
        c.openings.push(o);
    }
    c
}

impl Close {
    /// Held open for 20 steps, then shut at the drive's 0.1 m/s per pad within the close,
    /// half closed after a number of steps in `half_steps`.
    fn assert_held_then_shut(&self, half_steps: std::ops::RangeInclusive<usize>) {
        let o = &self.openings;
        assert!((o[19] - self.open).abs() < 1e-3, "{:?}", &o[..20]);
        assert!(*o.last().unwrap() < self.shut + 1e-3, "{o:?}");
        let half = o.iter().position(|x| *x < self.open / 2.0).unwrap();
        // 42 mm of travel per pad at 0.1 m/s is 0.21 s (50 steps) to half closed.
        assert!(
            half_steps.contains(&(half - 20)),
            "half closed after {} steps",
            half - 20
        );
    }
}

#[test]
fn closing_on_nothing_the_pins_hold_the_sides_stay_geared_and_the_pads_follow_the_arc() {
    let Some(g) = robotiq() else { return };
    let lk = g.linkage.clone().unwrap();
    let mut worst_pin = 0.0f32;
    let c = close_on_nothing(&g, |w, gb| {
        for c in &lk.closures {
            let pa = *w.physics.bodies[gb.moving[c.a]].position() * c.anchor_a.as_vec3();
            let pb = *w.physics.bodies[gb.moving[c.b]].position() * c.anchor_b.as_vec3();
            worst_pin = worst_pin.max((pa - pb).length());
        }
    });
    assert!(worst_pin < 5e-4, "a pin opened by {worst_pin} m");
    assert!(
        c.worst_side < 2e-3,
        "the sides parted by {} m",
        c.worst_side
    );
    assert!(
        c.worst_arc < 1e-3,
        "the pad left its arc by {} m",
        c.worst_arc
    );
    c.assert_held_then_shut(40..=75);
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
    let mut worst_coupling = 0.0f64;
    let c = close_on_nothing(&g, |w, gb| {
        let q = gb.joint_coordinates(&w.physics);
        for (j, qj) in lk.joints.iter().zip(&q) {
            let want = j.multiplier * f64::from(q[j.source]) + j.offset;
            worst_coupling = worst_coupling.max((f64::from(*qj) - want).abs());
        }
    });
    assert!(
        worst_coupling < 1e-4,
        "a coupling drifted by {worst_coupling} rad"
    );
    // The URDF's two sides differ by 0.6 mm over the close (the impulse model's 0.6 mm too).
    assert!(
        c.worst_side < 1e-3,
        "the sides parted by {} m",
        c.worst_side
    );
    assert!(
        c.worst_arc < 1e-4,
        "the pad left its arc by {} m",
        c.worst_arc
    );
    assert!(c.worst_palm < 1e-4, "the palm strayed {} m", c.worst_palm);
    c.assert_held_then_shut(40..=60);
}
