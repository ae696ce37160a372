//! The pure pieces chained as the pipeline chains them, without processes: the protocol drives
//! the virtual subject, eq. 6 measures it, the calibrator collects the first cycle and the fit
//! must describe the subject's real recruitment curve.

use fes_acquisition_core::device::{Device, Drive};
use fes_acquisition_core::torque::MeasuredTorque;
use fes_acquisition_core::virtual_subject::VirtualSubject;
use fes_controller_core::protocol::Protocol;
use fes_estimator_core::calibration::Calibrator;
use fes_estimator_core::fit::fit_logistic;
use fes_shared::config::Config;
use fes_shared::model;

#[test]
fn the_first_cycle_calibrates_a_model_of_the_subject() {
    let cfg = Config::default();
    let protocol = Protocol::new(&cfg.protocol);
    let mut subject = VirtualSubject::new(&cfg.subject, cfg.session.seed);
    let mut eq6 = MeasuredTorque::new(&cfg.subject);
    let mut calibrator = Calibrator::new(cfg.protocol.peaks_us.len(), 500, 8192);

    let mut cycle = None;
    let mut pw = 0.0;
    let mut peak_true: f64 = 0.0;
    for k in 0..protocol.cycle_ticks() + 1000 {
        let reading = subject.read().unwrap();
        peak_true = peak_true.max(reading.tau_fes_true_nm);
        let z = eq6.step(&reading).z_nm;
        if let Some(c) = calibrator.step(k, pw, z, false) {
            cycle = Some(c);
            break;
        }
        pw = protocol.at(k).pw_us;
        subject.apply(Drive::stimulation(pw)).unwrap();
    }
    let cycle = cycle.expect("the first cycle completes within one cycle time");
    let fit = fit_logistic(&cycle.points).unwrap();
    eprintln!(
        "fit {:?}, RMSE {:.3} N.m, Spearman R {:.3}, {} points",
        fit.x, fit.rmse_nm, fit.spearman_r, fit.n_points
    );

    // The model's saturation is in the subject's range, its threshold where Ding's is (~131 us),
    // and at the highest peak it predicts roughly the torque the subject really produced.
    let top = model::torque(&fit.x, 300.0);
    assert!(
        (top - peak_true).abs() < 0.35 * peak_true,
        "model {top:.2} N.m at 300 us, subject peaked at {peak_true:.2}"
    );
    assert!(
        model::torque(&fit.x, 100.0) < 0.25,
        "no torque expected below threshold"
    );
    assert!(fit.rmse_nm < 0.4, "RMSE {}", fit.rmse_nm);
    assert!(fit.spearman_r > 0.5, "Spearman R {}", fit.spearman_r);
}
