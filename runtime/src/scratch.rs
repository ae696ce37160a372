//! A scratch namespace for a benchmark or a test: its own iceoryx2 file prefix and working
//! directory, and nothing of either left once it is dropped (also when the run panicked).
//! Sessions use the namespace of their config instead; the launcher cleans up after them.

use std::path::{Path, PathBuf};

use crate::ipc::file_prefix;
use crate::ipc_root::default_root;

/// A namespace of its own (`t<pid>_<label>`) and a directory for its files.
#[derive(Debug)]
pub struct Scratch {
    pub name: String,
    pub dir: PathBuf,
}

impl Scratch {
    /// `label` keeps runs apart inside one process; the pid keeps processes apart. The name must
    /// fit iceoryx2's 32 bytes.
    pub fn new(label: &str) -> Self {
        let name = format!("t{}_{}", std::process::id(), label);
        assert!(name.len() <= 32, "namespace {name} too long");
        let dir = std::env::temp_dir().join(format!("fes-test-{name}"));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("create {}: {e}", dir.display()));
        Self { name, dir }
    }

    /// Every file iceoryx2 left for this namespace.
    pub fn leftover_files(&self) -> Vec<PathBuf> {
        leftover_files(&self.name)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        for f in self.leftover_files() {
            let _ = std::fs::remove_file(&f).or_else(|_| std::fs::remove_dir_all(&f));
        }
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// Every file iceoryx2 has for `namespace`: shared memory in /dev/shm and the service, node and
/// socket files under the user's private IPC root ([`crate::ipc_root`]).
pub fn leftover_files(namespace: &str) -> Vec<PathBuf> {
    let prefix = file_prefix(namespace);
    let mut found = vec![];
    for root in [PathBuf::from("/dev/shm"), default_root()] {
        collect(&root, &prefix, &mut found);
    }
    found
}

fn collect(dir: &Path, prefix: &str, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let path = e.path();
        if e.file_name().to_string_lossy().contains(prefix) {
            out.push(path.clone());
        }
        if e.file_type().is_ok_and(|t| t.is_dir()) {
            collect(&path, prefix, out);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_scratch_namespace_leaves_nothing_behind() {
        let s = Scratch::new("scratch_unit");
        let dir = s.dir.clone();
        let stray = PathBuf::from("/dev/shm").join(format!("{}unit_test", file_prefix(&s.name)));
        std::fs::write(&stray, b"x").unwrap();
        std::fs::write(dir.join("f"), b"x").unwrap();
        assert_eq!(s.leftover_files(), vec![stray.clone()]);
        drop(s);
        assert!(!stray.exists() && !dir.exists());
    }
}
