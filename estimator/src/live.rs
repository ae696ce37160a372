//! The live estimator: wake on each sample, publish its estimate, calibrate when the first cycle
//! is complete.

use std::sync::mpsc;
use std::time::Duration;

use tracing::{info, warn};

use fes_estimator_core::calibration::{CycleData, FIT_DELAY_TICKS};
use fes_estimator_core::fit::{Fit, FitError, fit_logistic};
use fes_estimator_core::session::{Calibrated, EstimatorSession, Step};
use fes_runtime::clock::monotonic_ns;
use fes_runtime::ipc::{Ipc, Pub};
use fes_runtime::latency::{Hop, Latency};
use fes_runtime::rt::RtReport;
use fes_runtime::shutdown::Shutdown;
use fes_runtime::status::{Counters, STATUS_PERIOD_NS, StatusReporter};
use fes_shared::config::Config;
use fes_shared::messages::{Calibration, Estimate, Process, Sample, sample_flags};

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

/// Publishes the calibration that took effect at `sample`, before its estimate, so that the
/// controller has it when the first calibrated estimate arrives.
fn publish_calibration(
    c: &Calibrated,
    sample: &Sample,
    calibrations: &Pub<Calibration>,
) -> anyhow::Result<()> {
    calibrations.publish(c.calibration)?;
    let fit = &c.fit;
    let [a, b, cc, d] = fit.x;
    info!(
        "calibrated on ticks {}..={} ({} points), effective from tick {}: a={a:.3} N.m b={b:.5} 1/us c={cc:.3} N.m d={d:.1} us, RMSE {:.3} N.m, Spearman R {:.3}",
        c.first_seq, c.last_seq, fit.n_points, sample.seq, fit.rmse_nm, fit.spearman_r
    );
    Ok(())
}

/// Acts on the rest of what one sample's step asks and reports: send a cycle to the fitter,
/// count a skipped input, log a failed calibration.
fn report_step(
    step: &mut Step,
    sample: &Sample,
    fitter: &Fitter,
    counters: &mut Counters,
) -> anyhow::Result<()> {
    if let Some(e) = &step.fit_failed {
        warn!("calibration failed ({e}); retrying on the next cycle");
    }
    if let Some(n) = step.too_few_points {
        warn!("calibration cycle has {n} points (too few); waiting for the next cycle");
    }
    if step.skipped_input {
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
    if let Some(cycle) = step.fit_request.take() {
        fitter
            .jobs
            .send(cycle)
            .map_err(|_| anyhow::anyhow!("fitter thread is gone"))?;
    }
    Ok(())
}

/// Blocks until the pending fit's result comes back, for the sample at which it takes effect.
fn wait_for_fit(
    fitter: &Fitter,
    sample: &Sample,
    session: &mut EstimatorSession,
) -> anyhow::Result<()> {
    // Expected in a lock-step replay (samples come faster than real time); live it delays this
    // tick's estimate.
    if sample.flags & sample_flags::REPLAYED != 0 {
        info!("waiting for the calibration fit (replay runs ahead of it)");
    } else {
        warn!("calibration fit not done {FIT_DELAY_TICKS} ticks after its cycle; waiting for it");
    }
    let (cycle, fit) = fitter
        .results
        .recv_timeout(FIT_WAIT)
        .map_err(|_| anyhow::anyhow!("the calibration fit did not finish within {FIT_WAIT:?}"))?;
    session.fit_done(cycle, fit);
    Ok(())
}

pub fn run(cfg: &Config, fitter: Fitter, rt: &RtReport, shutdown: &Shutdown) -> anyhow::Result<()> {
    let ipc = Ipc::open("estimator", &cfg.session.namespace)?.with_wake(
        fes_runtime::ipc::Wake::from_config(&cfg.rt, cfg.device.wall_tick_ns()),
    );
    let samples = ipc.subscriber::<Sample>()?;
    let estimates = ipc.publisher::<Estimate>()?;
    let calibrations = ipc.publisher::<Calibration>()?;
    let mut status = StatusReporter::new(&ipc, Process::Estimator, rt)?;

    let mut session = EstimatorSession::new(cfg);
    let mut latency = Latency::new();
    let mut counters = Counters::default();
    let mut expected_seq: Option<u64> = None;
    let mut next_connection_update = 0;
    status.ready(&counters, &latency)?;
    info!(
        "estimator kind {}; calibrating after {} stimulations",
        cfg.estimator.kind,
        cfg.protocol.peaks_us.len()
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

            if session.waits_for_fit(sample.seq) {
                wait_for_fit(&fitter, &sample, &mut session)?;
            }
            let mut step = session.step(&sample)?;
            if let Some(c) = &step.calibrated {
                publish_calibration(c, &sample, &calibrations)?;
            }
            let t_pub = estimates.publish(step.estimate)?;
            latency.record(
                Hop::SampleToEstimate,
                t_pub.saturating_sub(sample.t_sample_ns),
            );
            latency.record(Hop::Compute, t_pub - woke);
            counters.ticks += 1;
            counters.seq = sample.seq;
            counters.t_sample_ns = sample.t_sample_ns;

            report_step(&mut step, &sample, &fitter, &mut counters)?;
        }

        if session.fit_pending()
            && let Ok((cycle, fit)) = fitter.results.try_recv()
        {
            session.fit_done(cycle, fit);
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
