//! What every estimator accepts: a sample whose pulse width and measured torque are both finite.
//!
//! One non-finite input would stay in an estimator for good: a NaN torque makes every particle's
//! log weight NaN (the product density) or is clamped to the same floor for all (the mixture),
//! which silently resets the weights; a NaN pulse width makes every particle's torque estimate h
//! NaN, and eq. 5 carries it forward forever. So each estimator skips such a sample whole (no
//! random draw, no state change: the estimates after it are those of a run without it) and counts
//! it; the live estimator reports the count in its `Status` (`skipped_inputs`).

/// True if a sample with pulse width `pw_us` (us) and measured torque `z_nm` (N.m) may update an
/// estimator.
#[inline]
pub fn usable(pw_us: f64, z_nm: f64) -> bool {
    pw_us.is_finite() && z_nm.is_finite()
}
