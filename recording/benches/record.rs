//! How many messages per second the recorder can write: a session's mix (a sample, an estimate
//! and a command per tick), zstd-compressed chunks, a flush every 50 ticks (the 500 ms flush at
//! 100 Hz), into a file in the temp directory.
//!
//! `cargo bench -p fes-recording --bench record`

use criterion::{Criterion, Throughput, criterion_group, criterion_main};

use fes_recording::recording::Recording;
use fes_shared::messages::{Command, Estimate, Sample};

const TICKS: u64 = 10_000;

fn record(c: &mut Criterion) {
    let dir = std::env::temp_dir().join(format!("fes-record-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("bench.mcap");
    let mut group = c.benchmark_group("record");
    group.sample_size(10);
    group.throughput(Throughput::Elements(3 * TICKS));
    for compression in ["zstd", "none"] {
        group.bench_function(format!("{compression}, 3 messages per tick"), |b| {
            b.iter(|| {
                // A recording is never overwritten: each iteration writes a new file.
                let _ = std::fs::remove_file(&path);
                let mut rec = Recording::create(&path, compression.parse().unwrap(), 0).unwrap();
                let mut samples = rec.add_channel::<Sample>().unwrap();
                let mut estimates = rec.add_channel::<Estimate>().unwrap();
                let mut commands = rec.add_channel::<Command>().unwrap();
                for k in 0..TICKS {
                    let t = k * 10_000_000;
                    let x = (k as f64 * 0.01).sin();
                    let s = Sample {
                        seq: k,
                        t_sample_ns: t,
                        t_publish_ns: t + 20_000,
                        pw_us: 150.0 + 100.0 * x,
                        z_nm: x,
                        tau_g_nm: 0.7 + 0.001 * x,
                        ..Sample::default()
                    };
                    rec.write(&mut samples, &s).unwrap();
                    let e = Estimate {
                        seq: k,
                        t_sample_ns: t,
                        t_publish_ns: t + 100_000,
                        tau_pf_nm: x * 0.98,
                        x_avg: [2.3, 0.035, 0.01, 195.0 + x],
                        ..Estimate::default()
                    };
                    rec.write(&mut estimates, &e).unwrap();
                    let cmd = Command {
                        seq: k,
                        t_sample_ns: t,
                        t_publish_ns: t + 130_000,
                        pw_us: s.pw_us,
                        ..Command::default()
                    };
                    rec.write(&mut commands, &cmd).unwrap();
                    if k % 50 == 49 {
                        rec.flush().unwrap();
                    }
                }
                rec.finish().unwrap();
            })
        });
    }
    group.finish();
    let bytes = std::fs::metadata(&path).map_or(0, |m| m.len());
    eprintln!(
        "last file: {} bytes for {TICKS} ticks = {:.1} MiB per hour at 100 Hz",
        bytes,
        bytes as f64 / TICKS as f64 * 360_000.0 / (1024.0 * 1024.0)
    );
    let _ = std::fs::remove_dir_all(&dir);
}

criterion_group!(benches, record);
criterion_main!(benches);
