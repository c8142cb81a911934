//! Accuracy breakdowns (in section `evaluation`): by source, object and simulated environment
//! (`sql/breakdowns.sql`) and by split scheme and fold (`sql/breakdown_splits.sql`).

use grasp_engine::StageError;
use grasp_eval::queries;

use crate::html::{self, Block};
use crate::report::{Report, shown};

/// The breakdown tables, each when its tables are among the inputs.
pub(crate) async fn tables(r: &Report) -> Result<Vec<Block>, StageError> {
    let mut blocks = Vec::new();
    if r.has(&queries::BREAKDOWNS) {
        let f = r.query(queries::BREAKDOWNS.sql).await?;
        blocks.push(Block::Heading("Breakdowns".into()));
        blocks.push(Block::Table {
            caption:
                "Accuracy (IoU > 0.25, Δθ < 30°) by source, object and simulated environment, over the images with a positive label (n_images); n_no_positive: predicted images whose scene has none, left out"
                    .into(),
            html: html::table(&f, r.params.table_rows),
            sql: vec![shown(&queries::BREAKDOWNS)],
        });
    }
    if r.has(&queries::BREAKDOWN_SPLITS) {
        let f = r.query(queries::BREAKDOWN_SPLITS.sql).await?;
        blocks.push(Block::Table {
            caption: "Accuracy by split scheme and fold (images with a positive label; n_no_positive left out)".into(),
            html: html::table(&f, r.params.table_rows),
            sql: vec![shown(&queries::BREAKDOWN_SPLITS)],
        });
    }
    Ok(blocks)
}
