//! Why a [`crate::Controller`] cannot be built.

/// A robot configuration value the controller cannot work with. The controller configuration
/// is valid by construction; [`RobotConfig`](momac_types::config::RobotConfig) is still a plain
/// struct, so what the control laws depend on in it is checked here, so that a hand-built one
/// (tests, tools) cannot produce a NaN or a panic at run time.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ControlError {
    /// A number outside the range the laws need.
    #[error("control(config): {key} = {value} is invalid, it must be {requirement}")]
    OutOfRange {
        /// The configuration key, as `file.section.field`.
        key: &'static str,
        /// The offending value.
        value: f64,
        /// What it must be.
        requirement: &'static str,
    },
}

/// Checks `value` with `ok`, naming `key` and `requirement` on failure.
pub(crate) fn check(
    key: &'static str,
    value: f64,
    requirement: &'static str,
    ok: impl FnOnce(f64) -> bool,
) -> Result<(), ControlError> {
    if value.is_finite() && ok(value) {
        Ok(())
    } else {
        Err(ControlError::OutOfRange {
            key,
            value,
            requirement,
        })
    }
}
