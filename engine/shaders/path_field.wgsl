// path_field: one global pass of the shortest-path field by tile-local relaxation.
//
// A pass is one dispatch of a fixed number of workgroups that share the current worklist
// of 16×16 tiles (workgroup g takes entries g, g + G, g + 2G, …), one invocation per cell.
// A tile and a one-cell halo are loaded into workgroup memory and relaxed (every cell
// from its 8 neighbours) until no cell of the tile improves, so a pass moves the front
// across a whole tile, not one cell: the number of passes grows with the grid's diameter
// divided by the tile size. Improved cells are written back; where a border cell improved
// so that it would improve the cell beside it in the next tile (as loaded in the halo),
// that tile joins the next worklist (once, by flag), so tiles behind the front are not
// visited again for nothing. The last workgroup of a pass to finish switches the lists.
// Tiles never write each other's cells, and every value is always the cost of a real
// path, so concurrent tiles reading a neighbour's border old or new stay correct.
//
// One pipeline, one bind group, one plain dispatch per pass: on the software adapter a
// pipeline or bind-group switch between passes costs ~3 ms, more than a pass's work.
//
// Each cell's 8 step costs are computed once per tile visit; a sweep is then 8 loads, 8
// fixed-point additions and a minimum, with no branch, reading one copy of the tile and
// writing the other, so one barrier (the convergence check's) separates sweeps.
//
// Two pipeline constants, both set only for software adapters (see their sections below):
// `ordered_sweeps` sweeps one copy in place in four alternating orders, and
// `persist_small_lists` lets the workgroup that retires a small list go on through the
// next small lists within the dispatch. A field larger than one binding is held in up to
// three bands (`field_load`, `field_store`).
//
// Weights: κ(c) = neutral + factor·c for c ≤ 252, blocked for 253 and 254, and for 255
// unless unknown is allowed (then κ(252)). A step a→b costs half(a) + half(b) units, each
// half d·res·κ/2 rounded to the unit on the host (`plan::StepUnits`, the table in Params),
// d = 1 or √2; without corner cutting a diagonal step needs both orthogonal neighbours
// passable.

// Params, p, costs, cost_of, the step costs and the fixed-point helpers: shared/field_common.wgsl.

@group(0) @binding(2) var<storage, read_write> dist: array<vec2<u32>>;
// Keep in sync with engine/src/gpu/path_field.rs `FieldHeader`.
struct FieldHeader {
    lengths: array<atomic<u32>, 2>, // the two worklists' lengths
    current: atomic<u32>,           // the list being processed
    passes: atomic<u32>,            // global passes run
    tile_visits: atomic<u32>,       // tiles dispatched over those passes
    sweeps: atomic<u32>,            // relaxation sweeps over those tile visits
    finished: atomic<u32>,          // workgroups finished in this pass
    changed: atomic<u32>,           // cells whose cost changed (diff_costs)
}

// The header, then flags[2][tiles], lists[2][tiles] and dirty[tiles] (the repair's).
struct FieldState {
    head: FieldHeader,
    tiles: array<atomic<u32>>,
}
@group(0) @binding(3) var<storage, read_write> state: FieldState;
// A check word per cell, written with it: a tile may read a neighbour's border while that
// neighbour writes it back, and a store of two words can be seen half done (the software
// adapter stores them one by one); a value whose check does not match is read as
// unreached, which is safe: if the new value could improve this tile, its writer
// activates this tile for the next pass anyway.
@group(0) @binding(4) var<storage, read_write> check: array<u32>;
// A field larger than one binding is held in up to three bands of `p.band_cells` cells
// (values in dist, dist1, dist2; checks in check, check1, check2).
@group(0) @binding(5) var<storage, read_write> dist1: array<vec2<u32>>;
@group(0) @binding(6) var<storage, read_write> dist2: array<vec2<u32>>;
@group(0) @binding(7) var<storage, read_write> check1: array<u32>;
@group(0) @binding(8) var<storage, read_write> check2: array<u32>;

// The value of `cell`, or unreached (0, 0) where its check word does not match.
fn field_load(cell: u32) -> vec2<u32> {
    let band = cell / p.band_cells;
    let i = cell - band * p.band_cells;
    var v: vec2<u32>;
    var k: u32;
    if band == 0u {
        v = dist[i];
        k = check[i];
    } else if band == 1u {
        v = dist1[i];
        k = check1[i];
    } else {
        v = dist2[i];
        k = check2[i];
    }
    return select(vec2<u32>(0u, 0u), v, k == fx_check(v));
}

fn field_store(cell: u32, v: vec2<u32>) {
    let band = cell / p.band_cells;
    let i = cell - band * p.band_cells;
    if band == 0u {
        dist[i] = v;
        check[i] = fx_check(v);
    } else if band == 1u {
        dist1[i] = v;
        check1[i] = fx_check(v);
    } else {
        dist2[i] = v;
        check2[i] = fx_check(v);
    }
}

fn fx_check(v: vec2<u32>) -> u32 {
    return v.x * 0x9E3779B1u + v.y * 0x85EBCA77u + 0x27D4EB2Fu;
}

const T: u32 = 16u;
const H: u32 = 18u; // T + 2

// Inside a visit, unreached cells hold FAR, not (0, 0), so the sweep needs no branch.
// Two copies: a sweep reads one and writes the other, so one barrier separates sweeps.
var<workgroup> sd: array<array<vec2<u32>, 324>, 2>;
var<workgroup> sw: array<u32, 324>;
var<workgroup> sh_count: u32;
var<workgroup> sh_tile: u32;
var<workgroup> sh_par: u32;
var<workgroup> sh_changed: array<u32, 3>;
const FAR: vec2<u32> = vec2<u32>(0u, 0x80000000u);

// a < b, plain lexicographic (no unreached case: FAR is simply large).
fn fx_below(a: vec2<u32>, b: vec2<u32>) -> bool {
    return a.y < b.y || (a.y == b.y && a.x < b.x);
}

fn fx_min(a: vec2<u32>, b: vec2<u32>) -> vec2<u32> {
    return select(a, b, fx_below(b, a));
}

fn flag_at(par: u32, tile: u32) -> u32 {
    return par * p.tiles + tile;
}

fn list_at(par: u32, slot: u32) -> u32 {
    return 2u * p.tiles + par * p.tiles + slot;
}

// Puts a tile on list `par` unless it is there already; whether it was put there.
fn activate(tx: i32, ty: i32, par: u32) -> bool {
    if tx < 0 || ty < 0 || u32(tx) >= p.tiles_x || u32(ty) * p.tiles_x >= p.tiles {
        return false;
    }
    let tile = u32(ty) * p.tiles_x + u32(tx);
    if atomicExchange(&state.tiles[flag_at(par, tile)], 1u) == 0u {
        let slot = atomicAdd(&state.head.lengths[par], 1u);
        atomicStore(&state.tiles[list_at(par, slot)], tile);
        return true;
    }
    return false;
}

// The 8 neighbours of a cell in halo coordinates and the step costs to them (the same both
// ways). A step that is not allowed points at the cell itself at no cost: harmless to a
// sweep (`ec` is then 0; the serial solver skips it by `nb == me`).
struct Steps {
    nb: array<u32, 8>,
    ec: array<u32, 8>,
}

// Loads a tile and its one-cell halo into workgroup memory (both copies of `sd`).
fn load_tile(tx: u32, ty: u32, li: u32) {
    if li == 0u {
        atomicStore(&sh_dirs, 0u);
    }
    for (var e = li; e < H * H; e += T * T) {
        let r = i32(ty * T + e / H) - 1;
        let c = i32(tx * T + e % H) - 1;
        var d = FAR;
        // Off the grid: a cost byte no step may enter (253, inscribed).
        var w = 253u;
        if r >= 0 && c >= 0 && u32(r) < p.height && u32(c) < p.width {
            let cell = u32(r) * p.width + u32(c);
            let stored = field_load(cell);
            if reached(stored) {
                d = stored;
            }
            w = cost_of(cell);
        }
        sd[0][e] = d;
        sd[1][e] = d;
        sw[e] = w;
    }
}

// Written out (no loop, each neighbour's weight loaded once): the software adapter runs
// every branch of a loop body under a mask, and this runs once per cell per visit.
fn steps_of(me: u32) -> Steps {
    let wme = sw[me];
    let wnw = sw[me - H - 1u];
    let wn = sw[me - H];
    let wne = sw[me - H + 1u];
    let ww = sw[me - 1u];
    let we = sw[me + 1u];
    let wsw = sw[me + H - 1u];
    let ws = sw[me + H];
    let wse = sw[me + H + 1u];
    let cut = p.corner_cutting == 1u;
    var st: Steps;
    set_step(&st, 0u, me, me - H - 1u, true, wme, wnw, cut || (passable_code(wn) && passable_code(ww)));
    set_step(&st, 1u, me, me - H, false, wme, wn, true);
    set_step(&st, 2u, me, me - H + 1u, true, wme, wne, cut || (passable_code(wn) && passable_code(we)));
    set_step(&st, 3u, me, me - 1u, false, wme, ww, true);
    set_step(&st, 4u, me, me + 1u, false, wme, we, true);
    set_step(&st, 5u, me, me + H - 1u, true, wme, wsw, cut || (passable_code(ws) && passable_code(ww)));
    set_step(&st, 6u, me, me + H, false, wme, ws, true);
    set_step(&st, 7u, me, me + H + 1u, true, wme, wse, cut || (passable_code(ws) && passable_code(we)));
    return st;
}

// Step j from `me` to `n` (diagonal or not); `corner_ok`: a diagonal's corner rule holds.
fn set_step(st: ptr<function, Steps>, j: u32, me: u32, n: u32, diagonal: bool, wme: u32, wn: u32, corner_ok: bool) {
    let ok = passable_code(wme) && passable_code(wn) && corner_ok;
    (*st).nb[j] = select(me, n, ok);
    (*st).ec[j] = select(0u, step_units(diagonal, wme, wn), ok);
}

// The best of a cell's value and its neighbours' (as held in copy `src`) plus the step.
// Branch-free: FAR plus any step stays far above every real value. Written out: a loop
// would index the private arrays by a variable, a gather per access on the software
// adapter.
fn relaxed(v: vec2<u32>, st: Steps, src: u32) -> vec2<u32> {
    var best = fx_min(v, fx_add(sd[src][st.nb[0]], st.ec[0]));
    best = fx_min(best, fx_add(sd[src][st.nb[1]], st.ec[1]));
    best = fx_min(best, fx_add(sd[src][st.nb[2]], st.ec[2]));
    best = fx_min(best, fx_add(sd[src][st.nb[3]], st.ec[3]));
    best = fx_min(best, fx_add(sd[src][st.nb[4]], st.ec[4]));
    best = fx_min(best, fx_add(sd[src][st.nb[5]], st.ec[5]));
    best = fx_min(best, fx_add(sd[src][st.nb[6]], st.ec[6]));
    return fx_min(best, fx_add(sd[src][st.nb[7]], st.ec[7]));
}

// The neighbouring tiles (bit (dy + 1)·3 + dx + 1) whose halo copies of this tile's
// border cells were improved on, gathered over the visit's write-back.
var<workgroup> sh_dirs: atomic<u32>;

// The bit of the neighbouring tile that holds halo cell `n`, if `v` plus `ec` improves
// on that tile's copy of it; 0 otherwise.
fn dir_bit(n: u32, v: vec2<u32>, ec: u32) -> u32 {
    let hr = n / H;
    let hc = n % H;
    let halo = hr == 0u || hr == H - 1u || hc == 0u || hc == H - 1u;
    let dx = select(select(1u, 2u, hc == H - 1u), 0u, hc == 0u);
    let dy = select(select(1u, 2u, hr == H - 1u), 0u, hr == 0u);
    return select(0u, 1u << (dy * 3u + dx), halo && fx_below(fx_add(v, ec), sd[0][n]));
}

// Writes the improved cells back; then one invocation per neighbouring tile activates it
// if a cell improved on its halo copy (one atomic per cell instead of three per step).
fn write_back(tx: u32, ty: u32, lid: vec3<u32>, li: u32, v: vec2<u32>, old: vec2<u32>, st: Steps, par: u32) {
    let r = ty * T + lid.y;
    let c = tx * T + lid.x;
    if r < p.height && c < p.width && fx_below(v, old) {
        field_store(r * p.width + c, v);
        let dirs = dir_bit(st.nb[0], v, st.ec[0]) | dir_bit(st.nb[1], v, st.ec[1])
            | dir_bit(st.nb[2], v, st.ec[2]) | dir_bit(st.nb[3], v, st.ec[3])
            | dir_bit(st.nb[4], v, st.ec[4]) | dir_bit(st.nb[5], v, st.ec[5])
            | dir_bit(st.nb[6], v, st.ec[6]) | dir_bit(st.nb[7], v, st.ec[7]);
        if dirs != 0u {
            atomicOr(&sh_dirs, dirs);
        }
    }
    workgroupBarrier();
    if li < 9u && li != 4u && ((atomicLoad(&sh_dirs) >> li) & 1u) == 1u {
        _ = activate(i32(tx) + i32(li % 3u) - 1, i32(ty) + i32(li / 3u) - 1, 1u - par);
    }
}

// Relaxes one tile to convergence by parallel sweeps, writes it back and activates its
// neighbours.
fn visit(tile: u32, par: u32, lid: vec3<u32>, li: u32) {
    let tx = tile % p.tiles_x;
    let ty = tile / p.tiles_x;
    load_tile(tx, ty, li);
    workgroupBarrier();
    let me = (lid.y + 1u) * H + lid.x + 1u;
    let old = sd[0][me];
    let st = steps_of(me);
    var it = 0u;
    var v = old;
    loop {
        if li == 0u {
            sh_changed[(it + 1u) % 3u] = 0u;
        }
        let best = relaxed(v, st, it % 2u);
        if fx_below(best, v) {
            v = best;
            sh_changed[it % 3u] = 1u;
        }
        sd[1u - it % 2u][me] = v;
        it++;
        if workgroupUniformLoad(&sh_changed[(it - 1u) % 3u]) == 0u {
            break;
        }
    }
    if li == 0u {
        atomicAdd(&state.head.sweeps, it);
    }
    write_back(tx, ty, lid, li, v, old, st, par);
    // The next visit overwrites the workgroup arrays.
    workgroupBarrier();
}

// ---- Ordered in-place sweeps (software adapters) ----
//
// A software adapter runs a workgroup's invocations eight at a time, one group after
// another, between barriers. Sweeping in place (one copy of the tile) then lets a cell
// see the values its predecessors in that order wrote in the same sweep, so one sweep
// carries the front along the order as far as it goes, not one cell. Four orders take
// turns (rows down, rows up, columns right, columns left), so a corridor is crossed in a
// few sweeps whichever way it runs. In place is safe there (no two invocations run at
// once), and would still be correct anywhere 64-bit stores do not tear (every value is
// the cost of a real path); hardware GPUs use the double-buffered sweeps above.
override ordered_sweeps: bool = false;

// The tile cell invocation `li` relaxes in sweep order `o`.
fn cell_in_order(li: u32, o: u32) -> u32 {
    let by_column = (li % T) * T + li / T;
    let k = select(li, by_column, o >= 2u);
    return select(k, T * T - 1u - k, o % 2u == 1u);
}

// One in-place sweep of the cell `me`; whether the sweep changed no cell of the tile.
fn sweep_in_place(me: u32, st: Steps, it: u32, li: u32) -> bool {
    if li == 0u {
        sh_changed[(it + 1u) % 3u] = 0u;
    }
    let v = sd[0][me];
    let best = relaxed(v, st, 0u);
    if fx_below(best, v) {
        sd[0][me] = best;
        sh_changed[it % 3u] = 1u;
    }
    return workgroupUniformLoad(&sh_changed[it % 3u]) == 0u;
}

fn visit_ordered(tile: u32, par: u32, lid: vec3<u32>, li: u32) {
    let tx = tile % p.tiles_x;
    let ty = tile / p.tiles_x;
    load_tile(tx, ty, li);
    workgroupBarrier();
    // The four orders' cells and steps, each in its own variables (an array indexed by
    // the order would be a gather per access on the software adapter).
    let me0 = halo_of(cell_in_order(li, 0u));
    let me1 = halo_of(cell_in_order(li, 1u));
    let me2 = halo_of(cell_in_order(li, 2u));
    let me3 = halo_of(cell_in_order(li, 3u));
    let st0 = steps_of(me0);
    let st1 = steps_of(me1);
    let st2 = steps_of(me2);
    let st3 = steps_of(me3);
    let old = sd[0][me0];
    var it = 0u;
    loop {
        if sweep_in_place(me0, st0, it, li) {
            break;
        }
        if sweep_in_place(me1, st1, it + 1u, li) {
            it += 1u;
            break;
        }
        if sweep_in_place(me2, st2, it + 2u, li) {
            it += 2u;
            break;
        }
        if sweep_in_place(me3, st3, it + 3u, li) {
            it += 3u;
            break;
        }
        it += 4u;
    }
    if li == 0u {
        atomicAdd(&state.head.sweeps, it + 1u);
    }
    write_back(tx, ty, lid, li, sd[0][me0], old, st0, par);
    workgroupBarrier();
}

fn halo_of(k: u32) -> u32 {
    return (k / T + 1u) * H + k % T + 1u;
}

// Retires the list just processed and makes the next current (by the last workgroup).
fn finish_list(par: u32) {
    atomicStore(&state.head.lengths[par], 0u);
    let next = 1u - par;
    atomicStore(&state.head.current, next);
    let n = atomicLoad(&state.head.lengths[next]);
    if n > 0u {
        atomicAdd(&state.head.passes, 1u);
        atomicAdd(&state.head.tile_visits, n);
    }
}

// One pass over the current worklist by this workgroup, `withdraw` choosing the visit (the
// relaxation, or a repair's withdrawal); whether this workgroup retired the list.
fn pass_over_list(wid: vec3<u32>, nwg: vec3<u32>, lid: vec3<u32>, li: u32, withdraw: bool) -> bool {
    if li == 0u {
        let par = atomicLoad(&state.head.current);
        sh_par = par;
        sh_count = atomicLoad(&state.head.lengths[par]);
        sh_changed[0] = 0u;
        sh_changed[1] = 0u;
        sh_changed[2] = 0u;
    }
    let par = workgroupUniformLoad(&sh_par);
    let count = workgroupUniformLoad(&sh_count);
    let groups = nwg.x * nwg.y;
    for (var slot = wid.y * nwg.x + wid.x; slot < count; slot += groups) {
        take_and_visit(par, slot, lid, li, withdraw);
    }
    // Every activation of this workgroup is done before it counts itself finished; the
    // last workgroup to finish retires the list just processed and makes the next current.
    storageBarrier();
    workgroupBarrier();
    if li == 0u {
        sh_last = 0u;
        if atomicAdd(&state.head.finished, 1u) == groups - 1u {
            atomicStore(&state.head.finished, 0u);
            finish_list(par);
            sh_last = 1u;
        }
    }
    return workgroupUniformLoad(&sh_last) == 1u;
}

@compute @workgroup_size(16, 16, 1)
fn main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let last = pass_over_list(wid, nwg, lid, li, false);
    if persist_small_lists && last {
        run_small_lists(lid, li);
    }
}

fn take_and_visit(par: u32, slot: u32, lid: vec3<u32>, li: u32, withdraw: bool) {
    if li == 0u {
        let tile = atomicLoad(&state.tiles[list_at(par, slot)]);
        atomicStore(&state.tiles[flag_at(par, tile)], 0u);
        sh_tile = tile;
    }
    let tile = workgroupUniformLoad(&sh_tile);
    if withdraw {
        visit_withdraw(tile, par, lid, li);
    } else if ordered_sweeps {
        visit_ordered(tile, par, lid, li);
    } else {
        visit(tile, par, lid, li);
    }
}

// ---- Small lists in one workgroup (software adapters) ----
//
// Where a front is narrow (a maze's corridors: ~4 tiles a pass over thousands of passes)
// a dispatch costs the software adapter more than its tiles (~0.3 ms against ~0.1 ms a
// tile). There the workgroup that retired a list goes on alone through the following
// lists while they stay small, within the same dispatch, retiring each itself; a large
// list is left for the next dispatch's workgroups. It relies on storage writes of the
// other workgroups being visible once they have counted themselves finished, as they are
// on a CPU; hardware GPUs do not use it. SMALL_VISITS bounds its visits a dispatch, under
// gallivm's 65,535 loop iterations an invocation.
override persist_small_lists: bool = false;
const SMALL_LIST: u32 = 8u;
const SMALL_VISITS: u32 = 1500u;
var<workgroup> sh_last: u32;

fn run_small_lists(lid: vec3<u32>, li: u32) {
    var visits = 0u;
    loop {
        if li == 0u {
            let par = atomicLoad(&state.head.current);
            sh_par = par;
            sh_count = atomicLoad(&state.head.lengths[par]);
        }
        let par = workgroupUniformLoad(&sh_par);
        let count = workgroupUniformLoad(&sh_count);
        if count == 0u || count > SMALL_LIST || visits + count > SMALL_VISITS {
            break;
        }
        for (var slot = 0u; slot < count; slot++) {
            take_and_visit(par, slot, lid, li, false);
        }
        visits += count;
        storageBarrier();
        workgroupBarrier();
        if li == 0u {
            finish_list(par);
        }
    }
}

// ---- Repair: the kept field after the cost map changed (`Gpu::plan`) ----
//
// The field of the last plan is kept with a copy of the cost map it was made on
// (`old_costs`). After the map changes, `diff_costs` puts on the current worklist, and marks
// dirty, every tile holding a changed cell or one of its neighbours (a step's cost is both
// cells' weights). `withdraw` passes then set unreached every value below its lookahead
// over the new steps (`v < min_j step + v(j)`: the route it was the cost of got dearer or
// blocked), tile by tile to convergence, putting the tiles beside a withdrawn border cell on
// the next list and marking its own tile dirty. What is left is an upper bound everywhere
// (every finite value has a neighbour at least one step cheaper, down to the source), so
// the relaxation (`main`) from the dirty tiles (`collect_dirty` makes them the worklist)
// lowers it to the one fixed point, the field the same map gives from scratch, bit for bit.
// Withdrawing a value by mistake (a torn read seen as unreached) only costs work.

@group(0) @binding(9) var<storage, read> old_costs: array<u32>;

fn dirty_at(tile: u32) -> u32 {
    return 4u * p.tiles + tile;
}

var<workgroup> sh_near: atomic<u32>;
var<workgroup> sh_cells: atomic<u32>;

// The bits (dy + 1)·3 + dx + 1 of the tiles that hold a neighbour of the tile cell at
// (lr, lc), itself excluded.
fn border_bits(lr: u32, lc: u32) -> u32 {
    let up = lr == 0u;
    let down = lr == T - 1u;
    let left = lc == 0u;
    let right = lc == T - 1u;
    var bits = 0u;
    bits |= select(0u, 1u << 1u, up);
    bits |= select(0u, 1u << 7u, down);
    bits |= select(0u, 1u << 3u, left);
    bits |= select(0u, 1u << 5u, right);
    bits |= select(0u, 1u, up && left);
    bits |= select(0u, 1u << 2u, up && right);
    bits |= select(0u, 1u << 6u, down && left);
    bits |= select(0u, 1u << 8u, down && right);
    return bits;
}

fn mark_dirty(tx: i32, ty: i32) {
    if tx < 0 || ty < 0 || u32(tx) >= p.tiles_x || u32(ty) * p.tiles_x >= p.tiles {
        return;
    }
    atomicStore(&state.tiles[dirty_at(u32(ty) * p.tiles_x + u32(tx))], 1u);
}

// One workgroup per tile, an invocation per cell: the tiles around changed cells go on
// list 0 (the first withdrawal pass's) and are marked dirty.
@compute @workgroup_size(16, 16, 1)
fn diff_costs(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    if li == 0u {
        atomicStore(&sh_near, 0u);
        atomicStore(&sh_cells, 0u);
    }
    workgroupBarrier();
    let r = wid.y * T + lid.y;
    let c = wid.x * T + lid.x;
    if r < p.height && c < p.width {
        let cell = r * p.width + c;
        let old = (old_costs[cell / 4u] >> (8u * (cell % 4u))) & 0xffu;
        if old != cost_of(cell) {
            atomicOr(&sh_near, border_bits(lid.y, lid.x) | (1u << 4u));
            atomicAdd(&sh_cells, 1u);
        }
    }
    workgroupBarrier();
    let near = atomicLoad(&sh_near);
    if li < 9u && ((near >> li) & 1u) == 1u {
        let tx = i32(wid.x) + i32(li % 3u) - 1;
        let ty = i32(wid.y) + i32(li / 3u) - 1;
        mark_dirty(tx, ty);
        if activate(tx, ty, 0u) {
            atomicAdd(&state.head.tile_visits, 1u);
        }
    }
    if li == 0u && near != 0u {
        atomicAdd(&state.head.changed, atomicLoad(&sh_cells));
    }
}

// The least of a cell's neighbours' values (as held in copy 0) plus the step, over the
// steps allowed (a step not allowed points at the cell itself: skipped).
fn lookahead(me: u32, st: Steps) -> vec2<u32> {
    let none = vec2<u32>(0xffffffffu, 0xffffffffu);
    var best = none;
    best = fx_min(best, select(none, fx_add(sd[0][st.nb[0]], st.ec[0]), st.nb[0] != me));
    best = fx_min(best, select(none, fx_add(sd[0][st.nb[1]], st.ec[1]), st.nb[1] != me));
    best = fx_min(best, select(none, fx_add(sd[0][st.nb[2]], st.ec[2]), st.nb[2] != me));
    best = fx_min(best, select(none, fx_add(sd[0][st.nb[3]], st.ec[3]), st.nb[3] != me));
    best = fx_min(best, select(none, fx_add(sd[0][st.nb[4]], st.ec[4]), st.nb[4] != me));
    best = fx_min(best, select(none, fx_add(sd[0][st.nb[5]], st.ec[5]), st.nb[5] != me));
    best = fx_min(best, select(none, fx_add(sd[0][st.nb[6]], st.ec[6]), st.nb[6] != me));
    return fx_min(best, select(none, fx_add(sd[0][st.nb[7]], st.ec[7]), st.nb[7] != me));
}

// Withdraws, in place until the tile no longer changes, every value of the tile below its
// lookahead (the source's excepted); writes the withdrawn cells back as unreached, marks
// the tile dirty and puts the tiles beside its withdrawn border cells on the next list.
fn visit_withdraw(tile: u32, par: u32, lid: vec3<u32>, li: u32) {
    let tx = tile % p.tiles_x;
    let ty = tile / p.tiles_x;
    load_tile(tx, ty, li);
    workgroupBarrier();
    let me = (lid.y + 1u) * H + lid.x + 1u;
    let r = ty * T + lid.y;
    let c = tx * T + lid.x;
    let cell = r * p.width + c;
    let mine = r < p.height && c < p.width && cell != p.source;
    let st = steps_of(me);
    let old = sd[0][me];
    var it = 0u;
    loop {
        if li == 0u {
            sh_changed[(it + 1u) % 3u] = 0u;
        }
        let v = sd[0][me];
        if mine && fx_below(v, FAR) && fx_below(v, lookahead(me, st)) {
            sd[0][me] = FAR;
            sh_changed[it % 3u] = 1u;
        }
        it++;
        if workgroupUniformLoad(&sh_changed[(it - 1u) % 3u]) == 0u {
            break;
        }
    }
    if li == 0u {
        atomicAdd(&state.head.sweeps, it);
    }
    if mine && fx_below(old, FAR) && !fx_below(sd[0][me], FAR) {
        field_store(cell, vec2<u32>(0u, 0u));
        atomicOr(&sh_dirs, border_bits(lid.y, lid.x) | (1u << 4u));
    }
    workgroupBarrier();
    let dirs = atomicLoad(&sh_dirs);
    if li == 4u && ((dirs >> 4u) & 1u) == 1u {
        mark_dirty(i32(tx), i32(ty));
    }
    if li < 9u && li != 4u && ((dirs >> li) & 1u) == 1u {
        _ = activate(i32(tx) + i32(li % 3u) - 1, i32(ty) + i32(li / 3u) - 1, 1u - par);
    }
    // The next visit overwrites the workgroup arrays.
    workgroupBarrier();
}

@compute @workgroup_size(16, 16, 1)
fn withdraw(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    _ = pass_over_list(wid, nwg, lid, li, true);
}

// An invocation per tile: every dirty tile goes on the current list (empty once the
// withdrawal has converged), for the relaxation, and is clean again.
@compute @workgroup_size(64, 1, 1)
fn collect_dirty(@builtin(global_invocation_id) gid: vec3<u32>) {
    let t = gid.x;
    if t >= p.tiles {
        return;
    }
    if atomicLoad(&state.tiles[dirty_at(t)]) == 1u {
        atomicStore(&state.tiles[dirty_at(t)], 0u);
        if activate(i32(t % p.tiles_x), i32(t / p.tiles_x), atomicLoad(&state.head.current)) {
            atomicAdd(&state.head.tile_visits, 1u);
        }
    }
    if t == 0u {
        atomicAdd(&state.head.passes, 1u);
    }
}
