//! The command for one tick, from the sample, the estimate and the mode.

use fes_shared::messages::{Command, Estimate, Mode, Sample, command_flags};

use crate::protocol::Protocol;

/// What the controller does this session.
#[derive(Debug, Clone, PartialEq)]
pub enum Plan {
    /// No stimulation.
    Idle,
    /// The paper's protocol.
    Protocol(Protocol),
}

#[derive(Debug, Clone)]
pub struct Controller {
    plan: Plan,
}

impl Controller {
    pub fn new(plan: Plan) -> Self {
        Self { plan }
    }

    /// Command k for Sample k. `estimate` is Estimate k if it arrived in time; without it FES is
    /// held at 0 (an estimator that fell silent must never leave stimulation running blind).
    pub fn step(&mut self, sample: &Sample, estimate: Option<&Estimate>) -> Command {
        let mut cmd = Command {
            seq: sample.seq,
            t_sample_ns: sample.t_sample_ns,
            t_publish_ns: 0,
            pw_us: 0.0,
            motor_nm: 0.0,
            needed_nm: 0.0,
            fes_target_nm: 0.0,
            fes_share: 0.0,
            mode: Mode::Idle as u32,
            flags: 0,
        };
        match &self.plan {
            Plan::Idle => {}
            Plan::Protocol(p) => {
                let phase = p.at(sample.seq);
                cmd.mode = Mode::Protocol as u32;
                cmd.pw_us = phase.pw_us;
                cmd.fes_share = 1.0;
                if phase.done {
                    cmd.flags |= command_flags::PROTOCOL_DONE;
                }
            }
        }
        if estimate.is_none() {
            cmd.flags |= command_flags::ESTIMATE_LATE;
            cmd.pw_us = 0.0;
        }
        cmd
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fes_shared::config::Protocol as ProtocolConfig;

    #[test]
    fn protocol_commands_follow_the_protocol_and_stop_without_an_estimate() {
        let p = Protocol::new(&ProtocolConfig::default());
        let k = p.stimulation_start(0, 0) + 100;
        let mut c = Controller::new(Plan::Protocol(p.clone()));
        let s = Sample {
            seq: k,
            t_sample_ns: 42,
            ..Sample::default()
        };
        let e = Estimate {
            seq: k,
            ..Estimate::default()
        };
        let cmd = c.step(&s, Some(&e));
        assert_eq!((cmd.seq, cmd.t_sample_ns), (k, 42));
        assert_eq!(cmd.pw_us, p.at(k).pw_us);
        assert!(cmd.pw_us > 0.0);
        assert_eq!(cmd.mode, Mode::Protocol as u32);
        let late = c.step(&s, None);
        assert_eq!(late.pw_us, 0.0);
        assert!(late.flags & command_flags::ESTIMATE_LATE != 0);
    }

    #[test]
    fn idle_never_stimulates() {
        let mut c = Controller::new(Plan::Idle);
        let s = Sample {
            seq: 500,
            ..Sample::default()
        };
        assert_eq!(c.step(&s, Some(&Estimate::default())).pw_us, 0.0);
    }
}
