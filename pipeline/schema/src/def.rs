//! A table's definition, declared once by the crate that owns it.
//!
//! Every table grasp writes, the six core tables of this crate and the stage tables of the
//! stage crates (`objects`, `executions`, `trials`, `matches`), is a [`TableDef`]: its name, a
//! sentence on what a row is, the crate that owns it and its Arrow fields. A stage kind lists
//! the definitions it writes; the engine's registry collects them from the kinds, and
//! `grasp schema`, `grasp sql`, the writer, eval and the report iterate that registry. The
//! schema metadata (version, table name, Hugging Face `datasets` features) is stamped here,
//! by [`TableDef::schema`], for every table alike.

use std::collections::HashMap;
use std::sync::Arc;

use arrow::datatypes::{DataType, Field, Schema, SchemaRef};
use serde_json::{Map, Value, json};

use crate::{META_DOC, META_SCHEMA_VERSION, META_TABLE, SCHEMA_VERSION};

/// Arrow/Parquet metadata key holding the Hugging Face `datasets` description of a table
/// (`{"info": {"features": …}}`), which `datasets.load_dataset("parquet", …)` reads to type
/// its columns: with it the image columns open as `Image` features without a cast.
pub const META_HUGGINGFACE: &str = "huggingface";

/// One table: name, doc, owner and Arrow fields.
#[derive(Clone, Copy)]
pub struct TableDef {
    /// Folder name in a stage output and SQL name.
    pub name: &'static str,
    /// One sentence on what a row is.
    pub doc: &'static str,
    /// The crate that defines the table (`env!("CARGO_PKG_NAME")` of its crate).
    pub owner: &'static str,
    fields: fn() -> Vec<Field>,
}

impl TableDef {
    pub const fn new(
        name: &'static str,
        doc: &'static str,
        owner: &'static str,
        fields: fn() -> Vec<Field>,
    ) -> TableDef {
        TableDef {
            name,
            doc,
            owner,
            fields,
        }
    }

    /// The columns, each with its doc.
    pub fn fields(&self) -> Vec<Field> {
        (self.fields)()
    }

    /// The canonical Arrow schema: the fields, with the schema version, the table name and
    /// the Hugging Face features in its metadata.
    pub fn schema(&self) -> SchemaRef {
        let fields = self.fields();
        let features = Value::Object(
            fields
                .iter()
                .map(|f| (f.name().clone(), hf_feature(f.data_type())))
                .collect::<Map<_, _>>(),
        );
        let metadata = HashMap::from([
            (META_SCHEMA_VERSION.to_owned(), SCHEMA_VERSION.to_string()),
            (META_TABLE.to_owned(), self.name.to_owned()),
            (
                META_HUGGINGFACE.to_owned(),
                json!({ "info": { "features": features } }).to_string(),
            ),
        ]);
        Arc::new(Schema::new_with_metadata(fields, metadata))
    }
}

impl PartialEq for TableDef {
    /// Tables are one per name: two definitions are the same table when their names are.
    fn eq(&self, other: &TableDef) -> bool {
        self.name == other.name
    }
}

impl Eq for TableDef {}

impl std::fmt::Debug for TableDef {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TableDef")
            .field("name", &self.name)
            .field("owner", &self.owner)
            .finish_non_exhaustive()
    }
}

impl std::fmt::Display for TableDef {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name)
    }
}

/// A column with its doc in the field metadata: how every table declares its fields.
pub fn field(name: &str, data_type: DataType, nullable: bool, doc: &str) -> Field {
    Field::new(name, data_type, nullable)
        .with_metadata(HashMap::from([(META_DOC.to_owned(), doc.to_owned())]))
}

/// Whether a type is the Hugging Face `Image` layout, `struct<bytes: binary, path: string>`.
pub fn is_image_type(data_type: &DataType) -> bool {
    matches!(data_type, DataType::Struct(fields)
        if fields.len() == 2
            && fields[0].name() == "bytes"
            && fields[0].data_type() == &DataType::Binary
            && fields[1].name() == "path"
            && fields[1].data_type() == &DataType::Utf8)
}

/// The `datasets` feature of an Arrow type, in the JSON form of `Features.to_dict()`.
/// Variable-length lists are written as `[feature]` and fixed-size ones as `Sequence` with a
/// length: both forms read the same in `datasets` 2.x to 5.x.
fn hf_feature(data_type: &DataType) -> Value {
    let value = |dtype: &str| json!({ "dtype": dtype, "_type": "Value" });
    match data_type {
        t if is_image_type(t) => json!({ "_type": "Image" }),
        DataType::Struct(fields) => Value::Object(
            fields
                .iter()
                .map(|f| (f.name().clone(), hf_feature(f.data_type())))
                .collect(),
        ),
        DataType::List(item) | DataType::LargeList(item) => json!([hf_feature(item.data_type())]),
        DataType::FixedSizeList(item, n) => json!({
            "feature": hf_feature(item.data_type()),
            "length": n,
            "_type": "Sequence",
        }),
        DataType::Utf8 => value("string"),
        DataType::LargeUtf8 => value("large_string"),
        DataType::Binary => value("binary"),
        DataType::LargeBinary => value("large_binary"),
        DataType::Boolean => value("bool"),
        DataType::Timestamp(unit, tz) => {
            let unit = match unit {
                arrow::datatypes::TimeUnit::Second => "s",
                arrow::datatypes::TimeUnit::Millisecond => "ms",
                arrow::datatypes::TimeUnit::Microsecond => "us",
                arrow::datatypes::TimeUnit::Nanosecond => "ns",
            };
            match tz {
                Some(tz) => value(&format!("timestamp[{unit}, tz={tz}]")),
                None => value(&format!("timestamp[{unit}]")),
            }
        }
        // Arrow's names of the numeric types are pyarrow's (`UInt32` → `uint32`).
        other => value(&other.to_string().to_lowercase()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn demo_fields() -> Vec<Field> {
        vec![
            field("id", DataType::Utf8, false, "An id."),
            field("rgb", crate::tables::image_type(), true, "An image."),
            field(
                "xyz_m",
                DataType::FixedSizeList(Arc::new(Field::new("item", DataType::Float64, false)), 3),
                false,
                "A point.",
            ),
            field(
                "tags",
                DataType::List(Arc::new(Field::new("item", DataType::UInt32, false))),
                false,
                "Numbers.",
            ),
        ]
    }

    const DEMO: TableDef = TableDef::new("demo", "A demo table.", "grasp-schema", demo_fields);

    #[test]
    fn the_schema_carries_version_name_and_features() {
        let schema = DEMO.schema();
        let md = schema.metadata();
        assert_eq!(md[META_SCHEMA_VERSION], SCHEMA_VERSION.to_string());
        assert_eq!(md[META_TABLE], "demo");
        let hf: Value = serde_json::from_str(&md[META_HUGGINGFACE]).unwrap();
        let features = &hf["info"]["features"];
        assert_eq!(features["id"], json!({"dtype": "string", "_type": "Value"}));
        assert_eq!(features["rgb"], json!({"_type": "Image"}));
        assert_eq!(
            features["xyz_m"],
            json!({"feature": {"dtype": "float64", "_type": "Value"}, "length": 3, "_type": "Sequence"})
        );
        assert_eq!(
            features["tags"],
            json!([{"dtype": "uint32", "_type": "Value"}])
        );
        assert_eq!(schema.field(0).metadata()[META_DOC], "An id.");
    }

    #[test]
    fn only_the_bytes_path_struct_is_an_image() {
        assert!(is_image_type(&crate::tables::image_type()));
        assert!(!is_image_type(&crate::tables::sim_env_type()));
        assert!(!is_image_type(&DataType::Binary));
    }
}
