//! The board's clock, checked (docs/protocol.md §6): every Reading's `seq` and `t_board_us`
//! strictly increase, and the board time a Reading carries stays within
//! [`MAX_DRIFT_US`] of `TICK_US` per `seq` counted from the session's first Reading. A board
//! that restarted (seq or time from 0), whose time went back, or whose ticks are not 10 ms of
//! its own time (20 ms, 2 ms) is a board whose clock the session cannot run on: the host stops.
//!
//! Why a drift bound and not a per-Reading one: a reference board stamps a Reading with the
//! 1 kHz tick at which it closed it, which a late timer interrupt (QEMU on a loaded PC) delays
//! by up to the delay; the drift from `seq * 10 ms` does not accumulate, so any steady error in
//! the tick's length does, and crosses the bound within [`MAX_DRIFT_US`] / error ticks (a 20 ms
//! board in 25 Readings). A delay of the bound itself is far past the host's link timeout,
//! which stops the session first.

/// One tick of the protocol (us).
const TICK_US: u64 = fes_link::TICK_US as u64;

/// How far a Reading's board time may lie from `TICK_US` per `seq` since the first Reading (us).
pub const MAX_DRIFT_US: i64 = 250_000;

/// What was wrong with the board's clock; the session stops on it.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ClockFault {
    #[error(
        "the board restarted or its sequence went back: Reading seq {seq} (t_board_us {t_us}) after seq {last_seq} (t_board_us {last_t_us})"
    )]
    SeqBack {
        seq: u32,
        t_us: u64,
        last_seq: u32,
        last_t_us: u64,
    },
    #[error(
        "the board's time went back or stood still: t_board_us {t_us} after {last_t_us} (seq {seq})"
    )]
    TimeBack { seq: u32, t_us: u64, last_t_us: u64 },
    #[error(
        "the board's ticks are not {tick_ms} ms of its own time: {elapsed_us} us of board time over {ticks} ticks since seq {first_seq} ({per_tick_us} us per tick)"
    )]
    TickLength {
        first_seq: u32,
        ticks: u64,
        elapsed_us: u64,
        per_tick_us: u64,
        tick_ms: u64,
    },
}

/// The first and the latest Reading's seq and board time.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BoardClock {
    first: Option<(u32, u64)>,
    last: Option<(u32, u64)>,
}

impl BoardClock {
    /// Checks Reading `seq` stamped `t_us`; Err ends the session.
    pub fn on_reading(&mut self, seq: u32, t_us: u64) -> Result<(), ClockFault> {
        if let Some((last_seq, last_t_us)) = self.last {
            if seq <= last_seq {
                return Err(ClockFault::SeqBack {
                    seq,
                    t_us,
                    last_seq,
                    last_t_us,
                });
            }
            if t_us <= last_t_us {
                return Err(ClockFault::TimeBack {
                    seq,
                    t_us,
                    last_t_us,
                });
            }
        }
        let (first_seq, first_t_us) = *self.first.get_or_insert((seq, t_us));
        let ticks = u64::from(seq - first_seq);
        let elapsed_us = t_us - first_t_us;
        let expected = ticks * TICK_US;
        if (elapsed_us as i64 - expected as i64).abs() > MAX_DRIFT_US {
            return Err(ClockFault::TickLength {
                first_seq,
                ticks,
                elapsed_us,
                per_tick_us: elapsed_us / ticks.max(1),
                tick_ms: TICK_US / 1000,
            });
        }
        self.last = Some((seq, t_us));
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Readings `n` ticks long of `tick_us` each, from seq `seq0` at `t0`, each stamped
    /// `late_us(k)` after its tick.
    fn run(
        clock: &mut BoardClock,
        seq0: u32,
        t0: u64,
        n: u32,
        tick_us: u64,
        late_us: impl Fn(u32) -> u64,
    ) -> Result<(), ClockFault> {
        for k in 0..n {
            clock.on_reading(seq0 + k, t0 + u64::from(k) * tick_us + late_us(k))?;
        }
        Ok(())
    }

    #[test]
    fn a_reference_board_passes_with_gaps_and_late_stamps() {
        let mut c = BoardClock::default();
        // Stamped at the next tick's first ms, sometimes several ms late (a late interrupt).
        run(&mut c, 12, 130_000, 500, TICK_US, |k| {
            1000 + u64::from(k % 7) * 900
        })
        .unwrap();
        // A lost Reading: the seq jumps, the time with it.
        c.on_reading(12 + 502, 130_000 + 502 * TICK_US + 1000)
            .unwrap();
        // A 200 ms stall of the board's interrupts, then on time again.
        c.on_reading(12 + 503, 130_000 + 503 * TICK_US + 200_000)
            .unwrap();
        c.on_reading(12 + 524, 130_000 + 524 * TICK_US + 1000)
            .unwrap();
    }

    #[test]
    fn ticks_of_20_or_2_ms_are_refused_within_a_second() {
        for tick in [20_000, 2_000] {
            let mut c = BoardClock::default();
            let e = run(&mut c, 0, 0, 100, tick, |_| 0).unwrap_err();
            let ClockFault::TickLength {
                ticks, per_tick_us, ..
            } = e
            else {
                panic!("{e}")
            };
            assert!(ticks <= 32, "{tick} us ticks found after {ticks}");
            assert_eq!(per_tick_us, tick);
        }
    }

    #[test]
    fn a_restart_a_sequence_back_and_time_back_are_refused() {
        let mut c = BoardClock::default();
        run(&mut c, 100, 1_010_000, 50, TICK_US, |_| 0).unwrap();
        // The board restarted: seq and time from 0.
        assert!(matches!(
            c.on_reading(0, 10_000),
            Err(ClockFault::SeqBack { .. })
        ));
        // Sequence back by 5.
        let mut c = BoardClock::default();
        run(&mut c, 100, 1_010_000, 50, TICK_US, |_| 0).unwrap();
        assert!(matches!(
            c.on_reading(144, 1_500_000),
            Err(ClockFault::SeqBack { .. })
        ));
        // Time back by 40 ms.
        let mut c = BoardClock::default();
        run(&mut c, 100, 1_010_000, 50, TICK_US, |_| 0).unwrap();
        let e = c
            .on_reading(150, 1_010_000 + 49 * TICK_US - 40_000)
            .unwrap_err();
        assert!(matches!(e, ClockFault::TimeBack { .. }), "{e}");
        assert!(e.to_string().contains("went back"));
    }
}
