//! What every `fes-*` program says about itself: `--version` with the git revision it was built
//! from, and its shell completions and man pages, generated from the same clap definitions as
//! its `--help` so that they can never disagree with it; and the progress bars of the programs
//! that run long ([`progress`]).
//!
//! Only programs depend on this crate, never a library: its build script reruns on every commit
//! (HEAD and the index change), and whatever depends on it is rebuilt then.

pub mod progress;

use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// The git revision of the build (`-dirty` with uncommitted changes, `unknown` outside git).
pub const REVISION: &str = env!("FES_GIT_REVISION");

/// What `--version` prints after the program's name: `0.1.0 (git <revision>)`.
pub const VERSION: &str = concat!(
    env!("CARGO_PKG_VERSION"),
    " (git ",
    env!("FES_GIT_REVISION"),
    ")"
);

/// `--completions SHELL` and `--man DIR`, flattened into a program's arguments. They win over
/// every other option (not clap's `exclusive`: that would refuse them whenever an option has a
/// value from the environment, such as `FES_CONFIG`); beside a subcommand they are an error
/// (`args_conflicts_with_subcommands`).
#[derive(Debug, Clone, Default, clap::Args)]
pub struct Docs {
    /// Print this program's shell completion script for SHELL on stdout and exit.
    #[arg(long, value_name = "SHELL")]
    pub completions: Option<clap_complete::Shell>,
    /// Write this program's man pages (one more per subcommand) into DIR and exit.
    #[arg(long, value_name = "DIR")]
    pub man: Option<PathBuf>,
}

impl Docs {
    /// Does what was asked for `P`'s command line; `Some(exit code)` when the program should
    /// exit now (it did its job or failed), `None` when nothing was asked.
    pub fn run<P: clap::CommandFactory>(&self) -> Option<ExitCode> {
        let mut cmd = P::command();
        let name = cmd.get_name().to_string();
        if let Some(shell) = self.completions {
            clap_complete::generate(shell, &mut cmd, &name, &mut std::io::stdout());
            return Some(ExitCode::SUCCESS);
        }
        let dir = self.man.as_ref()?;
        Some(match write_man_pages(cmd, dir) {
            Ok(pages) => {
                for p in pages {
                    println!("{}", p.display());
                }
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("{name}: error: man pages into {}: {e}", dir.display());
                ExitCode::FAILURE
            }
        })
    }
}

/// Writes `<name>.1` and `<name>-<subcommand>.1` for every subcommand into `dir` (created if
/// missing); returns the files written.
pub fn write_man_pages(cmd: clap::Command, dir: &Path) -> std::io::Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir)?;
    let name = cmd.get_name().to_string();
    clap_mangen::generate_to(cmd, dir)?;
    let mut pages: Vec<PathBuf> = std::fs::read_dir(dir)?
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            p.file_name()
                .and_then(|f| f.to_str())
                .is_some_and(|f| f == format!("{name}.1") || f.starts_with(&format!("{name}-")))
        })
        .collect();
    pages.sort();
    Ok(pages)
}

/// For a program whose subcommand is optional only so that `--completions`/`--man` can stand
/// alone (with `#[command(args_conflicts_with_subcommands = true)]`): prints the help to stderr and returns the usage-error exit code (2), as clap would
/// for a missing subcommand.
pub fn missing_subcommand<P: clap::CommandFactory>() -> ExitCode {
    let mut cmd = P::command();
    eprintln!("{}", cmd.render_help());
    ExitCode::from(2)
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::{CommandFactory, Parser, Subcommand};

    /// A program shaped like fes-recorder: subcommands, one of them with options.
    #[derive(Debug, Parser)]
    #[command(name = "fes-example", version = VERSION, args_conflicts_with_subcommands = true)]
    struct Example {
        #[command(subcommand)]
        command: Option<Cmd>,
        #[command(flatten)]
        docs: Docs,
    }

    #[derive(Debug, Subcommand)]
    enum Cmd {
        /// Compare two things.
        Compare {
            /// The first.
            a: PathBuf,
        },
    }

    #[test]
    fn the_version_names_the_revision() {
        let v = Example::command().render_version();
        assert!(v.starts_with("fes-example 0.1.0 (git "), "{v}");
        assert!(REVISION.len() >= 40 || REVISION == "unknown", "{REVISION}");
    }

    #[test]
    fn docs_flags_stand_alone_without_the_subcommand() {
        let a = Example::try_parse_from(["fes-example", "--completions", "bash"]).unwrap();
        assert!(a.command.is_none());
        assert_eq!(a.docs.completions, Some(clap_complete::Shell::Bash));
        // ... and not beside anything else.
        assert!(
            Example::try_parse_from(["fes-example", "--completions", "bash", "compare", "x"])
                .is_err()
        );
        assert!(Example::try_parse_from(["fes-example", "--completions", "tcsh"]).is_err());
    }

    #[test]
    fn man_pages_cover_every_subcommand() {
        let dir = std::env::temp_dir().join(format!("fes-about-man-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let pages = write_man_pages(Example::command(), &dir).unwrap();
        let names: Vec<_> = pages
            .iter()
            .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
            .collect();
        assert_eq!(names, ["fes-example-compare.1", "fes-example.1"]);
        let top = std::fs::read_to_string(dir.join("fes-example.1")).unwrap();
        assert!(top.contains(".TH fes-example 1"), "{top}");
        assert!(top.contains("compare"), "{top}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
