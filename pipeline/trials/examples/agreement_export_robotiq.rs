//! Writes a trial list for the Robotiq 2F-85 (settled reference scenes, random grasps) with
//! our outcomes for both gripper models (`pads`, `articulated` with its impulse-joint loops,
//! and the articulated multibody with 50 and 4 substeps; exact protocol) as JSON, for
//! `benches/replay_pybullet_robotiq.py` to replay with PyBullet driving the same URDF.
//!
//! `cargo run --release -p grasp-trials --example agreement_export_robotiq -- OUT.json [scenes] [trials] [reference|antipodal] [open|closing]`
//!
//! The last argument is the protocol's `z_limit_tips` (default `open`, the reference's); each
//! trial carries `reach_m`, how far its closing fingertips still swing down, for the replay to
//! hold its z-limit the same way.
//!
//! The header carries what PyBullet needs to run the same command: where the URDF's base
//! link sits in our palm frame, the palm-to-fingertip offset, the actuated angle of each
//! trial's opening, and the motor's torque and speed limits that give the pads our drive's
//! 10 N and 0.1 m/s at the open pose.

use std::fmt::Write as _;
use std::sync::Arc;

use rayon::prelude::*;

use grasp_sim::objects::{TubeDims, tube_model};
use grasp_sim::scene::{SceneSpec, generate_scene};
use grasp_sim::terrain::TerrainSource;
use grasp_trials::gripper::{Gripper, GripperDrive, GripperModel, GripperSpec, LinkageJoints};
use grasp_trials::label::{Sampling, label_scene};
use grasp_trials::linkage::JointRole;
use grasp_trials::trial::{Protocol, TrialWorld, ZLimitTips};

fn main() {
    let mut args = std::env::args().skip(1);
    let out = args
        .next()
        .unwrap_or_else(|| "agreement_robotiq.json".into());
    let scenes: u64 = args.next().and_then(|a| a.parse().ok()).unwrap_or(20);
    let per: u32 = args.next().and_then(|a| a.parse().ok()).unwrap_or(10);
    // `antipodal` for the antipodal proposals from the mask (default: the reference's draws).
    let sampler = match args.next().as_deref() {
        Some("antipodal") => grasp_trials::label::SamplerKind::Antipodal,
        _ => grasp_trials::label::SamplerKind::Reference,
    };
    let z_limit_tips = match args.next().as_deref() {
        Some("closing") => ZLimitTips::Closing,
        _ => ZLimitTips::Open,
    };
    let urdf = grasp_io::sample_data::find("gripper/pick-place-robot/urdf/robotiq_2f_85.urdf")
        .expect("the sample data (../shared/data or GRASP_SAMPLE_DATA)");
    let spec = GripperSpec::Urdf(urdf.clone());
    let dot = std::path::Path::new(".");
    let pads = spec.build(dot, GripperModel::Pads).expect("pads");
    let art = spec
        .build(dot, GripperModel::Articulated)
        .expect("articulated");
    let mb = Gripper {
        linkage_joints: LinkageJoints::Multibody,
        ..art.clone()
    };
    let lk = art.linkage.clone().expect("a linkage");
    let act = lk
        .joints
        .iter()
        .position(|j| j.role == JointRole::Actuated)
        .expect("an actuated joint");
    let drive = GripperDrive::default();
    // Pad travel per radian at the open pose, per side.
    let rate = lk.opening_rate(0.0) / 2.0 / (lk.joints[act].limits[1] - lk.joints[act].limits[0]);
    // Where the URDF's base origin sits in our palm frame: the palm-from-base transform of
    // the linkage applied to the base origin (the first joint's frame minus its offset).
    let j0 = lk
        .joints
        .iter()
        .find(|j| j.parent.is_none())
        .expect("a joint on the palm");
    let urdf_robot = urdf_rs::read_file(&urdf).expect("urdf");
    let j0_urdf = urdf_robot
        .joints
        .iter()
        .find(|j| j.name == j0.name)
        .expect("joint");
    let origin = grasp_trials::linkage::Tf::from_pose(&j0_urdf.origin);
    let palm_from_base = j0.parent_from_joint.then(origin.inverse());
    let base_in_palm = palm_from_base.t;
    let base_rot = grasp_sim::math::DQuat::from_mat3(&palm_from_base.r).normalize();
    let spec_scene = SceneSpec::reference();
    let terrain = TerrainSource::load(&spec_scene.ground, dot).expect("plane");
    let tube = Arc::new(tube_model("tube_ref", &TubeDims::default()));
    let sampling = Sampling {
        trials_per_scene: per,
        sampler,
        ..Sampling::default()
    };
    let exact = Protocol {
        z_limit_tips,
        ..Protocol::default().exact()
    };
    let exact4 = Protocol {
        substeps: Some(4),
        ..exact
    };
    let rows: Vec<String> = (0..scenes)
        .into_par_iter()
        .filter_map(|i| {
            let s = generate_scene(&spec_scene, &terrain, &tube, 21, i).ok()?;
            let twp = TrialWorld::new(&s.snapshot, &pads, drive);
            let twa = TrialWorld::new(&s.snapshot, &art, drive);
            let tp = label_scene(&s, &twp, &sampling, &exact, 9, None);
            let ta = label_scene(&s, &twa, &sampling, &exact, 9, None);
            let twm = TrialWorld::new(&s.snapshot, &mb, drive);
            let tm = label_scene(&s, &twm, &sampling, &exact, 9, None);

            let tm4 = label_scene(&s, &twm, &sampling, &exact4, 9, None);
            let (p, q) = s.world.object_pose(0);
            let mut j = String::new();
            write!(
                j,
                "{{\"scene\": {i}, \"tube_pos\": [{}, {}, {}], \"tube_quat_xyzw\": [{}, {}, {}, {}], \"trials\": [",
                p.x, p.y, p.z, q.x, q.y, q.z, q.w
            )
            .unwrap();
            for (k, (((a, b), m), m4)) in tp.iter().zip(&ta).zip(&tm).zip(&tm4).enumerate() {
                assert_eq!(a.command, b.command, "the same draws for both models");
                if k > 0 {
                    j.push_str(", ");
                }
                let s_open = lk.s_for_opening(a.command.opening_m);
                let theta = lk.joint_values(s_open)[act];
                let tip = art.geometry.tip_offset_m + lk.pad_drop_at_m(s_open);
                let reach = match z_limit_tips {
                    ZLimitTips::Open => 0.0,
                    ZLimitTips::Closing => lk.further_drop_m(s_open),
                };
                write!(
                    j,
                    "{{\"x\": {}, \"y\": {}, \"yaw\": {}, \"w\": {}, \"theta\": {theta}, \"tip_offset_m\": {tip}, \"reach_m\": {reach}, \"pads_success\": {}, \"pads_lift\": {}, \"articulated_success\": {}, \"articulated_lift\": {}, \"multibody_success\": {}, \"multibody4_success\": {}}}",
                    a.command.x_m,
                    a.command.y_m,
                    a.command.yaw_rad,
                    a.command.opening_m,
                    a.outcome.success,
                    a.outcome.lifted_height_m,
                    b.outcome.success,
                    b.outcome.lifted_height_m,
                    m.outcome.success,
                    m4.outcome.success
                )
                .unwrap();
            }
            j.push_str("]}");
            Some(j)
        })
        .collect();
    let n = rows.len();
    let header = format!(
        "{{\"urdf\": {:?}, \"actuated_joint\": {:?}, \"base_in_palm_m\": [{}, {}, {}], \"base_in_palm_quat_xyzw\": [{}, {}, {}, {}], \"tip_offset_m\": {}, \"finger_torque_nm\": {}, \"finger_max_speed_radps\": {}, \"friction\": {}, \"theta_closed\": {}",
        urdf.display().to_string(),
        lk.joints[act].name,
        base_in_palm.x,
        base_in_palm.y,
        base_in_palm.z,
        base_rot.x,
        base_rot.y,
        base_rot.z,
        base_rot.w,
        art.geometry.tip_offset_m,
        drive.finger_force_n * rate,
        drive.finger_max_speed_mps / rate,
        drive.friction,
        lk.joints[act].limits[1],
    );
    std::fs::write(
        &out,
        format!("{header}, \"scenes\": [\n{}\n]}}\n", rows.join(",\n")),
    )
    .expect("write");
    eprintln!("wrote {n} scenes to {out}");
}
