//! The shortest-path field on the device, and the route from it.
//!
//! `path_field.wgsl` relaxes each active 16×16 tile to convergence in workgroup memory;
//! tiles whose border improved put their neighbours on the next worklist, which the last
//! workgroup of a pass makes current, so only tiles with work are visited and the global
//! pass count grows with the grid's diameter over the tile size. A pass is one plain
//! dispatch of a fixed number of workgroups sharing the worklist (an indirect dispatch
//! sized to the list needs a second kernel or bind group per pass to write its
//! arguments, and on the software adapter each switch costs ~3 ms, more than the pass).
//! The host queues passes in batches and reads back six words between batches to see
//! whether the worklist ran dry. On software adapters the pipeline is built with two
//! constants ([`super::FieldSolver::Ordered`]): tiles are swept in place in four
//! alternating orders, and the workgroup that retires a small list runs on through the
//! following small lists within the same dispatch (1024² random: 8.1× CPU Dijkstra's time
//! against 11.9× for the hardware path on the same adapter; see BENCHMARKS.md).
//!
//! The route is read off the goal's field on the device (`path_route.wgsl`, a descent from
//! the start by the CPU planner's rule, so that both backends pick the same route among
//! routes of equal cost): a descent is one short sequential walk, so one invocation does it
//! where the field already is, and only the route's cells come back, never the field. The host
//! sums the route's cost in units from the cost bytes written beside each cell. On software
//! adapters a dispatch walks at most 60,000 cells (their loop limiter) and the host goes
//! on from the last.
//!
//! [`Gpu::plan`] keeps the goal's field for the next plan (the live case: the same goal,
//! the cost map changed in a few cells, the robot moved): the next plan to that goal
//! repairs it on the device from the cells whose cost changed — a diff against the copy of
//! the map the field was made on, a withdrawal of the values that lost their route
//! (raise), and the relaxation restarted from the tiles touched only (lower) — which
//! leaves the field a new search would make, bit for bit.
//!
//! A field larger than one storage binding is held in up to three bands of cells, each a
//! binding of its own (values and check words alike), which the kernels address by cell.
//!
//! Field values are 64-bit fixed-point integers (see `shaders/shared/field_common.wgsl`):
//! in plain f32 the rounding of a running sum grows with the route, and on a 1024² maze
//! (routes of ~500,000 steps) it reached 2e-4 relative; a double-float's two-sum was
//! simplified away by the shader compiler (same error). Integer sums are exact, and the step
//! costs are the CPU planner's ([`crate::plan::StepUnits`]: the host's table of half steps by
//! cost byte, in the uniform), so a field value is the CPU's cost to the source, unit for
//! unit.

use super::Gpu;
use super::fuse::DeviceCosts;
use crate::plan::{Cell, PlanParams, Route, StepUnits};
use crate::{Error, Result};

/// The kernel's tile side, cells.
pub const TILE: usize = 16;
/// Bytes a cell of the field takes in its largest binding (the 64-bit value; its check
/// word is a second binding of 4).
const FIELD_BYTES: u64 = 8;
/// Bands a field may be split into where it exceeds one binding (`path_field.wgsl` binds
/// three value and three check buffers: with the cost map and the worklists, eight storage
/// buffers, WebGPU's default per stage).
const FIELD_BANDS: u64 = 3;
/// Keep in sync with `shaders/path_field.wgsl` `FieldHeader`: the head of the field's
/// state buffer, before the flags and the worklists.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, bytemuck::Pod, bytemuck::Zeroable)]
struct FieldHeader {
    lengths: [u32; 2],
    current: u32,
    passes: u32,
    tile_visits: u32,
    sweeps: u32,
    finished: u32,
    changed: u32,
}

/// Words of the header in the state buffer.
const HEADER: usize = std::mem::size_of::<FieldHeader>() / 4;

/// Above this fraction of the grid's tiles touched by changed cells, a new field is made
/// instead of a repair (which withdraws and relaxes from each of them).
pub const REPAIR_FRACTION: f64 = 0.25;

/// The field of the last [`Gpu::plan`], with what it was made for and a copy of the cost
/// map it holds the field of (the next plan's repair finds the changed cells against it).
#[derive(Debug)]
pub(crate) struct FieldCache {
    spec: crate::GridSpec,
    params: PlanParams,
    solver: super::FieldSolver,
    field: DeviceField,
    costs: super::Pooled,
}

impl FieldCache {
    fn serves(
        &self,
        costs: &DeviceCosts,
        params: PlanParams,
        goal: Cell,
        solver: super::FieldSolver,
    ) -> bool {
        self.spec == costs.spec
            && self.params == params
            && self.field.source == goal
            && self.solver == solver
            && self.costs.size() == costs.buffer.size()
    }
}

/// Keep in sync with `shaders/path_field.wgsl` and `shaders/path_route.wgsl` `Params`.
#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub(crate) struct FieldParams {
    width: u32,
    height: u32,
    tiles_x: u32,
    tiles: u32,
    corner_cutting: u32,
    source: u32,
    origin: u32,
    max_route: u32,
    band_cells: u32,
    pad: [u32; 3],
    /// The half steps by cost byte, straight then diagonal ([`StepUnits`]).
    half: [[u32; 4]; 128],
}

/// Keep in sync with `shaders/path_route.wgsl` `RouteStatus`: the head of the route buffer.
#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub(crate) struct RouteStatus {
    /// Cells written.
    cells: u32,
    /// 0 reached the source, 1 `origin` unreached, 2 stuck, 3 stopped after `max_route`.
    status: u32,
}

/// A field on the device.
#[derive(Debug)]
pub struct DeviceField {
    params: FieldParams,
    /// Metres·weight per fixed-point unit.
    unit: f64,
    /// The values, in bands of `params.band_cells` cells (one band where they fit a binding).
    dist: Vec<super::Pooled>,
    /// Each value's check word, in the same bands.
    check: Vec<super::Pooled>,
    /// The worklists' header, flags and lists, and the repair's dirty tiles.
    state: super::Pooled,
    source: Cell,
    /// Global passes that dispatched at least one tile.
    pub passes: u32,
    /// Tiles dispatched over all passes (the grid has `⌈w/16⌉·⌈h/16⌉`).
    pub tile_visits: u64,
    /// Relaxation sweeps over all tile visits.
    pub sweeps: u64,
}

/// `fx_check` of `shaders/path_field.wgsl` (keep in sync).
fn fx_check(v: [u32; 2]) -> u32 {
    v[0].wrapping_mul(0x9E37_79B1)
        .wrapping_add(v[1].wrapping_mul(0x85EB_CA77))
        .wrapping_add(0x27D4_EB2F)
}

/// Cells of band `b` of a field of `cells` cells in bands of `band_cells` (0 past its end).
fn band_len(cells: u64, band_cells: u64, b: u64) -> u64 {
    cells.saturating_sub(b * band_cells).min(band_cells)
}

impl Gpu {
    /// Cells one band of a field holds on this device.
    fn field_band_cells(&self) -> u64 {
        (self.binding_limit / FIELD_BYTES).min(u32::MAX as u64)
    }

    /// Whether the field of `spec` fits the device's bindings (in up to three bands).
    pub fn fits_field(&self, spec: &crate::GridSpec) -> bool {
        spec.cells() as u64 <= FIELD_BANDS * self.field_band_cells()
    }

    /// The least-cost route from `start` to `goal`: the goal's field and the descent from
    /// the start on the device, only the route read back. The field is the goal's, as the
    /// CPU planner's search is, and the descent takes the CPU planner's rule, so both
    /// backends pick the same route among routes of equal cost.
    ///
    /// The field is kept for the next plan: one to the same goal with the same parameters
    /// repairs it from the cells whose cost changed since (see `path_field.wgsl`'s repair;
    /// the route's [`crate::plan::PlanWork::changed`] says how many), which leaves it equal
    /// to the field made from scratch bit for bit, so a moving start costs no field at all.
    pub fn plan(
        &self,
        costs: &DeviceCosts,
        params: PlanParams,
        start: Cell,
        goal: Cell,
    ) -> Result<Route> {
        crate::plan::check_on_grid(&costs.spec, start, crate::Endpoint::Start)?;
        crate::plan::check_on_grid(&costs.spec, goal, crate::Endpoint::Goal)?;
        let solver = self.field_solver;
        // Out of the slot while it is worked on: a failure leaves no half-repaired field.
        let kept = self
            .field_cache
            .lock()
            .map_err(|_| Error::Numerical("the device field cache was poisoned".into()))?
            .take();
        let mut changed = None;
        let repaired = match kept {
            Some(mut c) if c.serves(costs, params, goal, solver) => {
                changed = self.repair(costs, &mut c.field, &c.costs, solver)?;
                changed.is_some().then_some(c)
            }
            _ => None,
        };
        let cache = match repaired {
            Some(c) => c,
            None => FieldCache {
                spec: costs.spec,
                params,
                solver,
                field: self.field_with(costs, params, goal, solver)?,
                costs: self.storage(
                    "field's cost map",
                    costs.buffer.size(),
                    wgpu::BufferUsages::empty(),
                )?,
            },
        };
        // The map the field now holds, for the next repair (the same where nothing changed).
        if changed != Some(0) {
            let mut enc = self.device.create_command_encoder(&Default::default());
            enc.copy_buffer_to_buffer(&costs.buffer, 0, &cache.costs, 0, costs.buffer.size());
            self.queue.submit([enc.finish()]);
        }
        let route = self.route_on_device(costs, &cache.field, params, start);
        if let Ok(mut slot) = self.field_cache.lock() {
            *slot = Some(cache);
        }
        let mut route = route?;
        route.work.changed = changed.map(|n| n as usize);
        Ok(route)
    }

    /// The cost-to-go field from `source` over `costs` (steps cost the same both ways, so
    /// also the cost from every cell to `source`), left on the device.
    pub fn field_on_device(
        &self,
        costs: &DeviceCosts,
        params: PlanParams,
        source: Cell,
    ) -> Result<DeviceField> {
        self.field_with(costs, params, source, self.field_solver)
    }

    /// [`Gpu::field_on_device`] with the tile solver chosen (tests and benches run both).
    pub fn field_with(
        &self,
        costs: &DeviceCosts,
        params: PlanParams,
        source: Cell,
        solver: super::FieldSolver,
    ) -> Result<DeviceField> {
        let spec = costs.spec;
        let (w, h) = (spec.width(), spec.height());
        crate::plan::check_on_grid(&spec, source, crate::Endpoint::Start)?;
        let tiles_x = w.div_ceil(TILE);
        let tiles = tiles_x * h.div_ceil(TILE);
        let rule = StepUnits::new(spec.resolution(), params)?;
        crate::plan::check_route_units(&spec, rule.largest_step())?;
        let unit = rule.unit();
        let fp = FieldParams {
            width: w as u32,
            height: h as u32,
            tiles_x: tiles_x as u32,
            tiles: tiles as u32,
            corner_cutting: params.corner_cutting as u32,
            source: spec.index(source.0, source.1) as u32,
            origin: 0,
            max_route: 0,
            band_cells: self.field_band_cells() as u32,
            pad: [0; 3],
            half: rule.device_table(),
        };
        if !self.fits_field(&spec) {
            return Err(Error::Gpu(format!(
                "a {w}×{h} field needs {} bytes in bands of at most {} bytes, more than {FIELD_BANDS} bands",
                spec.cells() as u64 * FIELD_BYTES,
                self.binding_limit
            )));
        }
        let band_cells = fp.band_cells as u64;
        let cells = spec.cells() as u64;
        let mut dist = Vec::new();
        let mut check = Vec::new();
        for b in 0..FIELD_BANDS {
            // Bands past the field's end are bound as one-word placeholders.
            let n = band_len(cells, band_cells, b).max(1);
            dist.push(self.storage("field", n * FIELD_BYTES, wgpu::BufferUsages::empty())?);
            check.push(self.storage("field checks", n * 4, wgpu::BufferUsages::empty())?);
        }
        // (0, 0) is unreached; the source holds the bias (1, 0).
        let mut enc = self.device.create_command_encoder(&Default::default());
        for d in &dist {
            enc.clear_buffer(d, 0, None);
        }
        self.queue.submit([enc.finish()]);
        let (sb, si) = (
            (fp.source as u64 / band_cells) as usize,
            fp.source as u64 % band_cells,
        );
        self.queue
            .write_buffer(&dist[sb], si * 8, bytemuck::cast_slice(&[1u32, 0]));
        self.queue
            .write_buffer(&check[sb], si * 4, bytemuck::bytes_of(&fx_check([1, 0])));
        // The header, flags[2][tiles], lists[2][tiles] and the repair's dirty[tiles].
        let mut state = vec![0u32; HEADER + 5 * tiles];
        let start_tile = (source.0 / TILE) * tiles_x + source.1 / TILE;
        // List 0, current, holds the source's tile: one pass and one visit so far.
        let head = FieldHeader {
            lengths: [1, 0],
            passes: 1,
            tile_visits: 1,
            ..Default::default()
        };
        state[..HEADER].copy_from_slice(bytemuck::cast_slice(&[head]));
        state[HEADER + start_tile] = 1;
        state[HEADER + 2 * tiles] = start_tile as u32;
        let state_buf = self.storage(
            "field worklists",
            state.len() as u64 * 4,
            wgpu::BufferUsages::empty(),
        )?;
        self.queue
            .write_buffer(&state_buf, 0, bytemuck::cast_slice(&state));
        let mut field = DeviceField {
            params: fp,
            unit,
            dist,
            check,
            state: state_buf,
            source,
            passes: 0,
            tile_visits: 0,
            sweeps: 0,
        };
        let head = self.run_passes(costs, &field, self.relaxation(solver))?;
        field.passes = head.passes;
        field.tile_visits = head.tile_visits as u64;
        field.sweeps = head.sweeps as u64;
        Ok(field)
    }

    fn relaxation(&self, solver: super::FieldSolver) -> &wgpu::ComputePipeline {
        match solver {
            super::FieldSolver::Sweeps => &self.pipelines.path_field,
            super::FieldSolver::Ordered => &self.pipelines.path_field_ordered,
        }
    }

    /// Runs passes of `pipeline` (the relaxation, or the repair's withdrawal) over the
    /// field's worklists until the current one runs dry; the header then.
    fn run_passes(
        &self,
        costs: &DeviceCosts,
        field: &DeviceField,
        pipeline: &wgpu::ComputePipeline,
    ) -> Result<FieldHeader> {
        let tiles = field.params.tiles;
        let uni = self.uniform("field params", &field.params);
        let bg = self.bind(
            pipeline,
            &[
                &uni,
                &costs.buffer,
                &field.dist[0],
                &field.state,
                &field.check[0],
                &field.dist[1],
                &field.dist[2],
                &field.check[1],
                &field.check[2],
            ],
        );
        // On a software adapter each idle workgroup of a pass costs ~40 µs, but each
        // invocation may loop only 65,535 times a dispatch: few workgroups on small grids
        // (whose passes are many and light), more as the grid, and a pass's share, grows.
        let groups = if self.summary.is_software() {
            (tiles / 512).clamp(8, self.field_workgroups)
        } else {
            self.field_workgroups
        }
        .min(tiles)
        .max(1);
        let mut batch = 8;
        let mut queued = 0u64;
        loop {
            let head = self.read_header(field)?;
            if head.lengths[head.current as usize % 2] == 0 {
                return Ok(head);
            }
            // Every pass settles at least one tile for good, so this bounds the work.
            if queued > 64 + 4 * tiles as u64 * tiles as u64 {
                return Err(Error::Numerical(format!(
                    "the device field did not converge after {queued} passes"
                )));
            }
            let mut enc = self.device.create_command_encoder(&Default::default());
            {
                let mut pass = enc.begin_compute_pass(&Default::default());
                pass.set_pipeline(pipeline);
                pass.set_bind_group(0, &bg, &[]);
                for _ in 0..batch {
                    pass.dispatch_workgroups(groups, 1, 1);
                }
            }
            self.queue.submit([enc.finish()]);
            queued += batch as u64;
            batch = (batch * 2).min(64);
        }
    }

    fn read_header(&self, field: &DeviceField) -> Result<FieldHeader> {
        let head: Vec<FieldHeader> =
            self.read(&field.state, 0, std::mem::size_of::<FieldHeader>() as u64)?;
        Ok(head[0])
    }

    /// Repairs `field`, made on the cost map `old`, for `costs`: the cells whose cost
    /// changed, then the withdrawal of the values they invalidated and the relaxation from
    /// the tiles touched (`path_field.wgsl`'s repair). The number of cells changed, or
    /// `None` where they reach more than [`REPAIR_FRACTION`] of the tiles (a new field is
    /// then cheaper, and the caller makes one; `field` is left unusable).
    fn repair(
        &self,
        costs: &DeviceCosts,
        field: &mut DeviceField,
        old: &super::Pooled,
        solver: super::FieldSolver,
    ) -> Result<Option<u32>> {
        let (tiles_x, tiles) = (field.params.tiles_x, field.params.tiles);
        let head = FieldHeader {
            passes: 1,
            ..Default::default()
        };
        self.queue
            .write_buffer(&field.state, 0, bytemuck::bytes_of(&head));
        let uni = self.uniform("field params", &field.params);
        let diff = self.bind_at(
            &self.pipelines.path_diff,
            &[(0, &uni), (1, &costs.buffer), (3, &field.state), (9, old)],
        );
        let mut enc = self.device.create_command_encoder(&Default::default());
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            pass.set_pipeline(&self.pipelines.path_diff);
            pass.set_bind_group(0, &diff, &[]);
            pass.dispatch_workgroups(tiles_x, tiles / tiles_x, 1);
        }
        self.queue.submit([enc.finish()]);
        let seeded = self.read_header(field)?;
        let changed = seeded.changed;
        if seeded.lengths[0] == 0 {
            field.passes = 0;
            field.tile_visits = 0;
            field.sweeps = 0;
            return Ok(Some(0));
        }
        if seeded.lengths[0] as f64 > REPAIR_FRACTION * tiles as f64 {
            return Ok(None);
        }
        self.run_passes(costs, field, &self.pipelines.path_withdraw)?;
        let collect = self.bind_at(
            &self.pipelines.path_collect,
            &[(0, &uni), (3, &field.state)],
        );
        let mut enc = self.device.create_command_encoder(&Default::default());
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            pass.set_pipeline(&self.pipelines.path_collect);
            pass.set_bind_group(0, &collect, &[]);
            pass.dispatch_workgroups(tiles.div_ceil(64), 1, 1);
        }
        self.queue.submit([enc.finish()]);
        let relaxed = self.run_passes(costs, field, self.relaxation(solver))?;
        field.passes = relaxed.passes;
        field.tile_visits = relaxed.tile_visits as u64;
        field.sweeps = relaxed.sweeps as u64;
        Ok(Some(changed))
    }

    /// The field the next [`Gpu::plan`] to the same goal repairs (the last plan's), read
    /// back as [`Gpu::read_field`] reads one; `None` where none is kept.
    pub fn read_kept_field(&self) -> Result<Option<Vec<f64>>> {
        let slot = self
            .field_cache
            .lock()
            .map_err(|_| Error::Numerical("the device field cache was poisoned".into()))?;
        slot.as_ref().map(|c| self.read_field(&c.field)).transpose()
    }

    /// Reads a device field back: cost from the source at every cell, infinite where
    /// unreachable.
    pub fn read_field(&self, field: &DeviceField) -> Result<Vec<f64>> {
        let cells = field.params.width as u64 * field.params.height as u64;
        let band_cells = field.params.band_cells as u64;
        crate::memory::check(
            format!(
                "reading a {}×{} field back from the device (its words, the costs in f64, and a band's staging)",
                field.params.width, field.params.height
            ),
            cells as u128 * 16 + band_cells as u128 * 8,
        )?;
        let mut v: Vec<[u32; 2]> = Vec::with_capacity(cells as usize);
        for (b, band) in field.dist.iter().enumerate() {
            let n = band_len(cells, band_cells, b as u64);
            if n > 0 {
                v.extend(self.read::<[u32; 2]>(band, 0, n * 8)?);
            }
        }
        Ok(v.iter()
            .map(|[lo, hi]| match ((*hi as u64) << 32) | *lo as u64 {
                0 => f64::INFINITY,
                units => (units - 1) as f64 * field.unit,
            })
            .collect())
    }

    /// The route from `from` to the field's source, by descent on the device (the CPU
    /// planner's rule: see `path_route.wgsl`), its cells from `from` to the source. The cost
    /// is summed in units with `params` (those the field was made with) by the CPU planner's
    /// rule ([`StepUnits`]), so it is the field's value at `from`, exactly.
    pub fn route_on_device(
        &self,
        costs: &DeviceCosts,
        field: &DeviceField,
        params: PlanParams,
        from: Cell,
    ) -> Result<Route> {
        let spec = costs.spec;
        let w = spec.width();
        crate::plan::check_on_grid(&spec, from, crate::Endpoint::Start)?;
        // Cells one dispatch may walk: on a software adapter fewer than its loop limiter
        // allows an invocation (path_route.wgsl), elsewhere the whole route.
        let cap = (spec.cells() as u64).min((self.binding_limit / 8).saturating_sub(1)) as u32;
        let per_dispatch = if self.summary.is_software() {
            cap.min(60_000)
        } else {
            cap
        };
        let mut fp = field.params;
        fp.origin = spec.index(from.0, from.1) as u32;
        fp.max_route = per_dispatch;
        let uni = self.uniform("route params", &fp);
        let out = self.storage(
            "route",
            8 + per_dispatch as u64 * 8,
            wgpu::BufferUsages::empty(),
        )?;
        let bg = self.bind(
            &self.pipelines.path_route,
            &[
                &uni,
                &costs.buffer,
                &field.dist[0],
                &out,
                &field.dist[1],
                &field.dist[2],
            ],
        );
        let at = |cell: u32| (cell as usize / w, cell as usize % w);
        let mut pairs: Vec<[u32; 2]> = Vec::new();
        loop {
            if self.poison {
                self.fill(&out, super::POISON);
            }
            let mut enc = self.device.create_command_encoder(&Default::default());
            {
                let mut pass = enc.begin_compute_pass(&Default::default());
                pass.set_pipeline(&self.pipelines.path_route);
                pass.set_bind_group(0, &bg, &[]);
                pass.dispatch_workgroups(1, 1, 1);
            }
            self.queue.submit([enc.finish()]);
            let head: Vec<RouteStatus> = self.read(&out, 0, 8)?;
            let (n, status) = (head[0].cells as usize, head[0].status);
            if status == 1 {
                return Err(crate::plan::unreachable(from, field.source));
            }
            let walked: Vec<[u32; 2]> = self.read(&out, 8, n as u64 * 8)?;
            // A dispatch after the first starts where the last stopped: that cell once.
            let skip = usize::from(!pairs.is_empty());
            pairs.extend_from_slice(walked.get(skip..).unwrap_or_default());
            let last = pairs.last().map_or(fp.origin, |p| p[0]);
            match status {
                0 if last == fp.source => break,
                3 if (pairs.len() as u64) < spec.cells() as u64 => {
                    fp.origin = last;
                    self.queue.write_buffer(&uni, 0, bytemuck::bytes_of(&fp));
                }
                _ => {
                    let (r, c) = at(last);
                    return Err(Error::Numerical(format!(
                        "the descent from (row {}, col {}) {} at (row {r}, col {c}) after {} cells",
                        from.0,
                        from.1,
                        match status {
                            2 => "found no lower neighbour",
                            3 => "grew longer than the grid",
                            _ => "stopped short of the field's source",
                        },
                        pairs.len()
                    )));
                }
            }
        }
        let cells: Vec<Cell> = pairs.iter().map(|p| at(p[0])).collect();
        let rule = StepUnits::new(spec.resolution(), params)?;
        let mut units = 0u64;
        let mut length = 0.0;
        let res = spec.resolution();
        for k in (1..pairs.len()).rev() {
            let ((a, ca), (b, cb)) = ((cells[k], pairs[k][1]), (cells[k - 1], pairs[k - 1][1]));
            let diagonal = a.0 != b.0 && a.1 != b.1;
            let Some(step) = rule.step(cb as u8, ca as u8, diagonal) else {
                return Err(Error::Numerical(format!(
                    "the device route crosses a blocked cell at (row {}, col {})",
                    b.0, b.1
                )));
            };
            units += step;
            length += if diagonal {
                std::f64::consts::SQRT_2
            } else {
                1.0
            } * res;
        }
        Ok(Route {
            cells,
            units,
            cost: units as f64 * rule.unit(),
            length,
            work: crate::plan::PlanWork {
                passes: Some(field.passes),
                tile_visits: Some(field.tile_visits),
                ..Default::default()
            },
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn params_match_the_shader_layout() {
        assert_eq!(std::mem::size_of::<FieldParams>(), 48 + 2048);
        assert_eq!(std::mem::size_of::<RouteStatus>(), 8);
        assert_eq!(std::mem::size_of::<FieldHeader>(), 32);
    }
}
