//! `amg label` against model servers the tests start on 127.0.0.1 (`vlm_server`), which
//! speak OpenAI's and Ollama's wire formats and answer by a script: request shapes, every
//! failure case, resuming after SIGKILL, the key never written, spacing and poses, bad
//! input.

#![allow(clippy::unwrap_used)] // a test that cannot unwrap has failed

mod common;
mod vlm_server;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};
use vlm_server::{Reply, Server, Wire};

const PROMPT: &str = amg_label::answer::DEFAULT_PROMPT;

/// A recorded run in a temporary folder: poses along a straight line at 1 m/s (20 Hz),
/// frames at 5 Hz (every 0.2 m), images 800×600, red where `crowd(i)`.
struct Run {
    dir: tempfile::TempDir,
    frames: PathBuf,
    poses: PathBuf,
}

impl Run {
    fn straight(seconds: f64, crowd: impl Fn(usize) -> bool) -> Run {
        let dir = tempfile::tempdir().unwrap();
        let mut poses = String::from("t,x,y,yaw\n");
        let n = (seconds * 20.0).round() as usize;
        for k in 0..=n {
            let t = k as f64 / 20.0;
            poses += &format!("{t},{},{},0\n", 5.0 + t, -2.0);
        }
        let mut frames = String::from("t,image\n");
        let m = (seconds * 5.0).round() as usize;
        for i in 0..=m {
            let t = i as f64 / 5.0;
            let name = format!("img/frame_{i:03}.png");
            frames += &format!("{t},{name}\n");
            let colour = if crowd(i) {
                [220, 30, (i % 50) as u8 * 4]
            } else {
                [30, 60, 100 + (i % 50) as u8 * 2]
            };
            std::fs::create_dir_all(dir.path().join("img")).unwrap();
            image::RgbImage::from_pixel(800, 600, image::Rgb(colour))
                .save(dir.path().join(&name))
                .unwrap();
        }
        let (fp, pp) = (dir.path().join("frames.csv"), dir.path().join("poses.csv"));
        std::fs::write(&fp, frames).unwrap();
        std::fs::write(&pp, poses).unwrap();
        Run {
            dir,
            frames: fp,
            poses: pp,
        }
    }

    fn path(&self, name: &str) -> PathBuf {
        self.dir.path().join(name)
    }

    /// `amg label` on this run with the given extra arguments; `--frames`, `--poses` and
    /// `--cache` there replace the run's own.
    fn command(&self, out: &str, extra: &[&str]) -> Command {
        let mut c = Command::new(env!("CARGO_BIN_EXE_amg"));
        c.arg("label");
        if !extra.contains(&"--frames") {
            c.arg("--frames").arg(&self.frames);
        }
        if !extra.contains(&"--poses") {
            c.arg("--poses").arg(&self.poses);
        }
        if !extra.contains(&"--cache") {
            c.arg("--cache").arg(self.path("cache.jsonl"));
        }
        c.arg("--out")
            .arg(self.path(out))
            .args(["--connect-timeout", "1", "--max-wait", "2"])
            .args(extra)
            .env_remove("OPENAI_API_KEY");
        if !extra.contains(&"--read-timeout") {
            c.args(["--read-timeout", "10"]);
        }
        c
    }

    fn label(&self, out: &str, extra: &[&str]) -> Output {
        self.command(out, extra).output().unwrap()
    }

    fn rows(&self, out: &str) -> Vec<Vec<String>> {
        let mut r = csv::Reader::from_path(self.path(out)).unwrap();
        assert_eq!(
            r.headers().unwrap().iter().collect::<Vec<_>>(),
            amg_engine::formats::observations::COLUMNS
        );
        r.records()
            .map(|r| r.unwrap().iter().map(str::to_string).collect())
            .collect()
    }
}

/// The columns of the frame's image and of the model's raw answer.
const IMAGE: usize = 7;
const RAW: usize = 8;

fn err(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn openai(server: &Server) -> Vec<String> {
    [
        "--vlm",
        "openai",
        "--endpoint",
        &format!("{}/v1", server.url),
        "--model",
        "gpt-4o-mini",
    ]
    .map(str::to_string)
    .to_vec()
}

fn args(v: &[String]) -> Vec<&str> {
    v.iter().map(String::as_str).collect()
}

/// One run through every reply in turn, on a server of `wire`: 429 with Retry-After, 503,
/// a stall past the timeout, a body cut short, an answer, malformed JSON, prose, fenced
/// JSON; the request shapes checked.
fn every_reply_in_turn(wire: Wire) {
    // 10 m of travel: frames at 0, 3, 6, 9 m are chosen.
    let run = Run::straight(10.0, |i| i == 15 || i == 45);
    let server = Server::start(
        wire,
        vec![
            Reply::Status(
                429,
                r#"{"error":{"message":"slow down","code":"rate_limit_exceeded"}}"#.into(),
                Some("1".into()),
            ),
            Reply::Status(503, "overloaded".into(), None),
            Reply::Stall(Duration::from_secs(5)),
            Reply::CloseMidBody,
            Reply::Answer,
            Reply::Malformed,
            Reply::Text("Crowd.".into()),
            Reply::Text("```json\n{\"label\": \"free\"}\n```".into()),
        ],
    );
    let mut a = match wire {
        Wire::OpenAi => openai(&server),
        Wire::Ollama => [
            "--vlm",
            "ollama",
            "--endpoint",
            &server.url,
            "--model",
            "gpt-4o-mini",
        ]
        .map(str::to_string)
        .to_vec(),
    };
    // A 2 s read timeout, which the 5 s stall runs past.
    a.extend(
        [
            "--structured",
            "--concurrency",
            "1",
            "--look-ahead",
            "0",
            "--read-timeout",
            "2",
        ]
        .map(str::to_string),
    );
    let t0 = Instant::now();
    let o = run.label("obs.csv", &args(&a));
    assert!(o.status.success(), "{}", err(&o));
    let rows = run.rows("obs.csv");
    assert_eq!(rows.len(), 4, "one row per chosen frame: {rows:?}");
    let images: Vec<&str> = rows.iter().map(|r| r[IMAGE].as_str()).collect();
    assert_eq!(
        images,
        [
            "img/frame_000.png",
            "img/frame_015.png",
            "img/frame_030.png",
            "img/frame_045.png"
        ]
    );
    // frame 0: 429 (Retry-After 1 s) → 503 → stall past the 2 s timeout → cut body → answer.
    assert_eq!(rows[0][2], "free");
    // frame 15: malformed JSON is paid for: unknown, its raw body kept.
    assert_eq!(rows[1][2], "unknown");
    assert!(
        rows[1][RAW].contains("this is not json"),
        "{:?}",
        rows[1][RAW]
    );
    assert_eq!(
        (rows[2][2].as_str(), rows[2][RAW].as_str()),
        ("crowd", "Crowd.")
    );
    assert_eq!(rows[3][2], "free");
    let seen = server.seen();
    assert_eq!(
        seen.len(),
        8,
        "requests: {:?}",
        seen.iter().map(|s| &s.reply).collect::<Vec<_>>()
    );
    assert!(
        t0.elapsed() >= Duration::from_secs(3),
        "Retry-After and the timeout were waited"
    );
    for s in &seen {
        assert_eq!(s.authorization, None, "no key set, none sent");
        let b = &s.body;
        assert_eq!(b["model"], "gpt-4o-mini");
        assert_eq!(b["messages"][0]["role"], "user");
        assert!(b.get("temperature").is_none() && b.get("options").is_none());
        let schema = match wire {
            Wire::OpenAi => {
                assert_eq!(s.path, "/v1/chat/completions");
                assert_eq!(b["messages"][0]["content"][0]["type"], "text");
                assert_eq!(b["messages"][0]["content"][0]["text"], PROMPT);
                assert_eq!(b["messages"][0]["content"][1]["type"], "image_url");
                assert_eq!(b["response_format"]["type"], "json_schema");
                &b["response_format"]["json_schema"]["schema"]
            }
            Wire::Ollama => {
                assert_eq!(s.path, "/api/chat");
                assert_eq!(b["messages"][0]["content"], PROMPT);
                assert_eq!(b["stream"], false);
                &b["format"]
            }
        };
        assert_eq!(
            schema["properties"]["label"]["enum"],
            serde_json::json!(["crowd", "free"])
        );
        let img = vlm_server::image_of(wire, b);
        assert_eq!(
            (img.width(), img.height()),
            (512, 384),
            "--max-side 512 of 800×600"
        );
    }
    // The poses: x = 5 + t, y = −2, yaw 0, the answer at the robot (--look-ahead 0).
    for r in &rows {
        let t: f64 = r[3].parse().unwrap();
        assert!((r[0].parse::<f64>().unwrap() - (5.0 + t)).abs() < 1e-9);
        assert_eq!(r[1], "-2");
    }
    // `amg map` reads what `amg label` wrote.
    let obs = amg_engine::formats::observations::read(&run.path("obs.csv")).unwrap();
    assert_eq!(obs.len(), 4);
}

#[test]
fn openai_every_reply_ends_as_specified() {
    every_reply_in_turn(Wire::OpenAi);
}

#[test]
fn ollama_every_reply_ends_as_specified() {
    every_reply_in_turn(Wire::Ollama);
}

#[test]
fn unauthorized_stops_keeps_the_answers_and_the_key_is_never_written() {
    let run = Run::straight(10.0, |i| i == 30);
    let key = "sk-test-3f9a-SECRET-77";
    let server = Server::start(
        Wire::OpenAi,
        vec![Reply::Answer, Reply::Answer, Reply::EchoUnauthorized],
    );
    let mut a = openai(&server);
    a.extend(["--concurrency", "1", "--api-key-env", "AMG_TEST_KEY"].map(str::to_string));
    let o = run
        .command("obs.csv", &args(&a))
        .env("AMG_TEST_KEY", key)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1), "{}", err(&o));
    let e = err(&o);
    assert!(
        e.contains("401") && e.contains("frame_030.png") && e.contains("rerun to resume"),
        "{e}"
    );
    let seen = server.seen();
    assert_eq!(seen.len(), 3, "401 is not retried");
    assert!(
        seen.iter()
            .all(|s| s.authorization.as_deref() == Some(&format!("Bearer {key}") as &str))
    );
    assert_eq!(
        run.rows("obs.csv").len(),
        2,
        "the answers before the refusal are kept"
    );
    // The key appears nowhere: not in the output, the log, the CSV or the cache, though the
    // server echoed it back in its 401.
    for text in [
        e.clone(),
        String::from_utf8_lossy(&o.stdout).into_owned(),
        std::fs::read_to_string(run.path("obs.csv")).unwrap(),
        std::fs::read_to_string(run.path("cache.jsonl")).unwrap(),
    ] {
        assert!(!text.contains("SECRET"), "the key leaked: {text}");
    }
    // A rerun with a working key asks only the two frames left.
    let good = Server::start(Wire::OpenAi, vec![]);
    let mut a = openai(&good);
    a.extend(["--api-key-env", "AMG_TEST_KEY"].map(str::to_string));
    let o = run
        .command("obs.csv", &args(&a))
        .env("AMG_TEST_KEY", key)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", err(&o));
    assert!(!err(&o).contains("SECRET"));
    assert_eq!(good.seen().len(), 2);
    let rows = run.rows("obs.csv");
    assert_eq!(rows.len(), 4);
    assert_eq!(
        rows.iter().map(|r| r[2].as_str()).collect::<Vec<_>>(),
        ["free", "free", "crowd", "free"]
    );
}

#[test]
fn refusals_are_not_retried() {
    let quota = r#"{"error":{"message":"You exceeded your current quota","type":"insufficient_quota","code":"insufficient_quota"}}"#;
    for (status, body, want) in [
        (
            429,
            quota,
            "429 insufficient_quota: You exceeded your current quota",
        ),
        (
            400,
            r#"{"error":{"message":"Invalid image"}}"#,
            "400: Invalid image",
        ),
        (
            403,
            r#"{"error":{"message":"model not allowed"}}"#,
            "403: model not allowed",
        ),
    ] {
        let run = Run::straight(4.0, |_| false);
        let server = Server::start(
            Wire::OpenAi,
            vec![Reply::Status(status, body.into(), Some("1".into()))],
        );
        let mut a = openai(&server);
        a.extend(["--concurrency", "1"].map(str::to_string));
        let o = run.label("obs.csv", &args(&a));
        assert_eq!(o.status.code(), Some(1));
        assert!(err(&o).contains(want), "{status}: {}", err(&o));
        assert_eq!(server.seen().len(), 1, "{status} was retried");
        assert_eq!(run.rows("obs.csv").len(), 0);
    }
}

#[test]
fn ollama_native_requests() {
    let run = Run::straight(7.0, |i| i == 15);
    let server = Server::start(
        Wire::Ollama,
        vec![Reply::Status(503, "busy".into(), Some("0".into()))],
    );
    let o = run.label(
        "obs.csv",
        &[
            "--vlm",
            "ollama",
            "--endpoint",
            &server.url,
            "--model",
            "llava:13b",
            "--structured",
            "--max-side",
            "256",
            "--temperature",
            "0",
        ],
    );
    assert!(o.status.success(), "{}", err(&o));
    let seen = server.seen();
    assert_eq!(seen.len(), 4, "three frames, one retried");
    assert!(seen.iter().all(|s| s.body["options"]["temperature"] == 0.0));
    for s in &seen {
        assert_eq!(s.path, "/api/chat");
        let b = &s.body;
        assert_eq!(b["model"], "llava:13b");
        assert_eq!(b["stream"], false);
        assert_eq!(b["messages"][0]["content"], PROMPT);
        assert_eq!(
            b["format"]["properties"]["label"]["enum"],
            serde_json::json!(["crowd", "free"])
        );
        let img = vlm_server::image_of(Wire::Ollama, b);
        assert_eq!((img.width(), img.height()), (256, 192));
    }
    let rows = run.rows("obs.csv");
    assert_eq!(
        rows.iter().map(|r| r[2].as_str()).collect::<Vec<_>>(),
        ["free", "crowd", "free"]
    );
    // Without --structured there is no schema, and the cache answers a rerun elsewhere.
    let plain = Server::start(Wire::Ollama, vec![]);
    let plain_args = [
        "--vlm",
        "ollama",
        "--endpoint",
        &plain.url,
        "--model",
        "llava:13b",
        "--max-side",
        "256",
    ];
    let o = run.label("again.csv", &plain_args);
    assert!(o.status.success(), "{}", err(&o));
    assert!(plain.seen().iter().all(|s| s.body.get("format").is_none()));
    assert_eq!(plain.seen().len(), 3, "another endpoint, another cache key");
    let o = run.label("third.csv", &plain_args);
    assert!(o.status.success(), "{}", err(&o));
    assert_eq!(
        plain.seen().len(),
        3,
        "the same images, model, prompt and endpoint: all cached"
    );
    assert_eq!(run.rows("third.csv"), run.rows("again.csv"));
}

/// Waits until `path` holds `rows` answers.
fn wait_for_rows(path: &Path, rows: usize) {
    let t0 = Instant::now();
    loop {
        let n = std::fs::read_to_string(path)
            .map(|s| s.lines().count().saturating_sub(1))
            .unwrap_or(0);
        if n >= rows {
            return;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "only {n} rows after 60 s"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn killed_and_rerun_gives_the_uninterrupted_csv_without_asking_twice() {
    // 31 m: 11 frames chosen; the server answers 4, then hangs until the kill.
    let run = Run::straight(31.0, |i| (i / 15) % 3 == 1);
    let k = 4;
    let server = Server::start(Wire::OpenAi, vec![Reply::Answer; k]);
    server.set_default(Reply::Hang);
    let mut a = openai(&server);
    a.extend(["--concurrency", "3", "--read-timeout", "30"].map(str::to_string));
    let mut child = run
        .command("obs.csv", &args(&a))
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    wait_for_rows(&run.path("obs.csv"), k);
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    assert_eq!(run.rows("obs.csv").len(), k);
    server.set_default(Reply::Answer);
    let o = run.label("obs.csv", &args(&a));
    assert!(o.status.success(), "{}", err(&o));
    assert!(err(&o).contains(&format!("{k} resumed")), "{}", err(&o));
    let answered = server.answered_per_image(Wire::OpenAi);
    assert_eq!(answered.len(), 11, "every chosen frame answered");
    assert!(
        answered.values().all(|&n| n == 1),
        "a frame was asked twice: {answered:?}"
    );
    // An uninterrupted run elsewhere (its own cache and server) writes the same file.
    let other = Server::start(Wire::OpenAi, vec![]);
    let mut b = openai(&other);
    b.extend(["--concurrency", "3", "--cache"].map(str::to_string));
    b.push(run.path("other_cache.jsonl").display().to_string());
    let o = run.label("uninterrupted.csv", &args(&b));
    assert!(o.status.success(), "{}", err(&o));
    assert_eq!(other.seen().len(), 11);
    assert_eq!(
        std::fs::read_to_string(run.path("obs.csv")).unwrap(),
        std::fs::read_to_string(run.path("uninterrupted.csv")).unwrap()
    );
}

/// A circular run: radius 10 m about (1, 2), 1 m/s counter-clockwise, poses at 10 Hz,
/// frames at 4 Hz between pose times; labels from a replay.
fn circle_run(dir: &Path) -> (PathBuf, PathBuf, PathBuf) {
    let (r, c) = (10.0f64, [1.0f64, 2.0f64]);
    let pos = |t: f64| [c[0] + r * (t / r).cos(), c[1] + r * (t / r).sin()];
    let yaw = |t: f64| {
        let a = t / r + std::f64::consts::FRAC_PI_2;
        (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
    };
    let mut poses = String::from("t,x,y,yaw\n");
    for k in 0..=800 {
        let t = k as f64 / 10.0;
        let p = pos(t);
        poses += &format!("{t},{},{},{}\n", p[0], p[1], yaw(t));
    }
    let mut frames = String::from("t,image\n");
    let mut replay = String::from("image,label\n");
    std::fs::create_dir_all(dir.join("img")).unwrap();
    for i in 0..316u32 {
        let t = 0.05 + i as f64 * 0.25;
        let name = format!("img/{i}.png");
        frames += &format!("{t},{name}\n");
        replay += &format!(
            "{name},{}\n",
            if i.is_multiple_of(2) { "crowd" } else { "free" }
        );
        image::RgbImage::from_pixel(8, 8, image::Rgb([i as u8, 0, 0]))
            .save(dir.join(&name))
            .unwrap();
    }
    let f = |n: &str, s: String| {
        let p = dir.join(n);
        std::fs::write(&p, s).unwrap();
        p
    };
    (
        f("frames.csv", frames),
        f("poses.csv", poses),
        f("replay.csv", replay),
    )
}

#[test]
fn observations_every_spacing_at_interpolated_poses_shifted_by_the_look_ahead() {
    let dir = tempfile::tempdir().unwrap();
    let (frames, poses, replay) = circle_run(dir.path());
    let (r, c) = (10.0f64, [1.0f64, 2.0f64]);
    for look in [0.0, 2.5] {
        let out = dir.path().join(format!("obs_{look}.csv"));
        let mut cmd = vec!["label", "--vlm", "replay", "--no-cache", "--frames"]
            .into_iter()
            .map(String::from)
            .collect::<Vec<_>>();
        cmd.push(frames.display().to_string());
        cmd.extend(["--poses".into(), poses.display().to_string()]);
        cmd.extend(["--replay".into(), replay.display().to_string()]);
        cmd.extend(["--out".into(), out.display().to_string()]);
        cmd.extend(["--look-ahead".into(), look.to_string()]);
        common::ok(&args(&cmd));
        let obs = amg_engine::formats::observations::read(&out).unwrap();
        // 78.75 m of travel (frames from t = 0.05 to 78.8), a frame every 3 to 3.25 m.
        assert!(
            (25..=27).contains(&obs.len()),
            "look-ahead {look}: {}",
            obs.len()
        );
        let mut last: Option<f64> = None;
        for o in &obs {
            let t = o.t.unwrap();
            if let Some(l) = last {
                let gap = t - l; // metres at 1 m/s
                assert!(
                    (3.0..=3.0 + 0.25 + 1e-9).contains(&gap),
                    "gap {gap} at t = {t}"
                );
            }
            last = Some(t);
            let a = t / r;
            let want_yaw = a + std::f64::consts::FRAC_PI_2;
            let dyaw = (o.yaw.unwrap() - want_yaw + std::f64::consts::PI)
                .rem_euclid(std::f64::consts::TAU)
                - std::f64::consts::PI;
            assert!(
                dyaw.abs() < 1e-9,
                "yaw at t = {t}: {} vs {want_yaw}",
                o.yaw.unwrap()
            );
            let want = [
                c[0] + r * a.cos() + look * want_yaw.cos(),
                c[1] + r * a.sin() + look * want_yaw.sin(),
            ];
            // Linear interpolation between poses 0.1 m apart on a 10 m circle: 1.25e-4 m.
            let d = (o.x - want[0]).hypot(o.y - want[1]);
            assert!(
                d < 2e-4,
                "t = {t}: ({}, {}) is {d} m from {want:?}",
                o.x,
                o.y
            );
        }
        let i: usize = obs[1].image.as_ref().unwrap()[4..]
            .trim_end_matches(".png")
            .parse()
            .unwrap();
        assert_eq!(
            obs[1].label.as_str(),
            if i.is_multiple_of(2) { "crowd" } else { "free" }
        );
    }
}

#[test]
fn bad_input_is_named_and_nothing_answered_is_lost() {
    let run = Run::straight(10.0, |_| false);
    let server = Server::start(Wire::OpenAi, vec![]);
    let base = openai(&server);
    let with = |extra: &[&str]| {
        let mut a = base.clone();
        a.extend(extra.iter().map(|s| s.to_string()));
        a
    };
    // Two frames answered first (a frames CSV of the first 4 s: frames at 0 and 3 m).
    let short: String = std::fs::read_to_string(&run.frames)
        .unwrap()
        .lines()
        .take(21)
        .map(|l| format!("{l}\n"))
        .collect();
    std::fs::write(run.path("short.csv"), short).unwrap();
    let short = run.path("short.csv").display().to_string();
    let o = run.label("obs.csv", &args(&with(&["--frames", &short])));
    assert!(o.status.success(), "{}", err(&o));
    assert_eq!(run.rows("obs.csv").len(), 2);

    // An unreachable endpoint: retried, then a clear stop; the two answers stay.
    let o = run.label(
        "obs.csv",
        &[
            "--vlm",
            "openai",
            "--endpoint",
            "http://127.0.0.1:1/v1",
            "--retries",
            "1",
            "--no-cache",
            "--concurrency",
            "1",
        ],
    );
    assert_eq!(o.status.code(), Some(1));
    let e = err(&o);
    assert!(
        e.contains("127.0.0.1:1")
            && e.contains("gave up after 2 tries")
            && e.contains("frame_030.png"),
        "{e}"
    );
    assert!(!e.contains("panicked"));
    assert_eq!(
        run.rows("obs.csv").len(),
        2,
        "nothing already answered is lost"
    );

    // An unreadable image: that frame fails by name, the others are answered.
    std::fs::write(run.path("img/frame_030.png"), b"not a png").unwrap();
    let o = run.label("obs.csv", &args(&with(&[])));
    assert_eq!(o.status.code(), Some(1));
    let e = err(&o);
    assert!(
        e.contains("frames.csv:32")
            && e.contains("frame_030.png")
            && e.contains("not a readable image"),
        "{e}"
    );
    assert_eq!(run.rows("obs.csv").len(), 3);

    // A missing image, found before anything is sent.
    std::fs::remove_file(run.path("img/frame_030.png")).unwrap();
    let mut before = server.seen().len();
    let o = run.label("obs.csv", &args(&with(&[])));
    assert_eq!(o.status.code(), Some(1));
    assert!(
        err(&o).contains("frames.csv:32") && err(&o).contains("does not exist"),
        "{}",
        err(&o)
    );
    assert_eq!(server.seen().len(), before);
    assert_eq!(run.rows("obs.csv").len(), 3);

    // Frames outside the poses' time range, unsorted or duplicate times.
    for (file, text, want) in [
        (
            "frames.csv",
            "t,image\n0,img/frame_000.png\n11,img/frame_001.png\n",
            "frames.csv:3: frame img/frame_001.png at t = 11 is outside the poses' time range [0, 10]",
        ),
        (
            "frames.csv",
            "t,image\n0,img/frame_000.png\n2,img/frame_001.png\n1,img/frame_002.png\n",
            "frames.csv:4: frame times are not sorted",
        ),
        (
            "poses.csv",
            "t,x,y,yaw\n0,0,0,0\n1,1,0,0\n1,2,0,0\n",
            "poses.csv:4: duplicate pose time 1",
        ),
        (
            "poses.csv",
            "t,x,y,yaw\n0,0,0,0\n1,one,0,0\n",
            "poses.csv:3: `x` is not a number",
        ),
    ] {
        let sub = tempfile::tempdir_in(run.dir.path()).unwrap();
        let (mut f, mut p) = (run.frames.clone(), run.poses.clone());
        let target = sub.path().join(file);
        std::fs::write(&target, text).unwrap();
        if file == "frames.csv" {
            std::fs::create_dir_all(sub.path().join("img")).unwrap();
            for i in 0..3 {
                std::fs::copy(
                    run.path("img/frame_000.png"),
                    sub.path().join(format!("img/frame_{i:03}.png")),
                )
                .unwrap();
            }
            f = target;
        } else {
            p = target;
        }
        let (f, p) = (f.display().to_string(), p.display().to_string());
        let o = run.label("obs.csv", &args(&with(&["--frames", &f, "--poses", &p])));
        assert_eq!(o.status.code(), Some(1), "{want}");
        assert!(err(&o).contains(want), "wanted {want:?} in {}", err(&o));
        assert_eq!(run.rows("obs.csv").len(), 3);
        assert_eq!(
            server.seen().len(),
            before,
            "bad input sent a request: {want}"
        );
        if want.contains("outside") {
            // --outside warn leaves the frame out instead, saying so.
            let o = run.label(
                "kept.csv",
                &args(&with(&["--frames", &f, "--poses", &p, "--outside", "warn"])),
            );
            assert!(o.status.success(), "{}", err(&o));
            assert!(
                err(&o).contains("1 frame(s) outside the poses' time range [0, 10] left out"),
                "{}",
                err(&o)
            );
            assert_eq!(run.rows("kept.csv").len(), 1);
            before = server.seen().len();
        }
    }
}

#[test]
fn a_folder_of_timestamped_images_is_a_run() {
    let dir = tempfile::tempdir().unwrap();
    let imgs = dir.path().join("cam");
    std::fs::create_dir_all(&imgs).unwrap();
    let mut replay = String::from("image,label,raw\n");
    // 2 Hz for 20 s at 1 m/s from t = 100: one frame every 0.5 m, listed out of order.
    for i in (0..=40u32).rev() {
        let name = format!("cam_{}.png", 100.0 + f64::from(i) * 0.5);
        image::RgbImage::from_pixel(4, 4, image::Rgb([i as u8, 0, 0]))
            .save(imgs.join(&name))
            .unwrap();
        replay += &format!(
            "{name},{},answer {i}\n",
            if i < 20 { "free" } else { "crowd" }
        );
    }
    std::fs::write(imgs.join("notes.txt"), "not an image").unwrap();
    let poses = dir.path().join("poses.csv");
    let mut p = String::from("t,x,y,yaw\n");
    for k in 0..=20 {
        p += &format!("{},{k},0,0\n", 100 + k);
    }
    std::fs::write(&poses, p).unwrap();
    std::fs::write(dir.path().join("replay.csv"), replay).unwrap();
    let out = dir.path().join("obs.csv");
    let s = |p: &Path| p.display().to_string();
    let run = |frames: &Path| {
        common::amg(&[
            "label",
            "--vlm",
            "replay",
            "--no-cache",
            "--look-ahead",
            "0",
            "--frames",
            &s(frames),
            "--poses",
            &s(&poses),
            "--replay",
            &s(&dir.path().join("replay.csv")),
            "--out",
            &s(&out),
        ])
    };
    let o = run(&imgs);
    assert!(o.status.success(), "{}", common::stderr(&o));
    let obs = amg_engine::formats::observations::read(&out).unwrap();
    let names: Vec<&str> = obs.iter().map(|o| o.image.as_deref().unwrap()).collect();
    assert_eq!(
        names,
        [
            "cam_100.png",
            "cam_103.png",
            "cam_106.png",
            "cam_109.png",
            "cam_112.png",
            "cam_115.png",
            "cam_118.png"
        ]
    );
    assert_eq!(
        obs.iter().map(|o| o.x).collect::<Vec<_>>(),
        [0.0, 3.0, 6.0, 9.0, 12.0, 15.0, 18.0]
    );
    assert_eq!(obs[4].raw.as_deref(), Some("answer 24"));
    assert_eq!(obs[4].label.as_str(), "crowd");
    // An image whose name carries no time is named.
    image::RgbImage::new(4, 4)
        .save(imgs.join("cover.png"))
        .unwrap();
    let o = run(&imgs);
    assert_eq!(o.status.code(), Some(1));
    let e = common::stderr(&o);
    assert!(e.contains("cover.png") && e.contains("no timestamp"), "{e}");
}

#[test]
fn a_bad_replay_file_is_named() {
    let run = Run::straight(4.0, |_| false);
    for (text, want) in [
        (
            "image,answer\nimg/frame_000.png,crowd\n",
            "replay.csv:1: the header has no `label` column",
        ),
        ("label\ncrowd\n", "needs an `image` or a `t` column"),
        (
            "image,label\nimg/frame_000.png,crowd\nimg/frame_015.png,busy\n",
            "replay.csv:3: label \"busy\" is not crowd, free, 1, 0 or unknown",
        ),
    ] {
        std::fs::write(run.path("replay.csv"), text).unwrap();
        let replay = run.path("replay.csv").display().to_string();
        let o = run.label("obs.csv", &["--vlm", "replay", "--replay", &replay]);
        assert_eq!(o.status.code(), Some(1), "{want}");
        assert!(err(&o).contains(want), "wanted {want:?} in {}", err(&o));
        assert!(!err(&o).contains("panicked"));
    }
    // A replay without a frame's label fails that frame by name; the others are written.
    std::fs::write(
        run.path("replay.csv"),
        "image,label\nimg/frame_000.png,crowd\n",
    )
    .unwrap();
    let replay = run.path("replay.csv").display().to_string();
    let o = run.label("obs.csv", &["--vlm", "replay", "--replay", &replay]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        err(&o).contains("the replay has no label for img/frame_015.png"),
        "{}",
        err(&o)
    );
    assert_eq!(run.rows("obs.csv").len(), 1);
}
