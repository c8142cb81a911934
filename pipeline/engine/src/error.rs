use std::path::PathBuf;

/// Errors of planning and running a pipeline.
#[derive(Debug, thiserror::Error)]
pub enum EngineError {
    #[error("{path}:{line}:{column}: {message}")]
    Spec {
        path: PathBuf,
        line: usize,
        column: usize,
        message: String,
    },
    #[error("{path}: {message}")]
    File { path: PathBuf, message: String },
    #[error(
        "workspace {workspace} is locked by another grasp run{holder}; wait for it to finish (the lock is released when that process exits)"
    )]
    Locked { workspace: String, holder: String },
    #[error("{0}")]
    Selection(String),
    #[error("stages failed: {}", .0.join(", "))]
    StagesFailed(Vec<String>),
    #[error(transparent)]
    Io(#[from] grasp_io::IoError),
}

/// Errors a stage's `run` returns.
#[derive(Debug, thiserror::Error)]
pub enum StageError {
    #[error("{0}")]
    Message(String),
    #[error(transparent)]
    Io(#[from] grasp_io::IoError),
    #[error(transparent)]
    Other(#[from] Box<dyn std::error::Error + Send + Sync>),
}

impl StageError {
    pub fn msg(message: impl Into<String>) -> StageError {
        StageError::Message(message.into())
    }
}
