//! What the benches share: the device they time the GPU rows on.

use amg_engine::gpu::Gpu;

/// Opens any adapter (software ones included) for a bench group's GPU rows, printing which,
/// or why the rows are skipped.
pub(crate) fn open_gpu(group: &str) -> Option<Gpu> {
    match Gpu::open(true) {
        Ok(Some(gpu)) => {
            println!(
                "{group}: GPU rows on {} ({}, {})",
                gpu.adapter().name,
                gpu.adapter().backend,
                gpu.adapter().device_type
            );
            Some(gpu)
        }
        Ok(None) => {
            println!("{group}: GPU rows skipped, wgpu finds no adapter");
            None
        }
        Err(e) => {
            println!("{group}: GPU rows skipped, {e}");
            None
        }
    }
}
