//! The report's own query files, `sql/report/*.sql`, compiled in: the image grids' queries
//! (the dataset card's sample scenes, the positive rectangles drawn on every grid, the
//! prediction overlays). Each file takes no parameters, as every file of `sql/`, and runs as it
//! is (`grasp sql --file sql/report/overlays.sql`); the report narrows its result with a
//! filter around it (how many scenes, which scenes), built here. Their `.slt` tests beside them
//! run with the others (`cargo test -p grasp-sql --test sqllogictests`).
//!
//! They live in `sql/report/`, apart from the figures' files of [`grasp_eval::queries`], which
//! take no filter.

use grasp_eval::queries::Query;

macro_rules! query {
    ($ident:ident, $name:literal, [$($table:literal),*]) => {
        #[doc = concat!("`sql/report/", $name, ".sql`.")]
        pub const $ident: Query = Query {
            name: $name,
            file: concat!("sql/report/", $name, ".sql"),
            sql: include_str!(concat!("../../../sql/report/", $name, ".sql")),
            tables: &[$($table),*],
        };
    };
}

query!(SAMPLE_SCENES, "sample_scenes", ["scenes"]);
query!(POSITIVE_GRASPS, "positive_grasps", ["grasps"]);
query!(OVERLAYS, "overlays", ["predictions", "matches", "scenes"]);

/// Every query file of `sql/report/`.
pub const ALL: [Query; 3] = [SAMPLE_SCENES, POSITIVE_GRASPS, OVERLAYS];

/// `q`'s text as a subquery: `SELECT <columns> FROM (<q>) <rest>`, on lines of their own.
fn around(q: &Query, columns: &str, rest: &str) -> String {
    format!(
        "SELECT {columns} FROM (\n{}\n)\n{rest}",
        q.sql.trim_end().trim_end_matches(';')
    )
}

/// The dataset card's sample query: up to `n` distinct scenes (one copy each, however many
/// stages publish a scene), in turn from each source, with their PNG ([`SAMPLE_SCENES`]).
pub fn sample_scenes_sql(n: usize) -> String {
    around(
        &SAMPLE_SCENES,
        "source, object_id, scene_id, width_px, height_px, png",
        &format!("WHERE k <= {n}\nORDER BY k, source\nLIMIT {n}"),
    )
}

/// The positive rectangles of `scenes` ([`POSITIVE_GRASPS`]), each scene id once in the list.
pub fn positive_grasps_sql<'a>(scenes: impl IntoIterator<Item = &'a String>) -> String {
    let ids: std::collections::BTreeSet<&String> = scenes.into_iter().collect();
    let list = ids.iter().map(|s| quote(s)).collect::<Vec<_>>().join(", ");
    around(
        &POSITIVE_GRASPS,
        "*",
        &format!("WHERE scene_id IN ({list})\nORDER BY scene_id, grasp_index"),
    )
}

/// Up to `n` predictions per run and subset with their best match ([`OVERLAYS`]).
pub fn overlays_sql(n: usize) -> String {
    around(
        &OVERLAYS,
        "*",
        &format!("WHERE k <= {n}\nORDER BY run_id, subset, k"),
    )
}

/// A SQL string literal.
fn quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', "''"))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every file of `sql/report/` is listed here, takes no parameters, and has a `.slt` test
    /// that includes it (as `grasp_eval::queries` checks for the files of `sql/`).
    #[test]
    fn every_report_sql_file_is_listed_and_has_a_test() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sql/report");
        let files: Vec<std::path::PathBuf> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        let mut on_disk: Vec<String> = files
            .iter()
            .filter(|p| p.extension().is_some_and(|e| e == "sql"))
            .map(|p| p.file_stem().unwrap().to_string_lossy().into_owned())
            .collect();
        on_disk.sort();
        let mut listed: Vec<String> = ALL.iter().map(|q| q.name.to_owned()).collect();
        listed.sort();
        assert_eq!(on_disk, listed);
        let slt = files
            .iter()
            .filter(|p| p.extension().is_some_and(|e| e == "slt"))
            .map(|p| std::fs::read_to_string(p).unwrap())
            .collect::<Vec<_>>()
            .join("\n");
        for q in ALL {
            assert!(
                slt.contains(&format!("\\include report/{}.sql", q.name)),
                "no .slt test includes {}",
                q.file
            );
            assert!(!q.sql.contains("${"), "{} takes parameters", q.file);
        }
    }

    #[test]
    fn filters_wrap_the_files() {
        let sql = sample_scenes_sql(12);
        assert!(sql.starts_with(
            "SELECT source, object_id, scene_id, width_px, height_px, png FROM (\n-- Dataset card"
        ));
        assert!(
            sql.ends_with(")\nWHERE k <= 12\nORDER BY k, source\nLIMIT 12"),
            "{sql}"
        );
        let ids = ["b".to_owned(), "o'brien".to_owned(), "b".to_owned()];
        let sql = positive_grasps_sql(&ids);
        assert!(
            sql.ends_with("WHERE scene_id IN ('b', 'o''brien')\nORDER BY scene_id, grasp_index"),
            "{sql}"
        );
        assert!(overlays_sql(8).ends_with("WHERE k <= 8\nORDER BY run_id, subset, k"));
    }
}
