//! `fes-board-sim` end to end over its pty, talked to with fes-link as a host would: the
//! handshake, a second of Drives with ARM at 200 us, then silence: the board's own watchdog
//! stops stimulation; and with corrupted frames the host's decoder rejects every damaged one.

use std::fs::File;
use std::io::{BufRead, BufReader, ErrorKind, Read, Write};
use std::os::unix::fs::OpenOptionsExt;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use fes_link::{
    BoardInfo, BoardState, Decoder, Drive, DriveFlags, Frame, Hello, MAX_FRAME_LEN,
    PROTOCOL_VERSION, Reading, encode,
};

/// The board's default link watchdog (fes-board's BoardConfig), checked against BoardInfo.
const WATCHDOG_MS: u64 = 30;

/// The emulator as a child process, killed by its PID on drop.
struct Sim {
    child: Child,
    port: File,
    decoder: Decoder,
    event_log: PathBuf,
}

impl Sim {
    fn start(test: &str, extra: &[&str]) -> Self {
        let event_log =
            std::env::temp_dir().join(format!("fes-board-sim-{}-{test}.jsonl", std::process::id()));
        let _ = std::fs::remove_file(&event_log);
        let mut child = Command::new(env!("CARGO_BIN_EXE_fes-board-sim"))
            .args(["--seed", "7", "--event-log"])
            .arg(&event_log)
            .args(extra)
            .stdout(Stdio::piped())
            .spawn()
            .expect("start fes-board-sim");
        let mut line = String::new();
        BufReader::new(child.stdout.take().unwrap())
            .read_line(&mut line)
            .unwrap();
        let path = line
            .trim()
            .strip_prefix("pty ")
            .unwrap_or_else(|| panic!("first line {line:?}"))
            .to_string();
        let port = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .custom_flags((rustix::fs::OFlags::NOCTTY | rustix::fs::OFlags::NONBLOCK).bits() as i32)
            .open(&path)
            .unwrap();
        let mut t = rustix::termios::tcgetattr(&port).unwrap();
        t.make_raw();
        rustix::termios::tcsetattr(&port, rustix::termios::OptionalActions::Now, &t).unwrap();
        Self {
            child,
            port,
            decoder: Decoder::new(),
            event_log,
        }
    }

    fn send(&mut self, f: &Frame) {
        let mut buf = [0u8; MAX_FRAME_LEN];
        let n = encode(f, &mut buf).unwrap();
        self.port.write_all(&buf[..n]).unwrap();
    }

    /// Every frame that arrives within `d`.
    fn frames_for(&mut self, d: Duration) -> Vec<Frame> {
        let until = Instant::now() + d;
        let mut out = vec![];
        while Instant::now() < until {
            self.poll_into(&mut out);
            std::thread::sleep(Duration::from_micros(500));
        }
        out
    }

    fn poll_into(&mut self, out: &mut Vec<Frame>) {
        let mut buf = [0u8; 1024];
        loop {
            match self.port.read(&mut buf) {
                Ok(n) if n > 0 => self.decoder.feed(&buf[..n], |r| {
                    if let Ok(f) = r {
                        out.push(f);
                    }
                }),
                Err(e) if e.kind() != ErrorKind::WouldBlock => panic!("read: {e}"),
                _ => return,
            }
        }
    }

    /// Sends Hello every 100 ms until BoardInfo (5 s at most).
    fn handshake(&mut self) -> BoardInfo {
        self.port.write_all(&[0]).unwrap();
        for nonce in 0..50 {
            self.send(&Frame::Hello(Hello {
                protocol_version: PROTOCOL_VERSION,
                host_version: [0, 1, 0],
                nonce,
            }));
            for f in self.frames_for(Duration::from_millis(100)) {
                if let Frame::BoardInfo(i) = f {
                    return i;
                }
            }
        }
        panic!("no BoardInfo");
    }

    fn events(&self) -> Vec<serde_like::Line> {
        std::fs::read_to_string(&self.event_log)
            .unwrap_or_default()
            .lines()
            .map(serde_like::parse)
            .collect()
    }
}

impl Drop for Sim {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        let _ = std::fs::remove_file(&self.event_log);
    }
}

/// The event log's lines, read with no JSON crate: the format is fixed (fes-board's event_log).
mod serde_like {
    #[derive(Debug, PartialEq)]
    pub struct Line {
        pub t_board_us: u64,
        pub pw_us: f64,
        pub reason: String,
        pub last_drive_us: Option<u64>,
    }

    fn field<'a>(line: &'a str, name: &str) -> Option<&'a str> {
        let key = format!("\"{name}\":");
        let start = line.find(&key)? + key.len();
        let rest = &line[start..];
        let end = rest.find([',', '}']).unwrap_or(rest.len());
        Some(rest[..end].trim_matches('"'))
    }

    pub fn parse(line: &str) -> Line {
        Line {
            t_board_us: field(line, "t_board_us").unwrap().parse().unwrap(),
            pw_us: field(line, "pw_us").unwrap().parse().unwrap(),
            reason: field(line, "reason").unwrap().to_string(),
            last_drive_us: field(line, "last_drive_us").map(|v| v.parse().unwrap()),
        }
    }
}

#[test]
fn the_boards_watchdog_stops_stimulation_when_the_host_falls_silent() {
    let mut sim = Sim::start("watchdog", &[]);
    let info = sim.handshake();
    assert_eq!(info.protocol_version, PROTOCOL_VERSION);
    assert_eq!(u64::from(info.link_watchdog_ms), WATCHDOG_MS);

    // 100 Drives at 200 us, each answering the Reading just received (a second when this
    // thread is run in time; longer on a loaded machine, hence a count, not a duration).
    let start = Instant::now();
    let mut answered: Option<Reading> = None;
    let mut drives = 0;
    let mut frames = vec![];
    while drives < 100 {
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "only {drives} Drives in a minute"
        );
        frames.clear();
        sim.poll_into(&mut frames);
        let newest = frames.iter().rev().find_map(|f| match f {
            Frame::Reading(r) => Some(*r),
            _ => None,
        });
        if let Some(r) = newest {
            let flags = if r.state == BoardState::Armed {
                DriveFlags::NONE
            } else {
                DriveFlags::ARM
            };
            sim.send(&Frame::Drive(Drive {
                seq: r.seq,
                pw_x10us: 2000,
                motor_mnm: 0,
                flags,
            }));
            answered = Some(r);
            drives += 1;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let last = answered.expect("Readings arrived");
    // Silence: the board must stop on its own.
    let after = sim.frames_for(Duration::from_millis(200));
    let stopped = after.iter().rev().find_map(|f| match f {
        Frame::Reading(r) => Some(*r),
        _ => None,
    });
    let stopped = stopped.expect("Readings after the silence");
    assert_eq!(stopped.applied_pw_x10us, 0);
    assert_eq!(stopped.state, BoardState::Tripped);

    let events = sim.events();
    assert!(
        events.iter().any(|e| e.pw_us == 200.0),
        "never reached 200 us: {events:?}"
    );
    let wd: Vec<_> = events.iter().filter(|e| e.reason == "watchdog").collect();
    // The watchdog never stops a host that answers in time: every stop, also one while this
    // thread drove (it is not real-time, and a loaded machine may not run it for 30 ms, which
    // the board rightly stops), comes the watchdog time after the last valid Drive.
    for w in &wd {
        let gap = w.t_board_us
            - w.last_drive_us
                .expect("a watchdog line names the last Drive");
        assert!(
            (WATCHDOG_MS * 1000..=WATCHDOG_MS * 1000 + 1000).contains(&gap),
            "watchdog stop {gap} us after the last Drive: {events:?}"
        );
        assert_eq!(w.pw_us, 0.0);
    }
    // The silence's stop is the last line: nothing stimulates after it.
    let wd = *wd.last().expect("a watchdog stop after the silence");
    assert_eq!(events.last(), Some(wd), "{events:?}");
    let last_drive = wd.last_drive_us.unwrap();
    // The last valid Drive is the one that answered the last Reading we saw.
    assert!(
        (last.t_board_us..last.t_board_us + 10_000).contains(&last_drive),
        "last Drive at {last_drive} us, the last Reading answered ended at {} us",
        last.t_board_us
    );
    let delay_us = wd.t_board_us - last_drive;
    println!("board watchdog: pw 0 after {delay_us} us of board time without a Drive");
    assert!(
        delay_us <= WATCHDOG_MS * 1000 + 1000,
        "watchdog after {delay_us} us"
    );
    assert!(
        delay_us >= WATCHDOG_MS * 1000,
        "watchdog early: {delay_us} us"
    );
}

#[test]
fn corrupted_frames_are_counted_and_never_decoded() {
    let mut sim = Sim::start("corrupt", &["--corrupt", "0.3"]);
    let info = sim.handshake();
    assert_eq!(info.protocol_version, PROTOCOL_VERSION);
    let frames = sim.frames_for(Duration::from_secs(1));
    let readings: Vec<Reading> = frames
        .iter()
        .filter_map(|f| match f {
            Frame::Reading(r) => Some(*r),
            _ => None,
        })
        .collect();
    let stats = *sim.decoder.stats();
    println!(
        "{} Readings decoded, {} CRC errors, {} other rejections",
        readings.len(),
        stats.crc_errors,
        stats.non_crc_errors()
    );
    assert!(stats.crc_errors >= 10, "{stats:?}");
    assert!(readings.len() >= 40, "{}", readings.len());
    // Every decoded Reading is one the board sent: consistent with its own seq and unchanged
    // board state (a flipped bit that got through would break one of these).
    for w in readings.windows(2) {
        assert!(w[1].seq > w[0].seq, "{w:?}");
    }
    for r in &readings {
        assert_eq!(r.t_board_us, u64::from(r.seq + 1) * 10_000, "{r:?}");
        assert_eq!(r.samples, 10, "{r:?}");
        assert_eq!(r.applied_pw_x10us, 0);
        assert_eq!(r.state, BoardState::Unarmed);
        assert!(r.elbow_rad.is_finite() && r.truth_fes_nm.is_finite());
    }
}
