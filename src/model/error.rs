//! Errors of the observation model: invalid parameters and invalid detections,
//! each naming the offending field and value.

/// Everything that can be wrong with model parameters, classes, landmarks or
/// detections handed to the model.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ModelError {
    #[error("parameter `{name}` = {value} is invalid: expected {expected}")]
    InvalidParameter { name: &'static str, value: f64, expected: &'static str },
    #[error("the class list is empty")]
    NoClasses,
    #[error("class name {0:?} appears twice in the class list")]
    DuplicateClass(String),
    #[error("unknown class {name:?} (known classes: {known:?})")]
    UnknownClass { name: String, known: Vec<String> },
    #[error("class index {index} out of range for {classes} classes")]
    ClassIndex { index: usize, classes: usize },
    #[error("confusion matrix is {rows}x{cols} but there are {classes} classes (expected {classes}x{classes})")]
    ConfusionShape { rows: usize, cols: usize, classes: usize },
    #[error("confusion matrix entry ({detected}, {truth}) = {value} is not a probability in [0, 1]")]
    ConfusionEntry { detected: String, truth: String, value: f64 },
    #[error(
        "confusion matrix column for true class {truth:?} sums to {sum}, expected 1 (columns are p(detected | true))"
    )]
    ConfusionColumn { truth: String, sum: f64 },
    #[error("score model: {0}")]
    ScoreModel(String),
    #[error("free-space polygon #{index}: {reason}")]
    InvalidFreeSpace { index: usize, reason: String },
    #[error("landmark #{index} (id {id}): {reason}")]
    InvalidLandmark { index: usize, id: u32, reason: String },
    #[error("detection #{index}: `{field}` = {value} {reason}")]
    InvalidDetection { index: usize, field: &'static str, value: f64, reason: String },
    /// Detections cannot be drawn from this score model.
    #[error("{0}")]
    CannotSample(String),
    #[error("pose ({x}, {y}, {theta}) is not finite")]
    InvalidPose { x: f64, y: f64, theta: f64 },
}
