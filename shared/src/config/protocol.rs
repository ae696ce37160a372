//! The paper's stimulation protocol (Fig. 2).

use super::*;

/// The paper's stimulation protocol (Fig. 2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Protocol {
    /// Peak pulse width of each stimulation in a cycle, in order (us).
    pub peaks_us: Vec<f64>,
    /// Steps of the ramp up to the peak (the paper: 20).
    pub up_steps: u32,
    /// Steps of the ramp down to 0 (the paper: 5).
    pub down_steps: u32,
    /// Length of one ramp step (ms; the paper: 150).
    pub step_ms: f64,
    /// Rest after each stimulation (s; the paper: 10).
    pub rest_s: f64,
    /// Rest after the last stimulation of a cycle, instead of `rest_s` (s; the paper: 20).
    pub cycle_rest_s: f64,
    /// Rest before the first stimulation (s).
    pub lead_in_s: f64,
    /// Cycles to run; 0 repeats until the session ends.
    pub cycles: u32,
}

impl Default for Protocol {
    fn default() -> Self {
        Self {
            peaks_us: vec![160.0, 200.0, 250.0, 300.0],
            up_steps: 20,
            down_steps: 5,
            step_ms: 150.0,
            rest_s: 10.0,
            cycle_rest_s: 20.0,
            lead_in_s: 2.0,
            cycles: 0,
        }
    }
}

impl Config {
    /// The stimulation protocol, within the safety rules.
    pub(super) fn validate_protocol(&self) -> Result<(), ConfigError> {
        let p = &self.protocol;
        if p.peaks_us.is_empty() {
            return Err(invalid(
                "protocol.peaks_us",
                "needs at least one stimulation",
            ));
        }
        for (i, &peak) in p.peaks_us.iter().enumerate() {
            if !(peak.is_finite() && peak > 0.0) {
                return Err(invalid(
                    format!("protocol.peaks_us[{i}]"),
                    format!("{peak} us must be > 0"),
                ));
            }
        }
        if p.up_steps == 0 {
            return Err(invalid("protocol.up_steps", "must be at least 1"));
        }
        if p.down_steps == 0 {
            return Err(invalid("protocol.down_steps", "must be at least 1"));
        }
        positive_at_most("protocol.step_ms", p.step_ms, 10_000.0)?;
        non_negative_at_most("protocol.rest_s", p.rest_s, 3600.0)?;
        non_negative_at_most("protocol.cycle_rest_s", p.cycle_rest_s, 3600.0)?;
        non_negative_at_most("protocol.lead_in_s", p.lead_in_s, 3600.0)?;
        Ok(())
    }
}
