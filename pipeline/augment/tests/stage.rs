//! Determinism and the `augment` stage kind through a small engine pipeline.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use grasp_augment::{
    Augment, AugmentConfig, AugmentParams, TransformParams, apply, augment_decoded,
    augment_for_training, augment_scenes, decode_scene, sample_params, sample_rng,
};
use grasp_engine::{Plan, Registry, RunOptions, Shard, StageContext, StageError, StageKind};
use grasp_schema::{GraspRecord, Image, RunRecord, SceneRecord, Table};
use serde::{Deserialize, Serialize};

/// A small synthetic scene: `w × h` RGB with structure, depth with holes, a mask, and
/// `n` grasps spread over the image (some near the border, so some get dropped).
fn scene(i: u32, w: u32, h: u32, n: u32) -> (SceneRecord, Vec<GraspRecord>) {
    let rgb = image::RgbImage::from_fn(w, h, |x, y| {
        image::Rgb([(x * 5 + i * 17) as u8, (y * 7) as u8, ((x ^ y) * 3) as u8])
    });
    let mask = image::GrayImage::from_fn(w, h, |x, y| {
        image::Luma([
            if (x as i32 - w as i32 / 2).abs() < 10 && (y as i32 - h as i32 / 2).abs() < 8 {
                255
            } else {
                0
            },
        ])
    });
    let depth: Vec<f32> = (0..w * h)
        .map(|k| {
            if k % 13 == 0 {
                0.0
            } else {
                0.8 + (k % 31) as f32 * 0.002
            }
        })
        .collect();
    let id = format!("scene-{i:03}");
    let rec = SceneRecord {
        scene_id: id.clone(),
        source: "sim".into(),
        object_id: format!("obj-{}", i % 3),
        width_px: w,
        height_px: h,
        rgb: Image::png(grasp_augment::encode_png_rgb(&rgb), Some("rgb.png".into())),
        mask: Some(Image::png(grasp_augment::encode_png_gray(&mask), None)),
        depth_m: Some(grasp_schema::encode_depth_m(&depth)),
        depth_kind: Some("camera_z".into()),
        fx: Some(60.0),
        fy: Some(60.0),
        cx: Some(f64::from(w) / 2.0),
        cy: Some(f64::from(h) / 2.0),
        world_from_camera: None,
        source_path: format!("gen/{i}"),
        sim: None,
        augment_of: None,
        augment_params: None,
    };
    let grasps = (0..n)
        .map(|g| GraspRecord {
            scene_id: id.clone(),
            grasp_index: g,
            x_px: f64::from((g * 11 + i * 3) % w),
            y_px: f64::from((g * 7 + i) % h),
            width_px: 10.0 + f64::from(g),
            jaw_px: 4.0,
            theta_rad: grasp_geom::wrap_half_pi(f64::from(g) * 0.4),
            success: g % 2 == 0,
            label_source: "sim_trial".into(),
            score: Some(f64::from(g) / 10.0),
            trial: None,
        })
        .collect();
    (rec, grasps)
}

fn scenes(n: u32) -> (Vec<SceneRecord>, HashMap<String, Vec<GraspRecord>>) {
    let mut recs = Vec::new();
    let mut by = HashMap::new();
    for i in 0..n {
        let (s, g) = scene(i, 48 + i % 3, 40, 6);
        by.insert(s.scene_id.clone(), g);
        recs.push(s);
    }
    (recs, by)
}

fn small_params(seed: u64) -> AugmentParams {
    AugmentParams {
        copies: 3,
        include_originals: true,
        seed,
        batch_size: 4,
        transform: AugmentConfig {
            output_size: [32, 32],
            saturation: 0.3,
            hue_deg: 20.0,
            flip_v_prob: 0.5,
            ..AugmentConfig::default()
        },
    }
}

#[test]
fn same_seed_same_bytes_on_any_thread_count() {
    let (recs, by) = scenes(7);
    let params = small_params(5);
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| augment_scenes(&recs, &by, &params).unwrap())
    };
    let one = run(1);
    let two = run(2);
    let three = run(3);
    assert_eq!(one, two);
    assert_eq!(one, three);
    assert_eq!(one.0.len(), 7 * 4);
    // And a different seed changes the copies (not the originals).
    let other = augment_scenes(&recs, &by, &small_params(6)).unwrap();
    assert_eq!(one.0[0], other.0[0]);
    assert_ne!(one.0[1].rgb, other.0[1].rgb);
    assert_ne!(one.0[1].scene_id, other.0[1].scene_id);
}

#[test]
fn params_json_reproduces_the_sample_and_training_epoch_k_is_copy_k() {
    let (recs, by) = scenes(3);
    let params = small_params(9);
    let (out_scenes, out_grasps, counts) = augment_scenes(&recs, &by, &params).unwrap();
    assert_eq!(counts.copies, 9);
    assert_eq!(counts.rects_in, counts.rects_kept + counts.rects_dropped);
    for (k, copy) in out_scenes.iter().enumerate().filter(|(k, _)| k % 4 != 0) {
        let orig = &recs[k / 4];
        let index = (k % 4 - 1) as u64;
        assert_eq!(copy.augment_of.as_deref(), Some(orig.scene_id.as_str()));
        assert_eq!((copy.width_px, copy.height_px), (32, 32));
        // The stored JSON is the full recipe.
        let tp: TransformParams =
            serde_json::from_str(copy.augment_params.as_ref().unwrap()).unwrap();
        let sample = decode_scene(orig, &by[&orig.scene_id]).unwrap();
        let (again, _) = apply(&sample, &tp);
        let copy_grasps: Vec<GraspRecord> = out_grasps
            .iter()
            .filter(|g| g.scene_id == copy.scene_id)
            .cloned()
            .collect();
        let stored = decode_scene(copy, &copy_grasps).unwrap();
        assert_eq!(again.rgb, stored.rgb);
        assert_eq!(again.mask, stored.mask);
        assert_eq!(again.depth_m, stored.depth_m);
        assert_eq!(again.rects(), stored.rects());
        // The training loader's path gives the same sample for epoch = copy index.
        let t = augment_for_training(
            orig,
            &by[&orig.scene_id],
            &params.transform,
            params.seed,
            index,
        )
        .unwrap();
        assert_eq!(t.rgb, stored.rgb);
        assert_eq!(t.rects(), stored.rects());
        // Labels carry their provenance.
        for (g, rec) in t.grasps.iter().zip(&copy_grasps) {
            let o = &by[&orig.scene_id][g.index as usize];
            assert_eq!(
                (rec.success, rec.score, &rec.label_source),
                (o.success, o.score, &o.label_source)
            );
        }
        // Sampling is a pure function of (seed, scene id, index).
        let mut rng = sample_rng(params.seed, &orig.scene_id, index);
        assert_eq!(sample_params(&params.transform, &sample, &mut rng), tp);
        assert_eq!(
            augment_decoded(
                &sample,
                &orig.scene_id,
                &params.transform,
                params.seed,
                index
            )
            .params,
            tp
        );
    }
}

// ---- through the engine ----

/// Test kind: writes `scenes` synthetic scenes and their grasps.
struct SceneSource;

#[derive(Debug, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
struct SourceParams {
    scenes: u32,
}

impl StageKind for SceneSource {
    type Params = SourceParams;
    const KIND: &'static str = "scene_source";
    const WRITES: &'static [grasp_engine::Output] = &[
        grasp_engine::Output::Table(grasp_schema::SCENES),
        grasp_engine::Output::Table(grasp_schema::GRASPS),
    ];
    fn reads(&self, _: &Self::Params) -> grasp_engine::Reads {
        grasp_engine::Reads::new()
    }
    fn describe(&self) -> &'static str {
        "test: synthetic scenes and grasps"
    }
    fn run(&self, p: &SourceParams, ctx: &StageContext) -> Result<(), StageError> {
        let (recs, by) = scenes(p.scenes);
        let mut sw = ctx.writer(Table::Scenes)?;
        let mut gw = ctx.writer(Table::Grasps)?;
        for chunk in recs.chunks(3) {
            sw.write_records(chunk)?;
            let g: Vec<GraspRecord> = chunk.iter().flat_map(|s| by[&s.scene_id].clone()).collect();
            gw.write_records(&g)?;
        }
        sw.finish()?;
        gw.finish()?;
        Ok(())
    }
}

fn registry() -> Registry {
    let mut r = Registry::new();
    r.register(SceneSource).register(Augment);
    r
}

const PIPELINE: &str = "\
workspace: ws
stages:
  src: { kind: scene_source, params: { scenes: 7 } }
  aug:
    kind: augment
    inputs: [src]
    params:
      copies: 3
      include_originals: true
      seed: 5
      batch_size: 4
      transform: { output_size: [32, 32], saturation: 0.3, hue_deg: 20, flip_v_prob: 0.5 }
";

fn write_pipeline(dir: &Path, yaml: &str) -> PathBuf {
    let p = dir.join("pipeline.yaml");
    std::fs::write(&p, yaml).unwrap();
    p
}

fn quiet() -> RunOptions {
    RunOptions {
        quiet: true,
        ..RunOptions::default()
    }
}

fn read_output(plan: &Plan) -> (Vec<SceneRecord>, Vec<GraspRecord>) {
    let m = plan
        .workspace
        .read_manifest("aug")
        .unwrap()
        .expect("committed");
    let s = grasp_io::read_records(&plan.workspace.table_dir("aug", &m, "scenes")).unwrap();
    let g = grasp_io::read_records(&plan.workspace.table_dir("aug", &m, "grasps")).unwrap();
    (s, g)
}

#[test]
fn stage_writes_the_library_result_in_input_order_and_logs_drops() {
    let dir = tempfile::tempdir().unwrap();
    let plan = Plan::load(&write_pipeline(dir.path(), PIPELINE), &registry()).unwrap();
    let summary = grasp_engine::run(&plan, &quiet()).unwrap();
    assert!(summary.stages.iter().all(|s| s.outcome.label() == "done"));
    let (s, g) = read_output(&plan);
    // Exactly what the library gives (the stage adds only I/O), in input order.
    let (recs, by) = scenes(7);
    let (ls, lg, counts) = augment_scenes(&recs, &by, &small_params(5)).unwrap();
    assert_eq!(s, ls);
    assert_eq!(g, lg);
    assert!(
        counts.rects_dropped > 0,
        "the fixture should drop some rectangles"
    );
    let ids: std::collections::BTreeSet<&str> = s.iter().map(|r| r.scene_id.as_str()).collect();
    assert_eq!(ids.len(), s.len(), "scene ids are unique");
    assert_eq!(s[0].scene_id, "scene-000");
    assert!(s[0].augment_of.is_none() && s[1].augment_of.as_deref() == Some("scene-000"));
    // The log reports the drops.
    let runs: Vec<RunRecord> = grasp_io::read_records(&plan.workspace.runs_dir()).unwrap();
    let run = runs.iter().find(|r| r.stage == "aug").unwrap();
    let log = std::fs::read_to_string(plan.workspace.root().join(&run.log_path)).unwrap();
    let expect = format!("{} dropped", counts.rects_dropped);
    assert!(log.contains(&expect), "{log}");
    // A second run is fresh.
    let again = grasp_engine::run(&plan, &quiet()).unwrap();
    assert!(again.stages.iter().all(|s| s.outcome.label() == "skipped"));
}

#[test]
fn shards_merge_into_the_unsharded_result() {
    let dir = tempfile::tempdir().unwrap();
    let plan = Plan::load(&write_pipeline(dir.path(), PIPELINE), &registry()).unwrap();
    for i in 0..2 {
        let shard = Some(Shard { index: i, count: 2 });
        grasp_engine::run(&plan, &RunOptions { shard, ..quiet() }).unwrap();
    }
    grasp_engine::run(&plan, &quiet()).unwrap();
    let (mut s, mut g) = read_output(&plan);
    let (recs, by) = scenes(7);
    let (mut ls, mut lg, _) = augment_scenes(&recs, &by, &small_params(5)).unwrap();
    for v in [&mut s, &mut ls] {
        v.sort_by(|a, b| a.scene_id.cmp(&b.scene_id));
    }
    for v in [&mut g, &mut lg] {
        v.sort_by(|a, b| (&a.scene_id, a.grasp_index).cmp(&(&b.scene_id, b.grasp_index)));
    }
    assert_eq!(s, ls);
    assert_eq!(g, lg);
}

#[test]
fn params_are_validated_at_plan_time() {
    let dir = tempfile::tempdir().unwrap();
    let err = |yaml: &str| {
        Plan::load(&write_pipeline(dir.path(), yaml), &registry())
            .unwrap_err()
            .to_string()
    };
    let e = err(&PIPELINE.replace("copies: 3\n      include_originals: true", "copies: 0"));
    assert!(e.contains("nothing to write"), "{e}");
    let e = err(&PIPELINE.replace("saturation: 0.3", "saturatoin: 0.3"));
    assert!(e.contains("saturatoin"), "{e}");
    let e = err(&PIPELINE.replace(
        "output_size: [32, 32]",
        "output_size: [32, 32], zoom: [2, 1]",
    ));
    assert!(e.contains("transform.zoom"), "{e}");
    // Defaults are filled in and documented in the JSON Schema.
    let schema = registry()
        .get("augment")
        .unwrap()
        .params_schema()
        .to_string();
    assert!(
        schema.contains("include_originals") && schema.contains("depth_noise_sigma_m"),
        "{schema}"
    );
    let canonical = registry()
        .get("augment")
        .unwrap()
        .validate_params(
            &serde_json::json!({}),
            &BTreeMap::from([("src".into(), "scene_source".into())]),
        )
        .unwrap();
    assert_eq!(
        serde_json::from_value::<AugmentParams>(canonical).unwrap(),
        AugmentParams::default()
    );
}

#[test]
fn sampled_params_stay_in_their_ranges_and_survive_json() {
    let (recs, by) = scenes(1);
    let sample = decode_scene(&recs[0], &by[&recs[0].scene_id]).unwrap();
    let cfg = AugmentConfig {
        rotation_deg: [-30.0, 10.0],
        zoom: [0.9, 1.4],
        flip_h_prob: 0.0,
        flip_v_prob: 1.0,
        translate: 0.2,
        depth_holes: [1, 2],
        hue_deg: 15.0,
        ..AugmentConfig::default()
    };
    let c = grasp_augment::image_centre(sample.size());
    let crop = f64::from(sample.size()[0].min(sample.size()[1]));
    let mut holes_seen = std::collections::BTreeSet::new();
    for i in 0..300 {
        let mut rng = sample_rng(1, "s", i);
        let p = sample_params(&cfg, &sample, &mut rng);
        assert!((-30f64.to_radians()..10f64.to_radians()).contains(&p.rotation_rad));
        assert!((0.9..1.4).contains(&p.zoom));
        assert!(!p.flip_h && p.flip_v);
        assert!(
            (p.centre_px[0] - c[0]).abs() <= 0.2 * crop
                && (p.centre_px[1] - c[1]).abs() <= 0.2 * crop
        );
        assert!((0.8..1.2).contains(&p.photometric.brightness));
        assert!(p.photometric.hue_rad.abs() <= 15f64.to_radians());
        holes_seen.insert(p.depth.holes.len());
        let json = serde_json::to_string(&p).unwrap();
        let back: TransformParams = serde_json::from_str(&json).unwrap();
        assert_eq!(back, p, "{json}");
    }
    assert_eq!(holes_seen, [1, 2].into());
}

#[test]
fn centre_modes_use_the_mask_or_the_grasps() {
    let (recs, by) = scenes(1);
    let mut sample = decode_scene(&recs[0], &by[&recs[0].scene_id]).unwrap();
    let cfg = |centre| AugmentConfig {
        centre,
        ..AugmentConfig::resize_only([32, 32])
    };
    let mut rng = sample_rng(0, "s", 0);
    let at = |cfg: &AugmentConfig, s: &grasp_augment::Sample, rng: &mut rand_chacha::ChaCha8Rng| {
        sample_params(cfg, s, rng).centre_px
    };
    // The fixture's mask is the box |x − 24| < 10, |y − 20| < 8 of a 48×40 image.
    let m = at(&cfg(grasp_augment::CentreMode::Mask), &sample, &mut rng);
    assert!(
        (m[0] - 24.0).abs() < 1e-9 && (m[1] - 20.0).abs() < 1e-9,
        "{m:?}"
    );
    let g = at(&cfg(grasp_augment::CentreMode::Grasps), &sample, &mut rng);
    let n = sample.grasps.len() as f64;
    let mean = sample.grasps.iter().fold([0.0, 0.0], |a, s| {
        [a[0] + s.rect.x_px / n, a[1] + s.rect.y_px / n]
    });
    assert!((g[0] - mean[0]).abs() < 1e-9 && (g[1] - mean[1]).abs() < 1e-9);
    // Without a mask or grasps both fall back to the image centre.
    sample.mask = None;
    sample.grasps.clear();
    for mode in [
        grasp_augment::CentreMode::Mask,
        grasp_augment::CentreMode::Grasps,
    ] {
        assert_eq!(
            at(&cfg(mode), &sample, &mut rng),
            grasp_augment::image_centre(sample.size())
        );
    }
}
