//! The AVX2 builds of the filter's hot loops, and every `unsafe` of the estimator.
//!
//! Each function here computes exactly what its baseline twin computes, bit for bit (same IEEE
//! operations per element, no FMA, the same order of random draws); it only issues fewer
//! instructions: four particles per instruction, a block of eight normal candidates in two sets
//! of four-wide instructions (the ziggurat's table read with ordinary loads: gathers were slower,
//! docs/estimation.md). They are reached only through [`Code::Avx2`], which [`Code::detect`]
//! picks only on a processor that reports AVX2, and each entry checks that again.

#![allow(unsafe_code)]

use std::arch::x86_64::{
    __m256d, __m256i, _CMP_LT_OQ, _mm_loadu_pd, _mm256_add_pd, _mm256_and_pd, _mm256_and_si256,
    _mm256_castpd128_pd256, _mm256_castsi256_pd, _mm256_castsi256_si128, _mm256_cmp_pd,
    _mm256_cmpgt_epi64, _mm256_cvtepi32_pd, _mm256_extracti128_si256, _mm256_insertf128_pd,
    _mm256_loadu_pd, _mm256_maskload_pd, _mm256_movemask_pd, _mm256_mul_pd, _mm256_set_epi64x,
    _mm256_set1_epi32, _mm256_set1_epi64x, _mm256_set1_pd, _mm256_slli_epi32, _mm256_srai_epi32,
    _mm256_storeu_pd, _mm256_storeu_si256, _mm256_unpackhi_pd, _mm256_unpacklo_pd,
};

use rand_pcg::Pcg64Mcg;

use crate::normals::{
    BLOCK, LAYER_BITS, LAYERS, OUTPUTS, Tables, block_outputs, candidates, settle,
};
use crate::particle_filter::PfSettings;
#[cfg(doc)]
use crate::pf_kernel::Code;
use crate::pf_kernel::{LANES, Particles, Sample, Sums, WeightSums, advance};

/// Panics unless the processor has AVX2. `Code` is public, so `Code::Avx2` can be asked for on
/// a processor without it (through `normals::fill`); running the AVX2 build there would be
/// undefined behaviour, so each entry checks (std caches the answer: a load and a test per call,
/// two calls per filter step).
fn require_avx2() {
    assert!(
        std::is_x86_feature_detected!("avx2"),
        "Code::Avx2 asked for on a processor without AVX2 (use Code::detect)"
    );
}

/// [`crate::pf_kernel::step`] with AVX2.
pub(crate) fn step(
    s: &PfSettings,
    log_norm: f64,
    p: Particles<'_>,
    sample: Sample<'_>,
) -> WeightSums {
    require_avx2();
    // SAFETY: the processor has AVX2 (just checked), so every instruction of the AVX2 build
    // exists here; the function has no other precondition.
    unsafe { step_avx2(s, log_norm, p, sample) }
}

#[target_feature(enable = "avx2")]
fn step_avx2(
    s: &PfSettings,
    log_norm: f64,
    mut p: Particles<'_>,
    sample: Sample<'_>,
) -> WeightSums {
    advance(s, log_norm, &mut p, sample);
    weighted_sums(p.w, p.h, p.x.each_ref().map(|v| &v[..]))
}

/// [`crate::pf_kernel::weighted_sums`] written out: one vector register per sum, a group of four
/// particles per iteration, the same IEEE operations in the same order per lane. The particles
/// left over after the whole groups start the sums in lanes 0.. (masked loads: the other lanes
/// read 0.0 and start at 0.0, as in the baseline).
#[target_feature(enable = "avx2")]
fn weighted_sums(w: &[f64], h: &[f64], x: [&[f64]; 4]) -> WeightSums {
    let n = w.len();
    let (h, [a, b, c, d]) = (&h[..n], x.map(|v| &v[..n]));
    let full = n - n % LANES;
    let lanes = _mm256_set_epi64x(3, 2, 1, 0);
    let rest = _mm256_cmpgt_epi64(_mm256_set1_epi64x((n - full) as i64), lanes);
    // SAFETY: every slice is n long; the mask lets only lanes l < n - full load, v[full + l].
    let tail = |v: &[f64]| unsafe { _mm256_maskload_pd(v.as_ptr().add(full), rest) };
    let w0 = tail(w);
    let mut acc = [w0, _mm256_mul_pd(w0, w0), w0, w0, w0, w0, w0];
    for (k, x) in [h, a, b, c, d].into_iter().enumerate() {
        acc[2 + k] = _mm256_mul_pd(w0, tail(x));
    }
    let g = |v| groups(v, full);
    let columns = g(w).iter().zip(g(h)).zip(g(a)).zip(g(b));
    for ((((w, h), a), b), (c, d)) in columns.zip(g(c).iter().zip(g(d))) {
        let w = load(w);
        acc[0] = _mm256_add_pd(acc[0], w);
        acc[1] = _mm256_add_pd(acc[1], _mm256_mul_pd(w, w));
        for (k, x) in [h, a, b, c, d].into_iter().enumerate() {
            acc[2 + k] = _mm256_add_pd(acc[2 + k], _mm256_mul_pd(w, load(x)));
        }
    }
    let [weight, weight_sq, tau, a, b, c, d] = acc.map(|v| store(v));
    Sums {
        weight,
        weight_sq,
        tau,
        a,
        b,
        c,
        d,
    }
    .total()
}

/// The whole groups of lanes of `v[..full]`.
fn groups(v: &[f64], full: usize) -> &[[f64; LANES]] {
    v[..full].as_chunks::<LANES>().0
}

#[target_feature(enable = "avx2")]
fn load(v: &[f64; LANES]) -> __m256d {
    // SAFETY: `v` is four readable f64; the load is unaligned.
    unsafe { _mm256_loadu_pd(v.as_ptr()) }
}

#[target_feature(enable = "avx2")]
fn store(v: __m256d) -> [f64; LANES] {
    let mut out = [0.0; LANES];
    // SAFETY: `out` is four writable f64; the store is unaligned.
    unsafe { _mm256_storeu_pd(out.as_mut_ptr(), v) };
    out
}

/// The whole blocks of `out` (its length a multiple of [`BLOCK`]), as in
/// [`crate::normals::fill`], with AVX2. The generator goes in and out by value so that its state
/// stays in registers.
pub(crate) fn normal_blocks(t: &Tables, g: Pcg64Mcg, out: &mut [f64]) -> Pcg64Mcg {
    require_avx2();
    // SAFETY: as for `step`: the processor has AVX2 (just checked).
    unsafe { normal_blocks_avx2(t, g, out) }
}

#[target_feature(enable = "avx2")]
fn normal_blocks_avx2(t: &Tables, mut g: Pcg64Mcg, out: &mut [f64]) -> Pcg64Mcg {
    for block in out.as_chunks_mut::<BLOCK>().0 {
        let o = block_outputs(&mut g);
        let accepted = fast_block(t, o, block);
        settle(t, &mut g, candidates(o), accepted, block);
    }
    g
}

/// The fast test of a block's eight candidates (lane l = candidate l of [`candidates`]): every
/// point written to `out`, and the mask of those accepted.
#[target_feature(enable = "avx2")]
fn fast_block(t: &Tables, o: [u64; OUTPUTS], out: &mut [f64; BLOCK]) -> u32 {
    let [o0, o1, o2, o3] = o.map(|v| v as i64);
    let v = _mm256_set_epi64x(o3, o2, o1, o0);
    // Each layer's byte offset in the table, for the eight loads below.
    let mask = _mm256_set1_epi32(LAYERS as i32 - 1);
    let offsets = _mm256_slli_epi32::<4>(_mm256_and_si256(v, mask));
    let mut at = [0u32; BLOCK];
    // SAFETY: `at` is eight writable u32; the store is unaligned.
    unsafe { _mm256_storeu_si256(at.as_mut_ptr().cast::<__m256i>(), offsets) };
    // The signed 22-bit positions, as f64 in two groups of four lanes.
    let j = _mm256_srai_epi32::<{ LAYER_BITS as i32 }>(v);
    let j = [_mm256_castsi256_si128(j), _mm256_extracti128_si256::<1>(j)];
    let (half, no_sign) = (
        _mm256_set1_pd(0.5),
        _mm256_castsi256_pd(_mm256_set1_epi64x(i64::MAX)),
    );
    let table = t.lookup.as_ptr().cast::<u8>();
    let mut accepted = 0;
    for (k, (j, out)) in j.into_iter().zip(out.as_chunks_mut::<4>().0).enumerate() {
        // The table entries of the four layers, one 16-byte load per layer (a gather would be
        // one instruction, but on the machine measured it took twice the time of the whole
        // block: docs/estimation.md), then transposed into the two vectors.
        let [p0, p1, p2, p3] = std::array::from_fn(|l| {
            // SAFETY: the offset is (bits & 1023) * 16, so the 16 bytes read are the entry
            // `lookup[bits & 1023]` of the table's 1024.
            unsafe { _mm_loadu_pd(table.add(at[4 * k + l] as usize).cast::<f64>()) }
        });
        let (even, odd) = (
            _mm256_insertf128_pd::<1>(_mm256_castpd128_pd256(p0), p2),
            _mm256_insertf128_pd::<1>(_mm256_castpd128_pd256(p1), p3),
        );
        let (scaled, edge) = (_mm256_unpacklo_pd(even, odd), _mm256_unpackhi_pd(even, odd));
        let x = _mm256_mul_pd(_mm256_add_pd(_mm256_cvtepi32_pd(j), half), scaled);
        let inside = _mm256_cmp_pd::<_CMP_LT_OQ>(_mm256_and_pd(x, no_sign), edge);
        accepted |= (_mm256_movemask_pd(inside) as u32) << (4 * k);
        // SAFETY: `out` is four writable f64; the store is unaligned.
        unsafe { _mm256_storeu_pd(out.as_mut_ptr(), x) };
    }
    accepted
}
