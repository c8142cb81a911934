//! The scheduler recipes of `deploy/` run as their schedulers would run them: the Slurm array's
//! script with each task's `SLURM_ARRAY_*` variables, and `deploy/shard.sh` with a Kubernetes
//! Indexed Job's `JOB_COMPLETION_INDEX` (here as local processes, one after another and two at
//! once), then the merge; the merged tables hold exactly the rows of an unsharded run.
//!
//! This runs the recipes, not Slurm or Kubernetes: a real cluster is not part of CI.

use std::path::{Path, PathBuf};
use std::process::Command;

use grasp_schema::{GraspRecord, SceneRecord};

/// The small pipeline of the scheduler checks (4 scenes, 3 trials each; both stages shardable),
/// the one `deploy/slurm/test-array.sh` runs under a real Slurm.
const PIPELINE: &str = include_str!("../../../deploy/slurm/array-check.yaml");

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn script(dir: &Path, name: &str, envs: &[(&str, String)]) -> Command {
    let mut c = Command::new("bash");
    c.arg(repo().join("deploy").join(name))
        .current_dir(dir)
        .env("PIPELINE", dir.join("pipeline.yaml"))
        .env("GRASP", env!("CARGO_BIN_EXE_grasp"))
        .env("SLURM_CPUS_PER_TASK", "1");
    for (k, v) in envs {
        c.env(k, v);
    }
    c
}

fn check(out: &std::process::Output, what: &str) {
    assert!(
        out.status.success(),
        "{what}: {}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
}

fn rows<R: grasp_schema::Record + std::fmt::Debug>(
    dir: &Path,
    stage: &str,
    table: &str,
) -> Vec<String> {
    let ws = grasp_io::Workspace::new(dir.join("ws"));
    let m = ws.read_manifest(stage).unwrap().expect("committed");
    let mut rows: Vec<String> = grasp_io::read_records::<R>(&ws.table_dir(stage, &m, table))
        .unwrap()
        .iter()
        .map(|r| format!("{r:?}"))
        .collect();
    rows.sort();
    rows
}

/// How a scheduler starts shard `i` of 3.
#[derive(Clone, Copy)]
enum Scheduler {
    Slurm,
    Kubernetes,
}

fn shards_merge_to_the_unsharded_tables(scheduler: Scheduler) {
    let (sharded, plain) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    for d in [sharded.path(), plain.path()] {
        std::fs::write(d.join("pipeline.yaml"), PIPELINE).unwrap();
    }
    // Three tasks; tasks 1 and 2 at once, as an array's tasks or a Job's pods run.
    let task = |i: usize| match scheduler {
        Scheduler::Slurm => script(
            sharded.path(),
            "slurm/shards.sbatch",
            &[
                ("SLURM_ARRAY_TASK_ID", i.to_string()),
                ("SLURM_ARRAY_TASK_COUNT", "3".into()),
            ],
        ),
        Scheduler::Kubernetes => script(
            sharded.path(),
            "shard.sh",
            &[
                ("JOB_COMPLETION_INDEX", i.to_string()),
                ("SHARD_COUNT", "3".into()),
            ],
        ),
    };
    check(&task(0).output().unwrap(), "task 0");
    let (mut t1, mut t2) = (task(1), task(2));
    let (c1, c2) = (t1.spawn().unwrap(), t2.spawn().unwrap());
    check(&c1.wait_with_output().unwrap(), "task 1");
    check(&c2.wait_with_output().unwrap(), "task 2");
    check(
        &script(sharded.path(), "slurm/merge.sbatch", &[])
            .output()
            .unwrap(),
        "merge",
    );
    let out = Command::new(env!("CARGO_BIN_EXE_grasp"))
        .args(["run", "--quiet"])
        .arg(plain.path().join("pipeline.yaml"))
        .output()
        .unwrap();
    check(&out, "unsharded run");
    let scenes = rows::<SceneRecord>(sharded.path(), "sim", "scenes");
    assert_eq!(scenes.len(), 4);
    assert_eq!(scenes, rows::<SceneRecord>(plain.path(), "sim", "scenes"));
    let grasps = rows::<GraspRecord>(sharded.path(), "label", "grasps");
    assert_eq!(grasps.len(), 12);
    assert_eq!(grasps, rows::<GraspRecord>(plain.path(), "label", "grasps"));
}

#[test]
fn the_slurm_array_recipe_merges_to_the_unsharded_tables() {
    shards_merge_to_the_unsharded_tables(Scheduler::Slurm);
}

#[test]
fn the_indexed_job_recipe_merges_to_the_unsharded_tables() {
    shards_merge_to_the_unsharded_tables(Scheduler::Kubernetes);
}

/// A task submitted outside an array says how to submit it.
#[test]
fn the_shard_script_outside_an_array_says_how_to_submit_it() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("pipeline.yaml"), PIPELINE).unwrap();
    let out = script(dir.path(), "slurm/shards.sbatch", &[])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("submit as an array"), "{err}");
    let out = script(dir.path(), "shard.sh", &[]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("no shard index"), "{err}");
}
