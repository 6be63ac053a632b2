//! The bodies of amg's fuzz targets, one public function a target, each taking the
//! fuzzer's bytes. Where raw bytes would rarely get past a reader's first check, they are
//! read as choices (`arbitrary`'s `Unstructured`) that build the file: a header of the
//! format's fields with values from a lexicon of numbers that readers get wrong (NaN,
//! 1e309, 2⁶⁴, −0, empty, text), bodies of the size the header says or not, valid images
//! then corrupted. Every target also tries raw bytes.
//!
//! A reader may refuse its input (an error, never a panic, a hang, or an allocation the
//! input does not pay for); what it accepts must keep the promises its module makes, which
//! each target asserts: a grid's values in −1..=100 and as many as its cells; what amg
//! writes of an accepted input reads back equal (the journal of `amg live` depends on it);
//! times rising where the format says so; and for the JSON-RPC protocol, that every
//! response is a JSON-RPC 2.0 object and that the answers the session holds are the
//! journal's, and a session restarted on the journal holds them too.
//!
//! Included as it is by the kept-corpus test (`tests/fuzz_corpus.rs`).

use amg_engine::formats::{self, OccupancyGrid, layer, map_server, movingai, npy, observations};
use amg_engine::observation::Observation;
use amg_label::trajectory;
use amg_replay::tracks::Tracks;
use arbitrary::{Result as Got, Unstructured};
use std::path::Path;

thread_local! {
    /// A folder of this thread's own for the files a target writes.
    static DIR: tempfile::TempDir = tempfile::tempdir().expect("a temporary folder");
}

/// Runs `f` in an emptied folder of this thread's.
fn in_dir(f: impl FnOnce(&Path) -> Got<()>) {
    DIR.with(|d| {
        let dir = d.path().join("in");
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("the fuzz folder");
        // Running out of choices ends an input early: nothing to check.
        let _ = f(&dir);
    });
}

fn write(path: &Path, bytes: &[u8]) {
    std::fs::write(path, bytes).expect("writing a fuzz input");
}

/// Numbers as text, weighted to what readers get wrong.
fn number(u: &mut Unstructured) -> Got<String> {
    Ok(match u.int_in_range(0u8..=9)? {
        0 | 1 => u.int_in_range(-3i64..=40)?.to_string(),
        2 => (f64::from(u.int_in_range(0u32..=800)?) / 8.0).to_string(),
        3 => (*u.choose(&[
            "nan",
            "NaN",
            "inf",
            "-inf",
            "1e309",
            "-1e309",
            "-0",
            "0x10",
            "",
            " ",
            "1e-320",
            "4294967296",
            "18446744073709551616",
            "9007199254740993",
            "+1",
            ".5",
            "5.",
            "1_0",
            "0.65",
            "0.25",
            "2147483648",
            "65536",
        ])?)
        .to_string(),
        4 => u.arbitrary::<f64>()?.to_string(),
        5 => u.arbitrary::<i64>()?.to_string(),
        6 => u.arbitrary::<u32>()?.to_string(),
        7 => {
            let n = u.int_in_range(0usize..=8)?;
            (0..n)
                .map(|_| u.choose(b"0123456789.-+eE").map(|c| *c as char))
                .collect::<Got<String>>()?
        }
        8 => u.arbitrary::<&str>()?.to_string(),
        _ => format!("0.{:02}", u.int_in_range(0u32..=99)?),
    })
}

/// A small dimension mostly, sometimes anything.
fn dim(u: &mut Unstructured) -> Got<String> {
    if u.ratio(7u8, 8)? {
        Ok(u.int_in_range(0u32..=12)?.to_string())
    } else {
        number(u)
    }
}

/// `n` bytes from the input (zeros once it runs out).
fn bytes(u: &mut Unstructured, n: usize) -> Got<Vec<u8>> {
    let mut b = vec![0u8; n.min(1 << 16)];
    u.fill_buffer(&mut b)?;
    Ok(b)
}

/// Changes, inserts or cuts bytes of `b`.
fn corrupt(u: &mut Unstructured, b: &mut Vec<u8>) -> Got<()> {
    for _ in 0..u.int_in_range(1u8..=4)? {
        if b.is_empty() {
            return Ok(());
        }
        let i = u.choose_index(b.len())?;
        match u.int_in_range(0u8..=2)? {
            0 => b[i] = u.arbitrary()?,
            1 => b.insert(i, u.arbitrary()?),
            _ => b.truncate(i),
        }
    }
    Ok(())
}

/// A PNM (P1–P7) with header fields from the lexicon, then pixels.
fn pnm(u: &mut Unstructured) -> Got<Vec<u8>> {
    let magic = *u.choose(&["P5", "P5", "P2", "P6", "P3", "P1", "P4", "P7"])?;
    let (w, h) = (dim(u)?, dim(u)?);
    let max = if u.ratio(3u8, 4)? {
        (*u.choose(&["255", "65535", "1", "0", "256", "100"])?).to_string()
    } else {
        number(u)?
    };
    let mut out = if magic == "P7" {
        format!("P7\nWIDTH {w}\nHEIGHT {h}\nDEPTH 1\nMAXVAL {max}\nTUPLTYPE GRAYSCALE\nENDHDR\n")
    } else {
        format!("{magic}\n{w} {h}\n{max}\n")
    }
    .into_bytes();
    let want = match (w.parse::<usize>(), h.parse::<usize>()) {
        (Ok(w), Ok(h)) if u.ratio(3u8, 4)? => w.saturating_mul(h),
        _ => u.int_in_range(0usize..=64)?,
    };
    if magic == "P2" {
        for _ in 0..want.min(256) {
            out.extend(format!("{} ", u.int_in_range(0u32..=300)?).bytes());
        }
    } else {
        out.extend(bytes(u, want)?);
    }
    Ok(out)
}

/// A PNG of up to 12×12 pixels, grey, grey + alpha, RGB, RGBA or 16-bit grey.
fn png(u: &mut Unstructured) -> Got<Vec<u8>> {
    let (w, h) = (u.int_in_range(1u32..=12)?, u.int_in_range(1u32..=12)?);
    let n = (w * h) as usize;
    let sized = "pixels for the size";
    use image::{DynamicImage as D, ImageBuffer as B};
    let img = match u.int_in_range(0u8..=4)? {
        0 => D::ImageLuma8(B::from_raw(w, h, bytes(u, n)?).expect(sized)),
        1 => D::ImageLumaA8(B::from_raw(w, h, bytes(u, 2 * n)?).expect(sized)),
        2 => D::ImageRgb8(B::from_raw(w, h, bytes(u, 3 * n)?).expect(sized)),
        3 => D::ImageRgba8(B::from_raw(w, h, bytes(u, 4 * n)?).expect(sized)),
        _ => {
            let px = bytes(u, 2 * n)?
                .chunks(2)
                .map(|c| u16::from_le_bytes([c[0], c[1]]))
                .collect();
            D::ImageLuma16(B::from_raw(w, h, px).expect(sized))
        }
    };
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png)
        .expect("encoding a PNG in memory");
    Ok(out.into_inner())
}

/// An image file's bytes: PNM, PNG, a PNG corrupted, or raw bytes.
fn image_bytes(u: &mut Unstructured) -> Got<Vec<u8>> {
    Ok(match u.int_in_range(0u8..=3)? {
        0 => pnm(u)?,
        1 => png(u)?,
        2 => {
            let mut b = png(u)?;
            corrupt(u, &mut b)?;
            b
        }
        _ => u.arbitrary::<Vec<u8>>()?,
    })
}

/// The fields of a map_server YAML naming `image`, in some order, or raw text.
fn map_yaml(u: &mut Unstructured, image: &str) -> Got<String> {
    if u.ratio(1u8, 16)? {
        return u.arbitrary::<String>();
    }
    let mut lines = Vec::new();
    if u.ratio(15u8, 16)? {
        let v = match u.int_in_range(0u8..=7)? {
            0 => format!("\"{image}\""),
            1 => u.arbitrary::<&str>()?.to_string(),
            2 => "[1, 2]".to_string(),
            _ => image.to_string(),
        };
        lines.push(format!("image: {v}"));
    }
    let mut field = |u: &mut Unstructured, key: &str, common: &[&str]| -> Got<()> {
        if u.ratio(1u8, 20)? {
            return Ok(());
        }
        let v = if u.ratio(2u8, 3)? {
            (*u.choose(common)?).to_string()
        } else {
            number(u)?
        };
        lines.push(format!("{key}: {v}"));
        Ok(())
    };
    field(u, "resolution", &["0.05", "1", "0.5", "0.1"])?;
    field(u, "negate", &["0", "1", "true", "false"])?;
    field(u, "occupied_thresh", &["0.65", "0.9", "1"])?;
    field(u, "free_thresh", &["0.25", "0.196", "0"])?;
    field(
        u,
        "mode",
        &["trinary", "scale", "raw", "Scale", "RAW", "\"raw\""],
    )?;
    if u.ratio(19u8, 20)? {
        let n = if u.ratio(7u8, 8)? {
            3
        } else {
            u.int_in_range(0usize..=5)?
        };
        let parts = (0..n)
            .map(|i| {
                if i == 2 && u.ratio(3u8, 4)? {
                    Ok("0.0".to_string())
                } else if u.ratio(1u8, 2)? {
                    Ok(u.int_in_range(-20i32..=20)?.to_string())
                } else {
                    number(u)
                }
            })
            .collect::<Got<Vec<_>>>()?;
        lines.push(format!("origin: [{}]", parts.join(", ")));
    }
    if !lines.is_empty() {
        let k = u.choose_index(lines.len())?;
        lines.rotate_left(k);
    }
    if u.ratio(1u8, 8)? {
        lines.push(u.arbitrary::<String>()?);
    }
    Ok(lines.join("\n"))
}

/// The promises of an accepted grid: a value a cell, each in −1..=100.
fn check_grid(g: &OccupancyGrid) {
    assert_eq!(g.data().len(), g.spec().cells(), "a value a cell");
    assert!(
        g.data().iter().all(|v| (-1..=100).contains(v)),
        "values in −1..=100"
    );
}

/// map_server YAML + PGM/PNG: what is read, written back in raw mode, reads back equal.
pub fn map_server(data: &[u8]) {
    in_dir(|dir| {
        let mut u = Unstructured::new(data);
        let name = *u.choose(&["m.pgm", "m.png", "m.pgm", "m.png", "m.jpg", "m"])?;
        let img = image_bytes(&mut u)?;
        let yaml = map_yaml(&mut u, name)?;
        write(&dir.join(name), &img);
        write(&dir.join("m.yaml"), yaml.as_bytes());
        let Ok(grid) = formats::read_geometric_map(&dir.join("m.yaml")) else {
            return Ok(());
        };
        check_grid(&grid);
        let spec = grid.spec();
        let o = spec.origin();
        let mut meta = map_server::MapYaml::new(dir.join("back.png"), spec.resolution(), o);
        meta.mode = map_server::MapMode::Raw;
        let back = dir.join("back.yaml");
        map_server::write(&back, &meta, &grid, "").expect("writing an accepted map back");
        let again = map_server::read(&back).expect("reading back what amg wrote");
        assert_eq!(again, grid, "a map written back reads back equal");
        Ok(())
    })
}

/// A Moving AI `.map`: what is read, written back, reads back equal.
pub fn movingai(data: &[u8]) {
    in_dir(|dir| {
        let mut u = Unstructured::new(data);
        let text = if u.ratio(1u8, 8)? {
            u.arbitrary::<Vec<u8>>()?
        } else {
            let eol = if u.ratio(1u8, 4)? { "\r\n" } else { "\n" };
            let kind = *u.choose(&["octile", "octile", "octile", "tile", ""])?;
            let (h, w) = (dim(&mut u)?, dim(&mut u)?);
            let mut t = format!("type {kind}{eol}height {h}{eol}width {w}{eol}map{eol}");
            let (hn, wn) = (
                h.parse::<usize>().unwrap_or(3).min(40),
                w.parse::<usize>().unwrap_or(3).min(40),
            );
            for _ in 0..hn + usize::from(u.ratio(1u8, 8)?) {
                let wn = if u.ratio(1u8, 16)? { wn + 1 } else { wn };
                for _ in 0..wn {
                    t.push(*u.choose(&['.', '.', '@', 'G', 'S', 'O', 'T', 'W', ' ', 'x'])?);
                }
                t.push_str(eol);
            }
            t.into_bytes()
        };
        let res = *u.choose(&[1.0, 0.5, 0.05, 0.0, -1.0, f64::NAN, 1e-300, 1e300])?;
        write(&dir.join("m.map"), &text);
        let Ok(grid) = movingai::read(&dir.join("m.map"), res) else {
            return Ok(());
        };
        check_grid(&grid);
        movingai::write(&dir.join("back.map"), &grid).expect("writing an accepted map back");
        let again = movingai::read(&dir.join("back.map"), res).expect("reading back");
        assert_eq!(again, grid, "a map written back reads back equal");
        Ok(())
    })
}

/// A CSV of `columns` (some left out, others added, in any order, any case), rows of
/// fields made by `field(column)`, with comments and blank lines; or raw bytes.
fn csv(
    u: &mut Unstructured,
    columns: &[&str],
    field: impl Fn(&mut Unstructured, &str) -> Got<String>,
) -> Got<Vec<u8>> {
    if u.ratio(1u8, 10)? {
        return u.arbitrary::<Vec<u8>>();
    }
    let mut head: Vec<String> = columns
        .iter()
        .filter_map(|c| match u.int_in_range(0u8..=19) {
            Ok(0) => None,
            Ok(1) => Some(Ok(c.to_ascii_uppercase())),
            Ok(_) => Some(Ok(c.to_string())),
            Err(e) => Some(Err(e)),
        })
        .collect::<Got<_>>()?;
    if u.ratio(1u8, 8)? {
        head.push((*u.choose(&["extra", "x", "", "#t"])?).to_string());
    }
    if !head.is_empty() {
        let k = u.choose_index(head.len())?;
        head.rotate_left(k);
    }
    let mut out = observations::line_bytes(&head);
    for _ in 0..u.int_in_range(0u8..=12)? {
        match u.int_in_range(0u8..=19)? {
            0 => out.extend(b"# a comment, with a comma\n"),
            1 => out.extend(b"\n"),
            2 => out.extend(u.arbitrary::<&[u8]>()?),
            _ => {
                let n = if u.ratio(1u8, 16)? {
                    head.len() + 1
                } else {
                    head.len()
                };
                let mut row = Vec::with_capacity(n);
                for i in 0..n {
                    row.push(field(u, head.get(i).map_or("", String::as_str))?);
                }
                if u.ratio(1u8, 8)? {
                    out.extend(row.join(",").bytes());
                    out.push(b'\n');
                } else {
                    out.extend(observations::line_bytes(&row));
                }
            }
        }
    }
    Ok(out)
}

/// A field of an observations CSV's column.
fn answer_field(u: &mut Unstructured, column: &str) -> Got<String> {
    match column.to_ascii_lowercase().as_str() {
        "label" => Ok((*u.choose(&[
            "crowd", "free", "1", "0", "unknown", "CROWD", " free ", "1.0", "yes", "",
        ])?)
        .to_string()),
        "layer" | "image" | "raw" if u.ratio(1u8, 2)? => Ok(u.arbitrary::<String>()?),
        "weight" if u.ratio(1u8, 2)? => Ok((*u.choose(&["1", "2", "0.5", "0", "-1"])?).into()),
        _ => number(u),
    }
}

/// Observations keep every field through a write and a read (`line` aside).
fn same_answers(a: &[Observation], b: &[Observation]) -> bool {
    let key = |o: &Observation| {
        (
            o.x.to_bits(),
            o.y.to_bits(),
            o.label,
            o.t.map(f64::to_bits),
            o.yaw.map(f64::to_bits),
            o.layer.clone(),
            o.weight.to_bits(),
            o.image.clone(),
            o.raw.clone(),
        )
    };
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| key(x) == key(y))
}

/// The observations CSV (`amg label`'s output, `amg live`'s journal): what is read,
/// written back, reads back equal in every field.
pub fn observations(data: &[u8]) {
    in_dir(|dir| {
        let mut u = Unstructured::new(data);
        let text = csv(&mut u, &observations::COLUMNS, answer_field)?;
        write(&dir.join("o.csv"), &text);
        let Ok(obs) = observations::read(&dir.join("o.csv")) else {
            return Ok(());
        };
        for o in &obs {
            assert!(o.x.is_finite() && o.y.is_finite() && o.weight > 0.0);
        }
        observations::write(&dir.join("back.csv"), &obs).expect("writing answers back");
        let again = observations::read(&dir.join("back.csv")).expect("reading back");
        assert!(
            same_answers(&again, &obs),
            "answers written back read back equal:\n{obs:?}\n{again:?}"
        );
        Ok(())
    })
}

/// Times strictly rising, as the poses and frames readers promise.
fn rising(t: impl Iterator<Item = f64>) -> bool {
    let t: Vec<f64> = t.collect();
    t.iter().all(|v| v.is_finite()) && t.windows(2).all(|w| w[0] < w[1])
}

/// The poses CSV of `amg label`.
pub fn poses(data: &[u8]) {
    in_dir(|dir| {
        let mut u = Unstructured::new(data);
        let text = csv(&mut u, &["t", "x", "y", "yaw"], |u, _| number(u))?;
        write(&dir.join("p.csv"), &text);
        if let Ok(p) = trajectory::read_poses(&dir.join("p.csv")) {
            assert!(p.len() >= 2 && rising(p.iter().map(|p| p.t)));
        }
        Ok(())
    })
}

/// The frames CSV of `amg label`.
pub fn frames(data: &[u8]) {
    in_dir(|dir| {
        let mut u = Unstructured::new(data);
        let text = csv(&mut u, &["t", "image"], |u, c| {
            if c == "image" && u.ratio(3u8, 4)? {
                Ok(format!("f{}.jpg", u.int_in_range(0u8..=9)?))
            } else {
                number(u)
            }
        })?;
        write(&dir.join("f.csv"), &text);
        if let Ok(f) = trajectory::read_frames(&dir.join("f.csv")) {
            assert!(!f.is_empty() && rising(f.iter().map(|f| f.t)));
            assert!(f.iter().all(|f| !f.name.is_empty()));
        }
        Ok(())
    })
}

/// The ETH/UCY tracks: frames in order, each pedestrian once a frame, times rising from 0.
pub fn tracks(data: &[u8]) {
    in_dir(|dir| {
        let mut u = Unstructured::new(data);
        let dt = *u.choose(&[0.4, 0.4, 0.1, 0.0, -0.4, f64::NAN, f64::INFINITY, 1e-300])?;
        let text = if u.ratio(1u8, 8)? {
            u.arbitrary::<Vec<u8>>()?
        } else {
            let mut t = String::new();
            let mut frame = 0i64;
            for _ in 0..u.int_in_range(0u8..=24)? {
                frame += i64::from(u.int_in_range(0u8..=12)?) - i64::from(u.ratio(1u8, 16)?);
                let f = if u.ratio(15u8, 16)? {
                    format!("{frame}.0")
                } else {
                    number(&mut u)?
                };
                let id = if u.ratio(7u8, 8)? {
                    u.int_in_range(0u8..=5)?.to_string()
                } else {
                    number(&mut u)?
                };
                let sep = *u.choose(&["\t", " ", "  ", "\t "])?;
                let (x, y) = (number(&mut u)?, number(&mut u)?);
                t.push_str(&[f, id, x, y].join(sep));
                if u.ratio(1u8, 16)? {
                    t.push_str(" 7");
                }
                t.push_str(if u.ratio(1u8, 8)? { "\r\n" } else { "\n" });
            }
            t.into_bytes()
        };
        write(&dir.join("t.txt"), &text);
        let Ok(tr) = Tracks::read(&dir.join("t.txt"), dt) else {
            return Ok(());
        };
        assert!(!tr.frames.is_empty() && tr.frames[0].t == 0.0);
        assert!(tr.frames.windows(2).all(|w| w[0].frame < w[1].frame));
        assert!(tr.frames.windows(2).all(|w| w[0].t <= w[1].t));
        for f in &tr.frames {
            let mut ids: Vec<u32> = f.people.iter().map(|p| p.0).collect();
            ids.sort_unstable();
            assert!(ids.windows(2).all(|w| w[0] < w[1]), "each pedestrian once");
        }
        let (_, _, _, _) = (tr.duration(), tr.rows(), tr.pedestrians(), tr.extent());
        Ok(())
    })
}

/// A `.npy`: magic, version, a header dict from the lexicon (dtype, order, shape), data.
fn npy_bytes(u: &mut Unstructured) -> Got<Vec<u8>> {
    if u.ratio(1u8, 10)? {
        return u.arbitrary::<Vec<u8>>();
    }
    let descr = *u.choose(&[
        "<f8", "<f8", "<f4", ">f8", ">f4", "<i4", "|u1", "<c16", "<f2", "f8", "",
    ])?;
    let fortran = *u.choose(&["False", "True", "0", "None"])?;
    let dims: Vec<String> = (0..u.int_in_range(0u8..=3)?)
        .map(|_| {
            if u.ratio(7u8, 8)? {
                Ok(u.int_in_range(0u32..=6)?.to_string())
            } else {
                number(u)
            }
        })
        .collect::<Got<_>>()?;
    let shape = match dims.len() {
        1 => format!("({},)", dims[0]),
        _ => format!("({})", dims.join(", ")),
    };
    let mut dict =
        format!("{{'descr': '{descr}', 'fortran_order': {fortran}, 'shape': {shape}, }}");
    if u.ratio(1u8, 16)? {
        dict = u.arbitrary::<String>()?;
    }
    let major = *u.choose(&[1u8, 1, 2, 3, 0, 9])?;
    let prefix = 6 + 2 + if major == 1 { 2 } else { 4 };
    let total = (prefix + dict.len() + 1).div_ceil(64) * 64;
    let pad = total - prefix - 1 - dict.len();
    let header_len = pad + dict.len() + 1;
    let mut out = b"\x93NUMPY".to_vec();
    out.extend([major, 0]);
    if major == 1 {
        out.extend((header_len as u16).to_le_bytes());
    } else {
        out.extend((header_len as u32).to_le_bytes());
    }
    out.extend(dict.bytes());
    out.extend(std::iter::repeat_n(b' ', pad));
    out.push(b'\n');
    let cells = dims
        .iter()
        .map(|d| d.parse::<usize>().unwrap_or(1))
        .fold(1usize, usize::saturating_mul);
    let size = if descr.ends_with('4') { 4 } else { 8 };
    let n = if u.ratio(3u8, 4)? {
        cells.saturating_mul(size)
    } else {
        u.int_in_range(0usize..=64)?
    };
    out.extend(bytes(u, n)?);
    Ok(out)
}

/// A `.npy` array: what is read, written back, reads back bit for bit.
pub fn npy(data: &[u8]) {
    in_dir(|dir| {
        let mut u = Unstructured::new(data);
        write(&dir.join("a.npy"), &npy_bytes(&mut u)?);
        let Ok((h, w, v)) = npy::read(&dir.join("a.npy")) else {
            return Ok(());
        };
        assert_eq!(v.len(), h * w);
        npy::write(&dir.join("back.npy"), h, w, &v).expect("writing an array back");
        let (h2, w2, v2) = npy::read(&dir.join("back.npy")).expect("reading back");
        assert_eq!((h2, w2), (h, w));
        assert!(v.iter().zip(&v2).all(|(a, b)| a.to_bits() == b.to_bits()));
        Ok(())
    })
}

/// An amg layer (`amg map`'s output, `amg cost`'s input): a map_server YAML with an
/// `amg_layer` block naming its `.npy` mean and variance.
pub fn layer(data: &[u8]) {
    in_dir(|dir| {
        let mut u = Unstructured::new(data);
        let mut yaml = map_yaml(&mut u, "l.pgm")?;
        write(&dir.join("l.pgm"), &image_bytes(&mut u)?);
        let (w, h) = (dim(&mut u)?, dim(&mut u)?);
        yaml.push_str(&format!(
            "\namg_layer:\n  name: crowd\n  width: {w}\n  height: {h}\n  mean: m.npy\n"
        ));
        if u.ratio(3u8, 4)? {
            yaml.push_str("  variance: v.npy\n");
        }
        if u.ratio(1u8, 4)? {
            yaml.push_str(&format!("  observations: {}\n", number(&mut u)?));
        }
        if u.ratio(1u8, 4)? {
            yaml.push_str(&format!("  at: {}\n", number(&mut u)?));
        }
        write(&dir.join("l.yaml"), yaml.as_bytes());
        write(&dir.join("m.npy"), &npy_bytes(&mut u)?);
        write(&dir.join("v.npy"), &npy_bytes(&mut u)?);
        let Ok(l) = layer::read(&dir.join("l.yaml")) else {
            return Ok(());
        };
        assert_eq!(l.mean.len(), l.grid.cells());
        if let Some(v) = &l.variance {
            assert_eq!(v.len(), l.grid.cells());
        }
        Ok(())
    })
}

pub use live::live_rpc;
pub use ros::ros_msg;

mod live {
    use super::*;
    use crate::live_rpc::{Journal, Live};
    use amg_engine::backend::CpuBackend;
    use amg_engine::gp::{GpHyper, PredictMode};
    use amg_engine::kernel::TimeKernel;
    use amg_engine::session::{self, LayerSpec, Session, SessionParams};
    use amg_engine::{GridSpec, formats::OccupancyGrid};
    use serde_json::{Value, json};

    /// The map behind the protocol: 24×16 cells of 0.5 m, a wall with a gap.
    fn session(u: &mut Unstructured) -> Got<(Session, usize)> {
        let spec = GridSpec::new(24, 16, 0.5, [0.0, 0.0]).expect("a small grid");
        let occ = OccupancyGrid::from_blocks(spec, 0.3, &[[5.0, 0.0, 5.5, 5.0]]);
        let mut s = Session::new(&occ, SessionParams::default(), Box::new(CpuBackend))
            .expect("a session on a small map");
        let hyper = GpHyper {
            time_kernel: *u.choose(&[TimeKernel::Static, TimeKernel::Gaussian])?,
            time_scale: *u.choose(&[480.0, 30.0, 1e-3])?,
            ..GpHyper::default()
        };
        let mut spec = LayerSpec::new("crowd", hyper);
        spec.mode = *u.choose(&[
            PredictMode::default(),
            PredictMode::Exact,
            PredictMode::Compact { tolerance: 0.1 },
        ])?;
        let layer = s.add_gp_layer(spec);
        Ok((s, layer))
    }

    /// A JSON number: mostly inside the 12 m × 8 m map, sometimes anything.
    fn coordinate(u: &mut Unstructured, span: f64) -> Got<Value> {
        Ok(match u.int_in_range(0u8..=15)? {
            0 => json!(u.arbitrary::<f64>()?),
            1 => json!(u.arbitrary::<i64>()?),
            2 => json!(null),
            3 => json!("3"),
            4 => json!(*u.choose(&[-0.0, 1e300, -1e-300, 12.0, 8.0, 11.999, 0.25])?),
            _ => json!(f64::from(u.int_in_range(0u32..=1000)?) / 1000.0 * span),
        })
    }

    /// Answer times rising 3 s apart mostly, sometimes jumping or going back.
    fn time(u: &mut Unstructured, clock: &mut f64) -> Got<Value> {
        Ok(match u.int_in_range(0u8..=15)? {
            0 => json!(null),
            1 => json!(u.arbitrary::<f64>()?),
            2 => json!(*u.choose(&[1e18, 1.7e9, -1e9, 1e300, 0.0, 604_800.0, 604_801.0])?),
            3 => Value::String("now".into()),
            _ => {
                *clock += f64::from(u.int_in_range(0u8..=6)?);
                json!(*clock)
            }
        })
    }

    fn answer(u: &mut Unstructured, clock: &mut f64) -> Got<Value> {
        let mut a = serde_json::Map::new();
        for (key, v) in [
            ("x", coordinate(u, 12.0)?),
            ("y", coordinate(u, 8.0)?),
            (
                "label",
                match u.int_in_range(0u8..=9)? {
                    0 => json!(1),
                    1 => json!(0.5),
                    2 => json!("unknown"),
                    3 => json!(true),
                    4 => json!(null),
                    5 | 6 => json!("free"),
                    _ => json!("crowd"),
                },
            ),
            ("t", time(u, clock)?),
        ] {
            if u.ratio(15u8, 16)? {
                a.insert(key.into(), v);
            }
        }
        Ok(if u.ratio(31u8, 32)? {
            Value::Object(a)
        } else {
            json!([1, 2])
        })
    }

    /// One request object: every method, with params right, wrong or missing.
    fn request(u: &mut Unstructured, dir: &Path, clock: &mut f64, id: &mut i64) -> Got<Value> {
        let (method, params) = match u.int_in_range(0u8..=9)? {
            0..=3 => {
                let answers = (0..u.int_in_range(0u8..=4)?)
                    .map(|_| answer(u, clock))
                    .collect::<Got<Vec<_>>>()?;
                let mut p = json!({ "answers": answers });
                if u.ratio(1u8, 8)? {
                    p["accept_time_jump"] =
                        json!(*u.choose(&[json!(true), json!(false), json!(1)])?);
                }
                ("observe", p)
            }
            4..=6 => {
                let point = |u: &mut Unstructured| -> Got<Value> {
                    Ok(if u.ratio(15u8, 16)? {
                        json!([coordinate(u, 12.0)?, coordinate(u, 8.0)?])
                    } else {
                        json!(*u.choose(&[json!([1]), json!("a"), json!([1, 2, 3])])?)
                    })
                };
                let mut p = json!({ "start": point(u)?, "goal": point(u)? });
                if u.ratio(1u8, 3)? {
                    p["t"] = time(u, clock)?;
                }
                ("plan", p)
            }
            7 => ("status", json!({})),
            8 => (
                "save",
                json!({ "prefix": *u.choose(&[
                    json!(dir.join("s").display().to_string()),
                    json!(dir.join("no/such/folder/s").display().to_string()),
                    json!(""),
                    json!(3),
                ])? }),
            ),
            _ => (*u.choose(&["Observe", "", "rpc.discover"])?, json!({})),
        };
        *id += 1;
        let mut r = json!({ "jsonrpc": "2.0", "id": *id, "method": method, "params": params });
        match u.int_in_range(0u8..=31)? {
            0 => {
                r.as_object_mut().map(|o| o.remove("id"));
            }
            1 => r["params"] = json!([1]),
            2 => r["jsonrpc"] = json!("1.0"),
            3 => r["id"] = json!({ "a": 1 }),
            4 => {
                r.as_object_mut().map(|o| o.remove("params"));
            }
            5 => r["method"] = json!(7),
            _ => {}
        }
        Ok(r)
    }

    /// The JSON-RPC protocol of `amg live` on a session with a journal: requests of every
    /// method, batches, notifications and lines that are not JSON. Every response is a
    /// JSON-RPC 2.0 object or a batch of them; the session holds what the journal holds,
    /// in order; a session restarted on the journal holds the same.
    pub fn live_rpc(data: &[u8]) {
        in_dir(|dir| {
            let mut u = Unstructured::new(data);
            let (mut s, layer) = session(&mut u)?;
            let journal_path = dir.join("journal.csv");
            let journal =
                Journal::open_and_replay(&mut s, layer, &journal_path, "fuzz").expect("a journal");
            s.set_time_jump_limit(Some(session::DEFAULT_TIME_JUMP_S))
                .expect("a limit");
            let mut live = Live::new(s, layer, Some(journal));
            let mut input = Vec::new();
            let (mut clock, mut id) = (0.0, 0i64);
            for _ in 0..u.int_in_range(0u8..=16)? {
                match u.int_in_range(0u8..=15)? {
                    0 => {
                        // Raw bytes as a line (none that could name a file to write).
                        let line: Vec<u8> = u
                            .arbitrary::<&[u8]>()?
                            .iter()
                            .copied()
                            .filter(|b| *b != b'\n')
                            .collect();
                        if !line.windows(4).any(|w| w == b"save") {
                            input.extend(line);
                        }
                    }
                    1 => {
                        let batch = (0..u.int_in_range(0u8..=3)?)
                            .map(|_| request(&mut u, dir, &mut clock, &mut id))
                            .collect::<Got<Vec<_>>>()?;
                        input.extend(serde_json::to_vec(&batch).expect("JSON"));
                    }
                    2 => input.extend(b"   "),
                    _ => input.extend(
                        serde_json::to_vec(&request(&mut u, dir, &mut clock, &mut id)?)
                            .expect("JSON"),
                    ),
                }
                input.push(b'\n');
            }
            let mut out = Vec::new();
            live.serve(&mut input.as_slice(), &mut out)
                .expect("serving from memory");
            for line in out.split(|b| *b == b'\n').filter(|l| !l.is_empty()) {
                let v: Value = serde_json::from_slice(line).expect("a response is JSON");
                let all = match &v {
                    Value::Array(items) => items.iter().collect(),
                    one => vec![one],
                };
                for r in all {
                    assert_eq!(r["jsonrpc"], "2.0", "a JSON-RPC 2.0 response: {r}");
                    assert!(r.get("result").is_some() != r.get("error").is_some());
                }
            }
            let held = live.session().answers(layer).expect("the layer").to_vec();
            let journalled = observations::read(&journal_path).expect("the journal reads");
            let key =
                |o: &Observation| (o.x.to_bits(), o.y.to_bits(), o.label, o.t.map(f64::to_bits));
            let keys = |v: &[Observation]| v.iter().map(key).collect::<Vec<_>>();
            assert_eq!(
                keys(&held),
                keys(&journalled),
                "the session holds the journal"
            );
            drop(live);
            let mut u = Unstructured::new(data);
            let (mut again, layer) = session(&mut u)?;
            Journal::open_and_replay(&mut again, layer, &journal_path, "fuzz")
                .expect("the journal replays");
            let replayed = again.answers(layer).expect("the layer").to_vec();
            assert_eq!(
                keys(&replayed),
                keys(&held),
                "a restart holds the same answers"
            );
            Ok(())
        })
    }
}

mod ros {
    use amg_ros::msg;
    use cdr_encoding::{from_bytes, to_vec};
    use serde::{Serialize, de::DeserializeOwned};

    /// Decodes `payload` as `M` in the byte order the encapsulation names (as RustDDS's
    /// CDR adapter does for `amg ros`); what decodes encodes again to bytes that decode
    /// and encode to the same bytes.
    fn round_trip<M: Serialize + DeserializeOwned>(little: bool, payload: &[u8]) -> Option<M> {
        use byteorder::{BigEndian as Be, LittleEndian as Le};
        let decoded: M = if little {
            from_bytes::<M, Le>(payload).ok()?.0
        } else {
            from_bytes::<M, Be>(payload).ok()?.0
        };
        let once = to_vec::<M, Le>(&decoded).expect("encoding a decoded message");
        let again: M = from_bytes::<M, Le>(&once)
            .expect("decoding what was encoded")
            .0;
        let twice = to_vec::<M, Le>(&again).expect("encoding it again");
        assert_eq!(once, twice, "a decoded message encodes to the same bytes");
        Some(decoded)
    }

    /// The ROS 2 messages `amg ros` reads: the answers (PointStamped), the robot's pose
    /// (PoseStamped, PoseWithCovarianceStamped, Odometry), the goal (PoseStamped) and the
    /// camera (CompressedImage), after a 4-byte encapsulation header.
    pub fn ros_msg(data: &[u8]) {
        let [kind, _, rep, _, payload @ ..] = data else {
            return;
        };
        let little = rep & 1 == 1;
        match kind % 5 {
            0 => {
                if let Some(m) = round_trip::<msg::PointStamped>(little, payload) {
                    let _ = m.header.stamp.secs();
                }
            }
            1 => {
                if let Some(m) = round_trip::<msg::PoseStamped>(little, payload) {
                    let _ = (m.header.stamp.secs(), m.pose.orientation.yaw());
                }
            }
            2 => {
                if let Some(m) = round_trip::<msg::PoseWithCovarianceStamped>(little, payload) {
                    let _ = m.pose.pose.orientation.yaw();
                }
            }
            3 => {
                if let Some(m) = round_trip::<msg::Odometry>(little, payload) {
                    let _ = m.pose.pose.orientation.yaw();
                }
            }
            _ => {
                let _ = round_trip::<msg::CompressedImage>(little, payload);
            }
        }
    }
}
