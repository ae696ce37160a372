//! The build script's watched files: only files that exist (a missing one makes Cargo rerun the
//! script, and rebuild fes-about and every program that depends on it, on every build), and the ones a
//! commit, a checkout or `git add` change.

#[path = "../git_watch.rs"]
mod git_watch;

use std::path::{Path, PathBuf};

/// A fake git directory, removed on drop.
struct Repo(PathBuf);

impl Repo {
    fn new(name: &str) -> Self {
        let d = std::env::temp_dir().join(format!("fes-git-watch-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(d.join("refs/heads")).unwrap();
        Self(d)
    }

    fn file(&self, rel: &str, text: &str) -> PathBuf {
        let p = self.0.join(rel);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(&p, text).unwrap();
        p
    }
}

impl Drop for Repo {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

#[test]
fn a_loose_branch_ref_is_watched_and_a_missing_packed_refs_is_not() {
    let r = Repo::new("loose");
    let head = r.file("HEAD", "ref: refs/heads/main\n");
    let index = r.file("index", "");
    let main = r.file("refs/heads/main", "0123\n");
    assert_eq!(git_watch::watched(&r.0, &r.0), vec![head, index, main]);
}

#[test]
fn a_packed_branch_ref_is_watched_through_packed_refs() {
    let r = Repo::new("packed");
    let head = r.file("HEAD", "ref: refs/heads/feature/x\n");
    let packed = r.file("packed-refs", "0123 refs/heads/feature/x\n");
    // No index yet (nothing was ever added): not watched either.
    assert_eq!(git_watch::watched(&r.0, &r.0), vec![head, packed]);
}

#[test]
fn a_detached_head_and_a_linked_worktree() {
    let r = Repo::new("worktree");
    let common = r.0.join("common");
    let wt = r.0.join("common/worktrees/wt");
    let head = r.file("common/worktrees/wt/HEAD", "ref: refs/heads/wt\n");
    let index = r.file("common/worktrees/wt/index", "");
    let branch = r.file("common/refs/heads/wt", "0123\n");
    assert_eq!(
        git_watch::watched(&wt, &common),
        vec![head.clone(), index.clone()]
            .into_iter()
            .chain([branch])
            .collect::<Vec<_>>()
    );
    r.file("common/worktrees/wt/HEAD", "0123456789abcdef\n");
    assert_eq!(git_watch::watched(&wt, &common), vec![head, index]);
}

/// This checkout, whatever its layout: every watched path exists.
#[test]
fn in_this_checkout_every_watched_file_exists() {
    let git = |args: &[&str]| {
        std::process::Command::new("git")
            .args(args)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_owned())
    };
    let (Some(dir), Some(common)) = (
        git(&["rev-parse", "--absolute-git-dir"]),
        git(&["rev-parse", "--path-format=absolute", "--git-common-dir"]),
    ) else {
        eprintln!("not a git checkout: nothing to check");
        return;
    };
    let watched = git_watch::watched(Path::new(&dir), Path::new(&common));
    assert!(watched.len() >= 2, "{watched:?}");
    assert!(watched.iter().all(|p| p.is_file()), "{watched:?}");
}
