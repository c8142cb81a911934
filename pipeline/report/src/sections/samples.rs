//! The dataset card's sample grid: scenes in turn from each source
//! (`sql/report/sample_scenes.sql`) with their positive rectangles
//! (`sql/report/positive_grasps.sql`).

use grasp_engine::StageError;

use super::ground_truth;
use crate::html::Block;
use crate::plot::{self, ImageGrid, Tile};
use crate::queries::{SAMPLE_SCENES, sample_scenes_sql};
use crate::report::{Report, err, shown_as_run};

/// The grid of `params.samples` scenes.
pub(crate) async fn grid(r: &mut Report) -> Result<Block, StageError> {
    let n = r.params.samples;
    let sql = sample_scenes_sql(n);
    let f = r.query(&sql).await?;
    let (ids, sources, objects, pngs) = (
        f.str("scene_id"),
        f.str("source"),
        f.str("object_id"),
        f.bytes("png"),
    );
    let (gt_sql, gt) = ground_truth::positive_rects(r, &ids).await?;
    let mut tiles = Vec::new();
    for i in 0..f.len() {
        let Some(png) = &pngs[i] else { continue };
        let image = plot::grid::decode_png(png, &ids[i]).map_err(err)?;
        let rects = gt.get(&ids[i]).cloned().unwrap_or_default();
        tiles.push(Tile {
            label: vec![
                format!("{} · {}", sources[i], objects[i]),
                format!("{} positive grasps", rects.len()),
            ],
            image,
            gt: rects,
            preds: Vec::new(),
            verdict: None,
        });
    }
    let grid = ImageGrid {
        title: "Dataset card: sample scenes with their positive grasp rectangles".into(),
        tiles,
        tile_px: r.params.tile_px,
        columns: 4,
    };
    let mut sql = vec![shown_as_run(&SAMPLE_SCENES, &sql)];
    sql.extend(gt_sql);
    r.grid(
        "data",
        "samples",
        &grid,
        "Sample scenes (RGB) with every positive ground-truth rectangle in green; labels: source · object.".into(),
        sql,
    )
}
