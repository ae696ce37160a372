//! The virtual subject as acquisition's [`Device`]: a thin adapter over [`fes_subject`].
//!
//! The model itself (Ding 2007 force model with Ding 2003 fatigue, the arm on the motor through
//! the SEA, seeded encoders) is the `no_std` crate `fes-subject`, so that the STM32F4 board's
//! emulator runs the very same numbers. Here it only gains the `Device` interface: it never
//! fails, and it says that its readings are simulated. Build one with
//! `VirtualSubject::new(&cfg.subject, seed)`.

pub use fes_subject::{Muscle, VirtualSubject, recruitment};

use crate::device::{Device, DeviceError, Drive, Reading};

impl Device for VirtualSubject {
    fn simulated(&self) -> bool {
        true
    }

    fn read(&mut self) -> Result<Reading, DeviceError> {
        Ok(self.sense())
    }

    fn apply(&mut self, drive: Drive) -> Result<(), DeviceError> {
        self.set_drive(drive);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use fes_shared::config::Subject;

    use super::*;
    use crate::torque::MeasuredTorque;

    #[test]
    fn torque_is_in_the_elbow_range_and_z_measures_it() {
        let cfg = Subject::default();
        let mut s = VirtualSubject::new(&cfg, 3);
        let mut eq6 = MeasuredTorque::new(&cfg);
        s.apply(Drive::stimulation(300.0)).unwrap();
        let mut last = None;
        for _ in 0..200 {
            let r = s.read().unwrap();
            last = Some((r, eq6.step(&r)));
        }
        let (r, t) = last.unwrap();
        assert!(
            (2.0..4.0).contains(&r.tau_fes_true_nm),
            "torque {} N.m",
            r.tau_fes_true_nm
        );
        let z = t.z_nm;
        assert!(
            (z - r.tau_fes_true_nm).abs() < 0.15,
            "z {z} vs true {}",
            r.tau_fes_true_nm
        );
    }

    #[test]
    fn the_device_reads_what_the_model_senses() {
        // The adapter adds nothing to the model's stream: same seed, same readings.
        let p = Subject::default();
        let mut device = VirtualSubject::new(&p, 5);
        let mut model = VirtualSubject::new(&p, 5);
        assert!(device.simulated());
        for k in 0..300 {
            let drive = Drive::stimulation(if k % 100 < 50 { 250.0 } else { 0.0 });
            let (a, b) = (device.read().unwrap(), model.sense());
            assert_eq!(a.elbow_rad.to_bits(), b.elbow_rad.to_bits());
            assert_eq!(
                a.sea_deflection_rad.to_bits(),
                b.sea_deflection_rad.to_bits()
            );
            assert_eq!(a.tau_fes_true_nm.to_bits(), b.tau_fes_true_nm.to_bits());
            device.apply(drive).unwrap();
            model.set_drive(drive);
        }
    }
}
