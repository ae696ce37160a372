//! `exp` without branches or calls, so that a loop over particles that uses it vectorises.
//!
//! The libm `exp` is a call per element (about 60 instructions each, twice per particle per step
//! in the filter); this one is straight-line arithmetic the compiler can run on several particles
//! at once. Method: `exp(x) = 2^n exp(r)` with `n = round(x / ln 2)` and `|r| <= ln 2 / 2`
//! (Cody-Waite reduction with ln 2 split in two so that `n ln 2` is exact), `exp(r)` by its [6/6]
//! Padé approximant `P(r) / P(-r)` (truncation error below 2e-19 there), and `2^n` built from its
//! bits. Relative error a few ulp (the test bounds it against libm).
//!
//! The argument is clamped to [-700, 700] so that `2^n` stays a normal number: `exp(-700)` is
//! 1e-304, which is as good as zero for a weight or a logistic term next to 1, and nothing in the
//! filter comes near `exp(700)`. NaN stays NaN.

/// ln 2, high part: 32 significant bits, so `n * LN2_HI` is exact for |n| < 2^21.
const LN2_HI: f64 = 0.693_147_180_369_123_8;
/// ln 2 - LN2_HI.
const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;
/// Adding then subtracting 1.5 * 2^52 rounds to the nearest integer (for |v| < 2^51), and leaves
/// that integer in the low bits of the sum.
const ROUND: f64 = 6_755_399_441_055_744.0;

/// Coefficients of the [6/6] Padé approximant of exp, `P(r) = sum P_k r^k` with
/// `P_k = (12 - k)! 6! / (12! k! (6 - k)!)`, all divided by `P_6 = 1/665280` (numerator and
/// denominator alike, so the quotient is unchanged and `P_6 r^6` costs no multiply).
const Q0: f64 = 665_280.0;
const Q1: f64 = 332_640.0;
const Q2: f64 = 75_600.0;
const Q3: f64 = 10_080.0;
const Q4: f64 = 840.0;
const Q5: f64 = 42.0;

/// e^x, within a few ulp of the exact value for x in [-700, 700]; `exp(-700)` below, `exp(700)`
/// above.
#[inline(always)]
pub fn exp(x: f64) -> f64 {
    let x = x.clamp(-700.0, 700.0);
    let t = x * std::f64::consts::LOG2_E + ROUND;
    let n = t - ROUND;
    let r = (x - n * LN2_HI) - n * LN2_LO;
    let s = r * r;
    let even = ((s + Q4) * s + Q2) * s + Q0;
    let odd = ((Q5 * s + Q3) * s + Q1) * r;
    let e_r = (even + odd) / (even - odd);
    // n is in [-1010, 1010]: 2^n is normal. Its integer value sits in the low bits of t.
    let n_int = t.to_bits().wrapping_sub(ROUND.to_bits()) as i64;
    let two_n = f64::from_bits(((n_int + 1023) as u64) << 52);
    e_r * two_n
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn within_a_few_ulp_of_libm_over_the_whole_range() {
        let mut worst: f64 = 0.0;
        let mut x = -700.0;
        while x <= 700.0 {
            let (got, want) = (exp(x), x.exp());
            worst = worst.max(((got - want) / want).abs());
            x += 0.000_731;
        }
        // Also around 0, where the filter's arguments mostly are.
        for k in -100_000..=100_000 {
            let x = k as f64 * 1e-5;
            let (got, want) = (exp(x), x.exp());
            worst = worst.max(((got - want) / want).abs());
        }
        assert!(worst < 1e-15, "worst relative error {worst:e}");
    }

    #[test]
    fn clamps_far_arguments_and_keeps_nan() {
        assert_eq!(exp(-1e6), exp(-700.0));
        assert!(exp(-1e6) > 0.0 && exp(-1e6) < 1e-300);
        assert_eq!(exp(f64::NEG_INFINITY), exp(-700.0));
        assert_eq!(exp(1e6), exp(700.0));
        assert!(exp(f64::NAN).is_nan());
        assert_eq!(exp(0.0), 1.0);
    }
}
