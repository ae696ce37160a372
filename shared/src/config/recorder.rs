//! The recorder: chunk flushing and compression.

use super::*;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Recorder {
    /// How often the open chunk is closed and written (ms): the most a crash can lose.
    pub flush_interval_ms: u64,
    /// How often the recorder drains its subscribers (ms).
    pub poll_interval_ms: u64,
    /// Chunk compression: `zstd`, `lz4` or `none`.
    pub compression: Compression,
}

/// See [`Recorder::compression`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Compression {
    #[default]
    Zstd,
    Lz4,
    None,
}

impl Compression {
    pub const ALL: [Self; 3] = [Self::Zstd, Self::Lz4, Self::None];

    /// The name in config files.
    pub fn name(self) -> &'static str {
        match self {
            Self::Zstd => "zstd",
            Self::Lz4 => "lz4",
            Self::None => "none",
        }
    }
}

impl std::str::FromStr for Compression {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Self::ALL
            .into_iter()
            .find(|c| c.name() == s)
            .ok_or_else(|| format!("unknown compression '{s}' (known: zstd, lz4, none)"))
    }
}

impl Default for Recorder {
    fn default() -> Self {
        Self {
            flush_interval_ms: 500,
            poll_interval_ms: 20,
            compression: Compression::Zstd,
        }
    }
}

impl Config {
    /// The recorder.
    pub(super) fn validate_recorder(&self) -> Result<(), ConfigError> {
        let r = &self.recorder;
        if !(1..=1000).contains(&r.flush_interval_ms) {
            return Err(invalid(
                "recorder.flush_interval_ms",
                "must be 1-1000 (loss on a crash is bounded by it)",
            ));
        }
        if !(1..=200).contains(&r.poll_interval_ms) {
            return Err(invalid("recorder.poll_interval_ms", "must be 1-200"));
        }
        Ok(())
    }
}
