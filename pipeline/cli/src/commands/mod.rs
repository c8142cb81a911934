pub mod bench;
pub mod inspect;
pub mod predict;
pub mod run;
pub mod schema;
pub mod sql;
