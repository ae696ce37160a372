//! A recorder killed with SIGKILL loses at most a second of messages, and `recover` turns what
//! it left into a valid file.

use std::process::Command;
use std::time::Duration;

use fes_runtime::clock::{monotonic_ns, sleep_until};
use fes_shared::messages::{Process, Sample, Status, status_flags};
use fes_tests::{Namespace, bin_dir, has_summary, read_recording, write_config};

#[test]
fn after_kill_9_at_most_a_second_is_lost_and_the_file_is_recovered() {
    let _machine = fes_tests::exclusive();
    let ns = Namespace::new("crash");
    let config = write_config(&ns, "crash.toml", "[rt]\nenabled = false\n");
    let (killed, recovered) = (ns.dir.join("killed.mcap"), ns.dir.join("recovered.mcap"));

    let ipc = fes_tests::observer("crash_test", &ns);
    let samples = ipc.publisher::<Sample>().unwrap();
    let statuses = ipc.polled_subscriber::<Status>().unwrap();
    let mut recorder = Command::new(bin_dir().join("fes-recorder"))
        .args([
            "record",
            "--config",
            config.to_str().unwrap(),
            "--namespace",
            &ns.name,
        ])
        .args(["--output", killed.to_str().unwrap(), "--log-level", "warn"])
        .spawn()
        .unwrap();
    let guard_start = std::time::Instant::now();
    'ready: loop {
        while let Some(st) = statuses.try_recv().unwrap() {
            if st.process == Process::Recorder as u32 && st.flags & status_flags::READY != 0 {
                break 'ready;
            }
        }
        assert!(
            guard_start.elapsed() < Duration::from_secs(15),
            "recorder never became ready"
        );
        std::thread::sleep(Duration::from_millis(5));
    }

    // Three seconds of samples at 100 Hz, then SIGKILL while they keep coming.
    let t0 = monotonic_ns();
    let mut kill_ns = 0;
    for k in 0..400u64 {
        sleep_until(t0 + k * 10_000_000);
        let now = monotonic_ns();
        samples
            .publish(Sample {
                seq: k,
                t_sample_ns: now,
                ..Sample::default()
            })
            .unwrap();
        if k == 300 {
            recorder.kill().unwrap();
            kill_ns = monotonic_ns();
        }
    }
    recorder.wait().unwrap();

    let out = Command::new(bin_dir().join("fes-recorder"))
        .args([
            "recover",
            killed.to_str().unwrap(),
            recovered.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "recover failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let rec = read_recording(&recovered);
    assert!(
        has_summary(&recovered),
        "the recovered file must be finished and indexed"
    );
    let last = rec.samples.last().expect("samples survived");
    let lost_s = (kill_ns - last.t_sample_ns) as f64 * 1e-9;
    eprintln!(
        "{} samples recovered; last one {lost_s:.3} s before the kill",
        rec.samples.len()
    );
    assert!(lost_s <= 1.0, "lost {lost_s:.3} s of samples (bound: 1 s)");
    assert!(
        rec.samples
            .iter()
            .enumerate()
            .all(|(i, s)| s.seq == i as u64),
        "recovered samples have gaps"
    );
    drop(samples);
    drop(statuses);
    drop(ipc);
}
