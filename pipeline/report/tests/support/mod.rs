//! What the report's integration tests share.

/// The tables a report's session registers in these tests: the core tables and evaluate's
/// `matches`.
pub fn tables() -> Vec<grasp_schema::TableDef> {
    grasp_schema::Table::ALL
        .into_iter()
        .map(grasp_schema::Table::def)
        .chain([grasp_eval::MATCHES])
        .collect()
}
