//! The safety interlock between the controller's command and the device (DESIGN.md rules 1-5).
//!
//! Pure: it sees only what the loop hands it each tick (the time, the command for this tick if
//! one arrived, the sensor reading) and returns what may be applied. It trusts nothing upstream:
//! a command it cannot vouch for turns stimulation off at once, and stimulation comes back only
//! after `resume_after_valid` consecutive valid commands, ramping up through the slew limit.

use fes_shared::config::{HARD_PW_LIMIT_US, Safety, TICK_S};
use fes_shared::messages::{Command, Mode, sample_flags};

use crate::device::{Drive, Motor, Reading};

/// Why stimulation is held at 0, as carried in `Sample::trip_reason`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum Reason {
    /// Not tripped.
    None = 0,
    /// No valid command yet since start: the interlock has not been armed.
    NotArmed = 1,
    /// No valid command within `watchdog_ms`.
    Watchdog = 2,
    /// A command field was not finite, or the mode unknown.
    NonFiniteCommand = 3,
    /// A command asked for more than `pw_max_us`, a negative pulse width or too much motor torque.
    CommandOutOfRange = 4,
    /// A sensor reading was not finite or outside its plausible range.
    SensorImplausible = 5,
    /// The process is shutting down.
    Shutdown = 6,
}

impl Reason {
    pub fn describe(self) -> &'static str {
        match self {
            Self::None => "none",
            Self::NotArmed => "waiting for valid commands",
            Self::Watchdog => "no valid command within the watchdog",
            Self::NonFiniteCommand => "command not finite",
            Self::CommandOutOfRange => "command out of range",
            Self::SensorImplausible => "sensor reading implausible",
            Self::Shutdown => "shutdown",
        }
    }
}

/// The limits the interlock enforces, in the units it works in.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    pub pw_max_us: f64,
    pub slew_up_us_per_tick: f64,
    pub watchdog_ns: u64,
    pub max_continuous_ticks: u64,
    pub forced_rest_ticks: u64,
    pub resume_after_valid: u32,
    pub elbow_min_rad: f64,
    pub elbow_max_rad: f64,
    pub max_deflection_rad: f64,
    pub motor_max_nm: f64,
}

impl Limits {
    /// Takes the config's limits; `pw_max_us` can never exceed the hard limit in code.
    pub fn from_config(s: &Safety) -> Self {
        Self {
            pw_max_us: s.pw_max_us.min(HARD_PW_LIMIT_US),
            slew_up_us_per_tick: s.slew_up_us_per_tick,
            watchdog_ns: (s.watchdog_ms * 1e6) as u64,
            max_continuous_ticks: (s.max_continuous_stim_s / TICK_S).round() as u64,
            forced_rest_ticks: (s.forced_rest_s / TICK_S).round() as u64,
            resume_after_valid: s.resume_after_valid,
            elbow_min_rad: s.elbow_min_rad,
            elbow_max_rad: s.elbow_max_rad,
            max_deflection_rad: s.max_deflection_rad,
            motor_max_nm: s.motor_max_nm,
        }
    }
}

/// What the interlock allows for the next period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Verdict {
    pub drive: Drive,
    /// `sample_flags` bits describing the interlock's state.
    pub flags: u32,
    /// Why stimulation is held at 0 (`Reason::None` if it is not).
    pub reason: Reason,
    /// True on the tick a new trip began (for logging and counting).
    pub newly_tripped: bool,
}

#[derive(Debug, Clone)]
pub struct Interlock {
    limits: Limits,
    /// Current trip; `Reason::None` when stimulation is allowed.
    trip: Reason,
    valid_streak: u32,
    last_valid_ns: Option<u64>,
    /// Last requested drive of a valid command, held between commands within the watchdog.
    requested: Drive,
    applied_pw_us: f64,
    continuous_ticks: u64,
    rest_left_ticks: u64,
    trips: u64,
}

impl Interlock {
    pub fn new(limits: Limits) -> Self {
        Self {
            limits,
            trip: Reason::NotArmed,
            valid_streak: 0,
            last_valid_ns: None,
            requested: Drive::default(),
            applied_pw_us: 0.0,
            continuous_ticks: 0,
            rest_left_ticks: 0,
            trips: 0,
        }
    }

    /// Trips counted since start (not counting the initial unarmed state).
    pub fn trips(&self) -> u64 {
        self.trips
    }

    fn check_command(&self, c: &Command) -> Result<(), Reason> {
        let fields = [
            c.pw_us,
            c.motor_nm,
            c.needed_nm,
            c.fes_target_nm,
            c.fes_share,
        ];
        if !fields.iter().all(|v| v.is_finite()) || Mode::from_u32(c.mode).is_none() {
            return Err(Reason::NonFiniteCommand);
        }
        if c.pw_us < 0.0
            || c.pw_us > self.limits.pw_max_us
            || c.motor_nm.abs() > self.limits.motor_max_nm
        {
            return Err(Reason::CommandOutOfRange);
        }
        Ok(())
    }

    /// True if a reading is plausible. The loop checks it before publishing, so an implausible
    /// reading stops stimulation at once instead of after the controller's answer.
    pub fn sensor_plausible(&self, r: &Reading) -> bool {
        self.check_sensor(r).is_ok()
    }

    fn check_sensor(&self, r: &Reading) -> Result<(), Reason> {
        let l = &self.limits;
        let ok = r.elbow_rad.is_finite()
            && r.sea_deflection_rad.is_finite()
            && (l.elbow_min_rad..=l.elbow_max_rad).contains(&r.elbow_rad)
            && r.sea_deflection_rad.abs() <= l.max_deflection_rad;
        if ok {
            Ok(())
        } else {
            Err(Reason::SensorImplausible)
        }
    }

    /// When the watchdog expires (monotonic ns) if no valid command comes before: the loop stops
    /// stimulation at that moment, not at the next tick (rule 3: "at once").
    pub fn watchdog_expiry_ns(&self) -> Option<u64> {
        self.last_valid_ns.map(|t| t + self.limits.watchdog_ns)
    }

    /// One tick: `command` is Command k if it arrived in time for tick k, `now_ns` the monotonic
    /// time, `reading` this tick's sensors.
    pub fn step(&mut self, now_ns: u64, command: Option<&Command>, reading: &Reading) -> Verdict {
        let mut fault = None;
        match command.map(|c| (c, self.check_command(c))) {
            Some((c, Ok(()))) => {
                self.last_valid_ns = Some(now_ns);
                self.valid_streak = self.valid_streak.saturating_add(1);
                let mode = Mode::from_u32(c.mode);
                let stimulate = matches!(mode, Some(Mode::Protocol | Mode::Assist));
                self.requested = Drive {
                    pw_us: if stimulate { c.pw_us } else { 0.0 },
                    // Only assist drives the motor's torque; every other mode holds its angle.
                    motor: if mode == Some(Mode::Assist) {
                        Motor::Torque(c.motor_nm)
                    } else {
                        Motor::Hold
                    },
                };
            }
            Some((_, Err(reason))) => fault = Some(reason),
            None => self.valid_streak = 0,
        }
        if let Err(reason) = self.check_sensor(reading) {
            fault = fault.or(Some(reason));
        }
        let watchdog_expired = match self.last_valid_ns {
            Some(t) => now_ns.saturating_sub(t) > self.limits.watchdog_ns,
            None => false,
        };
        if watchdog_expired {
            fault = fault.or(Some(Reason::Watchdog));
        }

        let mut newly_tripped = false;
        if let Some(reason) = fault {
            newly_tripped = self.trip == Reason::None;
            if newly_tripped {
                self.trips += 1;
            }
            self.trip = reason;
            self.valid_streak = 0;
            self.requested = Drive::default();
        } else if self.trip != Reason::None && self.valid_streak >= self.limits.resume_after_valid {
            self.trip = Reason::None;
        }

        let mut flags = 0;
        let target_pw = if self.trip == Reason::None {
            self.requested.pw_us.clamp(0.0, self.limits.pw_max_us)
        } else {
            0.0
        };
        // Increases are slew-limited; decreases take effect at once.
        let mut pw = target_pw.min(self.applied_pw_us + self.limits.slew_up_us_per_tick);

        if self.rest_left_ticks > 0 {
            self.rest_left_ticks -= 1;
            pw = 0.0;
            flags |= sample_flags::FORCED_REST;
        } else if pw > 0.0 {
            self.continuous_ticks += 1;
            if self.continuous_ticks > self.limits.max_continuous_ticks {
                self.rest_left_ticks = self.limits.forced_rest_ticks.saturating_sub(1);
                pw = 0.0;
                flags |= sample_flags::FORCED_REST;
            }
        }
        if pw <= 0.0 {
            pw = 0.0;
            self.continuous_ticks = 0;
        }
        self.applied_pw_us = pw;

        // A trip holds the motor where it is: the arm rests on the SEA instead of dropping.
        let motor = match self.requested.motor {
            Motor::Torque(nm) if self.trip == Reason::None => {
                flags |= sample_flags::MOTOR_TORQUE;
                Motor::Torque(nm.clamp(-self.limits.motor_max_nm, self.limits.motor_max_nm))
            }
            _ => Motor::Hold,
        };
        match self.trip {
            Reason::None => {}
            Reason::Watchdog => flags |= sample_flags::INTERLOCK_TRIPPED | sample_flags::WATCHDOG,
            Reason::SensorImplausible => {
                flags |= sample_flags::INTERLOCK_TRIPPED | sample_flags::SENSOR_FAULT
            }
            _ => flags |= sample_flags::INTERLOCK_TRIPPED,
        }
        Verdict {
            drive: Drive { pw_us: pw, motor },
            flags,
            reason: self.trip,
            newly_tripped,
        }
    }

    /// SIGINT/SIGTERM: stimulation off, motor to its safe hold, for good.
    pub fn shutdown(&mut self) -> Drive {
        self.trip = Reason::Shutdown;
        self.valid_streak = 0;
        self.applied_pw_us = 0.0;
        self.requested = Drive::default();
        Drive::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn limits() -> Limits {
        Limits::from_config(&Safety::default())
    }

    fn ok_reading() -> Reading {
        Reading {
            elbow_rad: 0.4,
            sea_deflection_rad: -0.02,
            tau_fes_true_nm: f64::NAN,
        }
    }

    fn cmd(pw_us: f64) -> Command {
        Command {
            pw_us,
            mode: Mode::Protocol as u32,
            ..Command::default()
        }
    }

    /// Runs `ticks` ticks of 10 ms with the same command; returns the last verdict.
    fn run(il: &mut Interlock, t: &mut u64, ticks: usize, c: Option<Command>) -> Verdict {
        let mut v = None;
        for _ in 0..ticks {
            *t += 10 * MS;
            v = Some(il.step(*t, c.as_ref(), &ok_reading()));
        }
        v.unwrap()
    }

    /// An interlock that has been armed and is stimulating steadily at `pw`.
    fn stimulating(pw: f64) -> (Interlock, u64) {
        let mut il = Interlock::new(limits());
        let mut t = 0;
        let v = run(&mut il, &mut t, 40, Some(cmd(pw)));
        assert_eq!(v.drive.pw_us, pw);
        (il, t)
    }

    #[test]
    fn it_starts_unarmed_and_arms_after_enough_valid_commands() {
        let mut il = Interlock::new(limits());
        let mut t = 0;
        let v = run(&mut il, &mut t, 9, Some(cmd(100.0)));
        assert_eq!((v.drive.pw_us, v.reason), (0.0, Reason::NotArmed));
        let v = run(&mut il, &mut t, 1, Some(cmd(100.0)));
        assert_eq!(v.reason, Reason::None);
        assert!(v.drive.pw_us > 0.0);
    }

    #[test]
    fn rule1_pulse_width_above_the_limit_is_rejected_and_stops_stimulation() {
        let (mut il, mut t) = stimulating(200.0);
        let v = run(&mut il, &mut t, 1, Some(cmd(limits().pw_max_us + 1.0)));
        assert_eq!(v.drive.pw_us, 0.0);
        assert_eq!(v.reason, Reason::CommandOutOfRange);
        assert!(v.newly_tripped && v.flags & sample_flags::INTERLOCK_TRIPPED != 0);
        let v = run(&mut il, &mut t, 1, Some(cmd(-5.0)));
        assert_eq!((v.drive.pw_us, v.reason), (0.0, Reason::CommandOutOfRange));
    }

    #[test]
    fn rule1_the_hard_limit_caps_any_configured_maximum() {
        let l = Limits::from_config(&Safety {
            pw_max_us: 10_000.0,
            ..Safety::default()
        });
        assert_eq!(l.pw_max_us, HARD_PW_LIMIT_US);
    }

    #[test]
    fn rule2_increases_are_slew_limited_and_decreases_are_immediate() {
        let mut il = Interlock::new(limits());
        let mut t = 0;
        run(&mut il, &mut t, 10, Some(cmd(0.0)));
        let mut prev = 0.0;
        for _ in 0..20 {
            let v = run(&mut il, &mut t, 1, Some(cmd(300.0)));
            assert!(v.drive.pw_us - prev <= limits().slew_up_us_per_tick + 1e-9);
            prev = v.drive.pw_us;
        }
        assert_eq!(prev, 300.0);
        let v = run(&mut il, &mut t, 1, Some(cmd(0.0)));
        assert_eq!(v.drive.pw_us, 0.0);
    }

    #[test]
    fn rule3_watchdog_stops_stimulation_when_commands_stop() {
        let (mut il, mut t) = stimulating(200.0);
        // Within the watchdog the last valid command is held...
        let v = run(&mut il, &mut t, 2, None);
        assert_eq!(v.drive.pw_us, 200.0);
        // ...past it stimulation stops and the reason is flagged.
        let v = run(&mut il, &mut t, 2, None);
        assert_eq!((v.drive.pw_us, v.reason), (0.0, Reason::Watchdog));
        assert!(v.flags & sample_flags::WATCHDOG != 0);
    }

    #[test]
    fn rule3_non_finite_commands_stop_stimulation() {
        for bad in [
            Command {
                pw_us: f64::NAN,
                ..cmd(0.0)
            },
            Command {
                motor_nm: f64::INFINITY,
                ..cmd(100.0)
            },
            Command {
                fes_share: f64::NAN,
                ..cmd(100.0)
            },
            Command {
                mode: 99,
                ..cmd(100.0)
            },
        ] {
            let (mut il, mut t) = stimulating(200.0);
            let v = run(&mut il, &mut t, 1, Some(bad));
            assert_eq!(
                (v.drive.pw_us, v.reason),
                (0.0, Reason::NonFiniteCommand),
                "{bad:?}"
            );
        }
    }

    #[test]
    fn rule3_implausible_sensor_readings_stop_stimulation() {
        for bad in [
            Reading {
                elbow_rad: f64::NAN,
                ..ok_reading()
            },
            Reading {
                elbow_rad: 3.0,
                ..ok_reading()
            },
            Reading {
                sea_deflection_rad: 1.5,
                ..ok_reading()
            },
        ] {
            let (mut il, mut t) = stimulating(200.0);
            t += 10 * MS;
            let v = il.step(t, Some(&cmd(200.0)), &bad);
            assert_eq!((v.drive.pw_us, v.reason), (0.0, Reason::SensorImplausible));
            assert!(v.flags & sample_flags::SENSOR_FAULT != 0);
        }
    }

    #[test]
    fn rule3_stimulation_resumes_only_after_fresh_valid_commands_and_ramps() {
        let (mut il, mut t) = stimulating(200.0);
        run(&mut il, &mut t, 1, Some(cmd(f64::NAN)));
        let v = run(&mut il, &mut t, 9, Some(cmd(200.0)));
        assert_eq!(
            v.drive.pw_us, 0.0,
            "resumed before resume_after_valid commands"
        );
        let v = run(&mut il, &mut t, 1, Some(cmd(200.0)));
        assert_eq!(v.reason, Reason::None);
        assert_eq!(
            v.drive.pw_us,
            limits().slew_up_us_per_tick,
            "must ramp from 0, not jump"
        );
    }

    #[test]
    fn rule3_a_missing_command_breaks_the_resume_streak() {
        let (mut il, mut t) = stimulating(200.0);
        run(&mut il, &mut t, 1, Some(cmd(f64::NAN)));
        run(&mut il, &mut t, 9, Some(cmd(200.0)));
        run(&mut il, &mut t, 1, None);
        let v = run(&mut il, &mut t, 1, Some(cmd(200.0)));
        assert_eq!(v.drive.pw_us, 0.0);
    }

    #[test]
    fn rule4_shutdown_sets_stimulation_to_zero_for_good() {
        let (mut il, mut t) = stimulating(200.0);
        assert_eq!(il.shutdown().pw_us, 0.0);
        let v = run(&mut il, &mut t, 5, Some(cmd(200.0)));
        assert_eq!(v.drive.pw_us, 0.0);
    }

    #[test]
    fn rule5_continuous_stimulation_forces_a_rest() {
        let l = limits();
        let mut il = Interlock::new(l);
        let mut t = 0;
        let mut on = 0u64;
        let mut first_rest = None;
        for k in 0..(l.max_continuous_ticks + l.forced_rest_ticks + 100) {
            let v = run(&mut il, &mut t, 1, Some(cmd(100.0)));
            if v.drive.pw_us > 0.0 {
                on += 1;
                assert!(
                    on <= l.max_continuous_ticks,
                    "stimulated {on} ticks in a row"
                );
            } else if on > 0 {
                assert!(v.flags & sample_flags::FORCED_REST != 0);
                first_rest.get_or_insert(k);
                on = 0;
            }
        }
        let rest_start = first_rest.expect("no forced rest");
        // The rest lasts forced_rest_ticks: stimulation restarts exactly after it.
        let mut il2 = Interlock::new(l);
        let mut t2 = 0;
        let mut rest_len = 0;
        for k in 0..(rest_start + l.forced_rest_ticks + 5) {
            let v = run(&mut il2, &mut t2, 1, Some(cmd(100.0)));
            if k >= rest_start && v.drive.pw_us == 0.0 {
                rest_len += 1;
            }
        }
        assert_eq!(rest_len, l.forced_rest_ticks);
    }

    #[test]
    fn idle_and_safe_modes_never_stimulate() {
        for mode in [Mode::Idle, Mode::Safe] {
            let (mut il, mut t) = stimulating(200.0);
            let v = run(
                &mut il,
                &mut t,
                1,
                Some(Command {
                    mode: mode as u32,
                    ..cmd(200.0)
                }),
            );
            assert_eq!(v.drive.pw_us, 0.0);
        }
    }

    #[test]
    fn only_assist_drives_the_motor_and_a_trip_holds_it() {
        let assist = |pw_us, motor_nm| Command {
            pw_us,
            motor_nm,
            mode: Mode::Assist as u32,
            ..Command::default()
        };
        let mut il = Interlock::new(limits());
        let mut t = 0;
        let v = run(&mut il, &mut t, 40, Some(assist(100.0, 1.5)));
        assert_eq!(v.drive.motor, Motor::Torque(1.5));
        assert!(v.flags & sample_flags::MOTOR_TORQUE != 0);
        // The protocol's motor is stationary whatever the command says.
        let v = run(
            &mut il,
            &mut t,
            1,
            Some(Command {
                motor_nm: 1.5,
                ..cmd(100.0)
            }),
        );
        assert_eq!(v.drive.motor, Motor::Hold);
        assert_eq!(v.flags & sample_flags::MOTOR_TORQUE, 0);
        // A fault (here the watchdog) stops stimulation and holds the motor, not torque 0: a
        // dropped torque would let the arm fall.
        run(&mut il, &mut t, 40, Some(assist(100.0, 1.5)));
        let v = run(&mut il, &mut t, 4, None);
        assert_eq!((v.drive.pw_us, v.drive.motor), (0.0, Motor::Hold));
        let v = run(
            &mut il,
            &mut t,
            1,
            Some(assist(100.0, limits().motor_max_nm + 1.0)),
        );
        assert_eq!(v.reason, Reason::CommandOutOfRange);
        assert_eq!(v.drive.motor, Motor::Hold);
    }
}
