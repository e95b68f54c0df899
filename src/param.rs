//! A parameter outside its valid range, as one error type shared by the
//! parameter structs that validate themselves (`motion`, `sim`): the field's
//! full name, its value and what it must be.

/// `field = value: expected ...`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field} = {value}: expected {expected}")]
pub struct ParamError {
    /// The field as the configuration names it (`motion.wheel_radius_m`, `sim.imu_hz`).
    pub field: String,
    pub value: f64,
    pub expected: &'static str,
}

impl ParamError {
    /// `Ok` when `ok`, else the error for `field` = `value`.
    pub fn check(ok: bool, field: impl Into<String>, value: f64, expected: &'static str) -> Result<(), ParamError> {
        if ok { Ok(()) } else { Err(ParamError { field: field.into(), value, expected }) }
    }
}
