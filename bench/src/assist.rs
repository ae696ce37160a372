//! `fes-bench assist`: the assist controller in closed loop on the virtual subject, with fatigue
//! management against a fixed FES share.
//!
//! The processes' own pieces run in one thread, tick by tick in the pipeline's order: the subject
//! is read, eq. 6 measures its torque, the estimator calibrates on the protocol's first cycle and
//! then tracks with the particle filter, the controller answers, the interlock vets the command,
//! the subject takes the drive. No IPC and no wall clock: ten minutes of exercise take seconds,
//! the result is repeatable from the seed, and it equals a live session in which no estimate was
//! late (the live processes run the same structs).

use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context, bail};
use serde::Serialize;

use fes_acquisition_core::device::{Device, Reading};
use fes_acquisition_core::interlock::Verdict;
use fes_acquisition_core::tick::{Received, TickCore};
use fes_acquisition_core::virtual_subject::VirtualSubject;
use fes_controller_core::assist::Assist;
use fes_controller_core::control::{Controller, Plan};
use fes_estimator_core::fit::fit_logistic;
use fes_estimator_core::session::EstimatorSession;
use fes_shared::config::{Config, ControllerMode, TICK_NS, TICK_S};
use fes_shared::messages::{Calibration, Command, Estimate, Mode, Sample, sample_flags};

/// Pulse width and length of the capacity test of the subject's true fatigue (DESIGN.md's check).
const TEST_PW_US: f64 = 300.0;
const TEST_S: f64 = 1.5;
/// How often the true capacity is sampled during the exercise (ticks: 10 s).
const CAPACITY_EVERY_TICKS: u64 = 1000;
/// Longest calibration the evaluation waits for (s of session time).
const CALIBRATION_LIMIT_S: f64 = 600.0;

/// The estimator process's own per-sample core, with each requested fit made at once (it still
/// takes effect `FIT_DELAY_TICKS` after its cycle, as live).
fn estimate(
    session: &mut EstimatorSession,
    s: &Sample,
) -> anyhow::Result<(Estimate, Option<Calibration>)> {
    let mut step = session.step(s)?;
    if let Some(cycle) = step.fit_request.take() {
        let fit = fit_logistic(&cycle.points);
        session.fit_done(cycle, fit);
    }
    Ok((step.estimate, step.calibrated.map(|c| c.calibration)))
}

/// What one run measured.
#[derive(Debug, Clone, Serialize)]
pub struct Outcome {
    pub label: String,
    /// Session time at which the exercise began (after calibration, s).
    pub assist_start_s: f64,
    pub exercise_s: f64,
    /// RMSE between the needed torque and the torque delivered (true FES + SEA), N.m.
    pub rmse_nm: f64,
    pub peak_needed_nm: f64,
    /// RMSE between the reference angle and the true elbow angle (rad).
    pub angle_rmse_rad: f64,
    /// Time with a pulse width > 0 during the exercise (s).
    pub stimulation_s: f64,
    /// Fatigue-management rests taken.
    pub rests: u32,
    /// Ticks of the interlock's continuous-stimulation forced rest, and its trips.
    pub forced_rest_s: f64,
    pub interlock_trips: u64,
    /// True FES torque delivered / needed torque, summed over the exercise.
    pub fes_fraction: f64,
    /// Mean commanded FES share in the FES half of each period, per minute of exercise.
    pub share_by_minute: Vec<f64>,
    /// Ding's A against rest at the end (1 = fresh).
    pub a_relative_end: f64,
    /// Peak force of a 1.5 s test at 300 us at the end, against the fresh muscle's.
    pub capacity_end: f64,
    /// The lowest of that capacity, sampled every 10 s of exercise.
    pub capacity_min: f64,
    pub max_motor_nm: f64,
}

/// One tick of the exercise, for `--out` (CSV).
#[derive(Debug, Clone, Copy)]
struct Row {
    t_s: f64,
    mode: u32,
    pw_us: f64,
    needed_nm: f64,
    /// Filled at the next tick, when the period is over.
    delivered_nm: f64,
    fes_true_nm: f64,
    motor_nm: f64,
    fes_share: f64,
    theta_rad: f64,
    theta_ref_rad: f64,
    /// The controller's fatigue index, and the subject's true capacity (sampled every 10 s,
    /// NaN between).
    fatigue_index: f64,
    capacity: f64,
}

fn to_csv(rows: &[Row]) -> String {
    let mut out = String::from(
        "t_s,mode,pw_us,needed_nm,delivered_nm,fes_true_nm,motor_nm,fes_share,theta_rad,theta_ref_rad,fatigue_index,capacity\n",
    );
    for r in rows {
        let _ = writeln!(
            out,
            "{},{},{},{},{},{},{},{},{},{},{},{}",
            r.t_s,
            r.mode,
            r.pw_us,
            r.needed_nm,
            r.delivered_nm,
            r.fes_true_nm,
            r.motor_nm,
            r.fes_share,
            r.theta_rad,
            r.theta_ref_rad,
            r.fatigue_index,
            r.capacity
        );
    }
    out
}

/// The pipeline's processes in one thread: the subject is read, acquisition's core makes the
/// sample, the estimator and the controller answer it, the interlock settles the command and the
/// subject takes the drive.
struct Pipeline {
    subject: VirtualSubject,
    core: TickCore,
    estimator: EstimatorSession,
    controller: Controller,
}

impl Pipeline {
    /// Tick `k` on reading `r`: the controller's command and the interlock's verdict on it.
    fn tick(&mut self, k: u64, r: &Reading) -> anyhow::Result<(Command, Verdict)> {
        let (sample, stop) = self.core.sense(k, k * TICK_NS, r);
        if let Some(drive) = stop {
            self.subject.apply(drive).context("virtual subject")?;
        }
        let (estimate, calibration) = estimate(&mut self.estimator, &sample)?;
        if let Some(c) = calibration {
            self.controller.calibrated(&c);
        }
        let cmd = self.controller.step(&sample, Some(&estimate));
        let now = k * TICK_NS + TICK_NS / 2;
        let received = Received {
            command: cmd,
            publisher: 1,
            arrived_ns: now,
        };
        let verdict = self
            .core
            .settle(now, (k + 1) * TICK_NS, Some(&received), r)
            .verdict;
        self.subject
            .apply(verdict.drive)
            .context("virtual subject")?;
        Ok((cmd, verdict))
    }
}

/// What the exercise accumulates, tick by tick, for its [`Outcome`].
struct Tally {
    /// Needed torque of the last command, judged when its period is over.
    pending: Option<f64>,
    sq_err: f64,
    sq_angle: f64,
    n: u64,
    peak: f64,
    max_motor: f64,
    fes_sum: f64,
    needed_sum: f64,
    stim_ticks: u64,
    forced_ticks: u64,
    /// (sum of the FES share in the FES half of the period, ticks) per minute.
    minutes: Vec<(f64, u64)>,
    min_capacity: f64,
}

impl Tally {
    fn new() -> Self {
        Self {
            pending: None,
            sq_err: 0.0,
            sq_angle: 0.0,
            n: 0,
            peak: 0.0,
            max_motor: 0.0,
            fes_sum: 0.0,
            needed_sum: 0.0,
            stim_ticks: 0,
            forced_ticks: 0,
            minutes: Vec::new(),
            min_capacity: f64::INFINITY,
        }
    }

    /// The last command's period is over: what it delivered (reading `r`, the SEA's torque),
    /// against what it needed; completes its row.
    fn period_over(&mut self, r: &Reading, sea_nm: f64, rows: &mut [Row]) {
        let Some(needed) = self.pending.take() else {
            return;
        };
        let delivered = r.tau_fes_true_nm + sea_nm;
        self.sq_err += (needed - delivered).powi(2);
        self.n += 1;
        self.fes_sum += r.tau_fes_true_nm;
        self.needed_sum += needed;
        if let Some(row) = rows.last_mut() {
            row.delivered_nm = delivered;
            row.fes_true_nm = r.tau_fes_true_nm;
        }
    }

    /// One tick of the exercise, `te` s into it, with the elbow at `theta_rad` after the drive
    /// and the true capacity if it was sampled: its row, delivered torque still to come.
    fn exercise_tick(
        &mut self,
        te: f64,
        cmd: &Command,
        verdict: &Verdict,
        assist: &Assist,
        theta_rad: f64,
        capacity: Option<f64>,
    ) -> Row {
        let r_ref = assist.reference(te);
        let applied = verdict.drive;
        self.pending = Some(cmd.needed_nm);
        self.sq_angle += (r_ref.theta_rad - theta_rad).powi(2);
        self.peak = self.peak.max(cmd.needed_nm.abs());
        self.max_motor = self.max_motor.max(applied.motor.torque_nm().abs());
        self.stim_ticks += u64::from(applied.pw_us > 0.0);
        self.forced_ticks += u64::from(verdict.flags & sample_flags::FORCED_REST != 0);
        if let Some(c) = capacity {
            self.min_capacity = self.min_capacity.min(c);
        }
        let minute = (te / 60.0) as usize;
        if self.minutes.len() <= minute {
            self.minutes.resize(minute + 1, (0.0, 0));
        }
        if r_ref.fes_phase {
            self.minutes[minute].0 += cmd.fes_share;
            self.minutes[minute].1 += 1;
        }
        Row {
            t_s: te,
            mode: cmd.mode,
            pw_us: applied.pw_us,
            needed_nm: cmd.needed_nm,
            delivered_nm: f64::NAN,
            fes_true_nm: f64::NAN,
            motor_nm: applied.motor.torque_nm(),
            fes_share: cmd.fes_share,
            theta_rad,
            theta_ref_rad: r_ref.theta_rad,
            fatigue_index: assist.fatigue().index(),
            capacity: capacity.unwrap_or(f64::NAN),
        }
    }
}

/// Runs calibration plus `exercise_s` of assist with `cfg` (its `[assist]` decides managed or
/// fixed share); appends every exercise tick to `rows`.
fn run(cfg: &Config, label: &str, exercise_s: f64, rows: &mut Vec<Row>) -> anyhow::Result<Outcome> {
    let mut cfg = cfg.clone();
    cfg.controller.mode = ControllerMode::Assist;
    cfg.validate().context("assist evaluation config")?;
    let subject = VirtualSubject::new(&cfg.subject, cfg.session.seed);
    let fresh = subject.muscle().test_force_n(TEST_PW_US, TEST_S);
    let mut p = Pipeline {
        subject,
        // Acquisition's own tick core: the same Sample and the same interlock as the live loop.
        core: TickCore::new(&cfg, true),
        estimator: EstimatorSession::new(&cfg),
        controller: Controller::new(Plan::from_config(&cfg)),
    };
    let exercise_ticks = (exercise_s / TICK_S).round() as u64;
    let mut start: Option<u64> = None;
    let mut tally = Tally::new();
    for k in 0u64.. {
        let r = p.subject.read().context("virtual subject")?;
        tally.period_over(&r, p.subject.sea_torque_nm(), rows);
        if start.is_some_and(|s0| k >= s0 + exercise_ticks) {
            break;
        }
        if start.is_none() && k as f64 * TICK_S > CALIBRATION_LIMIT_S {
            bail!("{label}: no calibration within {CALIBRATION_LIMIT_S} s");
        }
        let (cmd, verdict) = p.tick(k, &r)?;
        if start.is_none() && cmd.mode == Mode::Assist as u32 {
            start = Some(k);
        }
        if let (Some(s0), Some(a)) = (start, p.controller.assist()) {
            let capacity = ((k - s0) % CAPACITY_EVERY_TICKS == 0)
                .then(|| p.subject.muscle().test_force_n(TEST_PW_US, TEST_S) / fresh);
            let te = (k - s0) as f64 * TICK_S;
            rows.push(tally.exercise_tick(te, &cmd, &verdict, a, p.subject.elbow_rad(), capacity));
        }
    }
    let s0 = start.expect("the loop ends only after the exercise started");
    let t = &tally;
    Ok(Outcome {
        label: label.into(),
        assist_start_s: s0 as f64 * TICK_S,
        exercise_s,
        rmse_nm: (t.sq_err / t.n.max(1) as f64).sqrt(),
        peak_needed_nm: t.peak,
        angle_rmse_rad: (t.sq_angle / t.n.max(1) as f64).sqrt(),
        stimulation_s: t.stim_ticks as f64 * TICK_S,
        rests: p.controller.assist().map_or(0, |a| a.fatigue().rests()),
        forced_rest_s: t.forced_ticks as f64 * TICK_S,
        interlock_trips: p.core.interlock().trips(),
        fes_fraction: t.fes_sum / t.needed_sum,
        share_by_minute: t
            .minutes
            .iter()
            .map(|(sum, n)| if *n > 0 { sum / *n as f64 } else { 0.0 })
            .collect(),
        a_relative_end: p.subject.muscle().a_relative(),
        capacity_end: p.subject.muscle().test_force_n(TEST_PW_US, TEST_S) / fresh,
        capacity_min: t.min_capacity,
        max_motor_nm: t.max_motor,
    })
}

/// Both controllers on the same subject and seed, as printed by `fes-bench assist`.
#[derive(Debug, Clone, Serialize)]
pub struct Evaluation {
    pub seed: u64,
    pub fatigue_factor: f64,
    pub exercise: String,
    pub fes_share: f64,
    pub managed: Outcome,
    pub fixed: Outcome,
    /// Managed RMSE within 10% of the peak needed torque.
    pub rmse_goal_met: bool,
    /// Managed ends with more capacity than fixed share.
    pub fatigue_goal_met: bool,
}

/// Runs the fatigue-managed and the fixed-share controller for `exercise_s` each; writes their
/// per-tick traces to `out` if given.
pub fn evaluate(cfg: &Config, exercise_s: f64, out: Option<&Path>) -> anyhow::Result<Evaluation> {
    let mut results = Vec::new();
    for (label, managed) in [("fatigue-managed", true), ("fixed share", false)] {
        let mut c = cfg.clone();
        c.assist.fatigue_managed = managed;
        let mut rows = Vec::new();
        let outcome = run(&c, label, exercise_s, &mut rows)?;
        if let Some(dir) = out {
            std::fs::create_dir_all(dir).with_context(|| format!("create {}", dir.display()))?;
            let file = dir.join(if managed { "managed.csv" } else { "fixed.csv" });
            std::fs::write(&file, to_csv(&rows))
                .with_context(|| format!("write {}", file.display()))?;
        }
        results.push(outcome);
    }
    let fixed = results.pop().expect("two runs");
    let managed = results.pop().expect("two runs");
    Ok(Evaluation {
        seed: cfg.session.seed,
        fatigue_factor: cfg.subject.fatigue_factor,
        exercise: format!("{:?}", cfg.assist.exercise).to_lowercase(),
        fes_share: cfg.assist.fes_share,
        rmse_goal_met: managed.rmse_nm <= 0.1 * managed.peak_needed_nm,
        fatigue_goal_met: managed.capacity_end > fixed.capacity_end,
        managed,
        fixed,
    })
}

/// The evaluation as a Markdown table and the verdict on the goals.
pub fn table(e: &Evaluation) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{} exercise, {:.0} s after calibration, fatigue factor {}, FES share {}, seed {}\n",
        e.exercise, e.managed.exercise_s, e.fatigue_factor, e.fes_share, e.seed
    );
    let _ = writeln!(
        s,
        "| controller | RMSE needed vs delivered | of peak needed | angle RMSE | stimulation | FES rests | FES part of the torque | A / A_rest at end | capacity at end (lowest) | max motor |"
    );
    let _ = writeln!(
        s,
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"
    );
    for o in [&e.managed, &e.fixed] {
        let _ = writeln!(
            s,
            "| {} | {:.3} N.m | {:.1}% of {:.2} N.m | {:.3} rad | {:.0} s | {} | {:.0}% | {:.3} | {:.3} ({:.3}) | {:.2} N.m |",
            o.label,
            o.rmse_nm,
            100.0 * o.rmse_nm / o.peak_needed_nm,
            o.peak_needed_nm,
            o.angle_rmse_rad,
            o.stimulation_s,
            o.rests,
            100.0 * o.fes_fraction,
            o.a_relative_end,
            o.capacity_end,
            o.capacity_min,
            o.max_motor_nm
        );
    }
    let _ = writeln!(
        s,
        "\ncapacity: the subject's true peak force in a 1.5 s test at {TEST_PW_US} us against the fresh muscle's"
    );
    let _ = writeln!(
        s,
        "\nFES share by minute (mean over the FES half of each period):"
    );
    for o in [&e.managed, &e.fixed] {
        let shares: Vec<String> = o
            .share_by_minute
            .iter()
            .map(|v| format!("{v:.2}"))
            .collect();
        let _ = writeln!(s, "  {:<16} {}", o.label, shares.join(" "));
    }
    let verdict = |met| if met { "met" } else { "NOT met" };
    let _ = writeln!(
        s,
        "\ngoal: fatigue-managed RMSE <= 10% of the peak needed torque: {}",
        verdict(e.rmse_goal_met)
    );
    let _ = writeln!(
        s,
        "goal: fatigue-managed ends less fatigued (capacity {:.3}) than fixed share ({:.3}): {}",
        e.managed.capacity_end,
        e.fixed.capacity_end,
        verdict(e.fatigue_goal_met)
    );
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn assist_config() -> Config {
        Config::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/assist.toml"))
            .expect("config/assist.toml loads")
    }

    #[test]
    fn fatigue_management_tracks_the_needed_torque_and_spares_the_muscle() {
        // Four minutes of the shipped assist session: enough for the fixed share to tire the
        // muscle. Whether the managed controller also rests in them (rather than only shifting
        // the share to the motor) depends on the noise at the shipped published fatigue rates:
        // seeds 1-8 rested in 2 of 8 runs (seed 1 did with rand_distr's noise, not with
        // fes-subject's). At 5x the rates every one of those seeds rests 2-3 times, so the rest
        // is checked there.
        let e = evaluate(&assist_config(), 240.0, None).unwrap();
        assert!(e.rmse_goal_met, "{}", table(&e));
        let mut moderate = assist_config();
        moderate.subject.fatigue_factor = 5.0;
        let m = evaluate(&moderate, 240.0, None).unwrap();
        assert!(m.managed.rests >= 1, "{}", table(&m));
        assert!(m.rmse_goal_met, "{}", table(&m));
        assert!(
            e.managed.capacity_end > e.fixed.capacity_end + 0.1,
            "{}",
            table(&e)
        );
        // Fatigue management hands work to the motor, it does not drop the patient's exercise.
        assert!(e.managed.angle_rmse_rad < 0.05, "{}", table(&e));
        assert!(e.managed.stimulation_s < e.fixed.stimulation_s);
        assert!(
            e.managed.fes_fraction > 0.05,
            "FES still helps: {}",
            table(&e)
        );
    }

    #[test]
    fn an_evaluation_is_repeatable_from_its_seed() {
        let cfg = assist_config();
        let a = evaluate(&cfg, 30.0, None).unwrap();
        let b = evaluate(&cfg, 30.0, None).unwrap();
        let json = |e: &Evaluation| serde_json::to_string(e).unwrap();
        assert_eq!(json(&a), json(&b), "every figure, bit for bit");
        let mut other = cfg.clone();
        other.session.seed += 1;
        let c = evaluate(&other, 30.0, None).unwrap();
        assert_ne!(a.managed.rmse_nm, c.managed.rmse_nm);
    }
}
