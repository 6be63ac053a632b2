// Shared by path_field.wgsl and path_route.wgsl (prepended to each when the engine
// builds its pipelines): the parameters, the cost map and the traversal weight.

// Keep in sync with engine/src/gpu/path_field.rs `FieldParams`.
struct Params {
    width: u32,
    height: u32,
    tiles_x: u32,
    tiles: u32,
    corner_cutting: u32,
    allow_unknown: u32,
    source: u32,       // the field's source cell (row-major index), value 0
    origin: u32,       // where path_route's walk starts
    neutral: f32,
    factor: f32,
    step_scale: f32,   // metres per cell / the fixed-point unit
    max_route: u32,    // cells path_route may write
    band_cells: u32,   // cells a band of the field holds
    pad0: u32,
    pad1: u32,
    pad2: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
// The cost map, four u8 cells per word, row-major.
@group(0) @binding(1) var<storage, read> costs: array<u32>;

// A step cost that is not allowed.
const BLOCKED: u32 = 0xffffffffu;

// Field values are 64-bit fixed-point integers (lo, hi) in units of `1 / step_scale`
// cells·weight (the host picks the unit so the largest step fits 31 bits and the smallest
// has 24): sums are exact, so a route of a million steps is as accurate as one step
// (~3e-8 relative), which neither f32 (2e-4 on a 1024² maze) nor a double-float (whose
// two-sum the shader compiler may simplify away) gives. They carry a bias of one unit, so
// a cleared buffer (0, 0) means unreached and the source holds (1, 0).
fn reached(a: vec2<u32>) -> bool {
    return a.x != 0u || a.y != 0u;
}

fn fx_add(a: vec2<u32>, b: u32) -> vec2<u32> {
    let lo = a.x + b;
    return vec2<u32>(lo, a.y + select(0u, 1u, lo < a.x));
}

// a < b; anything reached is below the unreached.
fn fx_less(a: vec2<u32>, b: vec2<u32>) -> bool {
    if !reached(b) {
        return reached(a);
    }
    return a.y < b.y || (a.y == b.y && a.x < b.x);
}

// The cost of a step between cells of weights wa and wb, `d` = 1 or √2, in units.
fn step_units(d: f32, wa: f32, wb: f32) -> u32 {
    return u32(round(0.5 * d * p.step_scale * (wa + wb)));
}

fn cost_of(cell: u32) -> u32 {
    return (costs[cell / 4u] >> (8u * (cell % 4u))) & 0xffu;
}

// κ(c) = neutral + factor·c for c ≤ 252; 253 and 254 blocked (−1); 255 blocked unless
// unknown is allowed, then κ(252).
fn weight(cell: u32) -> f32 {
    let c = cost_of(cell);
    if c <= 252u {
        return p.neutral + p.factor * f32(c);
    }
    if c == 255u && p.allow_unknown == 1u {
        return p.neutral + p.factor * 252.0;
    }
    return -1.0;
}
