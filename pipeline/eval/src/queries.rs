//! The query files of `sql/`, compiled in, with the tables each one reads.
//!
//! Every evaluation query groups by `run_id, phase, epoch, checkpoint, subset` and takes no
//! parameters, so `grasp sql --file sql/<name>.sql` runs it as it is; callers pick groups by
//! filtering the result.

/// One query file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Query {
    /// Short name (the file stem).
    pub name: &'static str,
    /// Path relative to the repository root.
    pub file: &'static str,
    /// The SQL text.
    pub sql: &'static str,
    /// The tables it reads; run it only when all are present.
    pub tables: &'static [&'static str],
}

macro_rules! query {
    ($ident:ident, $name:literal, [$($table:literal),*]) => {
        #[doc = concat!("`sql/", $name, ".sql`.")]
        pub const $ident: Query = Query {
            name: $name,
            file: concat!("sql/", $name, ".sql"),
            sql: include_str!(concat!("../../../sql/", $name, ".sql")),
            tables: &[$($table),*],
        };
    };
}

query!(HEATMAP, "heatmap", ["matches"]);
query!(VIOLIN, "violin", ["matches"]);
query!(VIOLIN_DENSITY, "violin_density", ["matches"]);
query!(LEARNING_CURVES, "learning_curves", ["metrics"]);
query!(BREAKDOWNS, "breakdowns", ["matches", "scenes"]);
query!(BREAKDOWN_SPLITS, "breakdown_splits", ["matches", "splits"]);
query!(DATASET_SOURCES, "dataset_sources", ["scenes", "grasps"]);
query!(GRASP_PARAMS, "grasp_params", ["scenes", "grasps"]);
query!(SPLIT_COUNTS, "split_counts", ["splits", "scenes"]);
query!(CLOSED_LOOP, "closed_loop", ["executions", "matches"]);
query!(
    CLOSED_LOOP_SUMMARY,
    "closed_loop_summary",
    ["executions", "matches"]
);
query!(
    CLOSED_LOOP_BASELINE,
    "closed_loop_baseline",
    ["executions", "grasps"]
);
query!(LABEL_YIELD, "label_yield", ["scenes", "grasps"]);
query!(SEARCH_HISTORY, "search_history", ["trials"]);
query!(SEARCH_IMPORTANCE, "search_importance", ["trials"]);
query!(SEARCH_SLICES, "search_slices", ["trials"]);

/// Every query file, in report order.
pub const ALL: [Query; 16] = [
    DATASET_SOURCES,
    GRASP_PARAMS,
    LABEL_YIELD,
    SPLIT_COUNTS,
    LEARNING_CURVES,
    HEATMAP,
    VIOLIN,
    VIOLIN_DENSITY,
    BREAKDOWNS,
    BREAKDOWN_SPLITS,
    CLOSED_LOOP_BASELINE,
    CLOSED_LOOP_SUMMARY,
    CLOSED_LOOP,
    SEARCH_HISTORY,
    SEARCH_IMPORTANCE,
    SEARCH_SLICES,
];

/// The IoU thresholds of the heatmap and violin queries: 0.05, 0.10, …, 0.50.
pub const T_IOU: [f64; 10] = [0.05, 0.10, 0.15, 0.20, 0.25, 0.30, 0.35, 0.40, 0.45, 0.50];
/// The angle thresholds of the heatmap, degrees: 5, 10, …, 50.
pub const T_ANG: [i64; 10] = [5, 10, 15, 20, 25, 30, 35, 40, 45, 50];
/// The standard cell of the rectangle metric: IoU > 0.25, angle < 30°.
pub const STANDARD_CELL: (f64, i64) = (0.25, 30);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_sql_file_is_listed_and_has_a_test() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sql");
        let mut on_disk: Vec<String> = std::fs::read_dir(&dir)
            .unwrap()
            .filter_map(|e| {
                let p = e.unwrap().path();
                (p.extension()? == "sql").then(|| p.file_stem().unwrap().to_string_lossy().into())
            })
            .collect();
        on_disk.sort();
        let mut listed: Vec<String> = ALL.iter().map(|q| q.name.to_owned()).collect();
        listed.sort();
        assert_eq!(on_disk, listed);
        let slt = std::fs::read_dir(&dir)
            .unwrap()
            .filter_map(|e| {
                let p = e.unwrap().path();
                (p.extension()? == "slt").then(|| std::fs::read_to_string(p).unwrap())
            })
            .collect::<Vec<_>>()
            .join("\n");
        for q in ALL {
            assert!(
                slt.contains(&format!("\\include {}.sql", q.name)),
                "no .slt test includes {}",
                q.file
            );
            assert!(!q.sql.contains("${"), "{} takes parameters", q.file);
        }
    }

    /// The learning curves unpivot every metric of [`grasp_schema::Metric`], by its column name.
    #[test]
    fn learning_curves_have_every_metric() {
        for m in grasp_schema::Metric::ALL {
            let name = m.name();
            let lines = LEARNING_CURVES
                .sql
                .lines()
                .filter(|l| l.contains(&format!("'{name}'")) && l.contains(" FROM metrics"))
                .count();
            assert_eq!(lines, 1, "{}: metric `{name}`", LEARNING_CURVES.file);
        }
    }
}
