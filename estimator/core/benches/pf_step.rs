//! Time of one particle-filter step against the number of particles, in the build the processor
//! runs (`pf_step`: AVX2 where it has it) and in the baseline build (`pf_step_baseline`, SSE2 on
//! x86-64): the two give the same bits, so this is only the price of the wider instructions.
//!
//! `cargo bench -p fes-estimator-core --bench pf_step`; the paper's filter has N = 50.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};

use fes_estimator_core::particle_filter::{ParticleFilter, PfSettings};
use fes_estimator_core::pf_kernel::Code;
use fes_shared::config::ParticleFilter as PfConfig;
use fes_shared::model;

fn pf_step(c: &mut Criterion) {
    let x0 = [2.5, 0.035, 0.0, 200.0];
    for (name, code) in [
        ("pf_step", Code::detect()),
        ("pf_step_baseline", Code::Baseline),
    ] {
        let mut group = c.benchmark_group(name);
        for n in [50usize, 500, 5000, 50_000] {
            let settings = PfSettings::from_config(&PfConfig {
                particles: n,
                ..PfConfig::default()
            });
            let mut pf = ParticleFilter::with_code(settings, x0, 1, code)
                .expect("the processor runs the code it detected, and the baseline");
            let mut k = 0u64;
            group.throughput(Throughput::Elements(n as u64));
            group.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
                b.iter(|| {
                    // A ramp like the protocol's, with the model's own torque as the measurement.
                    k += 1;
                    let pw = (k % 300) as f64;
                    std::hint::black_box(pf.step(pw, model::torque(&x0, pw)))
                })
            });
        }
        group.finish();
    }
}

criterion_group!(benches, pf_step);
criterion_main!(benches);
