//! DataFusion over a stage's inputs: every table found, registered by its bare name.

use std::collections::BTreeSet;
use std::path::PathBuf;

use arrow::record_batch::RecordBatch;
use datafusion::error::DataFusionError;
use datafusion::prelude::SessionContext;
use grasp_engine::InputOutput;
use grasp_schema::TableDef;

/// The folders of table `name` in the inputs whose manifests list it, in input order.
pub fn input_dirs(inputs: &[InputOutput], name: &str) -> Vec<PathBuf> {
    inputs.iter().filter_map(|i| i.table_dir(name)).collect()
}

/// Registers `table` as one listing table over the Parquet parts of `dirs`, with its
/// canonical schema.
pub async fn register_parquet_dirs(
    ctx: &SessionContext,
    table: TableDef,
    dirs: &[PathBuf],
) -> Result<(), DataFusionError> {
    grasp_sql::register_parquet_dirs(
        ctx,
        datafusion::common::TableReference::bare(table.name),
        dirs,
        Some(table.schema()),
    )
    .await
}

/// A grasp session (UDFs registered) with every table of `tables` (a stage's
/// [`StageContext::tables`](grasp_engine::StageContext::tables): the registry) that an input
/// has, registered under its bare name (`scenes`, `grasps`, …, `matches`) over all inputs that
/// have it. Returns the names registered.
pub async fn session_for_inputs(
    inputs: &[InputOutput],
    tables: &[TableDef],
) -> Result<(SessionContext, BTreeSet<String>), DataFusionError> {
    let ctx = grasp_sql::session();
    let mut names = BTreeSet::new();
    for table in tables {
        let dirs = input_dirs(inputs, table.name);
        if !dirs.is_empty() {
            register_parquet_dirs(&ctx, *table, &dirs).await?;
            names.insert(table.name.to_owned());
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
