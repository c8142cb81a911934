//! Bad input never changes what is committed (issue 15, part 7): an `ingest` stage that fails on
//! a corrupt input file leaves its previously committed output as it was, byte for byte, and
//! nothing in staging; the error names the file.

use crate::common;

use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};

use grasp_engine::{Plan, Registry, RunOptions};
use grasp_ingest::stage::IngestStage;

const FIXTURES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/cornell");

const PIPELINE: &str = "\
workspace: ws
stages:
  cornell: { kind: ingest, params: { format: cornell, root: data, background: remove } }
";

/// The Cornell fixtures with their 640×480 images and background (as in the Cornell test).
fn dataset(root: &Path) {
    common::copy_dir(Path::new(FIXTURES), root);
    common::write_rgb(&root.join("01/pcd0001r.png"), 640, 480, |x, y| {
        if (200..=400).contains(&x) && (250..=360).contains(&y) {
            [200, 60, 40]
        } else {
            [100, 100, 100]
        }
    });
    common::write_rgb(&root.join("02/pcd0002r.png"), 640, 480, |_, _| [1, 2, 3]);
    common::write_rgb(&root.join("backgrounds/pcdb_0001.png"), 640, 480, |_, _| {
        [100, 100, 100]
    });
}

/// Every file under `dir`, by path relative to it.
fn tree(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_owned()];
    while let Some(d) = stack.pop() {
        for entry in fs::read_dir(&d).unwrap() {
            let p = entry.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.insert(
                    p.strip_prefix(dir).unwrap().to_owned(),
                    fs::read(&p).unwrap(),
                );
            }
        }
    }
    out
}

fn run(pipeline: &Path) -> Result<(), String> {
    let mut registry = Registry::new();
    registry.register(IngestStage);
    let plan = Plan::load(pipeline, &registry).map_err(|e| e.to_string())?;
    let options = RunOptions {
        quiet: true,
        ..RunOptions::default()
    };
    grasp_engine::run(&plan, &options)
        .map(drop)
        .map_err(|e| format!("{e:#}"))
}

#[test]
fn a_failing_ingest_keeps_the_committed_output() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    dataset(&data);
    let pipeline = dir.path().join("pipeline.yaml");
    fs::write(&pipeline, PIPELINE).unwrap();
    run(&pipeline).unwrap();
    let stages = dir.path().join("ws/stages");
    let committed = tree(&stages);
    assert!(
        committed.keys().any(|p| p.ends_with("MANIFEST.json")),
        "{:?}",
        committed.keys()
    );
    assert!(
        committed
            .keys()
            .any(|p| p.extension().is_some_and(|e| e == "parquet")),
        "{:?}",
        committed.keys()
    );

    let mapping = data.join("backgrounds/backgroundMapping.txt");
    let good = fs::read(&mapping).unwrap();
    let corrupt: [&[u8]; 4] = [
        // Not UTF-8.
        b"pcd0001r.png \xff\xfe\x00pcdb_0001.png\n",
        // Cut in the middle of a line.
        b"pcd0001r.png pcdb_0001.png\npcd0002",
        // Three tokens on a line.
        b"pcd0001r.png pcdb_0001.png extra\n",
        // Random bytes.
        &[
            0x89, 0x50, 0x4e, 0x47, 0x0d, 0x0a, 0x1a, 0x0a, 0x20, 0x41, 0x20, 0x42, 0x20,
        ],
    ];
    for bytes in corrupt {
        fs::write(&mapping, bytes).unwrap();
        let err = run(&pipeline).unwrap_err();
        assert!(
            err.contains("cornell") && err.contains("backgroundMapping.txt"),
            "{err}"
        );
        assert_eq!(
            tree(&stages),
            committed,
            "the committed output changed after: {err}"
        );
        let staging = dir.path().join("ws/.grasp/staging");
        assert!(
            !staging.exists() || fs::read_dir(&staging).unwrap().count() == 0,
            "staging left behind"
        );
    }

    // The good file back: the stage is fresh again (its fingerprint is the committed one).
    fs::write(&mapping, good).unwrap();
    run(&pipeline).unwrap();
    assert_eq!(tree(&stages), committed);
}
