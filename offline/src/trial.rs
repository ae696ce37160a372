//! A trial: pulse width and measured torque at 100 Hz, and the true torque when known.
//!
//! From a CSV with the header `t_s,pw_us,z_nm` and an optional `truth_nm` column, or from an MCAP
//! recording of this project (its `/fes/sample` channel). Bad input is an error that names the
//! line and the column, never a panic. A CSV's times must step by one tick, 10 ms (the
//! estimators step once per row at 100 Hz), within [`TICK_TOLERANCE`]; an empty `truth_nm`
//! field means the truth of that row is unknown. The CSV is read with the csv crate (RFC 4180
//! quoting), so spreadsheet exports load: quoted headers and fields, a UTF-8 byte-order mark,
//! CRLF line ends, empty trailing rows.

use std::path::{Path, PathBuf};

use fes_recording::reading::SessionLog;
use fes_shared::config::TICK_S;

/// How far a CSV row's time may be from one tick after the previous row's, as a fraction of the
/// tick: 1 % = 100 us. Times written as doubles are off by 1e-12 of their value (an hour-long
/// trial: under 1 ns), times rounded to 4 decimals are exact at 10 ms steps, and even times
/// stored as 32-bit floats stay within it for the first 17 minutes (1024 s, where their step
/// reaches 122 us); a dropped or repeated sample (100 %) or a trial at another rate (17 % at
/// 120 Hz) is far outside. The filters step once per
/// row with the tick's time constant, so a trial at any other rate would be read wrongly.
pub const TICK_TOLERANCE: f64 = 0.01;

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
    #[error(
        "{path}: line {line}: column `t_s`: {t_s} s is {:.3} ms after the previous row's {previous} s; rows must be 10 ms apart (100 Hz, within 1%)",
        (t_s - previous) * 1e3
    )]
    TickInterval {
        path: PathBuf,
        line: usize,
        t_s: f64,
        previous: f64,
    },
    #[error("{path}: not readable as CSV")]
    Csv { path: PathBuf, source: csv::Error },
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

    /// Reads a trial from CSV text as a spreadsheet saves it: RFC 4180 quoting (the csv crate),
    /// a UTF-8 byte-order mark, CRLF or LF line ends, blank lines (or rows of empty fields)
    /// anywhere, spaces around fields. Rows must be one tick (10 ms) apart within
    /// [`TICK_TOLERANCE`]; errors name the line as a spreadsheet numbers it (header = line 1).
    pub fn from_csv(path: &Path, text: &str) -> Result<Self, TrialError> {
        // Excel's "CSV UTF-8" starts with a byte-order mark, which the csv crate keeps as part of
        // the first header name.
        let text = text.strip_prefix('\u{feff}').unwrap_or(text);
        let mut reader = csv::ReaderBuilder::new()
            .has_headers(true)
            // Rows of the wrong length are our own error, naming the line.
            .flexible(true)
            .trim(csv::Trim::All)
            .from_reader(text.as_bytes());
        let csv_error = |source| TrialError::Csv {
            path: path.into(),
            source,
        };
        let header: Vec<String> = reader
            .headers()
            .map_err(csv_error)?
            .iter()
            .map(str::to_owned)
            .collect();
        let col = |name: &'static str| header.iter().position(|h| h == name);
        let need = |name: &'static str| {
            col(name).ok_or(TrialError::MissingColumn {
                path: path.into(),
                column: name,
            })
        };
        let (ti, pi, zi) = (need("t_s")?, need("pw_us")?, need("z_nm")?);
        let truth = col("truth_nm");
        let mut lines = LineCounter::new(text);
        let mut rows = Vec::new();
        for record in reader.records() {
            let fields = record.map_err(csv_error)?;
            // A spreadsheet's empty rows come out as `,,,`: a blank line, like an empty one.
            if fields.iter().all(str::is_empty) {
                continue;
            }
            let line_no = lines.line_of(fields.position().map_or(0, |p| p.byte()));
            if fields.len() != header.len() {
                return Err(TrialError::FieldCount {
                    path: path.into(),
                    line: line_no,
                    expected: header.len(),
                    found: fields.len(),
                });
            }
            let row = Columns {
                t: ti,
                pw: pi,
                z: zi,
                truth,
            }
            .row(path, line_no, &fields, rows.last().map(|r: &Row| r.t_s))?;
            rows.push(row);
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

/// Line numbers as an editor or a spreadsheet counts them. The csv crate's own
/// `Position::line` is where the reader stood when it began a record, before the empty lines it
/// skips; the record's first byte is past those (csv-core skips only lines with nothing on
/// them), so its line is one plus the newlines before that byte.
struct LineCounter<'a> {
    text: &'a [u8],
    /// Byte up to which newlines have been counted, and the line there.
    byte: usize,
    line: usize,
}

impl<'a> LineCounter<'a> {
    fn new(text: &'a str) -> Self {
        Self {
            text: text.as_bytes(),
            byte: 0,
            line: 1,
        }
    }

    /// The line of the record whose reading began at `start` (bytes; records come in order).
    fn line_of(&mut self, start: u64) -> usize {
        let start = (start as usize).clamp(self.byte, self.text.len());
        let first = start
            + self.text[start..]
                .iter()
                .take_while(|&&b| b == b'\r' || b == b'\n')
                .count();
        self.line += self.text[self.byte..first]
            .iter()
            .filter(|&&b| b == b'\n')
            .count();
        self.byte = first;
        self.line
    }
}

/// Where a trial's columns are in its CSV header.
struct Columns {
    t: usize,
    pw: usize,
    z: usize,
    truth: Option<usize>,
}

impl Columns {
    /// The row on line `line` of `path`: every value a finite number, the pulse width not
    /// negative, the time one tick after the `previous` row's, the true torque optional (an
    /// empty field is none). Checked in that order: the first fault is the one reported.
    fn row(
        &self,
        path: &Path,
        line: usize,
        fields: &csv::StringRecord,
        previous: Option<f64>,
    ) -> Result<Row, TrialError> {
        let num = |idx: usize, column: &'static str| -> Result<f64, TrialError> {
            let bad = |message: String| TrialError::BadValue {
                path: path.into(),
                line,
                column,
                message,
            };
            let v: f64 = fields[idx]
                .parse()
                .map_err(|_| bad(format!("'{}' is not a number", &fields[idx])))?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(bad(format!("{v} is not finite")))
            }
        };
        let pw_us = num(self.pw, "pw_us")?;
        if pw_us < 0.0 {
            return Err(TrialError::BadValue {
                path: path.into(),
                line,
                column: "pw_us",
                message: format!("{pw_us} is negative"),
            });
        }
        let t_s = num(self.t, "t_s")?;
        if let Some(previous) = previous {
            check_tick(path, line, t_s, previous)?;
        }
        Ok(Row {
            t_s,
            pw_us,
            z_nm: num(self.z, "z_nm")?,
            truth_nm: self
                .truth
                .filter(|&t| !fields[t].is_empty())
                .map(|t| num(t, "truth_nm"))
                .transpose()?,
            disturbed: false,
        })
    }
}

/// Times must increase by one 100 Hz tick from row to row.
fn check_tick(path: &Path, line: usize, t_s: f64, previous: f64) -> Result<(), TrialError> {
    if t_s <= previous {
        return Err(TrialError::TimeOrder {
            path: path.into(),
            line,
            t_s,
            previous,
        });
    }
    if ((t_s - previous) - TICK_S).abs() > TICK_TOLERANCE * TICK_S {
        return Err(TrialError::TickInterval {
            path: path.into(),
            line,
            t_s,
            previous,
        });
    }
    Ok(())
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

    /// LibreOffice Calc's "Text CSV" (text cells quoted, LF, numbers as shown, the sheet's empty
    /// formatted rows as rows of empty fields) and Excel's "CSV UTF-8" (a byte-order mark, CRLF,
    /// empty lines at the end).
    #[test]
    fn spreadsheet_exports_load() {
        let libreoffice = "\"t_s\",\"pw_us\",\"z_nm\",\"truth_nm\"\n0,0,0.012,0\n0.01,15,0.02,\n0.02,30,0.5,0.4\n,,,\n,,,\n";
        let excel = "\u{feff}t_s,pw_us,z_nm,truth_nm\r\n0,0,0.012,0\r\n0.01,15,0.02,\r\n0.02,30,0.5,0.4\r\n\r\n\r\n";
        // Every field quoted, spaces inside the quotes, columns in another order.
        let quoted = "\u{feff}\"z_nm\",\"t_s\",\"pw_us\",\"truth_nm\"\r\n\" 0.012\",\"0\",\"0\",\"0\"\r\n\"0.02\",\"0.01\",\"15\",\"\"\r\n\"0.5\",\"0.02\",\"30\",\"0.4\"\r\n";
        let expected = [
            (0.0, 0.0, 0.012, Some(0.0)),
            (0.01, 15.0, 0.02, None),
            (0.02, 30.0, 0.5, Some(0.4)),
        ];
        for text in [libreoffice, excel, quoted] {
            let t = parse(text).unwrap_or_else(|e| panic!("{text:?}: {e}"));
            let got: Vec<_> = t
                .rows
                .iter()
                .map(|r| (r.t_s, r.pw_us, r.z_nm, r.truth_nm))
                .collect();
            assert_eq!(got, expected, "{text:?}");
        }
    }

    #[test]
    fn errors_in_a_spreadsheet_export_name_the_line_a_spreadsheet_shows() {
        // The byte-order mark and CRLF do not shift the count: the bad row is row 4.
        let text = "\u{feff}\"t_s\",\"pw_us\",\"z_nm\"\r\n0,0,0\r\n0.01,0,0\r\n0.02,\"x\",0\r\n";
        let err = parse(text).unwrap_err().to_string();
        assert!(
            err.contains("line 4: column `pw_us`: 'x' is not a number"),
            "{err}"
        );
    }

    #[test]
    fn rows_must_be_one_tick_apart() {
        // Within 1 % of 10 ms: what a float CSV's rounding needs.
        let ok = "t_s,pw_us,z_nm\n100.0,0,0\n100.0100999,0,0\n100.0200,0,0\n100.0299001,0,0\n";
        assert_eq!(parse(ok).unwrap().rows.len(), 4);
        // Times stored as 32-bit floats (600 to 610 s, steps of 61 us): still within.
        let f32_times: String = (0..1000)
            .map(|k| format!("{},0,0\n", f64::from((600.0 + k as f64 * 0.01) as f32)))
            .collect();
        assert_eq!(
            parse(&format!("t_s,pw_us,z_nm\n{f32_times}"))
                .unwrap()
                .rows
                .len(),
            1000
        );
        let cases = [
            // A dropped sample.
            ("t_s,pw_us,z_nm\n0,0,0\n0.01,0,0\n0.03,0,0\n", 4, 0.03, 0.01),
            // 200 Hz.
            ("t_s,pw_us,z_nm\n0,0,0\n0.005,0,0\n", 3, 0.005, 0.0),
            // Just past the tolerance, with a blank line before it.
            ("t_s,pw_us,z_nm\n0,0,0\n\n0.010101,0,0\n", 4, 0.010101, 0.0),
            // Milliseconds instead of seconds.
            ("t_s,pw_us,z_nm\n0,0,0\n10,0,0\n", 3, 10.0, 0.0),
        ];
        for (text, line, t, prev) in cases {
            match parse(text) {
                Err(TrialError::TickInterval {
                    line: l,
                    t_s,
                    previous,
                    ..
                }) => {
                    assert_eq!((l, t_s, previous), (line, t, prev), "{text:?}");
                }
                other => panic!("{text:?}: {other:?}"),
            }
        }
        let err = parse("t_s,pw_us,z_nm\n0,0,0\n0.01,0,0\n0.03,0,0\n")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains(
                "line 4: column `t_s`: 0.03 s is 20.000 ms after the previous row's 0.01 s; rows must be 10 ms apart"
            ),
            "{err}"
        );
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
