//! The orientation error per IoU threshold (in section `evaluation`): one violin plot with share
//! bars per group (`sql/violin.sql`, `sql/violin_density.sql`).

use std::collections::{BTreeMap, HashMap};

use grasp_engine::StageError;
use grasp_eval::queries;

use crate::frame::Group;
use crate::html::Block;
use crate::plot::{Violin, ViolinColumn};
use crate::report::{Report, shown};

/// The violins' blocks, a heading first.
pub(crate) async fn violins(r: &mut Report) -> Result<Vec<Block>, StageError> {
    let mut blocks = Vec::new();
    let stats = r.query(queries::VIOLIN.sql).await?;
    let dens = r.query(queries::VIOLIN_DENSITY.sql).await?;
    let mut density: HashMap<(Group, i64), Vec<(f64, f64)>> = HashMap::new();
    {
        let (g, t, a, d) = (
            Group::of_rows(&dens),
            dens.f64("t_iou"),
            dens.f64("angle_deg"),
            dens.f64("density"),
        );
        for i in 0..dens.len() {
            let key = (
                g[i].clone(),
                (t[i].unwrap_or_default() * 100.0).round() as i64,
            );
            density
                .entry(key)
                .or_default()
                .push((a[i].unwrap_or_default(), d[i].unwrap_or_default()));
        }
    }
    let bw: HashMap<(Group, i64), f64> = {
        let (g, t, h) = (
            Group::of_rows(&dens),
            dens.f64("t_iou"),
            dens.f64("bandwidth_deg"),
        );
        (0..dens.len())
            .map(|i| {
                (
                    (
                        g[i].clone(),
                        (t[i].unwrap_or_default() * 100.0).round() as i64,
                    ),
                    h[i].unwrap_or(1.0),
                )
            })
            .collect()
    };
    let sg = Group::of_rows(&stats);
    let mut columns: BTreeMap<Group, Vec<ViolinColumn>> = BTreeMap::new();
    let (t, nm, share, q1, med, q3, wl, wh, mn, mx, n_images) = (
        stats.f64("t_iou"),
        stats.i64("n_meeting"),
        stats.f64("share"),
        stats.f64("q1"),
        stats.f64("median"),
        stats.f64("q3"),
        stats.f64("whisker_low"),
        stats.f64("whisker_high"),
        stats.f64("min_err"),
        stats.f64("max_err"),
        stats.i64("n_images"),
    );
    let mut images: BTreeMap<Group, i64> = BTreeMap::new();
    for i in 0..stats.len() {
        let key = (
            sg[i].clone(),
            (t[i].unwrap_or_default() * 100.0).round() as i64,
        );
        images.insert(sg[i].clone(), n_images[i].unwrap_or_default());
        columns
            .entry(sg[i].clone())
            .or_default()
            .push(ViolinColumn {
                t_iou: t[i].unwrap_or_default(),
                n_meeting: nm[i].unwrap_or_default(),
                share: share[i].unwrap_or_default(),
                q1: q1[i],
                median: med[i],
                q3: q3[i],
                whisker_low: wl[i],
                whisker_high: wh[i],
                min_err: mn[i],
                max_err: mx[i],
                bandwidth_deg: bw.get(&key).copied(),
                density: density.remove(&key).unwrap_or_default(),
            });
    }
    blocks.push(Block::Heading("Orientation error per IoU threshold".into()));
    for (g, cols) in columns {
        let fig = Violin {
            title: format!("Orientation error · {}", g.label()),
            subtitle: format!(
                "{} images with a positive label · per threshold, the images whose prediction has IoU > threshold with some ground truth: the smallest angle difference among those",
                images.get(&g).copied().unwrap_or_default()
            ),
            columns: cols,
        };
        let title = fig.title.clone();
        blocks.push(r.chart(
            "evaluation",
            "violin",
            &fig,
            &title,
            "Violins: kernel density of the orientation error; black bar Q1–Q3, white dot median, thin line the whiskers. Bars: share of images meeting each IoU threshold.".into(),
            vec![shown(&queries::VIOLIN), shown(&queries::VIOLIN_DENSITY)],
        )?);
    }
    Ok(blocks)
}
