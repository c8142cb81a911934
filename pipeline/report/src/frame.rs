//! Query results as columns: typed, NULL-aware access by column name over all batches.

use arrow::array::{Array, ArrayRef, AsArray};
use arrow::compute::cast;
use arrow::datatypes::{DataType, Float64Type, Int64Type};
use arrow::record_batch::RecordBatch;

/// The batches of one query result.
#[derive(Debug, Clone, Default)]
pub struct Frame {
    pub batches: Vec<RecordBatch>,
}

impl Frame {
    pub fn new(batches: Vec<RecordBatch>) -> Frame {
        Frame { batches }
    }

    pub fn len(&self) -> usize {
        self.batches.iter().map(RecordBatch::num_rows).sum()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn column(&self, name: &str, to: &DataType) -> Vec<ArrayRef> {
        self.batches
            .iter()
            .map(|b| {
                let c = b
                    .column_by_name(name)
                    .unwrap_or_else(|| panic!("query result has no column `{name}`"));
                cast(c, to).unwrap_or_else(|e| panic!("column `{name}` as {to}: {e}"))
            })
            .collect()
    }

    /// A column as f64 (NULL → None).
    pub fn f64(&self, name: &str) -> Vec<Option<f64>> {
        self.column(name, &DataType::Float64)
            .iter()
            .flat_map(|a| {
                let a = a.as_primitive::<Float64Type>();
                (0..a.len())
                    .map(|i| a.is_valid(i).then(|| a.value(i)))
                    .collect::<Vec<_>>()
            })
            .collect()
    }

    /// A column as i64 (NULL → None).
    pub fn i64(&self, name: &str) -> Vec<Option<i64>> {
        self.column(name, &DataType::Int64)
            .iter()
            .flat_map(|a| {
                let a = a.as_primitive::<Int64Type>();
                (0..a.len())
                    .map(|i| a.is_valid(i).then(|| a.value(i)))
                    .collect::<Vec<_>>()
            })
            .collect()
    }

    /// A column as strings (NULL → empty string).
    pub fn str(&self, name: &str) -> Vec<String> {
        self.column(name, &DataType::Utf8)
            .iter()
            .flat_map(|a| {
                let a = a.as_string::<i32>();
                (0..a.len())
                    .map(|i| {
                        if a.is_valid(i) {
                            a.value(i).to_owned()
                        } else {
                            String::new()
                        }
                    })
                    .collect::<Vec<_>>()
            })
            .collect()
    }

    /// A column as bytes (NULL → None).
    pub fn bytes(&self, name: &str) -> Vec<Option<Vec<u8>>> {
        self.column(name, &DataType::Binary)
            .iter()
            .flat_map(|a| {
                let a = a.as_binary::<i32>();
                (0..a.len())
                    .map(|i| a.is_valid(i).then(|| a.value(i).to_vec()))
                    .collect::<Vec<_>>()
            })
            .collect()
    }

    /// A column as booleans (NULL → None).
    pub fn bool(&self, name: &str) -> Vec<Option<bool>> {
        self.column(name, &DataType::Boolean)
            .iter()
            .flat_map(|a| {
                let a = a.as_boolean();
                (0..a.len())
                    .map(|i| a.is_valid(i).then(|| a.value(i)))
                    .collect::<Vec<_>>()
            })
            .collect()
    }
}

/// The evaluation group of a row: run, phase, epoch, checkpoint, subset (sorted by run, then
/// epoch, so figures follow training).
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Group {
    pub run_id: String,
    pub epoch: i64,
    pub phase: String,
    pub checkpoint: String,
    pub subset: String,
}

impl Group {
    /// The group of every row of `f` (which has the five group columns).
    pub fn of_rows(f: &Frame) -> Vec<Group> {
        let (run, phase, epoch, ck, subset) = (
            f.str("run_id"),
            f.str("phase"),
            f.i64("epoch"),
            f.str("checkpoint"),
            f.str("subset"),
        );
        (0..f.len())
            .map(|i| Group {
                run_id: run[i].clone(),
                phase: phase[i].clone(),
                epoch: epoch[i].unwrap_or_default(),
                checkpoint: ck[i].clone(),
                subset: subset[i].clone(),
            })
            .collect()
    }

    /// `run · phase · epoch N (checkpoint) · subset`.
    pub fn label(&self) -> String {
        format!(
            "{} · {} · epoch {} ({}) · {}",
            self.run_id, self.phase, self.epoch, self.checkpoint, self.subset
        )
    }
}
