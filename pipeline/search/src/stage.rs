//! The `search` stage kind: a `train` stage's params, a search space over them, an objective
//! from the `metrics` table, a sampler and a pruner.
//!
//! ```yaml
//! tune:
//!   kind: search
//!   inputs: [cornell, cornell_split]
//!   params:
//!     train: { arch: resnet18, image_size: 224, epochs: 10, freeze: backbone,
//!              split: { scheme: image_wise_holdout } }
//!     space:
//!       optimizer.lr: { type: log_uniform, low: 1.0e-5, high: 1.0e-2 }
//!       optimizer.kind: { type: categorical, choices: [adam, sgd] }
//!       batch_size: { type: categorical, choices: [16, 32, 64] }
//!       dropout: { type: uniform, low: 0.0, high: 0.5 }
//!       head_hidden: { type: int, low: 128, high: 1024, log: true }
//!     objective: { metric: accuracy, subset: val, direction: maximize, reduce: best }
//!     sampler: { kind: tpe, n_startup_trials: 10 }
//!     pruner: { kind: median, n_startup_trials: 5, n_warmup_epochs: 2 }
//!     n_trials: 40
//!     parallel: 1
//! full:
//!   kind: train
//!   inputs: [cornell, cornell_split, tune]
//!   params: { arch: resnet18, init_from: tune, epochs: 30, split: { scheme: image_wise_holdout } }
//! ```
//!
//! Output: the best trial's `train` output (`checkpoints/best|last`, `metrics`, `predictions`,
//! `tensorboard/`), the `trials` table (`trials/part-00000.parquet`), `best_params.json` (the
//! searched values and the whole `train` params of the best trial) and `study.json`.
//!
//! Resuming: finished trials are journalled in `stages/<output>/study/<study key>/` (beside
//! the versions, where the engine's clean-up leaves it, like shard outputs), one JSON file per
//! trial plus the best trial's folder. A rerun of the same study (the same space, `train`
//! params, objective, seed and inputs; `n_trials`, `parallel`, sampler and pruner may change)
//! continues from the journal, or from the committed `trials` table when the journal is gone.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use grasp_engine::{StageContext, StageError, StageKind};
use grasp_io::Workspace;
use grasp_schema::MetricRecord;
use grasp_schema::error::chain;
use grasp_train::{EpochControl, EpochObserver, Train, TrainInputs, TrainParams, TrainRun};
use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::pruner::PrunerConfig;
use crate::sampler::SamplerConfig;
use crate::space::{self, Distribution, ParamValues, Space};
use crate::study::{self, Journal, Objective, Reporter, StudyConfig, Trial, Verdict};
use crate::trials::{self, TrialRecord};
use crate::{Direction, Reduce, SearchError};

/// A column of the `metrics` table: defined once in [`grasp_schema::Metric`].
pub use grasp_schema::Metric;

/// What a trial is scored by.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ObjectiveConfig {
    /// A `metrics` column: `loss`, `mse`, `rmse`, `mean_iou`, `mean_angle_err_deg`,
    /// `accuracy`. Default `accuracy`.
    #[serde(default = "default_metric")]
    pub metric: Metric,
    /// The `metrics.subset` it is read from: `val` or `train`. Default `val`.
    #[serde(default = "default_subset")]
    pub subset: String,
    /// `maximize` or `minimize`. Default `maximize`.
    #[serde(default)]
    pub direction: Direction,
    /// `best` (the best epoch's value) or `last`. Default `best`.
    #[serde(default)]
    pub reduce: Reduce,
}

fn default_metric() -> Metric {
    Metric::Accuracy
}
fn default_subset() -> String {
    "val".into()
}

impl Default for ObjectiveConfig {
    fn default() -> Self {
        serde_json::from_str("{}").expect("every key has a default")
    }
}

/// Params of a `search` stage. Every key has the default shown.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SearchParams {
    /// The `train` params every trial starts from (the keys of a `train` stage); the searched
    /// values are set into them by path. Default: `train`'s defaults.
    #[serde(default)]
    pub train: TrainParams,
    /// Parameter path in `train` (`optimizer.lr`, `batch_size`, `dropout`, …) → distribution
    /// (`{type: uniform|log_uniform|int|categorical, …}`). Required.
    pub space: BTreeMap<String, Distribution>,
    #[serde(default)]
    pub objective: ObjectiveConfig,
    /// `{kind: random}`, `{kind: grid, points}` or `{kind: tpe, n_startup_trials,
    /// n_ei_candidates, prior_weight, gamma}`. Default TPE with Optuna's settings.
    #[serde(default)]
    pub sampler: SamplerConfig,
    /// `{kind: none}`, `{kind: median, n_startup_trials, n_warmup_epochs, interval_epochs}` or
    /// `{kind: successive_halving, min_resource, reduction_factor, min_early_stopping_rate}`.
    /// Default median with `n_startup_trials: 5`.
    #[serde(default)]
    pub pruner: PrunerConfig,
    /// Trials in the whole study (a rerun with more continues it). Default 20.
    #[serde(default = "default_trials")]
    pub n_trials: usize,
    /// Trials run at once, at most the number of cores. Default 1.
    #[serde(default = "default_parallel")]
    pub parallel: usize,
    /// Seed of the sampler. Default 0.
    #[serde(default)]
    pub seed: u64,
    /// Train trial `i` with seed `train.seed + i` instead of every trial with `train.seed`.
    /// Default false (differences between trials come from the params only).
    #[serde(default)]
    pub vary_seed: bool,
}

fn default_trials() -> usize {
    20
}
fn default_parallel() -> usize {
    1
}

/// `train` params with a trial's values set into them.
pub fn apply(train: &TrainParams, values: &ParamValues) -> Result<TrainParams, SearchError> {
    let mut json = serde_json::to_value(train).expect("train params serialise");
    for (path, v) in values {
        space::set_path(&mut json, path, v.clone())?;
    }
    serde_json::from_value(json).map_err(|e| {
        let names: Vec<String> = values.iter().map(|(k, v)| format!("{k} = {v}")).collect();
        SearchError::Config(format!("train params with {}: {e}", names.join(", ")))
    })
}

/// The `search` stage kind.
#[derive(Debug, Default)]
pub struct Search;

impl StageKind for Search {
    type Params = SearchParams;
    const KIND: &'static str = "search";
    const WRITES: &'static [grasp_engine::Output] = &[
        grasp_engine::Output::Table(crate::trials::TRIALS),
        grasp_engine::Output::Table(grasp_schema::METRICS),
        grasp_engine::Output::Table(grasp_schema::PREDICTIONS),
        grasp_engine::Output::Artifact(grasp_train::stage::CHECKPOINT),
    ];

    fn reads(&self, params: &SearchParams) -> grasp_engine::Reads {
        grasp_train::stage::train_reads(&params.train)
    }
    /// 2: the grasp map's output layer starts near zero and its geometry is taught around
    /// each success ([`grasp_train::grasp_map`]).
    const VERSION: u32 = 2;

    fn describe(&self) -> &'static str {
        "hyper-parameter search over a train stage (random, grid, TPE; median / successive-halving pruning); writes trials and the best trial's train output"
    }

    fn validate(
        &self,
        params: &SearchParams,
        inputs: &BTreeMap<String, String>,
    ) -> Result<(), String> {
        Train
            .validate(&params.train, inputs)
            .map_err(|e| format!("train.{e}"))?;
        if params.space.is_empty() {
            return Err("space: give at least one parameter".into());
        }
        if params.n_trials == 0 {
            return Err("n_trials: expected ≥ 1".into());
        }
        let cores = std::thread::available_parallelism().map_or(1, std::num::NonZero::get);
        if params.parallel == 0 || params.parallel > cores {
            return Err(format!(
                "parallel: expected 1..={cores} (the cores here), got {}",
                params.parallel
            ));
        }
        if !matches!(params.objective.subset.as_str(), "val" | "train") {
            return Err(format!(
                "objective.subset: expected val or train, got `{}`",
                params.objective.subset
            ));
        }
        if params.objective.subset == "val" && params.train.split.is_none() {
            return Err(
                "objective.subset: `val` needs train.split (a validation set); use subset: train or give a split"
                    .into(),
            );
        }
        params.sampler.validate(&params.space)?;
        params.pruner.validate()?;
        // Every parameter's extremes (every choice) must make valid train params.
        for (name, dist) in &params.space {
            dist.validate(name).map_err(|e| e.to_string())?;
            for c in dist.grid(2) {
                let v = dist.value(c);
                let one = ParamValues::from([(name.clone(), v.clone())]);
                let p = apply(&params.train, &one).map_err(|e| match e {
                    SearchError::Config(m) => format!("space.{name}: {m}"),
                    e => chain(&e).to_string(),
                })?;
                Train
                    .validate(&p, inputs)
                    .map_err(|e| format!("space.{name} = {v}: {e}"))?;
            }
        }
        Ok(())
    }

    fn source_paths(&self, params: &SearchParams, base_dir: &Path) -> Vec<PathBuf> {
        Train.source_paths(&params.train, base_dir)
    }

    fn run(&self, params: &SearchParams, ctx: &StageContext) -> Result<(), StageError> {
        run_stage(params, ctx).map_err(|e| StageError::Other(Box::new(e)))
    }
}

/// What a study key covers: a rerun with the same key continues the study.
fn study_key(params: &SearchParams, ctx: &StageContext) -> String {
    let inputs: BTreeMap<&str, &str> = ctx
        .inputs
        .iter()
        .map(|i| (i.stage.as_str(), i.manifest.fingerprint.as_str()))
        .collect();
    let v = serde_json::json!({
        "space": params.space,
        "train": params.train,
        "objective": params.objective,
        "seed": params.seed,
        "vary_seed": params.vary_seed,
        "inputs": inputs,
    });
    blake3::hash(canonical(&v).as_bytes()).to_hex()[..16].to_owned()
}

fn canonical(v: &Value) -> String {
    match v {
        Value::Object(m) => {
            let mut keys: Vec<&String> = m.keys().collect();
            keys.sort();
            let body: Vec<String> = keys
                .into_iter()
                .map(|k| format!("{}:{}", Value::from(k.as_str()), canonical(&m[k])))
                .collect();
            format!("{{{}}}", body.join(","))
        }
        Value::Array(a) => format!(
            "[{}]",
            a.iter().map(canonical).collect::<Vec<_>>().join(",")
        ),
        other => other.to_string(),
    }
}

/// The workspace and output name of a stage running into `.grasp/staging/<output>-<run id>`
/// (the engine's layout), or `None` elsewhere (shards, tests).
fn workspace_output(ctx: &StageContext) -> Option<(Workspace, String)> {
    if ctx.shard.is_some() {
        return None;
    }
    let staging = ctx.out_dir.parent()?;
    let root = staging.parent()?.parent()?;
    let ws = Workspace::new(root);
    if ws.staging_dir() != staging {
        return None;
    }
    let name = ctx.out_dir.file_name()?.to_string_lossy().into_owned();
    // The run id is `<hex>-<hex>`: strip its two parts.
    let mut parts = name.rsplitn(3, '-');
    let (_, _, output) = (parts.next()?, parts.next()?, parts.next()?);
    Some((ws, output.to_owned()))
}

#[derive(Debug, Serialize, Deserialize)]
struct StudyFile {
    key: String,
    best_trial: Option<u32>,
    trials: usize,
}

const TRAIN_OUTPUTS: [&str; 4] = ["checkpoints", "metrics", "predictions", "tensorboard"];

/// Links (or copies) a folder tree.
fn link_tree(from: &Path, to: &Path) -> Result<(), SearchError> {
    std::fs::create_dir_all(to).map_err(|e| SearchError::io("creating folder", to, e))?;
    for entry in std::fs::read_dir(from).map_err(|e| SearchError::io("listing", from, e))? {
        let entry = entry.map_err(|e| SearchError::io("listing", from, e))?;
        let (src, dst) = (entry.path(), to.join(entry.file_name()));
        if src.is_dir() {
            link_tree(&src, &dst)?;
        } else if std::fs::hard_link(&src, &dst).is_err() {
            std::fs::copy(&src, &dst).map_err(|e| SearchError::io("copying", &src, e))?;
        }
    }
    Ok(())
}

struct TrainObjective<'a> {
    ctx: &'a StageContext,
    params: &'a SearchParams,
    inputs: &'a TrainInputs,
}

struct Watch<'r, 'h> {
    reporter: &'r mut Reporter<'h>,
    metric: Metric,
    subset: &'r str,
    error: Option<String>,
}

impl EpochObserver for Watch<'_, '_> {
    fn after_epoch(&mut self, epoch: usize, rows: &[MetricRecord]) -> EpochControl {
        let Some(row) = rows.iter().find(|r| r.subset == self.subset) else {
            self.error = Some(format!(
                "epoch {epoch}: no `{}` metrics row for the objective",
                self.subset
            ));
            return EpochControl::Stop;
        };
        let value = self.metric.of(row).unwrap_or(f64::NAN);
        // A diverging loss fails the trial whatever the objective metric says.
        let loss = rows.iter().find_map(|r| r.loss.filter(|l| !l.is_finite()));
        let value = if loss.is_some() { f64::NAN } else { value };
        match self.reporter.report(value) {
            Verdict::Continue => EpochControl::Continue,
            Verdict::Prune => EpochControl::Prune,
            Verdict::Fail => EpochControl::Stop,
        }
    }
}

impl Objective for TrainObjective<'_> {
    fn seed(&self, trial: &Trial<'_>) -> u64 {
        if self.params.vary_seed {
            self.params.train.seed.wrapping_add(u64::from(trial.id))
        } else {
            self.params.train.seed
        }
    }

    fn run(&self, trial: &Trial<'_>, reporter: &mut Reporter<'_>) -> Result<(), String> {
        let mut train = apply(&self.params.train, trial.params)
            .map_err(|e| format!("trial {}: {}", trial.id, chain(&e)))?;
        train.seed = self.seed(trial);
        // Combinations the per-parameter plan-time check could not see (e.g. nesterov with
        // adam) fail the trial, not the study.
        let kinds: BTreeMap<String, String> = self
            .ctx
            .inputs
            .iter()
            .map(|i| (i.stage.clone(), i.kind.clone()))
            .collect();
        Train
            .validate(&train, &kinds)
            .map_err(|e| format!("invalid train params: {e}"))?;
        if train.phase.is_none() {
            train.phase = Some(self.ctx.stage.clone());
        }
        let mut watch = Watch {
            reporter,
            metric: self.params.objective.metric,
            subset: &self.params.objective.subset,
            error: None,
        };
        let run = TrainRun {
            out_dir: trial.dir.clone(),
            run_id: format!("{}-trial-{:05}", self.ctx.stage, trial.id),
            phase: self.ctx.stage.clone(),
            log_prefix: format!("trial {}: ", trial.id),
            observer: Some(&mut watch),
        };
        grasp_train::run_train(&train, self.ctx, self.inputs.clone(), run)
            .map_err(|e| chain(&e).to_string())?;
        match watch.error {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }
}

fn run_stage(params: &SearchParams, ctx: &StageContext) -> Result<(), SearchError> {
    let key = study_key(params, ctx);
    let located = workspace_output(ctx);
    let (journal_dir, previous) = if let Some((ws, output)) = &located {
        let study_root = ws.output_dir(output).join("study");
        // Journals of other studies of this output are stale.
        if let Ok(entries) = std::fs::read_dir(&study_root) {
            for e in entries.flatten() {
                if e.file_name().to_string_lossy() != key.as_str() {
                    let _ = std::fs::remove_dir_all(e.path());
                }
            }
        }
        let previous = ws
            .read_manifest(output)?
            .map(|m| ws.output_dir(output).join(m.version));
        (study_root.join(&key), previous)
    } else {
        ctx.warn("not in a workspace's staging folder: the study will not be resumable");
        (ctx.out_dir.join(".study"), None)
    };
    let journal = Journal::open(&journal_dir)?;

    // A previous committed version of the same study.
    let mut earlier: Vec<TrialRecord> = Vec::new();
    if let Some(prev) = &previous
        && let Ok(text) = std::fs::read_to_string(prev.join("study.json"))
        && let Ok(file) = serde_json::from_str::<StudyFile>(&text)
        && file.key == key
    {
        earlier = trials::read_trials(&prev.join(trials::TRIALS.name))?;
        if let Some(best) = file.best_trial {
            let dir = journal.trial_dir(best);
            if !dir.exists() {
                for part in TRAIN_OUTPUTS {
                    if prev.join(part).exists() {
                        link_tree(&prev.join(part), &dir.join(part))?;
                    }
                }
            }
        }
        ctx.info(format!(
            "previous version has {} trials of this study",
            earlier.len()
        ));
    }

    let inputs = TrainInputs::read(ctx)?;
    let cfg = StudyConfig {
        name: ctx.stage.clone(),
        space: params.space.clone(),
        sampler: params.sampler,
        pruner: params.pruner,
        direction: params.objective.direction,
        reduce: params.objective.reduce,
        n_trials: params.n_trials,
        parallel: params.parallel,
        seed: params.seed,
    };
    let objective = TrainObjective {
        ctx,
        params,
        inputs: &inputs,
    };
    let log = |m: String| ctx.info(m);
    let outcome = study::run_study(&cfg, &objective, &journal, &earlier, &log)?;
    let Some(best_id) = outcome.best else {
        let count = |s: crate::TrialState| outcome.trials.iter().filter(|t| t.state == s).count();
        return Err(SearchError::Config(format!(
            "no trial completed ({} failed, {} pruned); the journal keeps them for a rerun",
            count(crate::TrialState::Failed),
            count(crate::TrialState::Pruned)
        )));
    };
    let best = outcome
        .trials
        .iter()
        .find(|t| t.trial_id == best_id)
        .expect("best is a trial");

    // The output: the best trial's train output, the trials table, the best params.
    let best_dir = journal.trial_dir(best_id);
    if !best_dir.join("checkpoints").join("best").exists() {
        return Err(SearchError::Config(format!(
            "the best trial's checkpoint is missing from {}",
            best_dir.display()
        )));
    }
    for part in TRAIN_OUTPUTS {
        if best_dir.join(part).exists() {
            link_tree(&best_dir.join(part), &ctx.out_dir.join(part))?;
        }
    }
    let mut writer = ctx.writer(trials::TRIALS)?;
    writer.write_rows(&outcome.trials)?;
    writer.finish()?;
    let values = best.param_values()?;
    let best_train = apply(&params.train, &values)?;
    let best_json = serde_json::json!({
        "trial_id": best_id,
        "objective": best.objective,
        "params": values,
        "train": best_train,
    });
    let text = serde_json::to_string_pretty(&best_json).expect("json");
    grasp_io::write_atomic(&ctx.out_dir.join("best_params.json"), text.as_bytes())?;
    let study_file = StudyFile {
        key,
        best_trial: Some(best_id),
        trials: outcome.trials.len(),
    };
    let text = serde_json::to_string_pretty(&study_file).expect("json");
    grasp_io::write_atomic(&ctx.out_dir.join("study.json"), text.as_bytes())?;
    if located.is_none() {
        let _ = std::fs::remove_dir_all(&journal_dir);
    }
    ctx.info(format!(
        "study done: {} trials ({} this run), best trial {best_id} with objective {:.5}: {}",
        outcome.trials.len(),
        outcome.ran,
        best.objective.unwrap_or(f64::NAN),
        best.params_json
    ));
    Ok(())
}

/// A space for tests and examples: `name → distribution`.
pub fn space_of(entries: &[(&str, Distribution)]) -> Space {
    entries
        .iter()
        .map(|(k, v)| ((*k).to_owned(), v.clone()))
        .collect()
}
