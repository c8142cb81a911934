//! Writes a trial list (settled reference scenes, random grasps) with our outcomes as JSON,
//! for `benches/replay_pybullet.py` to replay in PyBullet.
//!
//! `cargo run --release -p grasp-trials --example agreement_export -- OUT.json [scenes] [trials]`

use std::fmt::Write as _;
use std::sync::Arc;

use rayon::prelude::*;

use grasp_sim::objects::{TubeDims, tube_model};
use grasp_sim::scene::{SceneSpec, generate_scene};
use grasp_sim::terrain::TerrainSource;
use grasp_trials::gripper::{GripperDrive, GripperGeometry};
use grasp_trials::label::{Sampling, label_scene};
use grasp_trials::trial::{Protocol, TrialWorld};

fn main() {
    let mut args = std::env::args().skip(1);
    let out = args
        .next()
        .unwrap_or_else(|| "agreement_trials.json".into());
    let scenes: u64 = args.next().and_then(|a| a.parse().ok()).unwrap_or(20);
    let per: u32 = args.next().and_then(|a| a.parse().ok()).unwrap_or(10);
    let spec = SceneSpec::reference();
    let terrain = TerrainSource::load(&spec.ground, std::path::Path::new(".")).expect("plane");
    let tube = Arc::new(tube_model("tube_ref", &TubeDims::default()));
    let sampling = Sampling {
        trials_per_scene: per,
        ..Sampling::default()
    };
    let rows: Vec<String> = (0..scenes)
        .into_par_iter()
        .filter_map(|i| {
            let s = generate_scene(&spec, &terrain, &tube, 21, i).ok()?;
            let tw = TrialWorld::new(&s.snapshot, GripperGeometry::reference(), GripperDrive::default());
            let trials = label_scene(&s, &tw, &sampling, &Protocol::default(), 9, None);
            let (p, q) = s.world.object_pose(0);
            let mut j = String::new();
            write!(
                j,
                "{{\"scene\": {i}, \"tube_pos\": [{}, {}, {}], \"tube_quat_xyzw\": [{}, {}, {}, {}], \"trials\": [",
                p.x, p.y, p.z, q.x, q.y, q.z, q.w
            )
            .unwrap();
            for (k, t) in trials.iter().enumerate() {
                if k > 0 {
                    j.push_str(", ");
                }
                write!(
                    j,
                    "{{\"x\": {}, \"y\": {}, \"yaw\": {}, \"w\": {}, \"ours_success\": {}, \"ours_lift\": {}}}",
                    t.command.x_m,
                    t.command.y_m,
                    t.command.yaw_rad,
                    t.command.opening_m,
                    t.outcome.success,
                    t.outcome.lifted_height_m
                )
                .unwrap();
            }
            j.push_str("]}");
            Some(j)
        })
        .collect();
    let n: usize = rows.len();
    std::fs::write(&out, format!("[\n{}\n]\n", rows.join(",\n"))).expect("write");
    eprintln!("wrote {n} scenes to {out}");
}
