//! `grasp sql`: read-only SQL over a workspace.

use std::io::Write;
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use arrow::record_batch::RecordBatch;

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum OutputFormat {
    /// An aligned text table.
    Table,
    Csv,
    /// One JSON object per line.
    Json,
    /// A Parquet file (needs --output).
    Parquet,
}

#[derive(Debug, clap::Args)]
pub struct SqlArgs {
    /// The query. Tables: `<stage>.<table>` for each stage output, `<table>` over all stages
    /// that wrote it, and `runs` (lineage).
    #[arg(required_unless_present = "file")]
    pub query: Option<String>,
    /// Read the query from a file (e.g. `sql/heatmap.sql`).
    #[arg(long, value_name = "FILE", conflicts_with = "query")]
    pub file: Option<PathBuf>,
    /// Replace `${NAME}` in the query by VALUE (repeatable), e.g. `--param run=abc`.
    #[arg(long, value_name = "NAME=VALUE")]
    pub param: Vec<String>,
    /// The workspace (the `workspace:` of a pipeline): a folder, or an object-store URL
    /// (`s3://bucket/prefix`; credentials and endpoint from the store's environment
    /// variables), read there directly.
    #[arg(short, long, value_name = "DIR|URL", default_value = "runs/quickstart")]
    pub workspace: String,
    #[arg(long, value_enum, default_value = "table")]
    pub format: OutputFormat,
    /// Write the result to FILE instead of stdout.
    #[arg(short, long, value_name = "FILE")]
    pub output: Option<PathBuf>,
}

fn substitute(query: &str, params: &[String]) -> Result<String> {
    let mut q = query.to_owned();
    for p in params {
        let (k, v) = p
            .split_once('=')
            .with_context(|| format!("--param `{p}`: expected NAME=VALUE"))?;
        q = q.replace(&format!("${{{k}}}"), v);
    }
    if let Some(start) = q.find("${") {
        let name: String = q[start + 2..].chars().take_while(|c| *c != '}').collect();
        bail!("the query uses ${{{name}}} but no --param {name}=… was given");
    }
    Ok(q)
}

pub fn sql(args: &SqlArgs) -> Result<()> {
    let text = match (&args.query, &args.file) {
        (Some(q), _) => q.clone(),
        (None, Some(f)) => {
            std::fs::read_to_string(f).with_context(|| format!("reading {}", f.display()))?
        }
        (None, None) => unreachable!("clap requires one"),
    };
    let query = substitute(&text, &args.param)?;
    let workspace = grasp_io::Workspace::open(&args.workspace, std::path::Path::new(""))?;
    if !workspace.exists()? {
        bail!(
            "workspace {} does not exist (run a pipeline first, or pass --workspace)",
            workspace.location()
        );
    }
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?;
    let batches = rt.block_on(async {
        let ctx = grasp_sql::session();
        grasp_sql::register_workspace(&ctx, &workspace, &crate::kinds::registry().tables()).await?;
        grasp_sql::query(&ctx, &query).await
    })?;
    write_batches(&batches, args.format, args.output.as_deref())
}

pub fn write_batches(
    batches: &[RecordBatch],
    format: OutputFormat,
    output: Option<&std::path::Path>,
) -> Result<()> {
    let mut buf: Vec<u8> = Vec::new();
    match format {
        OutputFormat::Table => {
            let t = arrow::util::pretty::pretty_format_batches(batches)?;
            writeln!(buf, "{t}")?;
        }
        OutputFormat::Csv => {
            let mut w = arrow::csv::WriterBuilder::new()
                .with_header(true)
                .build(&mut buf);
            for b in batches {
                w.write(b)?;
            }
        }
        OutputFormat::Json => {
            let mut w = arrow::json::LineDelimitedWriter::new(&mut buf);
            for b in batches {
                w.write(b)?;
            }
            w.finish()?;
        }
        OutputFormat::Parquet => {
            let Some(path) = output else {
                bail!("--format parquet needs --output FILE")
            };
            let schema = batches.first().map_or_else(
                || std::sync::Arc::new(arrow::datatypes::Schema::empty()),
                RecordBatch::schema,
            );
            let mut pw = parquet::arrow::ArrowWriter::try_new(&mut buf, schema, None)?;
            for b in batches {
                pw.write(b)?;
            }
            pw.close()?;
            grasp_io::write_atomic(path, &buf)?;
            return Ok(());
        }
    }
    match output {
        Some(path) => grasp_io::write_atomic(path, &buf)?,
        None => std::io::stdout().lock().write_all(&buf)?,
    }
    Ok(())
}
