//! The `evaluate` stage in a real pipeline, with test-only stage kinds writing fixture
//! `grasps` and `predictions`, and the heatmap query over its output.

use std::path::Path;

use grasp_engine::{Plan, Registry, RunOptions, StageContext, StageError, StageKind};
use grasp_eval::{EvaluateStage, MATCHES, MatchRecord};
use grasp_geom::{GraspRect, SuccessRule};
use grasp_schema::{GraspRecord, PredictionRecord, Table};
use serde::{Deserialize, Serialize};

#[derive(Debug, Default, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
struct NoParams {}

fn gt(scene: &str, i: u32, x: f64, theta_deg: f64, success: bool) -> GraspRecord {
    GraspRecord {
        scene_id: scene.into(),
        grasp_index: i,
        x_px: x,
        y_px: 100.0,
        width_px: 60.0,
        jaw_px: 20.0,
        theta_rad: theta_deg.to_radians(),
        success,
        label_source: "dataset".into(),
        score: None,
        trial: None,
    }
}

fn pred(scene: &str, checkpoint: &str, x: f64, theta_deg: f64) -> PredictionRecord {
    PredictionRecord {
        run_id: "run-a".into(),
        phase: "full".into(),
        epoch: if checkpoint == "first" { 0 } else { 9 },
        checkpoint: checkpoint.into(),
        subset: "val".into(),
        scene_id: scene.into(),
        x_px: x,
        y_px: 100.0,
        width_px: 60.0,
        jaw_px: 20.0,
        theta_rad: theta_deg.to_radians(),
        score: Some(0.5),
    }
}

fn fixture_grasps() -> Vec<GraspRecord> {
    vec![
        gt("s1", 0, 100.0, 0.0, true),
        gt("s1", 1, 100.0, 90.0, true),
        gt("s1", 2, 300.0, 0.0, false),
        gt("s2", 0, 100.0, 45.0, true),
        gt("s3", 0, 100.0, 0.0, false), // negatives only: no ground truth
    ]
}

fn fixture_predictions() -> Vec<PredictionRecord> {
    vec![
        // last: s1 right (5 px, 10°), s2 wrong angle (45° off), s3 no ground truth.
        pred("s1", "last", 105.0, 10.0),
        pred("s2", "last", 100.0, 0.0),
        pred("s3", "last", 100.0, 0.0),
        // first: s1 wrong place (far), s2 right.
        pred("s1", "first", 200.0, 0.0),
        pred("s2", "first", 100.0, 40.0),
    ]
}

struct Labels;
impl StageKind for Labels {
    type Params = NoParams;
    const KIND: &'static str = "labels";
    const WRITES: &'static [grasp_engine::Output] =
        &[grasp_engine::Output::Table(grasp_schema::GRASPS)];
    fn reads(&self, _: &Self::Params) -> grasp_engine::Reads {
        grasp_engine::Reads::new()
    }
    fn describe(&self) -> &'static str {
        "test: fixture grasps"
    }
    fn run(&self, _: &NoParams, ctx: &StageContext) -> Result<(), StageError> {
        let mut w = ctx.writer(Table::Grasps)?;
        w.write_records(&fixture_grasps())?;
        w.finish()?;
        Ok(())
    }
}

struct Model;
impl StageKind for Model {
    type Params = NoParams;
    const KIND: &'static str = "model";
    const WRITES: &'static [grasp_engine::Output] =
        &[grasp_engine::Output::Table(grasp_schema::PREDICTIONS)];
    fn reads(&self, _: &Self::Params) -> grasp_engine::Reads {
        grasp_engine::Reads::new()
    }
    fn describe(&self) -> &'static str {
        "test: fixture predictions"
    }
    fn run(&self, _: &NoParams, ctx: &StageContext) -> Result<(), StageError> {
        let mut w = ctx.writer(Table::Predictions)?;
        w.write_records(&fixture_predictions())?;
        w.finish()?;
        Ok(())
    }
}

fn registry() -> Registry {
    let mut r = Registry::new();
    r.register(Labels).register(Model).register(EvaluateStage);
    r
}

fn run(dir: &Path, evaluate_params: &str) -> Plan {
    let yaml = format!(
        "workspace: ws\nstages:\n  labels: {{ kind: labels }}\n  model: {{ kind: model }}\n  evaluate: {{ kind: evaluate, inputs: [model, labels], params: {evaluate_params} }}\n"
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

fn read_matches(plan: &Plan) -> Vec<MatchRecord> {
    let m = plan.workspace.read_manifest("evaluate").unwrap().unwrap();
    let dir = plan
        .workspace
        .output_dir("evaluate")
        .join(&m.version)
        .join(MATCHES.name);
    // A table like every other: the manifest lists it, with its rows.
    assert!(m.tables.contains_key(MATCHES.name), "{:?}", m.tables);
    let mut rows = Vec::new();
    for part in grasp_io::list_parts(&dir).unwrap() {
        let file = std::fs::File::open(part).unwrap();
        let reader =
            parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(file).unwrap();
        let kv = reader
            .metadata()
            .file_metadata()
            .key_value_metadata()
            .unwrap()
            .clone();
        assert!(
            kv.iter()
                .any(|k| k.key == "grasp.table" && k.value.as_deref() == Some("matches"))
        );
        for b in reader.build().unwrap() {
            rows.extend(grasp_eval::matches::from_batch(&b.unwrap()).unwrap());
        }
    }
    rows
}

#[test]
fn evaluate_writes_every_prediction_against_every_positive() {
    let dir = tempfile::tempdir().unwrap();
    let plan = run(dir.path(), "{}");
    let rows = read_matches(&plan);
    // last: s1 × 2 positives, s2 × 1, s3 × 1 NULL row; first: 2 + 1.
    assert_eq!(rows.len(), 7);
    let s3: Vec<_> = rows.iter().filter(|r| r.scene_id == "s3").collect();
    assert_eq!(s3.len(), 1);
    assert_eq!((s3[0].grasp_index, s3[0].iou), (None, None));
    let s1_last: Vec<_> = rows
        .iter()
        .filter(|r| r.scene_id == "s1" && r.checkpoint == "last")
        .collect();
    assert_eq!(
        s1_last.iter().map(|r| r.grasp_index).collect::<Vec<_>>(),
        [Some(0), Some(1)]
    );
    assert!((s1_last[0].angle_diff_deg.unwrap() - 10.0).abs() < 1e-9);
    assert!((s1_last[1].angle_diff_deg.unwrap() - 80.0).abs() < 1e-9);
    assert!(s1_last.iter().all(|r| r.iou_raster.is_some()));

    // The heatmap query over the stage's output, as the report stage runs it, agrees with the
    // geometry crate's success rule at the standard cell.
    let m = plan.workspace.read_manifest("evaluate").unwrap().unwrap();
    let input = grasp_engine::InputOutput {
        stage: "evaluate".into(),
        kind: "evaluate".into(),
        dir: plan.workspace.output_dir("evaluate").join(&m.version),
        manifest: m,
    };
    let rt = tokio::runtime::Runtime::new().unwrap();
    let batches = rt.block_on(async {
        let (ctx, tables) = grasp_eval::sql::session_for_inputs(&[input], &[grasp_schema::PREDICTIONS, MATCHES])
            .await
            .unwrap();
        assert!(tables.contains(MATCHES.name));
        let sql = format!(
            "SELECT checkpoint, n_images, n_no_positive, n_correct FROM ({}) WHERE t_iou = 0.25 AND t_ang = 30 ORDER BY checkpoint",
            grasp_eval::queries::HEATMAP.sql
        );
        grasp_eval::sql::run_query(&ctx, &sql).await.unwrap()
    });
    let text = arrow::util::pretty::pretty_format_batches(&batches)
        .unwrap()
        .to_string();
    let rule = SuccessRule::default();
    let rect = |r: &GraspRecord| GraspRect::new(r.x_px, r.y_px, r.width_px, r.jaw_px, r.theta_rad);
    let grasps = fixture_grasps();
    // (images with a positive ground truth, correct ones) per checkpoint: s3 has only a
    // negative, so it is not scored (schemas/README.md's accuracy rule).
    let scored = |ck: &str| {
        let mut n = (0, 0);
        for p in fixture_predictions().iter().filter(|p| p.checkpoint == ck) {
            let gts: Vec<GraspRect> = grasps
                .iter()
                .filter(|g| g.success && g.scene_id == p.scene_id)
                .map(rect)
                .collect();
            if gts.is_empty() {
                continue;
            }
            n.0 += 1;
            n.1 += usize::from(rule.is_correct(
                &GraspRect::new(p.x_px, p.y_px, p.width_px, p.jaw_px, p.theta_rad),
                &gts,
            ));
        }
        n
    };
    assert_eq!((scored("first"), scored("last")), ((2, 1), (2, 1)));
    assert!(
        text.contains("| first      | 2        | 0             | 1         |"),
        "{text}"
    );
    assert!(
        text.contains("| last       | 2        | 1             | 1         |"),
        "{text}"
    );
}

#[test]
fn params_choose_raster_and_negatives() {
    let dir = tempfile::tempdir().unwrap();
    let plan = run(dir.path(), "{ raster_iou: false, positives_only: false }");
    let rows = read_matches(&plan);
    // last: s1 × 3, s2 × 1, s3 × 1 (its negative now counts); first: 3 + 1.
    assert_eq!(rows.len(), 9);
    assert!(
        rows.iter()
            .all(|r| r.iou_raster.is_none() && r.iou.is_some())
    );
    // Unknown params are refused when the pipeline is planned.
    let path = dir.path().join("bad.yaml");
    std::fs::write(
        &path,
        "workspace: ws2\nstages:\n  m: { kind: model }\n  e: { kind: evaluate, inputs: [m], params: { raster: true } }\n",
    )
    .unwrap();
    let err = Plan::load(&path, &registry()).unwrap_err().to_string();
    assert!(err.contains("raster"), "{err}");
}
