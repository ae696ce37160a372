//! The encoders' analog noise: normal draws from one seeded PCG stream, computed with libm.
//!
//! `rand_distr`'s `Normal` builds without std, but its ziggurat evaluates `exp` and `ln` through
//! `num-traits`, which uses std's maths as soon as anything in the build enables `num-traits/std`
//! (on the host, `hdrhistogram` does) and libm otherwise (on the board): the same seed could then
//! give different noise on the PC and on the board. So the draw is written here, as Box-Muller,
//! with libm's `ln`, `sqrt`, `sin` and `cos` on every target.
//!
//! Stream guarantees (what a seed fixes):
//! - The generator is `Pcg64Mcg::seed_from_u64(seed)`.
//! - Draws come in pairs, and a pair takes exactly two `u64`s of the stream, `x1` then `x2`:
//!   `u1 = ((x1 >> 11) + 1) / 2^53` in (0, 1] (never 0, so `ln` is finite), `u2 = (x2 >> 11) / 2^53`
//!   in [0, 1), `r = sqrt(-2 ln u1)`, `phi = 2 pi u2`; the first draw of the pair is `r cos phi`,
//!   the second `r sin phi`. Every draw is then `sd *` that.
//! - Draw n of a session is therefore a function of the seed and n alone, the same on every
//!   target: no rejection loop, so the stream never skips.
//!
//! The largest value a draw can reach is `sqrt(-2 ln 2^-53) = 8.57` standard deviations.

use core::f64::consts::TAU;

use rand_pcg::Pcg64Mcg;
use rand_pcg::rand_core::{Rng, SeedableRng};

/// 2^-53: turns the top 53 bits of a `u64` into a double in [0, 1) exactly.
const UNIT: f64 = 1.0 / (1u64 << 53) as f64;

/// Normal noise of zero mean and a fixed standard deviation, from its own seeded generator.
#[derive(Debug, Clone)]
pub struct Gaussian {
    rng: Pcg64Mcg,
    sd: f64,
    /// The second draw of the last pair, not yet used.
    spare: Option<f64>,
}

impl Gaussian {
    /// Noise of standard deviation `sd` (any unit) from the stream of `seed`.
    pub fn new(sd: f64, seed: u64) -> Self {
        Self {
            rng: Pcg64Mcg::seed_from_u64(seed),
            sd,
            spare: None,
        }
    }

    /// The next draw.
    pub fn sample(&mut self) -> f64 {
        let z = match self.spare.take() {
            Some(z) => z,
            None => {
                let (first, second) = self.standard_pair();
                self.spare = Some(second);
                first
            }
        };
        self.sd * z
    }

    /// Two independent standard normal draws (Box-Muller).
    fn standard_pair(&mut self) -> (f64, f64) {
        let u1 = ((self.rng.next_u64() >> 11) + 1) as f64 * UNIT;
        let u2 = (self.rng.next_u64() >> 11) as f64 * UNIT;
        let r = libm::sqrt(-2.0 * libm::log(u1));
        let phi = TAU * u2;
        (r * libm::cos(phi), r * libm::sin(phi))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Mean, standard deviation, and the fraction beyond 1, 2 and 3 sd of `n` draws.
    fn moments(seed: u64, n: usize) -> (f64, f64, [f64; 3]) {
        let mut g = Gaussian::new(1.0, seed);
        let (mut sum, mut sq, mut beyond) = (0.0, 0.0, [0usize; 3]);
        for _ in 0..n {
            let z = g.sample();
            sum += z;
            sq += z * z;
            for (k, count) in beyond.iter_mut().enumerate() {
                if z.abs() > (k + 1) as f64 {
                    *count += 1;
                }
            }
        }
        let mean = sum / n as f64;
        let sd = libm::sqrt(sq / n as f64 - mean * mean);
        (mean, sd, beyond.map(|c| c as f64 / n as f64))
    }

    #[test]
    fn draws_are_standard_normal() {
        let n = 200_000;
        let (mean, sd, beyond) = moments(11, n);
        // Standard errors at n = 2e5: mean 0.0022, sd 0.0016; the tails within 5 of theirs.
        assert!(mean.abs() < 0.01, "mean {mean}");
        assert!((sd - 1.0).abs() < 0.01, "sd {sd}");
        for (got, normal) in beyond.iter().zip([0.3173, 0.0455, 0.0027]) {
            let se = libm::sqrt(normal * (1.0 - normal) / n as f64);
            assert!((got - normal).abs() < 5.0 * se, "tail {got} vs {normal}");
        }
    }

    #[test]
    fn the_pair_is_uncorrelated() {
        let mut g = Gaussian::new(1.0, 5);
        let n = 100_000;
        let mut cross = 0.0;
        for _ in 0..n {
            cross += g.sample() * g.sample();
        }
        let r = cross / n as f64;
        assert!(r.abs() < 0.015, "correlation {r}");
    }

    #[test]
    fn the_stream_is_fixed_by_the_seed_and_scaled_by_the_sd() {
        let mut a = Gaussian::new(1.0, 3);
        let mut b = Gaussian::new(0.5, 3);
        let mut c = Gaussian::new(1.0, 4);
        let mut differs = false;
        for _ in 0..101 {
            let (x, y, z) = (a.sample(), b.sample(), c.sample());
            assert_eq!((0.5 * x).to_bits(), y.to_bits());
            differs |= x != z;
        }
        assert!(differs);
    }

    #[test]
    fn a_pair_takes_exactly_two_words_of_the_stream() {
        // Two draws, then the generator must be where two next_u64 calls leave a fresh one.
        let mut g = Gaussian::new(1.0, 9);
        g.sample();
        g.sample();
        let mut fresh = Pcg64Mcg::seed_from_u64(9);
        fresh.next_u64();
        fresh.next_u64();
        assert_eq!(g.rng.next_u64(), fresh.next_u64());
    }
}
