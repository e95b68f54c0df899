//! Input files at the edge of the program: semantic maps as JSON (this
//! module is the only one that knows file formats). Errors name the file and
//! the field.

pub mod map;

use std::path::PathBuf;

/// Errors reading input files.
#[derive(Debug, thiserror::Error)]
pub enum InputError {
    #[error("{path}: cannot read: {source}")]
    Read { path: PathBuf, source: std::io::Error },
    #[error("{path}: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("{path}: {field}: {source}")]
    Invalid { path: PathBuf, field: String, source: crate::model::ModelError },
}
