//! The stimulation protocol of the paper (Section 2, Fig. 2).
//!
//! Each stimulation ramps the pulse width up to its peak in `up_steps` equal steps and back to 0 in
//! `down_steps` equal steps, every step lasting `step_ms` (the paper: 20 up, 5 down, 150 ms). The
//! last of the down steps is the reset to 0, so a stimulation holds a non-zero pulse width for
//! `up_steps + down_steps - 1` steps (3.6 s in the paper's figures, "approximately 3 s" in its
//! text). After each stimulation there is a rest of `rest_s` (10 s); after the last one of a
//! cycle the rest is `cycle_rest_s` (20 s) instead, then the next cycle repeats the same peaks.
//! The paper does not say whether the 20 s come on top of the 10 s; we read them as replacing it.
//!
//! Time is the tick index (10 ms of session time per tick), never the wall clock, so the protocol
//! is the same at any time scale and on a replay.

use fes_shared::config::{Protocol as ProtocolConfig, TICK_S};

/// Where the protocol is at a tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Phase {
    /// Pulse width to command (us).
    pub pw_us: f64,
    /// Cycle index (0-based).
    pub cycle: u64,
    /// Stimulation index within the cycle, or None while resting.
    pub stimulation: Option<usize>,
    /// Every cycle has been run.
    pub done: bool,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Protocol {
    peaks_us: Vec<f64>,
    up_steps: u64,
    down_steps: u64,
    step_ticks: u64,
    rest_ticks: u64,
    cycle_rest_ticks: u64,
    lead_in_ticks: u64,
    cycles: u64,
}

fn ticks(seconds: f64) -> u64 {
    (seconds / TICK_S).round() as u64
}

impl Protocol {
    pub fn new(c: &ProtocolConfig) -> Self {
        Self {
            peaks_us: c.peaks_us.clone(),
            up_steps: c.up_steps as u64,
            down_steps: c.down_steps as u64,
            step_ticks: ticks(c.step_ms * 1e-3).max(1),
            rest_ticks: ticks(c.rest_s),
            cycle_rest_ticks: ticks(c.cycle_rest_s),
            lead_in_ticks: ticks(c.lead_in_s),
            cycles: c.cycles as u64,
        }
    }

    /// Ticks with a non-zero pulse width in one stimulation.
    pub fn stimulation_ticks(&self) -> u64 {
        (self.up_steps + self.down_steps - 1) * self.step_ticks
    }

    /// Ticks of one whole cycle, rests included.
    pub fn cycle_ticks(&self) -> u64 {
        let n = self.peaks_us.len() as u64;
        n * self.stimulation_ticks() + (n - 1) * self.rest_ticks + self.cycle_rest_ticks
    }

    /// Tick at which stimulation `i` of cycle `cycle` begins.
    pub fn stimulation_start(&self, cycle: u64, i: usize) -> u64 {
        self.lead_in_ticks
            + cycle * self.cycle_ticks()
            + i as u64 * (self.stimulation_ticks() + self.rest_ticks)
    }

    /// The protocol at tick `seq`.
    pub fn at(&self, seq: u64) -> Phase {
        let rest = |cycle| Phase {
            pw_us: 0.0,
            cycle,
            stimulation: None,
            done: false,
        };
        let Some(t) = seq.checked_sub(self.lead_in_ticks) else {
            return rest(0);
        };
        let cycle = t / self.cycle_ticks();
        if self.cycles > 0 && cycle >= self.cycles {
            return Phase {
                pw_us: 0.0,
                cycle,
                stimulation: None,
                done: true,
            };
        }
        let mut within = t % self.cycle_ticks();
        for (i, &peak) in self.peaks_us.iter().enumerate() {
            if within < self.stimulation_ticks() {
                let step = within / self.step_ticks; // 0-based
                let pw = if step < self.up_steps {
                    peak * (step + 1) as f64 / self.up_steps as f64
                } else {
                    let down = step - self.up_steps + 1; // 1..down_steps-1
                    peak * (self.down_steps - down) as f64 / self.down_steps as f64
                };
                return Phase {
                    pw_us: pw,
                    cycle,
                    stimulation: Some(i),
                    done: false,
                };
            }
            within -= self.stimulation_ticks();
            let gap = if i + 1 == self.peaks_us.len() {
                self.cycle_rest_ticks
            } else {
                self.rest_ticks
            };
            if within < gap {
                return rest(cycle);
            }
            within -= gap;
        }
        rest(cycle)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper() -> Protocol {
        Protocol::new(&ProtocolConfig {
            peaks_us: vec![160.0, 300.0],
            lead_in_s: 2.0,
            cycles: 2,
            ..ProtocolConfig::default()
        })
    }

    /// Distinct pulse-width levels of stimulation `i` in cycle 0, with how long each lasts (ticks).
    fn levels(p: &Protocol, i: usize) -> Vec<(f64, u64)> {
        let start = p.stimulation_start(0, i);
        let mut out: Vec<(f64, u64)> = vec![];
        for k in start..start + p.stimulation_ticks() + 1 {
            let pw = p.at(k).pw_us;
            match out.last_mut() {
                Some((v, n)) if *v == pw => *n += 1,
                _ => out.push((pw, 1)),
            }
        }
        out
    }

    #[test]
    fn ramps_up_in_20_steps_and_down_in_5_of_150_ms() {
        let p = paper();
        let l = levels(&p, 1);
        // 20 up, 4 non-zero down, then the reset to 0 (the fifth down step).
        assert_eq!(l.len(), 25);
        assert!(
            l[..24].iter().all(|&(_, n)| n == 15),
            "every step lasts 150 ms = 15 ticks"
        );
        for (i, &(pw, _)) in l[..20].iter().enumerate() {
            assert!((pw - 300.0 * (i + 1) as f64 / 20.0).abs() < 1e-9);
        }
        let down: Vec<f64> = l[20..].iter().map(|x| x.0).collect();
        assert_eq!(down, vec![240.0, 180.0, 120.0, 60.0, 0.0]);
        assert_eq!(l[19].0, 300.0, "peak from config");
        assert_eq!(levels(&p, 0)[19].0, 160.0);
    }

    #[test]
    fn rests_10_s_between_stimulations_and_20_s_between_cycles() {
        let p = paper();
        let end0 = p.stimulation_start(0, 0) + p.stimulation_ticks();
        assert_eq!(
            p.stimulation_start(0, 1) - end0,
            1000,
            "10 s after a stimulation"
        );
        let end_cycle = p.stimulation_start(0, 1) + p.stimulation_ticks();
        assert_eq!(
            p.stimulation_start(1, 0) - end_cycle,
            2000,
            "20 s at the end of a cycle"
        );
        assert!((end0..p.stimulation_start(0, 1)).all(|k| p.at(k).pw_us == 0.0));
        assert_eq!(p.at(p.stimulation_start(1, 0)).cycle, 1);
        assert_eq!(
            p.at(p.stimulation_start(1, 0)).pw_us,
            8.0,
            "the next cycle repeats the pattern"
        );
    }

    #[test]
    fn waits_for_the_lead_in_and_stops_after_its_cycles() {
        let p = paper();
        assert!((0..200).all(|k| p.at(k).pw_us == 0.0));
        assert!(p.at(200).pw_us > 0.0);
        let end = 200 + 2 * p.cycle_ticks();
        assert!(!p.at(end - 1).done);
        assert!(p.at(end).done && p.at(end + 10_000).pw_us == 0.0);
    }

    #[test]
    fn default_cycle_calibrates_within_a_one_minute_demo() {
        let p = Protocol::new(&ProtocolConfig::default());
        let last_end = p.stimulation_start(0, 3) + p.stimulation_ticks();
        assert!(
            last_end as f64 * TICK_S < 50.0,
            "calibration data complete at {} s",
            last_end as f64 * TICK_S
        );
    }
}
