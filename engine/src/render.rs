//! PNG pictures of what was computed: a crowd layer as two panels side by side, the mean
//! (inferno, 0 → 1) and the standard deviation (viridis, 0 → σf), each with the
//! geometric map's occupied cells in grey, the observations marked (crowd: cyan disc
//! with a black ring; free: black disc with a white ring; unknown: grey) and a colour bar
//! underneath. Maps wider than [`MAX_PANEL`] cells are shown downsampled, maps narrower than
//! [`MIN_PANEL`] magnified.

use crate::formats::OccupancyGrid;
use crate::observation::{Label, Observation};
use crate::{Error, GridSpec, Result};
use image::{Rgb, RgbImage};
use std::path::Path;

/// The largest panel side, pixels: bigger maps are averaged down by an integer factor.
pub const MAX_PANEL: usize = 1600;
/// The smallest panel side, pixels: smaller maps are magnified by an integer factor.
pub const MIN_PANEL: usize = 480;

/// Cells per pixel as a fraction `down / up`, and the panel size: the drawing kit amg's
/// pictures are made with (panels, colour bars, text, scale bars, lines and discs), for
/// a picture of one's own in the same look (the crowd replay draws its scenes with it).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Scale {
    /// Cells averaged into a pixel along each axis.
    pub down: usize,
    /// Pixels a cell is magnified to along each axis.
    pub up: usize,
}

impl Scale {
    /// The scale of `grid`'s panels: averaged down past [`MAX_PANEL`] cells, magnified
    /// below [`MIN_PANEL`].
    pub fn for_grid(grid: &GridSpec) -> Self {
        let side = grid.width().max(grid.height());
        if side > MAX_PANEL {
            Scale {
                down: side.div_ceil(MAX_PANEL),
                up: 1,
            }
        } else {
            Scale {
                down: 1,
                up: (MIN_PANEL / side).max(1),
            }
        }
    }

    /// The pixels `cells` cells take.
    pub fn pixels(&self, cells: usize) -> usize {
        (cells * self.up).div_ceil(self.down)
    }

    /// A panel of `grid` in pixels, (width, height), and its pixels per metre.
    pub fn panel(&self, grid: &GridSpec) -> (u32, u32, f64) {
        (
            self.pixels(grid.width()) as u32,
            self.pixels(grid.height()) as u32,
            self.up as f64 / self.down as f64 / grid.resolution(),
        )
    }

    /// The cells a pixel covers along one axis.
    fn cells(&self, px: usize, cells: usize) -> std::ops::Range<usize> {
        let a = px * self.down / self.up;
        let b = ((px + 1) * self.down / self.up).max(a + 1).min(cells);
        a..b
    }
}
/// The gap between panels, pixels.
pub const GAP: u32 = 8;
/// The height of a panel's colour bar, pixels.
pub const BAR: u32 = 14;

pub(crate) fn colour(map: colorous::Gradient, t: f64) -> Rgb<u8> {
    let c = map.eval_continuous(if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    });
    Rgb([c.r, c.g, c.b])
}

/// Width in pixels of `text` at `scale` (5×7 glyphs, one pixel apart).
pub fn text_width(text: &str, scale: u32) -> u32 {
    text.chars().count() as u32 * 6 * scale
}

/// Draws `text` with its top-left corner at (x, y); characters the font lacks are skipped.
pub fn draw_text(img: &mut RgbImage, x: u32, y: u32, text: &str, scale: u32, colour: Rgb<u8>) {
    for (k, ch) in text.chars().enumerate() {
        let Some(g) = crate::font::glyph(ch) else {
            continue;
        };
        for (r, bits) in g.iter().enumerate() {
            for c in 0..5u32 {
                if bits & (0x10 >> c) == 0 {
                    continue;
                }
                for dy in 0..scale {
                    for dx in 0..scale {
                        let (px, py) = (
                            x + (k as u32 * 6 + c) * scale + dx,
                            y + r as u32 * scale + dy,
                        );
                        if px < img.width() && py < img.height() {
                            img.put_pixel(px, py, colour);
                        }
                    }
                }
            }
        }
    }
}

/// Draws `text` with its top-right corner at (x_right, y).
pub fn draw_text_right(
    img: &mut RgbImage,
    x_right: u32,
    y: u32,
    text: &str,
    scale: u32,
    colour: Rgb<u8>,
) {
    draw_text(
        img,
        x_right.saturating_sub(text_width(text, scale)),
        y,
        text,
        scale,
        colour,
    );
}

/// The text scale for a picture `width` pixels wide.
pub fn text_scale(width: u32) -> u32 {
    (width / 500).clamp(1, 3)
}

/// A scale bar: the roundest length (1, 2 or 5 × 10ⁿ m) no longer than a fifth of the
/// picture, drawn with its label at (x, y); returns the width used.
pub fn scale_bar(img: &mut RgbImage, x: u32, y: u32, px_per_m: f64, scale: u32) -> u32 {
    let max_m = img.width() as f64 / 5.0 / px_per_m;
    let mut len = 1.0;
    for exp in -2..6 {
        for m in [1.0, 2.0, 5.0] {
            let l = m * 10f64.powi(exp);
            if l <= max_m {
                len = l;
            }
        }
    }
    let w = (len * px_per_m).round().max(1.0) as u32;
    let black = Rgb([0, 0, 0]);
    for dx in 0..w {
        for dy in 0..(2 * scale) {
            if x + dx < img.width() && y + 3 * scale + dy < img.height() {
                img.put_pixel(x + dx, y + 3 * scale + dy, black);
            }
        }
    }
    let label = if len >= 1.0 {
        format!("{len} M")
    } else {
        format!("{len:.2} M")
    };
    draw_text(img, x + w + 4 * scale, y, &label, scale, black);
    w + 4 * scale + text_width(&label, scale)
}

/// Draws one panel of `value` (a cell's, by row-major index) scaled to `[lo, hi]` with
/// `map` into `img` at x offset `x0`, its occupied cells (from `occ`) greyed, and its
/// colour bar under it.
#[allow(clippy::too_many_arguments)]
pub fn panel(
    img: &mut RgbImage,
    x0: u32,
    grid: &GridSpec,
    value: impl Fn(usize) -> f64,
    lo: f64,
    hi: f64,
    map: colorous::Gradient,
    occ: Option<&OccupancyGrid>,
    scale: Scale,
) {
    let (w, h) = (grid.width(), grid.height());
    let (pw, ph) = (scale.pixels(w), scale.pixels(h));
    let span = if hi > lo { hi - lo } else { 1.0 };
    for py in 0..ph {
        for px in 0..pw {
            let (mut sum, mut n, mut blocked) = (0.0, 0usize, 0usize);
            for r in scale.cells(py, h) {
                for c in scale.cells(px, w) {
                    sum += value(r * w + c);
                    n += 1;
                    if occ.is_some_and(|o| o.get(r, c) == crate::formats::OCCUPIED) {
                        blocked += 1;
                    }
                }
            }
            let mut p = colour(map, (sum / n as f64 - lo) / span);
            if blocked * 2 > n {
                p = Rgb([p.0[0] / 4 + 70, p.0[1] / 4 + 70, p.0[2] / 4 + 70]);
            }
            img.put_pixel(x0 + px as u32, py as u32, p);
        }
    }
    for px in 0..pw {
        let p = colour(map, px as f64 / (pw.max(2) - 1) as f64);
        for y in 0..BAR {
            img.put_pixel(x0 + px as u32, ph as u32 + 2 + y, p);
        }
    }
}

/// A line of width `2·r` pixels from `a` to `b` (a pixel wide where `r ≤ 0.6`): discs
/// half a pixel apart.
pub fn line(img: &mut RgbImage, a: (f64, f64), b: (f64, f64), r: f64, c: Rgb<u8>) {
    let steps = ((b.0 - a.0).abs().max((b.1 - a.1).abs()) * 2.0)
        .ceil()
        .max(1.0) as usize;
    for k in 0..=steps {
        let t = k as f64 / steps as f64;
        let (x, y) = (a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1));
        if r <= 0.6 {
            if x >= 0.0 && y >= 0.0 && (x as u32) < img.width() && (y as u32) < img.height() {
                img.put_pixel(x as u32, y as u32, c);
            }
        } else {
            disc(img, x, y, r, c, c);
        }
    }
}

/// A disc of radius `r` pixels at (cx, cy): `fill` inside, a `ring` 1.3 pixels wide.
pub fn disc(img: &mut RgbImage, cx: f64, cy: f64, r: f64, fill: Rgb<u8>, ring: Rgb<u8>) {
    let (x0, x1) = ((cx - r - 1.0).floor() as i64, (cx + r + 1.0).ceil() as i64);
    let (y0, y1) = ((cy - r - 1.0).floor() as i64, (cy + r + 1.0).ceil() as i64);
    for y in y0..=y1 {
        for x in x0..=x1 {
            if x < 0 || y < 0 || x >= img.width() as i64 || y >= img.height() as i64 {
                continue;
            }
            let d = ((x as f64 + 0.5 - cx).powi(2) + (y as f64 + 0.5 - cy).powi(2)).sqrt();
            if d <= r - 1.3 {
                img.put_pixel(x as u32, y as u32, fill);
            } else if d <= r {
                img.put_pixel(x as u32, y as u32, ring);
            }
        }
    }
}

/// Renders a crowd layer (mean and variance) as a two-panel image.
pub fn gp_layer_image(
    grid: &GridSpec,
    mean: &[f64],
    variance: &[f64],
    signal_var: f64,
    occ: Option<&OccupancyGrid>,
    obs: &[Observation],
) -> RgbImage {
    let scale = Scale::for_grid(grid);
    let (pw, ph, px_per_m) = scale.panel(grid);
    let ts = text_scale(2 * pw + GAP);
    let legend_h = 2 * 9 * ts + 6;
    let mut img = RgbImage::from_pixel(2 * pw + GAP, ph + BAR + 2 + legend_h, Rgb([255, 255, 255]));
    panel(
        &mut img,
        0,
        grid,
        |i| mean[i],
        0.0,
        1.0,
        colorous::INFERNO,
        occ,
        scale,
    );
    panel(
        &mut img,
        pw + GAP,
        grid,
        |i| variance[i].max(0.0).sqrt(),
        0.0,
        signal_var.sqrt(),
        colorous::VIRIDIS,
        occ,
        scale,
    );
    let r = (pw.max(ph) as f64 / 110.0).clamp(4.0, 8.0);
    for o in obs {
        let fx = (o.x - grid.origin()[0]) * px_per_m;
        let fy = ph as f64 - (o.y - grid.origin()[1]) * px_per_m;
        let (fill, ring) = match o.label {
            Label::Crowd => (Rgb([0, 230, 255]), Rgb([0, 0, 0])),
            Label::Free => (Rgb([0, 0, 0]), Rgb([255, 255, 255])),
            Label::Unknown => (Rgb([128, 128, 128]), Rgb([255, 255, 255])),
        };
        for x0 in [0.0, (pw + GAP) as f64] {
            if fx >= 0.0 && fx <= pw as f64 && fy >= 0.0 && fy <= ph as f64 {
                disc(&mut img, x0 + fx, fy, r, fill, ring);
            }
        }
    }
    // Legend: the bars' ranges, the markers, and a scale bar.
    let (black, y0) = (Rgb([0, 0, 0]), ph + BAR + 4);
    let sf = signal_var.sqrt();
    draw_text(&mut img, 0, y0, "CROWD MEAN 0", ts, black);
    let one = "1";
    draw_text_right(&mut img, pw, y0, one, ts, black);
    draw_text(&mut img, pw + GAP, y0, "STD. DEV. 0", ts, black);
    let top = format!("{sf:.2}");
    draw_text_right(&mut img, 2 * pw + GAP, y0, &top, ts, black);
    let y1 = y0 + 9 * ts + 2;
    let mr = (4 * ts) as f64;
    let mut x = mr as u32 + 1;
    for (fill, ring, label) in [
        (Rgb([0, 230, 255]), black, "CROWD"),
        (black, Rgb([255, 255, 255]), "FREE"),
        (Rgb([128, 128, 128]), Rgb([255, 255, 255]), "UNKNOWN"),
    ] {
        disc(&mut img, x as f64, (y1 + 4 * ts) as f64, mr, fill, ring);
        draw_text(
            &mut img,
            x + mr as u32 + 3 * ts,
            y1 + ts / 2,
            label,
            ts,
            black,
        );
        x += mr as u32 * 2 + 10 * ts + text_width(label, ts);
    }
    scale_bar(&mut img, x + 10 * ts, y1, px_per_m, ts);
    img
}

/// Saves an image as PNG, naming the file on failure.
pub fn save_png(img: &RgbImage, path: &Path) -> Result<()> {
    img.save_with_format(path, image::ImageFormat::Png)
        .map_err(|e| match e {
            image::ImageError::IoError(io) => Error::io(path, io),
            other => Error::format(path, None, format!("cannot write PNG: {other}")),
        })
}

/// The colour of a cost: white (free) through yellow and orange to dark red (252), dark
/// grey for inscribed, black for lethal, pale blue for unknown.
pub fn cost_colour(c: u8) -> Rgb<u8> {
    use crate::costmap::{INSCRIBED, LETHAL, MAX_NON_OBSTACLE, NO_INFORMATION};
    match c {
        0 => Rgb([255, 255, 255]),
        LETHAL => Rgb([0, 0, 0]),
        INSCRIBED => Rgb([90, 90, 90]),
        NO_INFORMATION => Rgb([170, 190, 215]),
        c => colour(
            colorous::YELLOW_ORANGE_RED,
            0.1 + 0.9 * c as f64 / MAX_NON_OBSTACLE as f64,
        ),
    }
}

/// A route to draw: its cells, its colour and its label in the legend.
pub type RouteStyle<'a> = (&'a [(usize, usize)], Rgb<u8>, &'a str);

/// Renders a cost map with routes drawn over it (start: green disc, goal: red disc) and a
/// colour bar of the costs 0 → 252 underneath.
pub fn costmap_image(costs: &crate::costmap::CostMap, routes: &[RouteStyle<'_>]) -> RgbImage {
    let grid = costs.spec();
    let scale = Scale::for_grid(grid);
    let (w, h) = (grid.width(), grid.height());
    let (pw, ph) = (scale.pixels(w) as u32, scale.pixels(h) as u32);
    let ts = text_scale(pw);
    let legend_h = 2 * 9 * ts + 6;
    let mut img = RgbImage::from_pixel(pw, ph + BAR + 2 + legend_h, Rgb([255, 255, 255]));
    for py in 0..ph as usize {
        for px in 0..pw as usize {
            // The highest cost under the pixel, so thin walls survive downsampling.
            let c = scale
                .cells(py, h)
                .flat_map(|r| scale.cells(px, w).map(move |c| (r, c)))
                .map(|(r, c)| costs.get(r, c))
                .max()
                .unwrap_or(0);
            img.put_pixel(px as u32, py as u32, cost_colour(c));
        }
    }
    for px in 0..pw {
        let c = (px as f64 / (pw.max(2) - 1) as f64 * 252.0).round() as u8;
        for y in 0..BAR {
            img.put_pixel(px, ph + 2 + y, cost_colour(c));
        }
    }
    let px_per_cell = scale.up as f64 / scale.down as f64;
    let centre = |(r, c): (usize, usize)| {
        (
            (c as f64 + 0.5) * px_per_cell,
            (r as f64 + 0.5) * px_per_cell,
        )
    };
    let thick = (pw.max(ph) as f64 / 400.0).clamp(1.0, 4.0);
    for (cells, colour, _) in routes {
        for pair in cells.windows(2) {
            line(&mut img, centre(pair[0]), centre(pair[1]), thick, *colour);
        }
    }
    let r = (pw.max(ph) as f64 / 90.0).clamp(4.0, 10.0);
    let (start_c, goal_c, black) = (Rgb([0, 170, 60]), Rgb([220, 30, 30]), Rgb([0, 0, 0]));
    for (cells, _, _) in routes {
        if let (Some(s), Some(g)) = (cells.first(), cells.last()) {
            let (sx, sy) = centre(*s);
            let (gx, gy) = centre(*g);
            disc(&mut img, sx, sy, r, start_c, black);
            disc(&mut img, gx, gy, r, goal_c, black);
        }
    }
    // Legend: the bar's range and the special costs; the routes, start, goal and a scale bar.
    let y0 = ph + BAR + 4;
    draw_text(&mut img, 0, y0, "COST 0", ts, black);
    let mut x = text_width("COST 0", ts) + 12 * ts;
    for (c, label) in [
        (INSCRIBED_COST, "INSCRIBED"),
        (LETHAL_COST, "LETHAL"),
        (UNKNOWN_COST, "UNKNOWN"),
    ] {
        for dy in 0..7 * ts {
            for dx in 0..7 * ts {
                img.put_pixel(x + dx, y0 + dy, cost_colour(c));
            }
        }
        draw_text(&mut img, x + 9 * ts, y0, label, ts, black);
        x += 9 * ts + text_width(label, ts) + 10 * ts;
    }
    let top = "252";
    draw_text_right(&mut img, pw, y0, top, ts, black);
    let y1 = y0 + 9 * ts + 2;
    let mut x = 0;
    for (_, colour, label) in routes {
        for dx in 0..12 * ts {
            for dy in 0..2 * ts {
                img.put_pixel(x + dx, y1 + 3 * ts + dy, *colour);
            }
        }
        draw_text(&mut img, x + 14 * ts, y1, label, ts, black);
        x += 14 * ts + text_width(label, ts) + 10 * ts;
    }
    let mr = (4 * ts) as f64;
    for (colour, label) in [(start_c, "START"), (goal_c, "GOAL")] {
        disc(
            &mut img,
            (x as f64) + mr,
            (y1 + 4 * ts) as f64,
            mr,
            colour,
            black,
        );
        draw_text(&mut img, x + 2 * mr as u32 + 3 * ts, y1, label, ts, black);
        x += 2 * mr as u32 + 3 * ts + text_width(label, ts) + 10 * ts;
    }
    scale_bar(&mut img, x, y1, px_per_cell / grid.resolution(), ts);
    img
}

const INSCRIBED_COST: u8 = crate::costmap::INSCRIBED;
const LETHAL_COST: u8 = crate::costmap::LETHAL;
const UNKNOWN_COST: u8 = crate::costmap::NO_INFORMATION;
