//! Input files at the edge of the program: semantic maps as JSON, MCAP
//! recordings and the ROS 2 messages in them (this module is the only one
//! that knows file formats). Errors name the file, the topic and the field.

pub mod cdr_reader;
pub mod channels;
pub mod config;
pub mod decode;
pub mod faults;
pub mod json;
pub mod map;
pub mod mcap_file;
pub mod realism;
pub mod recording;
pub mod reorder;
pub mod ros2;
pub mod setup;

use std::path::PathBuf;

/// Errors reading input files.
#[derive(Debug, thiserror::Error)]
pub enum InputError {
    #[error("{path}: cannot read: {source}")]
    Read { path: PathBuf, source: std::io::Error },
    #[error("{path}: cannot write: {source}")]
    Write { path: PathBuf, source: std::io::Error },
    #[error("{path}: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("{path}: {field}: {source}")]
    Invalid { path: PathBuf, field: String, source: crate::model::ModelError },
    #[error("{path}: {message}")]
    Mcap { path: PathBuf, message: String },
    #[error("{path}: topic {topic}: message at log time {log_time_ns} ns: {message}")]
    Decode { path: PathBuf, topic: String, log_time_ns: u64, message: String },
}
