//! The training metrics, named once: the score columns of the `metrics` table
//! ([`MetricRecord`]), what a `search` stage's objective may name, and the report's learning
//! curves all come from [`Metric::ALL`].

use std::fmt;

use serde::{Deserialize, Serialize};

use crate::MetricRecord;

/// A column of the `metrics` table.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Hash,
    PartialOrd,
    Ord,
    Serialize,
    Deserialize,
    schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum Metric {
    Loss,
    Mse,
    Rmse,
    MeanIou,
    MeanAngleErrDeg,
    Accuracy,
}

impl Metric {
    /// Every metric, in the order of the `metrics` table's columns.
    pub const ALL: [Metric; 6] = [
        Metric::Loss,
        Metric::Mse,
        Metric::Rmse,
        Metric::MeanIou,
        Metric::MeanAngleErrDeg,
        Metric::Accuracy,
    ];

    /// The column name (and the serde name): `loss`, `mse`, `rmse`, `mean_iou`,
    /// `mean_angle_err_deg`, `accuracy`.
    pub const fn name(self) -> &'static str {
        match self {
            Metric::Loss => "loss",
            Metric::Mse => "mse",
            Metric::Rmse => "rmse",
            Metric::MeanIou => "mean_iou",
            Metric::MeanAngleErrDeg => "mean_angle_err_deg",
            Metric::Accuracy => "accuracy",
        }
    }

    /// The column's doc in the `metrics` table's schema.
    pub const fn doc(self) -> &'static str {
        match self {
            Metric::Loss => "Mean training objective.",
            Metric::Mse => "Mean squared error on normalised targets.",
            Metric::Rmse => "Root of mse.",
            Metric::MeanIou => "Mean best IoU of the top-1 prediction against all ground truths.",
            Metric::MeanAngleErrDeg => "Mean angle error of the top-1 prediction, degrees.",
            Metric::Accuracy => {
                "Share of images correct at IoU > 0.25 and angle < 30°, over the images whose \
                 scene has at least one positive ground-truth rectangle (the accuracy rule of \
                 schemas/README.md)."
            }
        }
    }

    /// Whether a higher value is better (`mean_iou`, `accuracy`); lower is better for the
    /// errors and the loss.
    pub const fn higher_is_better(self) -> bool {
        matches!(self, Metric::MeanIou | Metric::Accuracy)
    }

    /// The metric's value in a row of `metrics`.
    pub fn of(self, row: &MetricRecord) -> Option<f64> {
        match self {
            Metric::Loss => row.loss,
            Metric::Mse => row.mse,
            Metric::Rmse => row.rmse,
            Metric::MeanIou => row.mean_iou,
            Metric::MeanAngleErrDeg => row.mean_angle_err_deg,
            Metric::Accuracy => row.accuracy,
        }
    }
}

impl fmt::Display for Metric {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use arrow::datatypes::DataType;

    use super::*;
    use crate::Table;

    fn row() -> MetricRecord {
        MetricRecord {
            run_id: "r".into(),
            phase: "head".into(),
            epoch: 3,
            subset: "val".into(),
            loss: Some(1.0),
            mse: Some(2.0),
            rmse: Some(3.0),
            mean_iou: Some(4.0),
            mean_angle_err_deg: Some(5.0),
            accuracy: Some(6.0),
            lr: Some(7.0),
            seconds: Some(8.0),
            images_per_s: Some(9.0),
        }
    }

    /// Each metric reads the record's field of its name, and every score field of the record
    /// is a metric: the record's columns are the keys, the metrics, then lr, seconds and
    /// throughput.
    #[test]
    fn metrics_are_the_score_columns_of_the_record() {
        let json = serde_json::to_value(row()).unwrap();
        for m in Metric::ALL {
            assert_eq!(json[m.name()].as_f64(), m.of(&row()), "{m}");
        }
        let keys: Vec<&str> = json
            .as_object()
            .unwrap()
            .keys()
            .map(String::as_str)
            .collect();
        let mut expected = vec!["run_id", "phase", "epoch", "subset"];
        expected.extend(Metric::ALL.map(Metric::name));
        expected.extend(["lr", "seconds", "images_per_s"]);
        let (mut keys, mut sorted) = (keys, expected.clone());
        keys.sort_unstable();
        sorted.sort_unstable();
        assert_eq!(keys, sorted);
        let columns: Vec<String> = Table::Metrics
            .schema()
            .fields()
            .iter()
            .map(|f| f.name().clone())
            .collect();
        assert_eq!(columns, expected);
        for m in Metric::ALL {
            let field = Table::Metrics.schema().field_with_name(m.name()).cloned();
            let field = field.unwrap();
            assert_eq!(field.data_type(), &DataType::Float64, "{m}");
            assert!(field.is_nullable(), "{m}");
            assert_eq!(
                field.metadata().get("doc").map(String::as_str),
                Some(m.doc())
            );
        }
    }

    /// Every metric round-trips through YAML and JSON under its column name.
    #[test]
    fn every_metric_round_trips_under_its_name() {
        for m in Metric::ALL {
            let yaml = serde_yaml_ng::to_string(&m).unwrap();
            assert_eq!(yaml.trim_end(), m.name());
            assert_eq!(serde_yaml_ng::from_str::<Metric>(&yaml).unwrap(), m);
            assert_eq!(
                serde_json::to_value(m).unwrap(),
                serde_json::json!(m.name())
            );
            assert_eq!(m.to_string(), m.name());
        }
        let err = serde_yaml_ng::from_str::<Metric>("f1").unwrap_err();
        assert!(
            err.to_string().contains(
                "unknown variant `f1`, expected one of `loss`, `mse`, `rmse`, `mean_iou`, \
                 `mean_angle_err_deg`, `accuracy`"
            ),
            "{err}"
        );
        assert!(Metric::Accuracy.higher_is_better() && !Metric::Loss.higher_is_better());
    }
}
