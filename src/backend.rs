//! `--backend` for every command that computes, and `amg adapters`.

use amg_engine::backend::Backend;
use amg_engine::gpu::{self, BackendChoice};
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
    /// Opens the backend, printing the engine's notice (which one, and why) on stderr.
    pub(crate) fn open(&self) -> Result<Box<dyn Backend>> {
        let (backend, note) = amg_engine::backend::open(self.backend)?;
        if let Some(n) = note {
            eprintln!("{n}");
        }
        Ok(backend)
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
