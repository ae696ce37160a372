//! Which git files the build script watches, so that Cargo reruns it exactly when the revision
//! it records can have changed, and never on every build.
//!
//! Cargo counts a build script stale on every build when a `rerun-if-changed` path does not
//! exist (a checkout whose refs are not packed has no `packed-refs`), and a watched directory is
//! rescanned whole: so only files that exist are named. A commit moves HEAD's branch ref (a loose
//! file under `refs/heads/`, or `packed-refs` once `git pack-refs` moved it there); a checkout
//! rewrites HEAD; `git add` and commit rewrite the index, which is what marks the tree dirty or
//! clean again. An edit that is not staged is not seen until one of those changes: watching every
//! tracked file would rebuild fes-about (and every program, which all depend on it) on any edit anywhere, so
//! `-dirty` means "tracked files differed from HEAD when the index or HEAD last changed".
//!
//! Shared by `build.rs` and a test (`tests/git_watch.rs`) through `#[path]`; no dependencies.

use std::path::{Path, PathBuf};

/// The files to watch in a repository whose per-worktree git directory is `git_dir` (HEAD and
/// the index live there) and whose common directory is `common_dir` (refs live there; the same
/// directory outside a linked worktree). Only files that exist are returned.
pub fn watched(git_dir: &Path, common_dir: &Path) -> Vec<PathBuf> {
    let mut out = vec![git_dir.join("HEAD"), git_dir.join("index")];
    let head = std::fs::read_to_string(git_dir.join("HEAD")).unwrap_or_default();
    if let Some(branch_ref) = head.trim().strip_prefix("ref: ") {
        // A branch ref is loose, or packed; a detached HEAD holds the commit itself.
        let loose = common_dir.join(branch_ref);
        if loose.is_file() {
            out.push(loose);
        } else {
            out.push(common_dir.join("packed-refs"));
        }
    }
    out.retain(|p| p.is_file());
    out
}
