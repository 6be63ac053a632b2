//! The shortest-path field on the device, and the route from it.
//!
//! `path_field.wgsl` relaxes each active 16×16 tile to convergence in workgroup memory;
//! tiles whose border improved put their neighbours on the next worklist, and
//! `path_field_next.wgsl` turns that list into the next pass's indirect dispatch, so only
//! tiles with work are dispatched and the global pass count grows with the grid's
//! diameter over the tile size. The host queues passes in batches and reads back four
//! words between batches to see whether the worklist ran dry.
//!
//! The route is read off the field on the device (`path_route.wgsl`, steepest descent
//! from the goal): a descent is one short sequential walk, so one invocation does it where
//! the field already is, and only the route's cells come back, never the field. The host
//! sums the route's cost in f64 from the cost bytes written beside each cell.

use super::Gpu;
use super::fuse::DeviceCosts;
use crate::plan::{Cell, PlanParams, Route};
use crate::{Error, Result};

/// The kernel's tile side, cells.
pub const TILE: usize = 16;
/// Field values at or above this are unreached (`UNREACHED` in the shaders).
const UNREACHED: f32 = 3.0e38;

/// Keep in sync with `shaders/path_field.wgsl` and `shaders/path_route.wgsl` `Params`.
#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub(crate) struct FieldParams {
    width: u32,
    height: u32,
    tiles_x: u32,
    tiles: u32,
    corner_cutting: u32,
    allow_unknown: u32,
    start: u32,
    goal: u32,
    neutral: f32,
    factor: f32,
    res: f32,
    max_route: u32,
}

/// A field on the device.
#[derive(Debug)]
pub struct DeviceField {
    params: FieldParams,
    dist: wgpu::Buffer,
    start: Cell,
    /// Global passes that dispatched at least one tile.
    pub passes: u32,
}

fn inside(spec: &crate::GridSpec, cell: Cell, what: &str) -> Result<()> {
    let (w, h) = (spec.width(), spec.height());
    if cell.0 >= h || cell.1 >= w {
        return Err(Error::InvalidArgument(format!(
            "the {what} cell (row {}, col {}) is outside the {w}×{h} grid",
            cell.0, cell.1
        )));
    }
    Ok(())
}

impl Gpu {
    /// The cost-to-go field from `start` over `costs`, left on the device.
    pub fn field_on_device(
        &self,
        costs: &DeviceCosts,
        params: PlanParams,
        start: Cell,
    ) -> Result<DeviceField> {
        let spec = costs.spec;
        let (w, h) = (spec.width(), spec.height());
        inside(&spec, start, "start")?;
        let tiles_x = w.div_ceil(TILE);
        let tiles = tiles_x * h.div_ceil(TILE);
        let fp = FieldParams {
            width: w as u32,
            height: h as u32,
            tiles_x: tiles_x as u32,
            tiles: tiles as u32,
            corner_cutting: params.corner_cutting as u32,
            allow_unknown: params.allow_unknown as u32,
            start: spec.index(start.0, start.1) as u32,
            goal: 0,
            neutral: params.neutral as f32,
            factor: params.factor as f32,
            res: spec.resolution() as f32,
            max_route: 0,
        };
        let dist = self.storage(
            "field",
            spec.cells() as u64 * 4,
            wgpu::BufferUsages::empty(),
        )?;
        // Unreached everywhere (this also overwrites any poison), 0 at the start.
        self.fill(&dist, UNREACHED.to_bits());
        self.queue
            .write_buffer(&dist, fp.start as u64 * 4, bytemuck::bytes_of(&0.0f32));
        let mut state = vec![0u32; 4 + 4 * tiles];
        let start_tile = (start.0 / TILE) * tiles_x + start.1 / TILE;
        // List 0 holds the start tile; list 1 (empty) counts as just processed, so the first
        // path_field_next switches to list 0.
        state[0] = 1;
        state[2] = 1;
        state[4 + start_tile] = 1;
        state[4 + 2 * tiles] = start_tile as u32;
        let state_buf = self.upload("field worklists", &state);
        let args = self.storage("field dispatch", 12, wgpu::BufferUsages::INDIRECT)?;
        let uni = self.uniform("field params", &fp);
        let relax = self.bind(
            &self.pipelines.path_field,
            &[&uni, &costs.buffer, &dist, &state_buf],
        );
        let next = self.bind(&self.pipelines.path_field_next, &[&state_buf, &args]);
        let encode_next = |pass: &mut wgpu::ComputePass<'_>| {
            pass.set_pipeline(&self.pipelines.path_field_next);
            pass.set_bind_group(0, &next, &[]);
            pass.dispatch_workgroups(1, 1, 1);
        };
        {
            let mut enc = self.device.create_command_encoder(&Default::default());
            let mut pass = enc.begin_compute_pass(&Default::default());
            encode_next(&mut pass);
            drop(pass);
            self.queue.submit([enc.finish()]);
        }
        let mut batch = 8;
        let mut queued = 0u64;
        loop {
            let mut enc = self.device.create_command_encoder(&Default::default());
            {
                let mut pass = enc.begin_compute_pass(&Default::default());
                for _ in 0..batch {
                    pass.set_pipeline(&self.pipelines.path_field);
                    pass.set_bind_group(0, &relax, &[]);
                    pass.dispatch_workgroups_indirect(&args, 0);
                    encode_next(&mut pass);
                }
            }
            self.queue.submit([enc.finish()]);
            queued += batch as u64;
            let head: Vec<u32> = self.read(&state_buf, 0, 16)?;
            if head[head[2] as usize] == 0 {
                return Ok(DeviceField {
                    params: fp,
                    dist,
                    start,
                    passes: head[3],
                });
            }
            // Every pass settles at least one tile for good, so this bounds the work.
            if queued > 64 + 4 * tiles as u64 * tiles as u64 {
                return Err(Error::Numerical(format!(
                    "the device field did not converge after {queued} passes"
                )));
            }
            batch = (batch * 2).min(256);
        }
    }

    /// Reads a device field back: cost from the start at every cell, infinite where unreachable.
    pub fn read_field(&self, field: &DeviceField) -> Result<Vec<f64>> {
        let cells = (field.params.width * field.params.height) as u64;
        let v: Vec<f32> = self.read(&field.dist, 0, cells * 4)?;
        Ok(v.iter()
            .map(|d| {
                if *d >= UNREACHED {
                    f64::INFINITY
                } else {
                    *d as f64
                }
            })
            .collect())
    }

    /// The route from the field's start to `goal`, by descent on the device. The cost is
    /// summed in f64 with `params` (those the field was made with).
    pub fn route_on_device(
        &self,
        costs: &DeviceCosts,
        field: &DeviceField,
        params: PlanParams,
        goal: Cell,
    ) -> Result<Route> {
        let spec = costs.spec;
        let w = spec.width();
        inside(&spec, goal, "goal")?;
        let max_route =
            (spec.cells() as u64).min((self.binding_limit / 8).saturating_sub(1)) as u32;
        let mut fp = field.params;
        fp.goal = spec.index(goal.0, goal.1) as u32;
        fp.max_route = max_route;
        let uni = self.uniform("route params", &fp);
        let out = self.storage(
            "route",
            8 + max_route as u64 * 8,
            wgpu::BufferUsages::empty(),
        )?;
        let bg = self.bind(
            &self.pipelines.path_route,
            &[&uni, &costs.buffer, &field.dist, &out],
        );
        let mut enc = self.device.create_command_encoder(&Default::default());
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            pass.set_pipeline(&self.pipelines.path_route);
            pass.set_bind_group(0, &bg, &[]);
            pass.dispatch_workgroups(1, 1, 1);
        }
        self.queue.submit([enc.finish()]);
        let head: Vec<u32> = self.read(&out, 0, 8)?;
        let (n, status) = (head[0] as usize, head[1]);
        match status {
            0 => {}
            1 => {
                return Err(Error::InvalidArgument(format!(
                    "the goal cell (row {}, col {}) cannot be reached from the start cell (row {}, col {})",
                    goal.0, goal.1, field.start.0, field.start.1
                )));
            }
            _ => {
                return Err(Error::Numerical(format!(
                    "the descent from the goal (row {}, col {}) {} after {n} cells",
                    goal.0,
                    goal.1,
                    if status == 2 {
                        "found no lower neighbour"
                    } else {
                        "grew too long"
                    }
                )));
            }
        }
        let pairs: Vec<[u32; 2]> = self.read(&out, 8, n as u64 * 8)?;
        let mut cells = Vec::with_capacity(n);
        let mut cost = 0.0;
        let mut length = 0.0;
        let res = spec.resolution();
        for (k, [cell, c]) in pairs.iter().enumerate().rev() {
            let here = (*cell as usize / w, *cell as usize % w);
            if k + 1 < n {
                let [prev, pc] = pairs[k + 1];
                let prev = (prev as usize / w, prev as usize % w);
                let d = if prev.0 != here.0 && prev.1 != here.1 {
                    std::f64::consts::SQRT_2
                } else {
                    1.0
                };
                let (wa, wb) = (params.weight(pc as u8), params.weight(*c as u8));
                let (Some(wa), Some(wb)) = (wa, wb) else {
                    return Err(Error::Numerical(format!(
                        "the device route crosses a blocked cell at (row {}, col {})",
                        here.0, here.1
                    )));
                };
                cost += d * res * 0.5 * (wa + wb);
                length += d * res;
            }
            cells.push(here);
        }
        Ok(Route {
            cells,
            cost,
            length,
            expanded: 0,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn params_match_the_shader_layout() {
        assert_eq!(std::mem::size_of::<FieldParams>(), 48);
    }
}
