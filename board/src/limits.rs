//! The board's own limits: hard bounds in code, and a configuration that may tighten them.
//!
//! The board is the last safety layer (DESIGN.md, "Three layers"): whatever the host asks, the
//! board never applies more than [`HARD_PW_CEILING_US`], never raises the pulse width faster
//! than its slew limit, and stops stimulating when the link goes quiet. A configuration can make
//! each rule stricter and none looser than the bound here (DESIGN.md rule 8).

use thiserror::Error;

/// The highest pulse width the board ever applies, us: the usual stimulator range, the same
/// bound the host's interlock has (`fes_shared::config::HARD_PW_LIMIT_US`).
pub const HARD_PW_CEILING_US: u16 = 500;

/// The longest link watchdog a configuration may set, ms. Ten Readings without an accepted
/// Drive: past that the host is gone, not late, and the person must not be stimulated on.
pub const HARD_MAX_WATCHDOG_MS: u16 = 100;

/// The largest motor torque magnitude a configuration may allow, N.m (the host's config bound).
pub const HARD_MOTOR_MAX_NM: f32 = 50.0;

/// The board's sensor sampling period, us (1 kHz).
pub const SAMPLE_US: u64 = 1_000;

/// The board's tick, us: one Reading per tick, one slew step per tick at most.
pub const TICK_US: u64 = fes_link::TICK_US as u64;

/// What a board is configured to enforce, in the units of the handshake ([`fes_link::BoardInfo`]).
///
/// Build it with [`BoardConfig::default`] and change fields; [`BoardConfig::validate`] turns it
/// into the [`Limits`] a [`crate::Board`] needs, so an invalid configuration can never run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoardConfig {
    /// Highest pulse width applied, us; at most [`HARD_PW_CEILING_US`]. A Drive asking for more
    /// is rejected (the host knows the ceiling from BoardInfo, so such a Drive means the host's
    /// own interlock is broken).
    pub pw_ceiling_us: u16,
    /// Largest rise of the applied pulse width per 10 ms of board time, us; decreases are
    /// applied at once.
    pub slew_up_us_per_10ms: u16,
    /// No accepted Drive for this long while armed: pulse width 0 at once, latched, ms of board
    /// time; 1..=[`HARD_MAX_WATCHDOG_MS`].
    pub link_watchdog_ms: u16,
    /// Largest motor torque magnitude a Drive may ask for, N.m; a Drive asking more is rejected
    /// (the host knows the limit from BoardInfo and caps its torque there).
    pub motor_max_nm: f32,
    /// Plausible elbow angle range, rad: a sample outside it trips the board (sensor fault).
    pub elbow_min_rad: f32,
    pub elbow_max_rad: f32,
    /// Largest plausible SEA deflection magnitude, rad: beyond it the board trips.
    pub max_deflection_rad: f32,
}

impl Default for BoardConfig {
    /// The host's defaults (`config/default.toml` `[safety]`), with the ceiling at the hard
    /// bound: the host's own `pw_max_us` is the session's ceiling; the board's guards against a
    /// host that has lost it.
    fn default() -> Self {
        Self {
            pw_ceiling_us: HARD_PW_CEILING_US,
            slew_up_us_per_10ms: 20,
            link_watchdog_ms: 30,
            motor_max_nm: 10.0,
            elbow_min_rad: -0.3,
            elbow_max_rad: 2.6,
            max_deflection_rad: 0.8,
        }
    }
}

/// A configuration value the board refuses, named by its field.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum ConfigError {
    #[error("board config `{field}` = {value} is outside {min}..={max}")]
    OutOfRange {
        field: &'static str,
        value: f32,
        min: f32,
        max: f32,
    },
    #[error("board config: elbow_min_rad must be below elbow_max_rad (both finite)")]
    ElbowRange,
}

fn within(field: &'static str, value: f32, min: f32, max: f32) -> Result<(), ConfigError> {
    if value.is_finite() && (min..=max).contains(&value) {
        Ok(())
    } else {
        Err(ConfigError::OutOfRange {
            field,
            value,
            min,
            max,
        })
    }
}

impl BoardConfig {
    /// Checks every field against its hard bound and converts to working units.
    pub fn validate(&self) -> Result<Limits, ConfigError> {
        within(
            "pw_ceiling_us",
            f32::from(self.pw_ceiling_us),
            1.0,
            f32::from(HARD_PW_CEILING_US),
        )?;
        within(
            "slew_up_us_per_10ms",
            f32::from(self.slew_up_us_per_10ms),
            1.0,
            f32::from(self.pw_ceiling_us),
        )?;
        within(
            "link_watchdog_ms",
            f32::from(self.link_watchdog_ms),
            1.0,
            f32::from(HARD_MAX_WATCHDOG_MS),
        )?;
        within("motor_max_nm", self.motor_max_nm, 0.0, HARD_MOTOR_MAX_NM)?;
        within(
            "max_deflection_rad",
            self.max_deflection_rad,
            0.0,
            core::f32::consts::PI,
        )?;
        if !(self.elbow_min_rad.is_finite()
            && self.elbow_max_rad.is_finite()
            && self.elbow_min_rad < self.elbow_max_rad)
        {
            return Err(ConfigError::ElbowRange);
        }
        Ok(Limits {
            config: *self,
            pw_ceiling_x10us: self.pw_ceiling_us * 10,
            slew_up_x10us: self.slew_up_us_per_10ms * 10,
            watchdog_us: u64::from(self.link_watchdog_ms) * 1_000,
            motor_max_mnm: (self.motor_max_nm * 1_000.0) as i32,
        })
    }
}

/// A validated [`BoardConfig`] in the board's working units (pulse widths in 0.1 us, the wire's
/// unit, so every limit is an exact integer comparison).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    config: BoardConfig,
    pub(crate) pw_ceiling_x10us: u16,
    pub(crate) slew_up_x10us: u16,
    pub(crate) watchdog_us: u64,
    pub(crate) motor_max_mnm: i32,
}

impl Limits {
    /// The configuration these limits came from.
    pub fn config(&self) -> &BoardConfig {
        &self.config
    }

    /// The link watchdog, us of board time.
    pub fn watchdog_us(&self) -> u64 {
        self.watchdog_us
    }

    /// The pulse-width ceiling in 0.1 us.
    pub fn pw_ceiling_x10us(&self) -> u16 {
        self.pw_ceiling_x10us
    }

    /// True if a sample is finite and within the plausible ranges.
    pub(crate) fn plausible(&self, elbow_rad: f32, sea_deflection_rad: f32) -> bool {
        let c = &self.config;
        elbow_rad.is_finite()
            && sea_deflection_rad.is_finite()
            && (c.elbow_min_rad..=c.elbow_max_rad).contains(&elbow_rad)
            && sea_deflection_rad.abs() <= c.max_deflection_rad
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_valid() {
        let l = BoardConfig::default().validate().unwrap();
        assert_eq!(l.pw_ceiling_x10us, 5000);
        assert_eq!(l.slew_up_x10us, 200);
        assert_eq!(l.watchdog_us, 30_000);
        assert_eq!(l.motor_max_mnm, 10_000);
    }

    #[test]
    fn no_config_loosens_a_hard_bound() {
        let bad = [
            BoardConfig {
                pw_ceiling_us: HARD_PW_CEILING_US + 1,
                ..Default::default()
            },
            BoardConfig {
                pw_ceiling_us: 0,
                ..Default::default()
            },
            BoardConfig {
                link_watchdog_ms: HARD_MAX_WATCHDOG_MS + 1,
                ..Default::default()
            },
            BoardConfig {
                link_watchdog_ms: 0,
                ..Default::default()
            },
            BoardConfig {
                pw_ceiling_us: 100,
                slew_up_us_per_10ms: 101,
                ..Default::default()
            },
            BoardConfig {
                motor_max_nm: f32::NAN,
                ..Default::default()
            },
            BoardConfig {
                motor_max_nm: HARD_MOTOR_MAX_NM + 1.0,
                ..Default::default()
            },
        ];
        for c in bad {
            assert!(c.validate().is_err(), "{c:?} accepted");
        }
        let e = BoardConfig {
            link_watchdog_ms: 500,
            ..Default::default()
        }
        .validate()
        .unwrap_err();
        assert!(matches!(
            e,
            ConfigError::OutOfRange {
                field: "link_watchdog_ms",
                ..
            }
        ));
        let e = BoardConfig {
            elbow_min_rad: 1.0,
            elbow_max_rad: 0.5,
            ..Default::default()
        }
        .validate()
        .unwrap_err();
        assert_eq!(e, ConfigError::ElbowRange);
    }
}
