//! Seeded fault injection on the frames the emulated board sends: drop, corrupt, delay, and
//! silence after a time. A pure core (board time in, bytes out), so its rules are unit-tested.

use std::collections::VecDeque;

use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;

/// What to do to outgoing frames.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FaultConfig {
    /// Probability a frame is dropped.
    pub drop: f64,
    /// Probability one random bit of a frame is flipped.
    pub corrupt: f64,
    /// Each frame is held this long (us of board time) before it is sent.
    pub delay_us: u64,
    /// Nothing is sent from this board time on (us), if set.
    pub silent_after_us: Option<u64>,
}

/// The outgoing queue with the faults applied.
#[derive(Debug)]
pub struct Faults {
    cfg: FaultConfig,
    rng: Pcg64Mcg,
    queue: VecDeque<(u64, Vec<u8>)>,
    pub dropped: u64,
    pub corrupted: u64,
}

impl Faults {
    pub fn new(cfg: FaultConfig, seed: u64) -> Self {
        Self {
            cfg,
            // Another stream than the subject's (which uses `seed` itself).
            rng: Pcg64Mcg::seed_from_u64(seed ^ 0xB0A2_D51D_FA17_0001),
            queue: VecDeque::new(),
            dropped: 0,
            corrupted: 0,
        }
    }

    fn silent(&self, t_us: u64) -> bool {
        self.cfg.silent_after_us.is_some_and(|s| t_us >= s)
    }

    /// Queues one encoded frame sent at board time `t_us` (or drops or corrupts it).
    pub fn push(&mut self, t_us: u64, frame: &[u8]) {
        if self.silent(t_us) {
            return;
        }
        // Both draws every time, so one option does not shift the other's sequence.
        let drop = self.rng.random::<f64>() < self.cfg.drop;
        let corrupt = self.rng.random::<f64>() < self.cfg.corrupt;
        let bit = self.rng.random_range(0..frame.len() * 8);
        if drop {
            self.dropped += 1;
            return;
        }
        let mut bytes = frame.to_vec();
        if corrupt {
            bytes[bit / 8] ^= 1 << (bit % 8);
            self.corrupted += 1;
        }
        self.queue.push_back((t_us + self.cfg.delay_us, bytes));
    }

    /// The bytes due at board time `t_us`, in order (nothing once silent).
    pub fn due(&mut self, t_us: u64, out: &mut Vec<u8>) {
        if self.silent(t_us) {
            self.queue.clear();
            return;
        }
        while let Some((at, _)) = self.queue.front() {
            if *at > t_us {
                break;
            }
            if let Some((_, bytes)) = self.queue.pop_front() {
                out.extend_from_slice(&bytes);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn without_faults_frames_pass_at_once_and_unchanged() {
        let mut f = Faults::new(FaultConfig::default(), 1);
        f.push(1000, &[1, 2, 3, 0]);
        let mut out = vec![];
        f.due(1000, &mut out);
        assert_eq!(out, [1, 2, 3, 0]);
    }

    #[test]
    fn delay_holds_a_frame_for_its_time() {
        let cfg = FaultConfig {
            delay_us: 5000,
            ..FaultConfig::default()
        };
        let mut f = Faults::new(cfg, 1);
        f.push(1000, &[7, 0]);
        let mut out = vec![];
        f.due(5999, &mut out);
        assert!(out.is_empty());
        f.due(6000, &mut out);
        assert_eq!(out, [7, 0]);
    }

    #[test]
    fn drop_and_corrupt_follow_their_probabilities() {
        let cfg = FaultConfig {
            drop: 0.2,
            corrupt: 0.3,
            ..FaultConfig::default()
        };
        let mut f = Faults::new(cfg, 42);
        let frame = [0x55u8; 20];
        let mut changed = 0;
        for i in 0..10_000 {
            f.push(i, &frame);
            let mut out = vec![];
            f.due(i, &mut out);
            if !out.is_empty() && out != frame {
                changed += 1;
                let flipped: u32 = out
                    .iter()
                    .zip(frame)
                    .map(|(a, b)| (a ^ b).count_ones())
                    .sum();
                assert_eq!(flipped, 1);
            }
        }
        assert!((1800..2200).contains(&f.dropped), "{}", f.dropped);
        assert_eq!(changed, f.corrupted);
        // Corruption is drawn for every frame, applied to the 80% not dropped.
        assert!((2100..2700).contains(&changed), "{changed}");
    }

    #[test]
    fn silence_sends_nothing_from_its_time_on() {
        let cfg = FaultConfig {
            delay_us: 2000,
            silent_after_us: Some(10_000),
            ..FaultConfig::default()
        };
        let mut f = Faults::new(cfg, 1);
        f.push(9000, &[1, 0]);
        f.push(10_000, &[2, 0]);
        let mut out = vec![];
        f.due(10_500, &mut out);
        f.due(20_000, &mut out);
        assert!(out.is_empty());
    }
}
