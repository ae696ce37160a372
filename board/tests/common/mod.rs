//! A recording fake of the lab circuit and a rig that drives a Board through board time.
#![allow(dead_code)]

use fes_board::{Board, BoardConfig, Hardware, Identity, Motor, Output, PulseWidth, Sample};
use fes_link::{BoardKind, Drive, DriveFlags, Frame, Hello, PROTOCOL_VERSION, Reading};

/// One call the board made on the hardware, in order.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Call {
    Pw(u16),
    Motor(Motor),
}

/// Samples are a function of board time, so a test knows every mean in advance.
#[derive(Debug)]
pub struct Fake {
    pub calls: Vec<Call>,
    pub pw: PulseWidth,
    /// elbow = elbow_per_ms * (t_us / 1000), deflection = -elbow / 10.
    pub elbow_per_ms: f32,
    /// When set, the sample at this board time (and later) is NaN.
    pub sensor_fails_at_us: Option<u64>,
}

impl Fake {
    pub fn new() -> Self {
        Self {
            calls: Vec::new(),
            pw: PulseWidth::ZERO,
            elbow_per_ms: 0.001,
            sensor_fails_at_us: None,
        }
    }
}

impl Hardware for Fake {
    fn sample(&mut self, t_us: u64) -> Sample {
        if self.sensor_fails_at_us.is_some_and(|t| t_us >= t) {
            return Sample {
                elbow_rad: f32::NAN,
                sea_deflection_rad: 0.0,
            };
        }
        let elbow = self.elbow_per_ms * (t_us / 1000) as f32;
        Sample {
            elbow_rad: elbow,
            sea_deflection_rad: -elbow / 10.0,
        }
    }

    fn set_pulse_width(&mut self, pw: PulseWidth) {
        self.pw = pw;
        self.calls.push(Call::Pw(pw.x10us()));
    }

    fn set_motor(&mut self, motor: Motor) {
        self.calls.push(Call::Motor(motor));
    }

    fn truth_fes_nm(&mut self) -> f32 {
        1.5
    }
}

pub const IDENTITY: Identity = Identity {
    firmware_version: [0, 1, 0],
    kind: BoardKind::PcEmulator,
};

pub fn board(config: BoardConfig) -> Board<Fake> {
    Board::new(Fake::new(), config.validate().unwrap(), IDENTITY)
}

pub fn hello(nonce: u32) -> Frame {
    Frame::Hello(Hello {
        protocol_version: PROTOCOL_VERSION,
        host_version: [0, 1, 0],
        nonce,
    })
}

pub fn drive(seq: u32, pw_us: u16, flags: DriveFlags) -> Frame {
    Frame::Drive(Drive {
        seq,
        pw_x10us: pw_us * 10,
        motor_mnm: 0,
        flags,
    })
}

/// A board driven through board time by 1 kHz ticks, recording every output.
pub struct Rig {
    pub board: Board<Fake>,
    /// Board time of the next tick, us.
    pub t_us: u64,
    pub readings: Vec<Reading>,
    pub replies: Vec<Frame>,
    pub events: Vec<fes_board::Event>,
}

impl Rig {
    /// A board with `config`, after Hello at t = 0 (first tick at t = 0).
    pub fn new(config: BoardConfig) -> Self {
        let mut rig = Self {
            board: board(config),
            t_us: 0,
            readings: Vec::new(),
            replies: Vec::new(),
            events: Vec::new(),
        };
        rig.frame(0, &hello(7));
        rig
    }

    fn record(&mut self, out: Output) {
        match out.frame {
            Some(Frame::Reading(r)) => self.readings.push(r),
            Some(f) => self.replies.push(f),
            None => {}
        }
        self.events.extend(out.event);
    }

    /// One 1 kHz tick at `self.t_us`; returns the Reading it closed, if any.
    pub fn tick(&mut self) -> Option<Reading> {
        let before = self.readings.len();
        let out = self.board.tick_1khz(self.t_us);
        self.record(out);
        self.t_us += 1_000;
        (self.readings.len() > before).then(|| *self.readings.last().unwrap())
    }

    pub fn frame(&mut self, t_us: u64, f: &Frame) -> Output {
        let out = self.board.on_frame(t_us, f);
        self.record(out);
        out
    }

    /// Ticks until a Reading comes, returning it and the board time of the tick that sent it.
    pub fn next_reading(&mut self) -> (Reading, u64) {
        loop {
            let t = self.t_us;
            if let Some(r) = self.tick() {
                return (r, t);
            }
        }
    }

    /// Answers the next `n` Readings at once with a Drive of `pw_us` (ARM on the first when
    /// `arm`), returning the board time of the last Drive.
    pub fn drive_for(&mut self, n: usize, pw_us: u16, arm: bool) -> u64 {
        let mut last = 0;
        for i in 0..n {
            let (r, t) = self.next_reading();
            let flags = if arm && i == 0 {
                DriveFlags::ARM
            } else {
                DriveFlags::NONE
            };
            self.frame(t, &drive(r.seq, pw_us, flags));
            last = t;
        }
        last
    }

    /// The applied pulse width in us.
    pub fn pw_us(&self) -> f32 {
        self.board.applied_pw().us()
    }
}
