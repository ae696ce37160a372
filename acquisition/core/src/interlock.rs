//! The safety interlock between the controller's command and the device (DESIGN.md rules 1-8).
//!
//! Pure: it sees only what the loop hands it each tick (the monotonic time, the sample's stamp,
//! the command that answered it and who sent it, the sensor reading) and returns what may be
//! applied. It trusts nothing upstream: a command it cannot vouch for turns stimulation off at
//! once, and stimulation comes back only after `resume_after_valid` consecutive valid commands,
//! ramping up from 0 through the slew limit.
//!
//! Every rule about the person counts time, never ticks: after a machine stall the loop runs the
//! missed ticks back to back, and a rule counted in ticks would let the pulse width rise several
//! slew steps within a millisecond or shorten a rest. Session time is monotonic time times
//! `device.time_scale` (1 on hardware), so the virtual subject at ten times real time sees the
//! same rules per session second. The watchdog guards the link to the controller and counts wall
//! time.

use fes_shared::config::{Config, ControllerMode, TICK_NS};
use fes_shared::messages::{Command, Mode, sample_flags};

use crate::device::{Drive, Motor, Reading};

/// Why stimulation is held at 0, as carried in `Sample::trip_reason`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum Reason {
    /// Not tripped.
    None = 0,
    /// No valid command from the session's controller yet: the interlock has not been armed
    /// (at start, and again when a restarted controller replaces a dead one).
    NotArmed = 1,
    /// No valid command within `watchdog_ms`. Latched: a command that comes back late does not
    /// resume stimulation, only a streak of valid ones does.
    Watchdog = 2,
    /// A command field was not finite, or the mode unknown.
    NonFiniteCommand = 3,
    /// A command asked for more than `pw_max_us`, a negative pulse width or too much motor torque.
    CommandOutOfRange = 4,
    /// A sensor reading was not finite or outside its plausible range.
    SensorImplausible = 5,
    /// The process is shutting down.
    Shutdown = 6,
    /// A command from a publisher other than the session's controller (the one that armed the
    /// interlock) while that controller is alive.
    ForeignPublisher = 7,
    /// A command whose `t_sample_ns` is not the stamp of the sample it claims to answer.
    WrongSample = 8,
    /// An assist command (motor torque) in a session whose `controller.mode` is not assist.
    ModeNotAllowed = 9,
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
            Self::ForeignPublisher => {
                "command from a publisher other than the session's controller"
            }
            Self::WrongSample => "command stamped for another sample",
            Self::ModeNotAllowed => "assist command outside an assist session",
        }
    }
}

/// One second of session time: the dose window's bucket.
const DOSE_BUCKET_NS: u64 = 1_000_000_000;
/// Buckets of the dose window: the longest window the config allows, in seconds, plus the
/// partly covered oldest second.
pub const DOSE_BUCKETS: usize = fes_shared::config::HARD_DOSE_WINDOW_MAX_S as usize + 1;

/// The limits the interlock enforces, in the units it works in.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    pub pw_max_us: f64,
    /// Largest rise of the pulse width per 10 ms of session time (us).
    pub slew_up_us_per_10ms: f64,
    /// Wall time without a valid command after which stimulation stops (ns).
    pub watchdog_ns: u64,
    /// Longest continuous stimulation (ns of session time).
    pub max_continuous_ns: u64,
    /// Forced rest after the continuous or the dose limit (ns of session time).
    pub forced_rest_ns: u64,
    /// Sliding window of the dose limit (ns of session time), a whole number of seconds.
    pub dose_window_ns: u64,
    /// Most stimulation time within any dose window (ns of session time).
    pub max_dose_ns: u64,
    pub resume_after_valid: u32,
    pub elbow_min_rad: f64,
    pub elbow_max_rad: f64,
    pub max_deflection_rad: f64,
    pub motor_max_nm: f64,
    /// Largest change of the motor torque per 10 ms of session time (N.m).
    pub motor_slew_nm_per_10ms: f64,
    /// SEA stiffness (N.m/rad): the torque the SEA carries when the motor leaves its hold is
    /// where the motor's rate limit starts.
    pub sea_stiffness_nm_per_rad: f64,
    /// Whether assist commands (motor torque) are accepted: only in an assist session.
    pub assist_allowed: bool,
    /// Session seconds per wall second (`device.time_scale`).
    pub time_scale: f64,
}

impl Limits {
    /// Takes the config's limits (already within the hard bounds `Config::validate` enforces);
    /// `pw_max_us` is capped at the hard limit once more, so no path around validation can
    /// raise it.
    pub fn from_config(cfg: &Config) -> Self {
        let s = &cfg.safety;
        let session_ns = |seconds: f64| (seconds * 1e9).round() as u64;
        Self {
            pw_max_us: s.pw_max_us.min(fes_shared::config::HARD_PW_LIMIT_US),
            slew_up_us_per_10ms: s.slew_up_us_per_10ms,
            watchdog_ns: (s.watchdog_ms * 1e6) as u64,
            max_continuous_ns: session_ns(s.max_continuous_stim_s),
            forced_rest_ns: session_ns(s.forced_rest_s),
            dose_window_ns: session_ns(s.dose_window_s.round()),
            max_dose_ns: session_ns(s.max_dose_s),
            resume_after_valid: s.resume_after_valid,
            elbow_min_rad: s.elbow_min_rad,
            elbow_max_rad: s.elbow_max_rad,
            max_deflection_rad: s.max_deflection_rad,
            motor_max_nm: s.motor_max_nm,
            motor_slew_nm_per_10ms: s.motor_slew_nm_per_10ms,
            sea_stiffness_nm_per_rad: cfg.subject.sea_stiffness_nm_per_rad,
            assist_allowed: cfg.controller.mode == ControllerMode::Assist,
            time_scale: cfg.device.time_scale,
        }
    }
}

/// Who sent a command: iceoryx2's unique publisher id. The interlock pins the first publisher
/// whose valid command it accepts and rejects every other while that one lives.
pub type PublisherId = u128;

/// The command that answered this tick's sample, and its sender.
#[derive(Debug, Clone, Copy)]
pub struct Answer<'a> {
    pub command: &'a Command,
    pub publisher: PublisherId,
}

/// What the loop hands the interlock at the end of a tick.
#[derive(Debug, Clone, Copy)]
pub struct Tick<'a> {
    /// Monotonic time now (ns).
    pub now_ns: u64,
    /// `t_sample_ns` of the sample this tick published: a command must carry the same stamp.
    pub sample_t_ns: u64,
    /// The command for this tick if one arrived in time, or a foreign publisher's command.
    pub answer: Option<Answer<'a>>,
    /// This tick's sensors.
    pub reading: &'a Reading,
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

/// Stimulation time per second of session time over the last `DOSE_BUCKETS` seconds: a
/// fixed ring, so the hot path never allocates.
#[derive(Debug, Clone)]
struct DoseWindow {
    on_ns: Box<[u64; DOSE_BUCKETS]>,
    /// Index (session second) of the newest bucket.
    second: u64,
}

impl DoseWindow {
    fn new() -> Self {
        Self {
            on_ns: Box::new([0; DOSE_BUCKETS]),
            second: 0,
        }
    }

    /// Moves the window to session time `t_ns`, zeroing the seconds it skips.
    fn advance(&mut self, t_ns: u64) {
        let second = t_ns / DOSE_BUCKET_NS;
        let skipped = (second - self.second).min(DOSE_BUCKETS as u64);
        for s in 1..=skipped {
            self.on_ns[((self.second + s) % DOSE_BUCKETS as u64) as usize] = 0;
        }
        self.second = second;
    }

    /// Adds stimulation time to the current second.
    fn add(&mut self, on_ns: u64) {
        self.on_ns[(self.second % DOSE_BUCKETS as u64) as usize] += on_ns;
    }

    /// Stimulation time in the current second and the `window_s` before it: the last
    /// `window_s` seconds reach into the oldest of them, so this is never less than the true
    /// sliding sum (it counts up to a second more: the safe side).
    fn total(&self, window_s: u64) -> u64 {
        let n = (window_s + 1)
            .clamp(1, DOSE_BUCKETS as u64)
            .min(self.second + 1);
        (0..n)
            .map(|back| self.on_ns[((self.second - back) % DOSE_BUCKETS as u64) as usize])
            .sum()
    }
}

#[derive(Debug, Clone)]
pub struct Interlock {
    limits: Limits,
    /// Current trip; `Reason::None` when stimulation is allowed.
    trip: Reason,
    valid_streak: u32,
    /// Wall time of the last valid command (ns).
    last_valid_ns: Option<u64>,
    /// The controller whose commands are accepted (pinned by the first valid command).
    pinned: Option<PublisherId>,
    /// Last requested drive of a valid command, held between commands within the watchdog.
    requested: Drive,
    applied: Drive,
    /// Wall time of the previous step (ns).
    last_step_ns: Option<u64>,
    /// Session time since the first step (ns).
    session_ns: u64,
    /// Session time at which the current run of stimulation began.
    on_since_ns: Option<u64>,
    /// Session time until which a forced rest holds stimulation at 0.
    rest_until_ns: u64,
    /// Whether the current forced rest comes from the dose limit.
    dose_rest: bool,
    dose: DoseWindow,
    trips: u64,
    foreign_commands: u64,
    /// Publishers rejected as foreign: never pinned, not even after the controller is gone.
    rejected: [Option<PublisherId>; REJECTED_REMEMBERED],
}

/// How many foreign publishers the interlock remembers (the IPC allows 8 per topic).
const REJECTED_REMEMBERED: usize = 16;

impl Interlock {
    pub fn new(limits: Limits) -> Self {
        Self {
            limits,
            trip: Reason::NotArmed,
            valid_streak: 0,
            last_valid_ns: None,
            pinned: None,
            requested: Drive::default(),
            applied: Drive::default(),
            last_step_ns: None,
            session_ns: 0,
            on_since_ns: None,
            rest_until_ns: 0,
            dose_rest: false,
            dose: DoseWindow::new(),
            trips: 0,
            foreign_commands: 0,
            rejected: [None; REJECTED_REMEMBERED],
        }
    }

    /// Trips counted since start: every fault that began while armed or before the first arm
    /// (the unarmed state itself is not one).
    pub fn trips(&self) -> u64 {
        self.trips
    }

    /// Commands rejected because another publisher sent them.
    pub fn foreign_commands(&self) -> u64 {
        self.foreign_commands
    }

    /// The controller whose commands are accepted, once one has armed the interlock.
    pub fn pinned_publisher(&self) -> Option<PublisherId> {
        self.pinned
    }

    /// The pinned controller is gone (its publisher left the service): the next controller may
    /// take over, but only by arming the interlock from 0 like the first one did.
    pub fn release_publisher(&mut self) {
        self.pinned = None;
        self.valid_streak = 0;
        self.requested = Drive::default();
        if self.trip == Reason::None {
            self.trip = Reason::NotArmed;
        }
    }

    fn check_command(&self, c: &Command) -> Result<Mode, Reason> {
        let fields = [
            c.pw_us,
            c.motor_nm,
            c.needed_nm,
            c.fes_target_nm,
            c.fes_share,
        ];
        let mode = Mode::from_u32(c.mode);
        let Some(mode) = mode.filter(|_| fields.iter().all(|v| v.is_finite())) else {
            return Err(Reason::NonFiniteCommand);
        };
        if c.pw_us < 0.0
            || c.pw_us > self.limits.pw_max_us
            || c.motor_nm.abs() > self.limits.motor_max_nm
        {
            return Err(Reason::CommandOutOfRange);
        }
        if mode == Mode::Assist && !self.limits.assist_allowed {
            return Err(Reason::ModeNotAllowed);
        }
        Ok(mode)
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

    /// The loop stopped stimulation inside a tick because the watchdog expired. This is a trip
    /// like any other: counted, latched, and left only by the streak and the ramp from 0.
    /// Returns true if it began a new trip.
    pub fn watchdog_stop(&mut self, now_ns: u64) -> bool {
        // Book the stimulation applied until this moment into the dose window first.
        self.advance_clock(now_ns);
        self.trip_with(Reason::Watchdog)
    }

    fn trip_with(&mut self, reason: Reason) -> bool {
        // A fault before the first arm (or after a release) counts too: not being armed yet is
        // no excuse for a NaN or an out-of-range command.
        let newly = self.trip == Reason::None
            || (self.trip == Reason::NotArmed && reason != Reason::NotArmed);
        if newly {
            self.trips += 1;
        }
        self.trip = reason;
        self.valid_streak = 0;
        self.requested = Drive::default();
        // Stimulation off and the motor holding: its rate limit restarts from the SEA's torque.
        self.applied = Drive::default();
        newly
    }

    /// Advances session time to `now_ns` and books the stimulation applied since the last
    /// step into the dose window. Returns the session time elapsed (ns).
    fn advance_clock(&mut self, now_ns: u64) -> u64 {
        let wall = self
            .last_step_ns
            .map_or(0, |last| now_ns.saturating_sub(last));
        self.last_step_ns = Some(now_ns);
        let dt = (wall as f64 * self.limits.time_scale) as u64;
        self.session_ns += dt;
        self.dose.advance(self.session_ns);
        if self.applied.pw_us > 0.0 {
            self.dose.add(dt);
        }
        dt
    }

    /// The command's verdict: `Ok(Some(drive))` to request, `Ok(None)` for no command.
    fn vet(&mut self, t: &Tick) -> Result<Option<Drive>, Reason> {
        let Some(answer) = t.answer else {
            return Ok(None);
        };
        let known_rogue = self.rejected.contains(&Some(answer.publisher));
        if known_rogue || self.pinned.is_some_and(|p| p != answer.publisher) {
            self.foreign_commands += 1;
            if !known_rogue {
                let slot = (self.foreign_commands as usize) % REJECTED_REMEMBERED;
                if let Some(free) = self.rejected.iter_mut().find(|r| r.is_none()) {
                    *free = Some(answer.publisher);
                } else {
                    self.rejected[slot] = Some(answer.publisher);
                }
            }
            return Err(Reason::ForeignPublisher);
        }
        let c = answer.command;
        if c.t_sample_ns != t.sample_t_ns {
            return Err(Reason::WrongSample);
        }
        let mode = self.check_command(c)?;
        self.pinned = Some(answer.publisher);
        let stimulate = matches!(mode, Mode::Protocol | Mode::Assist);
        Ok(Some(Drive {
            pw_us: if stimulate { c.pw_us } else { 0.0 },
            // Only assist drives the motor's torque; every other mode holds its angle.
            motor: if mode == Mode::Assist {
                Motor::Torque(c.motor_nm)
            } else {
                Motor::Hold
            },
        }))
    }

    /// When a valid command was sent, for the watchdog: its publish stamp (the controller's,
    /// on the same monotonic clock), but no earlier than the sample it answers was sensed and no
    /// later than now (the settling, just after the loop found it). Counting from the moment the loop *noticed* the command instead would
    /// let a wake-up that never came (a controller killed or preempted between its send and
    /// its notify: the loop then finds the command only at the tick's deadline) lengthen the
    /// watchdog by up to a tick. A wrong stamp can only shorten it.
    fn sent_at(t: &Tick) -> u64 {
        t.answer.map_or(t.now_ns, |a| {
            a.command.t_publish_ns.max(t.sample_t_ns).min(t.now_ns)
        })
    }

    /// One tick's verdict: what may be applied until the next.
    pub fn step(&mut self, t: Tick) -> Verdict {
        let dt = self.advance_clock(t.now_ns);
        // The watchdog counts from the last valid command *before* this one: a command that
        // arrives after it expired is a late command, not a rescue.
        let expired = self
            .last_valid_ns
            .is_some_and(|v| t.now_ns.saturating_sub(v) > self.limits.watchdog_ns);
        let mut fault = match self.vet(&t) {
            Ok(Some(drive)) => {
                self.last_valid_ns = Some(Self::sent_at(&t));
                self.valid_streak = self.valid_streak.saturating_add(1);
                self.requested = drive;
                None
            }
            Ok(None) => {
                self.valid_streak = 0;
                None
            }
            Err(reason) => Some(reason),
        };
        if let Err(reason) = self.check_sensor(t.reading) {
            fault = fault.or(Some(reason));
        }
        if expired {
            fault = fault.or(Some(Reason::Watchdog));
        }

        let mut newly_tripped = false;
        if let Some(reason) = fault {
            newly_tripped = self.trip_with(reason);
        } else if self.trip != Reason::None && self.valid_streak >= self.limits.resume_after_valid {
            self.trip = Reason::None;
        }

        let mut flags = 0;
        let pw = self.limit_pulse_width(dt, &mut flags);
        let motor = self.limit_motor(dt, t.reading, &mut flags);
        self.applied = Drive { pw_us: pw, motor };
        flags |= match self.trip {
            Reason::None => 0,
            Reason::Watchdog => sample_flags::INTERLOCK_TRIPPED | sample_flags::WATCHDOG,
            Reason::SensorImplausible => {
                sample_flags::INTERLOCK_TRIPPED | sample_flags::SENSOR_FAULT
            }
            _ => sample_flags::INTERLOCK_TRIPPED,
        };
        Verdict {
            drive: self.applied,
            flags,
            reason: self.trip,
            newly_tripped,
        }
    }

    /// Fraction of one 10 ms step of session time that `dt` covers, at most 1: a rate limit
    /// per 10 ms then holds in real time, and after a stall the caught-up ticks, which come
    /// microseconds apart, get microseconds' worth of change.
    fn step_fraction(dt: u64) -> f64 {
        (dt as f64 / TICK_NS as f64).min(1.0)
    }

    fn limit_pulse_width(&mut self, dt: u64, flags: &mut u32) -> f64 {
        let l = self.limits;
        let target = if self.trip == Reason::None {
            self.requested.pw_us.clamp(0.0, l.pw_max_us)
        } else {
            0.0
        };
        // Increases are slew-limited; decreases take effect at once.
        let rise = l.slew_up_us_per_10ms * Self::step_fraction(dt);
        let mut pw = target.min(self.applied.pw_us + rise);
        let now = self.session_ns;
        if now < self.rest_until_ns {
            pw = 0.0;
            *flags |= sample_flags::FORCED_REST;
            if self.dose_rest {
                *flags |= sample_flags::DOSE_LIMIT;
            }
        } else if pw > 0.0 {
            let since = *self.on_since_ns.get_or_insert(now);
            let continuous = now - since >= l.max_continuous_ns;
            // The stimulation about to be applied lasts about one more tick.
            let window_s = l.dose_window_ns / DOSE_BUCKET_NS;
            let dose = self.dose.total(window_s) + TICK_NS >= l.max_dose_ns;
            if continuous || dose {
                self.rest_until_ns = now + l.forced_rest_ns;
                self.dose_rest = dose && !continuous;
                pw = 0.0;
                *flags |= sample_flags::FORCED_REST;
                if self.dose_rest {
                    *flags |= sample_flags::DOSE_LIMIT;
                }
            }
        }
        if pw <= 0.0 {
            pw = 0.0;
            self.on_since_ns = None;
        }
        pw
    }

    /// A trip holds the motor where it is (the arm rests on the SEA instead of dropping);
    /// torque changes are rate-limited, starting from the torque the SEA carries when the motor
    /// leaves its hold.
    fn limit_motor(&mut self, dt: u64, reading: &Reading, flags: &mut u32) -> Motor {
        let l = self.limits;
        let Motor::Torque(nm) = self.requested.motor else {
            return Motor::Hold;
        };
        if self.trip != Reason::None {
            return Motor::Hold;
        }
        let from = match self.applied.motor {
            Motor::Torque(prev) => prev,
            Motor::Hold => l.sea_stiffness_nm_per_rad * reading.sea_deflection_rad,
        };
        let step = l.motor_slew_nm_per_10ms * Self::step_fraction(dt);
        let nm = nm
            .clamp(from - step, from + step)
            .clamp(-l.motor_max_nm, l.motor_max_nm);
        *flags |= sample_flags::MOTOR_TORQUE;
        Motor::Torque(nm)
    }

    /// SIGINT/SIGTERM, an error or a panic: stimulation off, motor to its safe hold, for good.
    pub fn shutdown(&mut self) -> Drive {
        self.trip = Reason::Shutdown;
        self.valid_streak = 0;
        self.requested = Drive::default();
        self.applied = Drive::default();
        Drive::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;
    const CONTROLLER: PublisherId = 0xC0;
    const ROGUE: PublisherId = 0xBAD;

    fn config() -> Config {
        Config::default()
    }

    fn limits() -> Limits {
        Limits::from_config(&config())
    }

    fn assist_limits() -> Limits {
        let mut cfg = config();
        cfg.controller.mode = ControllerMode::Assist;
        Limits::from_config(&cfg)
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

    fn assist(pw_us: f64, motor_nm: f64) -> Command {
        Command {
            pw_us,
            motor_nm,
            mode: Mode::Assist as u32,
            ..Command::default()
        }
    }

    /// One step at `t` with `c` from `publisher`, answering a sample sensed at `t` (the command
    /// carries that stamp).
    fn step_from(
        il: &mut Interlock,
        t: u64,
        c: Option<Command>,
        publisher: PublisherId,
        reading: &Reading,
    ) -> Verdict {
        let c = c.map(|c| Command {
            t_sample_ns: t,
            ..c
        });
        il.step(Tick {
            now_ns: t,
            sample_t_ns: t,
            answer: c.as_ref().map(|command| Answer { command, publisher }),
            reading,
        })
    }

    /// Settles at `now` the controller's command `c` for the sample sensed at `sample_t`, the
    /// command's stamps as given.
    fn settle(il: &mut Interlock, now: u64, sample_t: u64, c: &Command) -> Verdict {
        il.step(Tick {
            now_ns: now,
            sample_t_ns: sample_t,
            answer: Some(Answer {
                command: c,
                publisher: CONTROLLER,
            }),
            reading: &ok_reading(),
        })
    }

    fn step(il: &mut Interlock, t: u64, c: Option<Command>) -> Verdict {
        step_from(il, t, c, CONTROLLER, &ok_reading())
    }

    /// Runs `ticks` ticks of 10 ms with the same command; returns the last verdict.
    fn run(il: &mut Interlock, t: &mut u64, ticks: usize, c: Option<Command>) -> Verdict {
        let mut v = None;
        for _ in 0..ticks {
            *t += 10 * MS;
            v = Some(step(il, *t, c));
        }
        v.unwrap()
    }

    /// An interlock with `l` that has been armed and is stimulating steadily at `pw`.
    fn stimulating_with(l: Limits, pw: f64) -> (Interlock, u64) {
        let mut il = Interlock::new(l);
        let mut t = 0;
        let v = run(&mut il, &mut t, 40, Some(cmd(pw)));
        assert_eq!(v.drive.pw_us, pw);
        (il, t)
    }

    fn stimulating(pw: f64) -> (Interlock, u64) {
        stimulating_with(limits(), pw)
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
        let mut cfg = config();
        cfg.safety.pw_max_us = 10_000.0;
        assert_eq!(
            Limits::from_config(&cfg).pw_max_us,
            fes_shared::config::HARD_PW_LIMIT_US
        );
    }

    #[test]
    fn rule2_increases_are_slew_limited_and_decreases_are_immediate() {
        let mut il = Interlock::new(limits());
        let mut t = 0;
        run(&mut il, &mut t, 10, Some(cmd(0.0)));
        let mut prev = 0.0;
        for _ in 0..20 {
            let v = run(&mut il, &mut t, 1, Some(cmd(300.0)));
            assert!(v.drive.pw_us - prev <= limits().slew_up_us_per_10ms + 1e-9);
            prev = v.drive.pw_us;
        }
        assert_eq!(prev, 300.0);
        let v = run(&mut il, &mut t, 1, Some(cmd(0.0)));
        assert_eq!(v.drive.pw_us, 0.0);
    }

    /// A counter that is honest from the start: a bad command before the first arm is a trip
    /// like any later one (it was not counted before).
    #[test]
    fn rule5_a_fault_before_the_first_arm_is_counted() {
        let mut il = Interlock::new(limits());
        let mut t = 0;
        let v = run(&mut il, &mut t, 1, Some(cmd(f64::NAN)));
        assert_eq!((v.drive.pw_us, v.reason), (0.0, Reason::NonFiniteCommand));
        assert!(v.newly_tripped);
        assert_eq!(il.trips(), 1);
        // The same fault again is the same trip.
        run(&mut il, &mut t, 3, Some(cmd(f64::NAN)));
        assert_eq!(il.trips(), 1);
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

    /// The bug of issue 11 §1: a controller silent for longer than the watchdog whose command
    /// arrives in the tick the watchdog expired got its old pulse width back at once.
    #[test]
    fn rule7_a_late_command_does_not_beat_the_watchdog_it_latches() {
        let (mut il, t) = stimulating(200.0);
        for dt in [10, 20, 30] {
            assert_eq!(step(&mut il, t + dt * MS, None).drive.pw_us, 200.0);
        }
        // 35 ms without a command, then a valid one.
        let v = step(&mut il, t + 35 * MS, Some(cmd(200.0)));
        assert_eq!((v.drive.pw_us, v.reason), (0.0, Reason::Watchdog));
        assert!(v.newly_tripped, "an expired watchdog is a trip");
        assert_eq!(il.trips(), 1);
        // Only the streak leaves it, then the ramp from 0.
        let resume = limits().resume_after_valid as u64;
        for k in 1..resume {
            let v = step(&mut il, t + 35 * MS + k * 10 * MS, Some(cmd(200.0)));
            assert_eq!(
                (v.drive.pw_us, v.reason),
                (0.0, Reason::Watchdog),
                "tick {k}"
            );
        }
        let v = step(&mut il, t + 35 * MS + resume * 10 * MS, Some(cmd(200.0)));
        assert_eq!(v.reason, Reason::None);
        assert_eq!(v.drive.pw_us, limits().slew_up_us_per_10ms);
    }

    /// A controller killed (or preempted) between its send and its notify leaves a command the
    /// loop finds only at the tick's deadline, ~10 ms after it was sent (seen in CI: stimulation
    /// off 39.8 ms after the kill, with a 30 ms watchdog). The watchdog counts from the send.
    #[test]
    fn rule3_the_watchdog_counts_from_when_the_command_was_sent_not_when_it_was_noticed() {
        let (mut il, t) = stimulating(200.0);
        let sensed = t + 10 * MS;
        let sent = sensed + MS / 2;
        let noticed = sensed + 9 * MS + 800_000;
        let command = Command {
            t_sample_ns: sensed,
            t_publish_ns: sent,
            ..cmd(200.0)
        };
        let v = settle(&mut il, noticed, sensed, &command);
        assert_eq!((v.drive.pw_us, v.reason), (200.0, Reason::None));
        assert_eq!(il.watchdog_expiry_ns(), Some(sent + limits().watchdog_ns));
        // Nothing after it: the tick 30 ms after the send (and before 30 ms after the notice)
        // stops stimulation.
        let v = step(&mut il, sent + limits().watchdog_ns + MS, None);
        assert_eq!((v.drive.pw_us, v.reason), (0.0, Reason::Watchdog));
    }

    /// A publish stamp can only shorten the watchdog: one from before the sample it answers
    /// counts from the sample, one from the future counts from now.
    #[test]
    fn rule3_a_wrong_publish_stamp_never_lengthens_the_watchdog() {
        for (stamp, counted_from) in [(0, 10 * MS), (u64::MAX, 12 * MS)] {
            let (mut il, t) = stimulating(200.0);
            let command = Command {
                t_sample_ns: t + 10 * MS,
                t_publish_ns: stamp,
                ..cmd(200.0)
            };
            settle(&mut il, t + 12 * MS, t + 10 * MS, &command);
            assert_eq!(
                il.watchdog_expiry_ns(),
                Some(t + counted_from + limits().watchdog_ns),
                "stamp {stamp}"
            );
        }
    }

    /// The loop stops stimulation the moment the watchdog expires inside a tick; the interlock
    /// must count that as its trip, so a command arriving later in that tick does not resume.
    #[test]
    fn rule7_the_loops_watchdog_stop_is_a_latched_trip() {
        let (mut il, t) = stimulating(200.0);
        assert!(il.watchdog_stop(t + 2 * MS));
        assert_eq!(il.trips(), 1);
        let v = step(&mut il, t + 5 * MS, Some(cmd(200.0)));
        assert_eq!((v.drive.pw_us, v.reason), (0.0, Reason::Watchdog));
        assert!(!v.newly_tripped, "one trip, counted once");
        assert_eq!(il.trips(), 1);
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
            let (mut il, t) = stimulating(200.0);
            let v = step_from(&mut il, t + 10 * MS, Some(cmd(200.0)), CONTROLLER, &bad);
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
            limits().slew_up_us_per_10ms,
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
        let max_ticks = l.max_continuous_ns / TICK_NS;
        let rest_ticks = l.forced_rest_ns / TICK_NS;
        let mut il = Interlock::new(l);
        let mut t = 0;
        let (mut on, mut rest_len, mut rests) = (0u64, 0u64, 0);
        for _ in 0..(2 * (max_ticks + rest_ticks) + 100) {
            let v = run(&mut il, &mut t, 1, Some(cmd(100.0)));
            if v.drive.pw_us > 0.0 {
                on += 1;
                assert!(on <= max_ticks, "stimulated {on} ticks in a row");
                if rest_len > 0 {
                    assert_eq!(rest_len, rest_ticks, "the rest lasts forced_rest_s");
                    rest_len = 0;
                }
            } else if on > 0 || rest_len > 0 {
                assert!(v.flags & sample_flags::FORCED_REST != 0);
                assert_eq!(v.flags & sample_flags::DOSE_LIMIT, 0);
                if on > 0 {
                    rests += 1;
                }
                on = 0;
                rest_len += 1;
            }
        }
        assert!(rests >= 2, "{rests} forced rests");
    }

    /// Steps `count` times `every` ns apart with `c`; returns every verdict.
    fn steps(
        il: &mut Interlock,
        t: &mut u64,
        every: u64,
        count: usize,
        c: Command,
    ) -> Vec<Verdict> {
        (0..count)
            .map(|_| {
                *t += every;
                step(il, *t, Some(c))
            })
            .collect()
    }

    /// Issue 11 §4: after a stall the loop catches up with ticks microseconds apart; counted in
    /// ticks, the ramp would rise several slew steps within a millisecond.
    #[test]
    fn rule7_slew_counts_time_not_ticks() {
        let (mut il, mut t) = stimulating(20.0);
        // A 25 ms stall (within the watchdog), then 20 caught-up ticks 0.2 ms apart.
        t += 25 * MS;
        let first = step(&mut il, t, Some(cmd(300.0))).drive.pw_us;
        let caught_up = steps(&mut il, &mut t, MS / 5, 20, cmd(300.0));
        let slew = limits().slew_up_us_per_10ms;
        assert!(first <= 20.0 + slew + 1e-9, "one step at most: {first}");
        let end = caught_up.last().unwrap().drive.pw_us;
        // 4 ms of caught-up ticks allow 0.4 slew steps.
        assert!(
            end - first <= slew * 0.4 + 1e-9,
            "rose {} us in 4 ms",
            end - first
        );
        assert!(end > first, "the ramp goes on");
    }

    #[test]
    fn rule7_a_forced_rest_lasts_its_time_however_fast_the_ticks_come() {
        let l = limits();
        let (mut il, mut t) = stimulating(100.0);
        // Run into the continuous limit.
        let mut v = step(&mut il, t, Some(cmd(100.0)));
        while v.flags & sample_flags::FORCED_REST == 0 {
            t += 10 * MS;
            v = step(&mut il, t, Some(cmd(100.0)));
        }
        let rest_start = t;
        // Ticks every 2 ms (as if caught up after stalls): the rest still lasts forced_rest_s.
        while v.drive.pw_us == 0.0 {
            t += 2 * MS;
            v = step(&mut il, t, Some(cmd(100.0)));
        }
        let rest = t - rest_start;
        assert!(
            rest >= l.forced_rest_ns && rest <= l.forced_rest_ns + 2 * MS,
            "rest of {} ms",
            rest / MS
        );
    }

    /// One tick at 0 resets the continuous-stimulation count; the dose limit over a sliding
    /// window is what 799 ticks on and 1 off cannot beat.
    #[test]
    fn rule5_the_dose_limit_cannot_be_beaten_by_one_tick_gaps() {
        let l = limits();
        let mut il = Interlock::new(l);
        let window = (l.dose_window_ns / TICK_NS) as usize;
        let mut on_ticks: Vec<bool> = Vec::new();
        let mut dose_rests = 0;
        let mut t = 0;
        for k in 0..(4 * window) {
            let c = if k % 800 == 799 { cmd(0.0) } else { cmd(100.0) };
            t += 10 * MS;
            let v = step(&mut il, t, Some(c));
            if v.flags & sample_flags::DOSE_LIMIT != 0 && on_ticks.last() == Some(&true) {
                dose_rests += 1;
            }
            on_ticks.push(v.drive.pw_us > 0.0);
            let from = on_ticks.len().saturating_sub(window);
            let dose = on_ticks[from..].iter().filter(|on| **on).count() as u64 * TICK_NS;
            assert!(
                dose <= l.max_dose_ns,
                "tick {k}: {} s of stimulation in the last {} s",
                dose as f64 * 1e-9,
                window / 100
            );
        }
        assert!(dose_rests >= 2, "the dose limit never acted ({dose_rests})");
    }

    /// The window slides by ticks, the buckets by seconds: stimulation in the tail of the oldest
    /// second still counts. On-off patterns at every phase against a second's boundary, in the
    /// tightest window the config allows and in the default one. Patterns 99 on / 20 off (tight
    /// window) and 50 on / 5 off (default) bind while the oldest second still holds stimulation:
    /// counting only `window_s` buckets (that partial second left out, the bug mended in
    /// 80541da) lets them reach 8.4 s in 10 s and 36.4 s in 60 s, and this test fails.
    #[test]
    fn rule5_the_dose_limit_holds_over_every_sliding_window() {
        let mut tight = config();
        tight.safety.dose_window_s = 10.0;
        tight.safety.max_dose_s = 8.0;
        tight.safety.forced_rest_s = 5.0;
        let cases = [
            (tight.clone(), 5000, 0, 0),
            (tight.clone(), 70, 30, 55),
            (tight.clone(), 95, 5, 3),
            (tight.clone(), 40, 10, 97),
            (tight.clone(), 150, 50, 0),
            (tight, 99, 20, 50),
            (config(), 100_000, 0, 0),
            (config(), 50, 5, 0),
        ];
        for (cfg, on, off, phase) in cases {
            let l = Limits::from_config(&cfg);
            let window = (l.dose_window_ns / TICK_NS) as usize;
            let mut il = Interlock::new(l);
            let mut on_ticks: Vec<bool> = Vec::new();
            let mut in_window = 0u64;
            let mut t = 0;
            for k in 0..(3 * window) {
                let stimulate = k >= phase && (k - phase) % (on + off) < on;
                t += 10 * MS;
                let v = step(&mut il, t, Some(cmd(if stimulate { 100.0 } else { 0.0 })));
                on_ticks.push(v.drive.pw_us > 0.0);
                in_window += u64::from(v.drive.pw_us > 0.0);
                if on_ticks.len() > window {
                    in_window -= u64::from(on_ticks[on_ticks.len() - 1 - window]);
                }
                let dose = in_window * TICK_NS;
                assert!(
                    dose <= l.max_dose_ns,
                    "pattern {on}/{off} at phase {phase}, tick {k}: {} s in the last {} s",
                    dose as f64 * 1e-9,
                    window / 100
                );
            }
        }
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
        let mut il = Interlock::new(assist_limits());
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

    #[test]
    fn rule8_assist_commands_are_refused_outside_an_assist_session() {
        let (mut il, mut t) = stimulating(200.0);
        let v = run(&mut il, &mut t, 1, Some(assist(100.0, 2.0)));
        assert_eq!(v.reason, Reason::ModeNotAllowed);
        assert_eq!((v.drive.pw_us, v.drive.motor), (0.0, Motor::Hold));
        // Alternating +-motor_max never moves the motor in a protocol session.
        let m = limits().motor_max_nm;
        for k in 0..50 {
            let v = run(
                &mut il,
                &mut t,
                1,
                Some(assist(0.0, if k % 2 == 0 { m } else { -m })),
            );
            assert_eq!(v.drive.motor, Motor::Hold);
        }
    }

    #[test]
    fn rule7_motor_torque_is_rate_limited_in_time() {
        let l = assist_limits();
        let mut il = Interlock::new(l);
        let mut t = 0;
        let v = run(&mut il, &mut t, 9, Some(assist(0.0, 3.0)));
        assert_eq!(v.drive.motor, Motor::Hold, "unarmed");
        // The motor leaves its hold from the torque the SEA carries (stiffness x deflection).
        let sea = l.sea_stiffness_nm_per_rad * ok_reading().sea_deflection_rad;
        let v = run(&mut il, &mut t, 1, Some(assist(0.0, 3.0)));
        assert_eq!(v.drive.motor, Motor::Torque(sea + l.motor_slew_nm_per_10ms));
        let mut prev = sea + l.motor_slew_nm_per_10ms;
        let m = l.motor_max_nm;
        for k in 0..100 {
            let every = if k % 10 < 5 { 10 * MS } else { MS / 2 };
            t += every;
            let want = if k % 2 == 0 { m } else { -m };
            let v = step(&mut il, t, Some(assist(0.0, want)));
            let Motor::Torque(nm) = v.drive.motor else {
                panic!("tick {k}: motor not torque-driven: {v:?}");
            };
            let allowed = l.motor_slew_nm_per_10ms * (every as f64 / (10 * MS) as f64).min(1.0);
            assert!(
                (nm - prev).abs() <= allowed + 1e-12,
                "tick {k}: {prev} -> {nm} N.m in {} us",
                every / 1000
            );
            prev = nm;
        }
    }

    #[test]
    fn rule6_commands_from_another_publisher_are_rejected_and_trip() {
        let (mut il, t) = stimulating(200.0);
        assert_eq!(il.pinned_publisher(), Some(CONTROLLER));
        // A rogue's perfectly valid command.
        let v = step_from(&mut il, t + 10 * MS, Some(cmd(300.0)), ROGUE, &ok_reading());
        assert_eq!((v.drive.pw_us, v.reason), (0.0, Reason::ForeignPublisher));
        assert!(v.newly_tripped);
        assert_eq!(il.foreign_commands(), 1);
        // It never arms the interlock, however long it goes on.
        for k in 2..40 {
            let v = step_from(
                &mut il,
                t + k * 10 * MS,
                Some(cmd(300.0)),
                ROGUE,
                &ok_reading(),
            );
            assert_eq!(v.drive.pw_us, 0.0);
        }
        assert_eq!(il.pinned_publisher(), Some(CONTROLLER));
    }

    #[test]
    fn rule6_a_new_controller_takes_over_only_after_release_and_arms_from_zero() {
        let (mut il, mut t) = stimulating(200.0);
        il.release_publisher();
        let next: PublisherId = 0xC1;
        let mut v = step_from(&mut il, t + 10 * MS, Some(cmd(200.0)), next, &ok_reading());
        assert_eq!((v.drive.pw_us, v.reason), (0.0, Reason::NotArmed));
        for _ in 1..limits().resume_after_valid {
            t += 10 * MS;
            v = step_from(&mut il, t + 10 * MS, Some(cmd(200.0)), next, &ok_reading());
        }
        assert_eq!(v.reason, Reason::None);
        assert_eq!(v.drive.pw_us, limits().slew_up_us_per_10ms, "ramps from 0");
        assert_eq!(il.pinned_publisher(), Some(next));
    }

    /// A rogue rejected while the controller lived is not pinned when the controller dies.
    #[test]
    fn rule6_a_rejected_rogue_never_becomes_the_controller() {
        let (mut il, mut t) = stimulating(200.0);
        t += 10 * MS;
        step_from(&mut il, t, Some(cmd(300.0)), ROGUE, &ok_reading());
        il.release_publisher();
        for _ in 0..50 {
            t += 10 * MS;
            let v = step_from(&mut il, t, Some(cmd(300.0)), ROGUE, &ok_reading());
            assert_eq!((v.drive.pw_us, v.reason), (0.0, Reason::ForeignPublisher));
        }
        assert_eq!(il.pinned_publisher(), None);
    }

    #[test]
    fn rule6_a_command_stamped_for_another_sample_trips() {
        let (mut il, t) = stimulating(200.0);
        let c = Command {
            t_sample_ns: t,
            ..cmd(200.0)
        };
        let v = settle(&mut il, t + 10 * MS, t + 10 * MS, &c);
        assert_eq!((v.drive.pw_us, v.reason), (0.0, Reason::WrongSample));
    }

    #[test]
    fn rules_count_session_time_at_a_time_scale() {
        let mut cfg = config();
        cfg.device.time_scale = 10.0;
        let l = Limits::from_config(&cfg);
        // 1 ms wall ticks are 10 ms session ticks: one full slew step each.
        let mut il = Interlock::new(l);
        let mut t = 0;
        for _ in 0..10 {
            t += MS;
            step(&mut il, t, Some(cmd(0.0)));
        }
        t += MS;
        let v = step(&mut il, t, Some(cmd(300.0)));
        assert_eq!(v.drive.pw_us, l.slew_up_us_per_10ms);
    }
}
