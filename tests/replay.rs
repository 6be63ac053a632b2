//! The crowd replay (`amg_replay`) on the ETH/UCY recordings in `../shared/data`:
//! the scenes' obstacles against what `SOURCES.md` states of them, the exposure recounted
//! by NumPy from the raw tracks file, and the short replay CI runs (one scene, three
//! pairs) with its drives checked and its pictures opened by Pillow.

mod common;

use amg_engine::formats::OCCUPIED;
use amg_replay::{self as replay, Drive, Prepared, Protocol, Scene, picture, scene::SCENES};
use std::io::Write as _;
use std::path::Path;
use std::process::Command;

/// The share of pedestrian positions on occupied cells, per scene.
fn on_obstacles(scene: &Scene) -> f64 {
    let spec = scene.spec();
    let (mut on, mut all) = (0usize, 0usize);
    for f in &scene.tracks.frames {
        for (_, p) in &f.people {
            all += 1;
            if let Some((r, c)) = spec.world_to_cell(p[0], p[1])
                && scene.occupancy.get(r, c) == OCCUPIED
            {
                on += 1;
            }
        }
    }
    on as f64 / all as f64
}

#[test]
fn scene_obstacles_agree_with_what_sources_states() {
    let Some(dir) = common::shared_data("crowds") else {
        return;
    };
    // SOURCES.md: the trajectories lie 0% on the ETH and hotel obstacles (pixel masks),
    // 0.9% of zara01's points on its obstacle polygons, 0.3% of univ's; zara02 reuses
    // zara01's drawing with other parked cars, and states no figure. Cells of 0.1 m round
    // a mask pixel's 4 cm up to a cell, so a position within a cell of a wall may count.
    let stated: [(&str, Option<(f64, f64)>); 5] = [
        ("eth", Some((0.0, 0.005))),
        ("hotel", Some((0.0, 0.005))),
        ("zara01", Some((0.004, 0.015))),
        ("zara02", None),
        ("univ", Some((0.0, 0.008))),
    ];
    for (name, bounds) in stated {
        let scene = Scene::load(&dir, name, 0.1).expect("scene loads");
        let (raw, drawing) = replay::scene::read_obstacles(
            &dir.join("scene").join(name).join("obstacles_world.txt"),
            *scene.spec(),
        )
        .expect("obstacles");
        let masks = matches!(name, "eth" | "hotel");
        assert_eq!(
            drawing == replay::scene::Drawing::Points,
            masks,
            "{name}: {drawing:?}"
        );
        let drawn = Scene {
            occupancy: raw,
            ..scene.clone()
        };
        let (share, after) = (on_obstacles(&drawn), on_obstacles(&scene));
        let occupied = |s: &Scene| {
            s.occupancy
                .data()
                .iter()
                .filter(|v| **v == OCCUPIED)
                .count()
        };
        println!(
            "{name}: {:.2}% of positions on the obstacles as drawn; {} of {} occupied cells cleared",
            100.0 * share,
            scene.cleared,
            occupied(&drawn)
        );
        if let Some((lo, hi)) = bounds {
            assert!(
                share >= lo && share <= hi,
                "{name}: {share} of positions on obstacles, SOURCES.md implies {lo}..{hi}"
            );
        }
        // Clearing the walked ground leaves the bulk of the drawing (walls, buildings).
        assert!(
            scene.cleared * 4 < occupied(&drawn),
            "{name}: {} of {} occupied cells cleared",
            scene.cleared,
            occupied(&drawn)
        );
        if matches!(name, "eth" | "hotel") {
            assert_eq!(
                scene.cleared, 0,
                "{name}: the authors' mask is kept as drawn"
            );
        } else {
            assert_eq!(after, 0.0, "{name}: a position still on an obstacle");
        }
        assert_eq!(occupied(&drawn) - scene.cleared, occupied(&scene));
        assert!(
            occupied(&scene) > 100,
            "{name}: only {} occupied cells",
            occupied(&scene)
        );
        // The grid covers every position, with the margin.
        let [x0, x1, y0, y1] = scene.tracks.extent();
        let [gx0, gx1, gy0, gy1] = scene.spec().extent();
        assert!(gx0 <= x0 - 0.99 && gx1 >= x1 + 0.99 && gy0 <= y0 - 0.99 && gy1 >= y1 + 0.99);
    }
    assert_eq!(SCENES.len(), 5);
}

/// Writes the drives' samples as `drive,t,x,y`.
fn write_samples(path: &Path, drives: &[&Drive]) {
    let mut f = std::fs::File::create(path).expect("create samples");
    writeln!(f, "drive,t,x,y").expect("write");
    for (k, d) in drives.iter().enumerate() {
        for (t, p) in &d.samples {
            writeln!(f, "{k},{t:.17e},{:.17e},{:.17e}", p[0], p[1]).expect("write");
        }
    }
}

/// The short replay CI runs: zara01, three pairs, the shortest route, the paper's
/// setting, amg's defaults and the oracle.
#[test]
fn short_replay_drives_reach_their_goals_and_numpy_recounts_the_exposure() {
    let Some(dir) = common::shared_data("crowds") else {
        return;
    };
    let Some(python) = common::oracle_python() else {
        return;
    };
    let protocol = Protocol::short();
    let scene = Scene::load(&dir, "zara01", protocol.resolution).expect("scene");
    let prep = Prepared::new(scene, &protocol).expect("prepared");
    assert_eq!(prep.pairs.len(), 3);
    let end = prep.scene.tracks.duration();
    assert!(!prep.survey.is_empty());
    assert!(prep.survey.iter().all(|s| s.t < prep.eval_start));
    let scenes = [prep];
    let prep = &scenes[0];
    let variants = [
        replay::shortest(),
        replay::paper(),
        replay::DEFAULTS.variant("amg defaults"),
        replay::oracle(),
    ];
    let mut outcomes = Vec::new();
    for v in &variants {
        outcomes.push(
            replay::run_variant(&scenes, &protocol, v, Some(&[0]), &|| {}).expect("variant runs"),
        );
    }
    let geometric = amg_engine::session::Session::new(
        &prep.scene.occupancy,
        amg_engine::session::SessionParams::default(),
        Box::new(amg_engine::backend::CpuBackend),
    )
    .expect("session");
    let costs = geometric.geometric();
    let spec = *prep.scene.spec();
    for o in &outcomes {
        for (k, d) in o.drives[0].iter().enumerate() {
            let pair = prep.pairs[k];
            assert!(pair.depart >= prep.eval_start && pair.depart + protocol.tail <= end);
            let (first, last) = (d.samples[0], *d.samples.last().expect("samples"));
            assert_eq!(first, (pair.depart, pair.start));
            let miss = (last.1[0] - pair.goal[0]).hypot(last.1[1] - pair.goal[1]);
            assert!(
                miss <= 1e-9,
                "{}: pair {k} ends {miss} m from its goal",
                o.variant.name
            );
            let straight = (pair.goal[0] - pair.start[0]).hypot(pair.goal[1] - pair.start[1]);
            assert!(d.length >= straight - 1e-9);
            // Time follows the distance driven at the robot's speed.
            let dt = last.0 - first.0;
            assert!((dt * protocol.speed - d.length).abs() < 1e-6);
            // No sample on an obstacle or within the robot's inscribed radius of one.
            for (_, p) in &d.samples {
                let (r, c) = spec.world_to_cell(p[0], p[1]).expect("on the map");
                assert!(
                    costs.get(r, c) <= amg_engine::costmap::MAX_NON_OBSTACLE,
                    "{}: pair {k} drives through cell ({r}, {c}) of cost {}",
                    o.variant.name,
                    costs.get(r, c)
                );
            }
        }
    }
    // The defaults answer every 3 m and replan; the paper's setting plans once.
    let (paper, defaults) = (&outcomes[1], &outcomes[2]);
    assert!(
        paper.drives[0]
            .iter()
            .all(|d| d.replans == 0 && d.shots.is_empty())
    );
    for d in &defaults.drives[0] {
        let expected = (d.length / protocol.spacing).floor() as usize;
        assert!(
            d.shots.len() + 1 >= expected && d.shots.len() <= expected + 1,
            "{} answers over {} m",
            d.shots.len(),
            d.length
        );
    }

    // NumPy recounts every drive's exposure from the raw tracks file.
    let tmp = tempfile::tempdir().expect("tempdir");
    let all: Vec<&Drive> = outcomes.iter().flat_map(|o| &o.drives[0]).collect();
    let samples = tmp.path().join("samples.csv");
    write_samples(&samples, &all);
    let root = env!("CARGO_MANIFEST_DIR");
    let out = Command::new(&python)
        .arg(format!("{root}/tests/oracles/replay_exposure.py"))
        .arg(dir.join("zara01.txt"))
        .arg(replay::scene::FRAME_DT.to_string())
        .arg(&samples)
        .arg(protocol.exposure_radius.to_string())
        .output()
        .expect("python runs");
    assert!(
        out.status.success(),
        "replay_exposure.py: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    let numpy: Vec<f64> = v["exposure"]
        .as_array()
        .expect("list")
        .iter()
        .map(|x| x.as_f64().expect("number"))
        .collect();
    let ours: Vec<f64> = all.iter().map(|d| d.exposure).collect();
    // The same sums of counts × 0.4 s: equal to rounding.
    common::assert_all_close("exposure", &ours, &numpy, 1e-9);
    assert!(
        ours.iter().any(|e| *e > 0.0),
        "no drive met anyone: {ours:?}"
    );

    // The pictures open in Pillow at the size drawn.
    let img = picture::scene_image(
        prep,
        &outcomes[0].drives[0][0],
        &defaults.drives[0][0],
        defaults.maps[0].as_ref(),
        "amg defaults",
    );
    assert!(defaults.maps[0].is_some());
    let figures: Vec<(String, f64, f64)> = outcomes[1..]
        .iter()
        .map(|o| {
            let f = o.figures(&scenes, &outcomes[0]);
            (
                o.variant.name.clone(),
                f[0].length_ratio,
                f[0].exposure_ratio,
            )
        })
        .collect();
    let plot = picture::tradeoff_plot(&figures);
    let (scene_png, plot_png) = (tmp.path().join("zara01.png"), tmp.path().join("plot.png"));
    amg_engine::render::save_png(&img, &scene_png).expect("save");
    amg_engine::render::save_png(&plot, &plot_png).expect("save");
    let out = Command::new(&python)
        .arg(format!("{root}/tests/oracles/read_outputs.py"))
        .arg(&scene_png)
        .arg(&plot_png)
        .output()
        .expect("python runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    let lines: Vec<serde_json::Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).expect("json line"))
        .collect();
    assert_eq!(lines[0]["format"], "PNG");
    assert_eq!(
        lines[0]["size"],
        serde_json::json!([img.width(), img.height()])
    );
    assert_eq!(
        lines[1]["size"],
        serde_json::json!([plot.width(), plot.height()])
    );
}

#[test]
fn a_missing_scene_or_obstacles_file_is_an_error_naming_it() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let e = Scene::load(tmp.path(), "atlantis", 0.1).expect_err("no such scene");
    assert!(e.to_string().contains("atlantis"), "{e}");
    std::fs::write(
        tmp.path().join("zara01.txt"),
        "0\t1\t1.0\t2.0\n10\t1\t1.5\t2.0\n",
    )
    .expect("write");
    let e = Scene::load(tmp.path(), "zara01", 0.1).expect_err("no obstacles");
    assert!(e.to_string().contains("obstacles_world.txt"), "{e}");
    let sdir = tmp.path().join("scene/zara01");
    std::fs::create_dir_all(&sdir).expect("mkdir");
    std::fs::write(
        sdir.join("obstacles_world.txt"),
        "# header\n0 obstacle 0 0\n0 obstacle 1 0\n0 lawn 1 1\n",
    )
    .expect("write");
    let e = Scene::load(tmp.path(), "zara01", 0.1).expect_err("bad class");
    let msg = e.to_string();
    assert!(
        msg.contains("obstacles_world.txt:4") && msg.contains("lawn"),
        "{msg}"
    );
}
