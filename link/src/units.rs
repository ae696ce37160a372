//! Conversions between the host's floating-point units and the integers on the wire.
//!
//! To the wire: rounded to the nearest step (half away from zero), saturated to the field's
//! range, and `None` for NaN or infinity, because what a non-finite command means (stop? hold?)
//! is the host's decision and must not be made by a cast. `f64 as int` already saturates, but
//! it maps NaN to 0, which is exactly the silent choice refused here.
//!
//! No `f64::round` (it is not in `core`): rounding is done by hand, which `as` makes exact.

/// Pulse width, us, to the wire's 0.1 us steps, saturated to `0..=u16::MAX` (6553.5 us).
/// Negative widths saturate to 0.
pub fn pw_us_to_x10(pw_us: f64) -> Option<u16> {
    if !pw_us.is_finite() {
        return None;
    }
    let steps = pw_us * 10.0;
    if steps <= 0.0 {
        return Some(0);
    }
    // `as` truncates toward zero and saturates at u16::MAX.
    Some((steps + 0.5) as u16)
}

/// The wire's 0.1 us steps to a pulse width in us.
pub fn pw_x10_to_us(pw_x10us: u16) -> f64 {
    f64::from(pw_x10us) / 10.0
}

/// Torque, N.m, to the wire's mN.m, saturated to the range of `i32` (about +-2.1 MN.m).
pub fn nm_to_mnm(nm: f64) -> Option<i32> {
    if !nm.is_finite() {
        return None;
    }
    let mnm = nm * 1000.0;
    // Half away from zero; `as` truncates toward zero and saturates.
    Some(if mnm >= 0.0 {
        (mnm + 0.5) as i32
    } else {
        (mnm - 0.5) as i32
    })
}

/// The wire's mN.m to N.m.
pub fn mnm_to_nm(mnm: i32) -> f64 {
    f64::from(mnm) / 1000.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pulse_width_rounds_to_the_nearest_tenth() {
        assert_eq!(pw_us_to_x10(0.0), Some(0));
        assert_eq!(pw_us_to_x10(150.0), Some(1500));
        assert_eq!(pw_us_to_x10(150.04), Some(1500));
        assert_eq!(pw_us_to_x10(150.06), Some(1501));
        assert_eq!(pw_x10_to_us(1501), 150.1);
    }

    #[test]
    fn pulse_width_saturates() {
        assert_eq!(pw_us_to_x10(-3.0), Some(0));
        assert_eq!(pw_us_to_x10(-0.0), Some(0));
        assert_eq!(pw_us_to_x10(6553.5), Some(u16::MAX));
        assert_eq!(pw_us_to_x10(1.0e9), Some(u16::MAX));
    }

    #[test]
    fn torque_rounds_half_away_from_zero_and_saturates() {
        assert_eq!(nm_to_mnm(1.2345), Some(1235));
        assert_eq!(nm_to_mnm(-1.2345), Some(-1235));
        assert_eq!(nm_to_mnm(-0.0004), Some(0));
        assert_eq!(nm_to_mnm(1.0e12), Some(i32::MAX));
        assert_eq!(nm_to_mnm(-1.0e12), Some(i32::MIN));
        assert_eq!(mnm_to_nm(-250), -0.25);
    }

    #[test]
    fn non_finite_values_are_refused() {
        for v in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            assert_eq!(pw_us_to_x10(v), None);
            assert_eq!(nm_to_mnm(v), None);
        }
    }
}
