//! What a lab user expects of every program (issue 14 §2): `--version` with the git revision,
//! shell completions and man pages, exit statuses a script can act on, `FES_CONFIG`, the
//! effective config, `RUST_LOG`, and systemd's readiness notification and unit file.

use std::os::unix::net::UnixDatagram;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

use fes_recording::recording::Recording;
use fes_shared::messages::{Calibration, Estimate};
use fes_tests::{Launch, Namespace, bin_dir, exclusive, write_config};

/// Every program a user runs (the processes too: a lab member may start one by hand).
const PROGRAMS: [&str; 9] = [
    "fes-launch",
    "fes-acquisition",
    "fes-estimator",
    "fes-controller",
    "fes-recorder",
    "fes-live",
    "fes-board-sim",
    "fes-offline",
    "fes-bench",
];

fn run(program: &str, args: &[&str]) -> Output {
    Command::new(bin_dir().join(program))
        .args(args)
        .env_remove("FES_CONFIG")
        .env_remove("RUST_LOG")
        .env_remove("NOTIFY_SOCKET")
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap_or_else(|e| panic!("run {program}: {e}"))
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

#[test]
fn every_program_says_its_version_and_the_git_revision() {
    let head = Command::new("git")
        .args(["rev-parse", "HEAD"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| text(&o.stdout).trim().to_string());
    for p in PROGRAMS {
        let out = run(p, &["--version"]);
        assert!(out.status.success(), "{p} --version: {out:?}");
        let line = text(&out.stdout);
        let rest = line
            .strip_prefix(&format!("{p} {} (git ", env!("CARGO_PKG_VERSION")))
            .unwrap_or_else(|| panic!("{p} --version printed '{line}'"));
        let revision = rest.trim_end().strip_suffix(')').expect("closing )");
        // Built from this checkout: its HEAD (the test command builds before it tests).
        assert_eq!(
            revision.trim_end_matches("-dirty"),
            head.as_deref().unwrap_or("unknown"),
            "{p} was built from revision '{revision}', not this checkout's HEAD: stale binaries \
             (`cargo build --release --workspace` first, as the README's test command does)"
        );
    }
}

#[test]
fn completions_and_man_pages_come_from_each_programs_own_options() {
    let dir = std::env::temp_dir().join(format!("fes-man-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    for p in PROGRAMS {
        let out = run(p, &["--completions", "bash"]);
        assert!(out.status.success(), "{p} --completions bash: {out:?}");
        let script = text(&out.stdout);
        // bash's registration of the program's completion function, under its name.
        let registers = format!("complete -F _{} ", p.replace('-', "__"));
        assert!(
            script
                .lines()
                .any(|l| l.trim_start().starts_with(&registers) && l.trim_end().ends_with(p)),
            "{p}: {script}"
        );
        let out = run(p, &["--man", dir.to_str().unwrap()]);
        assert!(out.status.success(), "{p} --man: {out:?}");
        let page = std::fs::read_to_string(dir.join(format!("{p}.1"))).expect("its page");
        assert!(
            page.lines().any(|l| l.starts_with(&format!(".TH {p} 1 "))),
            "{p}.1: {page}"
        );
    }
    // FES_CONFIG (an option's value from the environment) does not get in their way.
    let out = Command::new(bin_dir().join("fes-launch"))
        .args(["--completions", "bash"])
        .env("FES_CONFIG", "/nowhere/lab.toml")
        .output()
        .unwrap();
    assert!(out.status.success(), "with FES_CONFIG set: {out:?}");
    // The options a lab user types, and every subcommand with a page of its own.
    let launch = text(&run("fes-launch", &["--completions", "bash"]).stdout);
    for opt in [
        "--duration",
        "--board",
        "--live",
        "--print-config",
        "--config",
    ] {
        assert!(launch.contains(opt), "fes-launch's completions lack {opt}");
    }
    for sub in ["record", "recover", "report", "compare", "dump"] {
        assert!(
            dir.join(format!("fes-recorder-{sub}.1")).is_file(),
            "no page for fes-recorder {sub}"
        );
    }
    let compare = std::fs::read_to_string(dir.join("fes-recorder-compare.1")).unwrap();
    assert!(compare.contains("2 trouble"), "{compare}");
    // A program with subcommands still wants one: the usage error, exit status 2.
    let out = run("fes-recorder", &[]);
    assert_eq!(out.status.code(), Some(2), "{out:?}");
    assert!(text(&out.stderr).contains("compare"), "{out:?}");
    // --completions stands alone.
    assert_eq!(
        run("fes-recorder", &["--completions", "bash", "dump", "x"])
            .status
            .code(),
        Some(2)
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The values bash's completion offers after `option` (its `compgen -W "..."` line).
fn completed_values(script: &str, option: &str) -> Vec<String> {
    let case = format!("{option})");
    // The line right after the option's case.
    let mut lines = script.lines().skip_while(|l| l.trim() != case);
    lines
        .nth(1)
        .and_then(|l| l.trim().strip_prefix("COMPREPLY=($(compgen -W \""))
        .and_then(|l| l.split('"').next())
        .unwrap_or_else(|| panic!("no completion of {option}"))
        .split_whitespace()
        .map(String::from)
        .collect()
}

#[test]
fn every_option_with_a_fixed_set_of_values_lists_them_in_help_and_completions() {
    let kinds = fes_shared::config::EstimatorKind::ALL.map(|k| k.name());
    let presets: Vec<_> = fes_offline::simulate::all_presets()
        .map(|p| p.name)
        .collect();
    let levels = ["error", "warn", "info", "debug", "trace"];
    let cases: [(&str, &[&str], &str, &[&str]); 6] = [
        ("fes-offline", &["evaluate"], "--kind", &kinds),
        ("fes-offline", &["simulate"], "--preset", &presets),
        ("fes-launch", &[], "--log-level", &levels),
        ("fes-launch", &[], "--board", &["sim", "qemu"]),
        (
            "fes-launch",
            &[],
            "--replay-pace",
            &["recorded", "lockstep"],
        ),
        ("fes-bench", &["latency"], "--wake", &["event", "hybrid"]),
    ];
    for (program, sub, option, values) in cases {
        let help = text(&run(program, &[sub, &["--help"]].concat()).stdout);
        let script = text(&run(program, &["--completions", "bash"]).stdout);
        let mut offered = completed_values(&script, option);
        offered.sort();
        let mut want: Vec<String> = values.iter().map(|v| v.to_string()).collect();
        want.sort();
        assert_eq!(offered, want, "{program} {sub:?} {option}: completions");
        let listed = help
            .split(&format!("\n      {option} <"))
            .nth(1)
            .and_then(|h| h.split("\n      --").next())
            .unwrap_or_else(|| panic!("{program} {sub:?} --help has no {option}"));
        for v in values {
            assert!(
                listed.contains(&format!("- {v}:"))
                    || listed.contains(&format!(" {v},"))
                    || listed.contains(&format!(" {v}]")),
                "{program} {sub:?} --help does not list {v} for {option}: {listed}"
            );
        }
    }
    // A misspelt value is refused before anything runs, with the list (exit status 2, clap's).
    let out = run(
        "fes-offline",
        &["simulate", "--preset", "mid", "--out", "/nowhere.csv"],
    );
    assert_eq!(out.status.code(), Some(2), "{out:?}");
    assert!(
        text(&out.stderr).contains("mild, moderate, strong"),
        "{out:?}"
    );
    // --log-level offers the levels but still takes any tracing filter.
    let config = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/default.toml");
    let filter = ["--log-level", "info,fes_estimator=debug", "--print-config"];
    let out = run("fes-launch", &[&filter[..], &["--config", config]].concat());
    assert!(out.status.success(), "{out:?}");
}

/// A recording of a calibration and three estimates, the last with `tau_pf_nm = last`.
fn recording(path: &Path, last: f64) {
    let mut rec = Recording::create(path, "none".parse().unwrap(), 0).unwrap();
    let mut cal = rec.add_channel::<Calibration>().unwrap();
    let fit = Calibration {
        x: [2.0, 0.04, 0.01, 190.0],
        ..Calibration::default()
    };
    rec.write(&mut cal, &fit).unwrap();
    let mut ch = rec.add_channel::<Estimate>().unwrap();
    for seq in 0..3 {
        let e = Estimate {
            seq,
            tau_pf_nm: if seq == 2 { last } else { 0.5 },
            ..Estimate::default()
        };
        rec.write(&mut ch, &e).unwrap();
    }
    rec.finish().unwrap();
}

#[test]
fn compare_exits_0_identical_1_different_2_trouble_as_cmp_does() {
    let ns = Namespace::new("compare");
    let (a, b, c) = (
        ns.dir.join("a.mcap"),
        ns.dir.join("b.mcap"),
        ns.dir.join("c.mcap"),
    );
    recording(&a, 1.0);
    recording(&b, 1.0);
    recording(&c, 1.5);
    let code = |x: &Path, y: &Path| {
        let out = run(
            "fes-recorder",
            &["compare", x.to_str().unwrap(), y.to_str().unwrap()],
        );
        (out.status.code(), text(&out.stdout) + &text(&out.stderr))
    };
    let (same, says) = code(&a, &b);
    assert_eq!(same, Some(0), "{says}");
    assert!(says.contains("identical"), "{says}");
    let (differ, says) = code(&a, &c);
    assert_eq!(differ, Some(1), "{says}");
    assert!(says.contains("first difference at seq 2"), "{says}");
    let missing = ns.dir.join("missing.mcap");
    let (trouble, says) = code(&a, &missing);
    assert_eq!(trouble, Some(2), "{says}");
    assert!(
        says.contains("missing.mcap"),
        "the error names the file: {says}"
    );
    let garbage = ns.dir.join("garbage.mcap");
    std::fs::write(&garbage, b"not a recording").unwrap();
    assert_eq!(code(&a, &garbage).0, Some(2));
}

#[test]
fn fes_config_names_the_config_and_print_config_shows_what_the_session_would_run() {
    let ns = Namespace::new("printcfg");
    let cfg = write_config(
        &ns,
        "lab.toml",
        "[session]\nsubject_id = \"S07\"\n[device]\ntime_scale = 2.0\n",
    );
    let out = Command::new(bin_dir().join("fes-launch"))
        .args(["--print-config", "--namespace", "bench7"])
        .env("FES_CONFIG", &cfg)
        .env_remove("RUST_LOG")
        .output()
        .unwrap();
    assert!(out.status.success(), "{out:?}");
    let toml = text(&out.stdout);
    let effective =
        fes_shared::config::Config::parse(&toml).expect("the printed config loads back");
    assert_eq!(effective.session.subject_id, "S07", "from FES_CONFIG");
    assert_eq!(effective.device.time_scale, 2.0);
    assert_eq!(
        effective.session.namespace, "bench7",
        "the command line's override applied"
    );
    // launch.sh leaves FES_CONFIG to fes-launch (it adds the default --config only without it).
    let out = Command::new(Path::new(env!("CARGO_MANIFEST_DIR")).join("../launch.sh"))
        .args(["--print-config"])
        .env("FES_CONFIG", &cfg)
        .output()
        .unwrap();
    assert!(out.status.success(), "{out:?}");
    assert!(
        text(&out.stdout).contains("subject_id = \"S07\""),
        "launch.sh ignored FES_CONFIG: {out:?}"
    );
    // --config beats FES_CONFIG.
    let other = write_config(&ns, "other.toml", "[session]\nsubject_id = \"S08\"\n");
    let out = Command::new(bin_dir().join("fes-launch"))
        .args(["--print-config", "--config", other.to_str().unwrap()])
        .env("FES_CONFIG", &cfg)
        .output()
        .unwrap();
    assert!(
        text(&out.stdout).contains("subject_id = \"S08\""),
        "{out:?}"
    );
    // A config that does not load: no session, exit status 2, the file named.
    let out = Command::new(bin_dir().join("fes-launch"))
        .args(["--print-config"])
        .env("FES_CONFIG", ns.dir.join("nowhere.toml"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2), "{out:?}");
    assert!(text(&out.stderr).contains("nowhere.toml"), "{out:?}");
}

#[test]
fn a_session_that_cannot_start_exits_2() {
    let ns = Namespace::new("nostart");
    let bad = write_config(&ns, "bad.toml", "[safety]\nmax_pw_us = -5.0\n");
    let out = Command::new(bin_dir().join("fes-launch"))
        .args([
            "--config",
            bad.to_str().unwrap(),
            "--namespace",
            &ns.name,
            "--duration",
            "1",
        ])
        .args(["--out", ns.dir.join("rec").to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2), "{out:?}");
    assert!(text(&out.stderr).contains("max_pw_us"), "{out:?}");
    let good = write_config(&ns, "good.toml", "");
    let out = Command::new(bin_dir().join("fes-launch"))
        .args(["--config", good.to_str().unwrap(), "--namespace", &ns.name])
        .args(["--duration", "1"])
        .env("RUST_LOG", "fes_launch=loud")
        .args(["--out", ns.dir.join("rec").to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2), "{out:?}");
    assert!(
        text(&out.stderr).contains("RUST_LOG 'fes_launch=loud'"),
        "{out:?}"
    );
}

/// systemd's notification socket, played by the test: a datagram socket at a path of its own.
struct NotifySocket {
    path: PathBuf,
    socket: UnixDatagram,
}

impl NotifySocket {
    fn new(ns: &Namespace) -> Self {
        let path = ns.dir.join("notify.sock");
        let socket = UnixDatagram::bind(&path).unwrap();
        socket
            .set_read_timeout(Some(Duration::from_millis(50)))
            .unwrap();
        Self { path, socket }
    }

    fn recv(&self) -> Option<String> {
        let mut buf = [0u8; 512];
        let n = self.socket.recv(&mut buf).ok()?;
        Some(text(&buf[..n]))
    }
}

#[test]
fn under_systemd_the_launcher_is_ready_when_every_process_is_and_rust_log_reaches_them_all() {
    let _machine = exclusive();
    let ns = Namespace::new("notify");
    let sock = NotifySocket::new(&ns);
    let config = write_config(&ns, "c.toml", "");
    // RUST_LOG=warn (no --log-level): neither the launcher nor any process it starts logs at
    // info, the level they would use without it.
    let launch = Launch::start_with_env(
        &ns,
        &config,
        &["--duration", "3"],
        &[
            ("NOTIFY_SOCKET", sock.path.as_os_str()),
            ("RUST_LOG", std::ffi::OsStr::new("warn")),
        ],
    );
    let start = Instant::now();
    let mut messages = Vec::new();
    while !messages.iter().any(|m: &String| m.contains("READY=1")) {
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "no READY=1: {messages:?}"
        );
        if let Some(m) = sock.recv() {
            messages.push(m);
        }
    }
    // Ready means running: every process is there.
    for p in [
        "fes-recorder",
        "fes-estimator",
        "fes-controller",
        "fes-acquisition",
    ] {
        assert!(launch.child_pid(p).is_some(), "READY=1 before {p} ran");
    }
    let done = launch.wait(Duration::from_secs(60));
    while let Some(m) = sock.recv() {
        messages.push(m);
    }
    assert!(done.status.success(), "{}", done.stderr);
    assert!(
        messages.iter().any(|m| m.contains("STOPPING=1")),
        "{messages:?}"
    );
    assert!(
        !done.stderr.contains(" INFO "),
        "RUST_LOG=warn ignored:\n{}",
        done.stderr
    );
    assert!(
        done.stdout.contains("result"),
        "the summary still prints: {}",
        done.stdout
    );
}

#[test]
fn the_example_systemd_unit_verifies() {
    let unit = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/fes-session.service"),
    )
    .unwrap();
    let Ok(version) = Command::new("systemd-analyze").arg("--version").output() else {
        let _ = std::io::Write::write_fmt(
            &mut std::io::stderr(),
            format_args!(
                "SKIPPED: systemd-analyze not found; the unit's keys are still checked by fes-launch's unit tests\n"
            ),
        );
        return;
    };
    assert!(version.status.success());
    // The unit as installed on this machine: this build's fes-launch, this checkout.
    let dir = std::env::temp_dir().join(format!("fes-unit-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let here = unit
        .replace(
            "/opt/fes-exo/target/release/fes-launch",
            bin_dir().join("fes-launch").to_str().unwrap(),
        )
        .replace(
            "/opt/fes-exo",
            Path::new(env!("CARGO_MANIFEST_DIR"))
                .parent()
                .unwrap()
                .to_str()
                .unwrap(),
        );
    let path = dir.join("fes-session.service");
    std::fs::write(&path, here).unwrap();
    let out = Command::new("systemd-analyze")
        .arg("verify")
        .arg(&path)
        .output()
        .unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
    // systemd-analyze exits 0 on an unknown key or a bad value: any complaint fails the test.
    assert!(
        out.status.success() && out.stderr.is_empty() && out.stdout.is_empty(),
        "{}{}",
        text(&out.stdout),
        text(&out.stderr)
    );
}
