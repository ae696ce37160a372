//! Records the git revision the recorder was built from (`FES_GIT_REVISION`), so that every
//! recording says which code produced it. `-dirty` marks uncommitted changes to tracked files;
//! outside a git checkout (a source tarball) it is `unknown`.

use std::process::Command;

fn git(args: &[&str]) -> Option<String> {
    let out = Command::new("git").args(args).output().ok()?;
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
    // A commit moves HEAD's ref and rewrites the index; an edit anywhere in the workspace can
    // make it dirty.
    if let Some(git_dir) = git(&["rev-parse", "--absolute-git-dir"]) {
        for f in ["HEAD", "index", "refs", "packed-refs"] {
            println!("cargo:rerun-if-changed={git_dir}/{f}");
        }
    }
    for dir in [
        "shared",
        "acquisition",
        "estimator",
        "controller",
        "recorder",
        "launcher",
        "tests",
        "bench",
        "config",
    ] {
        println!("cargo:rerun-if-changed=../{dir}");
    }
}
