//! The AVX2 builds of the filter's hot loops, and every `unsafe` of the estimator.
//!
//! Each function here computes exactly what its baseline twin computes, bit for bit (same IEEE
//! operations per element, no FMA, the same order of random draws); it only issues fewer
//! instructions: four particles or four normal candidates per instruction, and gathers for the
//! ziggurat's table look-ups. They are reached only through [`Code::Avx2`], which
//! [`Code::detect`] picks only on a processor that reports AVX2.

#![allow(unsafe_code)]

use std::arch::x86_64::{
    _CMP_LT_OQ, _mm_set_epi64x, _mm_set_pd, _mm_srai_epi32, _mm256_add_pd, _mm256_and_pd,
    _mm256_castpd128_pd256, _mm256_castsi256_pd, _mm256_cmp_pd, _mm256_cvtepi32_pd,
    _mm256_insertf128_pd, _mm256_movemask_pd, _mm256_mul_pd, _mm256_set1_epi64x, _mm256_set1_pd,
    _mm256_storeu_pd, _mm256_unpackhi_pd, _mm256_unpacklo_pd,
};

use rand_pcg::Pcg64Mcg;

use crate::normals::{BLOCK, LAYER_BITS, LAYERS, Tables, block_bits, settle};
use crate::particle_filter::PfSettings;
#[cfg(doc)]
use crate::pf_kernel::Code;
use crate::pf_kernel::{Particles, Sample, WeightSums, body};

/// [`crate::pf_kernel::step`] with AVX2.
pub(crate) fn step(
    s: &PfSettings,
    log_norm: f64,
    p: Particles<'_>,
    sample: Sample<'_>,
) -> WeightSums {
    // SAFETY: only called for `Code::Avx2`, which exists only on a processor that reports AVX2
    // (`Code::detect`, also checked by `ParticleFilter::with_code`), so every instruction of the
    // AVX2 build exists here; the function has no other precondition.
    unsafe { step_avx2(s, log_norm, p, sample) }
}

#[target_feature(enable = "avx2")]
fn step_avx2(s: &PfSettings, log_norm: f64, p: Particles<'_>, sample: Sample<'_>) -> WeightSums {
    body(s, log_norm, p, sample)
}

/// The whole blocks of `out` (its length a multiple of [`BLOCK`]), as in
/// [`crate::normals::fill`], with AVX2. The generator goes in and out by value so that its state
/// stays in registers.
pub(crate) fn normal_blocks(t: &Tables, g: Pcg64Mcg, out: &mut [f64]) -> Pcg64Mcg {
    // SAFETY: as for `step`: reached only for `Code::Avx2`, on a processor with AVX2.
    unsafe { normal_blocks_avx2(t, g, out) }
}

#[target_feature(enable = "avx2")]
fn normal_blocks_avx2(t: &Tables, mut g: Pcg64Mcg, out: &mut [f64]) -> Pcg64Mcg {
    let half = _mm256_set1_pd(0.5);
    let no_sign = _mm256_castsi256_pd(_mm256_set1_epi64x(i64::MAX));
    for block in out.chunks_exact_mut(BLOCK) {
        let out: &mut [f64; BLOCK] = block.try_into().expect("a whole block");
        let bits = block_bits(&mut g);
        // The four 32-bit candidates, lane l = bits[l] (little-endian halves of the two outputs).
        let v = _mm_set_epi64x(
            ((bits[3] as u64) << 32 | bits[2] as u64) as i64,
            ((bits[1] as u64) << 32 | bits[0] as u64) as i64,
        );
        let j = _mm_srai_epi32::<{ LAYER_BITS as i32 }>(v);
        // The table entries of the four layers, one 16-byte load per layer (a gather would be
        // one instruction, but on the machine measured it took twice the time of the whole
        // block: docs/estimation.md), then transposed into the two vectors.
        let layer = bits.map(|b| (b & (LAYERS as u32 - 1)) as usize);
        let [p0, p1, p2, p3] = layer.map(|l| {
            let [scaled, edge] = t.lookup[l];
            _mm_set_pd(edge, scaled)
        });
        let (even, odd) = (
            _mm256_insertf128_pd::<1>(_mm256_castpd128_pd256(p0), p2),
            _mm256_insertf128_pd::<1>(_mm256_castpd128_pd256(p1), p3),
        );
        let (scaled, edge) = (_mm256_unpacklo_pd(even, odd), _mm256_unpackhi_pd(even, odd));
        let x = _mm256_mul_pd(_mm256_add_pd(_mm256_cvtepi32_pd(j), half), scaled);
        let accepted =
            _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_LT_OQ>(_mm256_and_pd(x, no_sign), edge)) as u32;
        // SAFETY: `out` is four f64 long; the store is unaligned.
        unsafe { _mm256_storeu_pd(out.as_mut_ptr(), x) };
        settle(t, &mut g, bits, accepted, out);
    }
    g
}
