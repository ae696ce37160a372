//! The per-particle work of one particle-filter step (eqs. 4, 5, 7-10), as loops over the
//! structure of arrays that the compiler vectorises, compiled twice on x86-64: for the baseline
//! (SSE2, two particles per instruction) and for AVX2 (four), the latter picked at run time.
//!
//! Both builds give the same bits: every operation is the same IEEE operation on each particle
//! (no fused multiply-add: Rust never contracts `a * b + c`, and FMA is not enabled), and every
//! reduction runs in [`LANES`] interleaved partial sums added in a fixed order, whatever the
//! vector width. So the filter's seeded determinism holds across machines with and without AVX2.
//!
//! The AVX2 build lives in [`crate::avx2`] with the estimator's only `unsafe`: calling it is sound
//! only on a processor that has AVX2, checked once when the filter is built.

use fes_shared::model::Params;

use crate::fast_exp;
use crate::particle_filter::{PfSettings, SensorPdf, log_pdf};

/// Interleaved partial sums per reduction: enough independent chains for 4-wide vectors.
pub(crate) const LANES: usize = 4;

/// The machine code the step runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Code {
    /// Baseline instructions of the target (SSE2 on x86-64).
    Baseline,
    /// AVX2, on x86-64 processors that have it.
    Avx2,
}

impl Code {
    /// The widest the processor runs.
    pub fn detect() -> Self {
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") {
            return Self::Avx2;
        }
        Self::Baseline
    }
}

/// The particles, borrowed for one step (each slice N long).
#[derive(Debug)]
pub(crate) struct Particles<'a> {
    pub x: &'a mut [Vec<f64>; 4],
    pub h: &'a mut [f64],
    pub log_w: &'a mut [f64],
    /// Out: the weights relative to the largest.
    pub w: &'a mut [f64],
}

/// One sample and the step's standard normal variates.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Sample<'a> {
    pub pw_us: f64,
    pub z_nm: f64,
    /// The parameters that walk at this step (indices into `[a, b, c, d]`).
    pub walked: &'a [usize],
    /// N variates per walked parameter, in the order of `walked`, then N for eq. 5's jitter.
    pub z: &'a [f64],
}

/// The weighted sums of eqs. 9 and 10, before division by the weight sum.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct WeightSums {
    pub weight: f64,
    pub weight_sq: f64,
    pub tau: f64,
    pub x: Params,
}

/// Eq. 4 (the walk), eq. 5 (each particle's torque), eqs. 7-8 (log weights), then the weights
/// relative to the largest (log weights shifted to match) and the sums of eqs. 9-10.
pub(crate) fn step(
    code: Code,
    s: &PfSettings,
    log_norm: f64,
    p: Particles<'_>,
    sample: Sample<'_>,
) -> WeightSums {
    match code {
        #[cfg(target_arch = "x86_64")]
        Code::Avx2 => crate::avx2::step(s, log_norm, p, sample),
        _ => body(s, log_norm, p, sample),
    }
}

/// The step, inlined into each build (see [`crate::avx2`]).
#[inline(always)]
pub(crate) fn body(
    s: &PfSettings,
    log_norm: f64,
    p: Particles<'_>,
    sample: Sample<'_>,
) -> WeightSums {
    let n = p.h.len();
    let Sample {
        pw_us,
        z_nm,
        walked,
        z,
    } = sample;
    let (walk, jitter) = z.split_at(walked.len() * n);
    // Eq. 4, one parameter at a time.
    for (&j, zs) in walked.iter().zip(walk.chunks_exact(n)) {
        let sd = s.process_sd[j];
        for (x, z) in p.x[j].iter_mut().zip(zs) {
            *x += sd * z;
        }
    }
    // Eqs. 5, 7 and 8.
    let (alpha, sigma_h) = (s.alpha, s.sigma_h);
    let blend = 1.0 - alpha;
    let [a, b, c, d] = &*p.x;
    let (a, b, c, d) = (&a[..n], &b[..n], &c[..n], &d[..n]);
    let (h, log_w, jitter) = (&mut p.h[..n], &mut p.log_w[..n], &jitter[..n]);
    match s.pdf {
        SensorPdf::Product => {
            // log f_v(u) = log_norm - lambda |u| - u^2 / (2 sigma_v^2)
            let lambda = s.lambda;
            let inv_2var = 1.0 / (2.0 * s.sigma_v * s.sigma_v);
            for i in 0..n {
                let tau = a[i] / (1.0 + fast_exp::exp(-b[i] * (pw_us - d[i]))) + c[i];
                let hi = alpha * (h[i] + sigma_h * jitter[i]) + blend * tau;
                h[i] = hi;
                let u = z_nm - hi;
                log_w[i] += log_norm - lambda * u.abs() - u * u * inv_2var;
            }
        }
        SensorPdf::Mixture => {
            for i in 0..n {
                let tau = a[i] / (1.0 + fast_exp::exp(-b[i] * (pw_us - d[i]))) + c[i];
                let hi = alpha * (h[i] + sigma_h * jitter[i]) + blend * tau;
                h[i] = hi;
                log_w[i] += log_pdf(s, log_norm, z_nm - hi);
            }
        }
    }
    // Weights relative to the largest, so that none underflows; the log weights are shifted by
    // the same amount to stay near 0.
    let max = lanes_max(log_w);
    // No finite log weight at all: start the weights over, equal.
    let shift = if max.is_finite() {
        max
    } else {
        log_w.fill(0.0);
        0.0
    };
    let w = &mut p.w[..n];
    for (w, lw) in w.iter_mut().zip(log_w.iter_mut()) {
        *lw -= shift;
        *w = fast_exp::exp(*lw);
    }
    weighted_sums(&*w, &*h, [a, b, c, d])
}

/// `sum w`, `sum w^2`, `sum w h` and `sum w x` for each parameter, in [`LANES`] interleaved
/// partial sums (the rest first, then whole groups of lanes) added in a fixed order at the end.
#[inline(always)]
fn weighted_sums(w: &[f64], h: &[f64], x: [&[f64]; 4]) -> WeightSums {
    let n = w.len();
    let (h, [a, b, c, d]) = (&h[..n], x.map(|v| &v[..n]));
    let mut acc = [[0.0; LANES]; 7];
    let full = n - n % LANES;
    for i in full..n {
        let (l, wi) = (i - full, w[i]);
        acc[0][l] = wi;
        acc[1][l] = wi * wi;
        acc[2][l] = wi * h[i];
        acc[3][l] = wi * a[i];
        acc[4][l] = wi * b[i];
        acc[5][l] = wi * c[i];
        acc[6][l] = wi * d[i];
    }
    for base in (0..full).step_by(LANES) {
        let group = |v: &[f64]| -> [f64; LANES] {
            v[base..base + LANES].try_into().expect("a whole group")
        };
        let (w, h, a, b, c, d) = (group(w), group(h), group(a), group(b), group(c), group(d));
        for l in 0..LANES {
            acc[0][l] += w[l];
            acc[1][l] += w[l] * w[l];
            acc[2][l] += w[l] * h[l];
            acc[3][l] += w[l] * a[l];
            acc[4][l] += w[l] * b[l];
            acc[5][l] += w[l] * c[l];
            acc[6][l] += w[l] * d[l];
        }
    }
    let total = |s: [f64; LANES]| ((s[0] + s[1]) + s[2]) + s[3];
    WeightSums {
        weight: total(acc[0]),
        weight_sq: total(acc[1]),
        tau: total(acc[2]),
        x: [total(acc[3]), total(acc[4]), total(acc[5]), total(acc[6])],
    }
}

/// The largest element (NEG_INFINITY if none), as [`LANES`] interleaved maxima.
#[inline(always)]
fn lanes_max(v: &[f64]) -> f64 {
    let mut m = [f64::NEG_INFINITY; LANES];
    let chunks = v.chunks_exact(LANES);
    for (l, &r) in chunks.remainder().iter().enumerate() {
        m[l] = r;
    }
    for c in chunks {
        for l in 0..LANES {
            m[l] = m[l].max(c[l]);
        }
    }
    m.into_iter().fold(f64::NEG_INFINITY, f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_lane_maximum_covers_every_element_for_any_length() {
        for n in 0..13 {
            let v: Vec<f64> = (0..n).map(|i| (i as f64) - 3.5).collect();
            let max = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            assert_eq!(lanes_max(&v), max, "n {n}");
        }
    }
}
