//! The GPU backend: WGSL compute kernels (`shaders/`) run through `wgpu`, with the CPU
//! paths of this crate and the `amg-cpu-ref` crate as their oracle.
//!
//! A [`Gpu`] is made once and reused: instance, adapter, device, queue and every compute
//! pipeline. The kernels are
//!
//! * [`rbf_predict`] — `rbf_predict.wgsl`: GP mean and variance at every cell, exact or compact;
//! * [`fuse`] — `fuse.wgsl`: layers and weights into the u8 cost map;
//! * [`path_field`] — `path_field.wgsl`: the shortest-path field by tile-local relaxation over a
//!   worklist of tiles, and `path_route.wgsl`: the route by steepest descent of the field,
//!   on the device, so only the route comes back.
//!
//! Grids larger than the device's storage-binding limit are processed in bands of rows
//! (each band its own buffer), never refused for their size alone.

pub mod fuse;
pub mod path_field;
pub mod rbf_predict;

use crate::{Error, Result};
use std::sync::{Arc, Mutex, mpsc};

pub use crate::backend::BackendChoice;

/// What wgpu reports about one adapter, and the limits that matter to amg.
#[derive(Debug, Clone, serde::Serialize)]
pub struct AdapterSummary {
    /// The adapter's name.
    pub name: String,
    /// The graphics API (Vulkan, Metal, Dx12, Gl).
    pub backend: String,
    /// Discrete, integrated, virtual, CPU (a software adapter) or other.
    pub device_type: String,
    /// The driver and its version.
    pub driver: String,
    /// The largest storage buffer one binding may cover, bytes.
    pub max_storage_buffer_binding_size: u64,
    /// The largest buffer, bytes.
    pub max_buffer_size: u64,
    /// Storage buffers one compute stage may bind.
    pub max_storage_buffers_per_shader_stage: u32,
    /// Workgroup memory, bytes.
    pub max_compute_workgroup_storage_size: u32,
    /// Invocations in one workgroup.
    pub max_compute_invocations_per_workgroup: u32,
    /// Workgroups along one dimension of a dispatch.
    pub max_compute_workgroups_per_dimension: u32,
}

impl AdapterSummary {
    fn of(adapter: &wgpu::Adapter) -> Self {
        let info = adapter.get_info();
        let l = adapter.limits();
        AdapterSummary {
            name: info.name,
            backend: format!("{:?}", info.backend),
            device_type: format!("{:?}", info.device_type),
            driver: format!("{} {}", info.driver, info.driver_info)
                .trim()
                .to_string(),
            max_storage_buffer_binding_size: l.max_storage_buffer_binding_size,
            max_buffer_size: l.max_buffer_size,
            max_storage_buffers_per_shader_stage: l.max_storage_buffers_per_shader_stage,
            max_compute_workgroup_storage_size: l.max_compute_workgroup_storage_size,
            max_compute_invocations_per_workgroup: l.max_compute_invocations_per_workgroup,
            max_compute_workgroups_per_dimension: l.max_compute_workgroups_per_dimension,
        }
    }

    /// Whether this is a software adapter (a CPU emulating a GPU, such as lavapipe).
    pub fn is_software(&self) -> bool {
        self.device_type == "Cpu"
    }
}

fn instance() -> wgpu::Instance {
    wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env())
}

/// Every adapter wgpu sees on this machine.
pub fn adapters() -> Vec<AdapterSummary> {
    pollster::block_on(instance().enumerate_adapters(wgpu::Backends::all()))
        .iter()
        .map(AdapterSummary::of)
        .collect()
}

/// Preference among adapters: discrete, integrated, virtual, then software.
fn rank(t: wgpu::DeviceType) -> u8 {
    match t {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Other => 3,
        wgpu::DeviceType::Cpu => 4,
    }
}

/// An open device with every amg pipeline compiled.
pub struct Gpu {
    device: wgpu::Device,
    queue: wgpu::Queue,
    summary: AdapterSummary,
    /// The largest binding amg uses, bytes: the device's limit, or lower when forced.
    binding_limit: u64,
    /// Whether outputs are filled with [`POISON`] before each kernel writes them.
    poison: bool,
    /// Workgroups per path_field pass: enough to fill a hardware GPU; on a software adapter
    /// the most a pass uses (see `field`), since each idle workgroup costs ~40 µs there.
    field_workgroups: u32,
    /// Chunk pairs per `rbf_predict` dispatch: the software adapter stops every loop after
    /// 65,535 iterations per invocation, so there a dense tile is split over dispatches.
    rbf_pairs_per_dispatch: usize,
    /// How path_field settles a tile.
    field_solver: FieldSolver,
    pipelines: Pipelines,
    /// The field of the last plan, which the next plan to the same goal repairs.
    field_cache: Mutex<Option<path_field::FieldCache>>,
    pool: Arc<Mutex<Pool>>,
    /// The first error the device reported since the last wait (wgpu's default is to
    /// panic); returned by the next [`Gpu::finish`] or readback.
    errors: Arc<Mutex<Option<String>>>,
}

/// How `path_field.wgsl` sweeps a tile to convergence.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FieldSolver {
    /// Double-buffered sweeps, every cell from its neighbours' values of the last sweep:
    /// race-free on any device; the hardware default.
    Sweeps,
    /// In-place sweeps in four alternating orders (`ordered_sweeps`): where a workgroup's
    /// invocations run in groups one after another (software adapters), a sweep carries
    /// the front along its order, so a tile converges in fewer sweeps. Small worklists
    /// are run on by one workgroup within a dispatch (`persist_small_lists`), since a
    /// dispatch costs a software adapter more than a few tiles.
    Ordered,
}

/// Device buffers kept for reuse: a replan asks for the same sizes again and again, and
/// on some devices (the software adapter among them) creating a large buffer costs more
/// than the kernel that fills it.
#[derive(Default)]
struct Pool {
    free: Vec<wgpu::Buffer>,
    bytes: u64,
}

/// The most bytes the pool keeps idle (the oldest go first).
const POOL_BYTES: u64 = 512 << 20;

/// A device buffer from the pool, given back when dropped. Its contents are whatever the
/// last user left: every kernel's host side writes or clears what it reads.
pub struct Pooled {
    buffer: wgpu::Buffer,
    /// The pool it goes back to; `None` for uploads, which are made anew each time.
    pool: Option<Arc<Mutex<Pool>>>,
}

impl std::ops::Deref for Pooled {
    type Target = wgpu::Buffer;
    fn deref(&self) -> &wgpu::Buffer {
        &self.buffer
    }
}

impl std::fmt::Debug for Pooled {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Pooled")
            .field("size", &self.buffer.size())
            .finish()
    }
}

impl Drop for Pooled {
    fn drop(&mut self) {
        // A poisoned lock only means another thread panicked mid-update: skip pooling.
        let Some(Ok(mut pool)) = self.pool.as_ref().map(|p| p.lock()) else {
            return;
        };
        if self.buffer.size() > POOL_BYTES {
            return;
        }
        pool.bytes += self.buffer.size();
        pool.free.push(self.buffer.clone());
        // Over the cap, the buffers idle longest go first.
        while pool.bytes > POOL_BYTES {
            let old = pool.free.remove(0);
            pool.bytes -= old.size();
        }
    }
}

/// The pattern outputs are poisoned with (a quiet f32 NaN; as u8 cells 0xC0 and 0x7F).
pub const POISON: u32 = 0x7fc0_c07f;

impl std::fmt::Debug for Gpu {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Gpu")
            .field("adapter", &self.summary.name)
            .field("binding_limit", &self.binding_limit)
            .finish()
    }
}

struct Pipelines {
    rbf_predict: wgpu::ComputePipeline,
    /// `rbf_predict.wgsl`'s entry point `tile_least`.
    tile_least: wgpu::ComputePipeline,
    fuse: wgpu::ComputePipeline,
    path_field: wgpu::ComputePipeline,
    path_field_ordered: wgpu::ComputePipeline,
    /// The repair's kernels (`path_field.wgsl`'s entry points `diff_costs`, `withdraw` and
    /// `collect_dirty`).
    path_diff: wgpu::ComputePipeline,
    path_withdraw: wgpu::ComputePipeline,
    path_collect: wgpu::ComputePipeline,
    path_route: wgpu::ComputePipeline,
}

/// The WGSL sources, by kernel name (keep in step with `shaders/`); a kernel that uses a
/// snippet of `shaders/shared/` has it prepended.
pub const SHADERS: [(&str, &str); 4] = [
    (
        "rbf_predict",
        include_str!("../../shaders/rbf_predict.wgsl"),
    ),
    ("fuse", include_str!("../../shaders/fuse.wgsl")),
    (
        "path_field",
        concat!(
            include_str!("../../shaders/shared/field_common.wgsl"),
            include_str!("../../shaders/path_field.wgsl")
        ),
    ),
    (
        "path_route",
        concat!(
            include_str!("../../shaders/shared/field_common.wgsl"),
            include_str!("../../shaders/path_route.wgsl")
        ),
    ),
];

/// The WGSL source of the kernel `name`; an error for a name no kernel has (rather than
/// an empty module that fails later, or not at all).
pub fn shader_source(name: &str) -> Result<&'static str> {
    SHADERS
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, s)| *s)
        .ok_or_else(|| {
            Error::Gpu(format!(
                "no WGSL kernel is named `{name}` (the kernels: {})",
                SHADERS.map(|(n, _)| n).join(", ")
            ))
        })
}

impl Gpu {
    /// Opens the preferred adapter: a hardware one, or with `software_ok` a software one
    /// too. `Ok(None)` when there is no acceptable adapter.
    pub fn open(software_ok: bool) -> Result<Option<Gpu>> {
        let inst = instance();
        let mut all = pollster::block_on(inst.enumerate_adapters(wgpu::Backends::all()));
        all.retain(|a| software_ok || a.get_info().device_type != wgpu::DeviceType::Cpu);
        all.sort_by_key(|a| rank(a.get_info().device_type));
        let Some(adapter) = all.into_iter().next() else {
            return Ok(None);
        };
        let summary = AdapterSummary::of(&adapter);
        // On the software adapter every idle workgroup costs ~40 µs, and each invocation
        // may run only 65,535 loop iterations per dispatch (gallivm's loop limiter): up to
        // 32 field workgroups (fewer on small grids, see `field`) keep a pass's share of a
        // large grid's tiles well under that, and rbf_predict splits dense tiles.
        let (field_workgroups, rbf_pairs_per_dispatch) = if summary.is_software() {
            (32, 192)
        } else {
            (1024, usize::MAX / 2)
        };
        let field_solver = if summary.is_software() {
            FieldSolver::Ordered
        } else {
            FieldSolver::Sweeps
        };
        let limits = adapter.limits();
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("amg"),
            required_features: wgpu::Features::empty(),
            required_limits: limits.clone(),
            experimental_features: wgpu::ExperimentalFeatures::disabled(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        }))
        .map_err(|e| gpu_error(format!("cannot open {}: {e}", summary.name)))?;
        let errors: Arc<Mutex<Option<String>>> = Arc::default();
        let sink = Arc::clone(&errors);
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            if let Ok(mut first) = sink.lock() {
                first.get_or_insert_with(|| e.to_string());
            }
        }));
        let binding_limit = limits
            .max_storage_buffer_binding_size
            .min(limits.max_buffer_size);
        // Every kernel writes its workgroup memory before reading it, so wgpu's zeroing of
        // it at each workgroup's start is left out (on the software adapter it is a loop
        // and a barrier per workgroup, per pass of the field).
        let make_entry =
            |name: &str, entry: &str, constants: &[(&str, f64)]| -> Result<wgpu::ComputePipeline> {
                let src = shader_source(name)?;
                let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
                    label: Some(name),
                    source: wgpu::ShaderSource::Wgsl(src.into()),
                });
                Ok(
                    device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                        label: Some(name),
                        layout: None,
                        module: &module,
                        entry_point: Some(entry),
                        compilation_options: wgpu::PipelineCompilationOptions {
                            constants,
                            zero_initialize_workgroup_memory: false,
                        },
                        cache: None,
                    }),
                )
            };
        let make_with = |name: &str, constants: &[(&str, f64)]| make_entry(name, "main", constants);
        let make = |name: &str| make_with(name, &[]);
        let pipelines = Pipelines {
            rbf_predict: make("rbf_predict")?,
            tile_least: make_entry("rbf_predict", "tile_least", &[])?,
            fuse: make("fuse")?,
            path_field: make("path_field")?,
            path_field_ordered: make_with(
                "path_field",
                &[("ordered_sweeps", 1.0), ("persist_small_lists", 1.0)],
            )?,
            path_diff: make_entry("path_field", "diff_costs", &[])?,
            path_withdraw: make_entry("path_field", "withdraw", &[])?,
            path_collect: make_entry("path_field", "collect_dirty", &[])?,
            path_route: make("path_route")?,
        };
        Ok(Some(Gpu {
            device,
            queue,
            summary,
            binding_limit,
            poison: false,
            field_workgroups,
            rbf_pairs_per_dispatch,
            field_solver,
            pipelines,
            field_cache: Mutex::new(None),
            pool: Arc::default(),
            errors,
        }))
    }

    /// The adapter in use.
    pub fn adapter(&self) -> &AdapterSummary {
        &self.summary
    }

    /// The largest buffer binding amg makes, bytes.
    pub fn binding_limit(&self) -> u64 {
        self.binding_limit
    }

    /// Lowers the binding limit amg plans its bands for (tests force banding with it).
    pub fn set_binding_limit(&mut self, bytes: u64) {
        self.binding_limit = bytes.clamp(1 << 12, self.binding_limit);
    }

    /// Bytes of device buffers idle in the pool, kept for the next call.
    pub fn pooled_bytes(&self) -> u64 {
        self.pool.lock().map_or(0, |p| p.bytes)
    }

    /// How the field settles a tile on this adapter (chosen by its type at open).
    pub fn field_solver(&self) -> FieldSolver {
        self.field_solver
    }

    /// Fills every output buffer with [`POISON`] before a kernel writes it, so that a cell
    /// the kernel misses shows as NaN (or a wrong cost) instead of a stale value. A test
    /// hook: only with the `test-hooks` feature (the workspace's tests turn it on).
    #[cfg(feature = "test-hooks")]
    pub fn set_poison(&mut self, on: bool) {
        self.poison = on;
    }

    /// A storage buffer holding `data`; an empty `data` gets one padding word, since a
    /// zero-sized binding is invalid. Made anew and written at creation, not pooled:
    /// writing a pooled buffer goes through a staging copy, which measured 3× slower for
    /// a 4096² map and two layers on the software adapter.
    fn upload<T: bytemuck::Pod>(&self, label: &str, data: &[T]) -> Pooled {
        use wgpu::util::DeviceExt;
        let bytes: &[u8] = bytemuck::cast_slice(data);
        let pad = [0u8; 4];
        let buffer = self
            .device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some(label),
                contents: if bytes.is_empty() { &pad } else { bytes },
                usage: wgpu::BufferUsages::STORAGE
                    | wgpu::BufferUsages::COPY_SRC
                    | wgpu::BufferUsages::COPY_DST,
            });
        Pooled { buffer, pool: None }
    }

    /// A uniform buffer holding `value`.
    fn uniform<T: bytemuck::Pod>(&self, label: &str, value: &T) -> wgpu::Buffer {
        use wgpu::util::DeviceExt;
        self.device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some(label),
                contents: bytemuck::bytes_of(value),
                usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            })
    }

    /// A buffer of `size` bytes and `usage` from the pool, or a new one.
    fn pooled(&self, label: &str, size: u64, usage: wgpu::BufferUsages) -> Pooled {
        let reused = self.pool.lock().ok().and_then(|mut pool| {
            let at = pool
                .free
                .iter()
                .position(|b| b.size() == size && b.usage() == usage)?;
            let b = pool.free.swap_remove(at);
            pool.bytes -= size;
            Some(b)
        });
        let buffer = reused.unwrap_or_else(|| {
            self.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size,
                usage,
                mapped_at_creation: false,
            })
        });
        Pooled {
            buffer,
            pool: Some(Arc::clone(&self.pool)),
        }
    }

    /// A storage buffer of `bytes` (rounded up to 4) from the pool; its contents are stale.
    fn storage(&self, label: &str, bytes: u64, extra: wgpu::BufferUsages) -> Result<Pooled> {
        let size = bytes.max(4).div_ceil(4) * 4;
        if size > self.binding_limit {
            return Err(gpu_error(format!(
                "{label} needs a {size}-byte buffer; the device binds at most {} bytes",
                self.binding_limit
            )));
        }
        Ok(self.pooled(
            label,
            size,
            wgpu::BufferUsages::STORAGE
                | wgpu::BufferUsages::COPY_SRC
                | wgpu::BufferUsages::COPY_DST
                | extra,
        ))
    }

    /// Fills `buffer` with the 32-bit pattern `word` (tests poison outputs with it).
    pub(crate) fn fill(&self, buffer: &wgpu::Buffer, word: u32) {
        let n = (buffer.size() / 4) as usize;
        self.queue
            .write_buffer(buffer, 0, bytemuck::cast_slice(&vec![word; n]));
    }

    fn bind(&self, pipeline: &wgpu::ComputePipeline, buffers: &[&wgpu::Buffer]) -> wgpu::BindGroup {
        let numbered: Vec<(u32, &wgpu::Buffer)> = buffers
            .iter()
            .enumerate()
            .map(|(i, b)| (i as u32, *b))
            .collect();
        self.bind_at(pipeline, &numbered)
    }

    /// A bind group of `buffers` at the binding numbers given (a kernel that uses only some
    /// of its module's bindings has only those in its layout).
    fn bind_at(
        &self,
        pipeline: &wgpu::ComputePipeline,
        buffers: &[(u32, &wgpu::Buffer)],
    ) -> wgpu::BindGroup {
        let layout = pipeline.get_bind_group_layout(0);
        let entries: Vec<wgpu::BindGroupEntry> = buffers
            .iter()
            .map(|(i, b)| wgpu::BindGroupEntry {
                binding: *i,
                resource: b.as_entire_binding(),
            })
            .collect();
        self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: None,
            layout: &layout,
            entries: &entries,
        })
    }

    /// Copies `bytes` of `buffer` from `offset` back to the host.
    fn read<T: bytemuck::Pod>(
        &self,
        buffer: &wgpu::Buffer,
        offset: u64,
        bytes: u64,
    ) -> Result<Vec<T>> {
        let size = bytes.div_ceil(4) * 4;
        let staging = self.pooled(
            "readback",
            size.max(4),
            wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        );
        let mut enc = self.device.create_command_encoder(&Default::default());
        enc.copy_buffer_to_buffer(buffer, offset, &staging, 0, size);
        self.queue.submit([enc.finish()]);
        let slice = staging.slice(..size);
        let (tx, rx) = mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        self.finish()?;
        rx.recv()
            .map_err(|e| gpu_error(format!("readback lost: {e}")))?
            .map_err(|e| gpu_error(format!("readback failed: {e}")))?;
        let view = slice
            .get_mapped_range()
            .map_err(|e| gpu_error(format!("readback failed: {e}")))?;
        let out = bytemuck::cast_slice::<u8, T>(&view[..bytes as usize]).to_vec();
        drop(view);
        staging.unmap();
        self.reported()?;
        Ok(out)
    }

    /// The error the device reported since the last call, if any.
    fn reported(&self) -> Result<()> {
        let first = self.errors.lock().ok().and_then(|mut e| e.take());
        match first {
            Some(message) => Err(gpu_error(format!(
                "the device reported an error: {message}"
            ))),
            None => Ok(()),
        }
    }

    /// Waits until the device has finished everything submitted (benches time with it).
    pub fn finish(&self) -> Result<()> {
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| gpu_error(format!("the device did not finish: {e}")))?;
        self.reported()
    }
}

fn gpu_error(message: String) -> Error {
    Error::Gpu(message)
}

/// The compute backend chosen for a run.
#[derive(Debug)]
pub enum Compute {
    /// The CPU paths.
    Cpu,
    /// A device.
    Gpu(Box<Gpu>),
}

impl Compute {
    /// Resolves a choice: returns the backend and, where `auto` fell back to the CPU or
    /// picked a device, a one-line notice for the user.
    pub fn select(choice: BackendChoice) -> Result<(Compute, Option<String>)> {
        match choice {
            BackendChoice::Cpu => Ok((Compute::Cpu, None)),
            BackendChoice::Gpu => match Gpu::open(true)? {
                Some(g) => {
                    let note = format!(
                        "backend gpu: {} ({}, {})",
                        g.summary.name, g.summary.backend, g.summary.device_type
                    );
                    Ok((Compute::Gpu(Box::new(g)), Some(note)))
                }
                None => Err(gpu_error(
                    "the gpu backend: wgpu finds no adapter on this machine (install a Vulkan driver; \
                     on Debian `mesa-vulkan-drivers` gives the software adapter lavapipe); \
                     `amg adapters` lists what it sees"
                        .to_string(),
                )),
            },
            BackendChoice::Auto => match Gpu::open(false) {
                Ok(Some(g)) => {
                    let note = format!("backend auto: GPU {} ({})", g.summary.name, g.summary.backend);
                    Ok((Compute::Gpu(Box::new(g)), Some(note)))
                }
                Ok(None) => Ok((
                    Compute::Cpu,
                    Some("backend auto: no hardware GPU adapter, computing on the CPU".to_string()),
                )),
                Err(e) => Ok((
                    Compute::Cpu,
                    Some(format!("backend auto: {e}; computing on the CPU")),
                )),
            },
        }
    }

    /// The device, if this is the GPU backend.
    pub fn gpu(&self) -> Option<&Gpu> {
        match self {
            Compute::Gpu(g) => Some(g),
            Compute::Cpu => None,
        }
    }

    /// "cpu" or "gpu".
    pub fn name(&self) -> &'static str {
        match self {
            Compute::Cpu => "cpu",
            Compute::Gpu(_) => "gpu",
        }
    }
}

/// Rows per band so that a band of `bytes_per_cell`·width·rows fits the binding limit,
/// a multiple of `multiple` (at least one multiple).
fn band_rows(
    gpu: &Gpu,
    width: usize,
    bytes_per_cell: u64,
    height: usize,
    multiple: usize,
) -> usize {
    let per_row = (width as u64 * bytes_per_cell).max(1);
    let rows = (gpu.binding_limit / per_row) as usize;
    let rows = (rows / multiple).max(1) * multiple;
    rows.min(height.div_ceil(multiple) * multiple)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every kernel parses and validates with naga, GPU or not.
    #[test]
    fn an_unknown_shader_name_is_an_error() {
        let e = shader_source("rbf_predcit").unwrap_err().to_string();
        assert!(e.contains("no WGSL kernel is named `rbf_predcit`"), "{e}");
        assert!(
            e.contains("rbf_predict, fuse, path_field, path_route"),
            "{e}"
        );
        assert!(shader_source("fuse").unwrap().contains("fn main"));
    }

    #[test]
    fn shaders_validate() {
        for (name, src) in SHADERS {
            let module = naga::front::wgsl::parse_str(src)
                .unwrap_or_else(|e| panic!("{name}.wgsl: {}", e.emit_to_string(src)));
            naga::valid::Validator::new(
                naga::valid::ValidationFlags::all(),
                naga::valid::Capabilities::empty(),
            )
            .validate(&module)
            .unwrap_or_else(|e| panic!("{name}.wgsl: {e:?}"));
            assert!(
                module.entry_points.iter().any(|e| e.name == "main"),
                "{name}.wgsl has no entry point main"
            );
        }
    }

    /// A device error comes back as an `Err` at the next wait, not as a panic.
    #[test]
    fn device_errors_are_returned() {
        let gpu = match Gpu::open(true) {
            Ok(Some(g)) => g,
            _ => {
                let required = std::env::var("AMG_REQUIRE_GPU").is_ok_and(|v| v == "1");
                assert!(!required, "AMG_REQUIRE_GPU=1 but wgpu finds no adapter");
                eprintln!("device_errors_are_returned: skipped, wgpu finds no adapter");
                return;
            }
        };
        let a = gpu.storage("a", 16, wgpu::BufferUsages::empty()).unwrap();
        let b = gpu.storage("b", 16, wgpu::BufferUsages::empty()).unwrap();
        // A copy past the buffers' end is a validation error.
        let mut enc = gpu.device.create_command_encoder(&Default::default());
        enc.copy_buffer_to_buffer(&a, 0, &b, 0, 64);
        gpu.queue.submit([enc.finish()]);
        let err = gpu.finish().unwrap_err();
        assert!(err.to_string().contains("reported"), "{err}");
        // Reported once; the device goes on.
        gpu.finish().unwrap();
        let v: Vec<u32> = gpu.read(&gpu.upload("c", &[7u32, 9]), 0, 8).unwrap();
        assert_eq!(v, [7, 9]);
    }

    #[test]
    fn backend_choice_parses() {
        assert_eq!("GPU".parse::<BackendChoice>().unwrap(), BackendChoice::Gpu);
        assert_eq!(
            "auto".parse::<BackendChoice>().unwrap(),
            BackendChoice::Auto
        );
        assert!("cuda".parse::<BackendChoice>().is_err());
    }
}
