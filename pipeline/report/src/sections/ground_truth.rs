//! The positive ground-truth rectangles drawn on the image grids (the dataset card's samples,
//! the prediction overlays): `sql/report/positive_grasps.sql` for the grid's scenes.

use std::collections::HashMap;

use grasp_engine::StageError;
use grasp_geom::GraspRect;

use crate::html::ShownSql;
use crate::queries::{POSITIVE_GRASPS, positive_grasps_sql};
use crate::report::{Report, shown_as_run};

/// The positive rectangles of `scenes` by scene id, and the query that read them (none when
/// the inputs have no grasps or there are no scenes).
pub(crate) async fn positive_rects(
    r: &Report,
    scenes: &[String],
) -> Result<(Option<ShownSql>, HashMap<String, Vec<GraspRect>>), StageError> {
    let mut gt: HashMap<String, Vec<GraspRect>> = HashMap::new();
    if !r.has(&POSITIVE_GRASPS) || scenes.is_empty() {
        return Ok((None, gt));
    }
    let sql = positive_grasps_sql(scenes);
    let f = r.query(&sql).await?;
    let (id, x, y, w, j, t) = (
        f.str("scene_id"),
        f.f64("x_px"),
        f.f64("y_px"),
        f.f64("width_px"),
        f.f64("jaw_px"),
        f.f64("theta_rad"),
    );
    for i in 0..f.len() {
        gt.entry(id[i].clone()).or_default().push(GraspRect {
            x_px: x[i].unwrap_or_default(),
            y_px: y[i].unwrap_or_default(),
            width_px: w[i].unwrap_or_default(),
            jaw_px: j[i].unwrap_or_default(),
            theta_rad: t[i].unwrap_or_default(),
        });
    }
    Ok((Some(shown_as_run(&POSITIVE_GRASPS, &sql)), gt))
}
