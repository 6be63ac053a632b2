//! `amg`, the Abstraction Map Generator's command line: crowd maps from a robot's
//! pose-stamped crowd/free answers, in the files nav2, NumPy and image viewers open.
// The arguments' doc comments are their `--help` text, read by people, not rustdoc:
// `[,t,yaw,…]` and a bare URL there are meant as written.
#![allow(rustdoc::broken_intra_doc_links, rustdoc::bare_urls)]

/// `eprintln!` for the commands that run unattended (`amg live`, `amg ros`): a log line that
/// cannot be written (stderr on a full disk) is lost, where `eprintln!` would end the
/// process.
macro_rules! say {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stderr(), $($arg)*);
    }};
}

mod backend;
mod cost_cmd;
mod demo_cmd;
mod gp_args;
mod label_cmd;
mod live_cmd;
mod live_rpc;
mod map_cmd;
mod plan_cmd;
#[cfg(any(feature = "ros", feature = "ros-humble"))]
mod ros_cmd;
mod vlm_args;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

/// amg turns what a robot's camera sees into crowd-avoiding routes: a vision-language
/// model answers `crowd` or `free` every few metres, and amg makes those pose-stamped
/// answers a continuous crowd map by Gaussian-process regression (mean, and variance as
/// the map's confidence).
#[derive(Parser, Debug)]
#[command(name = "amg", version, about, long_about = None, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Label a recorded run (camera frames + poses) into crowd/free observations with a VLM.
    Label(Box<label_cmd::LabelArgs>),
    /// Build a crowd layer (GP mean and variance at every cell) from crowd/free answers.
    Map(Box<map_cmd::MapArgs>),
    /// Fuse the geometric map and crowd layers, by weights, into a 0–255 cost map.
    Cost(Box<cost_cmd::CostArgs>),
    /// Plan least-cost routes on a cost map (A* from the goal point to point, Dijkstra fields, batches).
    Plan(Box<plan_cmd::PlanArgs>),
    /// Keep a live crowd map and replan on it answer by answer (JSON-RPC 2.0 over stdio).
    Live(Box<live_cmd::LiveArgs>),
    /// The live session as a ROS 2 node (/amg): answers and goals in, nav2's cost map mask
    /// and routes out (the `ros` cargo feature).
    #[cfg(any(feature = "ros", feature = "ros-humble"))]
    Ros(Box<ros_cmd::RosArgs>),
    /// The paper's experiment end to end on a built-in campus: crowd layers, fusion, routes.
    Demo(Box<demo_cmd::DemoArgs>),
    /// List the GPU adapters wgpu sees (name, API, type, the limits that matter here).
    Adapters(backend::AdaptersArgs),
}

/// A progress bar of `len` steps drawn with `template` (indicatif's syntax), or a hidden
/// one when `quiet`.
pub(crate) fn progress_bar(len: u64, quiet: bool, template: &str) -> indicatif::ProgressBar {
    if quiet {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(len);
    bar.set_style(
        indicatif::ProgressStyle::with_template(template)
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar
}

/// Mesa's implicit Vulkan layer `VK_LAYER_MESA_device_select` connects to a Wayland
/// display to choose a default GPU; where there is none, libwayland prints "error:
/// XDG_RUNTIME_DIR is invalid or not set in the environment." twice, which reads as amg
/// failing. amg ranks the adapters itself, so the layer adds nothing: it is switched off
/// by its own switch, `NODEVICE_SELECT=1`, unless the user set that or chose a device with
/// `MESA_VK_DEVICE_SELECT`.
fn quiet_device_select() {
    use std::env::var_os;
    if var_os("NODEVICE_SELECT").is_none() && var_os("MESA_VK_DEVICE_SELECT").is_none() {
        // SAFETY: the first thing `main` does, before any other thread exists, so nothing
        // reads the environment while it changes.
        #[allow(unsafe_code)]
        unsafe {
            std::env::set_var("NODEVICE_SELECT", "1")
        };
    }
}

fn main() -> ExitCode {
    quiet_device_select();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Label(args) => label_cmd::run(&args),
        Command::Map(args) => map_cmd::run(&args),
        Command::Cost(args) => cost_cmd::run(&args),
        Command::Plan(args) => plan_cmd::run(&args),
        Command::Demo(args) => demo_cmd::run(&args),
        Command::Live(args) => live_cmd::run(&args),
        #[cfg(any(feature = "ros", feature = "ros-humble"))]
        Command::Ros(args) => ros_cmd::run(&args),
        Command::Adapters(args) => backend::run_adapters(&args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
