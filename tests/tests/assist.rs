//! An assist session through the real processes: `config/assist.toml` at ten times real time.
//! The controller calibrates with the protocol's first cycle, then assists flexion-extension:
//! the motor is torque-controlled, the arm moves through the exercise's range, FES helps in the
//! flexion half, and what the subject receives (true FES plus SEA torque) is what was needed.

use std::time::Duration;

use fes_shared::config::Config;
use fes_shared::messages::{Mode, command_flags, sample_flags};
use fes_tests::{Launch, Namespace, exclusive, read_recording, write_config};

#[test]
fn an_assist_session_calibrates_then_moves_the_arm_with_fes_and_motor() {
    let _machine = exclusive();
    let ns = Namespace::new("assist");
    let shipped = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/assist.toml"),
    )
    .unwrap();
    let config = write_config(
        &ns,
        "assist.toml",
        &format!("{shipped}\n[device]\ntime_scale = 10.0\n"),
    );
    let cfg = Config::load(&config).unwrap();
    // About 52 s of calibration, then about 90 s of exercise (15 periods).
    let run = Launch::start(&ns, &config, 14.0).wait(Duration::from_secs(90));
    assert!(run.status.success(), "session failed:\n{}", run.stderr);
    let rec = read_recording(&run.recording());

    let cal = rec.calibrations.last().expect("the session calibrated");
    let start = rec
        .commands
        .iter()
        .find(|c| c.mode == Mode::Assist as u32)
        .unwrap_or_else(|| panic!("assist never started:\n{}", run.stderr))
        .seq;
    assert!(start >= cal.seq, "assist before calibration");
    assert!(
        rec.commands
            .iter()
            .filter(|c| c.seq < start)
            .all(|c| c.mode == Mode::Protocol as u32 && c.flags & command_flags::CALIBRATING != 0),
        "before assist the protocol calibrates"
    );

    // Skip the first period: the arm starts where the protocol left it.
    let period_ticks = (cfg.assist.period_s / 0.01) as u64;
    let exercise: Vec<_> = rec
        .samples
        .iter()
        .filter(|s| s.seq > start + period_ticks)
        .collect();
    assert!(
        exercise.len() as u64 > 8 * period_ticks,
        "only {} exercise samples",
        exercise.len()
    );
    let torque_driven = exercise
        .iter()
        .filter(|s| s.flags & sample_flags::MOTOR_TORQUE != 0)
        .count();
    assert!(
        torque_driven as f64 > 0.95 * exercise.len() as f64,
        "motor torque-controlled in {torque_driven} of {} samples",
        exercise.len()
    );
    let (lo, hi) = exercise.iter().fold((f64::MAX, f64::MIN), |(lo, hi), s| {
        (lo.min(s.elbow_rad), hi.max(s.elbow_rad))
    });
    let a = &cfg.assist;
    let range = a.max_angle_rad - a.min_angle_rad;
    assert!(
        lo < a.min_angle_rad + 0.1 * range && hi > a.max_angle_rad - 0.1 * range,
        "the arm moved over {lo:.2}..{hi:.2} rad, the exercise is {}..{} rad",
        a.min_angle_rad,
        a.max_angle_rad
    );
    let stimulating = exercise.iter().filter(|s| s.pw_us > 0.0).count();
    assert!(
        stimulating as u64 > 2 * period_ticks,
        "FES on in only {stimulating} exercise samples"
    );
    assert!(exercise.iter().all(|s| s.pw_us <= cfg.safety.pw_max_us));

    // Command k's needed torque against what the subject got over its period (sample k+1).
    let by_seq: std::collections::HashMap<u64, _> =
        rec.samples.iter().map(|s| (s.seq, s)).collect();
    let (mut sq, mut n, mut peak) = (0.0, 0usize, 0.0f64);
    for c in rec
        .commands
        .iter()
        .filter(|c| c.seq > start + period_ticks && c.mode == Mode::Assist as u32)
    {
        if let Some(next) = by_seq.get(&(c.seq + 1)) {
            sq += (c.needed_nm - (next.tau_fes_true_nm + next.tau_a_nm)).powi(2);
            n += 1;
            peak = peak.max(c.needed_nm.abs());
        }
    }
    let rmse = (sq / n as f64).sqrt();
    assert!(
        rmse <= 0.1 * peak,
        "delivered torque RMSE {rmse:.3} N.m against a peak need of {peak:.2} N.m"
    );

    // The report adds the assist figure and section.
    let report_dir = ns.dir.join("report");
    fes_tests::report(&run.recording(), &report_dir);
    let png = std::fs::read(report_dir.join("assist.png")).unwrap();
    assert!(png.starts_with(b"\x89PNG") && png.len() > 10_000);
    let summary = std::fs::read_to_string(report_dir.join("summary.md")).unwrap();
    assert!(
        summary.contains("## Assist")
            && summary.contains("RMSE needed vs delivered (true FES + SEA)"),
        "{summary}"
    );
    assert!(ns.leftover_files().is_empty(), "{:?}", ns.leftover_files());
}
