//! The `train` stage in real pipelines: head-only → full (`init_from`) on synthetic scenes.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use candle_core::Device;
use grasp_engine::{Plan, Registry, RunOptions, StageContext, StageError, StageKind};
use grasp_schema::{MetricRecord, PredictionRecord, SplitRecord, Table};
use grasp_train::model::{Mode, ResNet};
use grasp_train::{Train, synth, weights};

fn run_quiet(plan: &Plan) -> grasp_engine::RunSummary {
    grasp_engine::run(
        plan,
        &RunOptions {
            quiet: true,
            ..RunOptions::default()
        },
    )
    .unwrap()
}
use serde::{Deserialize, Serialize};

/// Test-only: writes `n` synthetic scenes with an image-wise holdout split (every 4th scene
/// in val).
struct Synth;

#[derive(Debug, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
struct SynthParams {
    n: usize,
    size: u32,
    seed: u64,
}

impl StageKind for Synth {
    type Params = SynthParams;
    const KIND: &'static str = "synth";
    const WRITES: &'static [grasp_engine::Output] = &[
        grasp_engine::Output::Table(grasp_schema::SCENES),
        grasp_engine::Output::Table(grasp_schema::GRASPS),
        grasp_engine::Output::Table(grasp_schema::SPLITS),
    ];
    fn reads(&self, _: &Self::Params) -> grasp_engine::Reads {
        grasp_engine::Reads::new()
    }
    fn describe(&self) -> &'static str {
        "test: synthetic bar scenes"
    }
    fn run(&self, p: &SynthParams, ctx: &StageContext) -> Result<(), StageError> {
        let items = synth::bar_scenes(p.n, p.size, p.seed);
        let mut scenes = ctx.writer(Table::Scenes)?;
        let mut grasps = ctx.writer(Table::Grasps)?;
        let mut splits = ctx.writer(Table::Splits)?;
        for (i, it) in items.iter().enumerate() {
            scenes.write_records(std::slice::from_ref(&it.scene))?;
            grasps.write_records(&it.grasps)?;
            splits.write_records(&[SplitRecord {
                scene_id: it.scene.scene_id.clone(),
                scheme: "image_wise_holdout".into(),
                fold: 0,
                subset: if i % 4 == 3 { "val" } else { "train" }.into(),
            }])?;
        }
        scenes.finish()?;
        grasps.finish()?;
        splits.finish()?;
        Ok(())
    }
}

fn registry() -> Registry {
    let mut r = Registry::new();
    r.register(Synth)
        .register(Train)
        .register(grasp_train::PredictStage);
    r
}

const MODEL: &str = "arch: { custom: { block: basic, layers: [1, 1, 1, 1], planes: 8 } }, image_size: 48, head_hidden: 32, batch_size: 6";

/// The model of `MODEL`.
fn model_config() -> grasp_train::ModelConfig {
    grasp_train::ModelConfig {
        arch: grasp_train::Arch::Custom(grasp_train::CustomArch {
            block: grasp_train::BlockKind::Basic,
            layers: [1, 1, 1, 1],
            planes: 8,
        }),
        image_size: 48,
        head_hidden: 32,
        ..grasp_train::ModelConfig::default()
    }
}

/// A random frozen backbone is refused, with a message that says what to give.
#[test]
fn a_frozen_random_backbone_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("pipeline.yaml");
    let yaml = pipeline().replace("weights: init/model.safetensors, ", "");
    std::fs::write(&path, yaml).unwrap();
    let err = Plan::load(&path, &registry()).unwrap_err().to_string();
    assert!(
        err.contains("freeze: backbone needs a trained backbone"),
        "{err}"
    );
    assert!(err.contains("head"), "{err}");
}

fn pipeline() -> String {
    format!(
        "workspace: ws
stages:
  data: {{ kind: synth, params: {{ n: 16, size: 64, seed: 4 }} }}
  head:
    kind: train
    inputs: [data]
    params: {{ {MODEL}, freeze: backbone, weights: init/model.safetensors, epochs: 3, optimizer: {{ kind: adam, lr: 1.0e-3 }},
              split: {{ scheme: image_wise_holdout }}, seed: 1 }}
  full:
    kind: train
    inputs: [data, head]
    params: {{ {MODEL}, init_from: head, epochs: 2, optimizer: {{ kind: sgd, lr: 1.0e-3, momentum: 0.9, nesterov: true }},
              split: {{ scheme: image_wise_holdout }}, angle_weight: 2.0, early_stopping_patience: 1 }}
"
    )
}

fn version_dir(plan: &Plan, stage: &str) -> PathBuf {
    let m = plan
        .workspace
        .read_manifest(stage)
        .unwrap()
        .expect("committed");
    plan.workspace.output_dir(stage).join(&m.version)
}

#[test]
fn head_then_full_writes_metrics_predictions_checkpoints_and_events() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("pipeline.yaml");
    std::fs::write(&path, pipeline()).unwrap();
    // The head phase freezes a backbone, which needs given weights: the seed-1 initialisation.
    weights::save_checkpoint(
        &ResNet::new(&model_config(), &Device::Cpu, 1).unwrap(),
        &dir.path().join("init"),
    )
    .unwrap();
    let plan = Plan::load(&path, &registry()).unwrap();
    let summary = grasp_engine::run(
        &plan,
        &RunOptions {
            quiet: true,
            ..RunOptions::default()
        },
    )
    .unwrap();
    let outcomes: Vec<_> = summary
        .stages
        .iter()
        .map(|s| (s.stage.clone(), s.outcome.clone()))
        .collect();
    assert!(
        summary.stages.iter().all(|s| s.outcome.label() == "done"),
        "{outcomes:?}"
    );

    for (stage, epochs) in [("head", 3u32), ("full", 2)] {
        let v = version_dir(&plan, stage);
        let metrics: Vec<MetricRecord> = grasp_io::read_records(&v.join("metrics")).unwrap();
        // One row per epoch and subset (full may stop early with patience 1).
        let train_rows = metrics.iter().filter(|m| m.subset == "train").count() as u32;
        assert!(
            train_rows >= 1 && train_rows <= epochs,
            "{stage}: {metrics:?}"
        );
        assert_eq!(
            metrics.iter().filter(|m| m.subset == "val").count() as u32,
            train_rows
        );
        assert!(
            metrics
                .iter()
                .all(|m| m.phase == stage && m.loss.is_some() && m.accuracy.is_some())
        );
        assert!(
            metrics
                .iter()
                .all(|m| m.lr.is_some() && m.images_per_s.is_some_and(|v| v > 0.0))
        );
        let preds: Vec<PredictionRecord> = grasp_io::read_records(&v.join("predictions")).unwrap();
        let mut by: BTreeMap<(String, String), usize> = BTreeMap::new();
        for p in &preds {
            *by.entry((p.checkpoint.clone(), p.subset.clone()))
                .or_default() += 1;
            // Original pixels of the 64 × 64 scenes, clipped inside.
            assert!(
                (0.0..64.0).contains(&p.x_px) && (0.0..64.0).contains(&p.y_px),
                "{p:?}"
            );
        }
        for cp in ["first", "middle", "last", "best"] {
            assert_eq!(
                by.get(&(cp.into(), "train".into())),
                Some(&12),
                "{stage} {cp}: {by:?}"
            );
            assert_eq!(
                by.get(&(cp.into(), "val".into())),
                Some(&4),
                "{stage} {cp}: {by:?}"
            );
        }
        for cp in ["best", "last"] {
            assert!(
                v.join("checkpoints")
                    .join(cp)
                    .join("model.safetensors")
                    .is_file()
            );
            assert!(v.join("checkpoints").join(cp).join("model.json").is_file());
        }
        let events: Vec<_> = std::fs::read_dir(v.join("tensorboard")).unwrap().collect();
        assert_eq!(events.len(), 1);
    }

    // Head-only: the backbone of the best checkpoint is the given weights.
    let head = weights::load_checkpoint(
        &version_dir(&plan, "head").join("checkpoints/best"),
        &Device::Cpu,
    )
    .unwrap();
    let init = ResNet::new(head.config(), &Device::Cpu, 1).unwrap();
    for (name, v) in init.vars() {
        let diff = (v.as_tensor() - head.vars()[name].as_tensor())
            .unwrap()
            .abs()
            .unwrap()
            .sum_all()
            .unwrap();
        let diff = diff.to_scalar::<f32>().unwrap();
        if name.starts_with("fc.") {
            continue;
        }
        assert_eq!(diff, 0.0, "{name} changed in a head-only phase");
    }
    assert!(init.counters().values().all(|&n| n == 0) && head.counters().values().all(|&n| n == 0));

    // init_from: the full phase's log says so; its best checkpoint predicts through `predict`.
    let best = version_dir(&plan, "full");
    let item = &synth::bar_scenes(1, 64, 99)[0];
    let rgb = image::load_from_memory(item.scene.rgb.bytes.as_deref().unwrap())
        .unwrap()
        .into_rgb8();
    let r = grasp_train::predict(&best, &rgb, None).unwrap();
    assert!(r.is_finite() && (0.0..64.0).contains(&r.x_px), "{r:?}");
    let model = weights::load_checkpoint(&best.join("checkpoints/best"), &Device::Cpu).unwrap();
    assert!(
        model.counters().values().all(|&n| n > 0),
        "full phase trains batch norm"
    );
    let _ = model
        .forward_cnhw(
            &candle_core::Tensor::zeros((3, 1, 48, 48), candle_core::DType::F32, &Device::Cpu)
                .unwrap(),
            Mode::Eval,
        )
        .unwrap();
    let log_of = |stage: &str| -> String {
        std::fs::read_dir(plan.workspace.logs_dir().join(stage))
            .unwrap()
            .filter_map(Result::ok)
            .filter_map(|e| std::fs::read_to_string(e.path()).ok())
            .collect()
    };
    let (text, head_log) = (log_of("full"), log_of("head"));
    assert!(text.contains("initialised from `head`"), "{text}");
    assert!(
        head_log.contains("loaded 72 backbone tensors"),
        "{head_log}"
    );
}

#[test]
fn validation_names_bad_params() {
    let dir = tempfile::tempdir().unwrap();
    let bad = |params: &str, inputs: &str| {
        let yaml = format!(
            "workspace: ws\nstages:\n  data: {{ kind: synth, params: {{ n: 2, size: 64, seed: 0 }} }}\n  t: {{ kind: train, inputs: [{inputs}], params: {{ {params} }} }}\n"
        );
        let p: &Path = &dir.path().join("p.yaml");
        std::fs::write(p, yaml).unwrap();
        Plan::load(p, &registry()).unwrap_err().to_string()
    };
    assert!(bad("init_from: nope", "data").contains("init_from"));
    assert!(
        bad("init_from: data", "data").contains(
            "reads `checkpoint` from `data`, but `data`, a `synth` stage, does not write it (kinds that do: `train`)"
        ),
        "{}",
        bad("init_from: data", "data")
    );
    assert!(bad("optimizer: { lr: -1 }", "data").contains("optimizer.lr"));
    assert!(bad("epochz: 3", "data").contains("epochz"));
    assert!(bad("optimizer: { kind: adam, nesterov: true }", "data").contains("nesterov"));
}

/// A model from outside the pipeline: a `predict` stage given a train stage's folder of another
/// workspace predicts what that stage's best checkpoint predicted, scene for scene; a grasp-map
/// model trains and predicts through the same stages; a folder without a model is refused.
#[test]
fn a_saved_checkpoint_predicts_in_another_pipeline() {
    let dir = tempfile::tempdir().unwrap();
    let first = dir.path().join("train.yaml");
    let model64 = MODEL.replace("image_size: 48", "image_size: 64");
    std::fs::write(
        &first,
        format!(
            "workspace: ws
stages:
  data: {{ kind: synth, params: {{ n: 16, size: 64, seed: 4 }} }}
  t:
    kind: train
    inputs: [data]
    params: {{ {MODEL}, epochs: 2, split: {{ scheme: image_wise_holdout }}, seed: 1 }}
  m:
    kind: train
    inputs: [data]
    params: {{ {model64}, head: grasp_map, epochs: 2, split: {{ scheme: image_wise_holdout }}, seed: 1 }}
"
        ),
    )
    .unwrap();
    let plan = Plan::load(&first, &registry()).unwrap();
    let s = run_quiet(&plan);
    assert!(s.stages.iter().all(|s| s.outcome.label() == "done"));
    let second = dir.path().join("new.yaml");
    std::fs::write(
        &second,
        "workspace: ws2
stages:
  data: { kind: synth, params: { n: 16, size: 64, seed: 4 } }
  saved: { kind: predict, inputs: [data], params: { checkpoint: ws/stages/t, split: { scheme: image_wise_holdout }, subset: val } }
  saved_map: { kind: predict, inputs: [data], params: { checkpoint: ws/stages/m } }
",
    )
    .unwrap();
    let plan2 = Plan::load(&second, &registry()).unwrap();
    let s = run_quiet(&plan2);
    assert!(
        s.stages.iter().all(|s| s.outcome.label() == "done"),
        "{:?}",
        s.stages
            .iter()
            .map(|s| s.outcome.clone())
            .collect::<Vec<_>>()
    );
    let ours: Vec<PredictionRecord> =
        grasp_io::read_records(&version_dir(&plan2, "saved").join("predictions")).unwrap();
    let theirs: Vec<PredictionRecord> =
        grasp_io::read_records(&version_dir(&plan, "t").join("predictions")).unwrap();
    let best: BTreeMap<&str, &PredictionRecord> = theirs
        .iter()
        .filter(|p| p.checkpoint == "best" && p.subset == "val")
        .map(|p| (p.scene_id.as_str(), p))
        .collect();
    assert_eq!(ours.len(), 4, "the val quarter of 16 scenes");
    for p in &ours {
        let b = best[p.scene_id.as_str()];
        assert_eq!((p.subset.as_str(), p.checkpoint.as_str()), ("val", "best"));
        for (a, b) in [
            (p.x_px, b.x_px),
            (p.y_px, b.y_px),
            (p.width_px, b.width_px),
            (p.theta_rad, b.theta_rad),
        ] {
            assert!((a - b).abs() < 1e-6, "{p:?} vs {b:?}");
        }
    }
    let map: Vec<PredictionRecord> =
        grasp_io::read_records(&version_dir(&plan2, "saved_map").join("predictions")).unwrap();
    assert_eq!(map.len(), 16);
    assert!(map.iter().all(|p| p.subset == "test" && p.width_px >= 1.0));
    // Grasp-map cells are 4 px: every top-1 centre is a cell centre.
    assert!(
        map.iter()
            .all(|p| (p.x_px - 2.0) % 4.0 == 0.0 && (p.y_px - 2.0) % 4.0 == 0.0)
    );

    let bad = dir.path().join("bad.yaml");
    std::fs::write(
        &bad,
        "workspace: ws3\nstages:\n  data: { kind: synth, params: { n: 2, size: 64, seed: 4 } }\n  p: { kind: predict, inputs: [data], params: { checkpoint: nowhere } }\n",
    )
    .unwrap();
    let plan3 = Plan::load(&bad, &registry()).unwrap();
    let err = grasp_engine::run(
        &plan3,
        &RunOptions {
            quiet: true,
            ..RunOptions::default()
        },
    )
    .err()
    .map(|e| format!("{e:#}"))
    .unwrap_or_default();
    let failed = err.contains("has no model.json")
        || std::fs::read_dir(plan3.workspace.logs_dir().join("p")).is_ok_and(|d| {
            d.filter_map(Result::ok).any(|e| {
                std::fs::read_to_string(e.path())
                    .unwrap_or_default()
                    .contains("has no model.json")
            })
        });
    assert!(failed, "{err}");
}
