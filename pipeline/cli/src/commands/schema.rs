//! `grasp schema`: print the table schemas, or write/check the committed `schemas/` folder.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use grasp_schema::Table;

#[derive(Debug, clap::Args)]
pub struct SchemaArgs {
    /// Only this table (scenes, grasps, predictions, metrics, runs, splits, or a stage table:
    /// objects, executions, trials, matches).
    pub table: Option<String>,
    /// Write every generated file (`<table>.json`, `README.md`, `pipeline.schema.json`) into DIR.
    #[arg(long, value_name = "DIR", conflicts_with = "check")]
    pub write: Option<PathBuf>,
    /// Fail if DIR differs from what the code generates (what CI runs).
    #[arg(long, value_name = "DIR")]
    pub check: Option<PathBuf>,
}

/// Every table's name and its `schemas/<table>.json` text, from the registry: the core tables,
/// then the stage tables.
fn table_files() -> Vec<(String, String)> {
    let registry = crate::kinds::registry();
    Table::ALL
        .iter()
        .map(|t| t.def())
        .chain(registry.stage_tables())
        .map(|t| (t.name.to_owned(), grasp_schema::schema_json(t)))
        .collect()
}

/// Every generated file of the `schemas/` folder: (file name, contents).
pub fn generated_files() -> Vec<(String, String)> {
    let mut files: Vec<(String, String)> = table_files()
        .into_iter()
        .map(|(name, text)| (format!("{name}.json"), text))
        .collect();
    files.push((
        "README.md".into(),
        grasp_schema::readme_markdown_with(&crate::kinds::registry().stage_tables()),
    ));
    let mut pipeline = serde_json::to_string_pretty(&grasp_engine::spec::pipeline_json_schema(
        &crate::kinds::registry(),
    ))
    .expect("json");
    pipeline.push('\n');
    files.push(("pipeline.schema.json".into(), pipeline));
    files
}

/// The generated files that differ from those in `dir`.
pub fn stale_files(dir: &Path) -> Vec<String> {
    generated_files()
        .into_iter()
        .filter(|(name, text)| {
            std::fs::read_to_string(dir.join(name)).ok().as_deref() != Some(text.as_str())
        })
        .map(|(name, _)| name)
        .collect()
}

pub fn schema(args: &SchemaArgs) -> Result<()> {
    if let Some(dir) = &args.write {
        for (name, text) in generated_files() {
            grasp_io::write_atomic(&dir.join(&name), text.as_bytes())?;
        }
        tracing::info!("wrote {}", dir.display());
        return Ok(());
    }
    if let Some(dir) = &args.check {
        let stale = stale_files(dir);
        if !stale.is_empty() {
            bail!(
                "{} is out of date ({}): run `grasp schema --write {}`",
                dir.display(),
                stale.join(", "),
                dir.display()
            );
        }
        return Ok(());
    }
    let mut out = std::io::stdout().lock();
    let tables = table_files();
    match &args.table {
        Some(name) => {
            let (_, text) = tables.iter().find(|(n, _)| n == name).with_context(|| {
                format!(
                    "unknown table `{name}` (tables: {})",
                    tables
                        .iter()
                        .map(|(n, _)| n.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                )
            })?;
            out.write_all(text.as_bytes())?;
        }
        None => {
            for (_, text) in &tables {
                out.write_all(text.as_bytes())?;
            }
        }
    }
    Ok(())
}
