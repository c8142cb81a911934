//! Runs every `sql/**/*.slt` file of the repository against a grasp session (UDFs registered).
//! The `.slt` files create their own fixture tables. `GRASP_SLT_COMPLETE=1` rewrites the files
//! with the results the engine gives (review the diff before committing it).
//!
//! Extension: a line of a statement or query that reads `\include FILE` (FILE relative to
//! `sql/`, e.g. `\include heatmap.sql`) is replaced by that file's text, with a trailing `;`
//! removed, so a test can run a query file as it is, or wrap it in a CTE and check a few
//! hand-computed rows: `WITH h AS (`, `\include heatmap.sql`, `) SELECT … FROM h WHERE …`
//! on three lines. Includes do not nest.

use std::path::{Path, PathBuf};

use arrow::array::{Array, ArrayRef};
use arrow::datatypes::DataType;
use arrow::util::display::{ArrayFormatter, FormatOptions};
use sqllogictest::{DBOutput, DefaultColumnType};

struct GraspDb {
    ctx: datafusion::prelude::SessionContext,
    /// The `sql/` folder, against which `\include FILE` resolves.
    root: PathBuf,
}

/// Replaces every `\include FILE` line by the text of `root/FILE` (trailing `;` removed).
fn expand_includes(sql: &str, root: &Path) -> Result<String, DbError> {
    let mut out = String::with_capacity(sql.len());
    for line in sql.lines() {
        if let Some(file) = line.trim().strip_prefix("\\include ") {
            let path = root.join(file.trim());
            let text = std::fs::read_to_string(&path)
                .map_err(|e| DbError(format!("\\include {}: {e}", path.display())))?;
            out.push_str(text.trim_end().trim_end_matches(';'));
        } else {
            out.push_str(line);
        }
        out.push('\n');
    }
    Ok(out)
}

/// Whether the statement is a query (ignoring leading `--` comment lines).
fn is_query(sql: &str) -> bool {
    let head = sql
        .lines()
        .map(str::trim_start)
        .find(|l| !l.is_empty() && !l.starts_with("--"))
        .unwrap_or_default()
        .to_ascii_lowercase();
    head.starts_with("select") || head.starts_with("with")
}

#[derive(Debug, thiserror::Error)]
#[error("{0}")]
struct DbError(String);

fn cell(array: &ArrayRef, row: usize) -> String {
    if array.is_null(row) {
        return "NULL".into();
    }
    match array.data_type() {
        DataType::Float64 | DataType::Float32 => {
            let v = arrow::compute::cast(array, &DataType::Float64).unwrap();
            let v = v
                .as_any()
                .downcast_ref::<arrow::array::Float64Array>()
                .unwrap()
                .value(row);
            let s = format!("{v:.6}");
            let s = s.trim_end_matches('0').trim_end_matches('.');
            if s == "-0" { "0".into() } else { s.to_owned() }
        }
        _ => {
            let f = ArrayFormatter::try_new(array.as_ref(), &FormatOptions::default()).unwrap();
            f.value(row).to_string()
        }
    }
}

#[async_trait::async_trait]
impl sqllogictest::AsyncDB for GraspDb {
    type Error = DbError;
    type ColumnType = DefaultColumnType;

    async fn run(&mut self, sql: &str) -> Result<DBOutput<DefaultColumnType>, DbError> {
        let sql = expand_includes(sql, &self.root)?;
        let df = self
            .ctx
            .sql(&sql)
            .await
            .map_err(|e| DbError(e.strip_backtrace()))?;
        let is_query = is_query(&sql);
        let schema = df.schema().as_arrow().clone();
        let batches = df
            .collect()
            .await
            .map_err(|e| DbError(e.strip_backtrace()))?;
        if !is_query {
            return Ok(DBOutput::StatementComplete(0));
        }
        let types = schema
            .fields()
            .iter()
            .map(|f| match f.data_type() {
                t if t.is_integer() => DefaultColumnType::Integer,
                t if t.is_floating() => DefaultColumnType::FloatingPoint,
                _ => DefaultColumnType::Text,
            })
            .collect();
        let mut rows = Vec::new();
        for batch in &batches {
            for r in 0..batch.num_rows() {
                rows.push(batch.columns().iter().map(|c| cell(c, r)).collect());
            }
        }
        Ok(DBOutput::Rows { types, rows })
    }

    async fn shutdown(&mut self) {}

    fn engine_name(&self) -> &'static str {
        "grasp-datafusion"
    }
}

fn slt_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            slt_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "slt") {
            out.push(path);
        }
    }
}

#[tokio::main(flavor = "current_thread")]
async fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sql");
    let mut files = Vec::new();
    slt_files(&root, &mut files);
    files.sort();
    assert!(!files.is_empty(), "no .slt files under {}", root.display());
    let complete = std::env::var_os("GRASP_SLT_COMPLETE").is_some();
    let mut failed = 0usize;
    for file in &files {
        let sql_root = root.clone();
        let mut runner = sqllogictest::Runner::new(move || {
            let root = sql_root.clone();
            async move {
                Ok(GraspDb {
                    ctx: grasp_sql::session(),
                    root,
                })
            }
        });
        runner.with_column_validator(sqllogictest::default_column_validator);
        let result = if complete {
            runner
                .update_test_file(
                    file,
                    " ",
                    sqllogictest::default_validator,
                    sqllogictest::default_normalizer,
                    sqllogictest::default_column_validator,
                )
                .await
                .map_err(|e| e.to_string())
        } else {
            runner
                .run_file_async(file)
                .await
                .map_err(|e| e.display(false).to_string())
        };
        match result {
            Ok(()) => println!("ok   {}", file.display()),
            Err(e) => {
                failed += 1;
                println!("FAIL {}\n{e}", file.display());
            }
        }
    }
    println!("slt: {} passed, {failed} failed", files.len() - failed);
    if failed > 0 {
        std::process::exit(1);
    }
}
