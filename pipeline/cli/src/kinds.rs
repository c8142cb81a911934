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

#[cfg(test)]
mod tests {
    use super::*;

    /// Every table a query file names (the figures' and the report's own) is a registered
    /// table, and every registered table is written by some kind (`runs`: by the engine).
    #[test]
    fn every_name_read_is_registered() {
        let reg = registry();
        for q in grasp_eval::queries::ALL
            .iter()
            .chain(grasp_report::queries::ALL.iter())
        {
            for t in q.tables {
                assert!(reg.table(t).is_some(), "{}: `{t}` is not a table", q.file);
            }
        }
        let written: Vec<&str> = reg
            .kinds()
            .flat_map(|k| k.writes().iter().map(grasp_engine::Output::name))
            .collect();
        for table in reg.tables() {
            assert!(
                written.contains(&table.name) || table.name == grasp_schema::RUNS.name,
                "no kind writes `{}`",
                table.name
            );
        }
    }
}
