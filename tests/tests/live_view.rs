//! The live view (`fes-launch --live`, what `./launch.sh --live` runs) seen by a real Foxglove
//! client, and a live view that dies in a session.
//!
//! The client is Node code in `tests/foxglove-client/` (Foxglove's `@foxglove/ws-protocol`
//! client over `ws`, and its ROS 2 decoder). It needs Node 20 and `npm ci` in that folder; without
//! them the test prints a line starting `SKIPPED`, unless `FES_REQUIRE_NODE=1` (CI) makes their
//! absence a failure.

use std::io::Read;
use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use fes_shared::config::Config;
use fes_tests::{Finished, Launch, Namespace, exclusive, write_config};

/// The client's counting window (wall seconds), as the issue asks.
const WINDOW_S: f64 = 10.0;
/// Session ticks per wall second at time scale 1.
const TICKS_PER_S: f64 = 100.0;
/// Every topic the live view serves, with its schema.
const TOPICS: [(&str, &str); 6] = [
    ("/fes/sample", "fes_msgs/msg/Sample"),
    ("/fes/estimate", "fes_msgs/msg/Estimate"),
    ("/fes/command", "fes_msgs/msg/Command"),
    ("/fes/calibration", "fes_msgs/msg/Calibration"),
    ("/fes/status", "fes_msgs/msg/Status"),
    ("/fes/link", "fes_msgs/msg/Link"),
];

fn client_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("foxglove-client")
}

/// Node 20 or newer and the client's packages (`npm ci`), or why not.
fn node_client() -> Result<PathBuf, String> {
    let out = Command::new("node")
        .arg("--version")
        .output()
        .map_err(|e| format!("node not found ({e})"))?;
    let version = String::from_utf8_lossy(&out.stdout).trim().to_string();
    let major: u32 = version
        .trim_start_matches('v')
        .split('.')
        .next()
        .and_then(|m| m.parse().ok())
        .ok_or(format!("cannot read node's version '{version}'"))?;
    if major < 20 {
        return Err(format!("node {version} is older than 20"));
    }
    let dir = client_dir();
    for package in [
        "@foxglove/ws-protocol",
        "@foxglove/rosmsg",
        "@foxglove/rosmsg2-serialization",
        "ws",
    ] {
        if !dir.join("node_modules").join(package).is_dir() {
            return Err(format!(
                "{package} is not installed: run `npm ci` in {}",
                dir.display()
            ));
        }
    }
    Ok(dir.join("client.mjs"))
}

/// A port nobody listens on now (the kernel's pick, released at once).
fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn assert_ok(run: &Finished) -> &serde_json::Value {
    let result = run.result();
    assert!(
        run.status.success() && result["result"] == "ok",
        "the session failed: {}\n{result:#}\n{}\n{}",
        run.status,
        run.stdout,
        run.stderr
    );
    result
}

/// The scheduling policy of every thread of `pid` (0 = SCHED_OTHER, 1 = SCHED_FIFO, ...).
fn thread_policies(pid: u32) -> Vec<u32> {
    let Ok(tasks) = std::fs::read_dir(format!("/proc/{pid}/task")) else {
        return Vec::new();
    };
    tasks
        .flatten()
        .filter_map(|t| std::fs::read_to_string(t.path().join("stat")).ok())
        .filter_map(|stat| {
            // Field 41 of proc_pid_stat(5); fields after the command's closing parenthesis
            // start at field 3.
            let rest = &stat[stat.rfind(')')? + 2..];
            rest.split_whitespace().nth(41 - 3)?.parse().ok()
        })
        .collect()
}

#[test]
fn a_foxglove_client_decodes_every_topic_of_a_live_session() {
    let script = match node_client() {
        Ok(s) => s,
        Err(why) if std::env::var_os("FES_REQUIRE_NODE").is_some_and(|v| v == "1") => {
            panic!("FES_REQUIRE_NODE=1 but {why}")
        }
        Err(why) => {
            // Straight to stderr: the harness captures println!, and a skip must be seen.
            let _ = std::io::Write::write_fmt(
                &mut std::io::stderr(),
                format_args!("SKIPPED live view with a Foxglove client: {why}\n"),
            );
            return;
        }
    };
    let _machine = exclusive();
    let ns = Namespace::new("live_view");
    let config = write_config(&ns, "live.toml", "");
    let time_scale = Config::load(&config).unwrap().device.time_scale;
    let port = free_port();
    let addr = format!("127.0.0.1:{port}");
    // Long enough for start-up, the client's connection and its whole window.
    let launch = Launch::start_with(&ns, &config, &["--live", &addr, "--duration", "30"]);
    let mut client = Command::new("node")
        .arg(&script)
        .args([format!("ws://{addr}"), WINDOW_S.to_string(), "20".into()])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start the Foxglove client");

    // While the client watches: the live view runs, and none of its threads is real-time.
    let start = Instant::now();
    let live_pid = loop {
        if let Some(pid) = launch.child_pid("fes-live") {
            break pid;
        }
        assert!(start.elapsed() < Duration::from_secs(30), "no fes-live");
        std::thread::sleep(Duration::from_millis(50));
    };
    std::thread::sleep(Duration::from_secs(3));
    let policies = thread_policies(live_pid);
    assert!(
        !policies.is_empty() && policies.iter().all(|&p| p == 0),
        "fes-live's threads must all be SCHED_OTHER: {policies:?}"
    );

    // A hang guard on the client, not a timing claim.
    while client.try_wait().unwrap().is_none() {
        if start.elapsed() > Duration::from_secs(60) {
            let _ = client.kill();
            panic!("the Foxglove client still runs after 60 s");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let status = client.wait().unwrap();
    let (mut out, mut err) = (String::new(), String::new());
    client
        .stdout
        .take()
        .unwrap()
        .read_to_string(&mut out)
        .unwrap();
    client
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut err)
        .unwrap();
    let run = launch.wait(Duration::from_secs(90));
    assert!(status.success(), "the client failed ({status}):\n{err}");
    let result = assert_ok(&run);
    assert!(
        run.stdout
            .contains(&format!("live view        ws://{addr}")),
        "the summary names the URL:\n{}",
        run.stdout
    );
    assert_eq!(result["live_view"]["died_during_session"], false);

    let seen: serde_json::Value = serde_json::from_str(out.trim())
        .unwrap_or_else(|e| panic!("the client printed no JSON ({e}):\n{out}\n{err}"));
    println!("{seen:#}");
    // Outbound only: nothing advertised, and the attempt to publish on the command topic refused.
    assert_eq!(
        seen["server"]["capabilities"],
        serde_json::json!([]),
        "{seen:#}"
    );
    assert!(
        seen["refusals"]
            .as_array()
            .unwrap()
            .iter()
            .any(|r| r.as_str().unwrap().contains("clientPublish")),
        "publishing was not refused: {seen:#}"
    );
    let channels = &seen["channels"];
    for (topic, schema) in TOPICS {
        let ch = &channels[topic];
        assert_eq!(ch["schema_name"], schema, "{topic}: {seen:#}");
        assert_eq!(ch["encoding"], "cdr", "{topic}");
        assert_eq!(ch["decode_errors"], 0, "{topic}: {}", ch["first_error"]);
        assert!(
            ch["first_error"].is_null(),
            "{topic}: {}",
            ch["first_error"]
        );
    }
    let window_s = seen["window_s"].as_f64().unwrap();
    let expected = window_s * TICKS_PER_S * time_scale;
    let samples = &channels["/fes/sample"];
    let count = samples["count"].as_f64().unwrap();
    assert!(
        count >= 0.95 * expected,
        "{count} samples in {window_s:.2} s, expected {expected:.0}: {samples:#}"
    );
    assert_eq!(samples["seq_gaps"], 0, "{samples:#}");
    assert_eq!(samples["seq_repeats"], 0, "{samples:#}");
    for topic in ["/fes/estimate", "/fes/command", "/fes/status"] {
        assert!(
            channels[topic]["count"].as_u64().unwrap() > 0,
            "{topic}: {seen:#}"
        );
    }
}

#[test]
fn a_live_view_killed_in_a_session_does_not_end_it() {
    let _machine = exclusive();
    let ns = Namespace::new("live_kill");
    let config = write_config(&ns, "live.toml", "");
    let duration_s = 8.0;
    let launch = Launch::start_with(
        &ns,
        &config,
        &[
            "--live",
            &format!("127.0.0.1:{}", free_port()),
            "--duration",
            &duration_s.to_string(),
        ],
    );
    let start = Instant::now();
    let pid = loop {
        if let Some(pid) = launch.child_pid("fes-live") {
            break pid;
        }
        assert!(start.elapsed() < Duration::from_secs(30), "no fes-live");
        std::thread::sleep(Duration::from_millis(50));
    };
    // Until acquisition runs, so the kill lands in the running session.
    while launch.child_pid("fes-acquisition").is_none() {
        assert!(start.elapsed() < Duration::from_secs(30), "no acquisition");
        std::thread::sleep(Duration::from_millis(50));
    }
    std::thread::sleep(Duration::from_secs(2));
    let pid = rustix::process::Pid::from_raw(pid as i32).unwrap();
    rustix::process::kill_process(pid, rustix::process::Signal::KILL).unwrap();

    let run = launch.wait(Duration::from_secs(60));
    let result = assert_ok(&run);
    assert!(
        result["wall_s"].as_f64().unwrap() >= duration_s - 0.5,
        "the session ran its whole duration: {result:#}"
    );
    let live = &result["live_view"];
    assert_eq!(live["died_during_session"], true, "{result:#}");
    assert_eq!(live["signal"], 9, "{result:#}");
    for p in result["processes"].as_array().unwrap() {
        assert_eq!(p["clean"], true, "{p:#}");
    }
    assert!(
        run.stdout.contains("died after"),
        "the summary says it died:\n{}",
        run.stdout
    );
    let files = ns.leftover_files();
    assert!(
        files.is_empty(),
        "the killed live view's files outlived the session: {files:?}"
    );
}
