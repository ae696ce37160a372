//! Nothing of ours on the 100 Hz path allocates: one tick of every process (virtual subject,
//! interlock, particle filter, controller, iceoryx2 publish and receive, latency histograms, the
//! 1 Hz status) is run in one thread under an allocator that counts, and after a warm-up the
//! count must be exactly what iceoryx2 0.10 itself needs: its `loan_uninit` puts each sample's
//! small shared state in an `Arc` (one allocation per publish, freed when the sample is sent; a
//! hit in glibc's per-thread cache). Anything beyond that is ours: an allocation on this path is
//! a page fault or an allocator lock away from a missed deadline.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use fes_acquisition_core::device::Device;
use fes_acquisition_core::tick::{Received, TickCore};
use fes_acquisition_core::virtual_subject::VirtualSubject;
use fes_controller_core::control::{Controller, Plan};
use fes_controller_core::protocol::Protocol;
use fes_estimator_core::fit::fit_logistic;
use fes_estimator_core::session::EstimatorSession;
use fes_runtime::clock::monotonic_ns;
use fes_runtime::ipc::Wake;
use fes_runtime::latency::{Hop, Latency};
use fes_runtime::rt::RtReport;
use fes_runtime::status::{Counters, StatusReporter};
use fes_shared::config::Config;
use fes_shared::messages::{Command, Estimate, Process, Sample};
use fes_tests::Namespace;

struct Counting;

thread_local! {
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

// SAFETY: every call is forwarded unchanged to the system allocator; the counter is a
// thread-local Cell, which neither allocates nor locks.
#[allow(unsafe_code)]
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = ALLOCATIONS.try_with(|n| n.set(n.get() + 1));
        // SAFETY: forwarded with the caller's layout.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `System.alloc` with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let _ = ALLOCATIONS.try_with(|n| n.set(n.get() + 1));
        // SAFETY: forwarded unchanged.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations() -> u64 {
    ALLOCATIONS.with(Cell::get)
}

fn check(wake: Wake, tag: &str) {
    let ns = Namespace::new(tag);
    let cfg = Config::default();
    let rt = RtReport {
        sched_fifo: None,
        mlockall: None,
        affinity: None,
    };
    let ipc = fes_tests::observer("alloc_test", &ns).with_wake(wake);
    let samples_out = ipc.publisher::<Sample>().unwrap();
    let samples_in = ipc.subscriber::<Sample>().unwrap();
    let estimates_out = ipc.publisher::<Estimate>().unwrap();
    let estimates_in = ipc.subscriber::<Estimate>().unwrap();
    let commands_out = ipc.publisher::<Command>().unwrap();
    let commands_in = ipc.subscriber::<Command>().unwrap();
    let mut status = StatusReporter::new(&ipc, Process::Acquisition, &rt).unwrap();

    let mut subject = VirtualSubject::new(&cfg.subject, cfg.session.seed);
    // Acquisition's own tick core, as the live loop runs it.
    let mut core = TickCore::new(&cfg, true);
    // The estimator's own per-sample core; the fit it asks for is made at once here (live it is
    // made on the fitter thread), outside the windows that are counted.
    let mut estimator = EstimatorSession::new(&cfg);
    let mut fitted = None;
    let mut controller = Controller::new(Plan::Protocol(Protocol::new(&cfg.protocol)));
    let mut latency = Latency::new();
    let mut counters = Counters::default();

    let t_origin = monotonic_ns();
    let mut next_status = 0;
    let mut publishes = 0u64;
    let mut tick = |k: u64| {
        let now = monotonic_ns();
        let reading = subject.read().unwrap();
        let (sample, _) = core.sense(k, now, &reading);
        samples_out.publish(sample).unwrap();
        samples_in
            .wait(std::time::Duration::from_millis(100))
            .unwrap();
        let sample = samples_in.try_recv().unwrap().expect("sample delivered");
        if estimator.waits_for_fit(sample.seq) {
            let (cycle, fit) = fitted.take().expect("the requested fit");
            estimator.fit_done(cycle, fit);
        }
        let mut step = estimator.step(&sample).unwrap();
        if let Some(cycle) = step.fit_request.take() {
            let fit = fit_logistic(&cycle.points);
            fitted = Some((cycle, fit));
        }
        estimates_out.publish(step.estimate).unwrap();
        estimates_in
            .wait_answer(std::time::Duration::from_millis(100))
            .unwrap();
        let estimate = estimates_in
            .try_recv()
            .unwrap()
            .expect("estimate delivered");
        commands_out
            .publish(controller.step(&sample, Some(&estimate)))
            .unwrap();
        commands_in
            .wait_answer(std::time::Duration::from_millis(100))
            .unwrap();
        let (command, publisher) = commands_in
            .try_recv_with_origin()
            .unwrap()
            .expect("command delivered");
        let received = Received {
            command,
            publisher,
            arrived_ns: monotonic_ns(),
        };
        let settled = core.settle(monotonic_ns(), now + 10_000_000, Some(&received), &reading);
        subject.apply(settled.verdict.drive).unwrap();
        latency.record(Hop::EndToEnd, monotonic_ns() - now);
        counters.ticks = k + 1;
        // Every tick asks; once a second of session time (100 ticks) it publishes.
        let t_status = t_origin + 2_000_000_000 + k * 10_000_000;
        let published_status = t_status >= next_status;
        if published_status {
            next_status = t_status + 1_000_000_000;
        }
        status.tick(t_status, &counters, &latency).unwrap();
        (3 + u64::from(published_status), estimator.calibrated())
    };

    for k in 0..100 {
        tick(k);
    }
    let before = allocations();
    // 1200 ticks: the protocol's first stimulation rising and falling, the calibration cycle
    // being collected, twelve statuses.
    for k in 100..1300 {
        publishes += tick(k).0;
    }
    let during = allocations() - before;
    assert!(publishes >= 3 * 1200 + 11, "{publishes} publishes");
    assert_eq!(
        during, publishes,
        "{during} allocations in 1200 calibrating ticks with {publishes} publishes ({wake:?})"
    );

    // The rest of the first cycle, its fit, the switch to the particle filter.
    let mut k = 1300;
    while !tick(k).1 {
        k += 1;
        assert!(k < 20_000, "not calibrated after {k} ticks");
    }
    // 1200 ticks of the particle filter (and at least one stimulation: rests are 10 s).
    publishes = 0;
    let before = allocations();
    for k in k + 1..k + 1201 {
        publishes += tick(k).0;
    }
    let during = allocations() - before;
    assert_eq!(
        during, publishes,
        "{during} allocations in 1200 calibrated ticks with {publishes} publishes ({wake:?})"
    );
}

#[test]
fn one_tick_of_the_pipeline_allocates_nothing() {
    check(Wake::Event, "alloc_event");
}

#[test]
fn one_tick_with_hybrid_wake_allocates_nothing() {
    check(
        Wake::Hybrid {
            spin: std::time::Duration::from_micros(200),
            period_ns: 10_000_000,
        },
        "alloc_hybrid",
    );
}
