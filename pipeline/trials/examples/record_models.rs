//! Records one trial of the agreement list with both 2F-85 models, as PNG frames, to see
//! why their outcomes differ.
//!
//! `cargo run --release -p grasp-trials --example record_models -- TRIALS.json SCENE TRIAL OUT_DIR`
//! (TRIALS.json from `agreement_export_robotiq`; frames under `OUT_DIR/{pads,articulated}/`).

use std::sync::Arc;

use grasp_sim::objects::{TubeDims, tube_model};
use grasp_sim::scene::{SceneSpec, generate_scene};
use grasp_sim::terrain::TerrainSource;
use grasp_trials::gripper::{GripperDrive, GripperModel, GripperSpec};
use grasp_trials::record::{RecordSpec, record_trial};
use grasp_trials::trial::{GraspCommand, Protocol, TrialWorld};

fn main() {
    let a: Vec<String> = std::env::args().skip(1).collect();
    let [file, scene, trial, out] = &a[..] else {
        eprintln!("usage: record_models TRIALS.json SCENE TRIAL OUT_DIR");
        std::process::exit(2);
    };
    let text = std::fs::read_to_string(file).expect("trials");
    let v: serde_json::Value = serde_json::from_str(&text).expect("json");
    let scene: u64 = scene.parse().expect("scene");
    let trial: usize = trial.parse().expect("trial");
    let sc = v["scenes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["scene"].as_u64() == Some(scene))
        .expect("scene in list");
    let t = &sc["trials"][trial];
    let cmd = GraspCommand {
        x_m: t["x"].as_f64().unwrap(),
        y_m: t["y"].as_f64().unwrap(),
        yaw_rad: t["yaw"].as_f64().unwrap(),
        opening_m: t["w"].as_f64().unwrap(),
    };
    let spec = SceneSpec::reference();
    let terrain = TerrainSource::load(&spec.ground, std::path::Path::new(".")).unwrap();
    let tube = Arc::new(tube_model("tube_ref", &TubeDims::default()));
    let s = generate_scene(&spec, &terrain, &tube, 21, scene).unwrap();
    let urdf = grasp_io::sample_data::find("gripper/pick-place-robot/urdf/robotiq_2f_85.urdf")
        .expect("sample data");
    for model in [GripperModel::Pads, GripperModel::Articulated] {
        let g = GripperSpec::Urdf(urdf.clone())
            .build(std::path::Path::new("."), model)
            .unwrap();
        let tw = TrialWorld::new(&s.snapshot, &g, GripperDrive::default());
        let dir = std::path::Path::new(out).join(model.as_str());
        let rs = RecordSpec {
            every_steps: 20,
            distance_m: 0.22,
            tilt_deg: 70.0,
            size_px: [640, 480],
        };
        let (o, files) = record_trial(&s, &tw, &cmd, &Protocol::default(), &rs, &dir).unwrap();
        println!("{}: {o:?} ({} frames)", model.as_str(), files.len());
    }
}
