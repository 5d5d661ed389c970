//! Errors of the simulator's setters.

/// A value the simulator refuses: it would turn the state into NaN or infinity.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    /// A control component is NaN or infinite.
    #[error(
        "the control (steering {steering}, acceleration {acceleration}) must be finite numbers"
    )]
    NonFiniteControl {
        /// Steering given, radians.
        steering: f64,
        /// Acceleration given, m/s².
        acceleration: f64,
    },
}

impl SimError {
    /// Whether the caller's input caused the error (all of these are refused inputs).
    pub fn is_user_error(&self) -> bool {
        match self {
            SimError::NonFiniteControl { .. } => true,
        }
    }
}
