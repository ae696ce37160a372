//! The pulse-width rules, pure: state, ceiling (checked by the caller), slew limit, link
//! watchdog and latched trips. No hardware, no frames; [`crate::Board`] wires it up.
//!
//! Every method returns the change of the applied pulse width it made, if any, so the caller
//! can set the stimulator (first, when it falls) and log the change.

use crate::event_log::{Event, Reason};
use crate::limits::{Limits, TICK_US};

/// Why a board stopped stimulating and waits for ARM.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TripReason {
    /// No accepted Drive for `link_watchdog_ms` of board time while armed.
    Watchdog,
    /// An implausible sensor sample.
    Sensor,
    /// A Drive with STOP: the host shut down.
    Shutdown,
}

impl TripReason {
    fn log_reason(self) -> Reason {
        match self {
            TripReason::Watchdog => Reason::Watchdog,
            TripReason::Sensor => Reason::Fault,
            TripReason::Shutdown => Reason::Shutdown,
        }
    }
}

/// The board's safety state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum State {
    /// After boot and after each Hello: pulse width 0 until a Drive with ARM.
    Unarmed,
    /// Applying accepted Drives within the limits.
    Armed,
    /// Latched at pulse width 0 until a Drive with ARM; it then ramps from 0.
    Tripped(TripReason),
}

/// What an accepted Drive asks of the guard.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Request {
    /// Pulse width, 0.1 us, already checked against the ceiling.
    pub pw_x10us: u16,
    pub arm: bool,
    pub stop: bool,
}

#[derive(Debug, Clone)]
pub struct Guard {
    limits: Limits,
    state: State,
    /// What the last accepted Drive asked (0 when not armed).
    requested_x10us: u16,
    applied_x10us: u16,
    /// Board time of the last accepted Drive: the watchdog runs from it.
    last_drive_us: Option<u64>,
    /// Board time of the last rise: the next may come `TICK_US` later at the earliest.
    last_rise_us: Option<u64>,
}

impl Guard {
    pub fn new(limits: Limits) -> Self {
        Self {
            limits,
            state: State::Unarmed,
            requested_x10us: 0,
            applied_x10us: 0,
            last_drive_us: None,
            last_rise_us: None,
        }
    }

    pub fn state(&self) -> State {
        self.state
    }

    pub fn applied_x10us(&self) -> u16 {
        self.applied_x10us
    }

    pub fn last_drive_us(&self) -> Option<u64> {
        self.last_drive_us
    }

    /// True while the slew limit holds the applied pulse width below an armed request.
    pub fn limited(&self) -> bool {
        self.state == State::Armed && self.applied_x10us < self.requested_x10us
    }

    /// An accepted Drive at board time `t_us`. It refreshes the watchdog in every state; it
    /// moves the pulse width only when armed (or arming). STOP wins over ARM.
    pub fn drive(&mut self, t_us: u64, r: Request) -> Option<Event> {
        self.last_drive_us = Some(t_us);
        if r.stop {
            return self.trip(t_us, TripReason::Shutdown);
        }
        if r.arm && self.state != State::Armed {
            // From Unarmed or a latched trip the pulse width is already 0; the ramp starts there
            // and its first step may come at once.
            self.state = State::Armed;
            self.last_rise_us = None;
        }
        if self.state != State::Armed {
            return None;
        }
        self.requested_x10us = r.pw_x10us;
        self.settle(t_us)
    }

    /// The 1 kHz tick at board time `t_us`: the watchdog, then the next slew step.
    pub fn tick(&mut self, t_us: u64) -> Option<Event> {
        if self.state != State::Armed {
            return None;
        }
        // Armed implies an accepted Drive (the one with ARM), so last_drive_us is set.
        let last = self.last_drive_us.unwrap_or(0);
        if t_us.saturating_sub(last) >= self.limits.watchdog_us {
            return self.trip(t_us, TripReason::Watchdog);
        }
        self.settle(t_us)
    }

    /// Stops stimulation at once and latches `reason` (from any state).
    pub fn trip(&mut self, t_us: u64, reason: TripReason) -> Option<Event> {
        self.state = State::Tripped(reason);
        self.requested_x10us = 0;
        let last_drive_us = match reason {
            TripReason::Watchdog => self.last_drive_us,
            _ => None,
        };
        self.set(t_us, 0, reason.log_reason(), last_drive_us)
    }

    /// A new session (Hello): back to Unarmed at pulse width 0, watchdog cleared.
    pub fn reset(&mut self, t_us: u64) -> Option<Event> {
        self.state = State::Unarmed;
        self.requested_x10us = 0;
        self.last_drive_us = None;
        self.set(t_us, 0, Reason::Command, None)
    }

    /// Moves the applied pulse width toward the request: down at once, up by at most one slew
    /// step per `TICK_US` of board time.
    fn settle(&mut self, t_us: u64) -> Option<Event> {
        let want = self.requested_x10us;
        let have = self.applied_x10us;
        if want < have {
            return self.set(t_us, want, Reason::Command, None);
        }
        if want == have {
            return None;
        }
        let step_due = self
            .last_rise_us
            .is_none_or(|t| t_us.saturating_sub(t) >= TICK_US);
        if !step_due {
            return None;
        }
        self.last_rise_us = Some(t_us);
        let next = want.min(have.saturating_add(self.limits.slew_up_x10us));
        let reason = if next == want {
            Reason::Command
        } else {
            Reason::Limit
        };
        self.set(t_us, next, reason, None)
    }

    fn set(
        &mut self,
        t_us: u64,
        pw_x10us: u16,
        reason: Reason,
        last_drive_us: Option<u64>,
    ) -> Option<Event> {
        if pw_x10us == self.applied_x10us {
            return None;
        }
        self.applied_x10us = pw_x10us;
        Some(Event {
            t_board_us: t_us,
            pw_x10us,
            reason,
            last_drive_us,
        })
    }
}
