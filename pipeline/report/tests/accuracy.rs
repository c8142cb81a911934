//! One accuracy definition (schemas/README.md): rectangle accuracy is over the images whose
//! scene has at least one positive ground-truth grasp; the others are left out. The trainer's
//! figure (grasp-train: `metrics::score` and `Tally`, the `metrics` table) and the SQL figure
//! (the `evaluate` stage's `matches` through `sql/heatmap.sql` and `sql/breakdowns.sql`, as
//! the report runs them) must agree on the same predictions.
//!
//! Two checks: hand-made predictions over scenes with several, no and only negative ground
//! truths; and a real `train` stage whose epoch-0 validation metrics are compared with the
//! SQL over the predictions it wrote in the same pass.

use crate::support;
use support::tables;

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use datafusion::datasource::MemTable;
use datafusion::prelude::SessionContext;
use grasp_engine::{Plan, Registry, RunOptions, StageContext, StageError, StageKind};
use grasp_eval::matches::{MatchOptions, compute_matches, ground_truth, to_batch};
use grasp_eval::queries::{BREAKDOWNS, HEATMAP};
use grasp_geom::{GraspRect, SuccessRule};
use grasp_report::frame::Frame;
use grasp_schema::{GraspRecord, PredictionRecord, Table};
use grasp_train::metrics::{Tally, score};
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};
use std::sync::Arc;

fn rect(g: &GraspRecord) -> GraspRect {
    GraspRect::new(g.x_px, g.y_px, g.width_px, g.jaw_px, g.theta_rad)
}

fn pred_rect(p: &PredictionRecord) -> GraspRect {
    GraspRect::new(p.x_px, p.y_px, p.width_px, p.jaw_px, p.theta_rad)
}

/// The trainer's tally of `preds`: each prediction scored against its scene's positive
/// rectangles, scenes without one skipped (as `trainer::score_batch` does).
fn trainer_tally(preds: &[PredictionRecord], grasps: &[GraspRecord]) -> (Tally, usize) {
    let rule = SuccessRule::default();
    let mut positives: HashMap<&str, Vec<GraspRect>> = HashMap::new();
    for g in grasps.iter().filter(|g| g.success) {
        positives.entry(&g.scene_id).or_default().push(rect(g));
    }
    let mut tally = Tally::default();
    let mut skipped = 0;
    for p in preds {
        match positives.get(p.scene_id.as_str()) {
            Some(gts) if !gts.is_empty() => tally.add(&score(&pred_rect(p), gts, &rule)),
            _ => skipped += 1,
        }
    }
    (tally, skipped)
}

/// The standard cell of `sql/heatmap.sql` and the mean best IoU of `sql/breakdowns.sql`
/// (dimension `source`) over `matches`, for one group: (`n_images`, `n_no_positive`,
/// `n_correct`, `accuracy`, `mean_best_iou`).
async fn sql_figures(
    ctx: &SessionContext,
    checkpoint: &str,
    subset: &str,
) -> (i64, i64, i64, Option<f64>, Option<f64>) {
    let where_ = format!("checkpoint = '{checkpoint}' AND subset = '{subset}'");
    let heat = format!(
        "SELECT n_images, n_no_positive, n_correct, accuracy FROM ({}) \
         WHERE t_iou = 0.25 AND t_ang = 30 AND {where_}",
        HEATMAP.sql
    );
    let f = Frame::new(grasp_eval::sql::run_query(ctx, &heat).await.unwrap());
    assert_eq!(f.len(), 1, "one group {checkpoint}/{subset}");
    let breakdown = format!(
        "SELECT n_images, n_no_positive, n_correct, accuracy, mean_best_iou FROM ({}) \
         WHERE dimension = 'source' AND {where_}",
        BREAKDOWNS.sql
    );
    let b = Frame::new(grasp_eval::sql::run_query(ctx, &breakdown).await.unwrap());
    assert_eq!(b.len(), 1, "one source");
    // The two queries count alike.
    for c in ["n_images", "n_no_positive", "n_correct"] {
        assert_eq!(f.i64(c), b.i64(c), "{c}: heatmap vs breakdowns");
    }
    assert_eq!(f.f64("accuracy"), b.f64("accuracy"));
    (
        f.i64("n_images")[0].unwrap(),
        f.i64("n_no_positive")[0].unwrap(),
        f.i64("n_correct")[0].unwrap(),
        f.f64("accuracy")[0],
        b.f64("mean_best_iou")[0],
    )
}

/// Registers `matches` (from `preds` and `grasps`, as the evaluate stage computes them) and
/// `scenes` (the columns `sql/breakdowns.sql` reads, one row per predicted scene) in a grasp
/// SQL session.
async fn session_over(preds: &[PredictionRecord], grasps: &[GraspRecord]) -> SessionContext {
    let matches = compute_matches(preds, &ground_truth(grasps, true), MatchOptions::default());
    let batch = to_batch(&matches).unwrap();
    let ctx = grasp_sql::session();
    ctx.register_table(
        "matches",
        Arc::new(MemTable::try_new(batch.schema(), vec![vec![batch]]).unwrap()),
    )
    .unwrap();
    let mut ids: Vec<&str> = preds.iter().map(|p| p.scene_id.as_str()).collect();
    ids.sort_unstable();
    ids.dedup();
    let values: Vec<String> = ids.iter().map(|id| format!("('{id}')")).collect();
    let sql = format!(
        "CREATE TABLE scenes AS
         SELECT column1 AS scene_id, 'fixture' AS source, concat('object-', column1) AS object_id,
                CASE WHEN true THEN NULL ELSE named_struct('gravity_mps2', 0.0, 'terrain', 'plane',
                  'sun_elevation_rad', 0.0) END AS sim
         FROM (VALUES {})",
        values.join(", ")
    );
    ctx.sql(&sql).await.unwrap().collect().await.unwrap();
    ctx
}

#[test]
fn trainer_and_sql_accuracy_agree_on_hand_made_predictions() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(14);
    let mut grasps = Vec::new();
    let mut preds = Vec::new();
    for s in 0..120u32 {
        let id = format!("s{s:03}");
        // Every 6th scene has no grasp rows, every 6th + 1 only a failed trial.
        let kind = s % 6;
        let n_pos = if kind < 2 { 0 } else { 1 + s % 4 };
        let centre = (rng.random_range(50.0..150.0), rng.random_range(50.0..150.0));
        for k in 0..n_pos + u32::from(kind == 1) {
            grasps.push(GraspRecord {
                scene_id: id.clone(),
                grasp_index: k,
                x_px: centre.0 + rng.random_range(-15.0..15.0),
                y_px: centre.1 + rng.random_range(-15.0..15.0),
                width_px: rng.random_range(20.0..60.0),
                jaw_px: rng.random_range(8.0..25.0),
                theta_rad: rng.random_range(-1.5..1.5),
                success: k < n_pos,
                label_source: "sim_trial".into(),
                score: None,
                trial: None,
            });
        }
        // A prediction near the scene's first rectangle (or the centre), with noise that makes
        // some right, some wrong on place or angle, and some of zero width.
        let base = grasps
            .iter()
            .rev()
            .find(|g| g.scene_id == id)
            .map_or(GraspRect::new(centre.0, centre.1, 40.0, 15.0, 0.0), rect);
        let width = if s % 11 == 0 {
            0.0
        } else {
            base.width_px * rng.random_range(0.7..1.3)
        };
        preds.push(PredictionRecord {
            run_id: "r".into(),
            phase: "finetune".into(),
            epoch: 3,
            checkpoint: "best".into(),
            subset: "val".into(),
            scene_id: id,
            x_px: base.x_px + rng.random_range(-12.0..12.0),
            y_px: base.y_px + rng.random_range(-12.0..12.0),
            width_px: width,
            jaw_px: base.jaw_px,
            theta_rad: grasp_geom::wrap_half_pi(
                base.theta_rad + rng.random_range(-45f64..45.0).to_radians(),
            ),
            score: None,
        });
    }
    let (tally, skipped) = trainer_tally(&preds, &grasps);
    assert_eq!(skipped, 40, "scenes without a positive");
    let rt = tokio::runtime::Runtime::new().unwrap();
    let (n, n_none, n_correct, acc, mean_iou) = rt.block_on(async {
        let ctx = session_over(&preds, &grasps).await;
        sql_figures(&ctx, "best", "val").await
    });
    assert_eq!((n as usize, n_none as usize), (tally.images, skipped));
    assert_eq!(n_correct as usize, tally.correct);
    // Not a trivial agreement: some right, some wrong.
    assert!(
        tally.correct > 10 && tally.correct + 10 < tally.images,
        "{tally:?}"
    );
    assert_eq!(acc, tally.accuracy());
    let (a, b) = (mean_iou.unwrap(), tally.mean_iou().unwrap());
    assert!((a - b).abs() < 1e-9, "mean IoU: SQL {a}, trainer {b}");
    // The old SQL rule (unlabelled scenes counted as wrong) would not agree.
    let old = n_correct as f64 / (n + n_none) as f64;
    assert!((old - tally.accuracy().unwrap()).abs() > 0.05);
}

// ------------------------------------------------------------------- the real train stage

#[derive(Debug, Default, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
struct SynthParams {
    /// Scene index → the only positive rectangle of that scene, `[x, y, width, jaw, θ]`.
    #[serde(default)]
    positives: BTreeMap<String, [f64; 5]>,
}

/// Synthetic bar scenes (grasp-train's `synth`), every fourth with its positives removed (only
/// the failed grasp stays), and optional positives replaced by given rectangles.
struct Synth;

const SCENES: usize = 40;
const SIZE: u32 = 64;

impl StageKind for Synth {
    type Params = SynthParams;
    const KIND: &'static str = "synth";
    const WRITES: &'static [grasp_engine::Output] = &[
        grasp_engine::Output::Table(grasp_schema::SCENES),
        grasp_engine::Output::Table(grasp_schema::GRASPS),
    ];
    fn reads(&self, _: &Self::Params) -> grasp_engine::Reads {
        grasp_engine::Reads::new()
    }
    fn describe(&self) -> &'static str {
        "test: synthetic bar scenes"
    }
    fn run(&self, p: &SynthParams, ctx: &StageContext) -> Result<(), StageError> {
        let items = grasp_train::synth::bar_scenes(SCENES, SIZE, 5);
        let mut scenes = Vec::new();
        let mut grasps = Vec::new();
        for (i, item) in items.into_iter().enumerate() {
            let given = p.positives.get(&item.scene.scene_id);
            let mut rows: Vec<GraspRecord> = item
                .grasps
                .into_iter()
                .filter(|g| !g.success || (i % 4 != 0 && given.is_none()))
                .collect();
            if let Some(&[x, y, w, j, t]) = given {
                let mut g = rows[0].clone();
                (g.grasp_index, g.success) = (100, true);
                (g.x_px, g.y_px, g.width_px, g.jaw_px, g.theta_rad) = (x, y, w, j, t);
                rows.push(g);
            }
            grasps.extend(rows);
            scenes.push(item.scene);
        }
        let mut w = ctx.writer(Table::Scenes)?;
        w.write_records(&scenes)?;
        w.finish()?;
        let mut w = ctx.writer(Table::Grasps)?;
        w.write_records(&grasps)?;
        w.finish()?;
        Ok(())
    }
}

fn registry() -> Registry {
    let mut r = Registry::new();
    r.register(Synth)
        .register(grasp_ingest::stage::SplitStage)
        .register(grasp_train::Train)
        .register(grasp_eval::EvaluateStage);
    r
}

fn run_pipeline(dir: &Path, positives: &BTreeMap<String, [f64; 5]>) -> Plan {
    let given = serde_json::to_string(positives).unwrap();
    let yaml = format!(
        "workspace: ws
stages:
  synth: {{ kind: synth, params: {{ positives: {given} }} }}
  splits: {{ kind: split, inputs: [synth], params: {{ scheme: object_wise, k: 2, seed: 3 }} }}
  train:
    kind: train
    inputs: [synth, splits]
    params: {{ arch: {{ custom: {{ block: basic, layers: [1, 1, 1, 1], planes: 4 }} }}, image_size: 32,
              head_hidden: 8, epochs: 1, batch_size: 8, tensorboard: false,
              split: {{ scheme: object_wise_2fold, fold: 0 }}, seed: 1 }}
  evaluate: {{ kind: evaluate, inputs: [train, synth], params: {{ raster_iou: false }} }}
"
    );
    let path = dir.join("pipeline.yaml");
    std::fs::write(&path, yaml).unwrap();
    let plan = Plan::load(&path, &registry()).unwrap();
    grasp_engine::run(
        &plan,
        &RunOptions {
            quiet: true,
            ..RunOptions::default()
        },
    )
    .unwrap();
    plan
}

/// A session over the committed outputs of `stages`.
async fn session(plan: &Plan, stages: &[&str]) -> SessionContext {
    let inputs: Vec<grasp_engine::InputOutput> = stages
        .iter()
        .map(|s| {
            let manifest = plan.workspace.read_manifest(s).unwrap().expect("committed");
            grasp_engine::InputOutput {
                stage: (*s).into(),
                kind: (*s).into(),
                dir: plan.workspace.output_dir(s).join(&manifest.version),
                manifest,
            }
        })
        .collect();
    grasp_eval::sql::session_for_inputs(&inputs, &tables())
        .await
        .unwrap()
        .0
}

/// The train stage's epoch-0 validation accuracy and mean IoU (`metrics`), the SQL figures
/// over its epoch-0 validation predictions (checkpoint `first`, the same pass), and those
/// predictions.
async fn both_figures(
    plan: &Plan,
) -> (
    (Option<f64>, Option<f64>),
    (i64, i64, i64, Option<f64>, Option<f64>),
    Vec<(String, [f64; 5])>,
) {
    let ctx = session(plan, &["synth", "train", "evaluate"]).await;
    let m = Frame::new(
        grasp_eval::sql::run_query(
            &ctx,
            "SELECT accuracy, mean_iou FROM metrics WHERE epoch = 0 AND subset = 'val'",
        )
        .await
        .unwrap(),
    );
    assert_eq!(m.len(), 1);
    let sql = sql_figures(&ctx, "first", "val").await;
    let p = Frame::new(
        grasp_eval::sql::run_query(
            &ctx,
            "SELECT scene_id, x_px, y_px, width_px, jaw_px, theta_rad FROM predictions \
             WHERE checkpoint = 'first' AND subset = 'val' ORDER BY scene_id",
        )
        .await
        .unwrap(),
    );
    let col = |c: &str| p.f64(c);
    let (x, y, w, j, t) = (
        col("x_px"),
        col("y_px"),
        col("width_px"),
        col("jaw_px"),
        col("theta_rad"),
    );
    let preds = p
        .str("scene_id")
        .into_iter()
        .enumerate()
        .map(|(i, id)| {
            (
                id,
                [
                    x[i].unwrap(),
                    y[i].unwrap(),
                    w[i].unwrap(),
                    j[i].unwrap(),
                    t[i].unwrap(),
                ],
            )
        })
        .collect();
    ((m.f64("accuracy")[0], m.f64("mean_iou")[0]), sql, preds)
}

#[test]
fn the_train_stage_and_the_sql_report_the_same_accuracy() {
    let dir = tempfile::tempdir().unwrap();
    let rt = tokio::runtime::Runtime::new().unwrap();
    // Run 1: whatever the barely trained model predicts.
    let plan = run_pipeline(dir.path(), &BTreeMap::new());
    let ((acc, iou), (n, n_none, n_correct, sql_acc, sql_iou), preds) =
        rt.block_on(both_figures(&plan));
    assert!(
        n > 0 && n_none > 0,
        "val has labelled and unlabelled scenes"
    );
    assert_eq!(acc, sql_acc, "{n_correct} of {n}");
    let (a, b) = (iou.unwrap(), sql_iou.unwrap());
    assert!((a - b).abs() < 1e-4, "mean IoU: trainer {a}, SQL {b}");
    // Run 2: the same model (val labels do not change training), with the predictions
    // themselves as the only positive of every other labelled val scene: those are right, so
    // the accuracy is well above 0 and its denominator decides the number.
    let labelled: Vec<String> = rt.block_on(async {
        let ctx = session(&plan, &["synth"]).await;
        let f = Frame::new(
            grasp_eval::sql::run_query(
                &ctx,
                "SELECT DISTINCT scene_id FROM grasps WHERE success ORDER BY scene_id",
            )
            .await
            .unwrap(),
        );
        f.str("scene_id")
    });
    let given: BTreeMap<String, [f64; 5]> = preds
        .iter()
        // A prediction of (near) zero width matches nothing, not even itself.
        .filter(|(id, r)| labelled.contains(id) && r[2] > 1e-3 && r[3] > 1e-3)
        .step_by(2)
        .map(|(id, r)| (id.clone(), *r))
        .collect();
    assert!(
        given.len() >= 2,
        "{} usable predictions of {}",
        given.len(),
        preds.len()
    );
    let plan = run_pipeline(dir.path(), &given);
    let ((acc2, iou2), (n2, n_none2, n_correct2, sql_acc2, sql_iou2), preds2) =
        rt.block_on(both_figures(&plan));
    assert_eq!(
        preds2, preds,
        "training does not depend on the validation labels"
    );
    assert_eq!((n2, n_none2), (n, n_none));
    assert!(n_correct2 as usize >= given.len(), "{n_correct2} correct");
    assert_eq!(acc2, sql_acc2, "{n_correct2} of {n2}");
    let (a, b) = (iou2.unwrap(), sql_iou2.unwrap());
    assert!((a - b).abs() < 1e-4, "mean IoU: trainer {a}, SQL {b}");
    // Counting the unlabelled scenes as wrong, as the SQL once did, gives another number.
    let old = n_correct2 as f64 / (n2 + n_none2) as f64;
    assert!(
        (old - acc2.unwrap()).abs() > 0.01,
        "old {old}, trainer {acc2:?}"
    );
}
