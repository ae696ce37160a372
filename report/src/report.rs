//! `fes-recorder report`: the paper's figures and a short summary of one recording.
//!
//! - `calibration`: the calibration cycle's points (pulse width, measured torque) with the fitted
//!   eq. 1 curve and Spearman's R (paper Fig. 3);
//! - `torque`: measured torque, the particle filter's estimate and the adapted model's (Figs. 4-6);
//! - `parameters`: the smoothed parameters a, b, c, d over time (Fig. 7);
//! - `stimulation`: pulse width, FES torque and motor torque;
//! - `assist` (assist sessions only): needed against delivered torque, the FES share, the elbow;
//! - `latency`: the hop latencies by percentile;
//! - `summary.md`: duration, ticks, misses, RMSEs, latency percentiles.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use hdrhistogram::Histogram;

use fes_shared::config::TICK_S;
use fes_shared::messages::{
    Command, Estimate, Mode, Process, Sample, command_flags, estimate_flags, sample_flags,
};
use fes_shared::model;

use crate::figures::{self, Corner, Figure, FigureError, Panel, Series};
use crate::hops::HopHistograms;
use fes_recording::reading::SessionLog;

/// Most points a series is drawn with; longer series keep each bucket's minimum and maximum, so
/// peaks survive.
const MAX_POINTS: usize = 4000;

#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error(transparent)]
    Figure(#[from] FigureError),
    #[error("cannot write {path}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("the recording has no samples: nothing to report")]
    Empty,
}

/// Keeps at most `max` points: the minimum and maximum of equal buckets, in time order.
pub fn decimate(points: &[(f64, f64)], max: usize) -> Vec<(f64, f64)> {
    if points.len() <= max || max < 2 {
        return points.to_vec();
    }
    let bucket = points.len().div_ceil(max / 2);
    let mut out = Vec::with_capacity(max + 2);
    for chunk in points.chunks(bucket) {
        let finite = |p: &&(f64, f64)| p.1.is_finite();
        let lo = chunk
            .iter()
            .filter(finite)
            .min_by(|a, b| a.1.total_cmp(&b.1));
        let hi = chunk
            .iter()
            .filter(finite)
            .max_by(|a, b| a.1.total_cmp(&b.1));
        if let (Some(lo), Some(hi)) = (lo, hi) {
            let (first, second) = if lo.0 <= hi.0 { (lo, hi) } else { (hi, lo) };
            out.push(*first);
            if second != first {
                out.push(*second);
            }
        }
    }
    out
}

/// A sample paired with its estimate (if one was recorded).
struct Tick<'a> {
    t_s: f64,
    sample: &'a Sample,
    estimate: Option<&'a Estimate>,
}

fn ticks(log: &SessionLog) -> Vec<Tick<'_>> {
    let first = log.samples.first().map_or(0, |s| s.seq);
    let estimates: BTreeMap<u64, &Estimate> = log.estimates.iter().map(|e| (e.seq, e)).collect();
    log.samples
        .iter()
        .map(|s| Tick {
            t_s: (s.seq - first) as f64 * TICK_S,
            sample: s,
            estimate: estimates.get(&s.seq).copied(),
        })
        .collect()
}

fn calibrated(e: &Estimate) -> bool {
    e.flags & (estimate_flags::UNCALIBRATED | estimate_flags::INVALID) == 0
}

fn rmse(pairs: impl Iterator<Item = (f64, f64)>) -> Option<f64> {
    let (mut sum, mut n) = (0.0, 0usize);
    for (a, b) in pairs.filter(|(a, b)| a.is_finite() && b.is_finite()) {
        sum += (a - b).powi(2);
        n += 1;
    }
    (n > 0).then(|| (sum / n as f64).sqrt())
}

fn calibration_figure(log: &SessionLog) -> Option<Figure> {
    let cal = log.calibrations.last()?;
    let points: Vec<(f64, f64)> = log
        .samples
        .iter()
        .filter(|s| {
            (cal.first_seq..=cal.last_seq).contains(&s.seq)
                && s.flags & sample_flags::STIMULATING != 0
                && s.flags & sample_flags::DISTURBED == 0
        })
        .map(|s| (s.pw_us, s.z_nm))
        .collect();
    let pw_max = points.iter().map(|p| p.0).fold(0.0f64, f64::max).max(1.0);
    let curve: Vec<(f64, f64)> = (0..=200)
        .map(|i| {
            let pw = pw_max * i as f64 / 200.0;
            (pw, model::torque(&cal.x, pw))
        })
        .collect();
    let [a, b, c, d] = cal.x;
    let mut panel = Panel::new("pulse width (us)", "measured FES torque (N.m)")
        .with(Series::dots(
            "calibration samples",
            decimate(&points, MAX_POINTS),
        ))
        .with(Series::line("fitted eq. 1", curve));
    panel.legend = Corner::LowerRight;
    panel.note = Some(format!(
        "Spearman R = {:.3}, RMSE {:.3} N.m, n = {}; a = {a:.3} N.m, b = {b:.4} 1/us, c = {c:.3} N.m, d = {d:.1} us",
        cal.spearman_r, cal.rmse_nm, cal.n_points
    ));
    Some(Figure {
        title: "Calibration: recruitment curve (paper Fig. 3)".into(),
        panels: vec![panel],
    })
}

fn torque_figure(ticks: &[Tick<'_>]) -> Figure {
    let series = |f: &dyn Fn(&Tick<'_>) -> Option<f64>| -> Vec<(f64, f64)> {
        let pts: Vec<(f64, f64)> = ticks.iter().filter_map(|t| Some((t.t_s, f(t)?))).collect();
        decimate(&pts, MAX_POINTS)
    };
    fn est<'a>(t: &Tick<'a>) -> Option<&'a Estimate> {
        t.estimate.filter(|e| calibrated(e))
    }
    let mut panel = Panel::new("session time (s)", "FES torque (N.m)")
        .with(Series::line(
            "measured (eq. 6)",
            series(&|t| Some(t.sample.z_nm)),
        ))
        .with(Series::line(
            "particle filter",
            series(&|t| est(t).map(|e| e.tau_pf_nm)),
        ))
        .with(Series::line(
            "adapted model",
            series(&|t| est(t).map(|e| e.tau_model_nm)),
        ));
    if ticks.iter().any(|t| t.sample.tau_fes_true_nm.is_finite()) {
        panel.series.push(Series::line(
            "true (virtual subject)",
            series(&|t| Some(t.sample.tau_fes_true_nm)),
        ));
    }
    Figure {
        title: "Measured and estimated FES torque (paper Figs. 4-6)".into(),
        panels: vec![panel],
    }
}

fn parameters_figure(ticks: &[Tick<'_>]) -> Figure {
    let names = [
        ("a (N.m)", 0),
        ("b (1/us)", 1),
        ("c (N.m)", 2),
        ("d (us)", 3),
    ];
    let panels = names
        .iter()
        .map(|(name, i)| {
            let pts: Vec<(f64, f64)> = ticks
                .iter()
                .filter_map(|t| {
                    let e = t.estimate.filter(|e| calibrated(e))?;
                    Some((t.t_s, e.x_avg[*i]))
                })
                .collect();
            Panel::new("session time (s)", *name).with(Series::line(
                "smoothed estimate",
                decimate(&pts, MAX_POINTS),
            ))
        })
        .collect();
    Figure {
        title: "Smoothed model parameters (paper Fig. 7)".into(),
        panels,
    }
}

fn stimulation_figure(ticks: &[Tick<'_>]) -> Figure {
    let pts = |f: &dyn Fn(&Sample) -> f64| -> Vec<(f64, f64)> {
        let p: Vec<(f64, f64)> = ticks.iter().map(|t| (t.t_s, f(t.sample))).collect();
        decimate(&p, MAX_POINTS)
    };
    Figure {
        title: "Stimulation and assistance".into(),
        panels: vec![
            Panel::new("session time (s)", "pulse width (us)")
                .with(Series::line("applied pulse width", pts(&|s| s.pw_us))),
            Panel::new("session time (s)", "torque (N.m)")
                .with(Series::line("FES torque, measured", pts(&|s| s.z_nm)))
                .with(Series::line("motor torque", pts(&|s| s.motor_nm))),
        ],
    }
}

/// An assist command with what its period delivered: the torque on the arm at the next sample,
/// FES plus SEA (true FES on the virtual subject, measured by eq. 6 on hardware).
struct Assisted<'a> {
    t_s: f64,
    command: &'a Command,
    next: &'a Sample,
}

impl Assisted<'_> {
    fn delivered_nm(&self) -> f64 {
        let fes = if self.next.tau_fes_true_nm.is_finite() {
            self.next.tau_fes_true_nm
        } else {
            self.next.z_nm
        };
        fes + self.next.tau_a_nm
    }
}

fn assisted(log: &SessionLog) -> Vec<Assisted<'_>> {
    let first = log.samples.first().map_or(0, |s| s.seq);
    let samples: BTreeMap<u64, &Sample> = log.samples.iter().map(|s| (s.seq, s)).collect();
    log.commands
        .iter()
        .filter(|c| c.mode == Mode::Assist as u32)
        .filter_map(|c| {
            Some(Assisted {
                t_s: c.seq.saturating_sub(first) as f64 * TICK_S,
                command: c,
                next: samples.get(&(c.seq + 1))?,
            })
        })
        .collect()
}

fn assist_figure(a: &[Assisted<'_>]) -> Figure {
    let pts = |f: &dyn Fn(&Assisted<'_>) -> f64| -> Vec<(f64, f64)> {
        let p: Vec<(f64, f64)> = a.iter().map(|x| (x.t_s, f(x))).collect();
        decimate(&p, MAX_POINTS)
    };
    Figure {
        title: "Assist-as-needed".into(),
        panels: vec![
            Panel::new("session time (s)", "torque (N.m)")
                .with(Series::line("needed", pts(&|x| x.command.needed_nm)))
                .with(Series::line(
                    "delivered (FES + SEA)",
                    pts(&|x| x.delivered_nm()),
                ))
                .with(Series::line(
                    "FES target",
                    pts(&|x| x.command.fes_target_nm),
                )),
            Panel::new("session time (s)", "FES share").with(Series::line(
                "commanded share",
                pts(&|x| x.command.fes_share),
            )),
            Panel::new("session time (s)", "elbow (rad)")
                .with(Series::line("elbow angle", pts(&|x| x.next.elbow_rad))),
        ],
    }
}

fn assist_summary(a: &[Assisted<'_>]) -> String {
    let mut md = String::from("\n## Assist\n\n");
    let peak = a
        .iter()
        .map(|x| x.command.needed_nm.abs())
        .fold(0.0, f64::max);
    let err = rmse(a.iter().map(|x| (x.command.needed_nm, x.delivered_nm())));
    let rests = a
        .windows(2)
        .filter(|w| {
            w[0].command.flags & command_flags::FES_REST == 0
                && w[1].command.flags & command_flags::FES_REST != 0
        })
        .count()
        + usize::from(
            a.first()
                .is_some_and(|x| x.command.flags & command_flags::FES_REST != 0),
        );
    let stim = a.iter().filter(|x| x.next.pw_us > 0.0).count() as f64 * TICK_S;
    let truth = a.iter().any(|x| x.next.tau_fes_true_nm.is_finite());
    md += "| | |\n| --- | --- |\n";
    let _ = writeln!(md, "| exercise time | {:.1} s |", a.len() as f64 * TICK_S);
    let _ = writeln!(
        md,
        "| RMSE needed vs delivered ({}) | {} |",
        if truth {
            "true FES + SEA"
        } else {
            "measured FES + SEA"
        },
        err.map_or("-".into(), |r| format!(
            "{r:.3} N.m ({:.1}% of the peak need {peak:.2} N.m)",
            100.0 * r / peak
        ))
    );
    let _ = writeln!(md, "| stimulation while assisting | {stim:.1} s |");
    let _ = writeln!(md, "| FES rests (fatigue management) | {rests} |");
    md
}

fn us(h: &Histogram<u64>, q: f64) -> String {
    if h.is_empty() {
        "-".into()
    } else if q >= 1.0 {
        format!("{:.1}", h.max() as f64 / 1e3)
    } else {
        format!("{:.1}", h.value_at_quantile(q) as f64 / 1e3)
    }
}

fn summary(log: &SessionLog, source: &Path, ticks: &[Tick<'_>], h: &HopHistograms) -> String {
    let mut md = session_table(log, source, ticks);
    md += &estimation_table(log, ticks);
    md += &latency_table(h);
    let assist = assisted(log);
    if !assist.is_empty() {
        md += &assist_summary(&assist);
    }
    md += "\nFigures: calibration, torque, parameters, stimulation, latency";
    md += if assist.is_empty() { "" } else { ", assist" };
    md += " (each .png and .svg).\n";
    md
}

/// The session's facts: who, what software, how long, misses, trips, what the recorder missed.
fn session_table(log: &SessionLog, source: &Path, ticks: &[Tick<'_>]) -> String {
    let mut md = String::new();
    let session = log.metadata.get("session");
    let meta = |k: &str| {
        session
            .and_then(|m| m.get(k))
            .map_or("-", String::as_str)
            .to_owned()
    };
    let _ = writeln!(md, "# Session report: {}\n", source.display());
    let _ = writeln!(md, "| | |\n| --- | --- |");
    let _ = writeln!(md, "| subject | {} |", meta("subject_id"));
    let _ = writeln!(md, "| seed | {} |", meta("seed"));
    let _ = writeln!(
        md,
        "| software | {} ({}) |",
        meta("software_version"),
        meta("git_revision")
    );
    let _ = writeln!(md, "| device source | {} |", meta("device_source"));
    let session_s = ticks.last().map_or(0.0, |t| t.t_s + TICK_S);
    let wall_s = match (log.samples.first(), log.samples.last()) {
        (Some(a), Some(b)) => (b.t_sample_ns - a.t_sample_ns) as f64 * 1e-9,
        _ => 0.0,
    };
    let _ = writeln!(md, "| session time | {session_s:.1} s |");
    let _ = writeln!(md, "| wall time | {wall_s:.1} s |");
    let _ = writeln!(md, "| samples | {} |", log.samples.len());
    let acq = log.final_status(Process::Acquisition);
    let misses = acq.map_or_else(
        || {
            log.samples
                .iter()
                .filter(|s| s.flags & sample_flags::DEADLINE_MISSED != 0)
                .count() as u64
        },
        |s| s.deadline_misses,
    );
    let _ = writeln!(md, "| deadline misses | {misses} |");
    if let Some(s) = acq {
        let _ = writeln!(md, "| late wake-ups (machine) | {} |", s.late_wakeups);
        let _ = writeln!(md, "| interlock trips | {} |", s.interlock_trips);
    }
    if let Some(s) = log.final_status(Process::Estimator) {
        let _ = writeln!(
            md,
            "| samples skipped by the estimator (non-finite input) | {} |",
            s.skipped_inputs
        );
    }
    let stim_s = log.samples.iter().filter(|s| s.pw_us > 0.0).count() as f64 * TICK_S;
    let _ = writeln!(md, "| stimulation time | {stim_s:.1} s |");
    let _ = writeln!(md, "| recording finished | {} |", log.finished);
    if let Some(r) = log.metadata.get("recorder") {
        let missing: u64 = r
            .iter()
            .filter(|(k, _)| k.ends_with("_missing"))
            .filter_map(|(_, v)| v.parse::<u64>().ok())
            .sum();
        let _ = writeln!(md, "| messages the recorder missed | {missing} |");
    }
    md
}

/// The calibration and the estimators' errors over the calibrated ticks.
fn estimation_table(log: &SessionLog, ticks: &[Tick<'_>]) -> String {
    let mut md = String::new();
    let _ = writeln!(md, "\n## Estimation (calibrated ticks)\n");
    if let Some(c) = log.calibrations.last() {
        let [a, b, cc, d] = c.x;
        let _ = writeln!(
            md,
            "Calibration: a = {a:.3} N.m, b = {b:.5} 1/us, c = {cc:.3} N.m, d = {d:.1} us; RMSE {:.3} N.m, Spearman R {:.3}, {} points.\n",
            c.rmse_nm, c.spearman_r, c.n_points
        );
    } else {
        let _ = writeln!(md, "No calibration in this recording.\n");
    }
    let cal: Vec<(&Sample, &Estimate)> = ticks
        .iter()
        .filter_map(|t| Some((t.sample, t.estimate.filter(|e| calibrated(e))?)))
        .collect();
    type Pair<'a> = (&'a Sample, &'a Estimate);
    let row = |name: &str, f: &dyn Fn(&Pair<'_>) -> (f64, f64)| {
        rmse(cal.iter().map(f)).map_or(format!("| {name} | - |\n"), |r| {
            format!("| {name} | {r:.3} N.m |\n")
        })
    };
    md += "| RMSE | |\n| --- | --- |\n";
    md += &row("particle filter vs measured", &|(s, e)| {
        (e.tau_pf_nm, s.z_nm)
    });
    md += &row("adapted model vs measured", &|(s, e)| {
        (e.tau_model_nm, s.z_nm)
    });
    if cal.iter().any(|(s, _)| s.tau_fes_true_nm.is_finite()) {
        md += &row("particle filter vs true", &|(s, e)| {
            (e.tau_pf_nm, s.tau_fes_true_nm)
        });
        md += &row("adapted model vs true", &|(s, e)| {
            (e.tau_model_nm, s.tau_fes_true_nm)
        });
    }
    md
}

/// Per-hop latency percentiles.
fn latency_table(h: &HopHistograms) -> String {
    let mut md = String::new();
    let _ = writeln!(md, "\n## Latency (us)\n");
    md += "| hop | n | p50 | p99 | p99.9 | max |\n| --- | --- | --- | --- | --- | --- |\n";
    for (name, hist) in [
        ("end to end", &h.end_to_end),
        ("sample -> estimate", &h.sample_to_estimate),
        ("estimate -> command", &h.estimate_to_command),
    ] {
        let _ = writeln!(
            md,
            "| {name} | {} | {} | {} | {} | {} |",
            hist.len(),
            us(hist, 0.5),
            us(hist, 0.99),
            us(hist, 0.999),
            us(hist, 1.0)
        );
    }
    md
}

/// Writes every figure (PNG and SVG) and `summary.md` into `out`; returns the files written.
pub fn write_report(
    log: &SessionLog,
    source: &Path,
    out: &Path,
) -> Result<Vec<PathBuf>, ReportError> {
    if log.samples.is_empty() {
        return Err(ReportError::Empty);
    }
    std::fs::create_dir_all(out).map_err(|source| ReportError::Write {
        path: out.into(),
        source,
    })?;
    let ticks = ticks(log);
    let h = HopHistograms::from_log(log);
    let mut figs = vec![
        ("torque", torque_figure(&ticks)),
        ("parameters", parameters_figure(&ticks)),
        ("stimulation", stimulation_figure(&ticks)),
        (
            "latency",
            figures::latency_figure(
                "Hop latencies by percentile".into(),
                &[
                    ("end to end (sample to command)", &h.end_to_end),
                    ("sample -> estimate", &h.sample_to_estimate),
                    ("estimate -> command", &h.estimate_to_command),
                ],
            ),
        ),
    ];
    if let Some(f) = calibration_figure(log) {
        figs.insert(0, ("calibration", f));
    }
    let assist = assisted(log);
    if !assist.is_empty() {
        figs.push(("assist", assist_figure(&assist)));
    }
    let mut written = Vec::new();
    for (name, fig) in &figs {
        written.extend(figures::write(fig, &out.join(name))?);
    }
    let md = out.join("summary.md");
    std::fs::write(&md, summary(log, source, &ticks, &h)).map_err(|source| ReportError::Write {
        path: md.clone(),
        source,
    })?;
    written.push(md);
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decimation_keeps_the_extremes_in_time_order() {
        let pts: Vec<(f64, f64)> = (0..10_000)
            .map(|i| (i as f64, if i == 7777 { 100.0 } else { (i % 10) as f64 }))
            .collect();
        let d = decimate(&pts, 100);
        assert!(d.len() <= 102, "{}", d.len());
        assert!(d.contains(&(7777.0, 100.0)));
        assert!(d.windows(2).all(|w| w[0].0 < w[1].0));
        assert_eq!(decimate(&pts[..50], 100).len(), 50);
    }

    #[test]
    fn rmse_skips_non_finite_pairs() {
        let r = rmse([(1.0, 0.0), (f64::NAN, 5.0), (3.0, 3.0)].into_iter()).unwrap();
        assert!((r - (0.5f64).sqrt()).abs() < 1e-12);
        assert_eq!(rmse(std::iter::empty()), None);
    }
}
