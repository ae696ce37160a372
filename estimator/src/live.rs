//! The live estimator: wake on each sample, publish its estimate, calibrate when the first cycle
//! is complete.

use std::sync::mpsc;
use std::time::Duration;

use tracing::{info, warn};

use fes_estimator::calibration::{Calibrator, CycleData, FIT_DELAY_TICKS, disturbed};
use fes_estimator::estimate::{Model, uncalibrated};
use fes_estimator::fit::{Fit, FitError, fit_logistic};
use fes_estimator::input::usable;
use fes_shared::clock::monotonic_ns;
use fes_shared::config::Config;
use fes_shared::ipc::{Ipc, Pub};
use fes_shared::latency::{Hop, Latency};
use fes_shared::messages::{Calibration, Estimate, Process, Sample, sample_flags};
use fes_shared::rt::RtReport;
use fes_shared::shutdown::Shutdown;
use fes_shared::status::{Counters, STATUS_PERIOD_NS, StatusReporter};

/// Longest sleep between checks of the shutdown flag and the status timer.
const IDLE_WAIT: Duration = Duration::from_millis(100);

/// Runs the least-squares fit off the per-sample path: a fit over a cycle takes milliseconds,
/// longer than the budget of one tick.
#[derive(Debug)]
pub struct Fitter {
    jobs: mpsc::Sender<CycleData>,
    results: mpsc::Receiver<(CycleData, Result<Fit, FitError>)>,
}

impl Fitter {
    pub fn spawn() -> Self {
        let (jobs, job_rx) = mpsc::channel::<CycleData>();
        let (res_tx, results) = mpsc::channel();
        std::thread::Builder::new()
            .name("fitter".into())
            .spawn(move || {
                for data in job_rx {
                    let fit = fit_logistic(&data.points);
                    if res_tx.send((data, fit)).is_err() {
                        break;
                    }
                }
            })
            .expect("spawn fitter thread");
        Self { jobs, results }
    }
}

/// How long the estimator waits, at the due sample, for a fit that is not done yet.
const FIT_WAIT: Duration = Duration::from_secs(2);

/// Publishes the calibration of a finished fit, effective from `sample` on; the new model, or
/// None (and a retry on the next cycle) if the fit failed.
fn apply_fit(
    cfg: &Config,
    (cycle, fit): (CycleData, Result<Fit, FitError>),
    sample: &Sample,
    calibrations: &Pub<Calibration>,
) -> anyhow::Result<Option<Model>> {
    let fit = match fit {
        Ok(fit) => fit,
        Err(e) => {
            warn!("calibration failed ({e}); retrying on the next cycle");
            return Ok(None);
        }
    };
    calibrations.publish(cycle.calibration(&fit, sample.seq, sample.t_sample_ns))?;
    let [a, b, c, d] = fit.x;
    info!(
        "calibrated on ticks {}..={} ({} points), effective from tick {}: a={a:.3} N.m b={b:.5} 1/us c={c:.3} N.m d={d:.1} us, RMSE {:.3} N.m, Spearman R {:.3}",
        cycle.first_seq, cycle.last_seq, fit.n_points, sample.seq, fit.rmse_nm, fit.spearman_r
    );
    Ok(Some(Model::new(&cfg.estimator, fit.x, cfg.session.seed)))
}

pub fn run(cfg: &Config, fitter: Fitter, rt: &RtReport, shutdown: &Shutdown) -> anyhow::Result<()> {
    let ipc = Ipc::open("estimator", &cfg.session.namespace)?
        .with_wake(cfg.rt.wake(cfg.device.wall_tick_ns()));
    let samples = ipc.subscriber::<Sample>()?;
    let estimates = ipc.publisher::<Estimate>()?;
    let calibrations = ipc.publisher::<Calibration>()?;
    let mut status = StatusReporter::new(&ipc, Process::Estimator, rt)?;

    let p = &cfg.protocol;
    let mut calibrator = Calibrator::for_protocol(p);
    let min_points = cfg.estimator.calibration_min_points as usize;
    let mut model: Option<Model> = None;
    // The fit of a finished calibration cycle takes effect at a fixed sample, FIT_DELAY_TICKS
    // after the cycle ended, however long the fit thread took: a replay of the session then
    // switches from uncalibrated to calibrated at the same sample and reproduces every estimate.
    let mut fit_due: Option<u64> = None;
    let mut fit_done: Option<(CycleData, Result<Fit, FitError>)> = None;

    let mut latency = Latency::new();
    let mut counters = Counters::default();
    let mut expected_seq: Option<u64> = None;
    let mut next_connection_update = 0;
    status.ready(&counters, &latency)?;
    info!(
        "estimator kind {}; calibrating after {} stimulations",
        cfg.estimator.kind,
        p.peaks_us.len()
    );

    while !shutdown.requested() {
        samples.wait(IDLE_WAIT)?;
        while let Some(sample) = samples.try_recv()? {
            if sample.flags & sample_flags::FINAL != 0 {
                // Acquisition has stopped: the final sample answers no tick.
                continue;
            }
            let woke = monotonic_ns();
            if let Some(e) = expected_seq
                && sample.seq > e
            {
                counters.dropped += sample.seq - e;
            }
            expected_seq = Some(sample.seq + 1);

            if let Some(due) = fit_due
                && sample.seq >= due
            {
                let done = match fit_done.take() {
                    Some(done) => done,
                    None => {
                        // Expected in a lock-step replay (samples come faster than real
                        // time); live it delays this tick's estimate.
                        if sample.flags & sample_flags::REPLAYED != 0 {
                            info!("waiting for the calibration fit (replay runs ahead of it)");
                        } else {
                            warn!(
                                "calibration fit not done {FIT_DELAY_TICKS} ticks after its cycle; waiting for it"
                            );
                        }
                        fitter.results.recv_timeout(FIT_WAIT).map_err(|_| {
                            anyhow::anyhow!(
                                "the calibration fit did not finish within {FIT_WAIT:?}"
                            )
                        })?
                    }
                };
                fit_due = None;
                model = apply_fit(cfg, done, &sample, &calibrations)?;
            }

            if !usable(sample.pw_us, sample.z_nm) {
                // Every estimator skips it (and the estimate says so); count it once here, in
                // whichever phase it came.
                counters.skipped_inputs += 1;
                if counters.skipped_inputs == 1 {
                    warn!(
                        "sample {} has pulse width {} us, torque {} N.m: skipped (the count is in the status)",
                        sample.seq, sample.pw_us, sample.z_nm
                    );
                }
            }
            let estimate = match &mut model {
                Some(m) => m.estimate(&sample),
                None => uncalibrated(&sample),
            };
            let t_pub = estimates.publish(estimate)?;
            latency.record(
                Hop::SampleToEstimate,
                t_pub.saturating_sub(sample.t_sample_ns),
            );
            latency.record(Hop::Compute, t_pub - woke);
            counters.ticks += 1;
            counters.seq = sample.seq;
            counters.t_sample_ns = sample.t_sample_ns;

            if model.is_none()
                && fit_due.is_none()
                && let Some(cycle) = calibrator.step(
                    sample.seq,
                    sample.pw_us,
                    sample.z_nm,
                    disturbed(sample.flags),
                )
            {
                if cycle.points.len() < min_points {
                    warn!(
                        "calibration cycle has {} points (< {min_points}); waiting for the next cycle",
                        cycle.points.len()
                    );
                } else {
                    fitter
                        .jobs
                        .send(cycle)
                        .map_err(|_| anyhow::anyhow!("fitter thread is gone"))?;
                    fit_due = Some(sample.seq + FIT_DELAY_TICKS);
                }
            }
        }

        if fit_due.is_some()
            && fit_done.is_none()
            && let Ok(done) = fitter.results.try_recv()
        {
            fit_done = Some(done);
        }
        let now = monotonic_ns();
        if now >= next_connection_update {
            // Late joiners (the launcher, a restarted controller) get the calibration from history.
            calibrations.update_connections()?;
            next_connection_update = now + STATUS_PERIOD_NS;
        }
        status.tick(now, &counters, &latency)?;
    }

    info!(
        "{} estimates, {} samples missed, {} skipped for a non-finite input",
        counters.ticks, counters.dropped, counters.skipped_inputs
    );
    for line in latency.report() {
        info!("latency {line}");
    }
    status.finish(&counters, &latency)?;
    Ok(())
}
