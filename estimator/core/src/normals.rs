//! Standard normal variates in batches, by the ziggurat method (Marsaglia & Tsang 2000), from a
//! seeded PCG generator.
//!
//! Why not `rand_distr::StandardNormal` (a ziggurat too): it spends one 64-bit output on each
//! variate, and the particle filter needs five variates per particle per step, which made them
//! the largest part of its cost. Here one 64-bit output gives two variates, and a whole batch is
//! drawn in one tight loop.
//!
//! Each variate takes 32 bits: the low 10 choose one of 1024 layers of equal area, the high 22
//! the signed position in it. Layer and position come from different bits, so they are
//! independent (the original ziggurat reused the layer bits in the position, a correlation Doornik
//! 2005 pointed out). The distribution is exact but for the 22-bit grid of the position within a
//! layer (steps of `x_i / 2^21`, at most 2.1e-6 standard deviations): a point of a layer that is
//! not wholly under the density goes through the exact rejection test with a fresh uniform, and
//! the tail beyond R through Marsaglia's exact tail method (1964); both are rare (0.43% of draws)
//! and take fresh 64-bit outputs from the same generator, so a batch is still a fixed function
//! of the generator's state: same seed, same variates, bit for bit.

use std::sync::LazyLock;

use rand::Rng;
use rand_pcg::Pcg64Mcg;

use crate::fast_exp;
use crate::pf_kernel::Code;

/// Layers of the ziggurat: 1024, chosen by the low 10 bits of a candidate. With 256 layers 1.5%
/// of candidates need the exact test (about 140 instructions each); with 1024, 0.43%.
pub(crate) const LAYERS: usize = 1024;
pub(crate) const LAYER_BITS: u32 = 10;
/// Where the tail starts, for 1024 layers: the R for which the recurrence of [`TABLES`] closes
/// at x = 0 (solved by bisection, as Marsaglia & Tsang 2000 did for 128 and 256 layers).
const R: f64 = 4.038_849_846_109_505;
/// Area of each layer of the unnormalised density `exp(-x^2/2)`: `R f(R)` plus the tail beyond
/// R, `sqrt(pi/2) erfc(R / sqrt 2)` (the test checks it).
const V: f64 = 1.226_324_646_353_085_2e-3;
/// The position is a signed 22-bit integer j; `(j + 0.5) / 2^21` lies in (-1, 1), symmetric.
const POSITION_SCALE: f64 = 1.0 / (1u64 << (31 - LAYER_BITS)) as f64;

/// The unnormalised density (with the branch-free exp: it is in the rejection test, and the
/// tables only need it once).
#[inline]
fn density(x: f64) -> f64 {
    fast_exp::exp(-0.5 * x * x)
}

/// The ziggurat. Layer i spans `[0, x_i]` between heights `f(x_i)` and `f(x_{i+1})`, where `x_0`
/// is the width of the base strip (whose area includes the tail), `x_1 = R` and `x_1024 = 0`; a
/// point `|x| < x_{i+1}` of layer i is wholly under the density.
#[derive(Debug)]
pub(crate) struct Tables {
    /// `[x_i * 2^-21, x_{i+1}]` side by side, what the fast test of layer i reads: the position
    /// j of layer i is at `(j + 0.5) * lookup[i][0]`, accepted at once if below `lookup[i][1]`.
    pub(crate) lookup: [[f64; 2]; LAYERS],
    /// The density at `x_i`, the bottom of layer i (`f[1024] = 1`).
    f: [f64; LAYERS + 1],
    /// The edges `x_i`.
    #[cfg(test)]
    x: [f64; LAYERS + 1],
}

/// The layer edges from the defining recurrence: every layer has area V, so the top of layer i is
/// at `f(x_i) + V / x_i`.
static TABLES: LazyLock<Tables> = LazyLock::new(|| {
    let mut x = [0.0; LAYERS + 1];
    x[0] = V / density(R);
    x[1] = R;
    for i in 1..LAYERS - 1 {
        x[i + 1] = (-2.0 * (V / x[i] + density(x[i])).ln()).sqrt();
    }
    x[LAYERS] = 0.0;
    Tables {
        lookup: std::array::from_fn(|i| [x[i] * POSITION_SCALE, x[i + 1]]),
        f: x.map(density),
        #[cfg(test)]
        x,
    }
});

/// A uniform in (0, 1) from 53 fresh bits.
#[inline]
fn open01(rng: &mut Pcg64Mcg) -> f64 {
    ((rng.next_u64() >> 11) as f64 + 0.5) * (1.0 / (1u64 << 53) as f64)
}

/// One variate from 32 bits, or the layer and point if the point needs the exact test (then
/// [`slow`] decides, with fresh draws).
#[inline(always)]
fn fast(t: &Tables, bits: u32) -> Result<f64, (usize, f64)> {
    let layer = (bits & (LAYERS as u32 - 1)) as usize;
    let j = (bits as i32) >> LAYER_BITS;
    let [scaled, edge] = t.lookup[layer];
    let x = (j as f64 + 0.5) * scaled;
    if x.abs() < edge {
        Ok(x)
    } else {
        Err((layer, x))
    }
}

/// The exact tests for a point `x` of `layer` that is not wholly under the density; on rejection,
/// new points from fresh 32-bit halves until one is accepted. The generator goes in and out by
/// value so that the caller's copy can live in registers.
#[cold]
#[inline(never)]
fn slow(t: &Tables, mut rng: Pcg64Mcg, mut layer: usize, mut x: f64) -> (f64, Pcg64Mcg) {
    loop {
        if layer == 0 {
            // The tail beyond R (Marsaglia 1964): exact, with two fresh uniforms per try.
            loop {
                let a = -open01(&mut rng).ln() / R;
                let b = -open01(&mut rng).ln();
                if 2.0 * b > a * a {
                    return ((R + a).copysign(x), rng);
                }
            }
        }
        // The wedge of layer i: a uniform height between the layer's bottom and top.
        if t.f[layer] + open01(&mut rng) * (t.f[layer + 1] - t.f[layer]) < density(x) {
            return (x, rng);
        }
        match fast(t, rng.next_u64() as u32) {
            Ok(x) => return (x, rng),
            Err((l, v)) => (layer, x) = (l, v),
        }
    }
}

/// Fills `out` with independent standard normal variates drawn from `rng`, with the `code` build
/// (both give the same bits).
///
/// The stream is defined by blocks of eight variates: four 64-bit outputs give eight 32-bit
/// candidates; the accepted ones are final, then each rejected one, in order, is settled by
/// [`slow`] with fresh outputs. A last block of fewer than eight still draws four outputs and
/// keeps the first candidates.
pub fn fill(rng: &mut Pcg64Mcg, out: &mut [f64], code: Code) {
    let t = &*TABLES;
    let whole = out.len() - out.len() % BLOCK;
    let (blocks, rest) = out.split_at_mut(whole);
    // The generator is moved through the loops by value, written back at the end: its state then
    // stays in registers instead of being stored after every draw.
    let mut g = match code {
        #[cfg(target_arch = "x86_64")]
        Code::Avx2 => crate::avx2::normal_blocks(t, rng.clone(), blocks),
        _ => normal_blocks(t, rng.clone(), blocks),
    };
    if !rest.is_empty() {
        let mut last = [0.0; BLOCK];
        block_baseline(t, &mut g, &mut last);
        rest.copy_from_slice(&last[..rest.len()]);
    }
    *rng = g;
}

/// The whole blocks of `out` with the baseline instructions.
fn normal_blocks(t: &Tables, mut g: Pcg64Mcg, out: &mut [f64]) -> Pcg64Mcg {
    for block in out.chunks_exact_mut(BLOCK) {
        block_baseline(t, &mut g, block.try_into().expect("a whole block"));
    }
    g
}

/// Variates per block: eight 32-bit candidates from four 64-bit outputs (eight, not four, so
/// that the AVX2 build takes the layers of a whole block from one vector instruction).
pub const BLOCK: usize = 8;

/// The 64-bit outputs of one block.
pub(crate) const OUTPUTS: usize = BLOCK / 2;

/// The 64-bit outputs of one block, in stream order.
#[inline(always)]
pub(crate) fn block_outputs(g: &mut Pcg64Mcg) -> [u64; OUTPUTS] {
    std::array::from_fn(|_| g.next_u64())
}

/// The candidates of a block's outputs, in stream order: the low then the high half of each.
#[inline(always)]
pub(crate) fn candidates(o: [u64; OUTPUTS]) -> [u32; BLOCK] {
    std::array::from_fn(|l| (o[l / 2] >> (32 * (l % 2))) as u32)
}

/// Settles the candidates of `bits` whose bit in `accepted` is clear (lane order), after the
/// fast test wrote every candidate to `out`.
#[inline(always)]
pub(crate) fn settle(
    t: &Tables,
    g: &mut Pcg64Mcg,
    bits: [u32; BLOCK],
    accepted: u32,
    out: &mut [f64; BLOCK],
) {
    if accepted == (1 << BLOCK) - 1 {
        return;
    }
    for (l, (o, b)) in out.iter_mut().zip(bits).enumerate() {
        if accepted & (1 << l) == 0 {
            if let Err((layer, x)) = fast(t, b) {
                let (x, back) = slow(t, g.clone(), layer, x);
                *g = back;
                *o = x;
            }
        }
    }
}

/// One block with the baseline instructions.
#[inline(always)]
fn block_baseline(t: &Tables, g: &mut Pcg64Mcg, out: &mut [f64; BLOCK]) {
    let bits = candidates(block_outputs(g));
    let mut accepted = 0;
    for (l, (o, b)) in out.iter_mut().zip(bits).enumerate() {
        let (ok, x) = match fast(t, b) {
            Ok(x) => (1, x),
            Err((_, x)) => (0, x),
        };
        *o = x;
        accepted |= ok << l;
    }
    settle(t, g, bits, accepted, out);
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn every_layer_has_the_same_area_and_the_top_one_ends_at_zero() {
        let t = &*TABLES;
        let tail = (std::f64::consts::PI / 2.0).sqrt() * erfc(R / std::f64::consts::SQRT_2);
        assert!((R * density(R) + tail - V).abs() < 1e-12 * V, "base strip");
        for i in 1..LAYERS {
            let area = t.x[i] * (t.f[i + 1] - t.f[i]);
            assert!((area - V).abs() < 1e-8 * V, "layer {i}: {area} vs {V}");
        }
        assert!(t.x.windows(2).skip(1).all(|w| w[0] > w[1]), "edges fall");
    }

    /// erfc by its continued fraction, good to 1e-15 for x > 3 (here only at R).
    fn erfc(x: f64) -> f64 {
        let mut cf = 0.0;
        for k in (1..200).rev() {
            cf = (k as f64 / 2.0) / (x + cf);
        }
        (-x * x).exp() / (std::f64::consts::PI.sqrt() * (x + cf))
    }

    /// Standard normal CDF from erfc and the series of erf near 0.
    fn cdf(x: f64) -> f64 {
        let z = x / std::f64::consts::SQRT_2;
        if z.abs() > 3.0 {
            let c = 0.5 * erfc(z.abs());
            return if z > 0.0 { 1.0 - c } else { c };
        }
        // erf by its Taylor series (converges fast for |z| <= 3).
        let (mut term, mut sum) = (z, z);
        for n in 1..200 {
            term *= -z * z / n as f64;
            sum += term / (2 * n + 1) as f64;
        }
        0.5 * (1.0 + 2.0 / std::f64::consts::PI.sqrt() * sum)
    }

    #[test]
    fn the_variates_are_standard_normal_moments_and_cdf() {
        let mut rng = Pcg64Mcg::seed_from_u64(42);
        let mut z = vec![0.0; 2_000_001];
        fill(&mut rng, &mut z, Code::detect());
        let n = z.len() as f64;
        let mean = z.iter().sum::<f64>() / n;
        let var = z.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
        let kurt = z.iter().map(|v| (v - mean).powi(4)).sum::<f64>() / n / (var * var);
        // Standard errors: 1/sqrt(n) = 7e-4 for the mean, sqrt(2/n) = 1e-3 for the variance,
        // sqrt(24/n) = 3.5e-3 for the kurtosis; 5 of them.
        assert!(mean.abs() < 3.5e-3, "mean {mean}");
        assert!((var - 1.0).abs() < 5e-3, "variance {var}");
        assert!((kurt - 3.0).abs() < 0.02, "kurtosis {kurt}");
        // Kolmogorov-Smirnov against the normal CDF: the 0.1% critical value is 1.95/sqrt(n).
        z.sort_by(f64::total_cmp);
        let d = z
            .iter()
            .enumerate()
            .map(|(i, &v)| {
                let c = cdf(v);
                (c - i as f64 / n).abs().max(((i + 1) as f64 / n - c).abs())
            })
            .fold(0.0, f64::max);
        assert!(d < 1.95 / n.sqrt(), "KS distance {d}");
        // The tail beyond R (the tail method) is used, with the right mass: P(|Z| > R) = 5.4e-5.
        let beyond = |r: f64| z.iter().filter(|v| v.abs() > r).count() as f64 / n;
        let p = 2.0 * (1.0 - cdf(R));
        assert!(
            (beyond(R) - p).abs() < 5.0 * (p / n).sqrt(),
            "tail {}",
            beyond(R)
        );
        assert!(beyond(R + 0.5) > 0.0, "the far tail is reached");
    }

    #[test]
    fn same_seed_same_bits_and_batches_split_anywhere_give_a_fixed_stream() {
        let draw = |sizes: &[usize]| {
            let mut rng = Pcg64Mcg::seed_from_u64(7);
            let mut out = Vec::new();
            for &s in sizes {
                let mut z = vec![0.0; s];
                fill(&mut rng, &mut z, Code::detect());
                out.extend(z.iter().map(|v| v.to_bits()));
            }
            out
        };
        assert_eq!(draw(&[250, 250]), draw(&[250, 250]));
        // Batches of whole blocks consume the generator the same way however they are cut.
        assert_eq!(draw(&[504]), draw(&[104, 400]));
        assert_ne!(draw(&[500])[..250], draw(&[500])[250..]);
    }
}
