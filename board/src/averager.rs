//! The 1 kHz -> 100 Hz reduction: the mean of one tick's sensor samples.

use crate::hardware::Sample;

/// Sums of the samples of the tick in progress.
#[derive(Debug, Clone, Copy, Default)]
pub struct Averager {
    elbow: f32,
    deflection: f32,
    truth: f32,
    count: u8,
}

/// The means of one tick's samples.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Means {
    pub elbow_rad: f32,
    pub sea_deflection_rad: f32,
    pub truth_fes_nm: f32,
    /// How many samples the means average; 0 gives NaN means.
    pub samples: u8,
}

impl Averager {
    pub fn add(&mut self, s: Sample, truth_fes_nm: f32) {
        self.elbow += s.elbow_rad;
        self.deflection += s.sea_deflection_rad;
        self.truth += truth_fes_nm;
        self.count = self.count.saturating_add(1);
    }

    /// The means so far, and a fresh start for the next tick.
    pub fn take(&mut self) -> Means {
        let n = f32::from(self.count);
        let m = Means {
            elbow_rad: self.elbow / n,
            sea_deflection_rad: self.deflection / n,
            truth_fes_nm: self.truth / n,
            samples: self.count,
        };
        *self = Self::default();
        m
    }
}
