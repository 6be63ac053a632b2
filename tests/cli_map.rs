//! `amg map` end to end: the files it writes, and every bad input it must refuse with a
//! clear message and a non-zero exit (never a panic).

#![allow(clippy::unwrap_used)] // a test that cannot unwrap has failed

mod common;

use amg_engine::GridSpec;
use amg_engine::formats::npy;
use amg_engine::gp::{GpHyper, GpModel, PredictMode, TrainingSet};
use common::{amg, fails_with, stderr};
use std::path::{Path, PathBuf};
use std::process::Command;

/// A 40×30 map of 0.5 m cells with a wall, as map_server YAML + PGM, in `dir`.
fn write_map(dir: &Path) -> PathBuf {
    let (w, h) = (40u32, 30u32);
    let img = image::GrayImage::from_fn(w, h, |x, y| {
        image::Luma([if x == 20 && y < 20 { 0 } else { 254 }])
    });
    img.save(dir.join("map.pgm")).unwrap();
    let yaml = dir.join("map.yaml");
    std::fs::write(&yaml, "image: map.pgm\nresolution: 0.5\norigin: [-5.0, 2.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.25\n").unwrap();
    yaml
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// Six answers, 3 s apart.
const OBS: &str =
    "x,y,label,t\n0,5,crowd,0\n1.5,6,crowd,3\n3,8,free,6\n8,12,free,9\n10,15,0,12\n-2,14,1,15\n";

/// The points and targets of [`OBS`].
fn obs_points_and_targets() -> (Vec<[f64; 2]>, Vec<f64>) {
    let pts = vec![
        [0.0, 5.0],
        [1.5, 6.0],
        [3.0, 8.0],
        [8.0, 12.0],
        [10.0, 15.0],
        [-2.0, 14.0],
    ];
    (pts, vec![1.0, 1.0, 0.0, 0.0, 0.0, 1.0])
}

#[test]
fn map_writes_every_file_and_matches_the_engine() {
    let dir = tempfile::tempdir().unwrap();
    let map = write_map(dir.path());
    let obs = write(dir.path(), "obs.csv", OBS);
    let out = dir.path().join("out/crowd");
    let o = amg(&[
        "map",
        "--map",
        map.to_str().unwrap(),
        "--observations",
        obs.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--time-kernel",
        "static",
        "--json",
        "-q",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let summary: serde_json::Value = serde_json::from_slice(&o.stdout).expect("--json prints JSON");
    assert_eq!(summary["cells"], 1200);
    assert_eq!(summary["observations_used"], 6);
    assert_eq!(summary["hyper"]["length_scale"], 3.0);
    for key in ["fit_ms", "predict_ms", "log_marginal_likelihood"] {
        assert!(summary[key].is_f64(), "{key} in {summary}");
    }
    for suffix in ["_mean.npy", "_var.npy", ".yaml", ".pgm", ".png"] {
        let mut p = out.clone().into_os_string();
        p.push(suffix);
        assert!(Path::new(&p).is_file(), "{p:?} written");
    }
    let (h, w, mean) = npy::read(&dir.path().join("out/crowd_mean.npy")).unwrap();
    let (_, _, var) = npy::read(&dir.path().join("out/crowd_var.npy")).unwrap();
    assert_eq!((h, w), (30, 40));
    // The same layer computed in-process, exactly.
    let (pts, y) = obs_points_and_targets();
    let model = GpModel::fit(&TrainingSet::new(pts, y).unwrap(), GpHyper::default()).unwrap();
    let grid = GridSpec::new(40, 30, 0.5, [-5.0, 2.0]).unwrap();
    let layer = model
        .predict_grid(&grid, PredictMode::default(), None)
        .unwrap();
    assert_eq!(mean, layer.mean);
    assert_eq!(var, layer.variance);
    // Row 0 is the top: the crowd at (0, 5) is near the bottom rows, column 10.
    let (r, c) = grid.world_to_cell(0.0, 5.0).unwrap();
    assert_eq!((r, c), (23, 10));
    assert!(mean[r * w + c] > 0.5);
    let img = image::open(dir.path().join("out/crowd.png")).unwrap();
    assert!(img.width() > 2 * 40 && img.height() > 30);
}

#[test]
fn fit_hyper_flag_reports_the_fitted_values() {
    let dir = tempfile::tempdir().unwrap();
    let map = write_map(dir.path());
    let obs = write(dir.path(), "obs.csv", OBS);
    let out = dir.path().join("f");
    let o = amg(&[
        "map",
        "--map",
        map.to_str().unwrap(),
        "--observations",
        obs.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--fit-hyper",
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let s: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(s["fitted"], true);
    assert_ne!(s["hyper"]["length_scale"], 3.0);
    assert!(s["lml_evaluations"].as_u64().unwrap() > 5);
}

#[test]
fn bad_inputs_fail_clearly() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let map = write_map(d);
    let obs = write(d, "obs.csv", OBS);
    let out = d.join("o").to_str().unwrap().to_string();
    let m = map.to_str().unwrap();
    let ob = obs.to_str().unwrap();
    let run = |map: &str, obs: &str, extra: &[&str], fragments: &[&str]| {
        let mut args = vec!["map", "--map", map, "--observations", obs, "--out", &out];
        args.extend_from_slice(extra);
        fails_with(&args, fragments);
    };

    // A missing file, and one that cannot be read (a folder).
    run("nope.yaml", ob, &[], &["nope.yaml", "No such file"]);
    run(m, "missing.csv", &[], &["missing.csv", "No such file"]);
    run(
        m,
        d.to_str().unwrap(),
        &[],
        &[&format!("{}: Is a directory", d.display())],
    );

    // YAML: a missing field, a bad value, a non-zero yaw, an unknown format.
    let y = write(
        d,
        "nores.yaml",
        "image: map.pgm\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.25\n",
    );
    run(
        y.to_str().unwrap(),
        ob,
        &[],
        &["nores.yaml", "missing field `resolution`"],
    );
    let y = write(
        d,
        "badres.yaml",
        "image: map.pgm\nresolution: fine\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.25\n",
    );
    run(
        y.to_str().unwrap(),
        ob,
        &[],
        &["badres.yaml:2", "`resolution`"],
    );
    let y = write(
        d,
        "yaw.yaml",
        "image: map.pgm\nresolution: 0.5\norigin: [0, 0, 0.3]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.25\n",
    );
    run(y.to_str().unwrap(), ob, &[], &["yaw.yaml:3", "yaw"]);
    let y = write(d, "broken.yaml", "image: [unclosed\n");
    run(
        y.to_str().unwrap(),
        ob,
        &[],
        &["broken.yaml", "not valid YAML"],
    );
    let y = write(
        d,
        "noimg.yaml",
        "image: gone.pgm\nresolution: 0.5\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.25\n",
    );
    run(y.to_str().unwrap(), ob, &[], &["gone.pgm", "No such file"]);
    run(ob, ob, &[], &["unknown map format"]);

    // PGM: a bad header, truncated data, and a header larger than memory allows.
    let pgm_yaml = |name: &str, bytes: &[u8]| {
        std::fs::write(d.join(format!("{name}.pgm")), bytes).unwrap();
        write(
            d,
            &format!("{name}.yaml"),
            &format!(
                "image: {name}.pgm\nresolution: 0.5\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.25\n"
            ),
        )
    };
    let y = pgm_yaml("badhdr", b"P5\n40 abc\n255\n");
    run(
        y.to_str().unwrap(),
        ob,
        &[],
        &["badhdr.pgm", "cannot decode"],
    );
    let mut trunc = b"P5\n40 30\n255\n".to_vec();
    trunc.extend(std::iter::repeat_n(200u8, 500));
    let y = pgm_yaml("trunc", &trunc);
    run(
        y.to_str().unwrap(),
        ob,
        &[],
        &["trunc.pgm", "truncated", "40×30"],
    );
    // A header that fits in memory but not in the file: refused before the decoder
    // allocates its 900 MB.
    let y = pgm_yaml("short", b"P5\n30000 30000\n255\n1234");
    run(
        y.to_str().unwrap(),
        ob,
        &[],
        &[
            "short.pgm",
            "truncated",
            "30000×30000",
            "the file has 23 bytes",
        ],
    );
    let y = pgm_yaml("huge", b"P5\n300000 300000\n255\n");
    run(
        y.to_str().unwrap(),
        ob,
        &[],
        &["huge.pgm", "MiB", "more than"],
    );

    // Observations: a non-number, NaN, a bad label, a missing column, too few fields; an
    // empty set (no rows, only unknown rows, every row outside); several layers without
    // --layer. Each: (file, content, extra flags, what the message must say).
    let csv_cases: [(&str, &str, &[&str], &[&str]); 11] = [
        (
            "nan.csv",
            "x,y,label\n1,5,crowd\n2,NaN,free\n",
            &[],
            &["nan.csv:3", "y is `NaN`, not a finite number"],
        ),
        (
            "word.csv",
            "x,y,label\n1,5,crowd\n1,6,free\nabc,5,free\n",
            &[],
            &["word.csv:4", "x is `abc`, not a number"],
        ),
        (
            "label.csv",
            "x,y,label\n1,5,maybe\n",
            &[],
            &["label.csv:2", "label is `maybe`"],
        ),
        (
            "cols.csv",
            "x,label\n1,crowd\n",
            &[],
            &["cols.csv:1", "no `y` column"],
        ),
        (
            "short.csv",
            "x,y,label\n1,5,crowd\n1,5\n",
            &[],
            &["short.csv:3", "2 fields, the header has 3"],
        ),
        (
            "weight.csv",
            "x,y,label,weight\n1,5,crowd,-2\n",
            &[],
            &["weight.csv:2", "weight is -2"],
        ),
        (
            "empty.csv",
            "x,y,label\n",
            &[],
            &["empty.csv", "no crowd/free observation"],
        ),
        ("unk.csv", "x,y,label\n1,5,unknown\n", &[], &["1 unknown"]),
        (
            "far.csv",
            "x,y,label\n100,5,crowd\n",
            &[],
            &["1 outside the map"],
        ),
        (
            "layers.csv",
            "x,y,label,layer\n1,5,crowd,a\n2,6,free,b\n",
            &[],
            &["several layers (a, b)", "--layer"],
        ),
        (
            "layers2.csv",
            "x,y,label,layer\n1,5,crowd,a\n2,6,free,b\n",
            &["--layer", "c"],
            &["layer c"],
        ),
    ];
    for (name, text, extra, fragments) in csv_cases {
        let o = write(d, name, text);
        run(m, o.to_str().unwrap(), extra, fragments);
    }

    // Hyperparameters out of range, and an unusable tolerance.
    run(
        m,
        ob,
        &["--length-scale", "-1"],
        &["length scale must be a positive number"],
    );
    run(m, ob, &["--noise-var", "nan"], &["noise variance"]);
    run(
        m,
        ob,
        &["--tolerance", "0"],
        &["tolerance must be a positive number"],
    );
}

#[test]
fn outside_observations_warn_or_fail_as_asked() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let map = write_map(d);
    let obs = write(d, "obs.csv", &format!("{OBS}100,5,crowd,18\n"));
    let out = d.join("o");
    let args = [
        "map",
        "--map",
        map.to_str().unwrap(),
        "--observations",
        obs.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--json",
    ];
    let o = amg(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("obs.csv:8: observation (100, 5) lies outside the map"),
        "{}",
        stderr(&o)
    );
    let s: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(
        (
            s["observations_used"].as_u64(),
            s["observations_outside"].as_u64()
        ),
        (Some(6), Some(1))
    );
    let mut strict = args.to_vec();
    strict.extend(["--outside", "error"]);
    fails_with(&strict, &["obs.csv:8", "outside the map"]);
}

/// `amg map` of `map` and `obs` into `out` with `mib` MiB of memory said to be available.
fn map_within(mib: &str, map: &Path, obs: &Path, out: &Path) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_amg"))
        .env("AMG_MEMORY_LIMIT_MIB", mib)
        .args([
            "map",
            "--map",
            map.to_str().unwrap(),
            "--observations",
            obs.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap()
}

#[test]
fn memory_limit_is_checked_before_allocating() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let map = write_map(d);
    let obs = write(d, "obs.csv", OBS);
    let o = map_within("0", &map, &obs, &d.join("o"));
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("more than the 0 MiB available"),
        "{}",
        stderr(&o)
    );
    // A map the machine holds, with more answers than it can fit: the refusal says that the
    // answers are the cause (not the grid's resolution).
    let many: String = std::iter::once("x,y,label,t\n".to_string())
        .chain((0..400).map(|k| {
            format!(
                "{},{},{},{k}\n",
                -4.0 + 0.9 * (k % 20) as f64,
                3.0 + 0.65 * (k / 20) as f64,
                if k % 3 == 0 { "crowd" } else { "free" }
            )
        }))
        .collect();
    let many = write(d, "many.csv", &many);
    let o = map_within("1", &map, &many, &d.join("many"));
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    for part in ["of 400 answers", "use fewer answers"] {
        assert!(stderr(&o).contains(part), "{}", stderr(&o));
    }
}

/// The default time kernel (Gaussian, ℓt 240 s) at the newest answer's time and at
/// `--at`, against the engine in-process; answers too old for the time window are left
/// out; an answer without `t` is an error naming its line.
#[test]
fn map_in_space_time_matches_the_engine_and_needs_times() {
    use amg_engine::gp::RETIRE_WEIGHT;
    use amg_engine::kernel::TimeKernel;
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let map = write_map(d);
    // The six answers, and one 2 h older that the window leaves out at T = 15 s.
    let obs = write(d, "obs.csv", &format!("{OBS}4,9,crowd,-7200\n"));
    let out = d.join("st");
    let run = |extra: &[&str]| {
        let mut args = vec![
            "map",
            "--map",
            map.to_str().unwrap(),
            "--observations",
            obs.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--json",
        ];
        args.extend_from_slice(extra);
        let o = amg(&args);
        assert!(o.status.success(), "{}", stderr(&o));
        let s: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        let (_, _, mean) = npy::read(&d.join("st_mean.npy")).unwrap();
        let (_, _, var) = npy::read(&d.join("st_var.npy")).unwrap();
        (s, mean, var)
    };
    let (pts, y) = obs_points_and_targets();
    let times: Vec<f64> = (0..6).map(|i| 3.0 * i as f64).collect();
    let data = TrainingSet::with_times(pts, y, vec![1.0; 6], times).unwrap();
    let hyper = GpHyper {
        time_kernel: TimeKernel::Gaussian,
        time_scale: amg_engine::gp::DEFAULT_TIME_SCALE,
        ..GpHyper::default()
    };
    assert!(hyper.time_factor(7215.0) < RETIRE_WEIGHT);
    let grid = GridSpec::new(40, 30, 0.5, [-5.0, 2.0]).unwrap();
    for (at, extra) in [(15.0, vec![]), (200.0, vec!["--at", "200"])] {
        let (s, mean, var) = run(&extra);
        assert_eq!(s["hyper"]["time_kernel"], "gaussian");
        assert_eq!(s["at"], at);
        assert_eq!(s["observations_used"], 6);
        assert_eq!(s["observations_retired"], 1);
        let mut model = GpModel::fit(&data, hyper).unwrap();
        model.set_at(at).unwrap();
        let layer = model
            .predict_grid(&grid, PredictMode::default(), None)
            .unwrap();
        assert_eq!(mean, layer.mean, "at {at}");
        assert_eq!(var, layer.variance, "at {at}");
    }
    // 200 s later the crowd at (0, 5) has faded: exp(−(200−0)²/2·480²) = 0.92 of its weight.
    let (_, m15, _) = run(&[]);
    let (_, m200, _) = run(&["--at", "200"]);
    let (r, c) = grid.world_to_cell(0.0, 5.0).unwrap();
    assert!(m200[r * 40 + c] < m15[r * 40 + c]);
    // The layer's YAML records the time.
    let yaml = std::fs::read_to_string(d.join("st.yaml")).unwrap();
    assert!(yaml.contains("at: 200"), "{yaml}");

    // Some answers with t and one without: an error naming the file and both lines, and
    // the ways out; under a time kernel asked for, the kernel that needs the time.
    let untimed = write(d, "untimed.csv", "x,y,label,t\n0,5,crowd,0\n1,5,free,\n");
    let base = [
        "map",
        "--map",
        map.to_str().unwrap(),
        "--observations",
        untimed.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    fails_with(
        &base,
        &[
            "untimed.csv",
            "line 3 has no time t but the one on line 2 has one",
            "--time-kernel static",
        ],
    );
    let mut gauss = base.to_vec();
    gauss.extend(["--time-kernel", "gaussian"]);
    fails_with(
        &gauss,
        &[
            "untimed.csv",
            "line 3 has no time t",
            "gaussian",
            "--time-kernel static",
        ],
    );
    let mut exp = base.to_vec();
    exp.extend(["--time-kernel", "exponential"]);
    fails_with(&exp, &["line 3 has no time t", "exponential"]);
    let mut stat = base.to_vec();
    stat.extend(["--time-kernel", "static"]);
    assert!(amg(&stat).status.success());
    let mut bad = base.to_vec();
    bad.extend(["--time-kernel", "linear"]);
    let o = amg(&bad);
    assert_eq!(o.status.code(), Some(2), "a usage error");
    assert!(
        stderr(&o).contains("time kernel `linear` is not one of static, gaussian, exponential"),
        "{}",
        stderr(&o)
    );
    let mut bad = base.to_vec();
    bad.extend(["--time-kernel", "gaussian", "--time-scale", "0"]);
    fails_with(&bad, &["time scale must be a positive number"]);
}

/// `--gp-method local` against `--gp-method dense` on ~1,700 answers (nine passes along
/// the streets of a 90 m yard, jittered, and lone answers between them): both layers read
/// back by NumPy, the local one within the bounds its YAML and `--json` report.
#[test]
fn the_local_method_is_within_its_reported_bounds_of_the_dense_one() {
    let Some(python) = common::oracle_python() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // 90 m × 90 m of free 0.25 m cells.
    let img = image::GrayImage::from_pixel(360, 360, image::Luma([254]));
    img.save(d.join("yard.pgm")).unwrap();
    std::fs::write(
        d.join("yard.yaml"),
        "image: yard.pgm\nresolution: 0.25\norigin: [0.0, 0.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.25\n",
    )
    .unwrap();
    let mut r = common::xorshift(11);
    let mut u = move || (r() >> 11) as f64 / (1u64 << 53) as f64;
    let mut csv = String::from("x,y,label\n");
    let mut n = 0;
    for _ in 0..9 {
        for street in [15.0, 45.0, 75.0] {
            let mut t = 3.0 * u();
            while t < 90.0 {
                for (x, y) in [(t, street), (street, t)] {
                    let label = if u() < 0.3 { "crowd" } else { "free" };
                    csv += &format!("{:.3},{:.3},{label}\n", x + u() - 0.5, y + u() - 0.5);
                    n += 1;
                }
                t += 3.0;
            }
        }
    }
    for _ in 0..60 {
        csv += &format!("{:.3},{:.3},free\n", 90.0 * u(), 90.0 * u());
        n += 1;
    }
    std::fs::write(d.join("obs.csv"), csv).unwrap();
    let run = |method: &str| -> serde_json::Value {
        let out = d.join(method).join("crowd");
        let o = common::ok(&[
            "map",
            "--map",
            d.join("yard.yaml").to_str().unwrap(),
            "--observations",
            d.join("obs.csv").to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--time-kernel",
            "static",
            "--gp-method",
            method,
            "--json",
            "-q",
        ]);
        serde_json::from_slice(&o.stdout).expect("--json prints JSON")
    };
    let dense = run("dense");
    let local = run("local");
    // A jittered answer may fall off the map's edge (a warning, left out).
    let used = dense["observations_used"].as_u64().unwrap();
    assert!(
        used + 10 >= n as u64 && local["observations_used"] == used,
        "{used} of {n}"
    );
    assert_eq!(dense["method"], "dense");
    assert_eq!(local["method"], "local");
    assert!(dense["bounds"].is_null());
    let bounds: Vec<f64> = local["bounds"]
        .as_array()
        .expect("a local layer reports its bounds")
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert!(bounds[0] <= 1e-6 && bounds[1] <= 1e-6, "bounds {bounds:?}");
    let yaml = std::fs::read_to_string(d.join("local/crowd.yaml")).unwrap();
    assert!(
        yaml.contains("method: local") && yaml.contains("bounds:"),
        "{yaml}"
    );
    // The files are f32, their rounding added to the bounds the YAML states.
    let stored = amg_engine::formats::layer::read(&d.join("local/crowd.yaml")).unwrap();
    assert_eq!(stored.info.storage.as_deref(), Some("float32"), "{yaml}");
    let stated = stored.info.bounds.expect("the YAML states the bounds");
    assert!(
        (0..2).all(|k| stated[k] >= bounds[k] && stated[k] <= bounds[k] + 1e-7),
        "stated {stated:?} against reported {bounds:?}"
    );
    let bounds = stated.to_vec();
    let script = format!(
        "import numpy as np\n\
         a = {{k: np.load('{d}/dense/crowd_' + k + '.npy') for k in ('mean', 'var')}}\n\
         b = {{k: np.load('{d}/local/crowd_' + k + '.npy') for k in ('mean', 'var')}}\n\
         assert a['mean'].shape == (360, 360) and a['var'].dtype == np.float64\n\
         assert b['mean'].dtype == np.float32 and b['var'].dtype == np.float32\n\
         print(np.abs(a['mean'] - b['mean']).max(), np.abs(a['var'] - b['var']).max(), a['var'].min())\n",
        d = d.display()
    );
    let o = Command::new(&python)
        .args(["-c", &script])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let printed = String::from_utf8(o.stdout).unwrap();
    let v: Vec<f64> = printed
        .split_whitespace()
        .map(|x| x.parse().unwrap())
        .collect();
    println!(
        "{used} answers: |Δμ| {:.2e} (bound {:.2e}), |Δσ²| {:.2e} (bound {:.2e}); local fit {} ms + predict {} ms, dense {} + {} ms",
        v[0],
        bounds[0],
        v[1],
        bounds[1],
        local["fit_ms"],
        local["predict_ms"],
        dense["fit_ms"],
        dense["predict_ms"]
    );
    // The dense layer is itself within τ = 1e-6 of the exact GP (in μ and σ, so 1e-6 in σ²).
    assert!(
        v[0] <= bounds[0] + 1e-6,
        "|Δμ| {} above {}",
        v[0],
        bounds[0]
    );
    assert!(
        v[1] <= bounds[1] + 1e-6,
        "|Δσ²| {} above {}",
        v[1],
        bounds[1]
    );
    assert!(
        v[2] < 0.1,
        "the answers lower the variance somewhere: {}",
        v[2]
    );
}

/// The paper's inputs, an observations file without a `t` column, under the defaults: a
/// static layer (said on stderr, recorded in the layer's YAML) equal to `--time-kernel
/// static`'s, cell for cell; `--time-kernel gaussian` asked for still needs the times.
#[test]
fn map_without_times_makes_a_static_layer_with_no_flag() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let map = write_map(d);
    let obs = write(
        d,
        "paper.csv",
        "x,y,label\n0,5,crowd\n1.5,6,crowd\n3,8,free\n8,12,free\n10,15,0\n-2,14,1\n",
    );
    let run = |out: &str, extra: &[&str]| {
        let prefix = d.join(out);
        let mut args = vec![
            "map",
            "--map",
            map.to_str().unwrap(),
            "--observations",
            obs.to_str().unwrap(),
            "--out",
            prefix.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        let o = amg(&args);
        (o, prefix)
    };
    let (o, default) = run("default", &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("no answer in") && stderr(&o).contains("the crowd layer is static"),
        "{}",
        stderr(&o)
    );
    let yaml = std::fs::read_to_string(default.with_extension("yaml")).unwrap();
    assert!(yaml.contains("time_kernel: static"), "{yaml}");
    assert!(
        !yaml.contains("\n  at: "),
        "a static layer has no time: {yaml}"
    );
    let (o, stat) = run("static", &["--time-kernel", "static"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let read = |p: &Path| amg_engine::formats::layer::read(&p.with_extension("yaml")).unwrap();
    let (a, b) = (read(&default), read(&stat));
    assert_eq!(a.mean, b.mean);
    assert_eq!(a.variance, b.variance);
    assert!(
        a.mean.iter().any(|&m| m > 0.5),
        "the crowd answers lift the mean"
    );
    let (o, _) = run("gauss", &["--time-kernel", "gaussian"]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("line 2 has no time t"),
        "{}",
        stderr(&o)
    );
}
