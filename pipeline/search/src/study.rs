//! A study: trials drawn by a sampler, run by an [`Objective`], watched by a pruner, recorded
//! in a [`Journal`] as they finish, so that an interrupted study resumes where it stopped.
//!
//! Trials run in rounds of `parallel` consecutive ids. Every trial of a round is sampled and
//! pruned against the same snapshot (the trials with smaller ids than the round's first), and
//! the round's results are recorded in id order, so a study is deterministic per seed
//! whatever the timing, and a resumed study draws what the uninterrupted one would have.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use serde_json::Value;

use crate::pruner::PrunerConfig;
use crate::sampler::SamplerConfig;
use crate::space::{self, ParamValues, Space};
use crate::trials::{TrialParam, TrialRecord, TrialState};
use crate::{Direction, Reduce, SearchError};

/// Everything that defines a study's run.
#[derive(Debug, Clone)]
pub struct StudyConfig {
    /// The `study` column (the stage name).
    pub name: String,
    pub space: Space,
    pub sampler: SamplerConfig,
    pub pruner: PrunerConfig,
    pub direction: Direction,
    pub reduce: Reduce,
    /// Trials in the whole study (finished ones of earlier runs count).
    pub n_trials: usize,
    /// Trials run at once.
    pub parallel: usize,
    pub seed: u64,
}

/// One trial as the objective sees it.
#[derive(Debug)]
pub struct Trial<'a> {
    pub id: u32,
    pub params: &'a ParamValues,
    /// An empty folder the trial may write into; the best trial's is kept.
    pub dir: PathBuf,
}

/// What the pruner says after a reported value.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    Continue,
    /// Stop: the trial is not promising.
    Prune,
    /// Stop: the value is not finite; the trial is recorded as failed.
    Fail,
}

/// Receives a trial's intermediate values (one per epoch) and answers with the pruner's
/// verdict.
#[derive(Debug)]
pub struct Reporter<'a> {
    values: Vec<f64>,
    pruner: PrunerConfig,
    history: &'a [TrialRecord],
    direction: Direction,
    verdict: Verdict,
}

impl Reporter<'_> {
    /// Reports the value after the next epoch.
    pub fn report(&mut self, value: f64) -> Verdict {
        if self.verdict != Verdict::Continue {
            return self.verdict;
        }
        self.values.push(value);
        self.verdict = if !value.is_finite() {
            Verdict::Fail
        } else if self
            .pruner
            .should_prune(&self.values, self.history, self.direction)
        {
            Verdict::Prune
        } else {
            Verdict::Continue
        };
        self.verdict
    }

    pub fn values(&self) -> &[f64] {
        &self.values
    }

    pub fn verdict(&self) -> Verdict {
        self.verdict
    }
}

/// What a study optimises: a `train` run, or (in tests) a cheap function.
pub trait Objective: Sync {
    /// The seed the trial runs with (recorded in `trials`).
    fn seed(&self, _trial: &Trial<'_>) -> u64 {
        0
    }
    /// Runs a trial, reporting one value per epoch and stopping when a report answers other
    /// than [`Verdict::Continue`]. An `Err` records a failed trial (the study goes on).
    fn run(&self, trial: &Trial<'_>, reporter: &mut Reporter<'_>) -> Result<(), String>;
}

/// The study's persistent state: one JSON file per finished trial and the best trial's
/// folder, in `dir`.
#[derive(Debug, Clone)]
pub struct Journal {
    dir: PathBuf,
    sync: bool,
}

impl Journal {
    pub fn open(dir: impl Into<PathBuf>) -> Result<Journal, SearchError> {
        let dir = dir.into();
        std::fs::create_dir_all(&dir).map_err(|e| SearchError::io("creating folder", &dir, e))?;
        Ok(Journal { dir, sync: true })
    }

    /// Whether records are fsynced (default true: they survive a power cut). Without, a
    /// record is still written under a temporary name and renamed, so a killed process never
    /// leaves half a record (what tests with thousands of trials use).
    pub fn with_sync(mut self, sync: bool) -> Journal {
        self.sync = sync;
        self
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The folder of trial `id`.
    pub fn trial_dir(&self, id: u32) -> PathBuf {
        self.dir.join(format!("trial-{id:05}"))
    }

    fn record_path(&self, id: u32) -> PathBuf {
        self.dir.join(format!("trial-{id:05}.json"))
    }

    /// Every recorded trial, by id.
    pub fn load(&self) -> Result<Vec<TrialRecord>, SearchError> {
        let mut out = Vec::new();
        let entries =
            std::fs::read_dir(&self.dir).map_err(|e| SearchError::io("listing", &self.dir, e))?;
        for entry in entries.flatten() {
            let name = entry.file_name().to_string_lossy().into_owned();
            let is_json = Path::new(&name)
                .extension()
                .is_some_and(|e| e.eq_ignore_ascii_case("json"));
            if !(name.starts_with("trial-") && is_json) {
                continue;
            }
            let path = entry.path();
            let text =
                std::fs::read_to_string(&path).map_err(|e| SearchError::io("reading", &path, e))?;
            let t: TrialRecord = serde_json::from_str(&text).map_err(|e| SearchError::Trials {
                path: path.clone(),
                message: e.to_string(),
            })?;
            out.push(t);
        }
        out.sort_by_key(|t| t.trial_id);
        Ok(out)
    }

    /// Records a finished trial (atomically).
    pub fn record(&self, t: &TrialRecord) -> Result<(), SearchError> {
        let text = serde_json::to_string_pretty(t).expect("record serialises");
        let path = self.record_path(t.trial_id);
        if self.sync {
            grasp_io::write_atomic(&path, text.as_bytes())?;
        } else {
            let tmp = self.dir.join(format!(".trial-{:05}.json.tmp", t.trial_id));
            std::fs::write(&tmp, text).map_err(|e| SearchError::io("writing", &tmp, e))?;
            std::fs::rename(&tmp, &path)
                .map_err(|e| SearchError::io("renaming into place", &path, e))?;
        }
        Ok(())
    }
}

/// The result of [`run_study`].
#[derive(Debug, Clone)]
pub struct StudyOutcome {
    /// Every trial, by id (earlier runs' included).
    pub trials: Vec<TrialRecord>,
    /// The best complete trial.
    pub best: Option<u32>,
    /// Trials this run ran.
    pub ran: usize,
}

/// The best complete trial of `trials` (the earlier one on ties).
pub fn best_trial(trials: &[TrialRecord], direction: Direction) -> Option<&TrialRecord> {
    let mut best: Option<&TrialRecord> = None;
    for t in trials {
        let (TrialState::Complete, Some(v)) = (t.state, t.objective) else {
            continue;
        };
        if best.is_none_or(|b| direction.is_better(v, b.objective.unwrap_or(f64::NAN))) {
            best = Some(t);
        }
    }
    best
}

/// The trial params as `trials` rows.
pub fn param_rows(space: &Space, params: &ParamValues) -> Vec<TrialParam> {
    space
        .iter()
        .filter_map(|(name, dist)| {
            let v = params.get(name)?;
            let value = if dist.is_categorical() {
                dist.coord_of(v).map_or(f64::NAN, |c| match c {
                    space::Coord::Index(i) => i as f64,
                    space::Coord::Real(x) => x,
                })
            } else {
                space::numeric(v).unwrap_or(f64::NAN)
            };
            Some(TrialParam {
                name: name.clone(),
                kind: dist.kind_label().to_owned(),
                value,
                label: space::label(v),
            })
        })
        .collect()
}

fn remove_dir(dir: &Path) {
    if dir.exists() {
        let _ = std::fs::remove_dir_all(dir);
    }
}

/// Runs (or resumes) a study: `journal` holds the trials finished so far, `earlier` adds
/// trials known from elsewhere (a previous committed `trials` table). Stops after
/// `n_trials` trials in all, or when a grid is exhausted.
pub fn run_study(
    cfg: &StudyConfig,
    objective: &dyn Objective,
    journal: &Journal,
    earlier: &[TrialRecord],
    log: &(dyn Fn(String) + Sync),
) -> Result<StudyOutcome, SearchError> {
    let mut records: BTreeMap<u32, TrialRecord> =
        earlier.iter().map(|t| (t.trial_id, t.clone())).collect();
    for t in journal.load()? {
        records.insert(t.trial_id, t);
    }
    // Every known trial in the journal, so the next resume needs nothing else.
    for t in earlier {
        if !journal.record_path(t.trial_id).exists() {
            journal.record(t)?;
        }
    }
    let total = cfg
        .sampler
        .capacity(&cfg.space)
        .map_or(cfg.n_trials, |c| c.min(cfg.n_trials));
    let pending: Vec<u32> = (0..total as u32)
        .filter(|id| !records.contains_key(id))
        .collect();
    if !records.is_empty() {
        log(format!(
            "resuming study `{}`: {} trials recorded, {} to run",
            cfg.name,
            records.len(),
            pending.len()
        ));
    }
    let parallel = cfg.parallel.max(1);
    let mut best_id = best_trial(
        &records.values().cloned().collect::<Vec<_>>(),
        cfg.direction,
    )
    .map(|t| t.trial_id);
    let mut ran = 0usize;
    let mut i = 0;
    while i < pending.len() {
        let round = pending[i] as usize / parallel;
        let mut group = Vec::new();
        while i < pending.len() && pending[i] as usize / parallel == round {
            group.push(pending[i]);
            i += 1;
        }
        let start = (round * parallel) as u32;
        let history: Vec<TrialRecord> = records.range(..start).map(|(_, t)| t.clone()).collect();
        let mut drawn = Vec::new();
        for &id in &group {
            if let Some((params, by)) =
                cfg.sampler
                    .suggest(&cfg.space, &history, id, cfg.seed, cfg.direction)?
            {
                drawn.push((id, params, by));
            }
        }
        let results: Vec<TrialRecord> = std::thread::scope(|s| {
            let handles: Vec<_> = drawn
                .iter()
                .map(|(id, params, by)| {
                    let history = &history;
                    s.spawn(move || run_trial(cfg, objective, journal, *id, params, by, history))
                })
                .collect();
            handles
                .into_iter()
                .map(|h| h.join().expect("trial thread"))
                .collect()
        });
        for t in results {
            journal.record(&t)?;
            ran += 1;
            log(format!(
                "trial {} {}: {} after {} epochs ({:.1} s){}",
                t.trial_id,
                t.params_json,
                t.state.as_str(),
                t.intermediate.len(),
                t.seconds,
                match (&t.objective, &t.error) {
                    (Some(v), _) => format!(", objective {v:.5}"),
                    (None, Some(e)) => format!(": {e}"),
                    _ => String::new(),
                }
            ));
            let is_best = t.state == TrialState::Complete
                && t.objective.is_some_and(|v| {
                    best_id
                        .and_then(|b| records.get(&b))
                        .and_then(|b| b.objective)
                        .is_none_or(|b| cfg.direction.is_better(v, b))
                });
            if is_best {
                if let Some(old) = best_id {
                    remove_dir(&journal.trial_dir(old));
                }
                best_id = Some(t.trial_id);
            } else {
                remove_dir(&journal.trial_dir(t.trial_id));
            }
            records.insert(t.trial_id, t);
        }
    }
    Ok(StudyOutcome {
        trials: records.into_values().collect(),
        best: best_id,
        ran,
    })
}

fn run_trial(
    cfg: &StudyConfig,
    objective: &dyn Objective,
    journal: &Journal,
    id: u32,
    params: &ParamValues,
    by: &str,
    history: &[TrialRecord],
) -> TrialRecord {
    let dir = journal.trial_dir(id);
    remove_dir(&dir);
    let trial = Trial {
        id,
        params,
        dir: dir.clone(),
    };
    let seed = objective.seed(&trial);
    let mut reporter = Reporter {
        values: Vec::new(),
        pruner: cfg.pruner,
        history,
        direction: cfg.direction,
        verdict: Verdict::Continue,
    };
    let t0 = Instant::now();
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        objective.run(&trial, &mut reporter)
    }))
    .unwrap_or_else(|p| {
        Err(format!(
            "panicked: {}",
            p.downcast_ref::<String>()
                .map(String::as_str)
                .or_else(|| p.downcast_ref::<&str>().copied())
                .unwrap_or("?")
        ))
    });
    let seconds = t0.elapsed().as_secs_f64();
    let values = reporter.values.clone();
    let (state, error) = match (result, reporter.verdict) {
        (Err(e), _) => (TrialState::Failed, Some(e)),
        (Ok(()), Verdict::Fail) => (
            TrialState::Failed,
            Some(format!(
                "non-finite objective value {} at epoch {}",
                values.last().copied().unwrap_or(f64::NAN),
                values.len().saturating_sub(1)
            )),
        ),
        (Ok(()), Verdict::Prune) => (TrialState::Pruned, None),
        (Ok(()), Verdict::Continue) if values.is_empty() => {
            (TrialState::Failed, Some("reported no value".into()))
        }
        (Ok(()), Verdict::Continue) => (TrialState::Complete, None),
    };
    let objective_value = (state == TrialState::Complete)
        .then(|| cfg.reduce.apply(&values, cfg.direction))
        .flatten();
    let params_json = serde_json::to_string(&Value::Object(
        params.iter().map(|(k, v)| (k.clone(), v.clone())).collect(),
    ))
    .expect("params serialise");
    TrialRecord {
        study: cfg.name.clone(),
        trial_id: id,
        state,
        params_json,
        params: param_rows(&cfg.space, params),
        intermediate: values,
        objective: objective_value,
        direction: cfg.direction.as_str().to_owned(),
        seconds,
        seed,
        sampler: by.to_owned(),
        error,
    }
}
