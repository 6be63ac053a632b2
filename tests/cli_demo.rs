//! `amg demo`: it writes its pictures, and its table shows the crowd-aware routes with less
//! crowd exposure than the shortest route in both trials (and the paper's 9:1 weighting
//! neglecting the crowd, as the paper found).

#![allow(clippy::unwrap_used)] // a test that cannot unwrap has failed

mod common;

#[test]
fn demo_avoids_the_crowds() {
    let dir = tempfile::tempdir().unwrap();
    let o = common::ok(&["demo", "--out", dir.path().to_str().unwrap(), "-q"]);
    let table = String::from_utf8(o.stdout).unwrap();
    println!("{table}");
    let row = |name: &str| -> Vec<f64> {
        let line = table
            .lines()
            .find(|l| l.starts_with(name))
            .unwrap_or_else(|| panic!("no row {name}:\n{table}"));
        line[name.len()..]
            .split_whitespace()
            .map(|v| v.parse().unwrap())
            .collect()
    };
    let shortest = row("geometric only (shortest)");
    let t1 = row("trial1 1:1");
    let t2 = row("trial2 1:1");
    let both = row("both 1:1:1");
    assert!(
        t1[1] < 0.5 * shortest[1],
        "trial 1: crowd-aware exposure {} vs shortest {}",
        t1[1],
        shortest[1]
    );
    assert!(
        t2[2] < 0.5 * shortest[2],
        "trial 2: crowd-aware exposure {} vs shortest {}",
        t2[2],
        shortest[2]
    );
    assert!(both[1] < 0.5 * shortest[1] && both[2] < 0.5 * shortest[2]);
    assert!(
        t1[0] >= shortest[0] && t2[0] >= shortest[0],
        "the shortest route is the shortest"
    );
    for f in [
        "crowd_trial1.png",
        "crowd_trial2.png",
        "route_shortest.png",
        "route_trial1_1_1.png",
        "route_both_4_4_1.png",
    ] {
        let img = image::open(dir.path().join(f)).unwrap();
        assert!(img.width() >= 800, "{f}");
    }
}
