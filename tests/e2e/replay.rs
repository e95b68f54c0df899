//! `semloc replay` end to end: the shipped recordings through the binary,
//! the `.rrd` checked by the pinned Rerun CLI (`rerun rrd verify`, `rerun rrd
//! print -v`, `rerun rrd compare`), the summary against the acceptance
//! figures, artefacts kept in `target/ci-artifacts/`.

use std::path::{Path, PathBuf};
use std::process::Command;

use semloc::viz::paths::CONTRACT;

use super::common::{artifact, python, s, semloc, text, third_party};

/// The `rerun` CLI of the pinned virtualenv (rerun-sdk 0.36.3, beside its Python).
fn rerun() -> PathBuf {
    let p = Path::new(&python()).with_file_name("rerun");
    assert!(p.exists(), "{} is missing: scripts/test installs rerun-sdk==0.36.3 in the test virtualenv", p.display());
    p
}

pub fn rerun_cli(args: &[&str]) -> (bool, String, String) {
    let o = Command::new(rerun()).args(args).env("RERUN_ANALYTICS", "0").output().expect("run rerun");
    let (out, err) = text(&o);
    (o.status.success(), out, err)
}

fn summary(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap()
}

/// Asserts the acceptance figures on a summary: converged, mean errors after convergence below the limits.
fn assert_localized(sum: &serde_json::Value, what: &str, max_position_m: f64, max_heading_deg: f64) {
    assert_eq!(sum["converged"], true, "{what}: did not converge: {sum:#}");
    let pe = sum["position_error_m"]["after_convergence"]["mean"].as_f64().unwrap();
    let oe = sum["orientation_error_deg"]["after_convergence"]["mean"].as_f64().unwrap();
    println!(
        "{what}: converged at frame {}, mean errors after convergence {pe:.3} m, {oe:.2} deg",
        sum["convergence_frame"]
    );
    assert!(pe < max_position_m, "{what}: mean position error after convergence {pe} m");
    assert!(oe < max_heading_deg, "{what}: mean heading error after convergence {oe} deg");
}

#[test]
fn hallway_replay_writes_a_valid_rrd_with_every_contract_entity_and_localizes() {
    let (rrd, json, png) = (artifact("hallway.rrd"), artifact("hallway-summary.json"), artifact("hallway.png"));
    let o = semloc(&[
        "replay",
        "recordings/hallway.mcap",
        "--map",
        "maps/hallway.json",
        "--output",
        s(&rrd),
        "--summary",
        s(&json),
        "--plot",
        s(&png),
        "--quiet",
    ]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{err}");
    assert!(out.contains("converged at frame") && out.contains("after convergence"), "{out}");
    let sum = summary(&json);
    assert_localized(&sum, "hallway seed 1", 0.35, 10.0);
    assert_eq!(sum["frames"], 240);
    assert_eq!(sum["frames_without_ground_truth"], 0);
    assert_eq!(sum["messages"]["/detections"]["read"], 240);
    assert_eq!(sum["messages"]["/imu/data"]["read"], 24001);
    // The filter's own view agrees: it reported itself converged and is so at the end.
    assert!(sum["self_converged_frame"].as_u64().is_some(), "{sum:#}");
    assert_eq!(sum["final_status"], "converged", "{sum:#}");

    let (ok, out, err) = rerun_cli(&["rrd", "verify", s(&rrd)]);
    assert!(ok, "rerun rrd verify failed:\n{out}\n{err}");
    let (ok, out, err) = rerun_cli(&["rrd", "print", "-v", s(&rrd)]);
    assert!(ok, "rerun rrd print failed: {err}");
    for (path, archetype) in CONTRACT {
        let column = format!("/{path}@{archetype}:");
        assert!(out.contains(&column), "the .rrd has no {archetype} at {path}");
    }
    assert!(out.contains("/config@TextDocument:text"), "the effective configuration is logged");
    let png_bytes = std::fs::read(&png).unwrap();
    assert!(png_bytes.starts_with(b"\x89PNG") && png_bytes.len() > 50_000, "the plot is a PNG with content");
}

#[test]
fn the_same_seed_gives_the_same_summary_and_the_same_rrd_data() {
    let run = |name: &str, seed: &str| {
        let (rrd, json) = (artifact(&format!("{name}.rrd")), artifact(&format!("{name}.json")));
        let o = semloc(&[
            "replay",
            "recordings/hallway.mcap",
            "--map",
            "maps/hallway.json",
            "--particles",
            "3000",
            "--seed",
            seed,
            "--output",
            s(&rrd),
            "--summary",
            s(&json),
            "--quiet",
        ]);
        assert!(o.status.success(), "{}", text(&o).1);
        let mut sum = summary(&json);
        // Timing fields differ run to run.
        sum.as_object_mut().unwrap().remove("wall_time_s");
        sum.as_object_mut().unwrap().remove("update_time");
        // The update time is the only data that may differ.
        let filtered = artifact(&format!("{name}-without-update-ms.rrd"));
        let (ok, _, err) =
            rerun_cli(&["rrd", "filter", "--drop-entity", "/metrics/update_ms", "-o", s(&filtered), s(&rrd)]);
        assert!(ok, "rerun rrd filter: {err}");
        (sum, filtered)
    };
    let (a, rrd_a) = run("determinism-a", "7");
    let (b, rrd_b) = run("determinism-b", "7");
    assert_eq!(a, b);
    // `compare` ignores the `log_time` timeline, so the `frame` timeline carries the check.
    let (ok, out, err) = rerun_cli(&["rrd", "compare", "--unordered", s(&rrd_a), s(&rrd_b)]);
    assert!(ok, "the two .rrd files differ:\n{out}\n{err}");
    // And a different seed does change the data (the comparison can fail).
    let (_, rrd_c) = run("determinism-c", "8");
    let (ok, ..) = rerun_cli(&["rrd", "compare", "--unordered", s(&rrd_a), s(&rrd_c)]);
    assert!(!ok, "a different seed gives different particles");
}

#[test]
fn fig4_rfs_localizes_from_a_global_start_and_mld_does_not() {
    let json = artifact("fig4-rfs-summary.json");
    let o = semloc(&[
        "replay",
        "recordings/fig4.mcap",
        "--map",
        "maps/fig4.json",
        "--no-rrd",
        "--summary",
        s(&json),
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", text(&o).1);
    let rfs = summary(&json);
    assert_localized(&rfs, "fig4 RFS(G)", 0.35, 10.0);
    let json = artifact("fig4-mld-summary.json");
    let o = semloc(&[
        "replay",
        "recordings/fig4.mcap",
        "--map",
        "maps/fig4.json",
        "--association",
        "mld",
        // The paper's baseline: MLD in Algorithm 1 (the default filter's MLD never converges here at all).
        "--filter",
        "plain",
        "--no-rrd",
        "--summary",
        s(&json),
        "--fail-on-divergence",
        "--quiet",
    ]);
    let mld = summary(&json);
    // MLD drifts through a convergence and out again: the divergence gate fails the run.
    let diverged = !mld["divergence_frames"].as_array().unwrap().is_empty();
    assert!(diverged, "{mld:#}");
    let err = super::common::failed(&o, 1);
    assert!(err.contains("divergence detected at frame"), "{err}");
    let all = |s: &serde_json::Value| s["position_error_m"]["all"]["mean"].as_f64().unwrap();
    println!("fig4 mean position error over all frames: RFS {:.2} m, MLD {:.2} m", all(&rfs), all(&mld));
    assert!(all(&mld) > 5.0 * all(&rfs) && all(&mld) > 5.0, "MLD(G) fails as in the paper: {mld:#}");
}

#[test]
fn office_replay_localizes_from_a_global_start_at_the_defaults() {
    // The office (beyond the paper): corridors declared as free space, about
    // one true detection and 1.5 false alarms per frame.
    let json = artifact("office-summary.json");
    let o = semloc(&[
        "replay",
        "recordings/office.mcap",
        "--map",
        "maps/office.json",
        "--no-rrd",
        "--summary",
        s(&json),
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", text(&o).1);
    let sum = summary(&json);
    assert_localized(&sum, "office seed 1", 0.35, 10.0);
    let t = sum["time_to_convergence_s"].as_f64().unwrap();
    assert!(t <= 60.0, "converged {t} s after the first frame");
    assert!(sum["self_converged_frame"].as_u64().is_some(), "{sum:#}");
    assert_eq!(sum["filter"], "adaptive");
    // --without switches techniques of the adaptive filter off; the plain filter has none.
    let o = semloc(&[
        "replay",
        "recordings/office.mcap",
        "--map",
        "maps/office.json",
        "--filter",
        "plain",
        "--without",
        "kld",
        "--no-rrd",
        "--quiet",
    ]);
    let err = super::common::failed(&o, 1);
    assert!(err.contains("--without switches techniques of --filter adaptive off"), "{err}");
}

#[test]
fn two_more_hallway_seeds_localize_at_the_defaults() {
    for seed in ["2", "3"] {
        let (mcap, map, json) = (
            artifact(&format!("hallway{seed}.mcap")),
            artifact(&format!("hallway{seed}.json")),
            artifact(&format!("hallway{seed}-summary.json")),
        );
        let o = semloc(&[
            "simulate",
            "--scenario",
            "hallway",
            "--seed",
            seed,
            "--output",
            s(&mcap),
            "--map-output",
            s(&map),
        ]);
        assert!(o.status.success(), "{}", text(&o).1);
        let o = semloc(&["replay", s(&mcap), "--map", s(&map), "--no-rrd", "--summary", s(&json), "--quiet"]);
        assert!(o.status.success(), "{}", text(&o).1);
        assert_localized(&summary(&json), &format!("hallway seed {seed}"), 0.35, 10.0);
    }
}

#[test]
fn gates_fail_the_exit_code_after_writing_the_summary() {
    let json = artifact("gate-summary.json");
    let _ = std::fs::remove_file(&json);
    let o = semloc(&[
        "replay",
        "recordings/hallway.mcap",
        "--map",
        "maps/hallway.json",
        "--particles",
        "2000",
        "--no-rrd",
        "--summary",
        s(&json),
        "--fail-if-rmse-above",
        "0.001",
        "--quiet",
    ]);
    let (out, err) = text(&o);
    super::common::failed(&o, 1);
    assert!(err.contains("--fail-if-rmse-above") || err.contains("RMSE"), "{err}");
    assert!(out.contains("semloc replay:"), "the summary is printed before failing: {out}");
    assert!(json.exists(), "the summary is written before failing");
    // A local start is converged from the first frame: generous gates pass, a tight heading gate fails.
    let local = [
        "replay",
        "recordings/hallway.mcap",
        "--map",
        "maps/hallway.json",
        "--init",
        "local",
        "--particles",
        "2000",
        "--no-rrd",
        "--quiet",
    ];
    let o = semloc(
        &[&local[..], &["--fail-if-rmse-above", "1", "--fail-if-heading-rmse-above", "20", "--fail-on-divergence"]]
            .concat(),
    );
    assert!(o.status.success(), "{}", text(&o).1);
    let o = semloc(&[&local[..], &["--fail-if-heading-rmse-above", "0.01"]].concat());
    let err = super::common::failed(&o, 1);
    assert!(err.contains("heading RMSE after convergence"), "{err}");
}

#[test]
fn stdout_streams_an_rrd_that_rerun_reads() {
    let o = semloc(&[
        "replay",
        "recordings/hallway.mcap",
        "--map",
        "maps/hallway.json",
        "--particles",
        "500",
        "--stdout",
        "--quiet",
    ]);
    let (_, err) = text(&o);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("semloc replay:"), "the summary goes to stderr with --stdout: {err}");
    let path = artifact("stdout.rrd");
    std::fs::write(&path, &o.stdout).unwrap();
    let (ok, out, err) = rerun_cli(&["rrd", "verify", s(&path)]);
    assert!(ok, "{out}{err}");
}

#[test]
fn replay_errors_name_the_file_the_topic_or_the_flag() {
    let cases: [(&[&str], &str); 10] = [
        (
            &[
                "replay",
                "recordings/hallway.mcap",
                "--map",
                "maps/hallway.json",
                "--connect",
                "rerun+http://127.0.0.1:1/proxy",
                "--quiet",
            ],
            "no Rerun viewer is listening",
        ),
        (
            &[
                "replay",
                "recordings/hallway.mcap",
                "--map",
                "maps/hallway.json",
                "--particles",
                "0",
                "--no-rrd",
                "--quiet",
            ],
            "--particles 0",
        ),
        (&["replay", "recordings/missing.mcap", "--map", "maps/hallway.json", "--quiet"], "recordings/missing.mcap"),
        (&["replay", "recordings/hallway.mcap", "--map", "maps/missing.json", "--quiet"], "maps/missing.json"),
        (&["replay", "recordings/hallway.mcap", "--map", "maps/fig5.json", "--no-rrd", "--quiet"], "classes"),
        (
            &[
                "replay",
                "recordings/hallway.mcap",
                "--map",
                "maps/hallway.json",
                "--init",
                "local",
                "--initial-pose",
                "1,2",
                "--no-rrd",
                "--quiet",
            ],
            "--initial-pose",
        ),
        (
            &[
                "replay",
                "recordings/hallway.mcap",
                "--map",
                "maps/hallway.json",
                "--detections-topic",
                "/nope",
                "--no-rrd",
                "--quiet",
            ],
            "/nope",
        ),
        (
            &[
                "replay",
                "recordings/hallway.mcap",
                "--map",
                "maps/hallway.json",
                "--initial-pose",
                "1,2,3",
                "--no-rrd",
                "--quiet",
            ],
            "--init local",
        ),
        (
            &[
                "replay",
                "recordings/hallway.mcap",
                "--map",
                "maps/hallway.json",
                "--search-tempering",
                "0",
                "--no-rrd",
                "--quiet",
            ],
            "--search-tempering 0",
        ),
        (
            &[
                "replay",
                "recordings/hallway.mcap",
                "--map",
                "maps/hallway.json",
                "--search-tempering",
                "0.5",
                "--init",
                "local",
                "--no-rrd",
                "--quiet",
            ],
            "--init local",
        ),
    ];
    for (args, expected) in cases {
        let o = semloc(args);
        let err = super::common::failed(&o, 1);
        assert!(err.starts_with("Error: ") && err.contains(expected), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
    // A real bag without detections: the missing role is named with its flag.
    let bag = third_party("robot_localization_jackal_test2.mcap");
    let o = semloc(&["replay", bag.to_str().unwrap(), "--map", "maps/hallway.json", "--no-rrd", "--quiet"]);
    let err = super::common::failed(&o, 1);
    assert!(err.contains("detections") && err.contains("--detections-topic"), "{err}");
}

#[test]
fn local_start_from_the_first_ground_truth_tracks_from_the_first_frame() {
    let json = artifact("hallway-local-summary.json");
    let o = semloc(&[
        "replay",
        "recordings/hallway.mcap",
        "--map",
        "maps/hallway.json",
        "--init",
        "local",
        "--particles",
        "2000",
        "--no-rrd",
        "--summary",
        s(&json),
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", text(&o).1);
    let sum = summary(&json);
    assert_eq!(sum["init"], "local");
    assert_eq!(sum["convergence_frame"], 1, "a local start is converged from the first frame: {sum:#}");
    assert!(sum["position_error_m"]["all"]["max"].as_f64().unwrap() < 1.5, "{sum:#}");
}

/// Kills the child process when dropped.
/// A process started in a process group of its own, stopped with the whole
/// group: the venv's `rerun` is a Python script that starts the viewer
/// binary as its child, and killing the script alone leaves that child.
struct ProcessGroup {
    leader: std::process::Child,
    stopped: bool,
}

impl ProcessGroup {
    fn spawn(command: &mut Command) -> Self {
        use std::os::unix::process::CommandExt;
        Self { leader: command.process_group(0).spawn().expect("start the process"), stopped: false }
    }

    fn group(&self) -> libc::pid_t {
        -(self.leader.id() as libc::pid_t)
    }

    /// Whether any process of the group is still alive (the leader's exit
    /// is collected first, so that it does not count as a zombie).
    fn alive(&mut self) -> bool {
        self.leader.try_wait().ok();
        // SAFETY: kill(2) with signal 0 only checks that the group exists.
        unsafe { libc::kill(self.group(), 0) == 0 }
    }

    /// Waits until no process of the group is left, at most until `deadline`.
    fn wait_until_gone(&mut self, deadline: std::time::Instant) -> bool {
        while self.alive() {
            if std::time::Instant::now() > deadline {
                return false;
            }
            std::thread::sleep(std::time::Duration::from_millis(50));
        }
        true
    }

    /// Asks the group to stop (SIGTERM), and kills what is left after `grace`.
    fn stop(&mut self, grace: std::time::Duration) {
        if std::mem::replace(&mut self.stopped, true) {
            return;
        }
        // SAFETY: signals our own process group, started by `spawn` and not yet reaped.
        unsafe { libc::kill(self.group(), libc::SIGTERM) };
        if !self.wait_until_gone(std::time::Instant::now() + grace) {
            // SAFETY: as above; whatever is left of the group is killed.
            unsafe { libc::kill(self.group(), libc::SIGKILL) };
            self.wait_until_gone(std::time::Instant::now() + grace);
        }
        self.leader.wait().ok();
    }
}

impl Drop for ProcessGroup {
    fn drop(&mut self) {
        self.stop(std::time::Duration::from_secs(10));
    }
}

#[test]
fn connect_streams_to_a_running_rerun_server() {
    // A Rerun server that writes what it receives to an .rrd file; semloc
    // streams a replay to it, and the file must hold the entity contract.
    // A port that was free a moment ago (the server binds it right after).
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let received = artifact("connect-received.rrd");
    std::fs::remove_file(&received).ok();
    let mut server = ProcessGroup::spawn(
        Command::new(rerun())
            .args(["--save", s(&received), "--port", &port.to_string()])
            .env("RERUN_ANALYTICS", "0")
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null()),
    );
    let url = format!("rerun+http://127.0.0.1:{port}/proxy");
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(30);
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(server.alive(), "rerun --save exited before listening on {port}");
        assert!(std::time::Instant::now() < deadline, "rerun --save did not start listening on {port}");
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    let o = semloc(&[
        "replay",
        "recordings/hallway.mcap",
        "--map",
        "maps/hallway.json",
        "--particles",
        "1000",
        "--connect",
        &url,
        "--quiet",
    ]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{err}");
    assert!(out.contains("240 frames"), "{out}");
    // The server writes what it receives as it comes: wait until the file
    // stops growing, then stop the server with its children.
    let mut size = 0;
    let settle = std::time::Instant::now() + std::time::Duration::from_secs(20);
    loop {
        std::thread::sleep(std::time::Duration::from_millis(500));
        let now = std::fs::metadata(&received).map(|m| m.len()).unwrap_or(0);
        if (now > 0 && now == size) || std::time::Instant::now() > settle {
            break;
        }
        size = now;
    }
    server.stop(std::time::Duration::from_secs(10));
    assert!(!server.alive(), "the server and its children are stopped");
    // A saved stream has no footer for `rrd verify`; `rrd print` decodes every chunk of it.
    let (ok, out, err) = rerun_cli(&["rrd", "print", "-v", s(&received)]);
    assert!(ok, "rerun rrd print failed: {err}");
    for (path, archetype) in CONTRACT {
        let column = format!("/{path}@{archetype}:");
        assert!(out.contains(&column), "the server received no {archetype} at {path}");
    }
}

#[test]
fn stderr_has_one_settings_line_and_print_config_adds_the_configuration() {
    let base = ["replay", "recordings/hallway.mcap", "--map", "maps/hallway.json", "--no-rrd", "--particles", "500"];
    let o = semloc(&base);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{err}");
    // Not a terminal: no progress bar, so stderr is the settings line alone.
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.starts_with("semloc replay: recording `recordings/hallway.mcap`, map `maps/hallway.json`, 500 particles, association rfs, init global, filter adaptive"), "{err}");
    assert!(err.contains("configuration from recording metadata (--print-config shows it)"), "{err}");
    assert!(out.contains("position error (m), all frames"), "{out}");
    let o = semloc(&[&base[..], &["--print-config"]].concat());
    let (_, err) = text(&o);
    assert!(o.status.success(), "{err}");
    let json: serde_json::Value =
        serde_json::from_str(err.split_once('\n').expect("the settings line, then the configuration").1)
            .expect("the configuration is JSON");
    assert!(json.get("camera").is_some() && json.get("classes").is_some(), "{json}");
    let o = semloc(&[&base[..], &["--quiet"]].concat());
    assert!(o.status.success() && o.stderr.is_empty(), "{}", text(&o).1);
}

#[test]
fn camera_images_are_logged_at_their_frames_and_cost_no_more_than_their_bytes() {
    use semloc::io::recording::{ReadOptions, Recording};
    use semloc::replay::input::{Input, Picture};
    let dir = std::env::temp_dir().join(format!("semloc-images-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (with, without, all) = (dir.join("frames.rrd"), dir.join("none.rrd"), dir.join("all.rrd"));
    for (rrd, mode) in [(&with, "frames"), (&without, "none"), (&all, "all")] {
        let o = semloc(&[
            "replay",
            "recordings/hallway.mcap",
            "--map",
            "maps/hallway.json",
            "--particles",
            "5000",
            "--logged-particles",
            "500",
            "--quiet",
            "--images",
            mode,
            "--output",
            s(rrd),
        ]);
        assert!(o.status.success(), "{mode}: {:?}", text(&o));
    }
    // The images' own bytes, as the recording holds them.
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("recordings/hallway.mcap");
    let mut rec = Recording::open(&path, &ReadOptions { pictures: true, ..Default::default() }).unwrap();
    let bytes: usize = rec
        .inputs()
        .unwrap()
        .filter_map(|r| match r.unwrap().1 {
            Input::CameraImage { picture: Some(p), .. } => match *p {
                Picture::Encoded { data, .. } => Some(data.len()),
                Picture::Raw { data, .. } => Some(data.len()),
                Picture::Unshown(why) => panic!("{why}"),
            },
            _ => None,
        })
        .sum();
    assert!(bytes > 100_000, "{bytes}");
    let size = |p: &Path| std::fs::metadata(p).unwrap().len() as f64;
    let grown = size(&with) - size(&without);
    assert!(grown > 0.0 && grown <= 1.1 * bytes as f64, "the .rrd grew by {grown} B for {bytes} B of images");
    for rrd in [&with, &all] {
        let (ok, out, err) = rerun_cli(&["rrd", "verify", s(rrd)]);
        assert!(ok, "{out}\n{err}");
    }
    let (ok, out, err) = rerun_cli(&["rrd", "print", "-v", s(&without)]);
    assert!(ok, "{err}");
    assert!(!out.contains("/camera/image@EncodedImage"), "--images none logs no image");
    std::fs::remove_dir_all(&dir).ok();
}
