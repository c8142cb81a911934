//! The heatmap query over a 10-million-row matches-like table, timed; for `grasp bench sql`
//! until the CLI has it. Build with `--release`:
//!
//! ```text
//! cargo run --release -p grasp-eval --example bench_heatmap -- [--rows N] [--repeats R]
//!     [--parquet /tmp/anchor_pairs_10M.parquet] [--layout anchor|matches|both] [--sql FILE] [--setup FILE]
//! ```
//! `--parquet` reads the anchor's own rows (`image_id`, `iou`, `angle_err_deg`, written by
//! `../shared/anchors/bench_heatmap_sql.py`) instead of generating them, so the counts can be
//! compared cell by cell with `DuckDB`'s. The last line is the headline, `<name>: <value> <unit>`.

use std::fs::File;

use arrow::array::{AsArray, RecordBatch};
use arrow::datatypes::{Float32Type, Int32Type};
use grasp_eval::bench::{Layout, Pairs, bench_query_with_setup};

fn read_parquet(path: &str) -> Pairs {
    let file = File::open(path).unwrap_or_else(|e| panic!("{path}: {e}"));
    let reader = parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(file)
        .expect("parquet")
        .with_batch_size(1 << 16)
        .build()
        .expect("reader");
    let mut p = Pairs {
        image_id: Vec::new(),
        iou: Vec::new(),
        angle_err_deg: Vec::new(),
    };
    for b in reader {
        let b: RecordBatch = b.expect("batch");
        let col = |n: &str| {
            b.column_by_name(n)
                .unwrap_or_else(|| panic!("no column {n}"))
                .clone()
        };
        p.image_id
            .extend(col("image_id").as_primitive::<Int32Type>().values().iter());
        p.iou
            .extend(col("iou").as_primitive::<Float32Type>().values().iter());
        p.angle_err_deg.extend(
            col("angle_err_deg")
                .as_primitive::<Float32Type>()
                .values()
                .iter(),
        );
    }
    p
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let arg = |name: &str| {
        args.iter()
            .position(|a| a == name)
            .and_then(|i| args.get(i + 1).cloned())
    };
    let rows: usize = arg("--rows").map_or(10_000_000, |v| v.parse().expect("--rows N"));
    let repeats: usize = arg("--repeats").map_or(5, |v| v.parse().expect("--repeats R"));
    let layouts = match arg("--layout").as_deref() {
        None | Some("both") => vec![Layout::Anchor, Layout::Matches],
        Some("anchor") => vec![Layout::Anchor],
        Some("matches") => vec![Layout::Matches],
        Some(o) => panic!("--layout anchor|matches|both, got {o}"),
    };
    let sql = arg("--sql").map_or_else(
        || grasp_eval::queries::HEATMAP.sql.to_owned(),
        |f| std::fs::read_to_string(&f).unwrap_or_else(|e| panic!("{f}: {e}")),
    );
    let setup: Vec<String> = arg("--setup").map_or_else(Vec::new, |f| {
        std::fs::read_to_string(&f)
            .unwrap_or_else(|e| panic!("{f}: {e}"))
            .split(';')
            .map(str::trim)
            .filter(|s| !s.is_empty())
            .map(str::to_owned)
            .collect()
    });
    let t = std::time::Instant::now();
    let pairs = match arg("--parquet") {
        Some(path) => read_parquet(&path),
        None => Pairs::generate(rows, 0),
    };
    eprintln!(
        "{} rows, {} images ready in {:.1}s",
        pairs.len(),
        pairs.images(),
        t.elapsed().as_secs_f64()
    );
    let mut headline = None;
    for layout in layouts {
        let b = bench_query_with_setup(&pairs, layout, repeats, &setup, &sql).expect("bench");
        println!(
            "{{\"layout\":\"{:?}\",\"rows\":{},\"images\":{},\"partitions\":{},\"median_s\":{:.4},\"runs_s\":{:?},\"counts\":{:?}}}",
            b.layout, b.rows, b.images, b.partitions, b.median_s, b.runs_s, b.counts
        );
        headline.get_or_insert((layout, b.median_s));
    }
    if let Some((layout, s)) = headline {
        println!("heatmap_sql_{layout:?}: {s:.3} s");
    }
}
