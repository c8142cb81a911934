//! Stage kinds: the trait a stage implements, its type-erased form, and the registry.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use serde::{Serialize, de::DeserializeOwned};
use serde_json::Value;

use grasp_schema::{Table, TableDef};

use crate::contract::{Contract, Output, Reads};
use crate::{StageContext, StageError};

/// A kind of stage (`simulate`, `ingest`, `train`, …).
///
/// `Params` is the typed, validated form of the stage's `params:`; it should use
/// `#[serde(deny_unknown_fields)]` and document every field with its default.
pub trait StageKind: Send + Sync + 'static {
    type Params: DeserializeOwned + Serialize + schemars::JsonSchema + Send + Sync;

    /// The `kind:` name in pipeline files.
    const KIND: &'static str;

    /// Bump when the kind's output for the same params changes: it is part of the fingerprint.
    const VERSION: u32 = 1;

    /// Every table and artifact this kind can write: what downstream stages may read from
    /// it. A stage that commits anything else fails. The tables listed here are the ones the
    /// [`Registry`] knows: registering the kind registers them.
    const WRITES: &'static [Output];

    /// What a stage of this kind reads from its inputs, given its params: a pipeline whose
    /// inputs do not write a required one is refused at validation.
    fn reads(&self, params: &Self::Params) -> Reads;

    /// One line for `grasp run --help` and the JSON Schema.
    fn describe(&self) -> &'static str;

    /// Whether `grasp run --shard I/N` may split this stage over N processes.
    fn shardable(&self) -> bool {
        false
    }

    /// Checks beyond what the types say (ranges, combinations). `inputs` are the input stages'
    /// kinds, by name.
    fn validate(
        &self,
        _params: &Self::Params,
        _inputs: &BTreeMap<String, String>,
    ) -> Result<(), String> {
        Ok(())
    }

    /// External files the stage reads (datasets, meshes), resolved against `base_dir`; their
    /// contents (not their times or the folder they sit in) enter the fingerprint.
    fn source_paths(&self, _params: &Self::Params, _base_dir: &Path) -> Vec<PathBuf> {
        Vec::new()
    }

    /// Does the work, writing tables with `ctx.writer(..)` and files with `ctx.out_path(..)`.
    fn run(&self, params: &Self::Params, ctx: &StageContext) -> Result<(), StageError>;
}

/// A stage kind with its params as JSON: what the engine holds.
pub trait DynStage: Send + Sync {
    fn kind(&self) -> &'static str;
    fn version(&self) -> u32;
    fn describe(&self) -> &'static str;
    fn shardable(&self) -> bool;
    /// JSON Schema of the params.
    fn params_schema(&self) -> Value;
    /// Validates params and returns their canonical form (defaults filled in).
    fn validate_params(
        &self,
        params: &Value,
        inputs: &BTreeMap<String, String>,
    ) -> Result<Value, String>;
    fn source_paths(&self, params: &Value, base_dir: &Path) -> Vec<PathBuf>;
    /// The contract of a stage with these (validated) params.
    fn contract(&self, params: &Value) -> Contract;
    /// [`StageKind::WRITES`].
    fn writes(&self) -> &'static [Output];
    fn run(&self, params: &Value, ctx: &StageContext) -> Result<(), StageError>;
}

struct Erased<K>(K);

impl<K: StageKind> DynStage for Erased<K> {
    fn kind(&self) -> &'static str {
        K::KIND
    }
    fn version(&self) -> u32 {
        K::VERSION
    }
    fn describe(&self) -> &'static str {
        self.0.describe()
    }
    fn shardable(&self) -> bool {
        self.0.shardable()
    }
    fn params_schema(&self) -> Value {
        serde_json::to_value(schemars::schema_for!(K::Params)).expect("schema is JSON")
    }
    fn validate_params(
        &self,
        params: &Value,
        inputs: &BTreeMap<String, String>,
    ) -> Result<Value, String> {
        let typed: K::Params = serde_json::from_value(params.clone()).map_err(|e| e.to_string())?;
        self.0.validate(&typed, inputs)?;
        serde_json::to_value(&typed).map_err(|e| e.to_string())
    }
    fn source_paths(&self, params: &Value, base_dir: &Path) -> Vec<PathBuf> {
        serde_json::from_value::<K::Params>(params.clone())
            .map(|p| self.0.source_paths(&p, base_dir))
            .unwrap_or_default()
    }
    fn contract(&self, params: &Value) -> Contract {
        let reads = serde_json::from_value::<K::Params>(params.clone())
            .map(|p| self.0.reads(&p).0)
            .unwrap_or_default();
        Contract {
            reads,
            writes: K::WRITES,
        }
    }
    fn writes(&self) -> &'static [Output] {
        K::WRITES
    }
    fn run(&self, params: &Value, ctx: &StageContext) -> Result<(), StageError> {
        let typed: K::Params = serde_json::from_value(params.clone())
            .map_err(|e| StageError::msg(format!("params: {e}")))?;
        self.0.run(&typed, ctx)
    }
}

/// The stage kinds a binary offers, and the tables they write: the one registry of tables.
///
/// The core tables of `grasp-schema` are always in it; every other table enters with the
/// kind that lists it in its [`StageKind::WRITES`]. `grasp schema`, `grasp sql`, eval and the
/// report iterate [`Registry::tables`] instead of lists of their own.
#[derive(Clone)]
pub struct Registry {
    kinds: BTreeMap<&'static str, Arc<dyn DynStage>>,
    tables: BTreeMap<&'static str, TableDef>,
    artifacts: BTreeMap<&'static str, &'static str>,
}

impl Default for Registry {
    fn default() -> Registry {
        Registry {
            kinds: BTreeMap::new(),
            tables: Table::ALL.iter().map(|t| (t.name(), t.def())).collect(),
            artifacts: BTreeMap::new(),
        }
    }
}

impl std::fmt::Debug for Registry {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_list().entries(self.kinds.keys()).finish()
    }
}

impl Registry {
    pub fn new() -> Registry {
        Registry::default()
    }

    /// Adds a kind and the tables it writes. Panics on a duplicate kind, on two tables of one
    /// name from different crates, and on a name that is a table of one kind and an artifact
    /// of another (programming errors).
    pub fn register<K: StageKind>(&mut self, kind: K) -> &mut Self {
        let old = self.kinds.insert(K::KIND, Arc::new(Erased(kind)));
        assert!(old.is_none(), "stage kind `{}` registered twice", K::KIND);
        for out in K::WRITES {
            match *out {
                Output::Table(t) => {
                    let old = self.tables.entry(t.name).or_insert(t);
                    assert!(
                        old.owner == t.owner && old.doc == t.doc,
                        "table `{}` defined twice ({} and {})",
                        t.name,
                        old.owner,
                        t.owner
                    );
                    assert!(
                        !self.artifacts.contains_key(t.name),
                        "`{}` is a table of `{}` and an artifact of `{}`",
                        t.name,
                        K::KIND,
                        self.artifacts[t.name]
                    );
                }
                Output::Artifact(a) => {
                    assert!(
                        !self.tables.contains_key(a),
                        "`{a}` is an artifact of `{}` and a table",
                        K::KIND
                    );
                    self.artifacts.entry(a).or_insert(K::KIND);
                }
            }
        }
        self
    }

    /// Every table: the core tables, then those of the registered kinds, by name.
    pub fn tables(&self) -> Vec<TableDef> {
        self.tables.values().copied().collect()
    }

    /// The tables outside the core schema (the stage crates' tables), by name.
    pub fn stage_tables(&self) -> Vec<TableDef> {
        self.tables
            .values()
            .filter(|t| Table::from_name(t.name).is_none())
            .copied()
            .collect()
    }

    /// The table `name`.
    pub fn table(&self, name: &str) -> Option<TableDef> {
        self.tables.get(name).copied()
    }

    pub fn get(&self, name: &str) -> Option<Arc<dyn DynStage>> {
        self.kinds.get(name).cloned()
    }

    pub fn names(&self) -> Vec<&'static str> {
        self.kinds.keys().copied().collect()
    }

    pub fn kinds(&self) -> impl Iterator<Item = &Arc<dyn DynStage>> {
        self.kinds.values()
    }

    /// The kinds that can write `name`.
    pub fn kinds_writing(&self, name: &str) -> Vec<&'static str> {
        self.kinds
            .iter()
            .filter(|(_, k)| k.writes().iter().any(|o| o.name() == name))
            .map(|(n, _)| *n)
            .collect()
    }
}
