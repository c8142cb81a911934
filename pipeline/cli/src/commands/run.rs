//! `grasp run`, `grasp status`, `grasp kinds`.

use std::collections::BTreeSet;
use std::io::Write;
use std::path::PathBuf;

use anyhow::{Context, Result};
use grasp_engine::{Plan, RunOptions, Shard, StageStatus};

#[derive(Debug, clap::Args)]
pub struct RunArgs {
    /// The pipeline file (YAML).
    pub pipeline: PathBuf,
    /// Rerun this stage even if it is fresh (repeatable).
    #[arg(long, value_name = "STAGE")]
    pub force: Vec<String>,
    /// Run only this stage (repeatable); its inputs must be committed.
    #[arg(long, value_name = "STAGE")]
    pub only: Vec<String>,
    /// Rerun this stage and every stage downstream of it.
    #[arg(long, value_name = "STAGE")]
    pub from: Option<String>,
    /// Show what would run and why; run nothing.
    #[arg(long)]
    pub dry_run: bool,
    /// Run shard I of N of the shardable stages (e.g. `--shard 3/8` in a Slurm array); a later
    /// plain run merges the shards and continues.
    #[arg(long, value_name = "I/N", value_parser = parse_shard)]
    pub shard: Option<Shard>,
    /// Use this workspace instead of the pipeline's `workspace:`: a folder, or an object-store
    /// URL (`s3://bucket/prefix`, `gs://…`, `az://…`; credentials and endpoint from the
    /// store's environment variables, e.g. `AWS_ENDPOINT`).
    #[arg(short, long, value_name = "DIR|URL", env = crate::env_vars::GRASP_WORKSPACE)]
    pub workspace: Option<String>,
}

fn parse_shard(s: &str) -> Result<Shard, String> {
    Shard::parse(s)
}

#[derive(Debug, clap::Args)]
pub struct StatusArgs {
    /// The pipeline file (YAML).
    pub pipeline: PathBuf,
    /// Use this workspace instead of the pipeline's `workspace:` (a folder or a URL).
    #[arg(short, long, value_name = "DIR|URL", env = crate::env_vars::GRASP_WORKSPACE)]
    pub workspace: Option<String>,
}

fn load(path: &std::path::Path, workspace: Option<&str>) -> Result<Plan> {
    Ok(Plan::load_in(path, &crate::kinds::registry(), workspace)?)
}

pub fn run(args: &RunArgs, quiet: bool) -> Result<()> {
    let plan = load(&args.pipeline, args.workspace.as_deref())?;
    let options = RunOptions {
        force: args.force.iter().cloned().collect::<BTreeSet<_>>(),
        only: args.only.iter().cloned().collect(),
        from: args.from.clone(),
        dry_run: args.dry_run,
        shard: args.shard,
        quiet,
    };
    let started = std::time::Instant::now();
    let result = grasp_engine::run(&plan, &options);
    match result {
        Ok(summary) => {
            let mut out = std::io::stdout().lock();
            out.write_all(summary.table().as_bytes())?;
            tracing::info!(
                "pipeline {} done in {:.1} s; workspace {}",
                plan.path.display(),
                started.elapsed().as_secs_f64(),
                plan.workspace.location()
            );
            Ok(())
        }
        Err(e) => Err(e).with_context(|| format!("running {}", args.pipeline.display())),
    }
}

pub fn status(args: &StatusArgs) -> Result<()> {
    let plan = load(&args.pipeline, args.workspace.as_deref())?;
    let mut out = std::io::stdout().lock();
    for (stage, kind, status) in grasp_engine::status(&plan)? {
        let s = match status {
            StageStatus::Fresh => "fresh".to_owned(),
            StageStatus::Missing => "missing".to_owned(),
            StageStatus::Stale(why) => format!("stale: {why}"),
        };
        writeln!(out, "{stage:<16} {kind:<10} {s}")?;
    }
    Ok(())
}

pub fn kinds() -> Result<()> {
    let mut out = std::io::stdout().lock();
    for k in crate::kinds::registry().kinds() {
        writeln!(
            out,
            "{:<10} {}{}",
            k.kind(),
            k.describe(),
            if k.shardable() { " (shardable)" } else { "" }
        )?;
    }
    Ok(())
}
