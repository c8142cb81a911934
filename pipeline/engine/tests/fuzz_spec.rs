//! Bad input never panics (issue 15, part 7): a pipeline file truncated, mutated or replaced by
//! random bytes (see `io/tests/support/fuzz.rs`) parses ([`SpecFile::read`]) or fails with an
//! error naming the file, and so does the plan's first validation pass (stage names, kinds;
//! an empty registry: the kinds live in higher crates). Seeds: the example pipelines of
//! `data/pipelines`, and one with YAML anchors and merge keys (the `<<` path of the parser).

#[path = "../../io/tests/support/fuzz.rs"]
mod fuzz;

use std::fs;
use std::path::Path;

use fuzz::{Input, Target};
use grasp_engine::spec::SpecFile;
use grasp_engine::{Plan, Registry};

const PIPELINES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/pipelines");

const MERGE_KEYS: &str = "\
workspace: ws
parallel_stages: 2
stages:
  a: { kind: count, params: &p { rows: 7, label: x } }
  b:
    kind: count
    inputs: [a]
    params: { <<: *p, label: y }
    description: \"b reads a\"
  c: { kind: concat, inputs: [a, b], output: c_out }
";

fn read(_: &Path, file: &Path) -> Result<(), String> {
    let spec = SpecFile::read(file).map_err(|e| e.to_string())?;
    match Plan::from_spec(&spec, &Registry::new()) {
        Ok(_) => Ok(()),
        Err(e) => Err(e.to_string()),
    }
}

fn pipelines() -> Target {
    let seed = |name: &str| fs::read(Path::new(PIPELINES).join(name)).unwrap();
    Target::new("pipeline yaml", read)
        .seed("pipeline.yaml", seed("quickstart.yaml"))
        .seed("pipeline.yaml", seed("reference.yaml"))
        .seed("pipeline.yaml", seed("saved-model.yaml"))
        .seed("pipeline.yaml", MERGE_KEYS.as_bytes().to_vec())
}

#[test]
fn fuzz_pipeline_yaml() {
    pipelines().fuzz(256);
}

/// The seeds parse; their plan fails only on the kinds (the registry is empty), naming the
/// file and the line of the first stage.
#[test]
fn seeds_parse() {
    let t = pipelines();
    for seed in 0..4 {
        let path = t.dir().join("pipeline.yaml");
        t.regression(seed, &Input::Seed);
        let spec = SpecFile::read(&path).unwrap();
        let err = Plan::from_spec(&spec, &Registry::new())
            .unwrap_err()
            .to_string();
        assert!(err.contains("unknown kind"), "{err}");
        assert!(err.starts_with(&path.display().to_string()), "{err}");
    }
}
