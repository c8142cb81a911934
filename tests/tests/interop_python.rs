//! Our tables open in Python: writes `scenes` and `grasps` with grasp-io, reads them back with
//! pyarrow, polars and Hugging Face `datasets` (`tests/interop/read_tables.py`) and checks the
//! script's JSON summary.
//!
//! Python: `$GRASP_PYTHON`, else `python3`, with
//! `python3 -m pip install pyarrow polars numpy datasets pillow`.
//! Without those modules the test prints a notice and passes, except under CI (`$CI` set), where
//! it fails.

use std::path::{Path, PathBuf};
use std::process::Command;

use grasp_io::{TableWriter, WriteOptions};
use grasp_schema::{
    GraspRecord, Image, SCHEMA_VERSION, SceneRecord, SimEnv, Table, TrialDetails, encode_depth_m,
};
use serde_json::{Value, json};

/// The script's exit status when pyarrow, polars or numpy cannot be imported.
const MISSING_MODULES: i32 = 3;

fn script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("interop/read_tables.py")
}

fn python() -> String {
    std::env::var("GRASP_PYTHON").unwrap_or_else(|_| "python3".to_owned())
}

/// A real PNG, 8 bits per sample.
fn encode_png(width: u32, height: u32, colour: png::ColorType, pixels: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    let mut encoder = png::Encoder::new(&mut out, width, height);
    encoder.set_color(colour);
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder.write_header().unwrap();
    writer.write_image_data(pixels).unwrap();
    writer.finish().unwrap();
    out
}

struct Scene {
    record: SceneRecord,
    /// The depth as written (metres, invalid = 0.0), when there is one.
    depth: Option<Vec<f32>>,
}

fn scene(i: u32, full: bool) -> Scene {
    let (w, h) = (4 + i, 3);
    let n = (w * h) as usize;
    let rgb: Vec<u8> = (0..n * 3).map(|k| (k * 7 + i as usize) as u8).collect();
    let mask: Vec<u8> = (0..n)
        .map(|k| if k.is_multiple_of(3) { 255 } else { 0 })
        .collect();
    // Dyadic values, so that sums are exact in float32, float64 and JSON; one invalid (NaN → 0).
    let depth: Vec<f32> = (0..n)
        .map(|k| {
            if k == 1 {
                f32::NAN
            } else {
                0.5 + k as f32 * 0.25
            }
        })
        .collect();
    let depth = full.then(|| {
        depth
            .iter()
            .map(|&d| if d.is_finite() { d } else { 0.0 })
            .collect::<Vec<f32>>()
    });
    let record = SceneRecord {
        scene_id: grasp_schema::content_id(&[b"interop".as_slice(), &i.to_le_bytes()]),
        source: "sim".to_owned(),
        object_id: format!("obj-{i}"),
        width_px: w,
        height_px: h,
        rgb: Image::png(
            encode_png(w, h, png::ColorType::Rgb, &rgb),
            Some(format!("rgb/{i}.png")),
        ),
        mask: full.then(|| Image::png(encode_png(w, h, png::ColorType::Grayscale, &mask), None)),
        depth_m: depth.as_deref().map(encode_depth_m),
        depth_kind: full.then(|| "camera_z".to_owned()),
        fx: Some(500.0 + f64::from(i)),
        fy: Some(500.0),
        cx: Some(f64::from(w) / 2.0),
        cy: Some(1.5),
        world_from_camera: full
            .then(|| (0..16).map(|k| f64::from(k) * 0.5 - f64::from(i)).collect()),
        source_path: format!("generator/{i}"),
        sim: full.then(|| SimEnv {
            gravity_mps2: 1.625,
            terrain: "regolith".to_owned(),
            sun_azimuth_rad: 0.5,
            sun_elevation_rad: 0.25,
            rock_count: 3 + i,
            seed: (1 << 40) + u64::from(i),
        }),
        augment_of: None,
        augment_params: None,
    };
    Scene { record, depth }
}

fn grasp(scene_id: &str, i: u32) -> GraspRecord {
    GraspRecord {
        scene_id: scene_id.to_owned(),
        grasp_index: i,
        x_px: 1.5 + f64::from(i),
        y_px: 1.0,
        width_px: 2.5,
        jaw_px: 1.0,
        theta_rad: -0.25 * f64::from(i),
        success: i.is_multiple_of(2),
        label_source: if i == 0 { "sim_trial" } else { "dataset" }.to_owned(),
        score: (i != 1).then_some(0.75),
        trial: (i == 0).then_some(TrialDetails {
            opening_m: 0.0625,
            grasp_depth_m: 0.125,
            contact_left: true,
            contact_right: true,
            lifted_height_m: 0.25,
            steps: 120,
            seed: 9,
            sampler: "antipodal".to_owned(),
            simulated_to: "lift".to_owned(),
        }),
    }
}

/// What the script must report for a scene.
fn expected_scene(s: &Scene) -> Value {
    let r = &s.record;
    let png = |colour_type: u8, len: usize| {
        json!({"valid": true, "len": len, "width": r.width_px, "height": r.height_px,
               "bit_depth": 8, "colour_type": colour_type})
    };
    json!({
        "scene_id": r.scene_id,
        "source": r.source,
        "width_px": r.width_px,
        "height_px": r.height_px,
        // PNG colour types: 2 = RGB, 0 = grey.
        "rgb_png": png(2, r.rgb.bytes.as_ref().unwrap().len()),
        "rgb_path": r.rgb.path,
        "mask_png": r.mask.as_ref().map(|m| png(0, m.bytes.as_ref().unwrap().len())),
        "depth": s.depth.as_ref().map(|d| json!({
            "shape": [r.height_px, r.width_px],
            "first": f64::from(d[0]),
            "last": f64::from(*d.last().unwrap()),
            "sum": d.iter().map(|&v| f64::from(v)).sum::<f64>(),
            "zeros": d.iter().filter(|&&v| v == 0.0).count(),
        })),
        "depth_kind": r.depth_kind,
        "fx": r.fx,
        "cy": r.cy,
        "world_from_camera": r.world_from_camera,
        "sim_seed": r.sim.as_ref().map(|s| s.seed),
    })
}

fn expected_grasp(g: &GraspRecord) -> Value {
    json!({
        "scene_id": g.scene_id,
        "grasp_index": g.grasp_index,
        "x_px": g.x_px,
        "theta_rad": g.theta_rad,
        "success": g.success,
        "score": g.score,
        "trial_steps": g.trial.as_ref().map(|t| t.steps),
    })
}

/// Runs the script; `None` when Python or its modules are missing and that is allowed here.
fn run_script(folder: &Path) -> Option<Value> {
    let python = python();
    let install = "python3 -m pip install pyarrow polars numpy datasets pillow";
    let missing = |why: String| -> Option<Value> {
        assert!(
            std::env::var_os("CI").is_none(),
            "interop_python: {why}. Under CI this test must run: `{install}` (or set GRASP_PYTHON to a Python that has them)"
        );
        eprintln!("interop_python: SKIPPED: {why}; to run it: {install}");
        None
    };
    let output = match Command::new(&python).arg(script()).arg(folder).output() {
        Ok(output) => output,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return missing(format!("no Python interpreter `{python}`"));
        }
        Err(e) => panic!("running {python}: {e}"),
    };
    let stderr = String::from_utf8_lossy(&output.stderr);
    if output.status.code() == Some(MISSING_MODULES) {
        return missing(format!("{python} lacks a module: {}", stderr.trim()));
    }
    assert!(
        output.status.success(),
        "{python} {} failed ({}):\n{stderr}",
        script().display(),
        output.status
    );
    Some(serde_json::from_slice(&output.stdout).unwrap_or_else(|e| {
        panic!(
            "the script's output is not JSON ({e}):\n{}",
            String::from_utf8_lossy(&output.stdout)
        )
    }))
}

fn column_names(table: Table) -> Vec<String> {
    table
        .schema()
        .fields()
        .iter()
        .map(|f| f.name().clone())
        .collect()
}

/// Checks the summary of one table, as both libraries read it.
fn check_table(summary: &Value, table: Table, expected_rows: &[Value]) {
    let name = table.name();
    let t = &summary[name];
    assert_eq!(
        t["schema_version"],
        SCHEMA_VERSION.to_string(),
        "{name}: {t:#}"
    );
    assert_eq!(t["table"], name);
    assert_eq!(t["parts"], 1);
    for lib in ["pyarrow", "polars"] {
        let s = &t[lib];
        assert_eq!(s["rows"], expected_rows.len(), "{name} via {lib}");
        assert_eq!(s["columns"], json!(column_names(table)), "{name} via {lib}");
        let rows = s["rows_summary"].as_array().unwrap();
        assert_eq!(rows.len(), expected_rows.len());
        for (i, (got, want)) in rows.iter().zip(expected_rows).enumerate() {
            assert_eq!(
                got, want,
                "{name} row {i} via {lib}:\n got {got:#}\nwant {want:#}"
            );
        }
    }
}

#[test]
fn pyarrow_and_polars_read_our_tables() {
    let dir = tempfile::tempdir().unwrap();
    let scenes: Vec<Scene> = (0..3).map(|i| scene(i, i != 1)).collect();
    let grasps: Vec<GraspRecord> = [(0, 3), (2, 2)]
        .iter()
        .flat_map(|&(s, n)| (0..n).map(move |i| (s, i)))
        .map(|(s, i)| grasp(&scenes[s].record.scene_id, i))
        .collect();

    let records: Vec<SceneRecord> = scenes.iter().map(|s| s.record.clone()).collect();
    let mut w = TableWriter::create(
        dir.path().join("scenes"),
        Table::Scenes,
        WriteOptions::default(),
    )
    .unwrap();
    w.write_records(&records).unwrap();
    assert_eq!(w.finish().unwrap().rows, 3);
    let mut w = TableWriter::create(
        dir.path().join("grasps"),
        Table::Grasps,
        WriteOptions::default(),
    )
    .unwrap();
    w.write_records(&grasps).unwrap();
    assert_eq!(w.finish().unwrap().rows, 5);

    let Some(summary) = run_script(dir.path()) else {
        return;
    };
    eprintln!("interop_python: read with {}", summary["versions"]);

    check_table(
        &summary,
        Table::Scenes,
        &scenes.iter().map(expected_scene).collect::<Vec<_>>(),
    );
    check_table(
        &summary,
        Table::Grasps,
        &grasps.iter().map(expected_grasp).collect::<Vec<_>>(),
    );

    // The nested types arrive as such: image structs, the fixed 4×4 pose, binary depth.
    let pa_types = &summary["scenes"]["pyarrow"]["types"];
    assert_eq!(pa_types["rgb"], "struct<bytes: binary, path: string>");
    assert_eq!(pa_types["depth_m"], "binary");
    let pose = pa_types["world_from_camera"].as_str().unwrap();
    assert!(
        pose.starts_with("fixed_size_list<") && pose.ends_with(">[16]") && pose.contains("double"),
        "{pose}"
    );
    let pl_types = &summary["scenes"]["polars"]["types"];
    let pose = pl_types["world_from_camera"].as_str().unwrap();
    assert!(
        pose.starts_with("Array(Float64") && pose.contains("16"),
        "{pose}"
    );
    assert!(
        pl_types["rgb"].as_str().unwrap().starts_with("Struct("),
        "{}",
        pl_types["rgb"]
    );
    assert_eq!(pl_types["depth_m"], "Binary");

    // Hugging Face `datasets` opens the images as `Image` features (the schema's `huggingface`
    // metadata), decoded to PIL images, with no cast; the other columns as plain values.
    let hf = &summary["datasets"];
    assert_eq!(hf["rows"], 3, "{hf:#}");
    assert_eq!(hf["features"]["rgb"], "Image", "{hf:#}");
    assert_eq!(hf["features"]["mask"], "Image", "{hf:#}");
    assert_eq!(hf["features"]["scene_id"], "Value", "{hf:#}");
    let (w, h) = (scenes[0].record.width_px, scenes[0].record.height_px);
    assert_eq!(
        hf["first_rgb"],
        json!({"class": "PngImageFile", "mode": "RGB", "size": [w, h]}),
        "{hf:#}"
    );
    assert_eq!(hf["first_mask"]["mode"], "L", "{hf:#}");
}
