//! Time of one step of the adaptive kind (eight activation-lag models and the static one, the
//! default bank), on a ramp like the protocol's.
//!
//! `cargo bench -p fes-estimator --bench adaptive_step`; the brief's bound is 2 us.

use criterion::{Criterion, criterion_group, criterion_main};

use fes_estimator_core::adaptive::AdaptiveModel;
use fes_shared::config::Adaptive;
use fes_shared::model;

fn adaptive_step(c: &mut Criterion) {
    let x0 = [2.5, 0.035, 0.0, 200.0];
    let mut m = AdaptiveModel::new(&Adaptive::default(), x0);
    let mut k = 0u64;
    c.bench_function("adaptive_step", |b| {
        b.iter(|| {
            k += 1;
            let pw = (k % 300) as f64;
            std::hint::black_box(m.step(pw, model::torque(&x0, pw)))
        })
    });
}

criterion_group!(benches, adaptive_step);
criterion_main!(benches);
