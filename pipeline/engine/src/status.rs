//! `grasp status`: each stage fresh, stale (and why) or missing.

use crate::{EngineError, Plan};

/// The state of one stage's committed output.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum StageStatus {
    Fresh,
    Stale(String),
    Missing,
}

/// The status of every stage, in plan order.
pub fn status(plan: &Plan) -> Result<Vec<(String, String, StageStatus)>, EngineError> {
    let mut out = Vec::new();
    for stage in &plan.stages {
        let s = if plan.workspace.read_manifest(&stage.output)?.is_none() {
            StageStatus::Missing
        } else {
            match crate::staleness::staleness(plan, stage)? {
                None => StageStatus::Fresh,
                Some(why) => StageStatus::Stale(why),
            }
        };
        out.push((stage.name.clone(), stage.kind.kind().to_owned(), s));
    }
    Ok(out)
}
