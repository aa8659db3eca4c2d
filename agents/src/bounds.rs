//! The value bounds of the whole crate, in one place.
//!
//! Layer: imports nothing of the crate.

/// Highest system order n a follower may have (fixed-size buffers of the controller and plant).
pub const MAX_ORDER: usize = 8;

/// Most fuzzy rules (membership functions) per basis.
pub const MAX_RULES: usize = 64;

/// Largest |u_j| the plant accepts in a `Control` message.
pub const MAX_ABS_U: f64 = 1e12;
