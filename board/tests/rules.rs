//! One test per rule of the board's safety core, each breaking the rule on purpose.

mod common;

use common::{Call, Rig, drive, hello};
use fes_board::{BoardConfig, Motor, Reason, State, TripReason};
use fes_link::{BoardState, Drive, DriveFlags, FaultFlags, Frame, NackReason};

/// Fast slew so a test reaches its pulse width in one step unless it tests the ramp.
fn quick() -> BoardConfig {
    BoardConfig {
        slew_up_us_per_10ms: 500,
        ..BoardConfig::default()
    }
}

#[test]
fn boots_unarmed_with_the_stimulator_off_and_stays_off_without_arm() {
    let mut rig = Rig::new(quick());
    assert_eq!(
        rig.board.hardware().calls[..2],
        [Call::Pw(0), Call::Motor(Motor::Hold)],
        "stimulator off before the motor, at boot"
    );
    assert_eq!(rig.board.state(), State::Unarmed);
    rig.drive_for(5, 200, false);
    assert_eq!(rig.pw_us(), 0.0, "a Drive without ARM applied from Unarmed");
    let (r, _) = rig.next_reading();
    assert_eq!(r.state, BoardState::Unarmed);
    assert_eq!(r.counters.drives_accepted, 5);
}

#[test]
fn watchdog_fires_exactly_at_watchdog_time_after_the_last_valid_drive() {
    let mut rig = Rig::new(quick());
    let last = rig.drive_for(20, 200, true);
    assert_eq!(rig.pw_us(), 200.0);
    let w = 30_000;
    // Silence: tick on, one ms at a time, and find the tick that stopped stimulation.
    while rig.t_us < last + w {
        rig.tick();
        assert_eq!(
            rig.pw_us(),
            200.0,
            "stopped early at t = {}",
            rig.t_us - 1000
        );
    }
    rig.tick();
    assert_eq!(rig.pw_us(), 0.0, "not stopped at last drive + watchdog");
    assert_eq!(rig.board.hardware().pw.x10us(), 0);
    let e = *rig.events.last().unwrap();
    assert_eq!(e.reason, Reason::Watchdog);
    assert_eq!(e.t_board_us, last + w);
    assert_eq!(e.last_drive_us, Some(last));
    assert_eq!(rig.board.state(), State::Tripped(TripReason::Watchdog));
    assert_eq!(rig.board.motor(), Motor::Hold);
    let (r, _) = rig.next_reading();
    assert_eq!(r.state, BoardState::Tripped);
    assert!(r.fault_flags.contains(FaultFlags::LINK_WATCHDOG));
}

#[test]
fn watchdog_runs_on_board_time_between_drives_not_on_ticks() {
    // Drives arriving between 1 kHz ticks: the watchdog fires on the first tick at or past
    // last + watchdog, i.e. within one sample period of it.
    let mut rig = Rig::new(quick());
    rig.drive_for(3, 100, true);
    let (r, t) = rig.next_reading();
    let t_drive = t + 400;
    rig.frame(t_drive, &drive(r.seq, 100, DriveFlags::NONE));
    while rig.board.state() == State::Armed {
        rig.tick();
    }
    let e = *rig.events.last().unwrap();
    assert_eq!(e.last_drive_us, Some(t_drive));
    assert!(e.t_board_us >= t_drive + 30_000 && e.t_board_us < t_drive + 31_000);
}

#[test]
fn a_watchdog_trip_latches_until_arm() {
    let mut rig = Rig::new(quick());
    rig.drive_for(5, 200, true);
    while rig.board.state() == State::Armed {
        rig.tick();
    }
    // The host comes back without ARM: valid Drives, accepted, and still no stimulation.
    rig.drive_for(10, 200, false);
    assert_eq!(rig.pw_us(), 0.0, "a valid Drive without ARM left the latch");
    assert_eq!(rig.board.state(), State::Tripped(TripReason::Watchdog));
    // ARM leaves it.
    rig.drive_for(1, 200, true);
    assert_eq!(rig.board.state(), State::Armed);
    assert_eq!(rig.pw_us(), 200.0);
}

#[test]
fn arm_ramps_from_zero_at_the_slew_limit() {
    let mut rig = Rig::new(BoardConfig::default()); // 20 us per 10 ms
    let (r, t_arm) = rig.next_reading();
    rig.frame(t_arm, &drive(r.seq, 100, DriveFlags::ARM));
    assert_eq!(rig.pw_us(), 20.0, "first step at ARM");
    assert_eq!(rig.events.last().unwrap().reason, Reason::Limit);
    // Keep asking for 100 us every Reading; record the pulse width at every 1 kHz tick.
    let mut at = Vec::new();
    for _ in 0..60 {
        let t = rig.t_us;
        if let Some(r) = rig.tick() {
            rig.frame(t, &drive(r.seq, 100, DriveFlags::NONE));
        }
        at.push((t - t_arm, rig.pw_us()));
    }
    for (dt, pw) in at {
        let steps = 1 + dt / 10_000;
        let expect = (20 * steps).min(100) as f32;
        assert_eq!(pw, expect, "{dt} us after ARM");
    }
    let reasons: Vec<_> = rig.events.iter().map(|e| e.reason).collect();
    assert_eq!(
        reasons,
        [
            Reason::Limit,
            Reason::Limit,
            Reason::Limit,
            Reason::Limit,
            Reason::Command
        ]
    );
}

#[test]
fn re_arm_after_a_trip_ramps_from_zero() {
    let mut rig = Rig::new(BoardConfig::default());
    rig.drive_for(10, 60, true);
    assert_eq!(rig.pw_us(), 60.0);
    while rig.board.state() == State::Armed {
        rig.tick();
    }
    rig.drive_for(1, 60, true);
    assert_eq!(
        rig.pw_us(),
        20.0,
        "re-armed at the old pulse width, not from 0"
    );
}

#[test]
fn a_fall_is_applied_at_once() {
    let mut rig = Rig::new(quick());
    rig.drive_for(3, 300, true);
    let (r, t) = rig.next_reading();
    rig.frame(t, &drive(r.seq, 100, DriveFlags::NONE));
    assert_eq!(rig.pw_us(), 100.0);
    assert_eq!(rig.board.hardware().pw.x10us(), 1000);
    assert_eq!(rig.events.last().unwrap().reason, Reason::Command);
}

#[test]
fn a_drive_above_the_ceiling_is_rejected_and_changes_nothing() {
    let config = BoardConfig {
        pw_ceiling_us: 250,
        slew_up_us_per_10ms: 250,
        ..BoardConfig::default()
    };
    let mut rig = Rig::new(config);
    rig.drive_for(2, 250, true);
    assert_eq!(rig.pw_us(), 250.0, "the ceiling itself is allowed");
    let (r, t) = rig.next_reading();
    let before = r.counters;
    let out = rig.frame(
        t,
        &Frame::Drive(Drive {
            seq: r.seq,
            pw_x10us: 2501,
            motor_mnm: 0,
            flags: DriveFlags::NONE,
        }),
    );
    assert_eq!(rig.pw_us(), 250.0);
    match out.frame {
        Some(Frame::Nack(n)) => assert_eq!(n.reason, NackReason::BadValue),
        other => panic!("no Nack: {other:?}"),
    }
    let (r, _) = rig.next_reading();
    assert_eq!(r.counters.drives_rejected, before.drives_rejected + 1);
    assert_eq!(r.counters.drives_accepted, before.drives_accepted);
    assert!(rig.board.hardware().calls.iter().all(|c| match c {
        Call::Pw(x) => *x <= 2500,
        Call::Motor(_) => true,
    }));
}

#[test]
fn the_hard_ceiling_is_the_most_any_board_applies() {
    assert_eq!(fes_board::HARD_PW_CEILING_US, 500);
    let mut rig = Rig::new(quick());
    rig.drive_for(2, 500, true);
    assert_eq!(rig.pw_us(), 500.0);
    let (r, t) = rig.next_reading();
    rig.frame(t, &drive(r.seq, 501, DriveFlags::NONE));
    assert_eq!(rig.pw_us(), 500.0);
    assert_eq!(rig.board.state(), State::Armed);
}

/// The host caps its torque at the motor limit BoardInfo announces: that torque itself is
/// applied, either sign, and one mN.m more is rejected.
#[test]
fn the_announced_motor_limit_is_accepted_and_one_mnm_more_rejected() {
    let mut rig = Rig::new(BoardConfig {
        motor_max_nm: 4.5,
        ..quick()
    });
    let Some(Frame::BoardInfo(info)) = rig.replies.first().copied() else {
        panic!("no BoardInfo for the Hello: {:?}", rig.replies);
    };
    assert_eq!(info.motor_max_mnm, 4_500);
    let max = i32::try_from(info.motor_max_mnm).unwrap();
    for (mnm, accepted) in [
        (max, true),
        (-max, true),
        (max + 1, false),
        (-max - 1, false),
    ] {
        let (r, t) = rig.next_reading();
        let out = rig.frame(
            t,
            &Frame::Drive(Drive {
                seq: r.seq,
                pw_x10us: 0,
                motor_mnm: mnm,
                flags: DriveFlags::MOTOR_TORQUE | DriveFlags::ARM,
            }),
        );
        assert_eq!(out.frame.is_none(), accepted, "{mnm} mN.m: {:?}", out.frame);
    }
    // The last accepted torque is in force; the rejected ones changed nothing.
    assert_eq!(rig.board.motor(), Motor::Torque { mnm: -max });
}

/// Every kind of bad Drive: rejected, counted, nacked with its reason, and none feeds the
/// watchdog, which fires at the last *valid* Drive + watchdog while bad ones keep coming.
#[test]
fn bad_drives_are_rejected_counted_and_do_not_feed_the_watchdog() {
    let mut rig = Rig::new(quick());
    let last_valid = rig.drive_for(3, 200, true);
    let mut nacks = Vec::new();
    let mut previous_seq = rig.readings.last().unwrap().seq;
    while rig.board.state() == State::Armed {
        let t = rig.t_us;
        let Some(r) = rig.tick() else { continue };
        let bad = [
            drive(r.seq.wrapping_sub(1), 200, DriveFlags::NONE), // the one before: stale
            drive(r.seq + 1, 200, DriveFlags::NONE),             // from the future
            Frame::Drive(Drive {
                seq: r.seq,
                pw_x10us: 2000,
                motor_mnm: 10_001, // beyond motor_max_nm = 10
                flags: DriveFlags::MOTOR_TORQUE,
            }),
        ];
        for f in &bad {
            if let Some(Frame::Nack(n)) = rig.frame(t, f).frame {
                nacks.push(n.reason);
            }
        }
        assert_ne!(r.seq, previous_seq);
        previous_seq = r.seq;
    }
    let e = *rig.events.last().unwrap();
    assert_eq!(e.reason, Reason::Watchdog);
    assert_eq!(e.last_drive_us, Some(last_valid));
    assert_eq!(e.t_board_us, last_valid + 30_000);
    assert_eq!(nacks.len(), 9, "3 Readings x 3 bad Drives");
    assert!(nacks.contains(&NackReason::StaleSeq));
    assert!(nacks.contains(&NackReason::BadValue));
    let (r, _) = rig.next_reading();
    assert_eq!(r.counters.drives_rejected, 9);
    assert_eq!(r.counters.drives_accepted, 3);
}

#[test]
fn a_second_drive_for_the_same_reading_is_rejected() {
    let mut rig = Rig::new(quick());
    rig.drive_for(2, 100, true);
    let (r, t) = rig.next_reading();
    rig.frame(t, &drive(r.seq, 100, DriveFlags::NONE));
    let out = rig.frame(t + 1, &drive(r.seq, 300, DriveFlags::NONE));
    assert_eq!(rig.pw_us(), 100.0);
    assert!(matches!(out.frame, Some(Frame::Nack(n)) if n.reason == NackReason::DuplicateSeq));
}

#[test]
fn drives_before_hello_are_rejected() {
    let mut board = common::board(quick());
    let mut t = 0;
    let r = loop {
        if let Some(Frame::Reading(r)) = board.tick_1khz(t).frame {
            break r;
        }
        t += 1000;
    };
    let out = board.on_frame(t, &drive(r.seq, 100, DriveFlags::ARM));
    assert!(matches!(out.frame, Some(Frame::Nack(n)) if n.reason == NackReason::NoSession));
    assert_eq!(board.state(), State::Unarmed);
    assert!(
        matches!(board.on_frame(t, &hello(1)).frame, Some(Frame::BoardInfo(i)) if i.nonce == 1)
    );
    assert!(
        board
            .on_frame(t, &drive(r.seq, 100, DriveFlags::ARM))
            .frame
            .is_none()
    );
    assert_eq!(board.state(), State::Armed);
}

#[test]
fn stop_latches_pulse_width_zero_and_wins_over_arm() {
    let mut rig = Rig::new(quick());
    rig.drive_for(3, 200, true);
    let (r, t) = rig.next_reading();
    rig.frame(t, &drive(r.seq, 200, DriveFlags::STOP | DriveFlags::ARM));
    assert_eq!(rig.pw_us(), 0.0);
    assert_eq!(rig.events.last().unwrap().reason, Reason::Shutdown);
    assert_eq!(rig.board.state(), State::Tripped(TripReason::Shutdown));
    rig.drive_for(3, 200, false);
    assert_eq!(rig.pw_us(), 0.0, "STOP did not latch");
    let (r, _) = rig.next_reading();
    assert!(r.fault_flags.contains(FaultFlags::SHUTDOWN));
}

#[test]
fn an_implausible_sample_trips_with_the_stimulator_off_first() {
    let mut rig = Rig::new(quick());
    rig.drive_for(3, 200, true);
    let (r, t) = rig.next_reading();
    rig.frame(
        t,
        &Frame::Drive(Drive {
            seq: r.seq,
            pw_x10us: 2000,
            motor_mnm: 1500,
            flags: DriveFlags::MOTOR_TORQUE,
        }),
    );
    assert_eq!(rig.board.motor(), Motor::Torque { mnm: 1500 });
    rig.board.hardware_mut().sensor_fails_at_us = Some(rig.t_us);
    let calls_before = rig.board.hardware().calls.len();
    rig.tick();
    assert_eq!(rig.pw_us(), 0.0);
    assert_eq!(rig.events.last().unwrap().reason, Reason::Fault);
    assert_eq!(
        rig.board.hardware().calls[calls_before..],
        [Call::Pw(0), Call::Motor(Motor::Hold)]
    );
    assert_eq!(rig.board.state(), State::Tripped(TripReason::Sensor));
}

#[test]
fn hello_starts_a_new_session_unarmed() {
    let mut rig = Rig::new(quick());
    rig.drive_for(3, 200, true);
    rig.frame(rig.t_us, &hello(9));
    assert_eq!(rig.pw_us(), 0.0);
    assert_eq!(rig.board.state(), State::Unarmed);
}

#[test]
fn ten_samples_are_averaged_into_each_reading() {
    let mut rig = Rig::new(quick());
    let (r0, t0) = rig.next_reading();
    assert_eq!(t0, 10_000);
    assert_eq!(r0.seq, 0);
    assert_eq!(r0.t_board_us, 10_000);
    assert_eq!(r0.samples, 10);
    // Samples at ms 0..9 with elbow = 0.001 * ms: mean 0.0045.
    assert!((r0.elbow_rad - 0.0045).abs() < 1e-7, "{}", r0.elbow_rad);
    assert!((r0.sea_deflection_rad + 0.00045).abs() < 1e-8);
    assert_eq!(r0.truth_fes_nm, 1.5);
    let (r1, t1) = rig.next_reading();
    assert_eq!((r1.seq, t1, r1.samples), (1, 20_000, 10));
    assert!((r1.elbow_rad - 0.0145).abs() < 1e-7, "{}", r1.elbow_rad);
    // Readings are paced by board time: a gap in the ticks (an emulator's stall) shows as a
    // skipped seq and fewer samples, never as a compressed tick.
    // Tick 2 has had its sample at 20 ms when the ticks stop until 46 ms.
    rig.t_us += 25_000;
    let (r2, t2) = rig.next_reading();
    assert_eq!((r2.seq, t2, r2.samples), (2, 46_000, 1));
    assert!((r2.elbow_rad - 0.020).abs() < 1e-7, "{}", r2.elbow_rad);
    let (r4, t4) = rig.next_reading();
    assert_eq!(
        (r4.seq, t4, r4.samples),
        (4, 50_000, 4),
        "samples at 46..49 ms"
    );
}

#[test]
fn slew_limited_ticks_are_flagged() {
    let mut rig = Rig::new(BoardConfig::default());
    rig.drive_for(1, 100, true);
    let (r, _) = rig.next_reading();
    assert!(r.fault_flags.contains(FaultFlags::PW_LIMITED));
    rig.drive_for(6, 100, false);
    let (r, _) = rig.next_reading();
    assert!(!r.fault_flags.contains(FaultFlags::PW_LIMITED));
    assert_eq!(r.applied_pw_x10us, 1000);
}

/// After a trip or a new session the ramp starts at the ARM itself, even when the last step of
/// the previous ramp was less than 10 ms before (the limit is on a ramp's rise, not a delay on
/// re-arming).
#[test]
fn the_first_step_after_a_trip_or_hello_comes_with_the_arm() {
    for via_hello in [false, true] {
        let mut rig = Rig::new(BoardConfig::default());
        let (r, t) = rig.next_reading();
        rig.frame(t, &drive(r.seq, 100, DriveFlags::ARM)); // 20 us
        let (r, t) = rig.next_reading(); // the tick's own step: 40 us
        assert_eq!(rig.pw_us(), 40.0);
        if via_hello {
            rig.frame(t + 500, &hello(3));
        } else {
            rig.board.hardware_mut().sensor_fails_at_us = Some(rig.t_us);
            rig.tick();
            rig.board.hardware_mut().sensor_fails_at_us = None;
        }
        assert_eq!(rig.pw_us(), 0.0);
        rig.frame(t + 1_500, &drive(r.seq, 100, DriveFlags::ARM));
        assert_eq!(rig.pw_us(), 20.0, "via hello: {via_hello}");
    }
}
