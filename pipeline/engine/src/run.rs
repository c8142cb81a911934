//! Running a plan: selection, parallel scheduling, atomic commits, lineage, shards, the lock.

use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::{Instant, SystemTime, UNIX_EPOCH};

use grasp_io::{IoError, Manifest, TableWriter, Workspace, WriteOptions, list_parts, row_count};
use grasp_schema::error::chain;
use grasp_schema::{RunRecord, Table};
use indicatif::{MultiProgress, ProgressDrawTarget};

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

pub(crate) fn now_us() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_micros() as i64)
}

/// The current UTC time as RFC 3339 (for log lines), without a date-time dependency.
pub(crate) fn now_rfc3339() -> String {
    let us = now_us();
    let secs = us.div_euclid(1_000_000);
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    // Civil-from-days (Howard Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}.{:03}Z",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60,
        us.rem_euclid(1_000_000) / 1000
    )
}

fn new_run_id() -> String {
    format!("{:013x}-{:x}", now_us(), std::process::id())
}

/// The workspace lock: exclusive for a plain run, shared between shard processes.
struct WorkspaceLock {
    _file: fs::File,
}

fn lock(workspace: &Workspace, shared: bool) -> Result<WorkspaceLock, EngineError> {
    let path = workspace.lock_path();
    fs::create_dir_all(path.parent().expect("lock parent"))
        .map_err(IoError::io("creating folder", &path))?;
    let mut file = fs::OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(&path)
        .map_err(IoError::io("opening lock", &path))?;
    let got = if shared {
        file.try_lock_shared()
    } else {
        file.try_lock()
    };
    match got {
        Ok(()) => {}
        Err(fs::TryLockError::WouldBlock) => {
            let holder = fs::read_to_string(&path).unwrap_or_default();
            let holder = holder.trim();
            return Err(EngineError::Locked {
                workspace: workspace.root().to_owned(),
                holder: if holder.is_empty() {
                    String::new()
                } else {
                    format!(" ({holder})")
                },
            });
        }
        Err(fs::TryLockError::Error(e)) => return Err(IoError::io("locking", &path)(e).into()),
    }
    if !shared {
        use std::io::{Seek, Write};
        let _ = file.set_len(0);
        let _ = file.seek(std::io::SeekFrom::Start(0));
        let _ = write!(file, "pid {}", std::process::id());
    }
    Ok(WorkspaceLock { _file: file })
}

fn io_err(op: &'static str, path: &Path) -> impl FnOnce(std::io::Error) -> IoError {
    IoError::io(op, path)
}

/// Removes what killed runs left behind: staging folders and uncommitted versions.
fn clean_leftovers(plan: &Plan) -> Result<(), EngineError> {
    let ws = &plan.workspace;
    let staging = ws.staging_dir();
    if staging.is_dir() {
        fs::remove_dir_all(&staging).map_err(io_err("removing", &staging))?;
    }
    for stage in &plan.stages {
        let dir = ws.output_dir(&stage.output);
        let Ok(entries) = fs::read_dir(&dir) else {
            continue;
        };
        let current = ws.read_manifest(&stage.output)?.map(|m| m.version);
        for entry in entries.flatten() {
            let name = entry.file_name().to_string_lossy().into_owned();
            let is_version = name.starts_with("v-");
            let is_tmp = name.starts_with('.');
            if (is_version && current.as_deref() != Some(name.as_str())) || is_tmp {
                let p = entry.path();
                if p.is_dir() {
                    fs::remove_dir_all(&p).map_err(io_err("removing", &p))?;
                } else {
                    fs::remove_file(&p).map_err(io_err("removing", &p))?;
                }
            }
        }
    }
    Ok(())
}

/// Decides whether a stage must run, and why.
pub(crate) fn staleness(plan: &Plan, stage: &PlannedStage) -> Result<Option<String>, EngineError> {
    let Some(m) = plan.workspace.read_manifest(&stage.output)? else {
        return Ok(Some("no committed output".into()));
    };
    // Inputs rerun since with other results (same fingerprint: `--force`, changed stage code).
    let mut rerun = Vec::new();
    for (input, read) in &m.input_digests {
        let Some(up) = plan.stage(input) else {
            continue;
        };
        if let Some(now) = plan.workspace.read_manifest(&up.output)?
            && now.content_digest.as_ref().is_some_and(|d| d != read)
        {
            rerun.push(format!(
                "input `{input}` was rerun with other results ({})",
                now.version
            ));
        }
    }
    if m.fingerprint == stage.fingerprint {
        return Ok((!rerun.is_empty()).then(|| rerun.join("; ")));
    }
    let mut why = Vec::new();
    if m.kind != stage.kind.kind() {
        why.push(format!("kind changed ({} → {})", m.kind, stage.kind.kind()));
    }
    if m.engine_version != crate::ENGINE_VERSION {
        why.push(format!(
            "engine version changed ({} → {})",
            m.engine_version,
            crate::ENGINE_VERSION
        ));
    }
    let mut changed = Vec::new();
    diff_json("", &m.params, &stage.params, &mut changed);
    if !changed.is_empty() {
        why.push(format!("params changed: {}", changed.join(", ")));
    }
    for (input, fp) in &stage.input_fingerprints {
        match m.inputs.get(input) {
            Some(old) if old == fp => {}
            Some(_) => why.push(format!("input `{input}` changed")),
            None => why.push(format!("new input `{input}`")),
        }
    }
    for input in m.inputs.keys() {
        if !stage.input_fingerprints.contains_key(input) {
            why.push(format!("input `{input}` removed"));
        }
    }
    if m.source_digest != stage.source_digest {
        why.push("source files changed".into());
    }
    why.extend(rerun);
    if why.is_empty() {
        why.push("stage code version changed".into());
    }
    Ok(Some(why.join("; ")))
}

fn diff_json(
    prefix: &str,
    old: &serde_json::Value,
    new: &serde_json::Value,
    out: &mut Vec<String>,
) {
    use serde_json::Value;
    match (old, new) {
        (Value::Object(a), Value::Object(b)) => {
            let keys: BTreeSet<&String> = a.keys().chain(b.keys()).collect();
            for k in keys {
                let p = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                match (a.get(k), b.get(k)) {
                    (Some(x), Some(y)) => diff_json(&p, x, y, out),
                    (None, Some(y)) => out.push(format!("{p} (new: {y})")),
                    (Some(x), None) => out.push(format!("{p} (removed: {x})")),
                    (None, None) => {}
                }
            }
        }
        (a, b) if a != b => out.push(format!(
            "{} ({a} → {b})",
            if prefix.is_empty() { "params" } else { prefix }
        )),
        _ => {}
    }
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
        Some(lock(&plan.workspace, options.shard.is_some())?)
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
                    if outcome == StageOutcome::Skipped && !options.dry_run {
                        let m = plan
                            .workspace
                            .read_manifest(&stage.output)?
                            .expect("fresh means committed");
                        record_lineage(
                            plan,
                            stage,
                            &run_id,
                            "skipped",
                            None,
                            &m.tables,
                            now_us(),
                            now_us(),
                            None,
                            &lineage,
                        )?;
                    }
                    let rows = plan
                        .workspace
                        .read_manifest(&stage.output)?
                        .map(|m| m.tables)
                        .unwrap_or_default();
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
                            dir: plan.workspace.output_dir(&input.output).join(&m.version),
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

/// Tables (sub-folders with Parquet parts) and other files of an output folder.
/// BLAKE3 over a committed version's files: each relative path, its length and its bytes, in
/// path order, so equal outputs have equal digests whatever the run.
fn content_digest(dir: &Path) -> Result<String, IoError> {
    let mut files = Vec::new();
    collect_files(dir, dir, &mut files);
    files.sort();
    let mut h = blake3::Hasher::new();
    for rel in &files {
        let path = dir.join(rel);
        let mut file = fs::File::open(&path).map_err(io_err("reading", &path))?;
        let len = file.metadata().map_err(io_err("reading", &path))?.len();
        h.update(rel.as_bytes());
        h.update(&[0]);
        h.update(&len.to_le_bytes());
        std::io::copy(&mut file, &mut h).map_err(io_err("reading", &path))?;
    }
    Ok(h.finalize().to_hex().to_string())
}

/// Tables are the folders of Parquet parts named after a table the stage's kind writes
/// (`contract`); everything else is a file.
/// The tables (any registered table's folder with parts, with its row count) and the other
/// files of a stage's output folder.
fn scan_output(
    dir: &Path,
    tables_known: &[grasp_schema::TableDef],
) -> Result<(BTreeMap<String, u64>, Vec<String>), IoError> {
    let mut tables = BTreeMap::new();
    let mut files = Vec::new();
    let Ok(entries) = fs::read_dir(dir) else {
        return Ok((tables, files));
    };
    let mut entries: Vec<_> = entries.flatten().collect();
    entries.sort_by_key(fs::DirEntry::file_name);
    for entry in entries {
        let path = entry.path();
        let name = entry.file_name().to_string_lossy().into_owned();
        if path.is_dir()
            && tables_known.iter().any(|t| t.name == name)
            && !list_parts(&path)?.is_empty()
        {
            tables.insert(name, row_count(&path)?);
        } else {
            collect_files(dir, &path, &mut files);
        }
    }
    Ok((tables, files))
}

fn collect_files(root: &Path, path: &Path, out: &mut Vec<String>) {
    if path.is_dir() {
        let mut entries: Vec<_> = fs::read_dir(path)
            .into_iter()
            .flatten()
            .flatten()
            .map(|e| e.path())
            .collect();
        entries.sort();
        for p in entries {
            collect_files(root, &p, out);
        }
    } else if let Ok(rel) = path.strip_prefix(root) {
        out.push(rel.display().to_string());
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
        let (rows, _) = scan_output(&done, &plan.tables)?;
        return Ok((rows, true));
    }

    let version = format!("v-{run_id}");
    let staging = ws.staging_dir().join(format!("{}-{run_id}", stage.output));
    fs::create_dir_all(&staging).map_err(io_err("creating folder", &staging))?;
    let ctx = make_ctx(staging.clone(), None, log);
    ctx.info(format!(
        "running `{}` ({}), fingerprint {}",
        stage.name,
        stage.kind.kind(),
        stage.fingerprint
    ));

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
    let old = ws.read_manifest(&stage.output)?;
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
    ws.write_manifest(&stage.output, &manifest)?;
    ctx.info(format!("committed {version}: {tables:?}"));
    // The old version is garbage now.
    if let Some(old) = old
        && old.version != version
    {
        let _ = fs::remove_dir_all(out_dir.join(old.version));
    }
    if shards_root.exists() {
        let _ = fs::remove_dir_all(out_dir.join("shards"));
    }
    Ok((tables, false))
}

/// `Some((N, present shard indices))` when shard outputs of this fingerprint exist.
fn complete_shards(root: &Path) -> Option<(usize, BTreeSet<usize>)> {
    let Ok(entries) = fs::read_dir(root) else {
        return None;
    };
    let mut count = None;
    let mut present = BTreeSet::new();
    for entry in entries.flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        if name.starts_with('.') {
            continue;
        }
        if let Some((i, n)) = name.split_once("-of-")
            && let (Ok(i), Ok(n)) = (i.parse::<usize>(), n.parse::<usize>())
        {
            if count.is_some_and(|c| c != n) {
                // Shards of different N for one fingerprint: keep the most recent N's set only.
                continue;
            }
            count = Some(n);
            present.insert(i);
        }
    }
    count.map(|c| (c, present))
}

fn merge_shards(root: &Path, count: usize, staging: &Path) -> Result<(), IoError> {
    for index in 0..count {
        let dir = root.join(Shard { index, count }.dir_name());
        for entry in fs::read_dir(&dir)
            .map_err(io_err("listing", &dir))?
            .flatten()
        {
            let src = entry.path();
            let dst_dir = staging.join(entry.file_name());
            if src.is_dir() {
                fs::create_dir_all(&dst_dir).map_err(io_err("creating folder", &dst_dir))?;
                for part in fs::read_dir(&src)
                    .map_err(io_err("listing", &src))?
                    .flatten()
                {
                    let dst = dst_dir.join(part.file_name());
                    fs::rename(part.path(), &dst).map_err(io_err("moving", &dst))?;
                }
            } else {
                let dst = staging.join(format!(
                    "shard-{index:04}-{}",
                    entry.file_name().to_string_lossy()
                ));
                fs::rename(&src, &dst).map_err(io_err("moving", &dst))?;
            }
        }
    }
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn record_lineage(
    plan: &Plan,
    stage: &PlannedStage,
    run_id: &str,
    outcome: &str,
    error: Option<String>,
    rows: &BTreeMap<String, u64>,
    started_at: i64,
    ended_at: i64,
    shard: Option<Shard>,
    lock: &Mutex<()>,
) -> Result<(), EngineError> {
    let _guard = lock
        .lock()
        .map_err(|_| EngineError::Selection("lineage lock poisoned".into()))?;
    let record = RunRecord {
        run_id: run_id.to_owned(),
        pipeline: plan.path.display().to_string(),
        stage: stage.name.clone(),
        kind: stage.kind.kind().to_owned(),
        fingerprint: stage.fingerprint.clone(),
        params_json: crate::fingerprint::canonical_json(&stage.params),
        inputs_json: serde_json::to_string(&stage.input_fingerprints).expect("json"),
        output_rows_json: serde_json::to_string(rows).expect("json"),
        started_at,
        ended_at,
        outcome: outcome.to_owned(),
        error,
        log_path: PathBuf::from("logs")
            .join(&stage.name)
            .join(format!("{run_id}.log"))
            .display()
            .to_string(),
        shard: shard.map(|s| s.to_string()),
    };
    let options = WriteOptions {
        part_prefix: format!(
            "{run_id}-{}-{}-",
            stage.name,
            shard.map_or("all".into(), |s| s.dir_name())
        ),
        ..WriteOptions::default()
    };
    let mut w = TableWriter::create(plan.workspace.runs_dir(), Table::Runs, options)?;
    w.write_records(&[record])?;
    w.finish()?;
    Ok(())
}
