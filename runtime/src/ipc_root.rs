//! The sessions' private iceoryx2 root: a directory only this user can enter.
//!
//! iceoryx2 0.10 keeps its service, node and event files under `/tmp/iceoryx2/` by default,
//! shared by every user of the machine, and accepts existing directories whoever owns them:
//! another user could pre-create them, watch the sessions' services, or get in their way. So
//! every process of a session uses its own root, `$XDG_RUNTIME_DIR/fes` when XDG_RUNTIME_DIR is
//! set (a per-user tmpfs that systemd creates with mode 0700), else `/tmp/fes-<uid>`; it is
//! created with mode 0700, and a process refuses to start when the root exists with another owner
//! or with any group or world access (someone else made it, or could change it).
//!
//! The root covers iceoryx2's directories and files: static service configs, node details,
//! the event sockets. Shared memory stays in `/dev/shm` (POSIX shared memory has no directories;
//! iceoryx2 names it `<prefix>...`): its segments are 0600, but the small `<prefix>..._global_mgmt`
//! segment is world-writable (0666), which this root cannot change.

use std::os::unix::fs::{DirBuilderExt, MetadataExt};
use std::path::{Path, PathBuf};

/// A root that must not be used, and why.
#[derive(Debug, thiserror::Error)]
pub enum IpcRootError {
    #[error("cannot create the IPC root {path}")]
    Create {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("cannot inspect the IPC root {path}")]
    Inspect {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error(
        "IPC root {path} is not a directory (a symbolic link or a file): refusing to start; remove it if it is not yours to keep"
    )]
    NotADirectory { path: PathBuf },
    #[error(
        "IPC root {path} (mode {mode:04o}) is owned by uid {owner}, not by this user (uid {uid}): refusing to start; someone else created it"
    )]
    Owner {
        path: PathBuf,
        mode: u32,
        owner: u32,
        uid: u32,
    },
    #[error(
        "IPC root {path} (mode {mode:04o}, owner uid {owner}) is open to group or others: refusing to start; `chmod 700 {path}` if it is yours"
    )]
    Access {
        path: PathBuf,
        mode: u32,
        owner: u32,
    },
}

/// The root of this user's sessions: `$XDG_RUNTIME_DIR/fes` when XDG_RUNTIME_DIR is set to an
/// absolute path, else `/tmp/fes-<uid>`. Every session of the user shares it; namespaces (the
/// iceoryx2 file prefix) keep them apart inside.
pub fn default_root() -> PathBuf {
    match std::env::var_os("XDG_RUNTIME_DIR").map(PathBuf::from) {
        Some(dir) if dir.is_absolute() => dir.join("fes"),
        _ => PathBuf::from(format!("/tmp/fes-{}", rustix::process::geteuid().as_raw())),
    }
}

/// Creates `root` with mode 0700 if it is missing (its parent must exist), then checks that it
/// is a directory owned by this user with no group or world access.
pub fn ensure_private(root: &Path) -> Result<(), IpcRootError> {
    match std::fs::DirBuilder::new().mode(0o700).create(root) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
        Err(source) => {
            return Err(IpcRootError::Create {
                path: root.into(),
                source,
            });
        }
    }
    // Not followed: a link planted in /tmp would point wherever its maker likes.
    let meta = std::fs::symlink_metadata(root).map_err(|source| IpcRootError::Inspect {
        path: root.into(),
        source,
    })?;
    if !meta.file_type().is_dir() {
        return Err(IpcRootError::NotADirectory { path: root.into() });
    }
    let (mode, owner) = (meta.mode() & 0o7777, meta.uid());
    let uid = rustix::process::geteuid().as_raw();
    if owner != uid {
        return Err(IpcRootError::Owner {
            path: root.into(),
            mode,
            owner,
            uid,
        });
    }
    if mode & 0o077 != 0 {
        return Err(IpcRootError::Access {
            path: root.into(),
            mode,
            owner,
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::PermissionsExt;

    /// A scratch parent for roots, removed on drop.
    struct Scratch(PathBuf);

    impl Scratch {
        fn new(name: &str) -> Self {
            let d =
                std::env::temp_dir().join(format!("fes-ipc-root-{name}-{}", std::process::id()));
            let _ = std::fs::remove_dir_all(&d);
            std::fs::create_dir_all(&d).unwrap();
            Self(d)
        }
    }

    impl Drop for Scratch {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }

    fn mode(p: &Path) -> u32 {
        std::fs::symlink_metadata(p).unwrap().mode() & 0o7777
    }

    #[test]
    fn a_missing_root_is_created_private_and_then_accepted() {
        let s = Scratch::new("new");
        let root = s.0.join("fes");
        ensure_private(&root).unwrap();
        assert_eq!(mode(&root), 0o700);
        ensure_private(&root).unwrap();
    }

    #[test]
    fn a_root_open_to_others_is_refused_naming_path_mode_and_owner() {
        let s = Scratch::new("open");
        let uid = rustix::process::geteuid().as_raw();
        for m in [0o777, 0o750, 0o701, 0o1777] {
            let root = s.0.join(format!("fes-{m:o}"));
            std::fs::create_dir(&root).unwrap();
            std::fs::set_permissions(&root, std::fs::Permissions::from_mode(m)).unwrap();
            let err = ensure_private(&root).unwrap_err();
            assert!(matches!(err, IpcRootError::Access { .. }), "{m:o}: {err}");
            let text = err.to_string();
            for part in [
                root.display().to_string(),
                format!("mode {m:04o}"),
                format!("owner uid {uid}"),
            ] {
                assert!(text.contains(&part), "'{part}' missing from: {text}");
            }
            assert_eq!(mode(&root), m, "the check must not repair it silently");
        }
    }

    #[test]
    fn a_link_or_a_file_in_place_of_the_root_is_refused() {
        let s = Scratch::new("link");
        let target = s.0.join("elsewhere");
        std::fs::create_dir(&target).unwrap();
        std::fs::set_permissions(&target, std::fs::Permissions::from_mode(0o700)).unwrap();
        let link = s.0.join("fes");
        std::os::unix::fs::symlink(&target, &link).unwrap();
        let err = ensure_private(&link).unwrap_err();
        assert!(matches!(err, IpcRootError::NotADirectory { .. }), "{err}");
        let file = s.0.join("file");
        std::fs::write(&file, b"").unwrap();
        assert!(matches!(
            ensure_private(&file),
            Err(IpcRootError::NotADirectory { .. })
        ));
    }

    /// Only root can give a directory away; elsewhere the check of the owner is not exercised.
    #[test]
    fn a_root_of_another_owner_is_refused() {
        if rustix::process::geteuid().as_raw() != 0 {
            eprintln!("not root: cannot make a directory of another owner; skipped");
            return;
        }
        let s = Scratch::new("owner");
        let root = s.0.join("fes");
        std::fs::create_dir(&root).unwrap();
        std::fs::set_permissions(&root, std::fs::Permissions::from_mode(0o700)).unwrap();
        std::os::unix::fs::chown(&root, Some(65534), Some(65534)).unwrap();
        let err = ensure_private(&root).unwrap_err();
        assert!(
            matches!(err, IpcRootError::Owner { owner: 65534, .. }),
            "{err}"
        );
        assert!(err.to_string().contains("uid 65534"), "{err}");
    }

    #[test]
    fn the_default_root_is_per_user() {
        let root = default_root();
        let uid = rustix::process::geteuid().as_raw();
        assert!(
            root.ends_with("fes") || root == Path::new(&format!("/tmp/fes-{uid}")),
            "{}",
            root.display()
        );
    }
}
