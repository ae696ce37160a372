//! The particle filter of the paper (Section 4, eqs. 3-11), as written.
//!
//! Each particle is a hypothesis `[a, b, c, d]` of eq. 1. Per sample: every parameter takes a
//! random-walk step (eq. 4); the particle's torque estimate blends its previous one, jittered, with
//! eq. 1 at the sample's pulse width (eq. 5); its weight is multiplied by the sensor pdf of the
//! measurement error (eqs. 7-8); the filter's torque and parameters are the weighted means
//! (eqs. 9-10); the parameters are smoothed by a moving average (eq. 11), and eq. 1 with them is the
//! model torque the controller inverts.
//!
//! Where the paper is silent the choices are config values (`[estimator.pf]`): the initial
//! spread, systematic resampling when the effective sample size falls below a fraction of N
//! (weights reset to one, each survivor keeping its torque estimate), the moving average over the
//! estimates so far until L exist, and the sign in eq. 8.
//!
//! Layout: structure of arrays, allocated once; a step allocates nothing. Weights are kept as
//! logarithms so that hundreds of small sensor likelihoods never underflow. Every draw comes from
//! one seeded PCG generator: the same seed and inputs give the same estimates bit for bit.
//!
//! Speed (docs/estimation.md): a step draws all its 5N normal variates in one batch
//! ([`crate::normals`], two per 64-bit output), and the per-particle passes are element-wise loops
//! with a branch-free exp ([`crate::fast_exp`]) and interleaved partial sums, which the compiler
//! vectorises; about a quarter of the instructions of a step with `rand_distr` and libm.
//!
//! A sample with a non-finite pulse width or torque is skipped whole and counted (see
//! [`crate::input`]): it would otherwise reset the weights or poison every h for good.

use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;

use fes_shared::config::ParticleFilter as PfConfig;
use fes_shared::model::{self, Params};

use crate::normals;
use crate::pf_kernel::{self, Code, Particles, Sample};

/// `draws` rounded up to whole blocks of [`normals::fill`]: a last partial block costs as much as
/// a whole one (and draws the same bits), and whole blocks all take the fast path.
fn whole_blocks(draws: usize) -> usize {
    draws.div_ceil(normals::BLOCK) * normals::BLOCK
}

/// The sensor pdf of eq. 8.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SensorPdf {
    /// `lambda/(sigma_v sqrt(2 pi)) exp(-lambda|u| - u^2/(2 sigma_v^2))`.
    Product,
    /// `0.5 N(0, sigma_v) + 0.5 Laplace(lambda)`.
    Mixture,
}

/// One step's output.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PfEstimate {
    /// Eq. 9 (N.m).
    pub tau_pf_nm: f64,
    /// Eq. 10.
    pub x_pf: Params,
    /// Eq. 11.
    pub x_avg: Params,
    /// Eq. 1 with `x_avg` at the step's pulse width (N.m).
    pub tau_model_nm: f64,
    /// Effective sample size before any resampling of this step (particles).
    pub ess: f64,
    /// The particles were resampled at this step.
    pub resampled: bool,
}

/// The filter's settings, checked and in the units it uses.
#[derive(Debug, Clone, PartialEq)]
pub struct PfSettings {
    pub particles: usize,
    pub process_sd: Params,
    pub initial_sd: Params,
    pub sigma_h: f64,
    pub alpha: f64,
    pub lambda: f64,
    pub sigma_v: f64,
    pub pdf: SensorPdf,
    pub resample_below: f64,
    pub moving_average: usize,
    pub walk_only_while_stimulating: bool,
}

impl PfSettings {
    pub fn from_config(c: &PfConfig) -> Self {
        Self {
            particles: c.particles.max(1),
            process_sd: c.process_sd,
            initial_sd: c.initial_sd,
            sigma_h: c.sigma_h_nm,
            alpha: c.alpha,
            lambda: c.lambda,
            sigma_v: c.sigma_v_nm,
            pdf: match c.sensor_pdf {
                fes_shared::config::SensorPdf::Product => SensorPdf::Product,
                fes_shared::config::SensorPdf::Mixture => SensorPdf::Mixture,
            },
            resample_below: c.resample_below,
            moving_average: c.moving_average.max(1),
            walk_only_while_stimulating: c.walk_only_while_stimulating,
        }
    }
}

/// Log of the sensor pdf of eq. 8 at measurement error `u`; `log_norm` is the log of its constant.
#[inline]
pub(crate) fn log_pdf(s: &PfSettings, log_norm: f64, u: f64) -> f64 {
    let (l, sv) = (s.lambda, s.sigma_v);
    match s.pdf {
        SensorPdf::Product => log_norm - l * u.abs() - u * u / (2.0 * sv * sv),
        SensorPdf::Mixture => {
            let g = (-u * u / (2.0 * sv * sv)).exp() / (sv * (2.0 * std::f64::consts::PI).sqrt());
            let lap = 0.5 * l * (-l * u.abs()).exp();
            (0.5 * g + 0.5 * lap).max(f64::MIN_POSITIVE).ln()
        }
    }
}

#[derive(Debug, Clone)]
pub struct ParticleFilter {
    s: PfSettings,
    rng: Pcg64Mcg,
    /// Particle parameters, one array per parameter (structure of arrays).
    x: [Vec<f64>; 4],
    /// Each particle's torque estimate h (eq. 5).
    h: Vec<f64>,
    log_w: Vec<f64>,
    /// Scratch for normalised weights and for resampling; allocated once.
    w: Vec<f64>,
    scratch_x: [Vec<f64>; 4],
    scratch_h: Vec<f64>,
    /// The standard normal variates of one step: the walks of a, b, c and d (eq. 4), then the
    /// jitter of eq. 5; 5N (rounded up to whole blocks), drawn in one batch.
    z: Vec<f64>,
    /// Ring buffer of the last L `x_pf` and their running sum (eq. 11).
    history: Vec<Params>,
    history_next: usize,
    history_len: usize,
    history_sum: Params,
    log_norm: f64,
    /// Samples skipped for a non-finite input.
    skipped: u64,
    /// The build of the per-particle passes this processor runs.
    code: Code,
}

impl ParticleFilter {
    /// Spreads the particles around the calibrated parameters `x0` (paper: "the initial particle
    /// states are spread around the parameters found in the model calibration stage").
    pub fn new(s: PfSettings, x0: Params, seed: u64) -> Self {
        Self::build(s, x0, seed, Code::detect())
    }

    /// [`Self::new`] running the per-particle passes in the build `code` instead of the widest
    /// the processor has, to compare the builds (they give the same bits). None if the
    /// processor cannot run `code`.
    pub fn with_code(s: PfSettings, x0: Params, seed: u64, code: Code) -> Option<Self> {
        (code == Code::Baseline || Code::detect() == code).then(|| Self::build(s, x0, seed, code))
    }

    fn build(s: PfSettings, x0: Params, seed: u64, code: Code) -> Self {
        let n = s.particles;
        let mut rng = Pcg64Mcg::seed_from_u64(seed);
        let mut z = vec![0.0; whole_blocks(5 * n)];
        normals::fill(&mut rng, &mut z[..whole_blocks(4 * n)], code);
        let x: [Vec<f64>; 4] = std::array::from_fn(|j| {
            z[j * n..(j + 1) * n]
                .iter()
                .map(|z| x0[j] + s.initial_sd[j] * z)
                .collect()
        });
        let h = (0..n)
            .map(|i| model::torque(&[x[0][i], x[1][i], x[2][i], x[3][i]], 0.0))
            .collect();
        let log_norm = (s.lambda / (s.sigma_v * (2.0 * std::f64::consts::PI).sqrt())).ln();
        Self {
            history: vec![[0.0; 4]; s.moving_average],
            rng,
            x,
            h,
            log_w: vec![0.0; n],
            w: vec![0.0; n],
            scratch_x: std::array::from_fn(|_| vec![0.0; n]),
            scratch_h: vec![0.0; n],
            z,
            history_next: 0,
            history_len: 0,
            history_sum: [0.0; 4],
            log_norm,
            skipped: 0,
            code,
            s,
        }
    }

    pub fn particles(&self) -> usize {
        self.h.len()
    }

    /// Normalised weights of the particles (sum 1).
    pub fn weights(&self) -> Vec<f64> {
        let sum: f64 = self.log_w.iter().map(|lw| lw.exp()).sum();
        self.log_w.iter().map(|lw| lw.exp() / sum).collect()
    }

    /// Log of the sensor pdf at measurement error `u` (eq. 8).
    #[cfg(test)]
    fn log_pdf(&self, u: f64) -> f64 {
        log_pdf(&self.s, self.log_norm, u)
    }

    /// Samples skipped so far because their pulse width or torque was not finite.
    pub fn skipped(&self) -> u64 {
        self.skipped
    }

    /// One sample: pulse width `pw_us` applied, torque `z_nm` measured (eq. 6). None, and no
    /// change to the filter (not even a random draw), if either is not finite.
    pub fn step(&mut self, pw_us: f64, z_nm: f64) -> Option<PfEstimate> {
        if !crate::input::usable(pw_us, z_nm) {
            self.skipped += 1;
            return None;
        }
        let n = self.h.len();
        // Every variate of the step in one batch: the walk of each parameter that moves (eq. 4),
        // then the jitter of eq. 5. Without pulses only c is observable; optionally a, b and d
        // then stand still.
        let hold = self.s.walk_only_while_stimulating && pw_us <= 0.0;
        let walked: &[usize] = if hold { &[2] } else { &[0, 1, 2, 3] };
        let draws = (walked.len() + 1) * n;
        normals::fill(&mut self.rng, &mut self.z[..whole_blocks(draws)], self.code);
        // Eqs. 4, 5, 7-8 and the sums of eqs. 9-10.
        let sums = pf_kernel::step(
            self.code,
            &self.s,
            self.log_norm,
            Particles {
                x: &mut self.x,
                h: &mut self.h,
                log_w: &mut self.log_w,
                w: &mut self.w,
            },
            Sample {
                pw_us,
                z_nm,
                walked,
                z: &self.z[..draws],
            },
        );
        let sum = sums.weight;
        let tau_pf = sums.tau / sum;
        let x_pf = sums.x.map(|v| v / sum);
        let ess = sum * sum / sums.weight_sq;
        let resampled = ess < self.s.resample_below * n as f64;
        if resampled {
            self.resample(sum);
        }

        let x_avg = self.push_average(x_pf);
        Some(PfEstimate {
            tau_pf_nm: tau_pf,
            x_pf,
            x_avg,
            tau_model_nm: model::torque(&x_avg, pw_us),
            ess,
            resampled,
        })
    }

    /// Systematic resampling: N evenly spaced pointers with one random offset into the cumulative
    /// weights. Survivors keep their parameters and torque estimate; weights reset to one.
    fn resample(&mut self, weight_sum: f64) {
        let n = self.h.len();
        self.w.iter_mut().for_each(|w| *w /= weight_sum);
        let step = 1.0 / n as f64;
        let mut u = self.rng.random::<f64>() * step;
        // Every array cut to n, so that the indexing below needs no bounds checks.
        let w = &self.w[..n];
        let (x, h) = (self.x.each_ref().map(|v| &v[..n]), &self.h[..n]);
        let mut into_x = self.scratch_x.each_mut().map(|v| &mut v[..n]);
        let into_h = &mut self.scratch_h[..n];
        let (mut i, mut cum) = (0, w[0]);
        for k in 0..n {
            while u > cum && i + 1 < n {
                i += 1;
                cum += w[i];
            }
            for (into, from) in into_x.iter_mut().zip(&x) {
                into[k] = from[i];
            }
            into_h[k] = h[i];
            u += step;
        }
        std::mem::swap(&mut self.x, &mut self.scratch_x);
        std::mem::swap(&mut self.h, &mut self.scratch_h);
        self.log_w.iter_mut().for_each(|lw| *lw = 0.0);
        self.w.iter_mut().for_each(|w| *w = step);
    }

    fn push_average(&mut self, x_pf: Params) -> Params {
        let l = self.history.len();
        if self.history_len == l {
            let old = self.history[self.history_next];
            for (sum, o) in self.history_sum.iter_mut().zip(old) {
                *sum -= o;
            }
        } else {
            self.history_len += 1;
        }
        self.history[self.history_next] = x_pf;
        for (sum, x) in self.history_sum.iter_mut().zip(x_pf) {
            *sum += x;
        }
        self.history_next = (self.history_next + 1) % l;
        let k = self.history_len as f64;
        self.history_sum.map(|v| v / k)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_distr::{Distribution, Normal};

    const X0: Params = [3.0, 0.03, 0.0, 220.0];

    fn settings() -> PfSettings {
        PfSettings::from_config(&PfConfig::default())
    }

    /// A protocol-like drive: ramps to 300 us and back, with rests, repeated.
    fn pw_at(k: usize) -> f64 {
        let t = k % 1400;
        if t < 300 {
            300.0 * ((t / 15 + 1) as f64 / 20.0)
        } else if t < 360 {
            300.0 * (4 - (t - 300) / 15) as f64 / 5.0
        } else {
            0.0
        }
    }

    fn run(seed: u64, steps: usize, truth: impl Fn(usize) -> Params) -> Vec<PfEstimate> {
        let mut pf = ParticleFilter::new(settings(), X0, seed);
        let mut rng = Pcg64Mcg::seed_from_u64(99);
        let noise = Normal::new(0.0, 0.1).unwrap();
        (0..steps)
            .map(|k| {
                let pw = pw_at(k);
                pf.step(pw, model::torque(&truth(k), pw) + noise.sample(&mut rng))
                    .unwrap()
            })
            .collect()
    }

    #[test]
    fn same_seed_same_estimates_bit_for_bit_and_another_seed_differs() {
        let a = run(7, 2000, |_| X0);
        let b = run(7, 2000, |_| X0);
        let c = run(8, 2000, |_| X0);
        let bits = |v: &[PfEstimate]| {
            v.iter()
                .map(|e| (e.tau_pf_nm.to_bits(), e.x_avg.map(f64::to_bits)))
                .collect::<Vec<_>>()
        };
        assert_eq!(bits(&a), bits(&b));
        assert_ne!(bits(&a), bits(&c));
    }

    /// The baseline and the AVX2 builds give the same estimates bit for bit (on a processor
    /// without AVX2 only the baseline runs, and the test says so), for both sensor pdfs, with the
    /// walk held at rest and not, through resamplings, at N = 50 and at Ns that leave one and three
    /// particles beyond a multiple of the lanes.
    #[test]
    fn the_baseline_and_avx2_builds_give_the_same_bits() {
        if Code::detect() != Code::Avx2 {
            // Straight to stderr: the harness captures println!, and a skip must be seen.
            let _ = std::io::Write::write_fmt(
                &mut std::io::stderr(),
                format_args!("SKIPPED the AVX2 comparison: this processor has no AVX2\n"),
            );
            return;
        }
        for (pdf, hold, n) in [
            (SensorPdf::Product, false, 50),
            (SensorPdf::Mixture, true, 50),
            (SensorPdf::Product, true, 37),
            (SensorPdf::Product, false, 39),
        ] {
            let mut s = settings();
            (s.pdf, s.walk_only_while_stimulating, s.particles) = (pdf, hold, n);
            let mut base = ParticleFilter::with_code(s.clone(), X0, 9, Code::Baseline).unwrap();
            let mut avx2 = ParticleFilter::with_code(s, X0, 9, Code::Avx2).unwrap();
            let mut rng = Pcg64Mcg::seed_from_u64(4);
            let noise = Normal::new(0.0, 0.1).unwrap();
            let mut resampled = 0;
            for k in 0..3000 {
                let pw = pw_at(k);
                let z = model::torque(&X0, pw) + noise.sample(&mut rng);
                let (a, b) = (base.step(pw, z).unwrap(), avx2.step(pw, z).unwrap());
                let bits = |e: &PfEstimate| {
                    (
                        e.tau_pf_nm.to_bits(),
                        e.ess.to_bits(),
                        e.x_avg.map(f64::to_bits),
                    )
                };
                assert_eq!(bits(&a), bits(&b), "{pdf:?} hold {hold} N {n} tick {k}");
                resampled += usize::from(a.resampled);
            }
            assert!(resampled > 0, "the comparison went through resampling");
        }
    }

    #[test]
    fn it_follows_a_step_change_of_the_parameters() {
        // After tick 3000 the muscle loses 40% of its strength.
        let weak = [1.8, 0.03, 0.0, 220.0];
        let truth = |k: usize| if k < 3000 { X0 } else { weak };
        let est = run(1, 9000, truth);
        let pk = 3000 + 8 * 1400 / 2; // well after the change, at a ramp
        let stim: Vec<usize> = (pk..9000).filter(|&k| pw_at(k) >= 250.0).collect();
        let err_model: f64 = stim
            .iter()
            .map(|&k| (est[k].tau_model_nm - model::torque(&weak, pw_at(k))).abs())
            .sum::<f64>()
            / stim.len() as f64;
        let err_static: f64 = stim
            .iter()
            .map(|&k| (model::torque(&X0, pw_at(k)) - model::torque(&weak, pw_at(k))).abs())
            .sum::<f64>()
            / stim.len() as f64;
        assert!(
            err_model < 0.5 * err_static,
            "adapted model error {err_model:.3} N.m vs static {err_static:.3} N.m"
        );
        let a_before = est[2999].x_avg[0];
        let a_after = est[8999].x_avg[0];
        assert!(
            a_after < a_before - 0.5,
            "a did not fall: {a_before:.2} -> {a_after:.2}"
        );
    }

    #[test]
    fn resampling_keeps_the_particle_count_and_resets_the_weights() {
        let mut pf = ParticleFilter::new(settings(), X0, 3);
        let mut resampled = false;
        for k in 0..500 {
            let e = pf.step(pw_at(k), 2.0).unwrap();
            if e.resampled {
                resampled = true;
                assert_eq!(pf.particles(), 50);
                assert!(pf.weights().iter().all(|&w| w == 1.0 / 50.0));
                assert!(pf.log_w.iter().all(|&lw| lw == 0.0));
            }
        }
        assert!(resampled, "a large constant error must force resampling");
    }

    #[test]
    fn the_moving_average_starts_over_the_estimates_so_far_then_spans_l() {
        let mut s = settings();
        s.moving_average = 3;
        let mut pf = ParticleFilter::new(s, X0, 1);
        let xs: Vec<PfEstimate> = (0..5).map(|k| pf.step(pw_at(k), 0.0).unwrap()).collect();
        let mean = |r: std::ops::Range<usize>| {
            let n = r.len() as f64;
            let mut m = [0.0; 4];
            for e in &xs[r] {
                for (mj, x) in m.iter_mut().zip(e.x_pf) {
                    *mj += x / n;
                }
            }
            m
        };
        for (k, range) in [(0, 0..1), (1, 0..2), (2, 0..3), (4, 2..5)] {
            let m = mean(range);
            for (avg, mj) in xs[k].x_avg.iter().zip(m) {
                assert!((avg - mj).abs() < 1e-9 * mj.abs().max(1.0));
            }
        }
    }

    /// NaN and infinities in torque and in pulse width: each is skipped and counted, and the
    /// estimates that follow equal those of a run that never saw them, bit for bit.
    #[test]
    fn non_finite_inputs_are_skipped_and_change_nothing() {
        let bad = [
            (f64::NAN, 1.0),
            (200.0, f64::NAN),
            (f64::INFINITY, 1.0),
            (-f64::INFINITY, 1.0),
            (200.0, f64::INFINITY),
            (0.0, -f64::INFINITY),
        ];
        for pdf in [SensorPdf::Product, SensorPdf::Mixture] {
            let mut s = settings();
            s.pdf = pdf;
            let mut clean = ParticleFilter::new(s.clone(), X0, 5);
            let mut dirty = ParticleFilter::new(s, X0, 5);
            let mut rng = Pcg64Mcg::seed_from_u64(11);
            let noise = Normal::new(0.0, 0.1).unwrap();
            for k in 0..1500 {
                if k % 250 == 40 {
                    for (pw, z) in bad {
                        assert_eq!(dirty.step(pw, z), None, "{pdf:?} pw {pw} z {z}");
                    }
                }
                let pw = pw_at(k);
                let z = model::torque(&X0, pw) + noise.sample(&mut rng);
                let (a, b) = (clean.step(pw, z).unwrap(), dirty.step(pw, z).unwrap());
                assert!(
                    b.tau_pf_nm.is_finite() && b.tau_model_nm.is_finite() && b.ess.is_finite(),
                    "{pdf:?} tick {k}: {b:?}"
                );
                assert_eq!(a, b, "{pdf:?} tick {k}");
            }
            assert_eq!(dirty.skipped(), 6 * bad.len() as u64);
            assert_eq!(clean.skipped(), 0);
        }
    }

    #[test]
    fn the_sensor_pdf_peaks_at_zero_error_and_decays() {
        for pdf in [SensorPdf::Product, SensorPdf::Mixture] {
            let mut s = settings();
            s.pdf = pdf;
            let pf = ParticleFilter::new(s, X0, 1);
            assert!(pf.log_pdf(0.0) > pf.log_pdf(0.1));
            assert!(pf.log_pdf(0.1) > pf.log_pdf(1.0));
            assert_eq!(pf.log_pdf(0.3), pf.log_pdf(-0.3));
            assert!(
                pf.log_pdf(50.0).is_finite(),
                "never -inf: a particle can always recover"
            );
        }
    }
}
