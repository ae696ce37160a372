//! A trial: pulse width and measured torque at 100 Hz, and the true torque when known.
//!
//! From a CSV with the header `t_s,pw_us,z_nm` and an optional `truth_nm` column, or from an MCAP
//! recording of this project (its `/fes/sample` channel). Bad input is an error that names the
//! line and the column, never a panic. Times must increase strictly from row to row (the
//! estimators step once per row and read the sample interval from the first two), and an empty
//! `truth_nm` field means the truth of that row is unknown.

use std::path::{Path, PathBuf};

use fes_recording::reading::SessionLog;

/// One row of a trial.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Row {
    pub t_s: f64,
    pub pw_us: f64,
    pub z_nm: f64,
    /// True FES torque (N.m), if the trial has it.
    pub truth_nm: Option<f64>,
    /// The interlock overrode the controller at this sample (recordings only): calibration
    /// leaves it out, as the live estimator did.
    pub disturbed: bool,
}

#[derive(Debug, Clone, PartialEq, Default)]
pub struct Trial {
    pub rows: Vec<Row>,
    /// Stimulations per protocol cycle, when the source says (a recording's config).
    pub stimulations_per_cycle: Option<usize>,
}

#[derive(Debug, thiserror::Error)]
pub enum TrialError {
    #[error("cannot read {path}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error(
        "{path}: the header must be `t_s,pw_us,z_nm` with an optional `truth_nm`; missing column `{column}`"
    )]
    MissingColumn { path: PathBuf, column: &'static str },
    #[error("{path}: line {line}: column `{column}`: {message}")]
    BadValue {
        path: PathBuf,
        line: usize,
        column: &'static str,
        message: String,
    },
    #[error("{path}: line {line}: expected {expected} fields, found {found}")]
    FieldCount {
        path: PathBuf,
        line: usize,
        expected: usize,
        found: usize,
    },
    #[error(
        "{path}: line {line}: column `t_s`: {t_s} s is not after the previous row's {previous} s"
    )]
    TimeOrder {
        path: PathBuf,
        line: usize,
        t_s: f64,
        previous: f64,
    },
    #[error("{path}: no data rows")]
    Empty { path: PathBuf },
    #[error("{message}")]
    Mcap { path: PathBuf, message: String },
}

impl Trial {
    /// Loads a CSV (`.csv`) or an MCAP recording (`.mcap`).
    pub fn load(path: &Path) -> Result<Self, TrialError> {
        let bytes = std::fs::read(path).map_err(|source| TrialError::Read {
            path: path.into(),
            source,
        })?;
        if path.extension().is_some_and(|e| e == "mcap") || bytes.starts_with(b"\x89MCAP") {
            Self::from_mcap(path, &bytes)
        } else {
            Self::from_csv(path, &String::from_utf8_lossy(&bytes))
        }
    }

    pub fn from_csv(path: &Path, text: &str) -> Result<Self, TrialError> {
        let mut lines = text
            .lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty());
        let header: Vec<&str> = lines
            .next()
            .map(|(_, h)| h.split(',').map(str::trim).collect())
            .unwrap_or_default();
        let col = |name: &'static str| header.iter().position(|h| *h == name);
        let need = |name: &'static str| {
            col(name).ok_or(TrialError::MissingColumn {
                path: path.into(),
                column: name,
            })
        };
        let (ti, pi, zi) = (need("t_s")?, need("pw_us")?, need("z_nm")?);
        let truth = col("truth_nm");
        let mut rows = Vec::new();
        for (i, line) in lines {
            let line_no = i + 1;
            let fields: Vec<&str> = line.split(',').map(str::trim).collect();
            if fields.len() != header.len() {
                return Err(TrialError::FieldCount {
                    path: path.into(),
                    line: line_no,
                    expected: header.len(),
                    found: fields.len(),
                });
            }
            let num = |idx: usize, column: &'static str| -> Result<f64, TrialError> {
                let bad = |message: String| TrialError::BadValue {
                    path: path.into(),
                    line: line_no,
                    column,
                    message,
                };
                let v: f64 = fields[idx]
                    .parse()
                    .map_err(|_| bad(format!("'{}' is not a number", fields[idx])))?;
                if v.is_finite() {
                    Ok(v)
                } else {
                    Err(bad(format!("{v} is not finite")))
                }
            };
            let pw_us = num(pi, "pw_us")?;
            if pw_us < 0.0 {
                return Err(TrialError::BadValue {
                    path: path.into(),
                    line: line_no,
                    column: "pw_us",
                    message: format!("{pw_us} is negative"),
                });
            }
            let t_s = num(ti, "t_s")?;
            if let Some(previous) = rows.last().map(|r: &Row| r.t_s)
                && t_s <= previous
            {
                return Err(TrialError::TimeOrder {
                    path: path.into(),
                    line: line_no,
                    t_s,
                    previous,
                });
            }
            rows.push(Row {
                t_s,
                pw_us,
                z_nm: num(zi, "z_nm")?,
                truth_nm: truth
                    .filter(|&t| !fields[t].is_empty())
                    .map(|t| num(t, "truth_nm"))
                    .transpose()?,
                disturbed: false,
            });
        }
        if rows.is_empty() {
            return Err(TrialError::Empty { path: path.into() });
        }
        Ok(Self {
            rows,
            stimulations_per_cycle: None,
        })
    }

    pub fn from_mcap(path: &Path, bytes: &[u8]) -> Result<Self, TrialError> {
        let log = SessionLog::from_bytes(path, bytes).map_err(|e| TrialError::Mcap {
            path: path.into(),
            message: e.to_string(),
        })?;
        let rows: Vec<Row> = log
            .samples
            .iter()
            .map(|s| Row {
                t_s: s.seq as f64 * fes_shared::config::TICK_S,
                pw_us: s.pw_us,
                z_nm: s.z_nm,
                truth_nm: s.tau_fes_true_nm.is_finite().then_some(s.tau_fes_true_nm),
                disturbed: fes_estimator_core::calibration::disturbed(s.flags),
            })
            .collect();
        if rows.is_empty() {
            return Err(TrialError::Empty { path: path.into() });
        }
        let stimulations_per_cycle = log
            .config_toml()
            .and_then(|t| toml::from_str::<fes_shared::Config>(t).ok())
            .map(|c| c.protocol.peaks_us.len());
        Ok(Self {
            rows,
            stimulations_per_cycle,
        })
    }

    /// The maximum measured torque (N.m): the paper's reference for RMSE in percent.
    pub fn max_measured_nm(&self) -> f64 {
        self.rows
            .iter()
            .map(|r| r.z_nm)
            .fold(f64::NEG_INFINITY, f64::max)
    }

    pub fn has_truth(&self) -> bool {
        self.rows.iter().all(|r| r.truth_nm.is_some())
    }

    /// Stimulations before the first rest of at least `cycle_rest_s`: one protocol cycle.
    pub fn infer_stimulations_per_cycle(&self, cycle_rest_s: f64) -> Option<usize> {
        let dt = self
            .rows
            .get(1)
            .map_or(fes_shared::config::TICK_S, |r| r.t_s - self.rows[0].t_s)
            .max(1e-6);
        let needed = (cycle_rest_s / dt) as usize;
        let (mut stims, mut rest, mut on) = (0, 0, false);
        for r in &self.rows {
            if r.pw_us > 0.0 {
                if !on {
                    stims += 1;
                }
                on = true;
                rest = 0;
            } else {
                on = false;
                rest += 1;
                if stims > 0 && rest >= needed {
                    return Some(stims);
                }
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Trial, TrialError> {
        Trial::from_csv(Path::new("t.csv"), text)
    }

    #[test]
    fn a_csv_with_and_without_truth_loads() {
        let t = parse("t_s,pw_us,z_nm\n0.00,0,0.01\n0.01,15,0.02\n").unwrap();
        assert_eq!(t.rows.len(), 2);
        assert!(!t.has_truth());
        let t = parse("t_s,pw_us,z_nm,truth_nm\n0,0,0.01,0.0\n").unwrap();
        assert_eq!(t.rows[0].truth_nm, Some(0.0));
        // An empty truth field: that row's truth is unknown.
        let t = parse("t_s,pw_us,z_nm,truth_nm\n0,0,0.01,0.5\n0.01,0,0.01,\n").unwrap();
        assert_eq!(t.rows[0].truth_nm, Some(0.5));
        assert_eq!(t.rows[1].truth_nm, None);
    }

    #[test]
    fn bad_input_is_an_error_naming_the_line_and_column() {
        let cases = [
            ("t_s,pw_us\n0,0\n", "missing column `z_nm`"),
            (
                "t_s,pw_us,z_nm\n0,0,0\n0.01,abc,0\n",
                "line 3: column `pw_us`: 'abc' is not a number",
            ),
            (
                "t_s,pw_us,z_nm\n0,0,NaN\n",
                "line 2: column `z_nm`: NaN is not finite",
            ),
            (
                "t_s,pw_us,z_nm\n0,0\n",
                "line 2: expected 3 fields, found 2",
            ),
            ("t_s,pw_us,z_nm\n", "no data rows"),
            ("", "missing column `t_s`"),
            (
                "t_s,pw_us,z_nm\n0,-5,0\n",
                "line 2: column `pw_us`: -5 is negative",
            ),
            (
                "t_s,pw_us,z_nm\n0.01,0,0\n\n0.01,0,0\n",
                "line 4: column `t_s`: 0.01 s is not after the previous row's 0.01 s",
            ),
            (
                "t_s,pw_us,z_nm\n0.02,0,0\n0.01,0,0\n",
                "line 3: column `t_s`: 0.01 s is not after the previous row's 0.02 s",
            ),
            (
                "t_s,pw_us,z_nm\n,0,0\n",
                "line 2: column `t_s`: '' is not a number",
            ),
        ];
        for (text, expected) in cases {
            let err = parse(text).expect_err(text).to_string();
            assert!(
                err.contains(expected),
                "{text:?}: '{err}' does not say '{expected}'"
            );
        }
    }

    #[test]
    fn garbage_mcap_is_an_error_not_a_panic() {
        for bytes in [
            &b""[..],
            b"\x89MCAP0\r\n",
            b"\x89MCAP0\r\ngarbage garbage garbage",
        ] {
            assert!(Trial::from_mcap(Path::new("x.mcap"), bytes).is_err());
        }
    }

    #[test]
    fn a_cycle_is_the_stimulations_before_the_first_long_rest() {
        let mut text = String::from("t_s,pw_us,z_nm\n");
        let mut k = 0;
        let mut row = |pw: f64, n: usize, text: &mut String| {
            for _ in 0..n {
                text.push_str(&format!("{},{pw},0\n", k as f64 * 0.01));
                k += 1;
            }
        };
        for _ in 0..3 {
            row(100.0, 50, &mut text);
            row(0.0, 1000, &mut text);
        }
        row(0.0, 1500, &mut text);
        row(100.0, 50, &mut text);
        assert_eq!(
            parse(&text).unwrap().infer_stimulations_per_cycle(15.0),
            Some(3)
        );
    }
}
