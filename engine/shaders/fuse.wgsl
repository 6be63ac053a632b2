// fuse: layers and weights into the u8 cost map (nav2 values), four cells per invocation
// (one packed u32 word of the cost map).
//
//   C = round(252 · (w_g·G/252 + Σ wₖ·Lₖ) / (w_g + Σ wₖ)),  Lₖ = clamp(μ + κ·σ, 0, 1);
// cells whose geometric cost is 253, 254 or 255 keep it.
//
// The accumulator holds 252·Σ wₖ·Lₖ (and w_g·cost), so integer costs, weights and the
// clamped ends 0 and 1 sum exactly in f32 and exact halves round up as on the CPU.
//
// A fusion runs band by band of rows: `mode` 0 starts the band's accumulator from the
// geometric layer, mode 1 adds one layer (μ, σ²) with its weight, mode 2 writes the costs;
// a dispatch covers `cells` cells from word `word0` on (a whole band, or some of its rows:
// a re-fusion in place). Mode 2 also takes, per 32×32 tile of the map, the least distance
// of a cell's fused value from a rounding edge, |x − ⌊x⌋ − ½| (cost units), into `margins`
// by an atomic min of its bits (non-negative f32s order as their bits do); a tile of
// obstacles alone keeps what it was cleared to (+∞).

// Keep in sync with engine/src/gpu/fuse.rs `FuseParams`.
struct Params {
    cells: u32,      // cells in this band
    word0: u32,      // the band's first word in `geo` and `out` (its first cell / 4)
    mode: u32,       // 0 init, 1 add a layer, 2 finish
    cell0: u32,      // the first cell's index in the band's layer buffers
    weight: f32,     // wₖ of the layer (mode 1) or w_g (mode 0)
    risk: f32,       // κ
    total: f32,      // w_g + Σ wₖ
    pad1: f32,
    width: u32,      // the map's width (cells), for a cell's tile
    tiles_w: u32,    // tiles a row of tiles
    pad2: u32,
    pad3: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> geo: array<u32>;
@group(0) @binding(2) var<storage, read> layer: array<vec2<f32>>;
@group(0) @binding(3) var<storage, read_write> acc: array<f32>;
@group(0) @binding(4) var<storage, read_write> out: array<u32>;
@group(0) @binding(5) var<storage, read_write> margins: array<atomic<u32>>;

const MAX_NON_OBSTACLE: u32 = 252u;

@compute @workgroup_size(256, 1, 1)
fn main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let w = (wid.y * nwg.x + wid.x) * 256u + li;
    if w * 4u >= p.cells {
        return;
    }
    let g = geo[p.word0 + w];
    var word = 0u;
    for (var k = 0u; k < 4u; k++) {
        let cell = w * 4u + k;
        if cell >= p.cells {
            break;
        }
        let gk = (g >> (8u * k)) & 0xffu;
        if p.mode == 0u {
            acc[cell] = p.weight * f32(min(gk, MAX_NON_OBSTACLE));
        } else if p.mode == 1u {
            let l = layer[p.cell0 + cell];
            let v = clamp(l.x + p.risk * sqrt(max(l.y, 0.0)), 0.0, 1.0);
            acc[cell] = acc[cell] + p.weight * 252.0 * v;
        } else {
            var c = gk;
            if gk <= MAX_NON_OBSTACLE {
                let x = acc[cell] / p.total;
                c = min(u32(floor(x + 0.5)), MAX_NON_OBSTACLE);
                let gi = p.word0 * 4u + cell;
                let tile = (gi / p.width / 32u) * p.tiles_w + (gi % p.width) / 32u;
                atomicMin(&margins[tile], bitcast<u32>(abs(x - floor(x) - 0.5)));
            }
            word = word | (c << (8u * k));
        }
    }
    if p.mode == 2u {
        out[p.word0 + w] = word;
    }
}
