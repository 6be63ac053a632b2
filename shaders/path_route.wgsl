// path_route: the route from the field, by steepest descent from the goal on the device,
// so only the route comes back to the host, never the field. One invocation walks: from
// each cell it steps to the passable neighbour (corner rule as in path_field) that
// minimises field + step cost among those with a strictly smaller field, which exists
// at every reached cell but the start, so the walk ends. Every route cell is written with
// its cost byte, so the host sums the route's cost in f64.

// Params, p, costs, cost_of, weight and the fixed-point helpers: shared/field_common.wgsl.

@group(0) @binding(2) var<storage, read> dist: array<vec2<u32>>;
// [0]: cells written; [1]: 0 reached the start, 1 unreachable goal, 2 stuck, 3 too long;
// then (cell, cost) pairs from the goal back to the start.
@group(0) @binding(3) var<storage, read_write> route: array<u32>;

@compute @workgroup_size(1, 1, 1)
fn main() {
    var cur = p.goal;
    var n = 0u;
    route[1] = 0u;
    if !reached(dist[cur]) {
        route[0] = 0u;
        route[1] = 1u;
        return;
    }
    loop {
        if n >= p.max_route {
            route[1] = 3u;
            break;
        }
        route[2u + 2u * n] = cur;
        route[3u + 2u * n] = cost_of(cur);
        n++;
        if cur == p.start {
            break;
        }
        let r = i32(cur / p.width);
        let c = i32(cur % p.width);
        let wc = weight(cur);
        var best = vec2<u32>(0u, 0u);
        var next = cur;
        for (var dr = -1; dr <= 1; dr++) {
            for (var dc = -1; dc <= 1; dc++) {
                let nr = r + dr;
                let nc = c + dc;
                if (dr == 0 && dc == 0) || nr < 0 || nc < 0 || u32(nr) >= p.height || u32(nc) >= p.width {
                    continue;
                }
                let nb = u32(nr) * p.width + u32(nc);
                let wn = weight(nb);
                if wn < 0.0 || !fx_less(dist[nb], dist[cur]) {
                    continue;
                }
                var d = 1.0;
                if dr != 0 && dc != 0 {
                    if p.corner_cutting == 0u {
                        if weight(u32(nr) * p.width + u32(c)) < 0.0 || weight(u32(r) * p.width + u32(nc)) < 0.0 {
                            continue;
                        }
                    }
                    d = 1.41421356237309505;
                }
                let v = fx_add(dist[nb], step_units(d, wc, wn));
                if fx_less(v, best) {
                    best = v;
                    next = nb;
                }
            }
        }
        if next == cur {
            route[1] = 2u;
            break;
        }
        cur = next;
    }
    route[0] = n;
}
