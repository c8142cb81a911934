//! Running a plan: selection, parallel scheduling and atomic commits. The lock and clean-up
//! ([`crate::lock`]), staleness ([`crate::staleness`]), output scanning and digests
//! ([`crate::output`]), shard merges ([`crate::shards`]) and lineage ([`crate::lineage`]) are
//! modules of their own.

use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Instant;

use grasp_io::Manifest;
use grasp_schema::error::chain;
use indicatif::{MultiProgress, ProgressDrawTarget};

use crate::lineage::{now_us, record_lineage};
use crate::lock::{clean_leftovers, lock};
use crate::output::{content_digest, io_err, scan_output};
use crate::shards::{complete_shards, merge_shards};
use crate::staleness::staleness;
use crate::{EngineError, InputOutput, Plan, PlannedStage, Shard, StageContext};

/// What to run.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Rerun these stages even if fresh.
    pub force: BTreeSet<String>,
    /// Consider only these stages (their inputs must be committed already).
    pub only: BTreeSet<String>,
    /// Rerun this stage and everything downstream of it, even if fresh.
    pub from: Option<String>,
    /// Say what would run, run nothing.
    pub dry_run: bool,
    /// Run only shard I of N of the shardable stages.
    pub shard: Option<Shard>,
    /// No progress bars.
    pub quiet: bool,
}

/// What happened to a stage.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum StageOutcome {
    /// Ran and committed.
    Done,
    /// Fresh: its committed output matches its fingerprint.
    Skipped,
    /// Would run (dry run), with the reason.
    WouldRun(String),
    /// Not selected by --only/--from, or not shardable in a shard run.
    NotSelected,
    /// Its shard was written; a plain run merges the shards.
    ShardDone,
    /// An input failed or is missing.
    Blocked(String),
    Failed(String),
}

impl StageOutcome {
    pub fn label(&self) -> &'static str {
        match self {
            StageOutcome::Done => "done",
            StageOutcome::Skipped => "skipped",
            StageOutcome::WouldRun(_) => "would run",
            StageOutcome::NotSelected => "not selected",
            StageOutcome::ShardDone => "shard done",
            StageOutcome::Blocked(_) => "blocked",
            StageOutcome::Failed(_) => "failed",
        }
    }
}

/// One line of the summary.
#[derive(Debug, Clone)]
pub struct StageReport {
    pub stage: String,
    pub kind: String,
    pub outcome: StageOutcome,
    pub rows: BTreeMap<String, u64>,
    pub seconds: f64,
}

/// The result of `run`.
#[derive(Debug, Clone)]
pub struct RunSummary {
    pub run_id: String,
    pub stages: Vec<StageReport>,
}

impl RunSummary {
    /// The summary as a text table (stage, kind, status, rows, seconds).
    pub fn table(&self) -> String {
        let mut rows = vec![[
            "stage".to_owned(),
            "kind".into(),
            "status".into(),
            "rows".into(),
            "seconds".into(),
        ]];
        for s in &self.stages {
            let status = match &s.outcome {
                StageOutcome::Failed(e) => {
                    format!("failed: {}", e.lines().next().unwrap_or_default())
                }
                StageOutcome::Blocked(why) | StageOutcome::WouldRun(why) => {
                    format!("{}: {why}", s.outcome.label())
                }
                o => o.label().to_owned(),
            };
            let r = s
                .rows
                .iter()
                .map(|(t, n)| format!("{t}={n}"))
                .collect::<Vec<_>>()
                .join(" ");
            rows.push([
                s.stage.clone(),
                s.kind.clone(),
                status,
                r,
                format!("{:.1}", s.seconds),
            ]);
        }
        let widths: Vec<usize> = (0..5)
            .map(|c| rows.iter().map(|r| r[c].chars().count()).max().unwrap_or(0))
            .collect();
        let mut out = String::new();
        for r in rows {
            let line: Vec<String> = r
                .iter()
                .zip(&widths)
                .map(|(c, w)| format!("{c:<w$}"))
                .collect();
            out.push_str(line.join("  ").trim_end());
            out.push('\n');
        }
        out
    }
}

/// A run id: the start time in microseconds and the process id. Within one process the time
/// part strictly increases, so two runs started in the same microsecond (a library caller's
/// back-to-back runs on a busy machine) never share a version name.
fn new_run_id() -> String {
    use std::sync::atomic::{AtomicI64, Ordering};
    static LAST_US: AtomicI64 = AtomicI64::new(0);
    let now = now_us();
    let prev = LAST_US
        .fetch_update(Ordering::SeqCst, Ordering::SeqCst, |last| {
            Some(now.max(last + 1))
        })
        .expect("the closure always returns Some");
    format!("{:013x}-{:x}", now.max(prev + 1), std::process::id())
}

/// Runs a plan. Returns the summary; an `Err` for stages that failed comes after every stage
/// that could run has run.
pub fn run(plan: &Plan, options: &RunOptions) -> Result<RunSummary, EngineError> {
    let run_id = new_run_id();
    for name in options
        .force
        .iter()
        .chain(&options.only)
        .chain(&options.from)
    {
        if plan.stage(name).is_none() {
            return Err(EngineError::Selection(format!(
                "no stage `{name}` in {} (stages: {})",
                plan.path.display(),
                plan.stages
                    .iter()
                    .map(|s| s.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            )));
        }
    }
    let _lock = if options.dry_run {
        None
    } else {
        Some(lock(&plan.workspace, options.shard.is_some(), &run_id)?)
    };
    if !options.dry_run && options.shard.is_none() {
        clean_leftovers(plan)?;
    }
    let from_set = options.from.as_ref().map(|f| plan.downstream(f));
    let selected = |name: &str| -> bool {
        (options.only.is_empty() || options.only.contains(name))
            && from_set.as_ref().is_none_or(|s| s.contains(name))
    };
    let forced = |name: &str| -> bool {
        options.force.contains(name) || from_set.as_ref().is_some_and(|s| s.contains(name))
    };

    let multi = MultiProgress::with_draw_target(if options.quiet {
        ProgressDrawTarget::hidden()
    } else {
        ProgressDrawTarget::stderr()
    });

    // Scheduling state.
    let mut reports: BTreeMap<String, StageReport> = BTreeMap::new();
    let mut pending: Vec<&PlannedStage> = plan.stages.iter().collect();
    let (tx, rx) = std::sync::mpsc::channel::<StageReport>();
    let lineage = Mutex::new(());
    std::thread::scope(|scope| -> Result<(), EngineError> {
        let mut running = 0usize;
        loop {
            // Start every stage whose inputs are settled, up to the parallel limit.
            let mut i = 0;
            while i < pending.len() {
                let stage = pending[i];
                let inputs_settled = stage.inputs.iter().all(|n| reports.contains_key(n));
                if !inputs_settled {
                    i += 1;
                    continue;
                }
                let blocked = stage.inputs.iter().find_map(|n| match &reports[n].outcome {
                    StageOutcome::Failed(_) | StageOutcome::Blocked(_) => {
                        Some(format!("input `{n}` did not complete"))
                    }
                    StageOutcome::WouldRun(_) => Some(format!("input `{n}` would run first")),
                    _ => None,
                });
                let decision = if let Some(why) = blocked {
                    Some(StageOutcome::Blocked(why))
                } else if !selected(&stage.name)
                    || (options.shard.is_some() && !stage.kind.shardable())
                {
                    Some(StageOutcome::NotSelected)
                } else {
                    let why = if forced(&stage.name) {
                        Some("forced".to_owned())
                    } else {
                        staleness(plan, stage)?
                    };
                    match why {
                        None => Some(StageOutcome::Skipped),
                        Some(why) if options.dry_run => Some(StageOutcome::WouldRun(why)),
                        Some(_) => None,
                    }
                };
                if let Some(outcome) = decision {
                    pending.remove(i);
                    // Read once (in a store, each read is a request).
                    let rows = plan
                        .workspace
                        .read_manifest(&stage.output)?
                        .map(|m| m.tables);
                    if outcome == StageOutcome::Skipped && !options.dry_run {
                        let tables = rows.as_ref().expect("fresh means committed");
                        record_lineage(
                            plan,
                            stage,
                            &run_id,
                            "skipped",
                            None,
                            tables,
                            now_us(),
                            now_us(),
                            None,
                            &lineage,
                        )?;
                    }
                    let rows = rows.unwrap_or_default();
                    reports.insert(
                        stage.name.clone(),
                        StageReport {
                            stage: stage.name.clone(),
                            kind: stage.kind.kind().to_owned(),
                            outcome,
                            rows,
                            seconds: 0.0,
                        },
                    );
                    i = 0; // Settling a stage may settle others.
                    continue;
                }
                if running >= plan.parallel_stages {
                    i += 1;
                    continue;
                }
                // The inputs must be committed.
                let mut missing = None;
                let mut inputs = Vec::new();
                for n in &stage.inputs {
                    let input = plan.stage(n).expect("validated");
                    match plan.workspace.read_manifest(&input.output)? {
                        Some(m) => inputs.push(InputOutput {
                            stage: n.clone(),
                            kind: input.kind.kind().to_owned(),
                            dir: plan.workspace.version_dir(&input.output, &m)?,
                            manifest: m,
                        }),
                        None => missing = Some(n.clone()),
                    }
                }
                pending.remove(i);
                if let Some(n) = missing {
                    reports.insert(
                        stage.name.clone(),
                        StageReport {
                            stage: stage.name.clone(),
                            kind: stage.kind.kind().to_owned(),
                            outcome: StageOutcome::Blocked(format!(
                                "input `{n}` has no committed output; run it first"
                            )),
                            rows: BTreeMap::new(),
                            seconds: 0.0,
                        },
                    );
                    i = 0;
                    continue;
                }
                running += 1;
                let tx = tx.clone();
                let (run_id, multi, lineage) = (&run_id, &multi, &lineage);
                scope.spawn(move || {
                    let report =
                        execute(plan, stage, &inputs, options.shard, run_id, multi, lineage);
                    let _ = tx.send(report);
                });
            }
            if running == 0 {
                break;
            }
            let report = rx.recv().expect("a worker reports");
            running -= 1;
            reports.insert(report.stage.clone(), report);
        }
        Ok(())
    })?;
    let stages: Vec<StageReport> = plan
        .stages
        .iter()
        .map(|s| reports.remove(&s.name).expect("every stage settled"))
        .collect();
    let failed: Vec<String> = stages
        .iter()
        .filter_map(|s| match &s.outcome {
            StageOutcome::Failed(e) => Some(format!("{}: {e}", s.stage)),
            _ => None,
        })
        .collect();
    let summary = RunSummary { run_id, stages };
    if failed.is_empty() {
        Ok(summary)
    } else {
        Err(EngineError::StagesFailed(failed))
    }
}

/// Runs one stage into staging and commits it; never panics the scheduler.
fn execute(
    plan: &Plan,
    stage: &PlannedStage,
    inputs: &[InputOutput],
    shard: Option<Shard>,
    run_id: &str,
    multi: &MultiProgress,
    lineage: &Mutex<()>,
) -> StageReport {
    let started = Instant::now();
    let started_us = now_us();
    // A spinner per running stage (hidden when stderr is not a terminal or --quiet).
    let spinner = multi.add(indicatif::ProgressBar::new_spinner());
    spinner.set_style(
        indicatif::ProgressStyle::with_template("{spinner} {prefix:>12} {msg} {elapsed}")
            .expect("template"),
    );
    spinner.set_prefix(stage.name.clone());
    spinner.set_message(format!("{} running", stage.kind.kind()));
    spinner.enable_steady_tick(std::time::Duration::from_millis(200));
    let log_rel = PathBuf::from(&stage.name).join(format!("{run_id}.log"));
    let result = execute_inner(plan, stage, inputs, shard, run_id, multi, &log_rel);
    let log_path = plan.workspace.logs_dir().join(&log_rel);
    if log_path.exists()
        && let Err(e) = plan.workspace.publish_file(&log_path)
    {
        tracing::warn!(stage = %stage.name, "uploading the log: {}", chain(&e));
    }
    let ended_us = now_us();
    spinner.finish_and_clear();
    let (outcome, rows, error) = match result {
        Ok((rows, sharded)) => (
            if sharded {
                StageOutcome::ShardDone
            } else {
                StageOutcome::Done
            },
            rows,
            None,
        ),
        Err(e) => {
            let msg = chain(e.as_ref()).to_string();
            tracing::error!(stage = %stage.name, "{msg}");
            (
                StageOutcome::Failed(msg.clone()),
                BTreeMap::new(),
                Some(msg),
            )
        }
    };
    let label = match &outcome {
        StageOutcome::Done => "done",
        StageOutcome::ShardDone => "shard_done",
        _ => "failed",
    };
    if let Err(e) = record_lineage(
        plan, stage, run_id, label, error, &rows, started_us, ended_us, shard, lineage,
    ) {
        tracing::error!(stage = %stage.name, "recording lineage: {}", chain(&e));
    }
    StageReport {
        stage: stage.name.clone(),
        kind: stage.kind.kind().to_owned(),
        outcome,
        rows,
        seconds: started.elapsed().as_secs_f64(),
    }
}

type Executed = (BTreeMap<String, u64>, bool);

fn execute_inner(
    plan: &Plan,
    stage: &PlannedStage,
    inputs: &[InputOutput],
    shard: Option<Shard>,
    run_id: &str,
    multi: &MultiProgress,
    log_rel: &Path,
) -> Result<Executed, Box<dyn std::error::Error + Send + Sync>> {
    let ws = &plan.workspace;
    let log_path = ws.logs_dir().join(log_rel);
    fs::create_dir_all(log_path.parent().expect("log parent"))
        .map_err(io_err("creating folder", &log_path))?;
    let log = fs::File::create(&log_path).map_err(io_err("creating", &log_path))?;
    let shards_root = ws
        .output_dir(&stage.output)
        .join("shards")
        .join(&stage.fingerprint);
    let make_ctx = |out_dir: PathBuf, shard: Option<Shard>, log: fs::File| StageContext {
        stage: stage.name.clone(),
        kind: stage.kind.kind(),
        base_dir: plan.base_dir.clone(),
        out_dir,
        shard,
        inputs: inputs.to_vec(),
        fingerprint: stage.fingerprint.clone(),
        tables: plan.tables.clone(),
        log: Mutex::new(log),
        progress: multi.clone(),
    };

    if let Some(shard) = shard {
        // A shard process: write this shard's output beside the others', for a later merge.
        let done = shards_root.join(shard.dir_name());
        let staging = shards_root.join(format!(".{}-{run_id}", shard.dir_name()));
        fs::create_dir_all(&staging).map_err(io_err("creating folder", &staging))?;
        let ctx = make_ctx(staging.clone(), Some(shard), log);
        ctx.info(format!(
            "shard {shard} of `{}` ({})",
            stage.name, stage.fingerprint
        ));
        if let Err(e) = stage.kind.run(&stage.params, &ctx) {
            let _ = fs::remove_dir_all(&staging);
            return Err(Box::new(e));
        }
        if done.exists() {
            fs::remove_dir_all(&done).map_err(io_err("removing", &done))?;
        }
        fs::rename(&staging, &done).map_err(io_err("renaming into place", &done))?;
        ws.publish_shard(&done, run_id)?;
        let (rows, _) = scan_output(&done, &plan.tables)?;
        return Ok((rows, true));
    }

    let version = format!("v-{run_id}");
    // What the commit checks is still current (in a store: the manifest's version now).
    let (old, token) = ws.read_manifest_versioned(&stage.output)?;
    let staging = ws.staging_dir().join(format!("{}-{run_id}", stage.output));
    fs::create_dir_all(&staging).map_err(io_err("creating folder", &staging))?;
    let ctx = make_ctx(staging.clone(), None, log);
    ctx.info(format!(
        "running `{}` ({}), fingerprint {}",
        stage.name,
        stage.kind.kind(),
        stage.fingerprint
    ));

    ws.fetch_shards(&shards_root)?;
    let shard_dirs = complete_shards(&shards_root);
    let result = if let Some((count, present)) = shard_dirs {
        // Merge: run the shards nobody ran, then gather every shard's parts.
        for index in (0..count).filter(|i| !present.contains(i)) {
            let s = Shard { index, count };
            let dir = shards_root.join(s.dir_name());
            let tmp = shards_root.join(format!(".{}-{run_id}", s.dir_name()));
            fs::create_dir_all(&tmp).map_err(io_err("creating folder", &tmp))?;
            let log = fs::OpenOptions::new()
                .append(true)
                .open(&log_path)
                .map_err(io_err("opening", &log_path))?;
            let sctx = make_ctx(tmp.clone(), Some(s), log);
            stage.kind.run(&stage.params, &sctx)?;
            fs::rename(&tmp, &dir).map_err(io_err("renaming into place", &dir))?;
        }
        ctx.info(format!("merging {count} shards"));
        merge_shards(&shards_root, count, &staging)
            .map_err(|e| Box::new(e) as Box<dyn std::error::Error + Send + Sync>)
    } else {
        stage
            .kind
            .run(&stage.params, &ctx)
            .map_err(|e| Box::new(e) as Box<dyn std::error::Error + Send + Sync>)
    };
    if let Err(e) = result {
        ctx.warn(format!("failed: {}", chain(e.as_ref())));
        let _ = fs::remove_dir_all(&staging);
        return Err(e);
    }
    let (tables, files) = scan_output(&staging, &plan.tables)?;
    // Its contract: downstream validation trusted that the kind writes only what it declares.
    if let Some(t) = tables.keys().find(|t| !stage.contract.provides(t)) {
        let _ = fs::remove_dir_all(&staging);
        return Err(Box::new(crate::StageError::msg(format!(
            "wrote table `{t}`, which its kind `{}` does not declare (it writes: {})",
            stage.kind.kind(),
            stage
                .contract
                .writes
                .iter()
                .map(crate::Output::name)
                .collect::<Vec<_>>()
                .join(", ")
        ))));
    }
    // Commit: move the version into place, then atomically publish it by the manifest.
    let out_dir = ws.output_dir(&stage.output);
    fs::create_dir_all(&out_dir).map_err(io_err("creating folder", &out_dir))?;
    let final_dir = out_dir.join(&version);
    fs::rename(&staging, &final_dir).map_err(io_err("renaming into place", &final_dir))?;
    // In a store: every file under the version's fresh prefix first, the manifest last.
    ws.publish_dir(&final_dir)?;
    let manifest = Manifest {
        stage: stage.name.clone(),
        kind: stage.kind.kind().to_owned(),
        fingerprint: stage.fingerprint.clone(),
        version: version.clone(),
        params: stage.params.clone(),
        inputs: stage.input_fingerprints.clone(),
        input_digests: inputs
            .iter()
            .filter_map(|i| Some((i.stage.clone(), i.manifest.content_digest.clone()?)))
            .collect(),
        content_digest: Some(content_digest(&final_dir)?),
        tables: tables.clone(),
        files,
        committed_at_us: now_us(),
        engine_version: crate::ENGINE_VERSION.to_owned(),
        source_digest: stage.source_digest.clone(),
    };
    if let Err(e) = ws.commit_manifest(&stage.output, &manifest, Some(&token)) {
        let _ = ws.remove_dir(&final_dir);
        return Err(Box::new(e));
    }
    ctx.info(format!("committed {version}: {tables:?}"));
    // The old version is garbage now.
    if let Some(old) = old
        && old.version != version
        && let Err(e) = ws.remove_dir(&out_dir.join(&old.version))
    {
        ctx.warn(format!(
            "removing old version {}: {}",
            old.version,
            chain(&e)
        ));
    }
    if shards_root.exists()
        && let Err(e) = ws.remove_dir(&out_dir.join("shards"))
    {
        ctx.warn(format!("removing merged shards: {}", chain(&e)));
    }
    Ok((tables, false))
}

#[cfg(test)]
mod run_id_tests {
    /// Regression: run ids were the time in microseconds and the pid, so two runs started in
    /// one microsecond shared a version name.
    #[test]
    fn run_ids_in_one_process_are_distinct_and_increasing() {
        let ids: Vec<String> = (0..1000).map(|_| super::new_run_id()).collect();
        for w in ids.windows(2) {
            assert!(w[0] < w[1], "{} then {}", w[0], w[1]);
        }
    }
}
