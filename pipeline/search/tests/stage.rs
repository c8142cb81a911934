//! The `search` stage in a real pipeline: a small search over a tiny `train` stage on
//! synthetic scenes runs, prunes, fails a diverging trial, resumes, and feeds `init_from`.

use std::path::PathBuf;

use grasp_engine::{Plan, Registry, RunOptions, StageContext, StageError, StageKind};
use grasp_schema::{MetricRecord, SplitRecord, Table};
use grasp_search::{Search, TrialState, read_trials};
use grasp_train::{Train, synth};
use serde::{Deserialize, Serialize};

/// Test-only: `n` synthetic bar scenes with an image-wise holdout (every 4th in val).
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
    r.register(Synth).register(Train).register(Search);
    r
}

/// The smallest model: one basic block per stage, 4 planes, 32-pixel input.
const MODEL: &str = "arch: { custom: { block: basic, layers: [1, 1, 1, 1], planes: 4 } }, image_size: 32, head_hidden: 16, batch_size: 4, predictions: false, tensorboard: false, augment: null";

fn pipeline(n_trials: usize) -> String {
    format!(
        "workspace: ws
stages:
  data: {{ kind: synth, params: {{ n: 12, size: 48, seed: 4 }} }}
  tune:
    kind: search
    inputs: [data]
    params:
      train: {{ {MODEL}, epochs: 3, early_stopping_patience: null, split: {{ scheme: image_wise_holdout }}, seed: 1,
               optimizer: {{ kind: sgd, momentum: 0.9 }} }}
      space:
        optimizer.lr: {{ type: log_uniform, low: 1.0e-4, high: 3.0e-2 }}
        optimizer.kind: {{ type: categorical, choices: [sgd, adam, {{ huge: true }}] }}
        optimizer.nesterov: {{ type: categorical, choices: [false, true] }}
        dropout: {{ type: uniform, low: 0.0, high: 0.5 }}
      objective: {{ metric: loss, subset: val, direction: minimize }}
      sampler: {{ kind: random }}
      pruner: {{ kind: median, n_startup_trials: 2, n_warmup_epochs: 0 }}
      n_trials: {n_trials}
      seed: 3
  full:
    kind: train
    inputs: [data, tune]
    params: {{ {MODEL}, init_from: tune, epochs: 1, split: {{ scheme: image_wise_holdout }} }}
"
    )
}

fn version_dir(plan: &Plan, stage: &str) -> PathBuf {
    let m = plan.workspace.read_manifest(stage).unwrap().unwrap();
    plan.workspace.output_dir(stage).join(&m.version)
}

fn log_of(plan: &Plan, stage: &str) -> String {
    let mut files: Vec<_> = std::fs::read_dir(plan.workspace.logs_dir().join(stage))
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .collect();
    files.sort();
    files
        .iter()
        .map(|p| std::fs::read_to_string(p).unwrap())
        .collect()
}

#[test]
fn a_search_over_a_tiny_train_stage_runs_prunes_resumes_and_feeds_init_from() {
    let dir = tempfile::tempdir().unwrap();
    // `optimizer.kind: {huge: true}` is not an optimiser: validation catches it at plan time.
    let path = dir.path().join("pipeline.yaml");
    std::fs::write(&path, pipeline(6)).unwrap();
    let err = Plan::load(&path, &registry()).unwrap_err().to_string();
    assert!(err.contains("optimizer.kind"), "{err}");

    // A valid space.
    let fixed = |n| {
        pipeline(n).replace(
            "choices: [sgd, adam, { huge: true }]",
            "choices: [sgd, adam]",
        )
    };
    std::fs::write(&path, fixed(6)).unwrap();
    let plan = Plan::load(&path, &registry()).unwrap();
    let opts = RunOptions {
        quiet: true,
        ..RunOptions::default()
    };
    let t0 = std::time::Instant::now();
    grasp_engine::run(&plan, &opts).unwrap_or_else(|e| panic!("{e:#}"));
    eprintln!("6 trials + full: {:.1} s", t0.elapsed().as_secs_f64());
    let v = version_dir(&plan, "tune");
    let trials = read_trials(&v.join("trials")).unwrap();
    assert_eq!(trials.len(), 6);
    assert_eq!(
        trials.iter().map(|t| t.trial_id).collect::<Vec<_>>(),
        (0..6).collect::<Vec<_>>()
    );
    let states: Vec<TrialState> = trials.iter().map(|t| t.state).collect();
    eprintln!(
        "{:#?}",
        trials
            .iter()
            .map(|t| (&t.params_json, t.state, &t.intermediate, t.objective))
            .collect::<Vec<_>>()
    );
    assert!(states.contains(&TrialState::Pruned), "{states:?}");
    assert!(states.contains(&TrialState::Complete));
    // Adam with Nesterov momentum is no valid optimiser: those trials fail, named, and the
    // search goes on.
    for t in &trials {
        let bad = t.params_json.contains(r#""optimizer.kind":"adam""#)
            && t.params_json.contains(r#""optimizer.nesterov":true"#);
        assert_eq!(bad, t.state == TrialState::Failed, "{t:?}");
        if bad {
            let e = t.error.as_deref().unwrap();
            assert!(e.contains("optimizer.nesterov"), "{e}");
        }
    }
    assert!(states.contains(&TrialState::Failed), "{states:?}");
    for t in &trials {
        assert!(t.intermediate.len() <= 3);
        assert!(t.state == TrialState::Failed || !t.intermediate.is_empty());
        assert!(t.seconds > 0.0 && t.seed == 1 && t.study == "tune");
    }
    // The best trial's train output is the stage's output.
    let best: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(v.join("best_params.json")).unwrap())
            .unwrap();
    let best_id = best["trial_id"].as_u64().unwrap() as u32;
    let best_trial = trials.iter().find(|t| t.trial_id == best_id).unwrap();
    assert_eq!(best_trial.state, TrialState::Complete);
    assert!(
        trials
            .iter()
            .filter_map(|t| t.objective)
            .all(|o| o >= best_trial.objective.unwrap())
    );
    assert!(v.join("checkpoints/best/model.safetensors").is_file());
    let metrics: Vec<MetricRecord> = grasp_io::read_records(&v.join("metrics")).unwrap();
    assert!(
        metrics
            .iter()
            .all(|m| m.run_id == format!("tune-trial-{best_id:05}"))
    );
    let lr = best["train"]["optimizer"]["lr"].as_f64().unwrap();
    assert_eq!(lr, best["params"]["optimizer.lr"].as_f64().unwrap());
    // init_from a search stage.
    assert!(log_of(&plan, "full").contains("initialised from `tune`"));

    // Resume: more trials continue the study (6 recorded, 2 to run), the first six unchanged.
    std::fs::write(&path, fixed(8)).unwrap();
    let plan2 = Plan::load(&path, &registry()).unwrap();
    grasp_engine::run(&plan2, &opts).unwrap_or_else(|e| panic!("{e:#}"));
    let v2 = version_dir(&plan2, "tune");
    let again = read_trials(&v2.join("trials")).unwrap();
    assert_eq!(again.len(), 8);
    let strip = |t: &grasp_search::TrialRecord| (t.trial_id, t.params_json.clone(), t.state);
    assert_eq!(
        again[..6].iter().map(strip).collect::<Vec<_>>(),
        trials.iter().map(strip).collect::<Vec<_>>()
    );
    assert!(log_of(&plan2, "tune").contains("6 trials recorded, 2 to run"));

    // Interrupted before the commit: the journal alone carries the study.
    std::fs::remove_file(plan2.workspace.manifest_path("tune")).unwrap();
    grasp_engine::run(&plan2, &opts).unwrap_or_else(|e| panic!("{e:#}"));
    let v3 = version_dir(&plan2, "tune");
    assert_eq!(read_trials(&v3.join("trials")).unwrap().len(), 8);
    assert!(log_of(&plan2, "tune").contains("8 trials recorded, 0 to run"));
}

#[test]
fn validation_names_bad_params_and_unknown_keys() {
    let dir = tempfile::tempdir().unwrap();
    let bad = |params: &str| {
        let yaml = format!(
            "workspace: ws\nstages:\n  data: {{ kind: synth, params: {{ n: 2, size: 48, seed: 0 }} }}\n  s: {{ kind: search, inputs: [data], params: {{ train: {{ split: {{ scheme: image_wise_holdout }} }}, {params} }} }}\n"
        );
        let p = dir.path().join("p.yaml");
        std::fs::write(&p, yaml).unwrap();
        Plan::load(&p, &registry()).unwrap_err().to_string()
    };
    let lr = "space: { optimizer.lr: { type: log_uniform, low: 1.0e-4, high: 1.0e-2 } }";
    assert!(bad(&format!("{lr}, n_trialz: 3")).contains("n_trialz"));
    assert!(
        bad("space: { optimizer.lr: { type: uniform, low: 0.0, high: 1.0, stpe: 0.1 } }")
            .contains("stpe")
    );
    assert!(
        bad("space: { optimizer.lr: { type: log_uniform, low: 0.0, high: 1.0 } }")
            .contains("space.optimizer.lr")
    );
    // A value outside what train accepts, named with the parameter.
    let e = bad("space: { dropout: { type: uniform, low: 0.0, high: 1.5 } }");
    assert!(e.contains("space.dropout") && e.contains("dropout"), "{e}");
    assert!(bad(&format!("{lr}, sampler: {{ kind: tpe, gama: 0.2 }}")).contains("gama"));
    assert!(bad(&format!("{lr}, pruner: {{ kind: median, warmup: 1 }}")).contains("warmup"));
    assert!(bad(&format!("{lr}, parallel: 4096")).contains("parallel"));
    assert!(bad(&format!("{lr}, train: {{ epochz: 1 }}")).contains("epochz"));
    assert!(bad(&format!("{lr}, train: {{ epochs: 1 }}")).contains("objective.subset"));
    assert!(bad("space: {}").contains("space"));
}
