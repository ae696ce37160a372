//! The command for one tick, from the sample, the estimate and the mode.

use fes_shared::arm::ArmModel;
use fes_shared::config::{
    Assist as AssistConfig, Config, ControllerMode, Protocol as ProtocolConfig, Safety,
};
use fes_shared::messages::{
    Calibration, Command, Estimate, Mode, Sample, command_flags, estimate_flags, sample_flags,
};
use fes_shared::model::Params;

use crate::assist::Assist;
use crate::protocol::Protocol;

/// What the controller does this session.
#[derive(Debug, Clone, PartialEq)]
pub enum Plan {
    /// No stimulation.
    Idle,
    /// The paper's protocol.
    Protocol(Protocol),
    /// The protocol until the estimator has calibrated, then assist-as-needed.
    Assist(AssistPlan),
}

/// The pieces of an assist session.
#[derive(Debug, Clone, PartialEq)]
pub struct AssistPlan {
    /// Runs until the first calibrated estimate (cycles repeat if a calibration fails).
    pub calibration: Protocol,
    pub assist: AssistConfig,
    pub arm: ArmModel,
    pub safety: Safety,
}

impl Plan {
    /// The plan `controller.mode` names.
    pub fn from_config(cfg: &Config) -> Self {
        match cfg.controller.mode {
            ControllerMode::Protocol => Self::Protocol(Protocol::new(&cfg.protocol)),
            ControllerMode::Assist => Self::Assist(AssistPlan {
                calibration: Protocol::new(&ProtocolConfig {
                    cycles: 0,
                    ..cfg.protocol.clone()
                }),
                assist: cfg.assist.clone(),
                arm: ArmModel::from_config(&cfg.subject),
                safety: cfg.safety.clone(),
            }),
            ControllerMode::Idle => Self::Idle,
        }
    }
}

#[derive(Debug, Clone)]
pub struct Controller {
    plan: Plan,
    /// The calibrated model, from the estimator's Calibration.
    x_cal: Option<Params>,
    /// The running exercise, once an assist session has calibrated.
    assist: Option<Assist>,
    /// Pulse width of the last command (the assist's rate limit starts from it).
    last_pw_us: f64,
    /// Mode of the last command ([`Mode`] as u32).
    last_mode: u32,
}

impl Controller {
    pub fn new(plan: Plan) -> Self {
        Self {
            plan,
            x_cal: None,
            assist: None,
            last_pw_us: 0.0,
            last_mode: Mode::Idle as u32,
        }
    }

    /// The estimator's calibration: the reference of the assist's fatigue index.
    pub fn calibrated(&mut self, c: &Calibration) {
        if c.x.iter().all(|v| v.is_finite()) {
            self.x_cal = Some(c.x);
        }
    }

    /// Mode of the last command ([`Mode`] as u32).
    pub fn last_mode(&self) -> u32 {
        self.last_mode
    }

    /// The running exercise, if assist has started.
    pub fn assist(&self) -> Option<&Assist> {
        self.assist.as_ref()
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
            Plan::Protocol(p) => protocol_step(p, sample, &mut cmd),
            Plan::Assist(plan) => {
                if self.assist.is_some()
                    && estimate.is_some_and(|e| e.flags & estimate_flags::UNCALIBRATED != 0)
                {
                    // The estimator lost its calibration (it was restarted): FES cannot be dosed
                    // until it has a new one, so the protocol calibrates again and assist starts
                    // over. The motor holds meanwhile.
                    self.assist = None;
                    self.x_cal = None;
                }
                if self.assist.is_none()
                    && let Some(e) = estimate
                    && e.flags & (estimate_flags::UNCALIBRATED | estimate_flags::INVALID) == 0
                {
                    // A restarted controller that missed the Calibration judges fatigue against
                    // the first parameters it sees.
                    let x_cal = *self.x_cal.get_or_insert(e.x_avg);
                    self.assist = Some(Assist::start(
                        &plan.assist,
                        plan.arm,
                        &plan.safety,
                        x_cal,
                        sample,
                        self.last_pw_us,
                    ));
                }
                match &mut self.assist {
                    None => {
                        protocol_step(&plan.calibration, sample, &mut cmd);
                        cmd.flags |= command_flags::CALIBRATING;
                        cmd.flags &= !command_flags::PROTOCOL_DONE;
                    }
                    Some(a) if !sensors_usable(sample) => {
                        // Nothing to control with: no stimulation, the motor holds.
                        cmd.mode = Mode::Safe as u32;
                        a.interrupt(sample);
                    }
                    Some(a) => {
                        if sample.flags & sample_flags::INTERLOCK_TRIPPED != 0 {
                            a.interrupt(sample);
                        }
                        let out = a.step(sample, estimate);
                        cmd.mode = Mode::Assist as u32;
                        cmd.pw_us = out.pw_us;
                        cmd.motor_nm = out.motor_nm;
                        cmd.needed_nm = out.needed_nm;
                        cmd.fes_target_nm = out.fes_target_nm;
                        cmd.fes_share = out.fes_share;
                        cmd.flags |= out.flags;
                    }
                }
            }
        }
        if estimate.is_none() {
            cmd.flags |= command_flags::ESTIMATE_LATE;
            cmd.pw_us = 0.0;
        }
        self.last_pw_us = cmd.pw_us;
        self.last_mode = cmd.mode;
        cmd
    }
}

fn protocol_step(p: &Protocol, sample: &Sample, cmd: &mut Command) {
    let phase = p.at(sample.seq);
    cmd.mode = Mode::Protocol as u32;
    cmd.pw_us = phase.pw_us;
    cmd.fes_share = 1.0;
    if phase.done {
        cmd.flags |= command_flags::PROTOCOL_DONE;
    }
}

/// The angles assist computes with are there and plausible.
fn sensors_usable(s: &Sample) -> bool {
    s.flags & sample_flags::SENSOR_FAULT == 0
        && s.elbow_rad.is_finite()
        && s.sea_deflection_rad.is_finite()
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

    fn calibrated_estimate(seq: u64) -> Estimate {
        Estimate {
            seq,
            x_avg: [3.0, 0.03, 0.0, 220.0],
            x_pf: [3.0, 0.03, 0.0, 220.0],
            ..Estimate::default()
        }
    }

    #[test]
    fn assist_calibrates_with_the_protocol_then_assists_and_goes_safe_on_a_sensor_fault() {
        let cfg = Config {
            controller: fes_shared::config::Controller {
                mode: ControllerMode::Assist,
                ..Default::default()
            },
            ..Config::default()
        };
        let Plan::Assist(plan) = Plan::from_config(&cfg) else {
            panic!("not an assist plan");
        };
        let mut c = Controller::new(Plan::Assist(plan.clone()));
        let k = plan.calibration.stimulation_start(0, 0) + 100;
        let s = |seq| Sample {
            seq,
            elbow_rad: 0.3,
            ..Sample::default()
        };
        let uncalibrated = Estimate {
            seq: k,
            flags: estimate_flags::UNCALIBRATED,
            ..Estimate::default()
        };
        let cmd = c.step(&s(k), Some(&uncalibrated));
        assert_eq!(cmd.mode, Mode::Protocol as u32);
        assert_eq!(cmd.pw_us, plan.calibration.at(k).pw_us);
        assert!(cmd.flags & command_flags::CALIBRATING != 0);
        // The first calibrated estimate starts the exercise.
        let cmd = c.step(&s(k + 1), Some(&calibrated_estimate(k + 1)));
        assert_eq!(cmd.mode, Mode::Assist as u32);
        assert!(cmd.needed_nm > 0.0 && cmd.fes_share > 0.0);
        assert_eq!(cmd.flags & command_flags::CALIBRATING, 0);
        let faulty = Sample {
            flags: sample_flags::SENSOR_FAULT,
            elbow_rad: f64::NAN,
            ..s(k + 2)
        };
        // Stimulate for a while first, so that there is a ramp to lose.
        let mut seq = k + 2;
        let mut pw = 0.0;
        for _ in 0..100 {
            let cmd = c.step(
                &Sample {
                    pw_us: pw,
                    ..s(seq)
                },
                Some(&calibrated_estimate(seq)),
            );
            pw = cmd.pw_us;
            seq += 1;
        }
        assert!(pw > 100.0, "{pw}");
        let faulty = Sample { seq, ..faulty };
        let cmd = c.step(&faulty, Some(&calibrated_estimate(seq)));
        assert_eq!((cmd.mode, cmd.pw_us), (Mode::Safe as u32, 0.0));
        // Back from safe mode (or a trip) the pulse width ramps again from 0, not from before.
        let cmd = c.step(&s(seq + 1), Some(&calibrated_estimate(seq + 1)));
        assert_eq!(cmd.mode, Mode::Assist as u32);
        assert!(
            cmd.pw_us <= plan.assist.pw_rate_us_per_s * 0.01 + 1e-9,
            "{}",
            cmd.pw_us
        );
        let k = seq - 1;
        // A restarted estimator is uncalibrated: back to the protocol until it calibrates.
        let again = Estimate {
            seq: k + 3,
            ..uncalibrated
        };
        let cmd = c.step(&s(k + 3), Some(&again));
        assert_eq!(cmd.mode, Mode::Protocol as u32);
        assert!(c.assist().is_none() && cmd.flags & command_flags::CALIBRATING != 0);
        let cmd = c.step(&s(k + 4), Some(&calibrated_estimate(k + 4)));
        assert_eq!(cmd.mode, Mode::Assist as u32);
        // A misspelt mode is refused where the config is read, not at this match.
        let err = Config::parse("[controller]\nmode = \"asist\"").unwrap_err();
        assert!(err.to_string().contains("asist"), "{err}");
    }
}
