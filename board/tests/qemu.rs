//! The real firmware under QEMU 7.2 (netduinoplus2 = STM32F405): handshake, Drives at a pulse
//! width, a corrupted frame, then silence; the board's own event log must show pulse width 0
//! for the watchdog within `link_watchdog_ms` + 1 ms of board time after the last valid Drive.
//!
//! Needs the firmware ELF (`cd firmware && cargo build --release`) and QEMU
//! (`firmware/qemu/fetch.sh`); without either it prints a line starting `SKIPPED` and passes.
//! Paths can be overridden with `FES_FIRMWARE_ELF` and `FES_QEMU`. QEMU is not real time, so
//! every assertion counts board ticks and board time; wall time only bounds a hang.

use std::io::{Read, Write};
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use fes_link::{
    BoardInfo, BoardKind, BoardState, Decoder, Drive, DriveFlags, FaultFlags, Frame, Hello,
    MAX_FRAME_LEN, PROTOCOL_VERSION, Reading, encode,
};
use serde_json::Value;

/// A hang guard, not a timing assertion: the whole exchange takes a few seconds of host time.
const HANG_GUARD: Duration = Duration::from_secs(60);

fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

fn path_from(var: &str, default: PathBuf) -> PathBuf {
    std::env::var_os(var).map_or(default, PathBuf::from)
}

/// QEMU running the firmware, its link socket connected; killed and its files removed on drop.
struct Emulator {
    child: Child,
    dir: PathBuf,
    link: UnixStream,
    decoder: Decoder,
    pending: Vec<Frame>,
    started: Instant,
}

impl Drop for Emulator {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

impl Emulator {
    fn start(qemu: &Path, elf: &Path) -> Self {
        let dir = std::env::temp_dir().join(format!(
            "fes-board-qemu-{}-{}",
            std::process::id(),
            Instant::now().elapsed().as_nanos()
        ));
        std::fs::create_dir_all(&dir).unwrap();
        let sock = dir.join("link.sock");
        // The arguments of firmware/qemu/run.sh, spelled out so the test needs no shell.
        let child = Command::new(qemu)
            .args([
                "-M",
                "netduinoplus2",
                "-nographic",
                "-monitor",
                "none",
                "-kernel",
            ])
            .arg(elf)
            .arg("-chardev")
            .arg(format!(
                "socket,id=link,path={},server=on,wait=on",
                sock.display()
            ))
            .args(["-serial", "chardev:link", "-serial"])
            .arg(format!("file:{}", dir.join("events.jsonl").display()))
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("start QEMU");
        let started = Instant::now();
        let mut emulator = None;
        let mut child = Some(child);
        while started.elapsed() < HANG_GUARD {
            if let Ok(link) = UnixStream::connect(&sock) {
                link.set_read_timeout(Some(Duration::from_millis(200)))
                    .unwrap();
                emulator = Some(Self {
                    child: child.take().unwrap(),
                    dir: dir.clone(),
                    link,
                    decoder: Decoder::new(),
                    pending: Vec::new(),
                    started,
                });
                break;
            }
            if let Some(status) = child.as_mut().unwrap().try_wait().unwrap() {
                let mut err = String::new();
                let _ = child.unwrap().stderr.unwrap().read_to_string(&mut err);
                let _ = std::fs::remove_dir_all(&dir);
                panic!("QEMU exited ({status}) before its link socket came up: {err}");
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        emulator.unwrap_or_else(|| panic!("QEMU's link socket did not come up"))
    }

    fn send(&mut self, f: &Frame) {
        let mut buf = [0u8; MAX_FRAME_LEN];
        let n = encode(f, &mut buf).unwrap();
        self.link.write_all(&buf[..n]).unwrap();
    }

    /// The next frame from the board (decode errors fail the test: the board sends only good
    /// frames on a lossless line).
    fn next(&mut self) -> Frame {
        let mut buf = [0u8; 256];
        loop {
            if !self.pending.is_empty() {
                return self.pending.remove(0);
            }
            assert!(
                self.started.elapsed() < HANG_GUARD,
                "QEMU stalled: no frame for a long time"
            );
            let n = match self.link.read(&mut buf) {
                Ok(0) => panic!("QEMU closed the link"),
                Ok(n) => n,
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => continue,
                Err(e) if e.kind() == std::io::ErrorKind::TimedOut => continue,
                Err(e) => panic!("link read: {e}"),
            };
            for &b in &buf[..n] {
                match self.decoder.push(b) {
                    Some(Ok(f)) => self.pending.push(f),
                    Some(Err(e)) => panic!("bad frame from the board: {e}"),
                    None => {}
                }
            }
        }
    }

    fn next_reading(&mut self) -> Reading {
        loop {
            match self.next() {
                Frame::Reading(r) => return r,
                Frame::Nack(_) => {}
                other => panic!("unexpected frame {other:?}"),
            }
        }
    }

    fn events(&self) -> Vec<serde_json::Map<String, Value>> {
        let text = std::fs::read_to_string(self.dir.join("events.jsonl")).unwrap_or_default();
        text.lines()
            .map(|l| match serde_json::from_str(l) {
                Ok(Value::Object(m)) => m,
                other => panic!("event log line {l:?} is not a JSON object: {other:?}"),
            })
            .collect()
    }
}

fn drive(seq: u32, pw_us: u16, flags: DriveFlags) -> Frame {
    Frame::Drive(Drive {
        seq,
        pw_x10us: pw_us * 10,
        motor_mnm: 0,
        flags,
    })
}

#[test]
fn firmware_under_qemu_stops_stimulation_at_the_link_watchdog() {
    let root = repo_root();
    let elf = path_from(
        "FES_FIRMWARE_ELF",
        root.join("firmware/target/thumbv7em-none-eabihf/release/fes-firmware"),
    );
    let qemu = path_from("FES_QEMU", root.join("target/qemu/qemu-system-arm"));
    for (what, p) in [("firmware ELF", &elf), ("QEMU", &qemu)] {
        if !p.exists() {
            // CI sets FES_REQUIRE_QEMU once it has built the firmware and fetched QEMU: then a
            // missing one is a failure, never a silent pass. Elsewhere (a plain `cargo test`)
            // the skip is said.
            assert!(
                std::env::var_os("FES_REQUIRE_QEMU").is_none(),
                "FES_REQUIRE_QEMU is set but there is no {what} at {}",
                p.display()
            );
            // Straight to stderr: the harness captures println!, and a skip must be seen.
            let _ = std::io::Write::write_fmt(
                &mut std::io::stderr(),
                format_args!(
                    "SKIPPED firmware_under_qemu: no {what} at {}\n",
                    p.display()
                ),
            );
            return;
        }
    }
    let mut emu = Emulator::start(&qemu, &elf);

    // Handshake: the board sends Readings from boot; the host sends Hello until BoardInfo comes
    // (bytes that arrive before the firmware has set up its USART are lost), every 5 Readings.
    let nonce = 0x5EED_0001;
    let hello = Frame::Hello(Hello {
        protocol_version: PROTOCOL_VERSION,
        host_version: [0, 1, 0],
        nonce,
    });
    let mut info = None;
    for i in 0..200 {
        if i % 5 == 0 {
            emu.send(&hello);
        }
        if let Frame::BoardInfo(b) = emu.next() {
            if b.nonce == nonce {
                info = Some(b);
                break;
            }
        }
    }
    let info: BoardInfo = info.expect("no BoardInfo after 200 frames of Hello");
    assert_eq!(info.protocol_version, PROTOCOL_VERSION);
    assert_eq!(info.board_kind, BoardKind::QemuEmulation);
    assert_eq!((info.tick_us, info.samples_per_tick), (10_000, 10));
    // The firmware runs fes-board's default limits: 10 N.m for the motor.
    assert_eq!(info.motor_max_mnm, 10_000);
    let watchdog_us = u64::from(info.link_watchdog_ms) * 1000;
    let pw_us: u16 = 200;
    assert!(pw_us <= info.pw_ceiling_us);

    // Drives: answer every Reading at 200 us (ARM first, and again if QEMU's host stalls made
    // the board trip, which a loaded machine can do), for 150 Readings; once the ramp is done,
    // a corrupted Drive asking 400 us goes before the good one.
    let mut reading_t = std::collections::HashMap::new(); // seq -> t_board_us
    let mut sent = 0u32;
    let mut corrupted_at = None;
    let mut spurious_trips = 0;
    let mut prev_seq = None;
    let mut errors_before = 0;
    for i in 0..150 {
        let r = emu.next_reading();
        if let Some(p) = prev_seq {
            assert_eq!(
                r.seq,
                p + 1,
                "Readings not one per 10 ms tick of board time"
            );
        }
        prev_seq = Some(r.seq);
        reading_t.insert(r.seq, r.t_board_us);
        assert!(r.applied_pw_x10us <= pw_us * 10, "{r:?}");
        assert_eq!(r.samples, 10, "{r:?}");
        assert!(
            r.elbow_rad.is_finite() && r.truth_fes_nm.is_finite(),
            "{r:?}"
        );
        let arm = r.state != BoardState::Armed;
        if arm && i > 0 {
            spurious_trips += 1;
        }
        if i == 100 {
            errors_before = u32::from(r.counters.crc_errors) + u32::from(r.counters.framing_errors);
            let mut buf = [0u8; MAX_FRAME_LEN];
            let n = encode(&drive(r.seq, 400, DriveFlags::NONE), &mut buf).unwrap();
            buf[n / 2] ^= 0x10;
            emu.link.write_all(&buf[..n]).unwrap();
            corrupted_at = Some(r.seq);
        }
        let flags = if arm {
            DriveFlags::ARM
        } else {
            DriveFlags::NONE
        };
        emu.send(&drive(r.seq, pw_us, flags));
        sent += 1;
    }

    // Silence: the board must trip by itself.
    let mut tripped = None;
    for _ in 0..100 {
        let r = emu.next_reading();
        if r.state == BoardState::Tripped {
            tripped = Some(r);
            break;
        }
        assert!(r.applied_pw_x10us <= pw_us * 10, "{r:?}");
    }
    let r = tripped.expect("the board kept stimulating through 1 s of silence");
    assert!(r.fault_flags.contains(FaultFlags::LINK_WATCHDOG), "{r:?}");
    assert_eq!(r.applied_pw_x10us, 0);
    // The last accepted Drive answered one of the last Readings of the driving phase (a Drive
    // that QEMU's host delivered late is rejected as stale; the test allows two of those).
    let last_seq = r.last_drive_seq;
    assert!(last_seq + 3 >= prev_seq.unwrap(), "{r:?}");
    let last_reading_t = reading_t[&last_seq];
    let errors_after = u32::from(r.counters.crc_errors) + u32::from(r.counters.framing_errors);
    assert!(
        errors_after > errors_before,
        "the corrupted frame was not counted: {r:?}"
    );
    println!(
        "board: {} Drives sent, {} accepted, {} rejected (late), {spurious_trips} re-arms, \
         corrupted frame at seq {corrupted_at:?}; tripped in Reading {}",
        sent, r.counters.drives_accepted, r.counters.drives_rejected, r.seq
    );

    // The event log: every line parses; the pulse width never exceeded the Drives' 200 us (the
    // corrupted 400 us never applied); the last line is the watchdog's, at most watchdog + 1 ms
    // of board time after the last accepted Drive, which arrived before the next Reading left.
    let deadline = Instant::now() + Duration::from_secs(5);
    let events = loop {
        let ev = emu.events();
        if ev
            .last()
            .is_some_and(|m| m["reason"] == "watchdog" && m["pw_us"] == 0.0)
            || Instant::now() > deadline
        {
            break ev;
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    assert!(!events.is_empty(), "no event log");
    for m in &events {
        let pw = m["pw_us"].as_f64().unwrap();
        assert!(pw <= f64::from(pw_us), "{m:?}");
        let reason = m["reason"].as_str().unwrap();
        assert!(
            ["command", "watchdog", "limit", "fault", "shutdown"].contains(&reason),
            "{m:?}"
        );
        if reason == "watchdog" {
            let t = m["t_board_us"].as_u64().unwrap();
            let last = m["last_drive_us"].as_u64().unwrap();
            assert!(
                t - last >= watchdog_us && t - last <= watchdog_us + 1000,
                "watchdog {} us after the last valid Drive: {m:?}",
                t - last
            );
        }
    }
    let w = events.last().unwrap();
    assert_eq!(w["reason"], "watchdog", "{events:?}");
    assert_eq!(w["pw_us"], 0.0);
    let last_drive_us = w["last_drive_us"].as_u64().unwrap();
    assert!(
        (last_reading_t..last_reading_t + 10_000).contains(&last_drive_us),
        "the last valid Drive (answering Reading {last_seq} at {last_reading_t} us) was \
         stamped {last_drive_us} us"
    );
    let ramp: Vec<f64> = events
        .iter()
        .take(10)
        .map(|m| m["pw_us"].as_f64().unwrap())
        .collect();
    assert_eq!(ramp[0], f64::from(info.slew_up_us_per_10ms), "{events:?}");
    println!(
        "event log: {} lines, watchdog at t_board_us {} = last Drive + {} us",
        events.len(),
        w["t_board_us"],
        w["t_board_us"].as_u64().unwrap() - last_drive_us
    );
}
