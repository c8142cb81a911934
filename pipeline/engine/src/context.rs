//! What a running stage sees.

use std::fmt::Display;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use grasp_io::{IoError, Manifest, TableWriter, WriteOptions};
use grasp_schema::{Table, TableDef};
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};

/// Shard `index` of `count` (0-based index).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl Shard {
    /// Parses `I/N` with 0 ≤ I < N.
    pub fn parse(s: &str) -> Result<Shard, String> {
        let (i, n) = s
            .split_once('/')
            .ok_or_else(|| format!("shard `{s}`: expected I/N, e.g. 0/4"))?;
        let index: usize = i
            .trim()
            .parse()
            .map_err(|_| format!("shard `{s}`: I is not a number"))?;
        let count: usize = n
            .trim()
            .parse()
            .map_err(|_| format!("shard `{s}`: N is not a number"))?;
        if count == 0 || index >= count {
            return Err(format!("shard `{s}`: need 0 ≤ I < N"));
        }
        Ok(Shard { index, count })
    }

    /// Whether item `i` of a stage's work list belongs to this shard.
    pub fn owns(&self, i: usize) -> bool {
        i % self.count == self.index
    }

    pub(crate) fn dir_name(&self) -> String {
        format!("{:04}-of-{:04}", self.index, self.count)
    }

    pub(crate) fn part_prefix(&self) -> String {
        format!("shard-{:04}-of-{:04}-", self.index, self.count)
    }
}

impl Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// A committed output a stage reads.
#[derive(Debug, Clone)]
pub struct InputOutput {
    /// The input stage's name.
    pub stage: String,
    /// Its kind.
    pub kind: String,
    pub manifest: Manifest,
    /// The committed version folder.
    pub dir: PathBuf,
}

impl InputOutput {
    /// The folder of one of its tables, if it has it.
    pub fn table_dir(&self, table: &str) -> Option<PathBuf> {
        self.manifest
            .tables
            .contains_key(table)
            .then(|| self.dir.join(table))
    }
}

/// The running stage's view of the world.
pub struct StageContext {
    pub stage: String,
    pub kind: &'static str,
    /// Folder of the pipeline file: relative paths in params resolve against it.
    pub base_dir: PathBuf,
    /// Where the stage writes (a staging folder, committed when it returns Ok).
    pub out_dir: PathBuf,
    pub shard: Option<Shard>,
    pub inputs: Vec<InputOutput>,
    /// The stage's fingerprint (seeds may be derived from it).
    pub fingerprint: String,
    /// Every table of the registry, by name: what the inputs' table folders hold.
    pub tables: Vec<TableDef>,
    pub(crate) log: Mutex<std::fs::File>,
    pub(crate) progress: MultiProgress,
}

impl std::fmt::Debug for StageContext {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("StageContext")
            .field("stage", &self.stage)
            .field("out_dir", &self.out_dir)
            .field("shard", &self.shard)
            .finish_non_exhaustive()
    }
}

impl StageContext {
    /// Resolves a path from the pipeline file against its folder.
    pub fn resolve(&self, path: &Path) -> PathBuf {
        if path.is_absolute() {
            path.to_owned()
        } else {
            self.base_dir.join(path)
        }
    }

    /// The folders of `table` in every input that has it, in input order.
    pub fn input_tables(&self, table: Table) -> Vec<PathBuf> {
        self.inputs
            .iter()
            .filter_map(|i| i.table_dir(table.name()))
            .collect()
    }

    /// The input named `stage`.
    pub fn input(&self, stage: &str) -> Option<&InputOutput> {
        self.inputs.iter().find(|i| i.stage == stage)
    }

    /// A writer for one of the stage's output tables (a core table or a stage table); a shard
    /// writes its parts under a shard prefix, so the merged parts never collide.
    pub fn writer(&self, table: impl Into<TableDef>) -> Result<TableWriter, IoError> {
        let table: TableDef = table.into();
        let options = WriteOptions {
            part_prefix: self.shard.map(|s| s.part_prefix()).unwrap_or_default(),
            ..WriteOptions::default()
        };
        TableWriter::create(self.out_dir.join(table.name), table, options)
    }

    /// A path for another output file (a checkpoint, a plot), relative to the output folder;
    /// its parent folder is created.
    pub fn out_path(&self, rel: impl AsRef<Path>) -> Result<PathBuf, IoError> {
        let p = self.out_dir.join(rel);
        if let Some(parent) = p.parent() {
            std::fs::create_dir_all(parent).map_err(|source| IoError::Io {
                op: "creating folder",
                path: parent.to_owned(),
                source,
            })?;
        }
        Ok(p)
    }

    /// Logs a line to the stage's log file and to the tracing log.
    pub fn info(&self, message: impl Display) {
        tracing::info!(stage = %self.stage, "{message}");
        self.write_log("INFO", &message);
    }

    /// Logs a warning.
    pub fn warn(&self, message: impl Display) {
        tracing::warn!(stage = %self.stage, "{message}");
        self.write_log("WARN", &message);
    }

    fn write_log(&self, level: &str, message: &dyn Display) {
        if let Ok(mut f) = self.log.lock() {
            let _ = writeln!(f, "{} {level} {message}", crate::lineage::now_rfc3339());
        }
    }

    /// A progress bar for `len` items of work (0: a counter of unknown total), drawn on
    /// stderr when it is a terminal.
    pub fn progress(&self, len: u64, what: &str) -> ProgressBar {
        let bar = self.progress.add(ProgressBar::new(len));
        let template = if len == 0 {
            "{prefix:>12} {pos} {msg} ({per_sec})"
        } else {
            "{prefix:>12} [{bar:30}] {pos}/{len} {msg} ({eta})"
        };
        bar.set_style(
            ProgressStyle::with_template(template)
                .expect("template")
                .progress_chars("=> "),
        );
        bar.set_prefix(self.stage.clone());
        bar.set_message(what.to_owned());
        bar
    }
}
