//! The logistic FES-torque model of the paper: eq. 1 and its inverse, eq. 2.
//!
//! `tau = a / (1 + exp(-b (pw - d))) + c` with a (N.m), b (1/us), c (N.m), d (us).

/// Parameters of eq. 1, in the order the paper writes them: `[a, b, c, d]`.
pub type Params = [f64; 4];

/// Eq. 1: FES torque (N.m) at pulse width `pw_us`.
#[inline]
pub fn torque(x: &Params, pw_us: f64) -> f64 {
    let [a, b, c, d] = *x;
    a / (1.0 + (-b * (pw_us - d)).exp()) + c
}

/// Why eq. 2 has no answer.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum InverseError {
    #[error("a parameter is not finite")]
    NonFinite,
    #[error("the curve is flat or decreasing (a = {a}, b = {b})")]
    NotIncreasing { a: f64, b: f64 },
    #[error("desired torque {tau_nm} N.m is outside the model's open range ({lo}, {hi}) N.m")]
    OutOfRange { tau_nm: f64, lo: f64, hi: f64 },
}

/// Eq. 2: the pulse width (us) at which eq. 1 gives `tau_des_nm`.
///
/// Only defined strictly inside `(c, a + c)` for an increasing curve (a > 0, b > 0); callers that
/// need a pulse width anyway clamp the torque first (see [`inverse_clamped`]).
pub fn inverse(x: &Params, tau_des_nm: f64) -> Result<f64, InverseError> {
    let [a, b, c, d] = *x;
    if !(x.iter().all(|v| v.is_finite()) && tau_des_nm.is_finite()) {
        return Err(InverseError::NonFinite);
    }
    if a <= 0.0 || b <= 0.0 {
        return Err(InverseError::NotIncreasing { a, b });
    }
    let (lo, hi) = (c, a + c);
    if tau_des_nm <= lo || tau_des_nm >= hi {
        return Err(InverseError::OutOfRange {
            tau_nm: tau_des_nm,
            lo,
            hi,
        });
    }
    let pw = -(a / (tau_des_nm - c) - 1.0).ln() / b + d;
    if pw.is_finite() {
        Ok(pw)
    } else {
        Err(InverseError::NonFinite)
    }
}

/// Eq. 2 with the desired torque first clamped to the fraction `margin` (0..0.5) inside the
/// curve's range, so that the answer stays finite; still fails on non-finite or flat parameters.
pub fn inverse_clamped(x: &Params, tau_des_nm: f64, margin: f64) -> Result<f64, InverseError> {
    let [a, _, c, _] = *x;
    if !(a.is_finite() && c.is_finite() && tau_des_nm.is_finite()) {
        return Err(InverseError::NonFinite);
    }
    let lo = c + margin * a.abs();
    let hi = c + (1.0 - margin) * a.abs();
    inverse(x, tau_des_nm.clamp(lo.min(hi), hi.max(lo)))
}

#[cfg(test)]
mod tests {
    use super::*;

    const X: Params = [3.0, 0.03, -0.1, 220.0];

    #[test]
    fn eq2_inverts_eq1_across_the_range() {
        for pw in (100..=400).step_by(5) {
            let pw = pw as f64;
            let tau = torque(&X, pw);
            let back = inverse(&X, tau).unwrap();
            assert!((back - pw).abs() < 1e-6 * pw, "pw {pw} came back as {back}");
        }
    }

    #[test]
    fn eq1_has_its_documented_shape() {
        assert!(
            (torque(&X, X[3]) - (X[0] / 2.0 + X[2])).abs() < 1e-12,
            "midpoint at d"
        );
        assert!(
            (torque(&X, 1e6) - (X[0] + X[2])).abs() < 1e-9,
            "saturates at a + c"
        );
        assert!(
            (torque(&X, -1e6) - X[2]).abs() < 1e-9,
            "offset c at zero drive"
        );
    }

    #[test]
    fn eq2_refuses_torques_outside_the_open_range() {
        assert!(matches!(
            inverse(&X, X[2]),
            Err(InverseError::OutOfRange { .. })
        ));
        assert!(matches!(
            inverse(&X, X[0] + X[2]),
            Err(InverseError::OutOfRange { .. })
        ));
        assert!(matches!(
            inverse(&X, 10.0),
            Err(InverseError::OutOfRange { .. })
        ));
    }

    #[test]
    fn eq2_refuses_flat_and_non_finite_parameters() {
        assert!(matches!(
            inverse(&[3.0, 0.0, 0.0, 200.0], 1.0),
            Err(InverseError::NotIncreasing { .. })
        ));
        assert!(matches!(
            inverse(&[f64::NAN, 0.03, 0.0, 200.0], 1.0),
            Err(InverseError::NonFinite)
        ));
        assert!(matches!(
            inverse(&X, f64::INFINITY),
            Err(InverseError::NonFinite)
        ));
        // b near 0 gives huge but finite pulse widths; the interlock clamps those.
        let pw = inverse(&[3.0, 1e-12, 0.0, 200.0], 2.9).unwrap();
        assert!(pw.is_finite() && pw > 1e9);
    }

    #[test]
    fn clamped_inverse_stays_inside_the_curve() {
        let pw = inverse_clamped(&X, 100.0, 0.02).unwrap();
        assert!(pw.is_finite());
        assert!(torque(&X, pw) < X[0] + X[2]);
        let pw_lo = inverse_clamped(&X, -5.0, 0.02).unwrap();
        assert!(pw_lo < X[3]);
    }
}
