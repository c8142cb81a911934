//! `grasp inspect`: row count, schema and a few rows of a table.

use std::io::Write;
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use grasp_schema::TableDef;

#[derive(Debug, clap::Args)]
pub struct InspectArgs {
    /// A table folder, or `<stage>.<table>` / `<table>` within --workspace.
    pub table: String,
    /// The workspace (a folder or an object-store URL), for `<stage>.<table>` names.
    #[arg(short, long, value_name = "DIR|URL", default_value = "runs/quickstart")]
    pub workspace: String,
    /// Rows to show.
    #[arg(short = 'n', long, default_value_t = 5)]
    pub rows: usize,
}

fn resolve(args: &InspectArgs) -> Result<(PathBuf, TableDef)> {
    let registry = crate::kinds::registry();
    let path = PathBuf::from(&args.table);
    if path.is_dir() {
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let table = registry.table(&name).with_context(|| {
            format!(
                "{}: the folder name is not a table name (scenes, grasps, …)",
                path.display()
            )
        })?;
        return Ok((path, table));
    }
    let ws = grasp_io::Workspace::open(&args.workspace, std::path::Path::new(""))?;
    let (stage, table) = match args.table.split_once('.') {
        Some((s, t)) => (Some(s), t),
        None => (None, args.table.as_str()),
    };
    let t = registry.table(table).with_context(|| {
        let names: Vec<_> = registry.tables().iter().map(|t| t.name).collect();
        format!("unknown table `{table}` (tables: {})", names.join(", "))
    })?;
    let found: Vec<_> = ws
        .committed_tables()?
        .into_iter()
        .filter(|(s, name, _)| name == table && stage.is_none_or(|want| want == s))
        .collect();
    match found.as_slice() {
        [(_, _, dir)] => Ok((dir.clone(), t)),
        [] => bail!(
            "no committed table `{}` in workspace {}",
            args.table,
            args.workspace
        ),
        many => bail!(
            "`{table}` is written by several stages ({}): name one as <stage>.{table}",
            many.iter()
                .map(|(s, _, _)| s.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

pub fn inspect(args: &InspectArgs) -> Result<()> {
    let (dir, table) = resolve(args)?;
    let rows = grasp_io::row_count(&dir)?;
    let parts = grasp_io::list_parts(&dir)?;
    let mut out = std::io::stdout().lock();
    writeln!(
        out,
        "table:  {table}\nfolder: {}\nparts:  {}\nrows:   {rows}\n",
        dir.display(),
        parts.len()
    )?;
    writeln!(out, "{:<20} {:<44} nullable", "column", "type")?;
    for f in table.schema().fields() {
        writeln!(
            out,
            "{:<20} {:<44} {}",
            f.name(),
            grasp_schema::type_text(f.data_type()),
            f.is_nullable()
        )?;
    }
    let mut shown = Vec::new();
    let mut left = args.rows;
    for batch in grasp_io::TableReader::open(&dir, table, args.rows.max(1))? {
        if left == 0 {
            break;
        }
        let batch = batch?;
        let take = left.min(batch.num_rows());
        shown.push(summarise_binary(&batch.slice(0, take))?);
        left -= take;
    }
    if !shown.is_empty() {
        writeln!(
            out,
            "\n{}",
            arrow::util::pretty::pretty_format_batches(&shown)?
        )?;
    }
    Ok(())
}

/// Replaces binary and image columns by their byte sizes, so rows fit on a screen.
fn summarise_binary(
    batch: &arrow::record_batch::RecordBatch,
) -> Result<arrow::record_batch::RecordBatch> {
    use arrow::array::{Array, ArrayRef, BinaryArray, StringArray, StructArray};
    use std::sync::Arc;
    let mut fields = Vec::new();
    let mut cols: Vec<ArrayRef> = Vec::new();
    for (f, c) in batch.schema().fields().iter().zip(batch.columns()) {
        let bytes_of = |a: &BinaryArray| -> ArrayRef {
            Arc::new(
                (0..a.len())
                    .map(|i| {
                        a.is_valid(i)
                            .then(|| format!("<{} bytes>", a.value(i).len()))
                    })
                    .collect::<StringArray>(),
            )
        };
        if let Some(b) = c.as_any().downcast_ref::<BinaryArray>() {
            fields.push(arrow::datatypes::Field::new(
                f.name(),
                arrow::datatypes::DataType::Utf8,
                true,
            ));
            cols.push(bytes_of(b));
        } else if let Some(s) = c.as_any().downcast_ref::<StructArray>()
            && let Some(b) = s
                .column_by_name("bytes")
                .and_then(|b| b.as_any().downcast_ref::<BinaryArray>())
        {
            fields.push(arrow::datatypes::Field::new(
                f.name(),
                arrow::datatypes::DataType::Utf8,
                true,
            ));
            let sizes = bytes_of(b);
            let sizes = sizes
                .as_any()
                .downcast_ref::<StringArray>()
                .expect("strings");
            cols.push(Arc::new(
                (0..s.len())
                    .map(|i| s.is_valid(i).then(|| sizes.value(i).to_owned()))
                    .collect::<StringArray>(),
            ));
        } else {
            fields.push(f.as_ref().clone());
            cols.push(c.clone());
        }
    }
    Ok(arrow::record_batch::RecordBatch::try_new(
        Arc::new(arrow::datatypes::Schema::new(fields)),
        cols,
    )?)
}
