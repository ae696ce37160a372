//! Both wake-up modes deliver: a subscriber wakes for a message that is already there or arrives
//! while it waits, and never returns early from a wait with nothing to receive.

use std::time::{Duration, Instant};

use fes_runtime::ipc::Wake;
use fes_shared::messages::Sample;
use fes_tests::Namespace;

fn check(wake: Wake, tag: &str) {
    let ns = Namespace::new(tag);
    let ipc = fes_tests::observer("wake_test", &ns).with_wake(wake);
    let publisher = ipc.publisher::<Sample>().unwrap();
    let subscriber = ipc.subscriber::<Sample>().unwrap();

    // Nothing to receive: the wait lasts its whole timeout, also in hybrid (spin shorter than it).
    let start = Instant::now();
    subscriber.wait(Duration::from_millis(20)).unwrap();
    assert!(
        start.elapsed() >= Duration::from_millis(20),
        "{wake:?} returned early"
    );
    assert!(subscriber.try_recv().unwrap().is_none());

    // A message already there: the wait returns at once, well before its 5 s timeout.
    publisher
        .publish(Sample {
            seq: 1,
            ..Sample::default()
        })
        .unwrap();
    let start = Instant::now();
    subscriber.wait(Duration::from_secs(5)).unwrap();
    assert!(
        start.elapsed() < Duration::from_secs(4),
        "{wake:?} slept on a message"
    );
    assert_eq!(subscriber.try_recv().unwrap().map(|s| s.seq), Some(1));

    // A message that arrives during the wait, once during the spin and once after it.
    for delay in [Duration::ZERO, Duration::from_millis(5)] {
        let start = Instant::now();
        let received = std::sync::atomic::AtomicBool::new(false);
        std::thread::scope(|s| {
            s.spawn(|| {
                // iceoryx2 ports stay on their thread: this one gets a node of its own.
                let ipc = fes_tests::observer("wake_test_peer", &ns);
                let publisher = ipc.publisher::<Sample>().unwrap();
                std::thread::sleep(delay);
                publisher
                    .publish(Sample {
                        seq: 2,
                        ..Sample::default()
                    })
                    .unwrap();
                // A sample lives in its publisher's memory: keep it until it has been read.
                while !received.load(std::sync::atomic::Ordering::Acquire)
                    && start.elapsed() < Duration::from_secs(5)
                {
                    std::thread::sleep(Duration::from_millis(1));
                }
            });
            let mut got = None;
            while got.is_none() && start.elapsed() < Duration::from_secs(4) {
                subscriber.wait(Duration::from_secs(5)).unwrap();
                got = subscriber.try_recv().unwrap();
            }
            received.store(true, std::sync::atomic::Ordering::Release);
            assert_eq!(got.map(|s| s.seq), Some(2), "{wake:?}, delay {delay:?}");
        });
    }
}

#[test]
fn event_wake_delivers() {
    check(Wake::Event, "wake_event");
}

#[test]
fn hybrid_wake_delivers() {
    check(
        Wake::Hybrid {
            spin: Duration::from_micros(200),
            period_ns: 0,
        },
        "wake_hybrid",
    );
}

/// A periodic topic: the wait blocks until shortly before the next message is due, and still
/// wakes for one that comes early (delay 0) or late (5 ms after a 3 ms period).
#[test]
fn hybrid_wake_on_a_periodic_topic_delivers() {
    check(
        Wake::Hybrid {
            spin: Duration::from_micros(200),
            period_ns: 3_000_000,
        },
        "wake_periodic",
    );
}
