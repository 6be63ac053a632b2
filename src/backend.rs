//! `--backend` for every command that computes, and `amg adapters`.

use amg_engine::gpu::{self, BackendChoice, Compute};
use anyhow::Result;
use clap::Args;

/// The compute backend flag, shared by map, cost, plan and demo.
#[derive(Args, Debug, Clone)]
pub(crate) struct BackendArgs {
    /// Where the heavy stages run. `auto`: a hardware GPU when wgpu finds one, the CPU
    /// otherwise (a one-line notice says which); a software adapter such as Mesa's
    /// lavapipe emulates a GPU on the CPU and is slower than the CPU path, so auto never
    /// takes it. `gpu`: any adapter, software ones included; an error when there is none.
    /// `cpu`: never touch a GPU. `amg adapters` lists what wgpu sees.
    #[arg(long, value_name = "auto|gpu|cpu", default_value = "auto", value_parser = parse_backend)]
    pub(crate) backend: BackendChoice,
}

fn parse_backend(s: &str) -> Result<BackendChoice, String> {
    s.parse().map_err(|e: amg_engine::Error| e.to_string())
}

impl BackendArgs {
    /// Opens the backend, printing the notice on stderr.
    pub(crate) fn select(&self) -> Result<Compute> {
        let (compute, note) = Compute::select(self.backend)?;
        if let Some(n) = note {
            eprintln!("{n}");
        }
        Ok(compute)
    }

    /// [`BackendArgs::select`] for planning: where the grid's field is larger than the
    /// device binds (`Gpu::fits_field`), `auto` plans on the CPU (saying so) and `gpu` is
    /// an error.
    pub(crate) fn select_for_field(&self, spec: &amg_engine::GridSpec) -> Result<Compute> {
        let compute = self.select()?;
        if let Some(gpu) = compute.gpu()
            && !gpu.fits_field(spec)
        {
            let msg = format!(
                "the field of a {}×{} grid is larger than {} binds ({} bytes)",
                spec.width(),
                spec.height(),
                gpu.adapter().name,
                gpu.binding_limit()
            );
            if self.backend == BackendChoice::Gpu {
                anyhow::bail!("{msg}: use --backend cpu");
            }
            eprintln!("backend auto: {msg}; planning on the CPU");
            return Ok(Compute::Cpu);
        }
        Ok(compute)
    }
}

/// List the GPU adapters wgpu sees, with the limits that matter to amg.
#[derive(Args, Debug)]
pub(crate) struct AdaptersArgs {
    /// Print JSON on stdout instead of a table.
    #[arg(long)]
    json: bool,
}

pub(crate) fn run_adapters(args: &AdaptersArgs) -> Result<()> {
    let list = gpu::adapters();
    if args.json {
        println!("{}", serde_json::to_string_pretty(&list)?);
        return Ok(());
    }
    if list.is_empty() {
        println!(
            "wgpu sees no adapter: install a Vulkan driver (on Debian, mesa-vulkan-drivers gives \
             the software adapter lavapipe); every command runs on the CPU"
        );
        return Ok(());
    }
    for (i, a) in list.iter().enumerate() {
        let mib = |b: u64| b / (1 << 20);
        println!(
            "{i}: {} ({}, {}{})\n   driver {}\n   storage binding {} MiB, buffer {} MiB, {} storage buffers per stage, \
             workgroup memory {} KiB, {} invocations per workgroup, {} workgroups per dimension",
            a.name,
            a.backend,
            a.device_type,
            if a.is_software() {
                ", software: used by --backend gpu only"
            } else {
                ""
            },
            a.driver,
            mib(a.max_storage_buffer_binding_size),
            mib(a.max_buffer_size),
            a.max_storage_buffers_per_shader_stage,
            a.max_compute_workgroup_storage_size / 1024,
            a.max_compute_invocations_per_workgroup,
            a.max_compute_workgroups_per_dimension,
        );
    }
    Ok(())
}
