//! Records the git revision the programs were built from (`FES_GIT_REVISION`), so that
//! `--version` and every recording say which code produced them. `-dirty` marks uncommitted changes to tracked files
//! (as of the last change of HEAD or the index: see `git_watch.rs`); outside a git checkout (a
//! source tarball) it is `unknown`.

use std::path::Path;
use std::process::Command;

mod git_watch;

fn git(args: &[&str]) -> Option<String> {
    // No optional locks: `git status` would otherwise refresh and rewrite the index, which this
    // script watches, and so mark itself stale.
    let out = Command::new("git")
        .arg("--no-optional-locks")
        .args(args)
        .output()
        .ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_owned())
}

fn main() {
    let revision = match git(&["rev-parse", "HEAD"]) {
        Some(rev) => {
            let dirty = git(&["status", "--porcelain", "--untracked-files=no"])
                .is_some_and(|s| !s.is_empty());
            if dirty { format!("{rev}-dirty") } else { rev }
        }
        None => "unknown".to_owned(),
    };
    println!("cargo:rustc-env=FES_GIT_REVISION={revision}");
    // Without a rerun-if-changed line Cargo would rerun the script on any change in the package;
    // this file and git_watch.rs are the script itself.
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rerun-if-changed=git_watch.rs");
    let dirs = (
        git(&["rev-parse", "--absolute-git-dir"]),
        git(&["rev-parse", "--path-format=absolute", "--git-common-dir"]),
    );
    if let (Some(git_dir), Some(common_dir)) = dirs {
        for f in git_watch::watched(Path::new(&git_dir), Path::new(&common_dir)) {
            println!("cargo:rerun-if-changed={}", f.display());
        }
    }
}
