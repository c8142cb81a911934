//! The `report` stage in real pipelines: the real sample data ingested (Jacquard, Cornell,
//! GraspNet, as in the quickstart), split, a test-only `fake_train` stage writing predictions
//! (ground truth plus seeded noise that shrinks over the checkpoints) and metrics, the
//! `evaluate` stage, and the report over all of them.
//!
//! With `GRASP_REPORT_OUT=DIR` the full report is copied to DIR, for
//! `tests/browser/check_report.sh DIR shot.png`.

use crate::support;
use support::tables;

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use grasp_engine::{Plan, Registry, RunOptions, StageContext, StageError, StageKind};
use grasp_eval::EvaluateStage;
use grasp_report::ReportStage;
use grasp_schema::{GraspRecord, MetricRecord, PredictionRecord, SceneRecord, SplitRecord, Table};
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

/// The shared sample data (see [`grasp_io::sample_data`]), made absolute.
fn sample_data() -> Option<PathBuf> {
    grasp_io::sample_data::root_with("jacquard").map(|d| d.canonicalize().unwrap())
}

#[derive(Debug, Default, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
struct FakeTrainParams {
    #[serde(default)]
    seed: u64,
    /// The run id of the predictions and metrics (default `fake-run`).
    #[serde(default)]
    run: Option<String>,
}

/// A stand-in for the train stage: per scene of fold 0 (train or val), a prediction at each
/// checkpoint (first = epoch 0, middle = 4, last = 9): a positive ground-truth rectangle moved
/// and turned by noise that shrinks from checkpoint to checkpoint (scenes without labels get
/// the image centre); and metrics for two phases (head 0–3, full 4–9) that improve.
struct FakeTrain;

impl StageKind for FakeTrain {
    type Params = FakeTrainParams;
    const KIND: &'static str = "fake_train";
    const WRITES: &'static [grasp_engine::Output] = &[
        grasp_engine::Output::Table(grasp_schema::PREDICTIONS),
        grasp_engine::Output::Table(grasp_schema::METRICS),
    ];
    fn reads(&self, _: &Self::Params) -> grasp_engine::Reads {
        grasp_engine::Reads::new()
    }
    fn describe(&self) -> &'static str {
        "test: predictions and metrics from noisy ground truth"
    }
    fn run(&self, p: &FakeTrainParams, ctx: &StageContext) -> Result<(), StageError> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(p.seed);
        let run_id = p.run.clone().unwrap_or_else(|| "fake-run".into());
        let mut scenes: Vec<(String, u32, u32)> = Vec::new();
        for dir in ctx.input_tables(Table::Scenes) {
            let rows: Vec<SceneRecord> = grasp_io::read_records(&dir)?;
            scenes.extend(
                rows.into_iter()
                    .map(|s| (s.scene_id, s.width_px, s.height_px)),
            );
        }
        scenes.sort();
        let mut gt: HashMap<String, Vec<GraspRecord>> = HashMap::new();
        for dir in ctx.input_tables(Table::Grasps) {
            for g in grasp_io::read_records::<GraspRecord>(&dir)? {
                if g.success {
                    gt.entry(g.scene_id.clone()).or_default().push(g);
                }
            }
        }
        let mut subset: HashMap<String, String> = HashMap::new();
        for dir in ctx.input_tables(Table::Splits) {
            for s in grasp_io::read_records::<SplitRecord>(&dir)? {
                if s.fold == 0 {
                    subset.insert(s.scene_id, s.subset);
                }
            }
        }
        let mut preds = Vec::new();
        for (checkpoint, epoch, phase, pos_px, angle_deg) in [
            ("first", 0u32, "head", 60.0, 50.0),
            ("middle", 4, "full", 20.0, 20.0),
            ("last", 9, "full", 6.0, 8.0),
        ] {
            for (id, w, h) in &scenes {
                let base = match gt.get(id) {
                    Some(g) => g[rng.random_range(0..g.len())].clone(),
                    None => GraspRecord {
                        scene_id: id.clone(),
                        grasp_index: 0,
                        x_px: f64::from(*w) / 2.0,
                        y_px: f64::from(*h) / 2.0,
                        width_px: f64::from(*w) / 8.0,
                        jaw_px: f64::from(*w) / 24.0,
                        theta_rad: 0.0,
                        success: true,
                        label_source: "none".into(),
                        score: None,
                        trial: None,
                    },
                };
                let mut noise = |s: f64| (rng.random::<f64>() * 2.0 - 1.0) * s;
                preds.push(PredictionRecord {
                    run_id: run_id.clone(),
                    phase: phase.into(),
                    epoch,
                    checkpoint: checkpoint.into(),
                    subset: subset.get(id).cloned().unwrap_or_else(|| "train".into()),
                    scene_id: id.clone(),
                    x_px: base.x_px + noise(pos_px),
                    y_px: base.y_px + noise(pos_px),
                    width_px: base.width_px * (1.0 + noise(0.3)),
                    jaw_px: base.jaw_px * (1.0 + noise(0.3)),
                    theta_rad: grasp_geom::wrap_half_pi(
                        base.theta_rad + noise(angle_deg).to_radians(),
                    ),
                    score: Some(0.5),
                });
            }
        }
        let mut w = ctx.writer(Table::Predictions)?;
        w.write_records(&preds)?;
        w.finish()?;
        let mut metrics = Vec::new();
        for epoch in 0..10u32 {
            let phase = if epoch < 4 { "head" } else { "full" };
            for (subset, gap) in [("train", 0.0), ("val", 0.08)] {
                let e = f64::from(epoch);
                let mse = 0.5 * (-0.3 * e).exp() + gap * 0.5 + 0.02;
                metrics.push(MetricRecord {
                    run_id: run_id.clone(),
                    phase: phase.into(),
                    epoch,
                    subset: subset.into(),
                    loss: (subset == "train").then_some(mse * 1.3),
                    mse: Some(mse),
                    rmse: Some(mse.sqrt()),
                    mean_iou: Some(0.7 - 0.5 * (-0.35 * e).exp() - gap),
                    mean_angle_err_deg: Some(8.0 + 30.0 * (-0.4 * e).exp() + gap * 40.0),
                    accuracy: Some(0.95 - 0.8 * (-0.4 * e).exp() - gap),
                    lr: Some(1e-3),
                    seconds: Some(1.0),
                    images_per_s: Some(100.0),
                });
            }
        }
        let mut w = ctx.writer(Table::Metrics)?;
        w.write_records(&metrics)?;
        w.finish()?;
        Ok(())
    }
}

/// A stand-in for the execute stage: the `last` checkpoint's predictions "executed", lifted
/// when the prediction lies within 10 px of the image's ground truth or, for one in five
/// others, by luck, so both kinds of disagreement occur.
struct FakeExecute;

impl StageKind for FakeExecute {
    type Params = FakeTrainParams;
    const KIND: &'static str = "fake_execute";
    const WRITES: &'static [grasp_engine::Output] =
        &[grasp_engine::Output::Table(grasp_trials::EXECUTIONS)];
    fn reads(&self, _: &Self::Params) -> grasp_engine::Reads {
        grasp_engine::Reads::new()
    }
    fn describe(&self) -> &'static str {
        "test: executions from predictions"
    }
    fn run(&self, p: &FakeTrainParams, ctx: &StageContext) -> Result<(), StageError> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(p.seed);
        let mut gt: HashMap<String, Vec<GraspRecord>> = HashMap::new();
        for dir in ctx.input_tables(Table::Grasps) {
            for g in grasp_io::read_records::<GraspRecord>(&dir)? {
                gt.entry(g.scene_id.clone()).or_default().push(g);
            }
        }
        let mut rows = Vec::new();
        for dir in ctx.input_tables(Table::Predictions) {
            for q in grasp_io::read_records::<PredictionRecord>(&dir)? {
                if q.checkpoint != "last" {
                    continue;
                }
                let near = gt.get(&q.scene_id).is_some_and(|g| {
                    g.iter()
                        .any(|g| (g.x_px - q.x_px).hypot(g.y_px - q.y_px) < 10.0)
                });
                let executed = gt.contains_key(&q.scene_id);
                let success = executed && (near || rng.random::<f64>() < 0.2);
                rows.push(grasp_trials::ExecutionRecord {
                    run_id: q.run_id,
                    phase: q.phase,
                    epoch: q.epoch,
                    checkpoint: q.checkpoint,
                    subset: q.subset,
                    scene_id: q.scene_id,
                    x_px: q.x_px,
                    y_px: q.y_px,
                    width_px: q.width_px,
                    jaw_px: q.jaw_px,
                    theta_rad: q.theta_rad,
                    score: q.score,
                    executed,
                    error: (!executed).then(|| "not a simulated scene".into()),
                    success,
                    opening_m: 0.05,
                    opening_at_close_m: 0.02,
                    grasp_depth_m: Some(0.4),
                    yaw_rad: q.theta_rad,
                    contact_left: success,
                    contact_right: success,
                    lifted_height_m: if success { 0.1 } else { 0.0 },
                    steps: 480,
                    simulated_to: executed.then(|| "end".into()),
                });
            }
        }
        let mut w = ctx.writer(grasp_trials::EXECUTIONS)?;
        w.write_rows(&rows)?;
        w.finish()?;
        Ok(())
    }
}

/// A stand-in for the label stage: five trials per scene of its input (`sim_trial`; the scenes
/// stay the input's, as `label` leaves them to `simulate`): four of the reference's
/// random sampler, the first lifted, so the random-trial baseline is 25 %, and one antipodal
/// proposal, not lifted, which the baseline leaves out (every sampler: 20 %).
struct FakeLabel;

impl StageKind for FakeLabel {
    type Params = FakeTrainParams;
    const KIND: &'static str = "fake_label";
    const WRITES: &'static [grasp_engine::Output] =
        &[grasp_engine::Output::Table(grasp_schema::GRASPS)];
    fn reads(&self, _: &Self::Params) -> grasp_engine::Reads {
        grasp_engine::Reads::new().required(grasp_schema::SCENES.name)
    }
    fn describe(&self) -> &'static str {
        "test: trial grasps of its input's scenes"
    }
    fn run(&self, _: &FakeTrainParams, ctx: &StageContext) -> Result<(), StageError> {
        let mut scenes = Vec::new();
        for dir in ctx.input_tables(Table::Scenes) {
            scenes.extend(grasp_io::read_records::<SceneRecord>(&dir)?);
        }
        let trials: Vec<GraspRecord> = scenes
            .iter()
            .flat_map(|s| {
                (0..5u32).map(|k| GraspRecord {
                    scene_id: s.scene_id.clone(),
                    grasp_index: 10_000 + k,
                    x_px: f64::from(s.width_px) / 2.0,
                    y_px: f64::from(s.height_px) / 2.0,
                    width_px: 40.0,
                    jaw_px: 12.0,
                    theta_rad: 0.3 * f64::from(k),
                    success: k == 0,
                    label_source: "sim_trial".into(),
                    score: None,
                    trial: Some(grasp_schema::TrialDetails {
                        opening_m: 0.08,
                        grasp_depth_m: 0.4,
                        contact_left: k == 0,
                        contact_right: k == 0,
                        lifted_height_m: if k == 0 { 0.1 } else { 0.0 },
                        steps: 300,
                        seed: u64::from(k),
                        // The last trial of each scene is an antipodal proposal: no baseline.
                        sampler: if k == 4 { "antipodal" } else { "reference" }.into(),
                        simulated_to: if k == 0 { "end" } else { "close" }.into(),
                    }),
                })
            })
            .collect();
        let mut w = ctx.writer(Table::Grasps)?;
        w.write_records(&trials)?;
        w.finish()?;
        Ok(())
    }
}

/// A stand-in for a search stage: a `trials` table of a 2-parameter study with complete, pruned
/// and failed trials (objective = 1 − (log10 lr + 3.5)² − dropout).
struct FakeSearch;

impl StageKind for FakeSearch {
    type Params = FakeTrainParams;
    const KIND: &'static str = "fake_search";
    const WRITES: &'static [grasp_engine::Output] =
        &[grasp_engine::Output::Table(grasp_search::TRIALS)];
    fn reads(&self, _: &Self::Params) -> grasp_engine::Reads {
        grasp_engine::Reads::new()
    }
    fn describe(&self) -> &'static str {
        "test: a trials table"
    }
    fn run(&self, p: &FakeTrainParams, ctx: &StageContext) -> Result<(), StageError> {
        use grasp_search::{TrialParam, TrialRecord, TrialState};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(p.seed);
        let rows: Vec<TrialRecord> = (0..12u32)
            .map(|i| {
                let lr: f64 = 10f64.powf(rng.random_range(-5.0..-2.0));
                let dropout: f64 = rng.random_range(0.0..0.5);
                let y = 1.0 - (lr.log10() + 3.5).powi(2) - dropout;
                let state = match i % 6 {
                    4 => TrialState::Pruned,
                    5 if i == 5 => TrialState::Failed,
                    _ => TrialState::Complete,
                };
                TrialRecord {
                    study: "tune".into(),
                    trial_id: i,
                    state,
                    params_json: format!(r#"{{"optimizer.lr":{lr},"dropout":{dropout}}}"#),
                    params: vec![
                        TrialParam {
                            name: "dropout".into(),
                            kind: "float".into(),
                            value: dropout,
                            label: format!("{dropout:.3}"),
                        },
                        TrialParam {
                            name: "optimizer.lr".into(),
                            kind: "float".into(),
                            value: lr,
                            label: format!("{lr:.2e}"),
                        },
                    ],
                    intermediate: vec![y * 0.5, y],
                    objective: (state == TrialState::Complete).then_some(y),
                    direction: "maximize".into(),
                    seconds: 1.0,
                    seed: u64::from(i),
                    sampler: "tpe".into(),
                    error: (state == TrialState::Failed).then(|| "loss is NaN".into()),
                }
            })
            .collect();
        let mut w = ctx.writer(grasp_search::TRIALS)?;
        w.write_rows(&rows)?;
        w.finish()?;
        Ok(())
    }
}

fn registry() -> Registry {
    let mut r = Registry::new();
    r.register(FakeSearch);
    r.register(grasp_ingest::stage::IngestStage)
        .register(grasp_ingest::stage::SplitStage)
        .register(FakeTrain)
        .register(FakeExecute)
        .register(FakeLabel)
        .register(EvaluateStage)
        .register(ReportStage);
    r
}

fn run(dir: &Path, yaml: &str) -> Plan {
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

fn output_dir(plan: &Plan, stage: &str) -> PathBuf {
    let m = plan
        .workspace
        .read_manifest(stage)
        .unwrap()
        .expect("committed");
    plan.workspace.output_dir(stage).join(m.version)
}

#[derive(Debug, Deserialize)]
struct Fig {
    section: String,
    kind: String,
    title: String,
    png: String,
    svg: Option<String>,
    sql: Vec<String>,
}

fn figures(report: &Path) -> Vec<Fig> {
    serde_json::from_str(&std::fs::read_to_string(report.join("figures.json")).unwrap()).unwrap()
}

fn check_files(report: &Path, figs: &[Fig]) {
    let html = std::fs::read_to_string(report.join("index.html")).unwrap();
    for f in figs {
        let png = image::open(report.join(&f.png)).unwrap_or_else(|e| panic!("{}: {e}", f.png));
        assert!(
            png.width() >= 400 && png.height() >= 300,
            "{} is {}×{}",
            f.png,
            png.width(),
            png.height()
        );
        // Not a blank canvas: many distinct colours.
        let rgb = png.to_rgb8();
        let distinct: std::collections::HashSet<[u8; 3]> =
            rgb.pixels().step_by(7).map(|p| p.0).collect();
        assert!(
            distinct.len() > 20,
            "{} looks blank ({} colours)",
            f.png,
            distinct.len()
        );
        assert!(
            html.contains(&format!("<img src=\"{}\"", f.png)),
            "{} not in the page",
            f.png
        );
        if let Some(svg) = &f.svg {
            let text = std::fs::read_to_string(report.join(svg)).unwrap();
            assert!(
                text.starts_with("<svg") && text.trim_end().ends_with("</svg>"),
                "{svg}"
            );
            assert!(text.contains("<text"), "{svg} has no text");
        }
        assert!(!f.sql.is_empty(), "{} has no SQL", f.title);
    }
    // Every image the page references exists; the SQL is there, collapsed.
    for src in html.split("<img src=\"").skip(1) {
        let name = &src[..src.find('"').unwrap()];
        assert!(
            report.join(name).is_file(),
            "{name} is referenced but missing"
        );
    }
    assert!(html.contains("<details><summary>SQL: "));
    assert!(!html.contains("http://") && !html.contains("https://"));
}

#[test]
fn report_of_the_whole_chain_has_every_section_and_plot() {
    let Some(data) = sample_data() else { return };
    let dir = tempfile::tempdir().unwrap();
    let yaml = format!(
        "workspace: ws
stages:
  jacquard: {{ kind: ingest, params: {{ format: jacquard, root: {d}/jacquard/Jacquard_Samples/Samples }} }}
  cornell: {{ kind: ingest, params: {{ format: cornell, root: {d}/cornell }} }}
  graspnet: {{ kind: ingest, params: {{ format: graspnet, root: {d}/graspnet/doc/example_data, batch_size: 4 }} }}
  splits: {{ kind: split, inputs: [jacquard, cornell, graspnet], params: {{ scheme: object_wise, k: 2, seed: 7 }} }}
  train: {{ kind: fake_train, inputs: [jacquard, cornell, graspnet, splits], params: {{ seed: 3 }} }}
  other: {{ kind: fake_train, inputs: [jacquard, splits], params: {{ seed: 4, run: other-run }} }}
  label: {{ kind: fake_label, inputs: [jacquard] }}
  evaluate: {{ kind: evaluate, inputs: [train, jacquard] }}
  execute: {{ kind: fake_execute, inputs: [train, jacquard] }}
  tune: {{ kind: fake_search }}
  report:
    kind: report
    inputs: [jacquard, cornell, graspnet, splits, train, other, label, evaluate, execute, tune]
    params: {{ title: Report test, samples: 8, overlays: 8, tile_px: 192 }}
",
        d = data.display()
    );
    let plan = run(dir.path(), &yaml);
    let report = output_dir(&plan, "report").join("report");
    let figs = figures(&report);
    let mut kinds: BTreeMap<(String, String), usize> = BTreeMap::new();
    for f in &figs {
        *kinds
            .entry((f.section.clone(), f.kind.clone()))
            .or_default() += 1;
    }
    let count = |s: &str, k: &str| {
        kinds
            .get(&(s.to_owned(), k.to_owned()))
            .copied()
            .unwrap_or(0)
    };
    assert_eq!(count("data", "sources"), 1, "{kinds:?}");
    assert_eq!(count("data", "grasp-params"), 1);
    assert_eq!(count("data", "samples"), 1);
    // fake-run and other-run.
    assert_eq!(count("training", "curves"), 2);
    // 3 checkpoints × {train, val} (object-wise fold 0 of 2 puts every source's objects in both).
    let groups = count("evaluation", "heatmap");
    assert!((4..=6).contains(&groups), "{kinds:?}");
    assert_eq!(count("evaluation", "violin"), groups);
    // Both runs × {train, val}: other-run's too, although evaluate did not take it.
    assert_eq!(count("evaluation", "overlay"), 4, "{kinds:?}");
    assert_eq!(count("closed-loop", "closed-loop"), 1, "{kinds:?}");
    assert_eq!(count("search", "search-history"), 1, "{kinds:?}");
    assert_eq!(count("search", "search-importance"), 1, "{kinds:?}");
    assert_eq!(count("search", "search-slices"), 1, "{kinds:?}");
    check_files(&report, &figs);

    let html = std::fs::read_to_string(report.join("index.html")).unwrap();
    for id in ["data", "training", "evaluation", "closed-loop", "search"] {
        assert!(
            html.contains(&format!("<section id=\"{id}\">")),
            "no {id} section"
        );
    }
    for q in grasp_eval::queries::ALL {
        assert!(
            html.contains(&format!("SQL: {}", q.file)),
            "{} is not shown",
            q.file
        );
    }
    // The breakdown lists the three sources; only jacquard has ground truth: the predictions
    // on the unlabelled Cornell and GraspNet scenes are not scored (n_images 0, n_no_positive
    // > 0, no accuracy), never counted as wrong.
    let cornell = html
        .split("<td class=\"t\">source</td><td class=\"t\">cornell</td>")
        .nth(1)
        .expect("breakdown by source");
    let cells: Vec<&str> = cornell
        .split("</tr>")
        .next()
        .unwrap()
        .split("<td>")
        .skip(1)
        .map(|c| c.trim_end_matches("</td>"))
        .collect();
    assert_eq!(cells[0], "0", "n_images of cornell: {cells:?}");
    assert_ne!(cells[1], "0", "n_no_positive of cornell: {cells:?}");
    assert_eq!(cells[3], "NULL", "accuracy of cornell: {cells:?}");
    // The dataset card's scene counts are the stages' own row counts: every scene is published
    // by the one stage that owns it, and the union of the report's inputs has each scene once.
    for source in ["jacquard", "cornell", "graspnet"] {
        let m = plan.workspace.read_manifest(source).unwrap().unwrap();
        let rows = m.tables["scenes"];
        assert!(
            html.contains(&format!("<td class=\"t\">{source}</td><td>{rows}</td>")),
            "{source}: the card does not show its {rows} scenes"
        );
    }
    assert!(html.contains("<td class=\"t\">jacquard</td><td>18</td>"));
    let report_inputs: Vec<grasp_engine::InputOutput> = plan
        .stages
        .iter()
        .find(|st| st.name == "report")
        .expect("the report stage")
        .inputs
        .iter()
        .map(|s| grasp_engine::InputOutput {
            stage: s.clone(),
            kind: String::new(),
            dir: output_dir(&plan, s),
            manifest: plan.workspace.read_manifest(s).unwrap().unwrap(),
        })
        .collect();
    let (n, distinct) = tokio::runtime::Runtime::new().unwrap().block_on(async {
        let (ctx, _) = grasp_eval::sql::session_for_inputs(&report_inputs, &tables())
            .await
            .unwrap();
        let f = grasp_report::frame::Frame::new(
            grasp_eval::sql::run_query(
                &ctx,
                "SELECT count(*) AS n, count(DISTINCT scene_id) AS d FROM scenes",
            )
            .await
            .unwrap(),
        );
        (f.i64("n")[0], f.i64("d")[0])
    });
    assert_eq!(n, distinct, "a scene is published twice");
    // Its grasps count once each: 2172 dataset rectangles + 5 trials a view.
    assert!(html.contains(&format!("<td>{}</td>", 2172 + 5 * 18)));
    // Overlays: other-run's tiles say that evaluate did not take it; their ground truth is drawn.
    assert!(html.contains("not scored because the evaluate stage did not take phase `full`"));
    // Closed loop: the sample size, the Wilson interval and the random-trial baseline (1 in 4).
    assert!(html.contains("SQL: sql/closed_loop_baseline.sql"));
    assert!(html.contains("<th>baseline_rate</th>") && html.contains("<th>success_lo</th>"));
    let baseline = html
        .split("SQL: sql/closed_loop_baseline.sql")
        .find(|part| part.contains("<th>baseline_rate</th>"))
        .expect("the baseline table");
    let row = baseline.split("<tr>").nth(2).expect("a row");
    let cells: Vec<&str> = row
        .split("<td")
        .skip(1)
        .map(|c| c.split('>').nth(1).unwrap().trim_end_matches("</td"))
        .collect();
    // n_trials, n_trials_lifted, baseline_rate (the reference sampler's 1 in 4), and all_rate
    // (1 in 5 with the antipodal proposal) last.
    let at = |k: usize| cells[k];
    assert_eq!(
        (at(11), at(13), at(18)),
        ("40", "0.250", "0.200"),
        "{cells:?}"
    );
    // Label yield per object and sampler: reference trials lift 1 in 4, antipodal ones never.
    assert!(html.contains("Simulated labels: successes per object and sampler"));
    assert!(html.contains("<td class=\"t\">antipodal</td>"));
    // The samples are distinct scenes.
    let inputs: Vec<grasp_engine::InputOutput> = ["jacquard", "cornell", "graspnet", "label"]
        .iter()
        .map(|s| grasp_engine::InputOutput {
            stage: (*s).into(),
            kind: "ingest".into(),
            dir: output_dir(&plan, s),
            manifest: plan.workspace.read_manifest(s).unwrap().unwrap(),
        })
        .collect();
    let ids = tokio::runtime::Runtime::new().unwrap().block_on(async {
        let (ctx, _) = grasp_eval::sql::session_for_inputs(&inputs, &tables())
            .await
            .unwrap();
        let sql = format!(
            "SELECT scene_id FROM ({})",
            grasp_report::sample_scenes_sql(40)
        );
        grasp_report::frame::Frame::new(grasp_eval::sql::run_query(&ctx, &sql).await.unwrap())
            .str("scene_id")
    });
    let distinct: std::collections::BTreeSet<&String> = ids.iter().collect();
    assert_eq!(ids.len(), distinct.len(), "{ids:?}");
    assert!(ids.len() >= 20, "{} samples", ids.len());
    // The fake model gets better from checkpoint to checkpoint at the standard cell.
    let m = plan.workspace.read_manifest("evaluate").unwrap().unwrap();
    let input = grasp_engine::InputOutput {
        stage: "evaluate".into(),
        kind: "evaluate".into(),
        dir: output_dir(&plan, "evaluate"),
        manifest: m,
    };
    let rt = tokio::runtime::Runtime::new().unwrap();
    let acc = rt.block_on(async {
        let (ctx, _) = grasp_eval::sql::session_for_inputs(&[input], &tables())
            .await
            .unwrap();
        let sql = format!(
            "SELECT checkpoint, sum(n_correct) * 1.0 / sum(n_images) AS acc FROM ({}) \
             WHERE t_iou = 0.25 AND t_ang = 30 GROUP BY checkpoint",
            grasp_eval::queries::HEATMAP.sql
        );
        let f =
            grasp_report::frame::Frame::new(grasp_eval::sql::run_query(&ctx, &sql).await.unwrap());
        f.str("checkpoint")
            .into_iter()
            .zip(f.f64("acc"))
            .collect::<HashMap<_, _>>()
    });
    let (first, last) = (acc["first"].unwrap(), acc["last"].unwrap());
    assert!(last > first + 0.2, "first {first}, last {last}");

    browser_check(&report);

    if let Some(out) = std::env::var_os("GRASP_REPORT_OUT") {
        let out = PathBuf::from(out);
        let _ = std::fs::remove_dir_all(&out);
        std::fs::create_dir_all(&out).unwrap();
        for e in std::fs::read_dir(&report).unwrap() {
            let e = e.unwrap();
            std::fs::copy(e.path(), out.join(e.file_name())).unwrap();
        }
        eprintln!("report copied to {}", out.display());
    }
}

/// Opens the report in headless Chromium (`tests/browser/check_report.sh`): every image loads,
/// no console errors, nothing from the network; the screenshot lands in
/// `target/tmp/report-screenshot.png`. Without Chromium (`$CHROMIUM`, default
/// `/usr/bin/chromium`) the check is skipped with a notice, except under `CI`, which installs it.
fn browser_check(report: &Path) {
    let chromium = std::env::var_os("CHROMIUM")
        .map_or_else(|| PathBuf::from("/usr/bin/chromium"), PathBuf::from);
    if !chromium.is_file() {
        assert!(
            std::env::var_os("CI").is_none(),
            "{} is missing: CI installs it (apt-get install chromium)",
            chromium.display()
        );
        eprintln!(
            "NOTICE: {} missing; browser check skipped",
            chromium.display()
        );
        return;
    }
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/browser/check_report.sh");
    let shot = Path::new(env!("CARGO_TARGET_TMPDIR")).join("report-screenshot.png");
    let out = std::process::Command::new("bash")
        .arg(&script)
        .arg(report)
        .arg(&shot)
        .env("CHROMIUM", &chromium)
        .output()
        .expect("running check_report.sh");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "browser check failed:\n{text}");
    assert!(text.contains("PASS"), "{text}");
    eprintln!("{text}");
}

#[test]
fn data_only_report_and_predictions_without_matches() {
    let Some(data) = sample_data() else { return };
    let dir = tempfile::tempdir().unwrap();
    let yaml = format!(
        "workspace: ws
stages:
  jacquard: {{ kind: ingest, params: {{ format: jacquard, root: {d}/jacquard/Jacquard_Samples/Samples }} }}
  train: {{ kind: fake_train, inputs: [jacquard] }}
  data_report: {{ kind: report, inputs: [jacquard], params: {{ svg: false, samples: 4 }} }}
  bare_report: {{ kind: report, inputs: [train] }}
",
        d = data.display()
    );
    let plan = run(dir.path(), &yaml);
    let report = output_dir(&plan, "data_report").join("report");
    let figs = figures(&report);
    assert!(figs.iter().all(|f| f.section == "data" && f.svg.is_none()));
    assert_eq!(figs.len(), 3);
    check_files(&report, &figs);
    let html = std::fs::read_to_string(report.join("index.html")).unwrap();
    assert!(!html.contains("id=\"training\"") && !html.contains("id=\"evaluation\""));
    // Only predictions and metrics: the training section, and a note asking for an evaluate stage.
    let report = output_dir(&plan, "bare_report").join("report");
    let html = std::fs::read_to_string(report.join("index.html")).unwrap();
    assert!(html.contains("id=\"training\""));
    assert!(html.contains("add an evaluate stage"));
    assert!(!html.contains("id=\"data\""));
}
