//! The page's sections, one module per job; [`crate::stage`] calls them in page order: data
//! ([`dataset`], with [`samples`]), training ([`learning_curves`]), evaluation ([`evaluation`]:
//! [`accuracy`], [`violins`], [`breakdowns`], [`overlays`]), closed loop ([`closed_loop`]) and
//! search ([`search`]). [`ground_truth`] reads the positive rectangles the image grids draw.

pub(crate) mod accuracy;
pub(crate) mod breakdowns;
pub(crate) mod closed_loop;
pub(crate) mod dataset;
pub(crate) mod ground_truth;
pub(crate) mod learning_curves;
pub(crate) mod overlays;
pub(crate) mod samples;
pub(crate) mod search;
pub(crate) mod violins;

use std::collections::BTreeSet;

use grasp_engine::StageError;

use crate::html::{Block, Section};
use crate::queries::OVERLAYS;
use crate::report::Report;

/// The `evaluation` section: present when the inputs have matches. Heatmaps, violins,
/// breakdown tables and, with predictions and scenes, the prediction overlays.
pub(crate) async fn evaluation(r: &mut Report) -> Result<Section, StageError> {
    let mut blocks = accuracy::heatmaps(r).await?;
    blocks.extend(violins::violins(r).await?);
    blocks.extend(breakdowns::tables(r).await?);
    if r.has(&OVERLAYS) && r.params.overlays > 0 {
        blocks.push(Block::Heading("Predictions over the images".into()));
        blocks.extend(overlays::grids(r).await?);
    }
    Ok(Section {
        id: "evaluation",
        title: "Evaluation",
        intro: "Rectangle-metric evaluation from the matches table (evaluate stage): each top-1 prediction against every positive ground-truth rectangle of its scene. Accuracy is over the images whose scene has at least one positive ground-truth grasp; the others are counted apart (n_no_positive), never as wrong: the trainer's validation accuracy follows the same rule. Physical success in the simulator is the closed-loop section.".into(),
        blocks,
    })
}

/// The `evaluation` section when the inputs have predictions but no matches: what to add.
pub(crate) fn evaluation_without_matches() -> Section {
    Section {
        id: "evaluation",
        title: "Evaluation",
        intro: String::new(),
        blocks: vec![Block::Note(
            "The inputs have predictions but no matches table: add an evaluate stage (kind: evaluate) and make it an input of this report.".into(),
        )],
    }
}

/// The only section when no other is present: which tables the inputs have.
pub(crate) fn nothing(tables: &BTreeSet<String>) -> Section {
    Section {
        id: "empty",
        title: "Nothing to report",
        intro: String::new(),
        blocks: vec![Block::Note(format!(
            "None of the inputs has a scenes, metrics or matches table (found: {}).",
            tables.iter().cloned().collect::<Vec<_>>().join(", ")
        ))],
    }
}
