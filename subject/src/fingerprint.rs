//! A fingerprint of the model's numbers: proof that another target computes the same readings.
//!
//! [`session_fingerprint`] runs a scripted session (stimulation ramps and rests, the motor
//! holding and torque-controlled, an injected elbow-encoder fault) and hashes every reading's
//! bits. The host's test pins the value for seed 1; the board's firmware, or its emulator under
//! QEMU, computes it on the microcontroller and must report the same number. A change to the
//! model that moves any reading by one bit changes the fingerprint: when that change is meant,
//! the pinned value is updated with it.

use crate::boundary::{Drive, Motor};
use crate::params::Params;
use crate::subject::VirtualSubject;

/// The scripted session's parameters: the defaults with a 50 ms elbow-encoder fault at 2 s.
pub fn scripted_params() -> Params {
    Params {
        sensor_fault_at_s: 2.0,
        sensor_fault_s: 0.05,
        ..Params::default()
    }
}

/// The drive the scripted session applies after reading tick `k`: a ramp from 0 to 298.5 us over
/// 2 s then 2 s of rest, repeated; the motor holds for 5 s, then drives 0.8 N.m for 5 s.
pub fn scripted_drive(k: u32) -> Drive {
    let phase = k % 400;
    let pw_us = if phase < 200 { 1.5 * phase as f64 } else { 0.0 };
    let motor = if k % 1000 < 500 {
        Motor::Hold
    } else {
        Motor::Torque(0.8)
    };
    Drive { pw_us, motor }
}

/// FNV-1a (64 bit) over the little-endian bytes of every reading's elbow angle, SEA deflection
/// and true FES torque, in that order, for `ticks` ticks of the scripted session from `seed`.
pub fn session_fingerprint(seed: u64, ticks: u32) -> u64 {
    const OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
    const PRIME: u64 = 0x0000_0100_0000_01b3;
    let mut subject = VirtualSubject::new(&scripted_params(), seed);
    let mut hash = OFFSET;
    for k in 0..ticks {
        let r = subject.sense();
        for v in [r.elbow_rad, r.sea_deflection_rad, r.tau_fes_true_nm] {
            for byte in v.to_bits().to_le_bytes() {
                hash = (hash ^ u64::from(byte)).wrapping_mul(PRIME);
            }
        }
        subject.set_drive(scripted_drive(k));
    }
    hash
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_fingerprint_of_seed_1_is_the_pinned_one() {
        // Computed on x86_64 with libm 0.2.16; the board must print the same.
        assert_eq!(
            session_fingerprint(1, 3000),
            PINNED,
            "{:#018x}",
            session_fingerprint(1, 3000)
        );
    }

    #[test]
    fn the_fingerprint_sees_the_seed_and_the_length() {
        let a = session_fingerprint(1, 3000);
        assert_ne!(a, session_fingerprint(2, 3000));
        assert_ne!(a, session_fingerprint(1, 2999));
    }

    /// `session_fingerprint(1, 3000)`.
    const PINNED: u64 = 0xa015_b1c6_594f_79f2;
}
