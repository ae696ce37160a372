//! What each piece of a tick costs on its own: the clock read, a histogram record, a publish and
//! its receive through iceoryx2 shared memory (no wake-up: the subscriber is in the same thread),
//! a notification, and the 1 Hz status check. The wake-up of a blocked process, the rest of a
//! hop, is what `fes-bench latency` measures.
//!
//! `cargo bench -p fes-runtime --bench hot_path`

use criterion::{Criterion, criterion_group, criterion_main};

use fes_runtime::clock::monotonic_ns;
use fes_runtime::ipc::Ipc;
use fes_runtime::latency::{Hop, Latency};
use fes_runtime::rt::RtReport;
use fes_runtime::status::{Counters, StatusReporter};
use fes_shared::messages::{Process, Sample};

fn hot_path(c: &mut Criterion) {
    let ns = format!("hp{}", std::process::id());
    // Publisher and subscriber in this one process.
    let ipc = Ipc::open_trusting(
        "hot_path_bench",
        &ns,
        fes_runtime::trust::Trust::own_children(),
    )
    .unwrap();
    let publisher = ipc.publisher::<Sample>().unwrap();
    let subscriber = ipc.subscriber::<Sample>().unwrap();
    let mut latency = Latency::new();
    let rt = RtReport {
        sched_fifo: None,
        mlockall: None,
        affinity: None,
    };
    let mut status = StatusReporter::new(&ipc, Process::Acquisition, &rt).unwrap();
    let counters = Counters::default();

    let mut g = c.benchmark_group("hot_path");
    g.bench_function("monotonic_ns", |b| b.iter(monotonic_ns));
    let mut v = 100_000u64;
    g.bench_function("histogram record", |b| {
        b.iter(|| {
            v = v.wrapping_mul(6364136223846793005).wrapping_add(1) >> 40;
            latency.record(Hop::EndToEnd, v);
        })
    });
    let mut k = 0;
    g.bench_function("publish + notify + receive (same thread)", |b| {
        b.iter(|| {
            k += 1;
            publisher
                .publish(Sample {
                    seq: k,
                    ..Sample::default()
                })
                .unwrap();
            subscriber.clear_wakeups();
            std::hint::black_box(subscriber.try_recv().unwrap())
        })
    });
    status.ready(&counters, &latency).unwrap();
    g.bench_function("status check (publishes once a second)", |b| {
        b.iter(|| status.tick(monotonic_ns(), &counters, &latency).unwrap())
    });
    g.finish();
    drop((publisher, subscriber, status));
    // The bench's shared memory: iceoryx2 removes it with the last port; the management segment
    // is left by design, as for any namespace (see the launcher).
    if let Ok(entries) = std::fs::read_dir("/dev/shm") {
        let prefix = fes_runtime::ipc::file_prefix(&ns);
        for e in entries.flatten() {
            if e.file_name().to_string_lossy().starts_with(&prefix) {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
}

criterion_group!(benches, hot_path);
criterion_main!(benches);
