//! Step one of parsing: YAML → raw spec (serde, `deny_unknown_fields`), errors with line and
//! column.

use std::path::{Path, PathBuf};

use indexmap::IndexMap;
use serde::Deserialize;

use crate::EngineError;

/// A pipeline file as written.
#[derive(Debug, Clone, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PipelineSpec {
    /// Workspace holding every stage's output: a folder, relative to the pipeline file, or an
    /// object-store URL (`s3://bucket/prefix`, `gs://…`, `az://…`).
    pub workspace: PathBuf,
    /// How many independent stages may run at once (default 2). Each stage is parallel inside.
    #[serde(default)]
    pub parallel_stages: Option<usize>,
    /// The stages, by name (letters, digits, `_` and `-`).
    pub stages: IndexMap<String, StageSpec>,
}

/// One stage as written.
#[derive(Debug, Clone, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct StageSpec {
    /// The stage kind (`grasp run --help` lists them).
    pub kind: String,
    /// Stages whose output tables this one reads.
    #[serde(default)]
    pub inputs: Vec<String>,
    /// The kind's parameters (each kind documents its own; unknown keys are errors).
    #[serde(default)]
    pub params: serde_json::Map<String, serde_json::Value>,
    /// Output folder name under `stages/` (default: the stage name).
    #[serde(default)]
    pub output: Option<String>,
    /// Free text for people.
    #[serde(default)]
    pub description: Option<String>,
}

/// A parsed pipeline file with its text, for locating later errors.
#[derive(Debug, Clone)]
pub struct SpecFile {
    pub path: PathBuf,
    pub text: String,
    pub spec: PipelineSpec,
}

impl SpecFile {
    /// Reads and parses a pipeline file.
    pub fn read(path: &Path) -> Result<SpecFile, EngineError> {
        let text = std::fs::read_to_string(path).map_err(|e| EngineError::File {
            path: path.to_owned(),
            message: format!("cannot read pipeline file: {e}"),
        })?;
        SpecFile::parse(path, text)
    }

    /// Parses pipeline text (`path` is used in messages and to resolve relative paths).
    pub fn parse(path: &Path, text: String) -> Result<SpecFile, EngineError> {
        let spec: PipelineSpec = Self::deserialize(&text).map_err(|e| {
            let (line, column) = e.location().map_or((1, 1), |l| (l.line(), l.column()));
            // serde_yaml_ng appends " at line L column C"; we put the location in front.
            let message = e.to_string();
            let message = message
                .rsplit_once(" at line ")
                .map_or(message.as_str(), |(m, _)| m)
                .to_owned();
            EngineError::Spec {
                path: path.to_owned(),
                line,
                column,
                message,
            }
        })?;
        Ok(SpecFile {
            path: path.to_owned(),
            text,
            spec,
        })
    }

    /// YAML → spec. Merge keys (`<<: *anchor`, to share params between stages) are expanded
    /// first; only files that use them take that path, since a value-level error carries no
    /// location.
    fn deserialize(text: &str) -> Result<PipelineSpec, serde_yaml_ng::Error> {
        if !text.contains("<<") {
            return serde_yaml_ng::from_str(text);
        }
        let mut value: serde_yaml_ng::Value = serde_yaml_ng::from_str(text)?;
        value.apply_merge()?;
        serde_yaml_ng::from_value(value)
    }

    /// An error located at a stage's line (or the file's first line if it cannot be found).
    pub fn stage_error(&self, stage: &str, message: impl Into<String>) -> EngineError {
        let (line, column) = self.locate_stage(stage).unwrap_or((1, 1));
        EngineError::Spec {
            path: self.path.clone(),
            line,
            column,
            message: format!("stage `{stage}`: {}", message.into()),
        }
    }

    /// Line and column (1-based) of `<stage>:` under `stages:`.
    fn locate_stage(&self, stage: &str) -> Option<(usize, usize)> {
        let mut in_stages = false;
        for (i, line) in self.text.lines().enumerate() {
            let trimmed = line.trim_start();
            if !line.starts_with([' ', '\t']) {
                in_stages = trimmed.starts_with("stages:");
                continue;
            }
            if in_stages {
                let key = trimmed.trim_start_matches(['"', '\'']);
                if let Some(rest) = key.strip_prefix(stage)
                    && rest
                        .trim_start_matches(['"', '\''])
                        .trim_start()
                        .starts_with(':')
                {
                    return Some((i + 1, line.len() - trimmed.len() + 1));
                }
            }
        }
        None
    }
}

/// The JSON Schema of pipeline files for the kinds of `registry`: the raw spec, with each
/// stage's `params` constrained by its kind's params schema (`if kind == K then params: …`).
/// Committed as `schemas/pipeline.schema.json` so editors can validate pipelines.
pub fn pipeline_json_schema(registry: &crate::Registry) -> serde_json::Value {
    use serde_json::{Value, json};
    let mut root =
        serde_json::to_value(schemars::schema_for!(PipelineSpec)).expect("schema is JSON");
    let mut all_of = Vec::new();
    let mut defs = root.get("$defs").cloned().unwrap_or_else(|| json!({}));
    for kind in registry.kinds() {
        let mut params = kind.params_schema();
        // Lift the params schema's own definitions to the root, where `$ref`s point.
        if let Some(Value::Object(pdefs)) = params.as_object_mut().and_then(|o| o.remove("$defs")) {
            for (name, def) in pdefs {
                if let Some(existing) = defs.get(&name) {
                    assert_eq!(existing, &def, "two kinds define `{name}` differently");
                }
                defs[&name] = def;
            }
        }
        if let Some(o) = params.as_object_mut() {
            o.remove("$schema");
        }
        all_of.push(json!({
            "if": { "properties": { "kind": { "const": kind.kind() } } },
            "then": { "properties": { "params": params } },
        }));
    }
    root["$defs"] = defs;
    let kinds: Vec<&str> = registry.names();
    if let Some(stage) = root.pointer_mut("/$defs/StageSpec") {
        stage["allOf"] = Value::Array(all_of);
        stage["properties"]["kind"]["enum"] = json!(kinds);
    }
    root
}
