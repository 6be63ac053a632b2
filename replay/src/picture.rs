//! The replay's pictures: a scene (the true density of the evaluation window beside the
//! crowd map the robot planned on at departure, both with the routes as driven) and the
//! trade-off plot of exposure against length over the settings tried.

use super::{Drive, Prepared};
use amg_engine::gp::GpLayer;
use amg_engine::render::{
    BAR, GAP, Scale, disc, draw_text, draw_text_right, line, panel, scale_bar, text_scale,
    text_width,
};
use image::{Rgb, RgbImage};

const SHORTEST: Rgb<u8> = Rgb([255, 255, 255]);
const DRIVEN: Rgb<u8> = Rgb([0, 230, 255]);
const TRACK: Rgb<u8> = Rgb([120, 150, 255]);
const BLACK: Rgb<u8> = Rgb([0, 0, 0]);

/// The scene's picture: left, the true density of the evaluation window (people within
/// the exposure radius, on average; inferno from 0 to its peak on a square-root scale)
/// with the pedestrians'
/// tracks over the drive; right, the crowd map planned on at departure (the mean,
/// inferno 0 → 1). On both: the shortest route (white) and `name`'s route as driven
/// (cyan), start (green) and goal (red); obstacles grey; a legend and a scale bar.
pub fn scene_image(
    prep: &Prepared,
    shortest: &Drive,
    driven: &Drive,
    map: Option<&GpLayer>,
    name: &str,
) -> RgbImage {
    let grid = prep.scene.spec();
    let occ = Some(&prep.scene.occupancy);
    let scale = Scale::for_grid(grid);
    let (pw, ph, px_per_m) = scale.panel(grid);
    let ts = text_scale(2 * pw + GAP);
    let title_h = 9 * ts + 4;
    let legend_h = 4 * (9 * ts + 2) + 6;
    let mut img = RgbImage::from_pixel(
        2 * pw + GAP,
        title_h + ph + BAR + 2 + legend_h,
        Rgb([255, 255, 255]),
    );
    let mut body = RgbImage::from_pixel(2 * pw + GAP, ph + BAR + 2, Rgb([255, 255, 255]));
    // On a square-root scale: a group standing still would otherwise leave the walkways
    // black beside it.
    let peak = prep.density.iter().cloned().fold(0.0, f64::max).max(1e-9);
    panel(
        &mut body,
        0,
        grid,
        |i| prep.density[i].max(0.0).sqrt(),
        0.0,
        peak.sqrt(),
        colorous::INFERNO,
        occ,
        scale,
    );
    panel(
        &mut body,
        pw + GAP,
        grid,
        |i| map.map_or(0.0, |m| m.mean[i]),
        0.0,
        1.0,
        colorous::INFERNO,
        occ,
        scale,
    );
    let o = grid.origin();
    let to_px = |x0: u32, p: [f64; 2]| {
        (
            x0 as f64 + (p[0] - o[0]) * px_per_m,
            ph as f64 - (p[1] - o[1]) * px_per_m,
        )
    };
    // The pedestrians over the drive (the longer of the two), on the density.
    let (t0, t1) = (
        shortest.samples[0].0,
        shortest
            .samples
            .last()
            .map_or(0.0, |s| s.0)
            .max(driven.samples.last().map_or(0.0, |s| s.0)),
    );
    let frames: Vec<_> = prep
        .scene
        .tracks
        .frames
        .iter()
        .filter(|f| f.t >= t0 && f.t <= t1)
        .collect();
    for w in frames.windows(2) {
        for (id, p) in &w[1].people {
            if let Some((_, q)) = w[0].people.iter().find(|(i, _)| i == id) {
                line(&mut body, to_px(0, *q), to_px(0, *p), 0.5, TRACK);
            }
        }
    }
    let thick = (pw.max(ph) as f64 / 300.0).clamp(1.0, 3.0);
    for x0 in [0, pw + GAP] {
        for (d, c) in [(shortest, SHORTEST), (driven, DRIVEN)] {
            for w in d.samples.windows(2) {
                line(&mut body, to_px(x0, w[0].1), to_px(x0, w[1].1), thick, c);
            }
        }
        let r = (pw.max(ph) as f64 / 70.0).clamp(4.0, 9.0);
        if let (Some(s), Some(g)) = (driven.samples.first(), driven.samples.last()) {
            let (sx, sy) = to_px(x0, s.1);
            let (gx, gy) = to_px(x0, g.1);
            disc(&mut body, sx, sy, r, Rgb([0, 170, 60]), BLACK);
            disc(&mut body, gx, gy, r, Rgb([220, 30, 30]), BLACK);
        }
    }
    image::imageops::overlay(&mut img, &body, 0, title_h as i64);
    // Titles, the bars' ranges and the legend.
    let scene = prep.scene.name.to_uppercase();
    draw_text(
        &mut img,
        0,
        1,
        &format!("{scene}: TRUE DENSITY, DRIVES"),
        ts,
        BLACK,
    );
    let depart = driven.samples[0].0;
    draw_text(
        &mut img,
        pw + GAP,
        1,
        &format!("CROWD MAP AT {depart:.0} S"),
        ts,
        BLACK,
    );
    let y0 = title_h + ph + BAR + 4;
    draw_text(
        &mut img,
        0,
        y0,
        "PEOPLE WITHIN 1 M (SQRT SCALE) 0",
        ts,
        BLACK,
    );
    draw_text_right(&mut img, pw, y0, &format!("{peak:.2}"), ts, BLACK);
    draw_text(&mut img, pw + GAP, y0, "CROWD MEAN 0", ts, BLACK);
    draw_text_right(&mut img, 2 * pw + GAP, y0, "1", ts, BLACK);
    let y1 = y0 + 9 * ts + 2;
    let (mut x, mut ky) = (0, y1);
    let keys = [
        (
            SHORTEST,
            format!(
                "SHORTEST {:.1} M, {:.1} PERSON-S",
                shortest.length, shortest.exposure
            ),
        ),
        (
            DRIVEN,
            format!(
                "{} {:.1} M, {:.1} PERSON-S",
                name.to_uppercase(),
                driven.length,
                driven.exposure
            ),
        ),
        (TRACK, "PEDESTRIANS".to_string()),
    ];
    for (c, label) in &keys {
        // A key that does not fit the row starts the next.
        if x > 0 && x + 14 * ts + text_width(label, ts) > img.width() {
            (x, ky) = (0, ky + 9 * ts + 2);
        }
        for dx in 0..12 * ts {
            for dy in 0..3 * ts {
                img.put_pixel(x + dx, ky + 2 * ts + dy, *c);
            }
        }
        for dx in 0..12 * ts {
            // A dark edge so the white key shows on white.
            img.put_pixel(x + dx, ky + 2 * ts, BLACK);
            img.put_pixel(x + dx, ky + 5 * ts - 1, BLACK);
        }
        draw_text(&mut img, x + 14 * ts, ky, label, ts, BLACK);
        x += 14 * ts + text_width(label, ts) + 8 * ts;
    }
    let y2 = ky + 9 * ts + 2;
    let x2 = draw_keys_start_goal(&mut img, y2, ts);
    scale_bar(&mut img, x2 + 10 * ts, y2, px_per_m, ts);
    img
}

/// The start and goal markers of the legend; returns the width used.
fn draw_keys_start_goal(img: &mut RgbImage, y: u32, ts: u32) -> u32 {
    let r = (4 * ts) as f64;
    let mut x = r as u32 + 1;
    for (c, label) in [(Rgb([0, 170, 60]), "START"), (Rgb([220, 30, 30]), "GOAL")] {
        if y + 8 * ts >= img.height() {
            break;
        }
        disc(img, x as f64, (y + 4 * ts) as f64, r, c, BLACK);
        draw_text(img, x + r as u32 + 3 * ts, y + ts / 2, label, ts, BLACK);
        x += r as u32 * 2 + 10 * ts + text_width(label, ts);
    }
    x
}

/// A round tick step for a span: 1, 2 or 5 × 10ⁿ giving about five ticks.
fn tick_step(span: f64) -> f64 {
    let raw = span / 5.0;
    let p = 10f64.powf(raw.log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|m| m * p)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * p)
}

/// Exposure against length for every setting: `(name, length ratio, exposure ratio)`,
/// each a labelled dot; the shortest route is (1, 1); the dashed box is the issue's
/// target (≤ 0.45× exposure at ≤ 1.12× length).
pub fn tradeoff_plot(points: &[(String, f64, f64)]) -> RgbImage {
    let (w, h) = (1100u32, 760u32);
    let ts = 2u32;
    let (left, right, top, bottom) = (90u32, 360u32, 56u32, 70u32);
    let mut img = RgbImage::from_pixel(w, h, Rgb([255, 255, 255]));
    let (mut x0, mut x1, mut y0, mut y1) = (1.0f64, 1.12f64, 0.3f64, 1.0f64);
    for (_, l, e) in points {
        (x0, x1, y0, y1) = (x0.min(*l), x1.max(*l), y0.min(*e), y1.max(*e));
    }
    // Room around the extremes, so no dot sits on a frame.
    let (x0, x1, y0, y1) = (x0 - 0.01, x1 + 0.01, y0 - 0.03, y1 + 0.03);
    let (xs, ys) = (tick_step(x1 - x0), tick_step(y1 - y0));
    let (x0, x1) = ((x0 / xs).floor() * xs, (x1 / xs).ceil() * xs);
    let (y0, y1) = ((y0 / ys).floor() * ys, (y1 / ys).ceil() * ys);
    let (pw, ph) = ((w - left - right) as f64, (h - top - bottom) as f64);
    let px = |l: f64| left as f64 + (l - x0) / (x1 - x0) * pw;
    let py = |e: f64| top as f64 + (y1 - e) / (y1 - y0) * ph;
    let grey = Rgb([215, 215, 215]);
    let mut t = x0;
    while t <= x1 + 1e-9 {
        line(&mut img, (px(t), py(y0)), (px(t), py(y1)), 0.5, grey);
        let label = format!("{t:.2}");
        let lx = (px(t) as u32).saturating_sub(text_width(&label, ts) / 2);
        draw_text(&mut img, lx, py(y0) as u32 + 6, &label, ts, BLACK);
        t += xs;
    }
    let mut t = y0;
    while t <= y1 + 1e-9 {
        line(&mut img, (px(x0), py(t)), (px(x1), py(t)), 0.5, grey);
        draw_text_right(
            &mut img,
            left - 6,
            py(t) as u32 - 7,
            &format!("{t:.2}"),
            ts,
            BLACK,
        );
        t += ys;
    }
    line(&mut img, (px(x0), py(y0)), (px(x1), py(y0)), 0.5, BLACK);
    line(&mut img, (px(x0), py(y0)), (px(x0), py(y1)), 0.5, BLACK);
    // The target box, dashed.
    let (bx, by) = (px(1.12), py(0.45));
    let dash = |img: &mut RgbImage, a: (f64, f64), b: (f64, f64)| {
        let n = (((b.0 - a.0).abs() + (b.1 - a.1).abs()) / 8.0)
            .ceil()
            .max(1.0) as usize;
        for k in (0..n).step_by(2) {
            let (s0, s1) = (k as f64 / n as f64, ((k + 1) as f64 / n as f64).min(1.0));
            let p0 = (a.0 + s0 * (b.0 - a.0), a.1 + s0 * (b.1 - a.1));
            let p1 = (a.0 + s1 * (b.0 - a.0), a.1 + s1 * (b.1 - a.1));
            line(img, p0, p1, 1.0, Rgb([0, 150, 0]));
        }
    };
    dash(&mut img, (px(x0), by), (bx, by));
    dash(&mut img, (bx, by), (bx, py(y0)));
    draw_text(
        &mut img,
        px(x0) as u32 + 6,
        by as u32 + 6,
        "TARGET",
        ts,
        Rgb([0, 120, 0]),
    );
    disc(&mut img, px(1.0), py(1.0), 7.0, SHORTEST, BLACK);
    draw_text(
        &mut img,
        px(1.0) as u32 + 10,
        py(1.0) as u32 - 7,
        "SHORTEST",
        ts,
        BLACK,
    );
    // Dots numbered, the numbers keyed on the right.
    for (k, (name, l, e)) in points.iter().enumerate() {
        let t10 = colorous::TABLEAU10[k % 10];
        let c = Rgb([t10.r, t10.g, t10.b]);
        let c = match name.as_str() {
            "paper" => Rgb([200, 0, 0]),
            "amg defaults" | "chosen" => Rgb([0, 110, 230]),
            n if n.starts_with("oracle") => Rgb([90, 90, 90]),
            _ => c,
        };
        disc(&mut img, px(*l), py(*e), 6.0, c, BLACK);
        let num = format!("{}", k + 1);
        draw_text(
            &mut img,
            px(*l) as u32 + 8,
            py(*e) as u32 + 2,
            &num,
            ts,
            BLACK,
        );
        // The key, in small print: `N NAME (EXPOSURE, LENGTH)` a row.
        let ky = top + k as u32 * 11;
        if ky + 10 < h {
            disc(
                &mut img,
                (w - right + 24) as f64,
                (ky + 3) as f64,
                4.0,
                c,
                BLACK,
            );
            let label = format!("{num} {} ({e:.2}, {l:.3})", name.to_uppercase());
            draw_text(&mut img, w - right + 32, ky, &label, 1, BLACK);
        }
    }
    draw_text(
        &mut img,
        left,
        6,
        "EXPOSURE AGAINST LENGTH, MEAN OVER SCENES (SHORTEST ROUTE = 1)",
        ts,
        BLACK,
    );
    let xl = "LENGTH / SHORTEST";
    draw_text(
        &mut img,
        left + (pw as u32 - text_width(xl, ts)) / 2,
        h - 30,
        xl,
        ts,
        BLACK,
    );
    draw_text(&mut img, 4, top - 26, "EXPOSURE / SHORTEST", ts, BLACK);
    img
}
