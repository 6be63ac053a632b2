//! Reference cost map: the geometric layer by brute force (distance from every cell to
//! every lethal cell), nav2's inflation formula, and the weighted fusion, each evaluated
//! directly per cell.

/// Distance, in cells, from every cell centre to the nearest `site`, by brute force.
pub fn brute_distance(site: &[bool], width: usize, height: usize) -> Vec<f64> {
    let sites: Vec<(i64, i64)> = (0..width * height)
        .filter(|i| site[*i])
        .map(|i| ((i / width) as i64, (i % width) as i64))
        .collect();
    (0..width * height)
        .map(|i| {
            let (r, c) = ((i / width) as i64, (i % width) as i64);
            sites
                .iter()
                .map(|(sr, sc)| (((r - sr).pow(2) + (c - sc).pow(2)) as f64).sqrt())
                .fold(f64::INFINITY, f64::min)
        })
        .collect()
}

/// nav2's `computeCost`: 254 at distance 0, 253 within the inscribed radius,
/// `⌊252·exp(−a·(d − r))⌋` up to the inflation radius, 0 beyond (distances in metres).
pub fn inflation_cost(
    d: f64,
    inflation_radius: f64,
    inscribed_radius: f64,
    cost_scaling: f64,
) -> u8 {
    if d == 0.0 {
        254
    } else if d <= inscribed_radius {
        253
    } else if d > inflation_radius {
        0
    } else {
        (252.0 * (-cost_scaling * (d - inscribed_radius)).exp()).floor() as u8
    }
}

/// One fused cell: `round(252·(w_g·g/252 + Σ wₖ·clamp(Lₖ))/(w_g + Σ wₖ))`, or the
/// geometric cost itself when it is 253, 254 or 255.
pub fn fuse_cell(geometric: u8, geometric_weight: f64, layers: &[(f64, f64)]) -> u8 {
    if geometric > 252 {
        return geometric;
    }
    // 252·(w_g·g/252 + Σ…) summed as w_g·g + 252·Σ…: the same number, but integer costs
    // and weights with layers at 0 or 1 then sum exactly, so exact halves round up.
    let num: f64 = geometric_weight * geometric as f64
        + 252.0
            * layers
                .iter()
                .map(|(v, w)| w * v.clamp(0.0, 1.0))
                .sum::<f64>();
    let den: f64 = geometric_weight + layers.iter().map(|(_, w)| w).sum::<f64>();
    (num / den).round() as u8
}
