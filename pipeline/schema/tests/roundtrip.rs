//! Records ↔ Arrow round trips, validation errors, and the committed schema files.

use grasp_schema::{
    GraspRecord, Image, RunRecord, SceneRecord, SimEnv, SplitRecord, Table, TrialDetails,
    content_id, encode_depth_m, from_batch, readme_markdown, schema_json, to_batch,
    validate_schema,
};

fn scene(i: u32) -> SceneRecord {
    SceneRecord {
        scene_id: content_id(&[b"test", &i.to_le_bytes()]),
        source: "sim".into(),
        object_id: format!("tube-{i}"),
        width_px: 2,
        height_px: 1,
        rgb: Image::png(vec![137, 80, 78, 71, i as u8], Some(format!("/x/{i}.png"))),
        mask: i.is_multiple_of(2).then(|| Image::png(vec![1, 2, 3], None)),
        depth_m: Some(encode_depth_m(&[0.5, 0.0])),
        depth_kind: Some("camera_z".into()),
        fx: Some(615.0),
        fy: Some(615.5),
        cx: Some(320.0),
        cy: Some(240.0),
        world_from_camera: Some((0..16).map(f64::from).collect()),
        source_path: "generator".into(),
        sim: Some(SimEnv {
            gravity_mps2: 3.71,
            terrain: "plane".into(),
            sun_azimuth_rad: 0.1,
            sun_elevation_rad: 0.3,
            rock_count: 3,
            seed: u64::from(i),
        }),
        augment_of: None,
        augment_params: None,
    }
}

#[test]
fn scenes_round_trip() {
    let rows: Vec<_> = (0..5).map(scene).collect();
    let batch = to_batch(&rows).unwrap();
    assert_eq!(batch.num_rows(), 5);
    assert_eq!(batch.schema().metadata()["grasp.schema_version"], "1");
    let back: Vec<SceneRecord> = from_batch(&batch).unwrap();
    assert_eq!(back, rows);
}

#[test]
fn grasps_runs_splits_round_trip() {
    let grasps = vec![
        GraspRecord {
            scene_id: "a".into(),
            grasp_index: 0,
            x_px: 1.0,
            y_px: 2.0,
            width_px: 30.0,
            jaw_px: 10.0,
            theta_rad: -0.5,
            success: true,
            label_source: "dataset".into(),
            score: None,
            trial: None,
        },
        GraspRecord {
            scene_id: "a".into(),
            grasp_index: 1,
            x_px: 1.5,
            y_px: 2.5,
            width_px: 31.0,
            jaw_px: 11.0,
            theta_rad: 0.5,
            success: false,
            label_source: "sim_trial".into(),
            score: Some(0.3),
            trial: Some(TrialDetails {
                opening_m: 0.04,
                grasp_depth_m: 0.5,
                contact_left: true,
                contact_right: false,
                lifted_height_m: 0.0,
                steps: 490,
                seed: 9,
                sampler: "antipodal".into(),
                simulated_to: "end".into(),
            }),
        },
    ];
    let back: Vec<GraspRecord> = from_batch(&to_batch(&grasps).unwrap()).unwrap();
    assert_eq!(back, grasps);

    let runs = vec![RunRecord {
        run_id: "r".into(),
        pipeline: "p.yaml".into(),
        stage: "sim".into(),
        kind: "simulate".into(),
        fingerprint: "f".into(),
        params_json: "{}".into(),
        inputs_json: "[]".into(),
        output_rows_json: "{}".into(),
        started_at: 1_700_000_000_000_000,
        ended_at: 1_700_000_000_500_000,
        outcome: "done".into(),
        error: None,
        log_path: "logs/sim.log".into(),
        shard: None,
    }];
    let back: Vec<RunRecord> = from_batch(&to_batch(&runs).unwrap()).unwrap();
    assert_eq!(back, runs);

    let splits = vec![SplitRecord {
        scene_id: "a".into(),
        scheme: "object_wise_kfold".into(),
        fold: 2,
        subset: "val".into(),
    }];
    let back: Vec<SplitRecord> = from_batch(&to_batch(&splits).unwrap()).unwrap();
    assert_eq!(back, splits);
}

#[test]
fn validation_names_the_column() {
    let batch = to_batch(&[scene(0)]).unwrap();
    // A grasps reader handed a scenes table.
    let err = validate_schema(Table::Grasps, batch.schema().as_ref()).unwrap_err();
    assert_eq!(
        err.to_string(),
        "table `grasps`: column `grasp_index` is missing"
    );

    let mut fields: Vec<_> = batch
        .schema()
        .fields()
        .iter()
        .map(|f| f.as_ref().clone())
        .collect();
    fields[3] = arrow::datatypes::Field::new("width_px", arrow::datatypes::DataType::Int64, false);
    let wrong = arrow::datatypes::Schema::new(fields);
    let err = validate_schema(Table::Scenes, &wrong).unwrap_err();
    assert_eq!(
        err.to_string(),
        "table `scenes`: column `width_px` has type Int64, expected UInt32"
    );
}

#[test]
fn content_ids_are_stable_and_prefix_free() {
    assert_eq!(content_id(&[b"ab", b"c"]), content_id(&[b"ab", b"c"]));
    assert_ne!(content_id(&[b"ab", b"c"]), content_id(&[b"a", b"bc"]));
    assert_eq!(content_id(&[b"x"]).len(), 32);
}

/// The committed `schemas/` folder must equal what the code generates. To update it, run
/// `grasp schema --write schemas` (or this test with `GRASP_UPDATE_SCHEMAS=1` for the core
/// tables' JSON files).
#[test]
fn committed_schema_files_match_the_code() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../schemas");
    let expected: Vec<(String, String)> = Table::ALL
        .iter()
        .map(|t| (format!("{}.json", t.name()), schema_json(*t)))
        .collect();
    // README.md is the core tables' part followed by the stage tables of other crates (the
    // CLI's `committed_schemas_are_up_to_date` checks the whole file): here, the core part.
    let readme = std::fs::read_to_string(dir.join("README.md")).unwrap_or_default();
    assert!(
        readme.starts_with(&readme_markdown()),
        "schemas/README.md is out of date: run `grasp schema --write schemas`"
    );
    let update = std::env::var_os("GRASP_UPDATE_SCHEMAS").is_some();
    let mut stale = Vec::new();
    for (name, text) in expected {
        let path = dir.join(&name);
        if update {
            std::fs::write(&path, &text).unwrap();
        } else if std::fs::read_to_string(&path).ok().as_deref() != Some(text.as_str()) {
            stale.push(name);
        }
    }
    assert!(
        stale.is_empty(),
        "schemas/ is out of date for {stale:?}: run `grasp schema --write schemas`"
    );
}

#[test]
fn scenes_schema_snapshot() {
    insta::assert_snapshot!(schema_json(Table::Scenes));
}
