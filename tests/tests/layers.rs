//! The workspace's layers (docs/design.md, "Layers"), checked on `cargo metadata` so that a
//! dependency added in the wrong place fails here rather than in review:
//!
//! 1. No crate depends on a process crate (a process is a binary, not a library).
//! 2. The pure cores (the algorithms, the virtual subject, the link, the board's core, the
//!    shared payloads and config) reach no IPC, no MCAP, no plotting and no clock, with the
//!    features they are asked for; and their sources never read a clock.
//! 3. The recording I/O reaches no plotting and no IPC.
//! 4. The stimulator's binary links neither plotting nor the report nor the offline tools.
//! 5. The live estimator links none of the offline tools, nor acquisition's or the
//!    controller's core.
//!
//! The closure of a crate is computed as Cargo builds it alone (`cargo build -p`): normal
//! dependencies only, an optional one only when a requested feature turns it on.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;

/// The processes: binaries wired to iceoryx2. Nothing may depend on them.
const PROCESSES: &[&str] = &[
    "fes-acquisition",
    "fes-estimator",
    "fes-controller",
    "fes-recorder",
    "fes-launch",
    "fes-liveview",
];

/// The pure cores.
const PURE: &[&str] = &[
    "fes-shared",
    "fes-subject",
    "fes-link",
    "fes-board",
    "fes-acquisition-core",
    "fes-controller-core",
    "fes-estimator-core",
];

/// What a pure core must not reach: IPC, MCAP, plotting, the OS clock (rustix, fes-runtime).
const NOT_PURE: &[&str] = &["iceoryx2", "mcap", "plotters", "rustix", "fes-runtime"];

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// One package of the metadata: its normal dependencies and its feature table.
struct Package {
    workspace: bool,
    /// (dependency name, optional, uses default features, features asked for)
    deps: Vec<(String, bool, bool, Vec<String>)>,
    features: BTreeMap<String, Vec<String>>,
}

struct Metadata {
    packages: BTreeMap<String, Package>,
}

impl Metadata {
    fn load() -> Self {
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let out = Command::new(cargo)
            .args(["metadata", "--format-version", "1", "--manifest-path"])
            .arg(workspace_root().join("Cargo.toml"))
            .output()
            .expect("run cargo metadata");
        assert!(
            out.status.success(),
            "cargo metadata failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let m: Value = serde_json::from_slice(&out.stdout).expect("cargo metadata's JSON");
        let members: BTreeSet<&str> = m["workspace_members"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_str().unwrap())
            .collect();
        let mut packages = BTreeMap::new();
        for p in m["packages"].as_array().unwrap() {
            let id = p["id"].as_str().unwrap();
            let deps = p["dependencies"]
                .as_array()
                .unwrap()
                .iter()
                .filter(|d| d["kind"].is_null())
                .map(|d| {
                    (
                        d["name"].as_str().unwrap().to_owned(),
                        d["optional"].as_bool().unwrap(),
                        d["uses_default_features"].as_bool().unwrap(),
                        d["features"]
                            .as_array()
                            .unwrap()
                            .iter()
                            .map(|f| f.as_str().unwrap().to_owned())
                            .collect(),
                    )
                })
                .collect();
            let features = p["features"]
                .as_object()
                .unwrap()
                .iter()
                .map(|(k, v)| {
                    let list = v
                        .as_array()
                        .unwrap()
                        .iter()
                        .map(|f| f.as_str().unwrap().to_owned())
                        .collect();
                    (k.clone(), list)
                })
                .collect();
            // Several versions of one registry crate are merged under one name: the rules are
            // about which crates are reached, not which version.
            packages
                .entry(p["name"].as_str().unwrap().to_owned())
                .or_insert(Package {
                    workspace: members.contains(id),
                    deps,
                    features,
                });
        }
        Self { packages }
    }

    /// Every package `root` reaches when built alone with its default features.
    fn closure(&self, root: &str) -> BTreeSet<String> {
        // Features asked of each package so far; a package is (re)visited when they grow.
        let mut asked: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
        let mut todo = vec![(root.to_owned(), BTreeSet::from(["default".to_owned()]))];
        while let Some((name, want)) = todo.pop() {
            let Some(pkg) = self.packages.get(&name) else {
                continue;
            };
            let have = asked.entry(name.clone()).or_default();
            if !have.is_empty() && want.is_subset(have) {
                continue;
            }
            have.extend(want);
            let (on, dep_features) = pkg.activated(have);
            for (dep, optional, default, features) in &pkg.deps {
                if *optional && !on.contains(dep) {
                    continue;
                }
                let mut f: BTreeSet<String> = features.iter().cloned().collect();
                if *default {
                    f.insert("default".into());
                }
                f.extend(dep_features.get(dep).into_iter().flatten().cloned());
                todo.push((dep.clone(), f));
            }
        }
        asked.into_keys().filter(|n| n != root).collect()
    }
}

impl Package {
    /// The optional dependencies `features` turn on, and the features they ask of dependencies.
    fn activated(
        &self,
        features: &BTreeSet<String>,
    ) -> (BTreeSet<String>, BTreeMap<String, BTreeSet<String>>) {
        let mut deps = BTreeSet::new();
        let mut dep_features: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
        let mut seen = BTreeSet::new();
        let mut todo: Vec<String> = features.iter().cloned().collect();
        while let Some(f) = todo.pop() {
            if !seen.insert(f.clone()) {
                continue;
            }
            if let Some(list) = self.features.get(&f) {
                todo.extend(list.iter().cloned());
            } else if let Some(dep) = f.strip_prefix("dep:") {
                deps.insert(dep.to_owned());
            } else if let Some((dep, feat)) = f.split_once('/') {
                let weak = dep.ends_with('?');
                let dep = dep.trim_end_matches('?');
                if !weak {
                    deps.insert(dep.to_owned());
                }
                dep_features
                    .entry(dep.to_owned())
                    .or_default()
                    .insert(feat.to_owned());
            } else if self.deps.iter().any(|d| d.0 == f && d.1) {
                // An optional dependency's implicit feature of the same name.
                deps.insert(f);
            }
        }
        (deps, dep_features)
    }
}

#[test]
fn no_crate_depends_on_a_process() {
    let m = Metadata::load();
    let mut broken = Vec::new();
    for (name, pkg) in m.packages.iter().filter(|(_, p)| p.workspace) {
        for (dep, ..) in &pkg.deps {
            if PROCESSES.contains(&dep.as_str()) {
                broken.push(format!("{name} -> {dep}"));
            }
        }
    }
    assert!(
        broken.is_empty(),
        "crates that depend on a process: {broken:?}"
    );
    // Every process named above exists: a rename must update this test, not silently skip it.
    for p in PROCESSES {
        assert!(
            m.packages.get(*p).is_some_and(|p| p.workspace),
            "{p} is not in the workspace"
        );
    }
}

#[test]
fn no_process_reaches_another_process() {
    let m = Metadata::load();
    for p in PROCESSES {
        let reached: Vec<_> = m
            .closure(p)
            .into_iter()
            .filter(|d| PROCESSES.contains(&d.as_str()))
            .collect();
        assert!(reached.is_empty(), "{p} reaches the processes {reached:?}");
    }
}

#[test]
fn the_pure_cores_reach_no_ipc_mcap_plotting_or_clock() {
    let m = Metadata::load();
    for core in PURE {
        assert!(
            m.packages.contains_key(*core),
            "{core} is not in the workspace"
        );
        let bad: Vec<_> = m
            .closure(core)
            .into_iter()
            .filter(|d| NOT_PURE.contains(&d.as_str()) || PROCESSES.contains(&d.as_str()))
            .collect();
        assert!(bad.is_empty(), "{core} reaches {bad:?}");
    }
}

/// The manifests cannot show a clock read through std (`Instant`, `SystemTime`), so the pure
/// cores' sources are read for it: time comes into a core as an argument.
#[test]
fn the_pure_cores_never_read_a_clock() {
    let folders = [
        "shared",
        "subject",
        "link",
        "board",
        "acquisition/core",
        "controller/core",
        "estimator/core",
    ];
    let mut found = Vec::new();
    for folder in folders {
        let mut files = vec![workspace_root().join(folder).join("src")];
        while let Some(path) = files.pop() {
            if path.is_dir() {
                files.extend(std::fs::read_dir(&path).unwrap().map(|e| e.unwrap().path()));
                continue;
            }
            if path.extension().is_none_or(|e| e != "rs") {
                continue;
            }
            let text = std::fs::read_to_string(&path).unwrap();
            for (i, line) in text.lines().enumerate() {
                let code = line.split("//").next().unwrap_or("");
                if ["Instant", "SystemTime", "std::time", "clock_gettime"]
                    .iter()
                    .any(|w| code.contains(w))
                {
                    found.push(format!("{}:{}: {}", path.display(), i + 1, line.trim()));
                }
            }
        }
    }
    assert!(
        found.is_empty(),
        "a pure core reads a clock:\n{}",
        found.join("\n")
    );
}

#[test]
fn the_recording_io_has_no_plotting_and_no_ipc() {
    let m = Metadata::load();
    let reached = m.closure("fes-recording");
    for bad in ["plotters", "iceoryx2", "fes-runtime", "fes-report"] {
        assert!(!reached.contains(bad), "fes-recording reaches {bad}");
    }
    assert!(
        reached.contains("mcap"),
        "fes-recording without mcap: the test reads nothing"
    );
}

#[test]
fn the_stimulators_binary_links_no_plotting_report_or_offline_tools() {
    let m = Metadata::load();
    let reached = m.closure("fes-acquisition");
    for bad in ["plotters", "fes-report", "fes-offline"] {
        assert!(!reached.contains(bad), "fes-acquisition reaches {bad}");
    }
    // The closure is real: acquisition does reach its core and the IPC.
    assert!(reached.contains("fes-acquisition-core") && reached.contains("iceoryx2"));
}

#[test]
fn the_live_estimator_links_no_offline_tools() {
    let m = Metadata::load();
    let reached = m.closure("fes-estimator");
    for bad in [
        "fes-offline",
        "fes-acquisition-core",
        "fes-controller-core",
        "fes-recording",
        "plotters",
        "mcap",
    ] {
        assert!(!reached.contains(bad), "fes-estimator reaches {bad}");
    }
    assert!(reached.contains("fes-estimator-core"));
}

/// The closure follows features: fes-shared reaches iceoryx2 only through its `ipc` feature,
/// which fes-runtime turns on. Without this the purity test above could pass by not following
/// optional dependencies at all.
#[test]
fn the_closure_follows_features() {
    let m = Metadata::load();
    assert!(!m.closure("fes-shared").contains("iceoryx2"));
    assert!(m.closure("fes-runtime").contains("iceoryx2"));
    assert!(m.closure("fes-board-sim").contains("fes-subject"));
}

/// The test helpers are for tests: a program that links them (the benchmark did, for a scratch
/// namespace) carries test code and is rebuilt with every test helper's change. Their reusable
/// part lives in the libraries (`fes_runtime::scratch`).
#[test]
fn nothing_but_the_tests_links_the_test_helpers() {
    let m = Metadata::load();
    let users: Vec<&String> = m
        .packages
        .iter()
        .filter(|(name, p)| p.workspace && name.as_str() != "fes-tests")
        .map(|(name, _)| name)
        .filter(|name| m.closure(name).contains("fes-tests"))
        .collect();
    assert!(users.is_empty(), "{users:?} link fes-tests");
    // The rule looks at the whole workspace, and the closure sees the helpers' own libraries.
    assert!(m.packages.values().filter(|p| p.workspace).count() > 15);
    assert!(m.closure("fes-tests").contains("fes-runtime"));
}

/// fes-about's build script reruns on every commit (the revision it records changes), and all
/// that depends on it is rebuilt then: only programs may, never a library that the tests or
/// the processes link (docs/design.md, "Layers").
#[test]
fn no_library_reaches_the_revision_of_the_build() {
    let m = Metadata::load();
    let libraries = [
        "fes-tests",
        "fes-offline",
        "fes-runtime",
        "fes-recording",
        "fes-report",
        "fes-serial",
    ];
    for lib in libraries.iter().chain(PURE) {
        assert!(
            !m.closure(lib).contains("fes-about"),
            "{lib} reaches fes-about: every commit would rebuild it and all above it"
        );
    }
    // The rule is not empty: the programs do reach it.
    for program in ["fes-launch", "fes-offline-cli", "fes-recorder"] {
        assert!(m.closure(program).contains("fes-about"), "{program}");
    }
}

/// The features every package is built with, as `cargo tree` resolves them for a build with
/// the given dependency kinds: "name version features" per line.
fn resolved_features(edges: &str) -> BTreeSet<String> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(cargo)
        .args([
            "tree",
            "--workspace",
            "--prefix",
            "none",
            "-f",
            "{p} {f}",
            "-e",
            edges,
        ])
        .arg("--manifest-path")
        .arg(workspace_root().join("Cargo.toml"))
        .output()
        .expect("run cargo tree");
    assert!(
        out.status.success(),
        "cargo tree failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| l.trim_end_matches(" (*)").to_string())
        .collect()
}

/// "Build once": `./launch.sh` builds the programs alone, `cargo test` with the test-only
/// dependencies. Were a package built with other features in the one than in the other, every
/// crate above it would be built twice, and a fresh clone's first test run would rebuild every
/// program halfway through (seen: 3.5 minutes inside the conventions test). fes-runtime pins
/// the features the test-only dependencies turn on.
#[test]
fn the_programs_are_built_with_the_same_features_as_the_tests() {
    let programs = resolved_features("normal,build");
    let with_tests = resolved_features("normal,build,dev");
    let differ: Vec<&String> = programs.difference(&with_tests).collect();
    assert!(
        differ.is_empty(),
        "built with other features when the tests are built too (add them to fes-runtime's \
         pins): {differ:?}"
    );
    // The check sees features at all.
    assert!(
        programs
            .iter()
            .any(|l| l.starts_with("num-traits ") && l.contains("libm"))
    );
}
