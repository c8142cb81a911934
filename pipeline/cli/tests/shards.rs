//! The Slurm job-array recipes of `deploy/slurm/` run as an array would run them: each task's
//! script with its `SLURM_ARRAY_*` variables (here as local processes, one after another and two
//! at once), then the merge script; the merged tables hold exactly the rows of an unsharded run.
//!
//! This runs the recipes, not Slurm: a real single-node cluster is not part of CI.

use std::path::{Path, PathBuf};
use std::process::Command;

use grasp_schema::{GraspRecord, SceneRecord};

const PIPELINE: &str = "workspace: ws
stages:
  sim:
    kind: simulate
    params:
      scenes: 4
      seed: 5
      ground: { type: plane }
      rocks: null
      settle: { min_steps: 480, max_steps: 480 }
      camera: { intrinsics: { custom: { width_px: 160, height_px: 120, fx: 103.92, fy: 103.92, cx: 79.5, cy: 59.5 } } }
      lighting: { shadow_map_px: 0 }
  label:
    kind: label
    inputs: [sim]
    params: { sampling: { trials_per_scene: 3 }, seed: 2, threads: 1 }
";

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn script(dir: &Path, name: &str, envs: &[(&str, String)]) -> Command {
    let mut c = Command::new("bash");
    c.arg(repo().join("deploy/slurm").join(name))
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

#[test]
fn the_slurm_array_recipe_merges_to_the_unsharded_tables() {
    let (sharded, plain) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    for d in [sharded.path(), plain.path()] {
        std::fs::write(d.join("pipeline.yaml"), PIPELINE).unwrap();
    }
    // Three array tasks; tasks 1 and 2 at once, as an array's tasks run.
    let task = |i: usize| {
        script(
            sharded.path(),
            "shards.sbatch",
            &[
                ("SLURM_ARRAY_TASK_ID", i.to_string()),
                ("SLURM_ARRAY_TASK_COUNT", "3".into()),
            ],
        )
    };
    check(&task(0).output().unwrap(), "task 0");
    let (mut t1, mut t2) = (task(1), task(2));
    let (c1, c2) = (t1.spawn().unwrap(), t2.spawn().unwrap());
    check(&c1.wait_with_output().unwrap(), "task 1");
    check(&c2.wait_with_output().unwrap(), "task 2");
    check(
        &script(sharded.path(), "merge.sbatch", &[])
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

/// A task submitted outside an array says how to submit it.
#[test]
fn the_shard_script_outside_an_array_says_how_to_submit_it() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("pipeline.yaml"), PIPELINE).unwrap();
    let out = script(dir.path(), "shards.sbatch", &[]).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("submit as an array"), "{err}");
}
