// Shared by path_field.wgsl and path_route.wgsl (prepended to each when the engine
// builds its pipelines): the parameters, the cost map and the traversal weight.

// Keep in sync with engine/src/gpu/field.rs `FieldParams`.
struct Params {
    width: u32,
    height: u32,
    tiles_x: u32,
    tiles: u32,
    corner_cutting: u32,
    allow_unknown: u32,
    start: u32,        // the start cell (row-major index)
    goal: u32,         // the goal cell, for path_route
    neutral: f32,
    factor: f32,
    res: f32,
    max_route: u32,    // cells path_route may write
}

@group(0) @binding(0) var<uniform> p: Params;
// The cost map, four u8 cells per word, row-major.
@group(0) @binding(1) var<storage, read> costs: array<u32>;

// Field values at or above this are unreached.
const UNREACHED: f32 = 3.0e38;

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
