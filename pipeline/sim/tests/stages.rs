//! The `objects` and `simulate` kinds in an engine pipeline.

use std::path::PathBuf;

use grasp_engine::{Plan, Registry, RunOptions, StageOutcome};
use grasp_schema::{SceneRecord, decode_depth_m};
use grasp_sim::objects_table::read_objects;
use grasp_sim::stage::{ObjectsStage, SimulateStage};

fn sample_banana() -> Option<PathBuf> {
    grasp_io::sample_data::find(
        "ycb/pybullet_object_models/ycb_objects/YcbBanana/textured_simple_reoriented.obj",
    )
}

fn png_size(bytes: &[u8]) -> (u32, u32) {
    let d = png::Decoder::new(std::io::Cursor::new(bytes));
    let r = d.read_info().unwrap();
    (r.info().width, r.info().height)
}

#[test]
fn objects_then_simulate_pipeline() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("broken.obj"), "v 0 0 0\nv 1 0 0\nf 1 2 3\n").unwrap();
    let banana = sample_banana();
    let mesh_lines = match &banana {
        Some(p) => format!(
            "        - {{ path: {}, scale: {{ fit_view: 0.5 }} }}\n        - {{ path: broken.obj }}\n",
            p.display()
        ),
        None => "        - { path: broken.obj }\n".to_owned(),
    };
    let yaml = format!(
        "workspace: ws
stages:
  objects:
    kind: objects
    params:
      tubes: {{ count: 2, length_m: [0.08, 0.12], diameter_m: [0.015, 0.025], wall_m: [0.001, 0.002], caps: one, mass_kg: null }}
      meshes:
{mesh_lines}  sim:
    kind: simulate
    inputs: [objects]
    params:
      scenes: 5
      seed: 3
      camera: {{ intrinsics: {{ custom: {{ width_px: 160, height_px: 120, fx: 153.75, fy: 153.75, cx: 79.5, cy: 59.5 }} }} }}
      lighting: {{ shadow_map_px: 256 }}
"
    );
    let path = dir.path().join("pipeline.yaml");
    std::fs::write(&path, yaml).unwrap();
    let mut reg = Registry::new();
    reg.register(ObjectsStage).register(SimulateStage);
    let plan = Plan::load(&path, &reg).unwrap();
    let opts = RunOptions {
        quiet: true,
        ..RunOptions::default()
    };
    let s = grasp_engine::run(&plan, &opts).unwrap();
    assert!(
        s.stages.iter().all(|st| st.outcome == StageOutcome::Done),
        "{:?}",
        s.stages
    );

    // objects: the tubes and the banana; the broken mesh skipped.
    let m = plan.workspace.read_manifest("objects").unwrap().unwrap();
    let out = plan.workspace.output_dir("objects").join(&m.version);
    let rows = read_objects(&out.join("objects")).unwrap();
    let n_obj = 2 + usize::from(banana.is_some());
    assert_eq!(rows.len(), n_obj);
    assert!(rows.iter().all(|r| out.join(&r.urdf_path).is_file()));
    assert!(rows.iter().all(|r| r.mass_kg > 0.0 && r.convex_parts >= 1));
    let log: String = std::fs::read_dir(plan.workspace.logs_dir().join("objects"))
        .unwrap()
        .flatten()
        .map(|e| std::fs::read_to_string(e.path()).unwrap())
        .collect();
    assert!(
        log.contains("broken.obj"),
        "the skipped mesh is named in the log: {log}"
    );

    // scenes: five rows, stable ids, decodable images and depth.
    let m = plan.workspace.read_manifest("sim").unwrap().unwrap();
    let scenes: Vec<SceneRecord> =
        grasp_io::read_records(&plan.workspace.table_dir("sim", &m, "scenes")).unwrap();
    assert_eq!(scenes.len(), 5);
    let mut ids: Vec<_> = scenes.iter().map(|r| r.scene_id.clone()).collect();
    ids.sort();
    ids.dedup();
    assert_eq!(ids.len(), 5);
    for (i, r) in scenes.iter().enumerate() {
        assert_eq!(r.object_id, rows[i % n_obj].object_id);
        assert_eq!(png_size(r.rgb.bytes.as_ref().unwrap()), (160, 120));
        assert_eq!(
            png_size(r.mask.as_ref().unwrap().bytes.as_ref().unwrap()),
            (160, 120)
        );
        let d = decode_depth_m(r.depth_m.as_ref().unwrap(), 160, 120).unwrap();
        assert!(d.iter().all(|v| *v > 0.2 && *v < 0.5));
        assert_eq!(r.depth_kind.as_deref(), Some("camera_z"));
        let env = r.sim.as_ref().unwrap();
        assert!((env.gravity_mps2 - 3.71).abs() < 1e-12);
        assert_eq!(env.terrain, "regolith_plane");
        assert_eq!(env.seed, 3);
        assert_eq!(r.world_from_camera.as_ref().unwrap().len(), 16);
    }

    // Nothing changed: both stages are fresh.
    let s = grasp_engine::run(&plan, &opts).unwrap();
    assert!(
        s.stages
            .iter()
            .all(|st| st.outcome == StageOutcome::Skipped),
        "{:?}",
        s.stages
    );
}

#[test]
fn params_reject_bad_ranges_and_accept_defaults() {
    let mut reg = Registry::new();
    reg.register(ObjectsStage).register(SimulateStage);
    let sim = reg.get("simulate").unwrap();
    for k in reg.kinds() {
        let schema = k.params_schema();
        assert!(schema.get("properties").is_some(), "{}: {schema}", k.kind());
    }
    let none = std::collections::BTreeMap::default();
    let full = sim.validate_params(&serde_json::json!({}), &none).unwrap();
    assert_eq!(full["physics"]["solver_iterations"], 50);
    assert_eq!(full["scenes"], 10);
    let bad = serde_json::json!({ "lighting": { "sun_elevation_deg": [40, 10] } });
    assert!(
        sim.validate_params(&bad, &none)
            .unwrap_err()
            .contains("sun_elevation")
    );
    let bad =
        serde_json::json!({ "ground": { "type": "dem", "path": "x.npy", "metres_per_px": -1.0 } });
    assert!(
        sim.validate_params(&bad, &none)
            .unwrap_err()
            .contains("metres_per_px")
    );
    let typo = serde_json::json!({ "scenez": 3 });
    assert!(sim.validate_params(&typo, &none).is_err());
    let obj = reg.get("objects").unwrap();
    let bad = serde_json::json!({ "tubes": null, "meshes": [] });
    assert!(obj.validate_params(&bad, &none).is_err());
}
