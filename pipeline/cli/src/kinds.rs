//! The stage kinds the `grasp` binary offers.

use grasp_engine::Registry;

/// Every user-facing stage kind.
pub fn registry() -> Registry {
    let mut r = Registry::new();
    r.register(grasp_ingest::stage::IngestStage)
        .register(grasp_ingest::stage::SplitStage)
        .register(grasp_augment::Augment)
        .register(grasp_sim::stage::ObjectsStage)
        .register(grasp_sim::stage::SimulateStage)
        .register(grasp_trials::LabelStage)
        .register(grasp_trials::ExecuteStage)
        .register(grasp_train::Train)
        .register(grasp_train::PredictStage)
        .register(grasp_search::Search)
        .register(grasp_eval::EvaluateStage)
        .register(grasp_report::ReportStage);
    r
}
