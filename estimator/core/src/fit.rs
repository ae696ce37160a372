//! Least-squares fit of eq. 1 and the rank correlation the paper reports with it (Fig. 3).

use glam::{DMat4, DVec4};

use fes_shared::model::{self, Params};

/// One calibration point: pulse width (us) and measured torque (N.m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Point {
    pub pw_us: f64,
    pub tau_nm: f64,
}

/// A fitted model and how well it fits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fit {
    pub x: Params,
    pub rmse_nm: f64,
    /// Spearman rank correlation between pulse width and measured torque.
    pub spearman_r: f64,
    pub n_points: usize,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FitError {
    #[error("{got} points are too few to fit eq. 1 (need {need})")]
    TooFewPoints { got: usize, need: usize },
    #[error("the data holds a non-finite value at point {index}")]
    NonFinite { index: usize },
    #[error("the pulse widths do not vary: nothing to fit")]
    NoSpread,
    #[error("no increasing logistic curve fits the data")]
    NoIncreasingFit,
    #[error(
        "the best fit is implausible for the data (a = {a:.3} N.m, d = {d:.1} us): the cycle does not show the curve's top"
    )]
    Implausible { a: f64, d: f64 },
}

fn sse(x: &Params, pts: &[Point]) -> f64 {
    pts.iter()
        .map(|p| (p.tau_nm - model::torque(x, p.pw_us)).powi(2))
        .sum()
}

/// Levenberg-Marquardt from one start; returns the parameters and their squared error.
fn levenberg_marquardt(start: Params, pts: &[Point]) -> (Params, f64) {
    let mut x = start;
    let mut cost = sse(&x, pts);
    let mut lambda = 1e-3;
    for _ in 0..200 {
        let [a, b, _, d] = x;
        let mut jtj = DMat4::ZERO;
        let mut jtr = DVec4::ZERO;
        for p in pts {
            let s = 1.0 / (1.0 + (-b * (p.pw_us - d)).exp());
            let ds = s * (1.0 - s);
            let j = DVec4::new(s, a * ds * (p.pw_us - d), 1.0, -a * ds * b);
            let r = p.tau_nm - (a * s + x[2]);
            jtj += outer(j);
            jtr += j * r;
        }
        let mut improved = false;
        while lambda < 1e12 {
            let mut damped = jtj;
            for i in 0..4 {
                damped.col_mut(i)[i] += lambda * jtj.col(i)[i].max(1e-12);
            }
            if damped.determinant().abs() < 1e-300 {
                lambda *= 10.0;
                continue;
            }
            let step = damped.inverse() * jtr;
            let trial = [x[0] + step.x, x[1] + step.y, x[2] + step.z, x[3] + step.w];
            let trial_cost = sse(&trial, pts);
            if trial_cost.is_finite() && trial_cost < cost {
                let rel = (cost - trial_cost) / cost.max(1e-300);
                x = trial;
                cost = trial_cost;
                lambda = (lambda * 0.3).max(1e-12);
                improved = rel > 1e-12;
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    (x, cost)
}

fn outer(j: DVec4) -> DMat4 {
    DMat4::from_cols(j * j.x, j * j.y, j * j.z, j * j.w)
}

/// Fits eq. 1 by least squares (Levenberg-Marquardt from several starts spread over the data's
/// pulse-width range; the lowest error with a > 0 and b > 0 wins).
pub fn fit_logistic(pts: &[Point]) -> Result<Fit, FitError> {
    const NEED: usize = 5;
    if pts.len() < NEED {
        return Err(FitError::TooFewPoints {
            got: pts.len(),
            need: NEED,
        });
    }
    if let Some(index) = pts
        .iter()
        .position(|p| !(p.pw_us.is_finite() && p.tau_nm.is_finite()))
    {
        return Err(FitError::NonFinite { index });
    }
    let (pw_lo, pw_hi) = pts
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
            (lo.min(p.pw_us), hi.max(p.pw_us))
        });
    if pw_hi - pw_lo <= 0.0 {
        return Err(FitError::NoSpread);
    }
    let (z_lo, z_hi) = pts
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
            (lo.min(p.tau_nm), hi.max(p.tau_nm))
        });
    let span = pw_hi - pw_lo;
    let mut best: Option<(Params, f64)> = None;
    for d_frac in [0.3, 0.5, 0.7, 0.9] {
        for width in [0.1, 0.25, 0.5] {
            let start = [
                (z_hi - z_lo).max(1e-3),
                4.0 / (width * span),
                z_lo,
                pw_lo + d_frac * span,
            ];
            let (x, cost) = levenberg_marquardt(start, pts);
            let increasing = x[0] > 0.0 && x[1] > 0.0 && x.iter().all(|v| v.is_finite());
            if increasing && best.is_none_or(|(_, c)| cost < c) {
                best = Some((x, cost));
            }
        }
    }
    let (x, cost) = best.ok_or(FitError::NoIncreasingFit)?;
    // A curve whose height or midpoint lies far outside what was measured is an extrapolation
    // (typically: the cycle never reached saturation); inverting it would be dangerous.
    let plausible =
        x[0] <= 2.0 * (z_hi - z_lo) + 0.1 && x[3] >= pw_lo && x[3] <= pw_hi + 0.5 * span;
    if !plausible {
        return Err(FitError::Implausible { a: x[0], d: x[3] });
    }
    let pw: Vec<f64> = pts.iter().map(|p| p.pw_us).collect();
    let tau: Vec<f64> = pts.iter().map(|p| p.tau_nm).collect();
    Ok(Fit {
        x,
        rmse_nm: (cost / pts.len() as f64).sqrt(),
        spearman_r: spearman(&pw, &tau),
        n_points: pts.len(),
    })
}

/// Ranks with ties given their average rank (1-based).
fn ranks(v: &[f64]) -> Vec<f64> {
    let mut idx: Vec<usize> = (0..v.len()).collect();
    idx.sort_by(|&i, &j| v[i].total_cmp(&v[j]));
    let mut r = vec![0.0; v.len()];
    let mut i = 0;
    while i < idx.len() {
        let mut j = i;
        while j + 1 < idx.len() && v[idx[j + 1]] == v[idx[i]] {
            j += 1;
        }
        let avg = (i + j) as f64 / 2.0 + 1.0;
        for &k in &idx[i..=j] {
            r[k] = avg;
        }
        i = j + 1;
    }
    r
}

/// Spearman's rank correlation: Pearson's correlation of the ranks (NaN if either is constant).
pub fn spearman(x: &[f64], y: &[f64]) -> f64 {
    assert_eq!(x.len(), y.len());
    let (rx, ry) = (ranks(x), ranks(y));
    let n = x.len() as f64;
    let (mx, my) = (rx.iter().sum::<f64>() / n, ry.iter().sum::<f64>() / n);
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for (a, b) in rx.iter().zip(&ry) {
        sxy += (a - mx) * (b - my);
        sxx += (a - mx).powi(2);
        syy += (b - my).powi(2);
    }
    sxy / (sxx * syy).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};
    use rand_pcg::Pcg64Mcg;

    fn synthetic(x: &Params, noise_nm: f64, seed: u64) -> Vec<Point> {
        let mut rng = Pcg64Mcg::seed_from_u64(seed);
        let n = Normal::new(0.0, noise_nm).unwrap();
        // A protocol-like cycle: ramps to 160..300 us in 20 steps of 15 ticks.
        let mut pts = vec![];
        for peak in [160.0, 200.0, 250.0, 300.0] {
            for step in 1..=20 {
                for _ in 0..15 {
                    let pw = peak * step as f64 / 20.0;
                    pts.push(Point {
                        pw_us: pw,
                        tau_nm: model::torque(x, pw) + n.sample(&mut rng),
                    });
                }
            }
        }
        pts
    }

    #[test]
    fn calibration_recovers_known_parameters_from_noisy_data() {
        let truth = [3.2, 0.035, -0.05, 235.0];
        let fit = fit_logistic(&synthetic(&truth, 0.1, 1)).unwrap();
        let tol = [0.15, 0.004, 0.05, 4.0];
        for i in 0..4 {
            assert!(
                (fit.x[i] - truth[i]).abs() < tol[i],
                "param {i}: {} vs {}",
                fit.x[i],
                truth[i]
            );
        }
        assert!(
            (fit.rmse_nm - 0.1).abs() < 0.02,
            "rmse {} should be the noise level",
            fit.rmse_nm
        );
        // Below threshold the torque is flat noise, so ranks there are random: R well below 1.
        assert!(fit.spearman_r > 0.7, "spearman {}", fit.spearman_r);
    }

    #[test]
    fn noiseless_data_fits_exactly() {
        let truth = [2.5, 0.05, 0.1, 200.0];
        let fit = fit_logistic(&synthetic(&truth, 1e-9, 2)).unwrap();
        assert!(fit.rmse_nm < 1e-6, "rmse {}", fit.rmse_nm);
    }

    #[test]
    fn bad_inputs_are_refused_with_a_reason() {
        let p = |pw, tau| Point {
            pw_us: pw,
            tau_nm: tau,
        };
        assert_eq!(
            fit_logistic(&[p(1.0, 0.0); 3]),
            Err(FitError::TooFewPoints { got: 3, need: 5 })
        );
        assert_eq!(fit_logistic(&[p(100.0, 1.0); 10]), Err(FitError::NoSpread));
        let mut pts = synthetic(&[3.0, 0.03, 0.0, 220.0], 0.05, 3);
        pts[7].tau_nm = f64::NAN;
        assert_eq!(fit_logistic(&pts), Err(FitError::NonFinite { index: 7 }));
        // Only the foot of the curve: any "fit" would be an extrapolation.
        let foot: Vec<Point> = (0..200)
            .map(|i| {
                p(
                    100.0 + i as f64 * 0.5,
                    ((i as f64 * 0.5 - 100.0) / 20.0).exp(),
                )
            })
            .collect();
        assert!(matches!(
            fit_logistic(&foot),
            Err(FitError::Implausible { .. }) | Err(FitError::NoIncreasingFit)
        ));
    }

    #[test]
    fn spearman_of_monotone_and_reversed_data() {
        let x = [1.0, 2.0, 3.0, 4.0, 5.0];
        assert!((spearman(&x, &[1.0, 4.0, 9.0, 16.0, 25.0]) - 1.0).abs() < 1e-12);
        assert!((spearman(&x, &[5.0, 4.0, 3.0, 2.0, 1.0]) + 1.0).abs() < 1e-12);
        // Ties get average ranks: 1, 2.5, 2.5, 4 vs 1, 2, 3, 4.
        let r = spearman(&[1.0, 2.0, 2.0, 3.0], &[1.0, 2.0, 3.0, 4.0]);
        assert!((r - 0.9486832980505138).abs() < 1e-12, "{r}");
    }
}
