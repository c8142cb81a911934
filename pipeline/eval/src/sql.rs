//! DataFusion over a stage's inputs: every table found, registered by its bare name.

use std::collections::BTreeSet;
use std::path::PathBuf;

use arrow::record_batch::RecordBatch;
use datafusion::error::DataFusionError;
use datafusion::prelude::SessionContext;
use grasp_engine::InputOutput;
use grasp_schema::Table;

use crate::matches::{MATCHES, matches_schema};

/// The table names a stage may find in its inputs: the schema's tables, `matches`, and the
/// stage tables of the crates below or beside this one that the figures read (`objects`,
/// `executions` of grasp-trials' execute stage, `trials` of grasp-search's search stage).
pub fn known_tables() -> Vec<&'static str> {
    Table::ALL
        .iter()
        .map(|t| t.name())
        .chain([MATCHES, "objects", "executions", "trials"])
        .collect()
}

fn has_parts(dir: &std::path::Path) -> bool {
    grasp_io::list_parts(dir).is_ok_and(|p| !p.is_empty())
}

/// The folders of table `name` in the inputs that have it, in input order: tables listed in
/// the manifest, and folders of Parquet parts the engine records as plain files (`matches`,
/// until it is a `grasp_schema::Table`).
pub fn input_dirs(inputs: &[InputOutput], name: &str) -> Vec<PathBuf> {
    inputs
        .iter()
        .filter_map(|i| {
            i.table_dir(name)
                .or_else(|| Some(i.dir.join(name)).filter(|d| has_parts(d)))
        })
        .collect()
}

/// Registers `name` as one listing table over the Parquet parts of `dirs`, with the canonical
/// schema of a grasp table (or of `matches`), else the schema inferred from the files.
pub async fn register_parquet_dirs(
    ctx: &SessionContext,
    name: &str,
    dirs: &[PathBuf],
) -> Result<(), DataFusionError> {
    let schema = match (Table::from_name(name), name == MATCHES) {
        (Some(t), _) => Some(t.schema()),
        (None, true) => Some(matches_schema()),
        (None, false) => None,
    };
    grasp_sql::register_parquet_dirs(
        ctx,
        datafusion::common::TableReference::bare(name),
        dirs,
        schema,
    )
    .await
}

/// A grasp session (UDFs registered) with every known table of the inputs registered under
/// its bare name (`scenes`, `grasps`, …, `matches`), each over all inputs that have it.
/// Returns the names registered.
pub async fn session_for_inputs(
    inputs: &[InputOutput],
) -> Result<(SessionContext, BTreeSet<String>), DataFusionError> {
    let ctx = grasp_sql::session();
    let mut names = BTreeSet::new();
    for name in known_tables() {
        let dirs = input_dirs(inputs, name);
        if !dirs.is_empty() {
            register_parquet_dirs(&ctx, name, &dirs).await?;
            names.insert(name.to_owned());
        }
    }
    Ok((ctx, names))
}

/// Runs one read-only query (see `grasp_sql::query`).
pub async fn run_query(
    ctx: &SessionContext,
    sql: &str,
) -> Result<Vec<RecordBatch>, grasp_sql::SqlError> {
    grasp_sql::query(ctx, sql).await
}
