// rbf_predict: GP posterior mean and variance at every cell of a band of rows.
//
// One workgroup per 16×16 tile of cells, one invocation per cell. The observations that
// enter the tile (all of them in the exact mode; in the compact mode the tile's neighbour
// list, made on the host from the kernel bound) are taken in chunks of 32: the chunk's
// separable kernel factors exp(−dx²/2ℓ²) per tile column and exp(−dy²/2ℓ²) per tile row go
// to workgroup memory, with the 32×32 block of (K + diag)⁻¹ for each pair of chunks, so
//   μ  = m + Σᵢ αᵢ kᵢ,   σ² = max(σf² − Σᵢ Σⱼ kᵢ Bᵢⱼ kⱼ, 0)
// costs a few multiplies per entry of the block, with kᵢ = σf²·gxᵢ·gyᵢ formed in place. B is symmetric:
// only chunk pairs j ≥ i are visited, off-diagonal pairs counted twice.
// The sums over observations and pairs are compensated (`kahan`).
//
// A dispatch does the chunk pairs pair0..pair1 of every tile, so the host can split a
// dense neighbourhood over several dispatches: the software adapter stops any loop after
// 65,535 iterations in all per invocation (gallivm's loop limiter), which silently dropped
// the last chunks of tiles with more than ~330 observations.
//
// Coordinates are relative to the centre of grid cell (row 0, col 0), y growing with the
// row, so f32 keeps them exact to well below a millimetre on any campus.

// Keep in sync with engine/src/gpu/rbf_predict.rs `RbfParams`.
struct Params {
    width: u32,      // grid columns
    rows: u32,       // rows in this band
    row0: u32,       // the grid row of the band's first row
    tiles_x: u32,    // tiles across the grid
    n: u32,          // observations (the row stride of `inv`)
    exact: u32,      // 1: every observation enters every tile; 0: the tile lists in `nbr`
    pair0: u32,      // the chunk pairs this dispatch does: pair0 .. pair1 of each tile's
    pair1: u32,      //   (earlier dispatches left (Σαk, Σ kBk) in `out`)
    res: f32,        // metres per cell
    sf2: f32,        // σf²
    inv_two_l2: f32, // 1 / (2ℓ²)
    prior_mean: f32, // m
    listed: u32,     // 1: only the band's tiles in `list`, workgroup k doing list[k]
    mean_only: u32,  // 1: the mean alone, the variance in `out` left as it was
    pad0: u32,
    pad1: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
// Per observation: x, y (metres from the centre of cell (0, 0), y downwards), αᵢ, and its
// time weight wᵢ = kt(T − tᵢ) at the prediction time (1 under the static kernel), which
// scales its x factor and so its k*ᵢ everywhere.
@group(0) @binding(1) var<storage, read> obs: array<vec4<f32>>;
// (K + diag)⁻¹, row-major n×n.
@group(0) @binding(2) var<storage, read> inv: array<f32>;
// Compact mode: offsets[tiles + 1] then the concatenated neighbour lists of the band's tiles.
@group(0) @binding(3) var<storage, read> nbr: array<u32>;
// μ, σ² per cell of the band, row-major.
@group(0) @binding(4) var<storage, read_write> out: array<vec2<f32>>;
// With `listed`: the band's tiles (row-major tile indices) to predict, and in the compact
// mode `nbr` holds the neighbour lists of these tiles alone, in this order.
@group(0) @binding(5) var<storage, read> list: array<u32>;

const T: u32 = 16u;
const C: u32 = 32u;
const NONE: u32 = 0xffffffffu;

var<workgroup> sh_start: u32;
var<workgroup> sh_count: u32;
var<workgroup> idx_i: array<u32, C>;
var<workgroup> idx_j: array<u32, C>;
var<workgroup> alpha_i: array<f32, C>;
var<workgroup> gx_i: array<f32, 512>; // [C][T]
var<workgroup> gy_i: array<f32, 512>;
var<workgroup> gx_j: array<f32, 512>;
var<workgroup> gy_j: array<f32, 512>;
var<workgroup> blk: array<f32, 1024>; // [C][C]: blk[a*C + b] = B[idx_i[a], idx_j[b]]

fn obs_index(k: u32, start: u32, count: u32) -> u32 {
    if k >= count {
        return NONE;
    }
    if p.exact == 1u {
        return k;
    }
    return nbr[start + k];
}

// Compensated (Kahan) summation: acc = (sum, compensation), the value is sum − compensation.
// The quadratic form sums terms kᵢBᵢⱼkⱼ far larger than its result where observations
// crowd (|Bᵢⱼ| ~ 20 at one per m²): plain f32 sums lost 2.5e-4 of σ² there, compensated
// ones 3.3e-5, near what the rounding of k and B to f32 leaves (the three sums: μ, the
// pair's Σ kᵢ tᵢ and σ²'s Σ over pairs).
// The sum passes through a select the compiler cannot decide (there is always an
// observation), or it folds (t − sum) − y to zero as Mesa's NIR does.
fn kahan(acc: vec2<f32>, x: f32) -> vec2<f32> {
    let y = x - acc.y;
    let t = acc.x + y;
    let kept = select(t, 0.0, p.n == 0u);
    return vec2<f32>(t, (kept - acc.x) - y);
}

fn axis(d: f32) -> f32 {
    return exp(-d * d * p.inv_two_l2);
}

// The kernel factors of observation `id` for tile column k (x, times its time weight) and
// tile row k (y); zero for the padding of a short chunk.
fn factors(id: u32, k: u32, c0: f32, r0: f32) -> vec2<f32> {
    if id == NONE {
        return vec2<f32>(0.0, 0.0);
    }
    let o = obs[id];
    return vec2<f32>(o.w * axis((c0 + f32(k)) * p.res - o.x), axis((r0 + f32(k)) * p.res - o.y));
}

// Loads chunk `ci` of the tile's observations as chunk i: indices, α and kernel factors,
// between barriers.
fn load_chunk_i(ci: u32, start: u32, count: u32, c0: f32, r0: f32, li: u32) {
    workgroupBarrier();
    if li < C {
        let id = obs_index(ci * C + li, start, count);
        idx_i[li] = id;
        alpha_i[li] = select(0.0, obs[min(id, p.n - 1u)].z, id != NONE);
    }
    workgroupBarrier();
    for (var e = li; e < C * T; e += T * T) {
        let f = factors(idx_i[e / T], e % T, c0, r0);
        gx_i[e] = f.x;
        gy_i[e] = f.y;
    }
    workgroupBarrier();
}

@compute @workgroup_size(16, 16, 1)
fn main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    // The tile, and its entry in the neighbour lists.
    let slot = wid.y * nwg.x + wid.x;
    var tile = wid.y * p.tiles_x + wid.x;
    var entry = tile;
    var entries = p.tiles_x * ((p.rows + T - 1u) / T);
    if p.listed == 1u {
        entries = arrayLength(&list);
        if slot >= entries {
            return;
        }
        tile = list[slot];
        entry = slot;
    }
    let tx = tile % p.tiles_x;
    let ty = tile / p.tiles_x;
    if li == 0u {
        if p.exact == 1u {
            sh_start = 0u;
            sh_count = p.n;
        } else {
            let a = nbr[entry];
            let b = nbr[entry + 1u];
            sh_start = entries + 1u + a;
            sh_count = b - a;
        }
    }
    let start = workgroupUniformLoad(&sh_start);
    let count = workgroupUniformLoad(&sh_count);
    let chunks = (count + C - 1u) / C;
    let c0 = f32(tx * T);
    let r0 = f32(p.row0 + ty * T);
    if p.mean_only == 1u {
        mean_of_tile(tx, ty, lid, li, start, count, c0, r0);
        return;
    }
    // The chunk pairs (ci, cj ≥ ci) in one flat loop: (0,0), (0,1), …, (1,1), ….
    let pairs = chunks * (chunks + 1u) / 2u;
    if p.pair0 > 0u && pairs <= p.pair0 {
        return; // finished by an earlier dispatch
    }
    let col = tx * T + lid.x;
    let row = ty * T + lid.y;
    let valid = col < p.width && row < p.rows;
    let cell = row * p.width + col;
    var mu = vec2<f32>(0.0, 0.0);
    var quad = vec2<f32>(0.0, 0.0);
    if p.pair0 > 0u && valid {
        let partial = out[cell];
        mu.x = partial.x;
        quad.x = partial.y;
    }
    // The pair pair0 is (ci, cj): walk the rows of the triangle.
    var ci = 0u;
    var cj = p.pair0;
    while cj >= chunks - ci && ci < chunks {
        cj -= chunks - ci;
        ci++;
    }
    cj += ci;
    var ni = 0u;
    let end = min(pairs, p.pair1);
    for (var pair = p.pair0; pair < end; pair++) {
        if cj == ci || pair == p.pair0 {
            load_chunk_i(ci, start, count, c0, r0, li);
            // The chunk's real length: the padding of a short chunk is skipped, not summed.
            ni = min(C, count - ci * C);
            if cj == ci {
                for (var a = 0u; a < ni; a++) {
                    mu = kahan(mu, alpha_i[a] * p.sf2 * gx_i[a * T + lid.x] * gy_i[a * T + lid.y]);
                }
            }
        }
        workgroupBarrier();
        if li < C {
            idx_j[li] = obs_index(cj * C + li, start, count);
        }
        workgroupBarrier();
        for (var e = li; e < C * T; e += T * T) {
            let f = factors(idx_j[e / T], e % T, c0, r0);
            gx_j[e] = f.x;
            gy_j[e] = f.y;
        }
        for (var e = li; e < C * C; e += T * T) {
            let ia = idx_i[e / C];
            let ib = idx_j[e % C];
            var v = 0.0;
            if ia != NONE && ib != NONE {
                v = inv[ia * p.n + ib];
            }
            blk[e] = v;
        }
        workgroupBarrier();
        // The chunk j's kernel factors per cell once (zero past a short chunk), then the
        // inner sum over the whole chunk written out in eights, so the loop limiter counts
        // 4 iterations of it, not 32.
        var kj: array<f32, C>;
        for (var b = 0u; b < C; b++) {
            kj[b] = gx_j[b * T + lid.x] * gy_j[b * T + lid.y];
        }
        var s = vec2<f32>(0.0, 0.0);
        for (var a = 0u; a < ni; a++) {
            let ka = gx_i[a * T + lid.x] * gy_i[a * T + lid.y];
            let row = a * C;
            var t = 0.0;
            for (var b = 0u; b < C; b += 8u) {
                t += blk[row + b] * kj[b] + blk[row + b + 1u] * kj[b + 1u]
                    + blk[row + b + 2u] * kj[b + 2u] + blk[row + b + 3u] * kj[b + 3u]
                    + blk[row + b + 4u] * kj[b + 4u] + blk[row + b + 5u] * kj[b + 5u]
                    + blk[row + b + 6u] * kj[b + 6u] + blk[row + b + 7u] * kj[b + 7u];
            }
            s = kahan(s, ka * t);
        }
        quad = kahan(quad, select(2.0, 1.0, cj == ci) * p.sf2 * p.sf2 * (s.x - s.y));
        cj++;
        if cj == chunks {
            ci++;
            cj = ci;
        }
    }
    if valid {
        if end == pairs {
            out[cell] = vec2<f32>(p.prior_mean + (mu.x - mu.y), max((p.sf2 - quad.x) + quad.y, 0.0));
        } else {
            out[cell] = vec2<f32>(mu.x - mu.y, quad.x - quad.y);
        }
    }
}

// The mean alone of tile (tx, ty) (`mean_only`): the chunks' kernel factors as above,
// μ = m + Σᵢ αᵢ kᵢ; the cell's variance is left as it was.
fn mean_of_tile(tx: u32, ty: u32, lid: vec3<u32>, li: u32, start: u32, count: u32, c0: f32, r0: f32) {
    let col = tx * T + lid.x;
    let row = ty * T + lid.y;
    let valid = col < p.width && row < p.rows;
    let cell = row * p.width + col;
    var mu = vec2<f32>(0.0, 0.0);
    let chunks = (count + C - 1u) / C;
    for (var ci = 0u; ci < chunks; ci++) {
        load_chunk_i(ci, start, count, c0, r0, li);
        let ni = min(C, count - ci * C);
        for (var a = 0u; a < ni; a++) {
            mu = kahan(mu, alpha_i[a] * p.sf2 * gx_i[a * T + lid.x] * gy_i[a * T + lid.y]);
        }
    }
    if valid {
        out[cell] = vec2<f32>(p.prior_mean + (mu.x - mu.y), out[cell].y);
    }
}

// tile_least: per 32×32 tile in `list` (grid tile indices, `tiles_x` of them a row of
// tiles; `n` of them), the least σ² of its cells in this band (rows row0 .. row0 + rows)
// into least[pair0 + k] (the bands of one readback each at its own offset): what the
// host's bound on the deviation's drift divides by (`VarDrift::marks`). One workgroup per
// tile; a tile outside the band gives +∞.
@group(0) @binding(6) var<storage, read_write> least: array<f32>;

const BIG: u32 = 32u;
const LANES: u32 = 256u;
var<workgroup> sh_least: array<f32, LANES>;

@compute @workgroup_size(256)
fn tile_least(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let k = wg.y * nwg.x + wg.x;
    var m = 3.4028235e38;
    if k < p.n {
        let t = list[k];
        let r0 = (t / p.tiles_x) * BIG;
        let c0 = (t % p.tiles_x) * BIG;
        for (var i = li; i < BIG * BIG; i += LANES) {
            let row = r0 + i / BIG;
            let col = c0 + i % BIG;
            if row >= p.row0 && row < p.row0 + p.rows && col < p.width {
                m = min(m, out[(row - p.row0) * p.width + col].y);
            }
        }
    }
    sh_least[li] = m;
    workgroupBarrier();
    for (var s = LANES / 2u; s > 0u; s = s / 2u) {
        if li < s {
            sh_least[li] = min(sh_least[li], sh_least[li + s]);
        }
        workgroupBarrier();
    }
    if li == 0u && k < p.n {
        least[p.pair0 + k] = sh_least[0];
    }
}
