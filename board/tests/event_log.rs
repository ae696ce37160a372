//! The event log's lines parse as JSON with the documented fields, one per change.

mod common;

use common::Rig;
use fes_board::{BoardConfig, Event, EventLine, Reason};
use serde_json::Value;

fn parse(e: &Event) -> serde_json::Map<String, Value> {
    let line = e.to_line();
    let s = line.as_str();
    assert!(
        s.ends_with('\n') && !s[..s.len() - 1].contains('\n'),
        "{s:?}"
    );
    match serde_json::from_str::<Value>(s).unwrap() {
        Value::Object(m) => m,
        v => panic!("not an object: {v}"),
    }
}

#[test]
fn a_session_logs_one_parseable_line_per_change() {
    let mut rig = Rig::new(BoardConfig::default());
    let last = rig.drive_for(8, 55, true);
    while rig.board.state() == fes_board::State::Armed {
        rig.tick();
    }
    // 20, 40, 55 (ramp), then 0 at the watchdog.
    let lines: Vec<_> = rig.events.iter().map(parse).collect();
    assert_eq!(lines.len(), 4);
    let pw: Vec<f64> = lines.iter().map(|m| m["pw_us"].as_f64().unwrap()).collect();
    assert_eq!(pw, [20.0, 40.0, 55.0, 0.0]);
    let reasons: Vec<&str> = lines
        .iter()
        .map(|m| m["reason"].as_str().unwrap())
        .collect();
    assert_eq!(reasons, ["limit", "limit", "command", "watchdog"]);
    let w = &lines[3];
    assert_eq!(w["t_board_us"].as_u64(), Some(last + 30_000));
    assert_eq!(w["last_drive_us"].as_u64(), Some(last));
    assert!(lines[..3].iter().all(|m| !m.contains_key("last_drive_us")));
    assert!(lines.iter().all(|m| m.len() <= 4));
}

#[test]
fn every_reason_and_the_longest_line_fit() {
    for reason in [
        Reason::Command,
        Reason::Watchdog,
        Reason::Limit,
        Reason::Fault,
        Reason::Shutdown,
    ] {
        let e = Event {
            t_board_us: u64::MAX,
            pw_x10us: u16::MAX,
            reason,
            last_drive_us: Some(u64::MAX),
        };
        let m = parse(&e);
        assert_eq!(m["reason"].as_str(), Some(reason.as_str()));
        assert_eq!(m["t_board_us"].as_u64(), Some(u64::MAX));
        assert_eq!(m["pw_us"].as_f64(), Some(6553.5));
        assert!(e.to_line().as_str().len() <= EventLine::CAPACITY);
    }
    let e = Event {
        t_board_us: 123,
        pw_x10us: 1234,
        reason: Reason::Command,
        last_drive_us: None,
    };
    assert_eq!(
        e.to_line().as_str(),
        "{\"t_board_us\":123,\"pw_us\":123.4,\"reason\":\"command\"}\n"
    );
}

#[test]
fn a_full_line_buffer_refuses_rather_than_truncates_silently() {
    use core::fmt::Write;
    let mut line = EventLine::new();
    let long = "x".repeat(EventLine::CAPACITY + 1);
    assert!(line.write_str(&long).is_err());
    assert_eq!(line.as_str(), "");
}
