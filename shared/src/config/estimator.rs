//! The estimator: its kind and each kind's parameters.

use super::*;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Estimator {
    /// Estimator kind; an unknown one fails at parse with the kinds serde knows.
    pub kind: EstimatorKind,
    /// Fewest stimulating samples the calibration fit accepts.
    pub calibration_min_points: u32,
    pub pf: ParticleFilter,
    pub kalman: Kalman,
    pub adaptive: Adaptive,
}

impl Default for Estimator {
    fn default() -> Self {
        Self {
            kind: EstimatorKind::Paper,
            calibration_min_points: 50,
            pf: ParticleFilter::default(),
            kalman: Kalman::default(),
            adaptive: Adaptive::default(),
        }
    }
}

/// Which estimator answers each sample after calibration (`estimator.kind`; `--kind` of
/// `fes-offline evaluate`, whose --help and completions list the variants with these lines).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum EstimatorKind {
    /// The particle filter of eqs. 3-11 as the paper gives it.
    Paper,
    /// b, d from calibration; a Kalman filter over a, c.
    Kalman,
    /// The calibrated eq. 1, unchanged: the baseline.
    Static,
    /// A bank of activation-lag models, each with a Kalman filter over a, c, and the static model,
    /// weighted by how well each predicted the recent torque (the recommended kind).
    Adaptive,
}

impl EstimatorKind {
    /// Every kind, in the order the docs list them.
    pub const ALL: [Self; 4] = [Self::Static, Self::Paper, Self::Kalman, Self::Adaptive];

    /// The name in config files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Paper => "paper",
            Self::Kalman => "kalman",
            Self::Static => "static",
            Self::Adaptive => "adaptive",
        }
    }
}

impl std::str::FromStr for EstimatorKind {
    type Err = String;
    /// The command line's spelling, the same as the config file's.
    fn from_str(s: &str) -> Result<Self, String> {
        Self::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| format!("unknown kind '{s}' (known: static, paper, kalman, adaptive)"))
    }
}

impl std::fmt::Display for EstimatorKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Most activation-lag models the `adaptive` kind holds (its step allocates nothing).
pub const ADAPTIVE_MAX_LAGS: usize = 16;

/// The `adaptive` kind: the muscle's torque trails its recruitment curve (the force builds up and
/// decays with time constants of about 0.05-0.3 s), so the kind runs one model per candidate time
/// constant of that lag, each with a Kalman filter over `[a, c]` as the `kalman` kind has, plus
/// the static calibration, and weights them by their recent predictive likelihood.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Adaptive {
    /// Candidate time constants of the activation lag (s; 0 = no lag), at most 16.
    pub lags_s: Vec<f64>,
    /// Random walk of `[a, c]` per tick (N.m); a's scales with the model's activation (0-1),
    /// since fatigue moves a under force, with a tenth of it at rest for recovery.
    pub process_sd: [f64; 2],
    /// Initial uncertainty of `[a, c]` around the calibration (N.m).
    pub initial_sd: [f64; 2],
    /// Measurement noise plus model mismatch (N.m).
    pub measurement_sd_nm: f64,
    /// Memory of the models' weights: their log-likelihoods decay with this time constant (s).
    pub memory_s: f64,
}

impl Default for Adaptive {
    fn default() -> Self {
        Self {
            lags_s: vec![0.0, 0.03, 0.06, 0.1, 0.15, 0.2, 0.3, 0.45],
            process_sd: [0.001, 0.0001],
            initial_sd: [0.2, 0.05],
            measurement_sd_nm: 0.1,
            memory_s: 1.0,
        }
    }
}

/// The `kalman` kind: b and d from calibration, a Kalman filter over `[a, c]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Kalman {
    /// Random walk of `[a, c]` per tick (N.m).
    pub process_sd: [f64; 2],
    /// Initial uncertainty of `[a, c]` around the calibration (N.m).
    pub initial_sd: [f64; 2],
    /// Measurement noise plus model mismatch (N.m).
    pub measurement_sd_nm: f64,
}

impl Default for Kalman {
    fn default() -> Self {
        Self {
            process_sd: [0.001, 0.0001],
            initial_sd: [0.2, 0.05],
            measurement_sd_nm: 0.3,
        }
    }
}

/// See [`ParticleFilter::sensor_pdf`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SensorPdf {
    #[default]
    Product,
    Mixture,
}

/// The particle filter of the paper (Section 4). Parameter vectors are `[a, b, c, d]` of eq. 1:
/// a (N.m), b (1/us), c (N.m), d (us).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ParticleFilter {
    /// Number of particles N (paper: 50).
    pub particles: usize,
    /// Standard deviation of the random walk of each parameter per tick, eq. 4
    /// (paper: 0.01, 0.00001, 0.01, 0.01).
    pub process_sd: [f64; 4],
    /// Standard deviation of the initial spread around the calibration (not in the paper).
    pub initial_sd: [f64; 4],
    /// Noise on the previous torque estimate in eq. 5, sigma_h (N.m; paper: 0.2).
    pub sigma_h_nm: f64,
    /// Weight of the previous estimate in eq. 5, alpha (paper: 0.5).
    pub alpha: f64,
    /// Laplace rate of the sensor pdf, eq. 8, lambda (1/N.m; paper: 0.5).
    pub lambda: f64,
    /// Gaussian width of the sensor pdf, eq. 8, sigma_v (N.m; paper: 0.2).
    pub sigma_v_nm: f64,
    /// Sensor pdf: `product` reads eq. 8 as exp(-lambda|u| - u^2/(2 sigma_v^2)) (the printed
    /// `+` grows without bound); `mixture` is an equal Gaussian-Laplace mixture.
    pub sensor_pdf: SensorPdf,
    /// Resample (systematic) when the effective sample size falls below this fraction of N.
    pub resample_below: f64,
    /// Length L of the moving average of eq. 11 (paper: 1000); until L estimates exist, the
    /// average is over those so far.
    pub moving_average: usize,
    /// Random-walk a, b and d (eq. 4) only at samples taken while stimulating. Without pulses
    /// eq. 1 gives about c whatever a, b and d are, so the data cannot hold them and over a long
    /// rest they drift freely (a can go negative and eq. 2 has no answer). false = the paper.
    pub walk_only_while_stimulating: bool,
}

impl Default for ParticleFilter {
    fn default() -> Self {
        Self {
            particles: 50,
            process_sd: [0.01, 0.00001, 0.01, 0.01],
            initial_sd: [0.1, 0.001, 0.05, 5.0],
            sigma_h_nm: 0.2,
            alpha: 0.5,
            lambda: 0.5,
            sigma_v_nm: 0.2,
            sensor_pdf: SensorPdf::Product,
            resample_below: 0.5,
            moving_average: 1000,
            walk_only_while_stimulating: false,
        }
    }
}

impl Config {
    /// The estimator kinds' parameters and calibration.
    pub(super) fn validate_estimator(&self) -> Result<(), ConfigError> {
        let e = &self.estimator;
        let ad = &e.adaptive;
        if !(1..=ADAPTIVE_MAX_LAGS).contains(&ad.lags_s.len()) {
            return Err(invalid(
                "estimator.adaptive.lags_s",
                format!("must hold 1-{ADAPTIVE_MAX_LAGS} time constants"),
            ));
        }
        for (i, lag) in ad.lags_s.iter().enumerate() {
            non_negative_at_most(&format!("estimator.adaptive.lags_s[{i}]"), *lag, 10.0)?;
        }
        for (name, v) in [("process_sd", ad.process_sd), ("initial_sd", ad.initial_sd)] {
            for (i, x) in v.iter().enumerate() {
                non_negative_at_most(&format!("estimator.adaptive.{name}[{i}]"), *x, 10.0)?;
            }
        }
        positive_at_most(
            "estimator.adaptive.measurement_sd_nm",
            ad.measurement_sd_nm,
            100.0,
        )?;
        positive_at_most("estimator.adaptive.memory_s", ad.memory_s, 3600.0)?;
        for (name, v) in [
            ("process_sd", e.kalman.process_sd),
            ("initial_sd", e.kalman.initial_sd),
        ] {
            if let Some(i) = v.iter().position(|x| !(x.is_finite() && *x >= 0.0)) {
                return Err(invalid(
                    format!("estimator.kalman.{name}[{i}]"),
                    "must be finite and >= 0",
                ));
            }
        }
        positive_at_most(
            "estimator.kalman.measurement_sd_nm",
            e.kalman.measurement_sd_nm,
            100.0,
        )?;
        let pf = &e.pf;
        if !(1..=1_000_000).contains(&pf.particles) {
            return Err(invalid("estimator.pf.particles", "must be 1-1000000"));
        }
        for (name, v) in [("process_sd", pf.process_sd), ("initial_sd", pf.initial_sd)] {
            if let Some(i) = v.iter().position(|x| !(x.is_finite() && *x >= 0.0)) {
                return Err(invalid(
                    format!("estimator.pf.{name}[{i}]"),
                    "must be finite and >= 0",
                ));
            }
        }
        positive_at_most("estimator.pf.sigma_h_nm", pf.sigma_h_nm, 100.0)?;
        non_negative_at_most("estimator.pf.alpha", pf.alpha, 1.0)?;
        positive_at_most("estimator.pf.lambda", pf.lambda, 1000.0)?;
        positive_at_most("estimator.pf.sigma_v_nm", pf.sigma_v_nm, 100.0)?;
        non_negative_at_most("estimator.pf.resample_below", pf.resample_below, 1.0)?;
        if !(1..=1_000_000).contains(&pf.moving_average) {
            return Err(invalid("estimator.pf.moving_average", "must be 1-1000000"));
        }
        if self.estimator.calibration_min_points < 5 {
            return Err(invalid(
                "estimator.calibration_min_points",
                "must be at least 5 (four parameters)",
            ));
        }
        Ok(())
    }
}
