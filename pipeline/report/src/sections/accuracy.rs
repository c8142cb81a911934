//! Accuracy over the threshold grid (in section `evaluation`): one heatmap per group of
//! `sql/heatmap.sql`, the standard cell outlined.

use std::collections::BTreeMap;

use grasp_engine::StageError;
use grasp_eval::queries::{self, STANDARD_CELL, T_ANG, T_IOU};

use crate::frame::Group;
use crate::html::Block;
use crate::plot::Heatmap;
use crate::report::{Report, shown};

/// The heatmaps' blocks, a heading first.
pub(crate) async fn heatmaps(r: &mut Report) -> Result<Vec<Block>, StageError> {
    let mut blocks = Vec::new();
    let f = r.query(queries::HEATMAP.sql).await?;
    let groups = Group::of_rows(&f);
    let (ti, ta, acc, n_img, n_none) = (
        f.f64("t_iou"),
        f.i64("t_ang"),
        f.f64("accuracy"),
        f.i64("n_images"),
        f.i64("n_no_positive"),
    );
    let mut by_group: BTreeMap<Group, Vec<usize>> = BTreeMap::new();
    for (i, g) in groups.iter().enumerate() {
        by_group.entry(g.clone()).or_default().push(i);
    }
    let index = |t: f64| T_IOU.iter().position(|v| (v - t).abs() < 1e-9);
    let std_cell = (
        index(STANDARD_CELL.0).expect("standard IoU in grid"),
        T_ANG
            .iter()
            .position(|a| *a == STANDARD_CELL.1)
            .expect("standard angle in grid"),
    );
    blocks.push(Block::Heading("Accuracy over the threshold grid".into()));
    for (g, rows) in &by_group {
        let mut grid = vec![vec![None; T_ANG.len()]; T_IOU.len()];
        let (mut n, mut none) = (0, 0);
        for &i in rows {
            if let (Some(a), Some(b)) = (
                ti[i].and_then(index),
                ta[i].and_then(|t| T_ANG.iter().position(|v| *v == t)),
            ) {
                grid[a][b] = acc[i];
            }
            n = n_img[i].unwrap_or_default();
            none = n_none[i].unwrap_or_default();
        }
        let standard = grid[std_cell.0][std_cell.1]
            .map_or_else(|| "none".to_owned(), |a| format!("{:.1}%", a * 100.0));
        let fig = Heatmap {
            title: format!("Accuracy · {}", g.label()),
            subtitle: format!(
                "{n} images with a positive label{} · outlined: the standard cell IoU > 0.25, Δθ < 30° = {standard}",
                if none > 0 {
                    format!(" ({none} without: excluded)")
                } else {
                    String::new()
                }
            ),
            t_iou: T_IOU.to_vec(),
            t_ang: T_ANG.to_vec(),
            accuracy: grid,
            highlight: Some(std_cell),
        };
        let title = fig.title.clone();
        blocks.push(r.chart(
            "evaluation",
            "heatmap",
            &fig,
            &title,
            format!("Share of the {n} images with at least one positive ground-truth grasp whose top-1 prediction matches one with IoU > t_iou and angle difference < t_ang. {none} predicted images whose scene has no positive label are left out: accuracy is over labelled scenes only, as the trainer computes it (schemas/README.md)."),
            vec![shown(&queries::HEATMAP)],
        )?);
    }
    Ok(blocks)
}
