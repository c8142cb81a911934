//! SQL over grasp workspaces, with DataFusion.
//!
//! [`session`] builds the one kind of `SessionContext` the project uses: grasp's scalar UDFs
//! registered ([`udf`]), and, with [`register_workspace`], every committed table of a workspace
//! as `<stage>.<table>` plus a `<table>` view over all stages that wrote that table, and the
//! lineage table `runs`. [`query`] runs read-only SQL: statements other than queries are refused.

pub mod udf;

use std::sync::Arc;

use arrow::record_batch::RecordBatch;
use datafusion::catalog::MemorySchemaProvider;
use datafusion::datasource::file_format::parquet::ParquetFormat;
use datafusion::datasource::listing::{
    ListingOptions, ListingTable, ListingTableConfig, ListingTableUrl,
};
use datafusion::error::DataFusionError;
use datafusion::execution::context::SQLOptions;
use datafusion::prelude::{SessionConfig, SessionContext};
use grasp_io::Workspace;
use grasp_schema::TableDef;

/// Errors of the SQL layer.
#[derive(Debug, thiserror::Error)]
pub enum SqlError {
    #[error(
        "grasp sql is read-only: only queries (SELECT, WITH, VALUES, EXPLAIN, SHOW, DESCRIBE) are allowed, got: {0}"
    )]
    ReadOnly(String),
    /// DataFusion's error, shown once: DataFusion prints an error's source inside its message
    /// and returns it from `source()` as well (a wrong column name gave the same "Schema
    /// error: No field named …" three times), so the message is that of the deepest
    /// DataFusion error of the chain ([`DataFusionError::find_root`]), with any cause below it
    /// that the message lacks ([`grasp_schema::error::foreign`]), and there is no `source()`.
    #[error("{}", grasp_schema::error::foreign(.0.find_root()))]
    DataFusion(DataFusionError),
    #[error("reading workspace")]
    Workspace(#[from] grasp_io::IoError),
}

impl From<DataFusionError> for SqlError {
    fn from(e: DataFusionError) -> Self {
        SqlError::DataFusion(e)
    }
}

/// The schema that holds the union tables (`scenes`, `grasps`, …) and `runs`: a name no stage
/// can have (stage names hold only letters, digits, `_` and `-`), so a stage called `public`
/// (DataFusion's usual default) gets a schema of its own instead of colliding with the unions.
pub const UNION_SCHEMA: &str = "all stages";

/// A DataFusion session with grasp's UDFs registered.
pub fn session() -> SessionContext {
    let config = SessionConfig::new()
        .with_information_schema(true)
        .with_default_catalog_and_schema("grasp", UNION_SCHEMA);
    let ctx = SessionContext::new_with_config(config);
    udf::register(&ctx);
    ctx
}

fn listing_options() -> ListingOptions {
    ListingOptions::new(Arc::new(ParquetFormat::default())).with_file_extension(".parquet")
}

/// Registers `name` as one listing table over the Parquet parts of `dirs`, with `schema` when
/// given (a grasp table's canonical schema), else the schema inferred from the files.
pub async fn register_parquet_dirs(
    ctx: &SessionContext,
    name: datafusion::common::TableReference,
    dirs: &[std::path::PathBuf],
    schema: Option<arrow::datatypes::SchemaRef>,
) -> Result<(), DataFusionError> {
    let locations: Vec<String> = dirs.iter().map(|d| d.display().to_string()).collect();
    register_parquet_locations(ctx, name, &locations, schema).await
}

/// [`register_parquet_dirs`] over folders or URLs (`s3://bucket/…/table/`; the store must be
/// registered with the session, as [`register_workspace`] does).
pub async fn register_parquet_locations(
    ctx: &SessionContext,
    name: datafusion::common::TableReference,
    locations: &[String],
    schema: Option<arrow::datatypes::SchemaRef>,
) -> Result<(), DataFusionError> {
    let urls = locations
        .iter()
        .map(|d| {
            let mut s = d.clone();
            if !s.ends_with('/') {
                s.push('/');
            }
            ListingTableUrl::parse(s)
        })
        .collect::<Result<Vec<_>, _>>()?;
    let config =
        ListingTableConfig::new_with_multi_paths(urls).with_listing_options(listing_options());
    let config = match schema {
        Some(schema) => config.with_schema(schema),
        None => config.infer_schema(&ctx.state()).await?,
    };
    ctx.register_table(name, Arc::new(ListingTable::try_new(config)?))?;
    Ok(())
}

async fn register_listing(
    ctx: &SessionContext,
    name: datafusion::common::TableReference,
    table: &str,
    locations: &[String],
    tables: &[TableDef],
) -> Result<(), SqlError> {
    let schema = tables
        .iter()
        .find(|t| t.name == table)
        .map(TableDef::schema);
    Ok(register_parquet_locations(ctx, name, locations, schema).await?)
}

/// Registers every committed table of `workspace`: `<output>.<table>` for each stage output,
/// `<table>` over every output that has it, and `runs` (lineage). A table of `tables` (the
/// binary's registry) gets its canonical schema; a table no registered kind writes (a
/// workspace from another build) gets the schema its files carry. A workspace in an object
/// store is read there, through the store registered with the session. Returns the names
/// registered.
pub async fn register_workspace(
    ctx: &SessionContext,
    workspace: &Workspace,
    tables: &[TableDef],
) -> Result<Vec<String>, SqlError> {
    let catalog = ctx.catalog("grasp").expect("default catalog");
    if let Some(remote) = workspace.remote() {
        ctx.register_object_store(&remote.store_url(), remote.store());
    }
    let mut names = Vec::new();
    let mut by_table: std::collections::BTreeMap<String, Vec<String>> =
        std::collections::BTreeMap::default();
    // Manifests are read through grasp-io's own store runtime: this thread waits for them.
    let (located, runs) = (
        workspace.committed_table_locations()?,
        workspace.runs_location()?,
    );
    for (output, table, dir) in located {
        if catalog.schema(&output).is_none() {
            catalog.register_schema(&output, Arc::new(MemorySchemaProvider::new()))?;
        }
        register_listing(
            ctx,
            datafusion::common::TableReference::partial(output.as_str(), table.as_str()),
            &table,
            std::slice::from_ref(&dir),
            tables,
        )
        .await?;
        names.push(format!("{output}.{table}"));
        by_table.entry(table).or_default().push(dir);
    }
    if let Some(runs) = runs {
        by_table.entry("runs".into()).or_default().push(runs);
    }
    for (table, dirs) in by_table {
        register_listing(
            ctx,
            datafusion::common::TableReference::bare(table.as_str()),
            &table,
            &dirs,
            tables,
        )
        .await?;
        names.push(table);
    }
    names.sort();
    Ok(names)
}

/// The options of every query grasp runs for a user: no DDL, no DML, no statements.
pub fn read_only() -> SQLOptions {
    SQLOptions::new()
        .with_allow_ddl(false)
        .with_allow_dml(false)
        .with_allow_statements(false)
}

/// Runs one read-only query and collects its result.
pub async fn query(ctx: &SessionContext, sql: &str) -> Result<Vec<RecordBatch>, SqlError> {
    let df = ctx.sql_with_options(sql, read_only()).await.map_err(|e| {
        let msg = e.strip_backtrace();
        if msg.contains("not supported:") || msg.contains("COPY not supported") {
            let head = sql.split_whitespace().take(3).collect::<Vec<_>>().join(" ");
            SqlError::ReadOnly(head)
        } else {
            SqlError::DataFusion(e)
        }
    })?;
    Ok(df.collect().await?)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Regression: a stage named `public` registered `public.metrics` into the default schema,
    /// and then the `metrics` union failed with "The table metrics already exists".
    #[tokio::test]
    async fn a_stage_named_public_keeps_its_own_schema() {
        let ctx = session();
        let catalog = ctx.catalog("grasp").unwrap();
        catalog
            .register_schema("public", Arc::new(MemorySchemaProvider::new()))
            .unwrap();
        ctx.sql("CREATE TABLE public.metrics AS SELECT 1 AS a")
            .await
            .unwrap()
            .collect()
            .await
            .unwrap();
        ctx.sql("CREATE TABLE metrics AS SELECT 1 AS a UNION ALL SELECT 2")
            .await
            .unwrap()
            .collect()
            .await
            .unwrap();
        let n = query(&ctx, "SELECT count(*) AS n FROM metrics")
            .await
            .unwrap();
        let n = arrow::util::pretty::pretty_format_batches(&n)
            .unwrap()
            .to_string();
        assert!(n.contains("| 2 |"), "{n}");
    }

    /// DataFusion nests a wrong column's `SchemaError` three deep, each level printing the
    /// one below: the message holds it once, and nothing follows it in the chain.
    #[tokio::test]
    async fn a_wrong_column_is_named_once() {
        let ctx = session();
        ctx.sql("CREATE TABLE t AS SELECT 1 AS a")
            .await
            .unwrap()
            .collect()
            .await
            .unwrap();
        let e = query(&ctx, "SELECT split FROM t").await.unwrap_err();
        let text = grasp_schema::error::chain(&e).to_string();
        assert_eq!(text.matches("No field named split").count(), 1, "{text}");
        assert!(
            text.starts_with("Schema error: No field named split"),
            "{text}"
        );
        assert!(std::error::Error::source(&e).is_none());
    }

    /// A workspace whose manifest is not JSON: each cause once, in order.
    #[tokio::test]
    async fn a_broken_workspace_names_each_cause_once() {
        let dir = tempfile::tempdir().unwrap();
        let manifest = dir.path().join("stages/a/MANIFEST.json");
        std::fs::create_dir_all(manifest.parent().unwrap()).unwrap();
        std::fs::write(&manifest, "{ not json").unwrap();
        let e = register_workspace(&session(), &Workspace::new(dir.path()), &[])
            .await
            .unwrap_err();
        assert!(matches!(e, SqlError::Workspace(_)), "{e:?}");
        assert_eq!(e.to_string(), "reading workspace");
        let text = grasp_schema::error::chain(&e).to_string();
        let parts: Vec<&str> = text.split(": ").collect();
        assert_eq!(parts[0], "reading workspace", "{text}");
        assert!(parts[1].starts_with("parsing manifest "), "{text}");
        assert_eq!(text.matches("MANIFEST.json").count(), 1, "{text}");
        assert_eq!(text.matches("key must be a string").count(), 1, "{text}");
    }
}
