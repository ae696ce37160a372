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
    mut p: Particles<'_>,
    sample: Sample<'_>,
) -> WeightSums {
    match code {
        #[cfg(target_arch = "x86_64")]
        Code::Avx2 => crate::avx2::step(s, log_norm, p, sample),
        _ => {
            advance(s, log_norm, &mut p, sample);
            weighted_sums(p.w, p.h, p.x.each_ref().map(|v| &v[..]))
        }
    }
}

/// Eqs. 4, 5, 7 and 8 and the weights relative to the largest, inlined into each build (see
/// [`crate::avx2`]); the weights are `p.w`.
#[inline(always)]
pub(crate) fn advance(s: &PfSettings, log_norm: f64, p: &mut Particles<'_>, sample: Sample<'_>) {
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
    // Eq. 1 at each particle's parameters first, into `w` (free until the weights), then eq. 5
    // and the weights from it: two loops with fewer constants each, so that the AVX2 build keeps
    // them all in registers instead of loading them again for every four particles.
    let tau = &mut p.w[..n];
    for i in 0..n {
        tau[i] = a[i] / (1.0 + fast_exp::exp(-b[i] * (pw_us - d[i]))) + c[i];
    }
    match s.pdf {
        SensorPdf::Product => {
            // log f_v(u) = log_norm - lambda |u| - u^2 / (2 sigma_v^2)
            let lambda = s.lambda;
            let inv_2var = 1.0 / (2.0 * s.sigma_v * s.sigma_v);
            for i in 0..n {
                let hi = alpha * (h[i] + sigma_h * jitter[i]) + blend * tau[i];
                h[i] = hi;
                let u = z_nm - hi;
                log_w[i] += log_norm - lambda * u.abs() - u * u * inv_2var;
            }
        }
        SensorPdf::Mixture => {
            for i in 0..n {
                let hi = alpha * (h[i] + sigma_h * jitter[i]) + blend * tau[i];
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
    for (w, lw) in p.w[..n].iter_mut().zip(log_w.iter_mut()) {
        *lw -= shift;
        *w = fast_exp::exp(*lw);
    }
}

/// `sum w`, `sum w^2`, `sum w h` and `sum w x` for each parameter, in [`LANES`] interleaved
/// partial sums (the rest first, then whole groups of lanes) added in a fixed order at the end.
/// The AVX2 build writes the same loop out in intrinsics ([`crate::avx2`]): the compiler
/// vectorised this one across the seven sums, with shuffles, at three times the instructions.
#[inline(always)]
pub(crate) fn weighted_sums<'a>(w: &'a [f64], h: &'a [f64], x: [&'a [f64]; 4]) -> WeightSums {
    let n = w.len();
    let (h, [a, b, c, d]) = (&h[..n], x.map(|v| &v[..n]));
    let full = n - n % LANES;
    let mut s = Sums::default();
    for i in full..n {
        s.first(i - full, w[i], h[i], [a[i], b[i], c[i], d[i]]);
    }
    let g = |v: &'a [f64]| v[..full].as_chunks::<LANES>().0;
    let columns = g(w).iter().zip(g(h)).zip(g(a)).zip(g(b));
    for ((((w, h), a), b), (c, d)) in columns.zip(g(c).iter().zip(g(d))) {
        for l in 0..LANES {
            s.weight[l] += w[l];
            s.weight_sq[l] += w[l] * w[l];
            s.tau[l] += w[l] * h[l];
            s.a[l] += w[l] * a[l];
            s.b[l] += w[l] * b[l];
            s.c[l] += w[l] * c[l];
            s.d[l] += w[l] * d[l];
        }
    }
    s.total()
}

/// The partial sums of [`weighted_sums`], one array of lanes per sum.
#[derive(Default)]
pub(crate) struct Sums {
    pub(crate) weight: [f64; LANES],
    pub(crate) weight_sq: [f64; LANES],
    pub(crate) tau: [f64; LANES],
    pub(crate) a: [f64; LANES],
    pub(crate) b: [f64; LANES],
    pub(crate) c: [f64; LANES],
    pub(crate) d: [f64; LANES],
}

impl Sums {
    /// Lane `l` starts at particle `(w, h, x)`'s terms (the particles left over after the whole
    /// groups go first, one per lane).
    #[inline(always)]
    pub(crate) fn first(&mut self, l: usize, w: f64, h: f64, x: Params) {
        self.weight[l] = w;
        self.weight_sq[l] = w * w;
        self.tau[l] = w * h;
        self.a[l] = w * x[0];
        self.b[l] = w * x[1];
        self.c[l] = w * x[2];
        self.d[l] = w * x[3];
    }

    /// The lanes added in a fixed order.
    #[inline(always)]
    pub(crate) fn total(&self) -> WeightSums {
        let total = |s: [f64; LANES]| ((s[0] + s[1]) + s[2]) + s[3];
        WeightSums {
            weight: total(self.weight),
            weight_sq: total(self.weight_sq),
            tau: total(self.tau),
            x: [total(self.a), total(self.b), total(self.c), total(self.d)],
        }
    }
}

/// The largest element (NEG_INFINITY if none), as [`LANES`] interleaved maxima. The comparison
/// is written out (not `f64::max`, which ignores a NaN at the cost of two more instructions per
/// element) so that it is one vector max per group: a NaN among the log weights then propagates
/// or not depending on its place, and a NaN weight makes the step's sums NaN either way.
#[inline(always)]
fn lanes_max(v: &[f64]) -> f64 {
    let mut m = [f64::NEG_INFINITY; LANES];
    let chunks = v.chunks_exact(LANES);
    for (l, &r) in chunks.remainder().iter().enumerate() {
        m[l] = r;
    }
    for c in chunks {
        for l in 0..LANES {
            m[l] = if c[l] > m[l] { c[l] } else { m[l] };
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
