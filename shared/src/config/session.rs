//! The session: its namespace, seed and subject id.

use super::*;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Session {
    /// Prefix of every iceoryx2 service name and shared-memory file; `[A-Za-z0-9_-]`, 1-32 chars.
    pub namespace: String,
    /// Seed of every random generator of the session (virtual subject noise, filters).
    pub seed: u64,
    /// Subject identifier written into recordings (no personal data).
    pub subject_id: String,
}

impl Default for Session {
    fn default() -> Self {
        Self {
            namespace: "fes".into(),
            seed: 1,
            subject_id: "virtual-01".into(),
        }
    }
}

impl Config {
    /// The session.
    pub(super) fn validate_session(&self) -> Result<(), ConfigError> {
        let ns = &self.session.namespace;
        if ns.is_empty()
            || ns.len() > 32
            || !ns
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
        {
            return Err(invalid(
                "session.namespace",
                format!("'{ns}' must be 1-32 characters of [A-Za-z0-9_-]"),
            ));
        }
        Ok(())
    }
}
