// path_field: one global pass of the shortest-path field by tile-local relaxation.
//
// One workgroup per active 16×16 tile (taken from the current worklist), one invocation
// per cell. The tile and a one-cell halo are loaded into workgroup memory and relaxed
// (every cell from its 8 neighbours) until no cell of the tile improves, so a pass moves
// the front across a whole tile, not one cell: the number of passes grows with the
// grid's diameter divided by the tile size. Improved cells are written back; where a
// border cell improved, the tiles beside it join the next worklist (each once, by flag).
// Tiles never write each other's cells, and every value is always the cost of a real
// path, so concurrent tiles reading a neighbour's border old or new stay correct.
//
// Weights: κ(c) = neutral + factor·c for c ≤ 252, blocked for 253 and 254, and for 255
// unless unknown is allowed (then κ(252)). A step a→b costs d·res·(κa + κb)/2, d = 1 or √2;
// without corner cutting a diagonal step needs both orthogonal neighbours passable.

// Params, p, costs, UNREACHED, cost_of and weight: shared/field_common.wgsl.

@group(0) @binding(2) var<storage, read_write> dist: array<f32>;
// [0], [1]: worklist lengths; [2]: the list being processed; [3]: passes run; then
// flags[2][tiles], lists[2][tiles].
@group(0) @binding(3) var<storage, read_write> state: array<atomic<u32>>;

const T: u32 = 16u;
const H: u32 = 18u; // T + 2
const HEADER: u32 = 4u;

var<workgroup> sd: array<f32, 324>;
var<workgroup> sw: array<f32, 324>;
var<workgroup> sh_valid: u32;
var<workgroup> sh_tile: u32;
var<workgroup> sh_par: u32;
var<workgroup> sh_changed: array<u32, 3>;

fn flag_at(par: u32, tile: u32) -> u32 {
    return HEADER + par * p.tiles + tile;
}

fn list_at(par: u32, slot: u32) -> u32 {
    return HEADER + 2u * p.tiles + par * p.tiles + slot;
}

fn activate(tx: i32, ty: i32, par: u32) {
    if tx < 0 || ty < 0 || u32(tx) >= p.tiles_x || u32(ty) * p.tiles_x >= p.tiles {
        return;
    }
    let tile = u32(ty) * p.tiles_x + u32(tx);
    if atomicExchange(&state[flag_at(par, tile)], 1u) == 0u {
        let slot = atomicAdd(&state[par], 1u);
        atomicStore(&state[list_at(par, slot)], tile);
    }
}

@compute @workgroup_size(16, 16, 1)
fn main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    if li == 0u {
        let par = atomicLoad(&state[2]);
        let slot = wid.y * nwg.x + wid.x;
        sh_par = par;
        sh_valid = 0u;
        if slot < atomicLoad(&state[par]) {
            let tile = atomicLoad(&state[list_at(par, slot)]);
            atomicStore(&state[flag_at(par, tile)], 0u);
            sh_tile = tile;
            sh_valid = 1u;
        }
        sh_changed[0] = 0u;
        sh_changed[1] = 0u;
        sh_changed[2] = 0u;
    }
    if workgroupUniformLoad(&sh_valid) == 0u {
        return;
    }
    let tile = workgroupUniformLoad(&sh_tile);
    let par = workgroupUniformLoad(&sh_par);
    let tx = tile % p.tiles_x;
    let ty = tile / p.tiles_x;
    for (var e = li; e < H * H; e += T * T) {
        let r = i32(ty * T + e / H) - 1;
        let c = i32(tx * T + e % H) - 1;
        var d = UNREACHED;
        var w = -1.0;
        if r >= 0 && c >= 0 && u32(r) < p.height && u32(c) < p.width {
            let cell = u32(r) * p.width + u32(c);
            d = dist[cell];
            w = weight(cell);
        }
        sd[e] = d;
        sw[e] = w;
    }
    workgroupBarrier();
    let me = (lid.y + 1u) * H + lid.x + 1u;
    let wme = sw[me];
    let old = sd[me];
    let straight = p.res * 0.5;
    let diagonal = p.res * 0.70710678118654752; // √2 / 2
    for (var it = 0u; ; it++) {
        if li == 0u {
            sh_changed[(it + 1u) % 3u] = 0u;
        }
        var best = sd[me];
        if wme >= 0.0 {
            for (var dr = -1; dr <= 1; dr++) {
                for (var dc = -1; dc <= 1; dc++) {
                    if dr == 0 && dc == 0 {
                        continue;
                    }
                    let nb = u32(i32(me) + dr * i32(H) + dc);
                    let wn = sw[nb];
                    if wn < 0.0 || sd[nb] >= UNREACHED {
                        continue;
                    }
                    var step = straight;
                    if dr != 0 && dc != 0 {
                        if p.corner_cutting == 0u {
                            let o1 = u32(i32(me) + dr * i32(H));
                            let o2 = u32(i32(me) + dc);
                            if sw[o1] < 0.0 || sw[o2] < 0.0 {
                                continue;
                            }
                        }
                        step = diagonal;
                    }
                    best = min(best, sd[nb] + step * (wme + wn));
                }
            }
        }
        workgroupBarrier();
        if best < sd[me] {
            sd[me] = best;
            sh_changed[it % 3u] = 1u;
        }
        if workgroupUniformLoad(&sh_changed[it % 3u]) == 0u {
            break;
        }
    }
    let r = ty * T + lid.y;
    let c = tx * T + lid.x;
    if r < p.height && c < p.width && sd[me] < old {
        dist[r * p.width + c] = sd[me];
        let next = 1u - par;
        let x = i32(tx);
        let y = i32(ty);
        let left = lid.x == 0u;
        let right = lid.x == T - 1u;
        let up = lid.y == 0u;
        let down = lid.y == T - 1u;
        if left { activate(x - 1, y, next); }
        if right { activate(x + 1, y, next); }
        if up { activate(x, y - 1, next); }
        if down { activate(x, y + 1, next); }
        if left && up { activate(x - 1, y - 1, next); }
        if right && up { activate(x + 1, y - 1, next); }
        if left && down { activate(x - 1, y + 1, next); }
        if right && down { activate(x + 1, y + 1, next); }
    }
}
