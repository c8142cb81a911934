//! `grasp bench sql`: the heatmap query over a 10-million-row `matches`-like table.
//!
//! The reference is `../shared/anchors/bench_heatmap_sql.py` (`DuckDB` on the same machine). Its
//! table, rebuilt here with the same distributions (not the same random numbers): rows per
//! image ~ Poisson(10) clipped to ≥ 1, images contiguous, `iou` ~ Beta(1.5, 4) and
//! `angle_err_deg` = 90 · Beta(1.2, 3), float32, `image_id` int32. Two layouts are timed with
//! the unchanged `sql/heatmap.sql`:
//! - [`Layout::Anchor`]: the anchor's three columns in memory, seen through a view that adds
//!   the group columns as constants (`DuckDB`'s table has none either);
//! - [`Layout::Matches`]: a real `matches` table, with `Utf8` run/phase/checkpoint/subset
//!   columns and 32-character hex scene ids, as the `evaluate` stage writes it.

use std::sync::Arc;
use std::time::Instant;

use arrow::array::{
    Array, Float32Array, Float64Array, Int32Array, Int64Array, RecordBatch, StringArray,
    UInt32Array,
};
use arrow::datatypes::{DataType, Field, Schema};
use datafusion::datasource::MemTable;
use datafusion::error::DataFusionError;
use datafusion::prelude::SessionContext;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::matches::MATCHES;
use crate::queries::{HEATMAP, T_ANG, T_IOU};

/// Which table the heatmap query runs over.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Layout {
    /// `image_id int32, iou float32, angle_err_deg float32`, as the anchor's `DuckDB` table.
    Anchor,
    /// The `matches` schema (string group columns and scene ids).
    Matches,
}

/// The anchor's synthetic table: `image_id`, `iou`, `angle_err_deg`.
#[derive(Debug, Clone)]
pub struct Pairs {
    pub image_id: Vec<i32>,
    pub iou: Vec<f32>,
    pub angle_err_deg: Vec<f32>,
}

/// What one benchmark measured.
#[derive(Debug, Clone)]
pub struct HeatmapBench {
    pub layout: Layout,
    pub rows: usize,
    pub images: usize,
    /// DataFusion partitions (= threads) the table was split into.
    pub partitions: usize,
    /// Seconds of each timed run (after one warm-up run).
    pub runs_s: Vec<f64>,
    pub median_s: f64,
    /// Successful images per (`t_iou`, `t_ang`) cell, `counts[i][j]` for `T_IOU[i]`, `T_ANG[j]`.
    pub counts: Vec<Vec<i64>>,
}

fn normal(rng: &mut ChaCha8Rng) -> f64 {
    // Box–Muller; 1 − u keeps the logarithm finite.
    let u: f64 = 1.0 - rng.random::<f64>();
    let v: f64 = rng.random::<f64>();
    (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
}

/// Gamma(shape, 1) for shape ≥ 1 (Marsaglia and Tsang).
fn gamma(rng: &mut ChaCha8Rng, shape: f64) -> f64 {
    let d = shape - 1.0 / 3.0;
    let c = 1.0 / (9.0 * d).sqrt();
    loop {
        let x = normal(rng);
        let v = (1.0 + c * x).powi(3);
        if v <= 0.0 {
            continue;
        }
        let u: f64 = 1.0 - rng.random::<f64>();
        if u.ln() < 0.5 * x * x + d - d * v + d * v.ln() {
            return d * v;
        }
    }
}

fn beta(rng: &mut ChaCha8Rng, a: f64, b: f64) -> f64 {
    let x = gamma(rng, a);
    x / (x + gamma(rng, b))
}

/// Poisson(λ) by multiplying uniforms (Knuth; fine for λ = 10).
fn poisson(rng: &mut ChaCha8Rng, lambda: f64) -> u32 {
    let limit = (-lambda).exp();
    let (mut k, mut p) = (0u32, 1.0f64);
    loop {
        p *= rng.random::<f64>();
        if p <= limit {
            return k;
        }
        k += 1;
    }
}

impl Pairs {
    /// `rows` rows with the anchor's distributions (see the module docs), seeded.
    pub fn generate(rows: usize, seed: u64) -> Pairs {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut image_id = Vec::with_capacity(rows);
        let mut image = 0i32;
        while image_id.len() < rows {
            let n = poisson(&mut rng, 10.0).max(1) as usize;
            let n = n.min(rows - image_id.len());
            image_id.extend(std::iter::repeat_n(image, n));
            image += 1;
        }
        let iou = (0..rows).map(|_| beta(&mut rng, 1.5, 4.0) as f32).collect();
        let angle_err_deg = (0..rows)
            .map(|_| (90.0 * beta(&mut rng, 1.2, 3.0)) as f32)
            .collect();
        Pairs {
            image_id,
            iou,
            angle_err_deg,
        }
    }

    pub fn len(&self) -> usize {
        self.image_id.len()
    }

    pub fn is_empty(&self) -> bool {
        self.image_id.is_empty()
    }

    /// Distinct images (ids are contiguous).
    pub fn images(&self) -> usize {
        let mut n = 0;
        let mut last = None;
        for &id in &self.image_id {
            if last != Some(id) {
                n += 1;
                last = Some(id);
            }
        }
        n
    }

    /// The table as batches of the given layout, split into `partitions` contiguous runs.
    pub fn partitions(&self, layout: Layout, partitions: usize) -> Vec<Vec<RecordBatch>> {
        const BATCH: usize = 64 * 1024;
        let n = self.len();
        let per = n.div_ceil(partitions.max(1));
        let anchor_schema = Arc::new(Schema::new(vec![
            Field::new("image_id", DataType::Int32, false),
            Field::new("iou", DataType::Float32, false),
            Field::new("angle_err_deg", DataType::Float32, false),
        ]));
        (0..partitions.max(1))
            .map(|p| {
                let (lo, hi) = ((p * per).min(n), ((p + 1) * per).min(n));
                (lo..hi)
                    .step_by(BATCH)
                    .map(|s| {
                        let e = (s + BATCH).min(hi);
                        match layout {
                            Layout::Anchor => RecordBatch::try_new(
                                anchor_schema.clone(),
                                vec![
                                    Arc::new(Int32Array::from(self.image_id[s..e].to_vec())),
                                    Arc::new(Float32Array::from(self.iou[s..e].to_vec())),
                                    Arc::new(Float32Array::from(self.angle_err_deg[s..e].to_vec())),
                                ],
                            ),
                            Layout::Matches => self.matches_batch(s, e).map(|b| {
                                if std::env::var_os("GRASP_BENCH_VIEW").is_some() {
                                    to_view(&b)
                                } else {
                                    b
                                }
                            }),
                        }
                        .expect("batch matches its schema")
                    })
                    .collect()
            })
            .collect()
    }

    fn matches_batch(&self, s: usize, e: usize) -> Result<RecordBatch, arrow::error::ArrowError> {
        let n = e - s;
        let constant = |v: &str| -> Arc<dyn Array> { Arc::new(StringArray::from(vec![v; n])) };
        let scene: StringArray = self.image_id[s..e]
            .iter()
            .map(|id| {
                Some(format!(
                    "{:032x}",
                    u128::from(id.unsigned_abs())
                        .wrapping_mul(0x9e37_79b9_7f4a_7c15_f39c_c060_5ced_c835)
                ))
            })
            .collect();
        // grasp_index: position within the image.
        let mut index = Vec::with_capacity(n);
        for i in s..e {
            let first = i == 0 || self.image_id[i - 1] != self.image_id[i];
            let k = if first {
                0
            } else {
                index.last().copied().unwrap_or(0) + 1
            };
            index.push(k);
        }
        let iou: Float64Array = self.iou[s..e].iter().map(|v| Some(f64::from(*v))).collect();
        let ang: Float64Array = self.angle_err_deg[s..e]
            .iter()
            .map(|v| Some(f64::from(*v)))
            .collect();
        RecordBatch::try_new(
            MATCHES.schema(),
            vec![
                constant("bench"),
                constant("full"),
                Arc::new(UInt32Array::from(vec![10u32; n])),
                constant("last"),
                constant("val"),
                Arc::new(scene),
                Arc::new(UInt32Array::from(index)),
                Arc::new(iou.clone()),
                Arc::new(iou),
                Arc::new(ang),
            ],
        )
    }
}

fn to_view(b: &RecordBatch) -> RecordBatch {
    let fields: Vec<Field> = b
        .schema()
        .fields()
        .iter()
        .map(|f| {
            if f.data_type() == &DataType::Utf8 {
                Field::new(f.name(), DataType::Utf8View, f.is_nullable())
            } else {
                f.as_ref().clone()
            }
        })
        .collect();
    let cols = b
        .columns()
        .iter()
        .zip(&fields)
        .map(|(c, f)| arrow::compute::cast(c, f.data_type()).unwrap())
        .collect();
    RecordBatch::try_new(Arc::new(Schema::new(fields)), cols).unwrap()
}

/// A view that shows the anchor's table as `matches` (constant group columns).
const ANCHOR_VIEW: &str = "CREATE VIEW matches AS SELECT 'bench' AS run_id, 'full' AS phase, \
     CAST(10 AS INT UNSIGNED) AS epoch, 'last' AS checkpoint, 'val' AS subset, \
     image_id AS scene_id, CAST(NULL AS INT UNSIGNED) AS grasp_index, iou, iou AS iou_raster, \
     angle_err_deg AS angle_diff_deg FROM pairs";

/// Registers the table of `layout` as `matches` in a fresh grasp session.
pub async fn session_with(
    pairs: &Pairs,
    layout: Layout,
) -> Result<(SessionContext, usize), DataFusionError> {
    let ctx = grasp_sql::session();
    let partitions = ctx.state().config().target_partitions();
    let parts = pairs.partitions(layout, partitions);
    let schema = parts[0][0].schema();
    let table = Arc::new(MemTable::try_new(schema, parts)?);
    match layout {
        Layout::Anchor => {
            ctx.register_table("pairs", table)?;
            ctx.sql(ANCHOR_VIEW).await?.collect().await?;
        }
        Layout::Matches => {
            ctx.register_table("matches", table)?;
        }
    }
    Ok((ctx, partitions))
}

/// The 10 × 10 counts of a heatmap result (one group).
pub fn heatmap_counts(batches: &[RecordBatch]) -> Vec<Vec<i64>> {
    let mut counts = vec![vec![0i64; T_ANG.len()]; T_IOU.len()];
    for b in batches {
        let col = |name: &str| b.column_by_name(name).expect("heatmap column").clone();
        let t_iou = col("t_iou");
        let t_iou = t_iou.as_any().downcast_ref::<Float64Array>().expect("f64");
        let t_ang = col("t_ang");
        let t_ang = t_ang.as_any().downcast_ref::<Int64Array>().expect("i64");
        let n = col("n_correct");
        let n = n.as_any().downcast_ref::<Int64Array>().expect("i64");
        for r in 0..b.num_rows() {
            let i = T_IOU.iter().position(|t| (t - t_iou.value(r)).abs() < 1e-9);
            let j = T_ANG.iter().position(|t| *t == t_ang.value(r));
            if let (Some(i), Some(j)) = (i, j) {
                counts[i][j] += n.value(r);
            }
        }
    }
    counts
}

/// Times `sql/heatmap.sql` over `pairs` in `layout`: one warm-up, then `repeats` runs.
pub fn bench_heatmap_on(
    pairs: &Pairs,
    layout: Layout,
    repeats: usize,
) -> Result<HeatmapBench, DataFusionError> {
    bench_query_on(pairs, layout, repeats, HEATMAP.sql)
}

/// Times any query over the table of `layout` (registered as `matches`); the counts are read
/// when the result has the heatmap's columns.
pub fn bench_query_on(
    pairs: &Pairs,
    layout: Layout,
    repeats: usize,
    sql: &str,
) -> Result<HeatmapBench, DataFusionError> {
    bench_query_with_setup(pairs, layout, repeats, &[], sql)
}

/// [`bench_query_on`] after running `setup` statements once (e.g. `CREATE TABLE … AS`).
pub fn bench_query_with_setup(
    pairs: &Pairs,
    layout: Layout,
    repeats: usize,
    setup: &[String],
    sql: &str,
) -> Result<HeatmapBench, DataFusionError> {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .map_err(|e| DataFusionError::External(Box::new(e)))?;
    rt.block_on(async {
        let (ctx, partitions) = session_with(pairs, layout).await?;
        for statement in setup {
            ctx.sql(statement).await?.collect().await?;
        }
        let mut runs_s = Vec::new();
        let mut last = Vec::new();
        for r in 0..=repeats.max(1) {
            let t = Instant::now();
            let batches = ctx.sql(sql).await?.collect().await?;
            if r > 0 {
                runs_s.push(t.elapsed().as_secs_f64());
            }
            last = batches;
        }
        let mut sorted = runs_s.clone();
        sorted.sort_by(f64::total_cmp);
        Ok(HeatmapBench {
            layout,
            rows: pairs.len(),
            images: pairs.images(),
            partitions,
            median_s: sorted[sorted.len() / 2],
            runs_s,
            counts: if last
                .first()
                .is_some_and(|b| b.column_by_name("n_correct").is_some())
            {
                heatmap_counts(&last)
            } else {
                Vec::new()
            },
        })
    })
}

/// Builds the anchor-like table of `rows` rows (seed 0) and times the heatmap query over the
/// anchor layout, 5 runs (the figure to compare with `DuckDB`'s `duckdb_condmax`).
pub fn bench_heatmap(rows: usize) -> Result<HeatmapBench, DataFusionError> {
    bench_heatmap_on(&Pairs::generate(rows, 0), Layout::Anchor, 5)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The per-image reference: an image succeeds at (`t_iou`, `t_ang`) iff some row has
    /// iou > `t_iou` and angle < `t_ang`.
    fn brute(p: &Pairs) -> Vec<Vec<i64>> {
        let mut out = vec![vec![0i64; 10]; 10];
        let mut s = 0;
        while s < p.len() {
            let mut e = s;
            while e < p.len() && p.image_id[e] == p.image_id[s] {
                e += 1;
            }
            for (i, ti) in T_IOU.iter().enumerate() {
                for (j, ta) in T_ANG.iter().enumerate() {
                    if (s..e).any(|k| {
                        f64::from(p.iou[k]) > *ti && f64::from(p.angle_err_deg[k]) < *ta as f64
                    }) {
                        out[i][j] += 1;
                    }
                }
            }
            s = e;
        }
        out
    }

    #[test]
    fn both_layouts_agree_with_a_brute_force_count() {
        let p = Pairs::generate(20_000, 3);
        assert_eq!(p.len(), 20_000);
        let images = p.images();
        assert!((1700..2300).contains(&images), "{images} images");
        let mean_iou = p.iou.iter().map(|v| f64::from(*v)).sum::<f64>() / p.len() as f64;
        assert!((mean_iou - 1.5 / 5.5).abs() < 0.01, "{mean_iou}");
        let expected = brute(&p);
        for layout in [Layout::Anchor, Layout::Matches] {
            let b = bench_heatmap_on(&p, layout, 1).unwrap();
            assert_eq!(b.counts, expected, "{layout:?}");
            assert_eq!(b.images, images);
        }
    }
}
