//! Step two: raw spec → validated plan, a DAG in dependency order with fingerprints.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use grasp_io::Workspace;
use serde_json::{Value, json};

use crate::contract::Contract;
use crate::fingerprint::{HashCache, fingerprint_of, source_digest};
use crate::spec::SpecFile;
use crate::{DynStage, ENGINE_VERSION, EngineError, Registry};

/// A validated stage.
#[derive(Clone)]
pub struct PlannedStage {
    pub name: String,
    pub kind: Arc<dyn DynStage>,
    /// Output folder name.
    pub output: String,
    pub inputs: Vec<String>,
    /// Validated params, defaults filled in.
    pub params: Value,
    /// Input stage → its fingerprint.
    pub input_fingerprints: BTreeMap<String, String>,
    pub source_digest: Option<String>,
    pub fingerprint: String,
    /// What it reads and writes.
    pub contract: Contract,
}

impl std::fmt::Debug for PlannedStage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PlannedStage")
            .field("name", &self.name)
            .field("kind", &self.kind.kind())
            .field("fingerprint", &self.fingerprint)
            .finish_non_exhaustive()
    }
}

/// A validated pipeline: stages in dependency order.
#[derive(Debug, Clone)]
pub struct Plan {
    pub path: PathBuf,
    pub base_dir: PathBuf,
    pub workspace: Workspace,
    pub parallel_stages: usize,
    /// Topological order; ties broken by name, so the order is deterministic.
    pub stages: Vec<PlannedStage>,
    /// Every table the registry knows ([`Registry::tables`]).
    pub tables: Vec<grasp_schema::TableDef>,
}

fn valid_name(name: &str) -> bool {
    !name.is_empty()
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
        && !name.starts_with(['-', '.'])
}

impl Plan {
    /// Reads, parses and validates a pipeline file.
    pub fn load(path: &Path, registry: &Registry) -> Result<Plan, EngineError> {
        Plan::from_spec(&SpecFile::read(path)?, registry)
    }

    /// [`Plan::load`] with the workspace replaced by `workspace` (`grasp run -w`): an
    /// object-store URL or a folder, relative to the current folder.
    pub fn load_in(
        path: &Path,
        registry: &Registry,
        workspace: Option<&str>,
    ) -> Result<Plan, EngineError> {
        let mut file = SpecFile::read(path)?;
        if let Some(w) = workspace {
            let is_path = !grasp_io::remote::is_store_url(w) && !w.starts_with("file://");
            file.spec.workspace = match std::env::current_dir() {
                Ok(cwd) if is_path => cwd.join(w),
                _ => PathBuf::from(w),
            };
        }
        Plan::from_spec(&file, registry)
    }

    /// Validates a parsed pipeline.
    pub fn from_spec(file: &SpecFile, registry: &Registry) -> Result<Plan, EngineError> {
        let spec = &file.spec;
        let base_dir = file
            .path
            .parent()
            .map(Path::to_owned)
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or_else(|| PathBuf::from("."));
        if spec.stages.is_empty() {
            return Err(EngineError::Spec {
                path: file.path.clone(),
                line: 1,
                column: 1,
                message: "the pipeline has no stages".into(),
            });
        }
        // Names, kinds, inputs, outputs.
        let mut outputs: BTreeMap<String, String> = BTreeMap::new();
        for (name, stage) in &spec.stages {
            if !valid_name(name) {
                return Err(file.stage_error(
                    name,
                    "a stage name may hold only letters, digits, `_` and `-`",
                ));
            }
            if registry.get(&stage.kind).is_none() {
                return Err(file.stage_error(
                    name,
                    format!(
                        "unknown kind `{}` (known: {})",
                        stage.kind,
                        registry.names().join(", ")
                    ),
                ));
            }
            for input in &stage.inputs {
                if !spec.stages.contains_key(input) {
                    return Err(file.stage_error(name, format!("unknown input `{input}`")));
                }
                if input == name {
                    return Err(file.stage_error(name, "a stage cannot be its own input"));
                }
            }
            let output = stage.output.clone().unwrap_or_else(|| name.clone());
            if !valid_name(&output) {
                return Err(file.stage_error(
                    name,
                    format!("output name `{output}` is not a valid folder name"),
                ));
            }
            if let Some(other) = outputs.insert(output.clone(), name.clone()) {
                return Err(file.stage_error(
                    name,
                    format!("stages `{other}` and `{name}` both write output `{output}`"),
                ));
            }
        }
        let order = topological_order(file)?;
        // Validate params and fingerprint in dependency order.
        let mut planned: BTreeMap<String, PlannedStage> = BTreeMap::new();
        let mut stages = Vec::new();
        let workspace =
            Workspace::open(&spec.workspace.to_string_lossy(), &base_dir).map_err(|e| {
                EngineError::File {
                    path: file.path.clone(),
                    message: format!("workspace: {}", grasp_schema::error::chain(&e)),
                }
            })?;
        let mut hashes = HashCache::load(workspace.source_hash_cache());
        for name in order {
            let stage = &spec.stages[&name];
            let kind = registry.get(&stage.kind).expect("checked");
            let input_kinds: BTreeMap<String, String> = stage
                .inputs
                .iter()
                .map(|i| (i.clone(), spec.stages[i].kind.clone()))
                .collect();
            let params = kind
                .validate_params(&Value::Object(stage.params.clone()), &input_kinds)
                .map_err(|e| file.stage_error(&name, format!("params: {e}")))?;
            let input_fingerprints: BTreeMap<String, String> = stage
                .inputs
                .iter()
                .map(|i| (i.clone(), planned[i].fingerprint.clone()))
                .collect();
            let contract = kind.contract(&params);
            let inputs: BTreeMap<&str, &Contract> = stage
                .inputs
                .iter()
                .map(|i| (i.as_str(), &planned[i].contract))
                .collect();
            let others: BTreeMap<&str, (&Contract, &'static str)> = planned
                .iter()
                .map(|(n, p)| (n.as_str(), (&p.contract, p.kind.kind())))
                .collect();
            if let Some(msg) =
                crate::contract::unmet(&contract, &inputs, &others, |t| registry.kinds_writing(t))
            {
                return Err(file.stage_error(&name, msg));
            }
            let source_digest = source_digest(&kind.source_paths(&params, &base_dir), &mut hashes);
            let fingerprint = fingerprint_of(&json!({
                "engine": ENGINE_VERSION,
                "kind": kind.kind(),
                "kind_version": kind.version(),
                "params": params,
                "inputs": input_fingerprints,
                "sources": source_digest,
                "schemas": written_schemas_digest(kind.writes()),
            }));
            let p = PlannedStage {
                name: name.clone(),
                kind,
                output: stage.output.clone().unwrap_or_else(|| name.clone()),
                inputs: stage.inputs.clone(),
                params,
                input_fingerprints,
                source_digest,
                fingerprint,
                contract,
            };
            planned.insert(name.clone(), p.clone());
            stages.push(p);
        }
        hashes.save();
        Ok(Plan {
            workspace,
            path: file.path.clone(),
            base_dir,
            parallel_stages: spec.parallel_stages.unwrap_or(2).max(1),
            stages,
            tables: registry.tables(),
        })
    }

    pub fn stage(&self, name: &str) -> Option<&PlannedStage> {
        self.stages.iter().find(|s| s.name == name)
    }

    /// `name` and every stage downstream of it.
    pub fn downstream(&self, name: &str) -> BTreeSet<String> {
        let mut set = BTreeSet::from([name.to_owned()]);
        // Stages are in topological order, so one pass suffices.
        for s in &self.stages {
            if s.inputs.iter().any(|i| set.contains(i)) {
                set.insert(s.name.clone());
            }
        }
        set
    }
}

/// Kahn's algorithm with a sorted ready set; a cycle is an error naming its stages.
fn topological_order(file: &SpecFile) -> Result<Vec<String>, EngineError> {
    let stages = &file.spec.stages;
    let mut indegree: BTreeMap<&str, usize> = stages
        .iter()
        .map(|(n, s)| (n.as_str(), s.inputs.len()))
        .collect();
    let mut ready: BTreeSet<&str> = indegree
        .iter()
        .filter(|(_, d)| **d == 0)
        .map(|(n, _)| *n)
        .collect();
    let mut order = Vec::new();
    while let Some(n) = ready.pop_first() {
        order.push(n.to_owned());
        for (m, s) in stages {
            if s.inputs.iter().any(|i| i == n) {
                let d = indegree.get_mut(m.as_str()).expect("stage");
                *d -= 1;
                if *d == 0 {
                    ready.insert(m);
                }
            }
        }
    }
    if order.len() < stages.len() {
        let cycle: Vec<&str> = indegree
            .iter()
            .filter(|(_, d)| **d > 0)
            .map(|(n, _)| *n)
            .collect();
        return Err(file.stage_error(
            cycle[0],
            format!("inputs form a cycle through {}", cycle.join(", ")),
        ));
    }
    Ok(order)
}

/// BLAKE3 of the schemas (fields, types, docs: `grasp_schema::schema_json`) of the tables a kind
/// writes: a stage whose tables change layout reruns, so that no committed output of the old
/// layout is read against the new schema (a column added to `grasps` would otherwise fail
/// every reader of a fresh `ingest` output).
fn written_schemas_digest(writes: &[crate::Output]) -> String {
    let mut h = blake3::Hasher::new();
    for t in writes.iter().filter_map(crate::Output::table) {
        h.update(grasp_schema::schema_json(t).as_bytes());
        h.update(b"\n");
    }
    h.finalize().to_hex()[..32].to_owned()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Output;

    fn one_column() -> Vec<arrow::datatypes::Field> {
        vec![grasp_schema::field(
            "a",
            arrow::datatypes::DataType::Utf8,
            false,
            "A.",
        )]
    }

    fn two_columns() -> Vec<arrow::datatypes::Field> {
        let mut v = one_column();
        v.push(grasp_schema::field(
            "b",
            arrow::datatypes::DataType::UInt32,
            true,
            "B.",
        ));
        v
    }

    /// Regression: a column added to a table left the stages writing it fresh, and readers then
    /// failed on their committed files of the old layout.
    #[test]
    fn the_fingerprint_follows_the_schemas_of_the_tables_written() {
        const OLD: grasp_schema::TableDef =
            grasp_schema::TableDef::new("t", "T.", "test", one_column);
        const NEW: grasp_schema::TableDef =
            grasp_schema::TableDef::new("t", "T.", "test", two_columns);
        let old = written_schemas_digest(&[Output::Table(OLD), Output::Artifact("x")]);
        let new = written_schemas_digest(&[Output::Table(NEW), Output::Artifact("x")]);
        assert_ne!(old, new);
        assert_eq!(old, written_schemas_digest(&[Output::Table(OLD)]));
    }
}
