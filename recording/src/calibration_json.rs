//! The `calibration.json` attachment: the session's calibration as JSON, for people and for tools
//! that do not decode CDR.
//!
//! Every value must read back to the bits it was written from: a test compares a replay's
//! calibration with the original's exactly. Writing is exact (serde_json prints the shortest
//! decimal that parses back to the same f64); reading is exact only with serde_json's
//! `float_roundtrip` feature, which the workspace turns on (without it the parser is off by one
//! ulp on values like 2.335842877816245).

use serde::{Deserialize, Serialize};

use fes_shared::messages::Calibration;

/// The attachment's name in a recording.
pub const NAME: &str = "calibration.json";

/// The JSON fields; names carry the units.
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct CalibrationJson {
    a_nm: f64,
    b_per_us: f64,
    c_nm: f64,
    d_us: f64,
    rmse_nm: f64,
    spearman_r: f64,
    n_points: u64,
    first_seq: u64,
    last_seq: u64,
    /// The tick from which the fit took effect (`Calibration::seq`).
    effective_seq: u64,
    t_sample_ns: u64,
    t_publish_ns: u64,
}

/// The attachment's text (pretty-printed). Non-finite values cannot be JSON numbers: a
/// calibration with one is an error (the estimator never publishes one: a failed fit is retried).
pub fn to_json(c: &Calibration) -> Result<String, serde_json::Error> {
    let [a_nm, b_per_us, c_nm, d_us] = c.x;
    let j = CalibrationJson {
        a_nm,
        b_per_us,
        c_nm,
        d_us,
        rmse_nm: c.rmse_nm,
        spearman_r: c.spearman_r,
        n_points: c.n_points,
        first_seq: c.first_seq,
        last_seq: c.last_seq,
        effective_seq: c.seq,
        t_sample_ns: c.t_sample_ns,
        t_publish_ns: c.t_publish_ns,
    };
    if [a_nm, b_per_us, c_nm, d_us, c.rmse_nm, c.spearman_r]
        .iter()
        .any(|v| !v.is_finite())
    {
        return Err(serde::ser::Error::custom(
            "a calibration value is not finite; JSON has no number for it",
        ));
    }
    serde_json::to_string_pretty(&j)
}

/// The calibration an attachment holds, bit for bit as it was written.
pub fn from_json(bytes: &[u8]) -> Result<Calibration, serde_json::Error> {
    let j: CalibrationJson = serde_json::from_slice(bytes)?;
    Ok(Calibration {
        seq: j.effective_seq,
        t_sample_ns: j.t_sample_ns,
        t_publish_ns: j.t_publish_ns,
        x: [j.a_nm, j.b_per_us, j.c_nm, j.d_us],
        rmse_nm: j.rmse_nm,
        spearman_r: j.spearman_r,
        n_points: j.n_points,
        first_seq: j.first_seq,
        last_seq: j.last_seq,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Values a best-effort float parser gets wrong by an ulp, and the extremes of f64.
    const HARD: [f64; 8] = [
        2.335842877816245,
        2.3358428778162446,
        5e-324,
        0.1 + 0.2,
        1.7976931348623157e308,
        -2.2250738585072014e-308,
        -0.0,
        0.035_000_000_000_000_01,
    ];

    #[test]
    fn every_value_reads_back_bit_for_bit() {
        for (i, v) in HARD.iter().enumerate() {
            let c = Calibration {
                seq: u64::MAX - i as u64,
                t_sample_ns: 123_456_789_012_345_678,
                t_publish_ns: u64::MAX,
                x: [*v, HARD[(i + 1) % 8], HARD[(i + 2) % 8], HARD[(i + 3) % 8]],
                rmse_nm: HARD[(i + 4) % 8],
                spearman_r: HARD[(i + 5) % 8],
                n_points: 1 << 53 | 1,
                first_seq: 3,
                last_seq: 4,
            };
            let text = to_json(&c).unwrap();
            let back = from_json(text.as_bytes()).unwrap();
            assert_eq!(bytemuck::bytes_of(&back), bytemuck::bytes_of(&c), "{text}");
        }
    }

    #[test]
    fn a_non_finite_calibration_is_an_error_not_null() {
        let c = Calibration {
            rmse_nm: f64::NAN,
            ..Calibration::default()
        };
        assert!(to_json(&c).is_err());
        assert!(from_json(b"{\"a_nm\": 1}").is_err());
    }
}
