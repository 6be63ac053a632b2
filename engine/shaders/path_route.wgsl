// path_route: the route down the field on the device, so only the route comes back to the
// host, never the field. One invocation walks from `p.origin` to the field's source
// `p.source`: at each cell it steps to the first neighbour, in the CPU planner's move order
// (N, S, W, E, NW, NE, SW, SE), that minimises step cost + field among the passable ones
// (corner rule as in path_field) with a strictly smaller field: the CPU planner's rule
// (`Planner::replan`), so both backends pick the same route among routes of equal cost.
// Such a neighbour exists at every reached cell but the source, so the walk ends. Every
// route cell is written with its cost byte, so the host sums the route's cost in units.

// Params, p, costs, cost_of, the step costs and the fixed-point helpers: shared/field_common.wgsl.

@group(0) @binding(2) var<storage, read> dist: array<vec2<u32>>;
// The field's second and third bands, as in path_field.wgsl.
@group(0) @binding(4) var<storage, read> dist1: array<vec2<u32>>;
@group(0) @binding(5) var<storage, read> dist2: array<vec2<u32>>;

fn field_at(cell: u32) -> vec2<u32> {
    let band = cell / p.band_cells;
    let i = cell - band * p.band_cells;
    if band == 0u {
        return dist[i];
    }
    if band == 1u {
        return dist1[i];
    }
    return dist2[i];
}
// Keep in sync with engine/src/gpu/path_field.rs `RouteStatus`.
struct RouteStatus {
    cells: u32,  // cells written
    status: u32, // 0 reached the source, 1 `origin` unreached, 2 stuck, 3 stopped after
                 // max_route cells (the host goes on from the last)
}

// The status, then (cell, cost) pairs from `origin` to the source.
struct Route {
    head: RouteStatus,
    steps: array<vec2<u32>>,
}
@group(0) @binding(3) var<storage, read_write> route: Route;

// The best step so far of the current cell: its target and field + step there.
struct Best {
    next: u32,
    v: vec2<u32>,
}

// Considers the step (dr, dc) from `cur` (row r, column c, cost byte cc).
fn consider(b: ptr<function, Best>, cur: u32, r: i32, c: i32, cc: u32, dr: i32, dc: i32) {
    let nr = r + dr;
    let nc = c + dc;
    if nr < 0 || nc < 0 || u32(nr) >= p.height || u32(nc) >= p.width {
        return;
    }
    let nb = u32(nr) * p.width + u32(nc);
    let cn = cost_of(nb);
    if !passable_code(cn) || !fx_less(field_at(nb), field_at(cur)) {
        return;
    }
    let diagonal = dr != 0 && dc != 0;
    if diagonal && p.corner_cutting == 0u
        && (!passable(u32(nr) * p.width + u32(c)) || !passable(u32(r) * p.width + u32(nc))) {
        return;
    }
    let v = fx_add(field_at(nb), step_units(diagonal, cc, cn));
    if fx_less(v, (*b).v) {
        (*b).v = v;
        (*b).next = nb;
    }
}

// Walks from `p.origin` (the route's origin, or where the last dispatch stopped) for at most
// `p.max_route` cells. The 8 steps are written out, not looped: the software adapter
// allows an invocation 65,535 loop iterations a dispatch in all, so there one iteration a
// cell lets a dispatch walk ~65,000 cells (the host asks for fewer and goes on).
@compute @workgroup_size(1, 1, 1)
fn main() {
    var cur = p.origin;
    var n = 0u;
    route.head.status = 0u;
    if !reached(field_at(cur)) {
        route.head.cells = 0u;
        route.head.status = 1u;
        return;
    }
    loop {
        if n >= p.max_route {
            route.head.status = 3u;
            break;
        }
        route.steps[n] = vec2<u32>(cur, cost_of(cur));
        n++;
        if cur == p.source {
            break;
        }
        let r = i32(cur / p.width);
        let c = i32(cur % p.width);
        let cc = cost_of(cur);
        var b = Best(cur, vec2<u32>(0u, 0u));
        // The CPU planner's move order (`plan::MOVES`); a later neighbour must be strictly
        // better to be taken.
        consider(&b, cur, r, c, cc, -1, 0);
        consider(&b, cur, r, c, cc, 1, 0);
        consider(&b, cur, r, c, cc, 0, -1);
        consider(&b, cur, r, c, cc, 0, 1);
        consider(&b, cur, r, c, cc, -1, -1);
        consider(&b, cur, r, c, cc, -1, 1);
        consider(&b, cur, r, c, cc, 1, -1);
        consider(&b, cur, r, c, cc, 1, 1);
        if b.next == cur {
            route.head.status = 2u;
            break;
        }
        cur = b.next;
    }
    route.head.cells = n;
}
