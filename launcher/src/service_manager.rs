//! Notifications to systemd (`Type=notify`, deploy/fes-session.service): READY=1 once every
//! process reported ready, STOPPING=1 when the stop begins. Without `NOTIFY_SOCKET` (not run by
//! systemd) nothing is sent. A failure to notify is logged and never stops a session: the
//! service manager's view is not a safety function.

use sd_notify::NotifyState;
use tracing::warn;

fn notify(states: &[NotifyState]) {
    if let Err(e) = sd_notify::notify(states) {
        warn!("could not notify the service manager: {e}");
    }
}

/// Every process reported ready: the session runs.
pub fn ready(session_id: &str) {
    let status = format!("session {session_id} running");
    notify(&[NotifyState::Ready, NotifyState::Status(&status)]);
}

/// The stop begins (acquisition first).
pub fn stopping() {
    notify(&[
        NotifyState::Stopping,
        NotifyState::Status("stopping: acquisition first"),
    ]);
}

#[cfg(test)]
mod tests {
    /// The longest the launcher can take to stop a session: every process, the live view and a
    /// board each up to its stop timeout, one after the other. A service manager must wait at least
    /// this long before it kills what is left (`TimeoutStopSec` of deploy/fes-session.service).
    pub fn longest_stop() -> std::time::Duration {
        crate::supervisor::STOP_TIMEOUT * crate::session::STOP_ORDER.len() as u32
            + crate::live_view::STOP_TIMEOUT
            + crate::board::STOP_TIMEOUT
    }

    /// The example unit the README points to.
    const UNIT: &str = include_str!("../../deploy/fes-session.service");

    fn value(key: &str) -> Option<&'static str> {
        UNIT.lines()
            .filter(|l| !l.trim_start().starts_with('#'))
            .find_map(|l| l.strip_prefix(key)?.strip_prefix('='))
            .map(str::trim)
    }

    #[test]
    fn the_unit_waits_for_the_launchers_whole_stop() {
        let timeout: u64 = value("TimeoutStopSec")
            .expect("TimeoutStopSec")
            .parse()
            .expect("TimeoutStopSec in seconds");
        let longest = longest_stop();
        assert!(
            timeout as f64 >= longest.as_secs_f64() * 1.5,
            "TimeoutStopSec={timeout} leaves no margin over the launcher's longest stop ({longest:?}): systemd would SIGKILL mid-stop"
        );
    }

    #[test]
    fn the_unit_lets_the_launcher_stop_acquisition_first() {
        // control-group would SIGTERM every process at once; mixed signals the launcher only.
        assert_eq!(value("KillMode"), Some("mixed"));
        assert_eq!(value("KillSignal"), Some("SIGTERM"));
        assert_eq!(value("Type"), Some("notify"));
        assert_eq!(value("RemoveIPC"), Some("no"));
        assert_eq!(value("Restart"), Some("no"));
        assert!(value("LimitRTPRIO").is_some() && value("LimitMEMLOCK").is_some());
    }

    /// The processes' IPC root is `$XDG_RUNTIME_DIR/fes`: a service has no login session, so
    /// the unit must give it a private runtime directory and point XDG_RUNTIME_DIR there, or
    /// production falls back to /tmp.
    #[test]
    fn the_unit_gives_the_session_a_private_runtime_directory() {
        let dir = value("RuntimeDirectory").expect("RuntimeDirectory");
        assert_eq!(value("RuntimeDirectoryMode"), Some("0700"));
        let xdg = format!("XDG_RUNTIME_DIR=/run/{dir}");
        assert!(
            UNIT.lines()
                .filter_map(|l| l.strip_prefix("Environment="))
                .any(|v| v.trim() == xdg),
            "no Environment={xdg}"
        );
    }

    #[test]
    fn the_unit_cannot_be_enabled_to_stimulate_at_every_boot() {
        assert!(
            !UNIT.lines().any(|l| l.trim() == "[Install]") && value("WantedBy").is_none(),
            "an [Install] section lets `systemctl enable` start a session at boot"
        );
    }
}
