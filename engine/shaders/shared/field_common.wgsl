// Shared by path_field.wgsl and path_route.wgsl (prepended to each when the engine
// builds its pipelines): the parameters, the cost map and the step costs.

// Keep in sync with engine/src/gpu/path_field.rs `FieldParams`.
struct Params {
    width: u32,
    height: u32,
    tiles_x: u32,
    tiles: u32,
    corner_cutting: u32,
    source: u32,       // the field's source cell (row-major index), value 0
    origin: u32,       // where path_route's walk starts
    max_route: u32,    // cells path_route may write
    band_cells: u32,   // cells a band of the field holds
    pad0: u32,
    pad1: u32,
    pad2: u32,
    // The half steps in units, by cost byte: entries 0–255 straight, 256–511 diagonal
    // (the host's `plan::StepUnits`, so both backends sum the same integers); BLOCKED
    // where the cost is not passable.
    half: array<vec4<u32>, 128>,
}

@group(0) @binding(0) var<uniform> p: Params;
// The cost map, four u8 cells per word, row-major.
@group(0) @binding(1) var<storage, read> costs: array<u32>;

// A step cost that is not allowed.
const BLOCKED: u32 = 0xffffffffu;

// Field values are 64-bit fixed-point integers (lo, hi) in the units of `plan::StepUnits`
// (the host picks the unit so the largest step fits 31 bits and the smallest has 24): sums
// are exact and equal the CPU planner's, so a route of a million steps is as accurate as
// one step (~6e-8 relative), which neither f32 (2e-4 on a 1024² maze) nor a double-float
// (whose two-sum the shader compiler may simplify away) gives. They carry a bias of one
// unit, so a cleared buffer (0, 0) means unreached and the source holds (1, 0).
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

// The half step out of a cell of cost byte `c` (diagonal or not), in units; BLOCKED where
// the cell is not passable.
fn half_step(c: u32, diagonal: bool) -> u32 {
    let k = c + select(0u, 256u, diagonal);
    return p.half[k / 4u][k % 4u];
}

fn passable_code(c: u32) -> bool {
    return p.half[c / 4u][c % 4u] != BLOCKED;
}

// The cost of a step between cells of cost bytes ca and cb, in units (both passable).
fn step_units(diagonal: bool, ca: u32, cb: u32) -> u32 {
    return half_step(ca, diagonal) + half_step(cb, diagonal);
}

fn cost_of(cell: u32) -> u32 {
    return (costs[cell / 4u] >> (8u * (cell % 4u))) & 0xffu;
}

// Whether a cell may be crossed: costs ≤ 252, and 255 where unknown space is allowed (the
// host's table says which).
fn passable(cell: u32) -> bool {
    return passable_code(cost_of(cell));
}
