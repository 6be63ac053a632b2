//! Format round trips and nav2's reading rules: map_server (every mode, with and without
//! `negate`), Moving AI (free-cell counts of the shared benchmark maps), observations CSV,
//! `.npy` (f32/f64, C/Fortran order) and GP layer files.

#![allow(clippy::unwrap_used)] // a test that cannot unwrap has failed

mod common;

use amg_engine::GridSpec;
use amg_engine::formats::layer::{self, LayerInfo, LayerPaths};
use amg_engine::formats::map_server::{self, MapMode, MapYaml};
use amg_engine::formats::observations;
use amg_engine::formats::{OccupancyGrid, UNKNOWN, movingai, npy, read_geometric_map};
use amg_engine::gp::GpHyper;
use amg_engine::observation::{Label, Observation};

fn lcg(seed: u64) -> impl FnMut() -> u64 {
    let mut s = seed;
    move || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        s >> 33
    }
}

fn random_grid(seed: u64, values: &[i8]) -> OccupancyGrid {
    let mut r = lcg(seed);
    let (w, h) = (17 + (r() % 9) as usize, 11 + (r() % 7) as usize);
    let data = (0..w * h)
        .map(|_| values[(r() as usize) % values.len()])
        .collect();
    OccupancyGrid::new(GridSpec::new(w, h, 0.05, [-3.5, 12.25]).unwrap(), data).unwrap()
}

#[test]
fn map_server_round_trips_every_mode_and_negate() {
    let dir = tempfile::tempdir().unwrap();
    let all: Vec<i8> = (-1..=100).collect();
    let trinary = [UNKNOWN, 0, 100];
    let cases: Vec<(MapMode, f64, f64, &[i8], &str)> = vec![
        (MapMode::Trinary, 0.25, 0.65, &trinary, "pgm"),
        (MapMode::Trinary, 0.196, 0.65, &trinary, "png"),
        (MapMode::Scale, 0.25, 0.65, &all, "png"),
        (MapMode::Scale, 0.0, 1.0, &all, "png"),
        (MapMode::Raw, 0.25, 0.65, &all, "pgm"),
        (MapMode::Raw, 0.25, 0.65, &all, "png"),
    ];
    for (k, (mode, free, occ, values, ext)) in cases.into_iter().enumerate() {
        for negate in [false, true] {
            let grid = random_grid(k as u64 * 2 + negate as u64, values);
            let yaml = dir.path().join(format!("m{k}{negate}.yaml"));
            let mut meta = MapYaml::new(
                dir.path().join(format!("m{k}{negate}.{ext}")),
                0.05,
                [-3.5, 12.25],
            );
            meta.mode = mode;
            meta.negate = negate;
            meta.free_thresh = free;
            meta.occupied_thresh = occ;
            map_server::write(&yaml, &meta, &grid, "").unwrap();
            let back = map_server::read(&yaml).unwrap();
            assert_eq!(back.spec(), grid.spec(), "{mode:?} negate {negate}: grid");
            let diff = back
                .data()
                .iter()
                .zip(grid.data())
                .position(|(a, b)| a != b);
            assert!(
                diff.is_none(),
                "{mode:?} negate {negate} {ext}: cell {diff:?} differs"
            );
            let read_meta = map_server::read_yaml(&yaml).unwrap();
            assert_eq!((read_meta.mode, read_meta.negate), (mode, negate));
        }
    }
}

/// nav2's rules applied by hand to known grey values.
#[test]
fn map_server_reads_with_nav2_semantics() {
    let dir = tempfile::tempdir().unwrap();
    let greys: [u8; 6] = [0, 50, 100, 205, 254, 255];
    let img = image::GrayImage::from_raw(6, 1, greys.to_vec()).unwrap();
    img.save(dir.path().join("g.pgm")).unwrap();
    let write_yaml = |mode: &str, negate: u8| {
        let p = dir.path().join(format!("{mode}{negate}.yaml"));
        std::fs::write(
            &p,
            format!("image: g.pgm\nresolution: 0.5\norigin: [1.0, 2.0, 0.0]\nnegate: {negate}\noccupied_thresh: 0.65\nfree_thresh: 0.196\nmode: {mode}\n"),
        )
        .unwrap();
        p
    };
    let read = |mode: &str, negate: u8| {
        map_server::read(&write_yaml(mode, negate))
            .unwrap()
            .data()
            .to_vec()
    };
    // occ = 1 − g/255: 1, .804, .608, .196, .0039, 0
    assert_eq!(read("trinary", 0), vec![100, 100, UNKNOWN, UNKNOWN, 0, 0]);
    // occ = g/255: 0, .196, .392, .804, .996, 1
    assert_eq!(read("trinary", 1), vec![0, UNKNOWN, UNKNOWN, 100, 100, 100]);
    // scale: rint((occ − .196)/(.65 − .196)·100) between the thresholds
    let mid = |occ: f64| ((occ - 0.196) / (0.65 - 0.196) * 100.0).round() as i8;
    assert_eq!(
        read("scale", 0),
        vec![
            100,
            100,
            mid(1.0 - 100.0 / 255.0),
            mid(1.0 - 205.0 / 255.0),
            0,
            0
        ]
    );
    // raw: the grey itself when 0..=100
    assert_eq!(read("raw", 0), vec![0, 50, 100, UNKNOWN, UNKNOWN, UNKNOWN]);
    let g = map_server::read(&write_yaml("raw", 1)).unwrap();
    assert_eq!(
        g.data(),
        &[0, 50, 100, UNKNOWN, UNKNOWN, UNKNOWN],
        "raw ignores negate, as nav2"
    );
    assert_eq!(g.spec().origin(), [1.0, 2.0]);
    assert_eq!(g.spec().resolution(), 0.5);
    // negate: true/false is accepted as well as 0/1.
    let p = dir.path().join("b.yaml");
    std::fs::write(&p, "image: g.pgm\nresolution: 0.5\norigin: [0, 0, 0]\nnegate: false\noccupied_thresh: 0.65\nfree_thresh: 0.196\n").unwrap();
    assert_eq!(
        map_server::read(&p).unwrap().data(),
        read("trinary", 0).as_slice()
    );
}

/// Colour and alpha: the shade is the mean of R, G, B; in trinary mode alpha is a fourth channel.
#[test]
fn map_server_colour_and_alpha() {
    let dir = tempfile::tempdir().unwrap();
    let px = [
        [255u8, 255, 255, 255],
        [255, 0, 0, 255],
        [0, 0, 0, 0],
        [255, 255, 255, 0],
    ];
    let img = image::RgbaImage::from_raw(4, 1, px.concat()).unwrap();
    img.save(dir.path().join("c.png")).unwrap();
    // trinary: shades 1, (1+0+0+1)/4 = .5, 0, (3+0)/4 = .75 -> occ 0, .5, 1, .25
    // scale: shades 1, 1/3, -, - -> occ 0, 2/3 (> .65: occupied); not opaque -> unknown
    for (mode, expected) in [
        ("trinary", [0, UNKNOWN, 100, UNKNOWN]),
        ("scale", [0, 100, UNKNOWN, UNKNOWN]),
    ] {
        let p = dir.path().join(format!("{mode}.yaml"));
        std::fs::write(&p, format!("image: c.png\nresolution: 1\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\nmode: {mode}\n")).unwrap();
        assert_eq!(map_server::read(&p).unwrap().data(), &expected, "{mode}");
    }
}

/// An 8-bit grey map (with or without alpha) is classified through a table of its values:
/// every grey and alpha value reads as the same colour in RGB(A) does, in every mode.
#[test]
fn map_server_grey_tables_match_colour() {
    let dir = tempfile::tempdir().unwrap();
    let (mut grey_alpha, mut rgba) = (Vec::new(), Vec::new());
    for a in 0..=255u8 {
        for v in 0..=255u8 {
            grey_alpha.extend([v, a]);
            rgba.extend([v, v, v, a]);
        }
    }
    let grey: Vec<u8> = (0..=255u8).collect();
    let rgb: Vec<u8> = grey.iter().flat_map(|&v| [v, v, v]).collect();
    image::GrayAlphaImage::from_raw(256, 256, grey_alpha)
        .unwrap()
        .save(dir.path().join("la.png"))
        .unwrap();
    image::RgbaImage::from_raw(256, 256, rgba)
        .unwrap()
        .save(dir.path().join("rgba.png"))
        .unwrap();
    image::GrayImage::from_raw(256, 1, grey)
        .unwrap()
        .save(dir.path().join("l.pgm"))
        .unwrap();
    image::RgbImage::from_raw(256, 1, rgb)
        .unwrap()
        .save(dir.path().join("rgb.png"))
        .unwrap();
    let read = |image: &str, mode: &str, negate: u8| {
        let p = dir.path().join(format!("{image}-{mode}-{negate}.yaml"));
        std::fs::write(&p, format!("image: {image}\nresolution: 1\norigin: [0, 0, 0]\nnegate: {negate}\noccupied_thresh: 0.65\nfree_thresh: 0.196\nmode: {mode}\n")).unwrap();
        map_server::read(&p).unwrap().data().to_vec()
    };
    for mode in ["trinary", "scale", "raw"] {
        for negate in [0, 1] {
            let (a, b) = (read("la.png", mode, negate), read("rgba.png", mode, negate));
            assert_eq!(a, b, "grey+alpha against RGBA, {mode}, negate {negate}");
            // Every class occurs somewhere in the 65,536 pixels.
            assert!(a.contains(&0) && a.contains(&UNKNOWN), "{mode}");
            assert_eq!(
                read("l.pgm", mode, negate),
                read("rgb.png", mode, negate),
                "grey against RGB, {mode}, negate {negate}"
            );
        }
    }
}

const MOVINGAI_FREE: [(&str, usize, usize, usize); 10] = [
    ("den312d", 65, 81, 2_445),
    ("Paris_1_256", 256, 256, 47_240),
    ("Boston_0_512", 512, 512, 196_725),
    ("Boston_0_1024", 1024, 1024, 796_896),
    ("brc202d", 530, 481, 43_151),
    ("orz900d", 1491, 656, 96_603),
    ("64room_005", 512, 512, 250_148),
    ("maze512-1-9", 512, 512, 131_071),
    ("maze512-32-9", 512, 512, 253_792),
    ("random512-40-5", 512, 512, 104_350),
];

#[test]
fn movingai_free_cell_counts() {
    let Some(dir) = common::shared_data("movingai") else {
        return;
    };
    for (name, w, h, free) in MOVINGAI_FREE {
        let g = read_geometric_map(&dir.join(format!("{name}.map"))).unwrap();
        assert_eq!(
            (g.spec().width(), g.spec().height()),
            (w, h),
            "{name}: size"
        );
        assert_eq!(g.free_cells(), free, "{name}: free cells");
    }
}

#[test]
fn movingai_symbols_line_endings_and_round_trip() {
    let dir = tempfile::tempdir().unwrap();
    let body = [
        "type octile",
        "height 3",
        "width 4",
        "map",
        ".GS@",
        "OTW.",
        "....",
    ];
    for (i, eol) in ["\n", "\r\n"].iter().enumerate() {
        let p = dir.path().join(format!("t{i}.map"));
        std::fs::write(&p, body.join(eol) + eol).unwrap();
        let g = movingai::read(&p, 1.0).unwrap();
        assert_eq!(g.data(), &[0, 0, 0, 100, 100, 100, 100, 0, 0, 0, 0, 0]);
        assert_eq!(
            g.spec().cell_center(0, 0),
            [0.5, 2.5],
            "row 0 is the top row"
        );
        let q = dir.path().join(format!("u{i}.map"));
        movingai::write(&q, &g).unwrap();
        assert_eq!(movingai::read(&q, 1.0).unwrap(), g);
    }
}

/// A header that promises more cells than the file has bytes is refused before anything
/// is allocated for them (found by the `movingai` fuzz target: 8 bytes asked for 8 GiB).
#[test]
fn movingai_header_larger_than_the_file_is_refused_before_allocating() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("big.map");
    std::fs::write(&p, "type octile\nheight 65536\nwidth 65536\nmap\n....\n").unwrap();
    let e = movingai::read(&p, 1.0).unwrap_err().to_string();
    assert!(
        e.contains("the header says 65536×65536 cells; the file has 46 bytes") && e.contains(":3"),
        "{e}"
    );
}

#[test]
fn observations_round_trip() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("o.csv");
    std::fs::write(
        &p,
        "label,y,x,t,yaw,layer,weight,image,raw,extra\nCrowd,2.5,1,0.5,0.1,trial1,2,f1.jpg,\"Crowd.\",z\nfree,-1,3e0,,,trial1,,,,\n0,0,0,,,,,,,\nUNKNOWN,1,1,,,,,,\"I cannot tell, sorry\",\n",
    )
    .unwrap();
    let obs = observations::read(&p).unwrap();
    assert_eq!(obs.len(), 4);
    assert_eq!(
        (obs[0].x, obs[0].y, obs[0].label, obs[0].weight),
        (1.0, 2.5, Label::Crowd, 2.0)
    );
    assert_eq!((obs[0].t, obs[0].yaw), (Some(0.5), Some(0.1)));
    assert_eq!(obs[0].layer.as_deref(), Some("trial1"));
    assert_eq!(obs[0].raw.as_deref(), Some("Crowd."));
    assert_eq!(
        (obs[1].label, obs[1].weight, obs[1].t),
        (Label::Free, 1.0, None)
    );
    assert_eq!(obs[2].label, Label::Free);
    assert_eq!(obs[3].label, Label::Unknown);
    assert_eq!(obs[3].raw.as_deref(), Some("I cannot tell, sorry"));
    assert_eq!(
        obs.iter().map(|o| o.line).collect::<Vec<_>>(),
        vec![2, 3, 4, 5]
    );
    let q = dir.path().join("q.csv");
    observations::write(&q, &obs).unwrap();
    let back = observations::read(&q).unwrap();
    let strip = |v: &[Observation]| {
        v.iter()
            .map(|o| Observation {
                line: 0,
                ..o.clone()
            })
            .collect::<Vec<_>>()
    };
    assert_eq!(strip(&back), strip(&obs));
}

/// A shape whose element count overflows 64 bits is refused by name (found by the `npy`
/// fuzz target: npyz multiplies the shape unchecked, a panic where overflow checks are on).
#[test]
fn npy_shape_overflowing_64_bits_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("big.npy");
    let dict = "{'descr': '<f8', 'fortran_order': False, 'shape': (8589934592, 8589934592), }";
    let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
    let pad = 64 - (10 + dict.len() + 1) % 64;
    bytes.extend(((dict.len() + pad + 1) as u16).to_le_bytes());
    bytes.extend(dict.bytes());
    bytes.extend(std::iter::repeat_n(b' ', pad));
    bytes.push(b'\n');
    std::fs::write(&p, &bytes).unwrap();
    let e = npy::read(&p).unwrap_err().to_string();
    assert!(
        e.contains("shape (8589934592, 8589934592) has more elements than a 64-bit count holds"),
        "{e}"
    );
}

#[test]
fn npy_reads_f32_f64_and_fortran_order() {
    use npyz::WriterBuilder;
    let dir = tempfile::tempdir().unwrap();
    let (h, w) = (3usize, 5usize);
    let vals: Vec<f64> = (0..h * w).map(|i| i as f64 * 0.25 - 1.0).collect();
    let p64 = dir.path().join("a.npy");
    npy::write(&p64, h, w, &vals).unwrap();
    assert_eq!(npy::read(&p64).unwrap(), (h, w, vals.clone()));
    let p32 = dir.path().join("a32.npy");
    assert_eq!(npy::write_f32(&p32, h, w, &vals).unwrap(), 0.0);
    assert_eq!(npy::read(&p32).unwrap(), (h, w, vals.clone()));
    assert!(String::from_utf8_lossy(&std::fs::read(&p32).unwrap()[10..80]).contains("'<f4'"));
    let bytes = std::fs::read(&p64).unwrap();
    assert_eq!(&bytes[..6], b"\x93NUMPY");
    let header = String::from_utf8_lossy(&bytes[10..80]);
    assert!(
        header.contains("'descr': '<f8'")
            && header.contains("'fortran_order': False")
            && header.contains("(3, 5"),
        "{header}"
    );

    let p32 = dir.path().join("b.npy");
    let mut wr = npyz::WriteOptions::new()
        .default_dtype()
        .shape(&[h as u64, w as u64])
        .writer(std::fs::File::create(&p32).unwrap())
        .begin_nd()
        .unwrap();
    wr.extend(vals.iter().map(|v| *v as f32)).unwrap();
    wr.finish().unwrap();
    assert_eq!(npy::read(&p32).unwrap(), (h, w, vals.clone()));

    let pf = dir.path().join("f.npy");
    let mut wr = npyz::WriteOptions::new()
        .default_dtype()
        .order(npyz::Order::Fortran)
        .shape(&[h as u64, w as u64])
        .writer(std::fs::File::create(&pf).unwrap())
        .begin_nd()
        .unwrap();
    // Fortran order: column by column.
    wr.extend((0..w).flat_map(|c| (0..h).map(move |r| (r * w + c) as f64 * 0.25 - 1.0)))
        .unwrap();
    wr.finish().unwrap();
    assert_eq!(npy::read(&pf).unwrap(), (h, w, vals));
}

#[test]
fn gp_layer_round_trip() {
    let dir = tempfile::tempdir().unwrap();
    let grid = GridSpec::new(7, 4, 0.1, [2.0, -1.0]).unwrap();
    let mean: Vec<f64> = (0..28).map(|i| i as f64 / 27.0 * 1.2 - 0.1).collect();
    let var: Vec<f64> = (0..28).map(|i| 0.25 - i as f64 * 0.001).collect();
    let paths = LayerPaths::new(&dir.path().join("crowd"));
    let info = LayerInfo {
        name: "trial1".into(),
        width: 0,
        height: 0,
        mean: String::new(),
        variance: None,
        hyper: Some(GpHyper::default()),
        observations: 9,
        at: Some(12.5),
        method: None,
        bounds: None,
        storage: None,
    };
    layer::write_gp_layer(&paths, &grid, &mean, &var, info.clone()).unwrap();
    let back = layer::read(&paths.yaml).unwrap();
    assert_eq!(back.grid, grid);
    assert_eq!(back.mean, mean);
    assert_eq!(back.variance.as_deref(), Some(var.as_slice()));
    assert_eq!(back.info.storage, None);
    // A layer within bounds is stored as f32, its rounding added to the bounds.
    let bounded = LayerPaths::new(&dir.path().join("bounded"));
    let bounds = [1e-7, 2e-7];
    layer::write_gp_layer(
        &bounded,
        &grid,
        &mean,
        &var,
        LayerInfo {
            bounds: Some(bounds),
            ..info
        },
    )
    .unwrap();
    let f32_of = |v: &[f64]| -> Vec<f64> { v.iter().map(|&x| x as f32 as f64).collect() };
    let rounding = |v: &[f64]| {
        v.iter()
            .map(|&x| (x - x as f32 as f64).abs())
            .fold(0.0, f64::max)
    };
    let back = layer::read(&bounded.yaml).unwrap();
    assert_eq!(back.info.storage.as_deref(), Some("float32"));
    assert_eq!(back.mean, f32_of(&mean));
    assert_eq!(back.variance, Some(f32_of(&var)));
    assert!(rounding(&mean) > 0.0 && rounding(&var) > 0.0);
    assert_eq!(
        back.info.bounds,
        Some([bounds[0] + rounding(&mean), bounds[1] + rounding(&var)])
    );
    assert_eq!(back.info.name, "trial1");
    assert_eq!(back.info.hyper, Some(GpHyper::default()));
    // map_server sees the mean, clamped to [0, 1], as occupancy 0..100.
    let occ = map_server::read(&paths.yaml).unwrap();
    let expected: Vec<i8> = mean
        .iter()
        .map(|m| (m.clamp(0.0, 1.0) * 100.0).round() as i8)
        .collect();
    assert_eq!(occ.data(), expected.as_slice());
    assert_eq!(occ.spec(), &grid);
}

/// The ETH/UCY recordings read as `SOURCES.md` beside them states they are (rows,
/// pedestrians, annotated frames, duration and extent, computed there with NumPy).
#[test]
fn crowd_tracks_match_their_stated_statistics() {
    use amg_replay::tracks::Tracks;
    let Some(dir) = common::shared_data("crowds") else {
        return;
    };
    // (file, rows, pedestrians, frames, duration s, x0, x1, y0, y1)
    let stated = [
        (
            "eth_native.txt",
            8908,
            360,
            1448,
            773.0,
            -7.45,
            13.87,
            -3.27,
            13.29,
        ),
        (
            "hotel.txt",
            6543,
            389,
            1168,
            722.0,
            -3.25,
            4.35,
            -10.31,
            4.31,
        ),
        (
            "zara01.txt",
            5153,
            148,
            872,
            360.0,
            -0.14,
            15.48,
            -0.37,
            12.39,
        ),
        (
            "zara02.txt",
            9722,
            204,
            1052,
            420.0,
            -0.36,
            15.56,
            -0.27,
            13.94,
        ),
        (
            "univ.txt", 17953, 434, 541, 216.0, -0.17, 15.44, -0.22, 13.85,
        ),
    ];
    for (file, rows, peds, frames, duration, x0, x1, y0, y1) in stated {
        let t = Tracks::read(&dir.join(file), 0.4).unwrap();
        assert_eq!(
            (t.rows(), t.pedestrians(), t.frames.len()),
            (rows, peds, frames),
            "{file}"
        );
        // SOURCES.md rounds the duration to the second and the extent to the centimetre.
        assert!(
            (t.duration() - duration).abs() < 1.0,
            "{file}: {} s",
            t.duration()
        );
        let e = t.extent();
        for (got, want) in e.iter().zip([x0, x1, y0, y1]) {
            assert!((got - want).abs() <= 0.005 + 1e-9, "{file}: extent {e:?}");
        }
    }
    // Bad rows are named by line.
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("t.txt");
    std::fs::write(&p, "1\t1\t0.5\t0.5\n1\t1\t0.6\t0.6\n").unwrap();
    let e = Tracks::read(&p, 0.4).unwrap_err().to_string();
    assert!(
        e.contains("t.txt:2") && e.contains("pedestrian 1 twice"),
        "{e}"
    );
    std::fs::write(&p, "2\t1\t0.5\t0.5\n1\t2\t0.6\tx\n").unwrap();
    let e = Tracks::read(&p, 0.4).unwrap_err().to_string();
    assert!(e.contains("t.txt:2") && e.contains("y is `x`"), "{e}");
}

/// Frame numbers beyond 2⁵³ and ids beyond u32 are refused by line (found by the `tracks`
/// fuzz target: frames ±9·10¹⁸ overflowed the step between frames).
#[test]
fn tracks_frame_numbers_and_ids_out_of_range_are_named() {
    use amg_replay::tracks::Tracks;
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("t.txt");
    for (text, line) in [
        ("1 1 0 0\n-9e18 1 0 0\n9e18 1 0 0\n", 2),
        ("1 4294967296 0 0\n1 4294967297 0 0\n", 1),
        ("9007199254740994 1 0 0\n", 1),
    ] {
        std::fs::write(&p, text).unwrap();
        let e = Tracks::read(&p, 0.4).unwrap_err().to_string();
        assert!(
            e.contains(&format!("t.txt:{line}")) && e.contains("out of range"),
            "{text:?}: {e}"
        );
    }
    std::fs::write(&p, "9007199254740992 4294967295 0 0\n").unwrap();
    assert_eq!(Tracks::read(&p, 0.4).unwrap().frames.len(), 1);
}

/// A PNG whose header promises more pixels than its bytes can hold (deflate compresses at
/// most 1032:1, a pixel takes a bit at least) is refused before the decoder allocates for
/// them (found by the `map_server` fuzz target: a few hundred bytes asked for 2.3 GB).
#[test]
fn map_image_header_larger_than_its_file_is_refused_before_decoding() {
    fn crc32(bytes: &[u8]) -> u32 {
        let mut c = !0u32;
        for b in bytes {
            c ^= u32::from(*b);
            for _ in 0..8 {
                c = if c & 1 == 1 {
                    (c >> 1) ^ 0xedb8_8320
                } else {
                    c >> 1
                };
            }
        }
        !c
    }
    let chunk = |kind: &[u8], data: &[u8]| {
        let mut body = kind.to_vec();
        body.extend(data);
        let mut out = (data.len() as u32).to_be_bytes().to_vec();
        out.extend(&body);
        out.extend(crc32(&body).to_be_bytes());
        out
    };
    let mut ihdr = 20000u32.to_be_bytes().to_vec();
    ihdr.extend(20000u32.to_be_bytes());
    ihdr.extend([8, 0, 0, 0, 0]); // 8-bit grey, no interlace
    let mut png = b"\x89PNG\r\n\x1a\n".to_vec();
    png.extend(chunk(b"IHDR", &ihdr));
    // The start of the pixels: an empty zlib stream.
    png.extend(chunk(
        b"IDAT",
        &[0x78, 0x9c, 0x03, 0x00, 0x00, 0x00, 0x00, 0x01],
    ));
    png.extend(chunk(b"IEND", &[]));
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("m.png"), &png).unwrap();
    let yaml = dir.path().join("m.yaml");
    std::fs::write(
        &yaml,
        "image: m.png\nresolution: 0.05\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.25\n",
    )
    .unwrap();
    let e = map_server::read(&yaml).unwrap_err().to_string();
    assert!(
        e.contains("m.png")
            && e.contains("the header says 20000×20000 pixels, the file has 65 bytes"),
        "{e}"
    );
}

/// Every finite number amg writes into a map_server YAML reads back as itself, integers
/// beyond i64 included (found by the `map_server` fuzz target: an origin of −2⁶³ m was
/// written as an integer literal its own reader refused).
#[test]
fn map_yaml_numbers_read_back_as_written() {
    let dir = tempfile::tempdir().unwrap();
    let grid =
        OccupancyGrid::new(GridSpec::new(2, 1, 0.05, [0.0, 0.0]).unwrap(), vec![0, 100]).unwrap();
    for origin in [
        [-9.223372036854776e18, 1e300],
        [1.5e19, -0.0],
        [1e-300, 123456789.0],
    ] {
        let mut meta = MapYaml::new(dir.path().join("m.png"), 0.05, origin);
        meta.free_thresh = 1e-7;
        let yaml = dir.path().join("m.yaml");
        map_server::write(&yaml, &meta, &grid, "").unwrap();
        let back = map_server::read_yaml(&yaml).unwrap();
        assert_eq!(
            (back.origin, back.free_thresh, back.resolution),
            (meta.origin, meta.free_thresh, meta.resolution),
            "{}",
            std::fs::read_to_string(&yaml).unwrap()
        );
    }
}

/// A header of brackets nested 20 deep is refused at once (found by the `npy` fuzz target:
/// npyz's parser took 44 s over a 124-byte file, exponential in the depth).
#[test]
fn npy_header_nested_deep_is_refused_at_once() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("deep.npy");
    let mut bytes = b"\x93NUMPY\x03\x00\x34\x00\x00\x00".to_vec();
    bytes.extend("{".repeat(20).bytes());
    bytes.extend(std::iter::repeat_n(b' ', 31));
    bytes.push(b'\n');
    std::fs::write(&p, &bytes).unwrap();
    let t = std::time::Instant::now();
    let e = npy::read(&p).unwrap_err().to_string();
    assert!(e.contains("nests brackets 20 deep"), "{e}");
    assert!(t.elapsed().as_secs_f64() < 1.0, "{:?}", t.elapsed());
}
