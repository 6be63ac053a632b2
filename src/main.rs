//! `amg`, the Abstraction Map Generator's command line: crowd maps from a robot's
//! pose-stamped crowd/free answers, in the files nav2, NumPy and image viewers open.

mod backend;
mod cost_cmd;
mod demo_cmd;
mod label_cmd;
mod map_cmd;
mod plan_cmd;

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
    /// Plan least-cost routes on a cost map (A* point to point, Dijkstra fields, batches).
    Plan(Box<plan_cmd::PlanArgs>),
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

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Label(args) => label_cmd::run(&args),
        Command::Map(args) => map_cmd::run(&args),
        Command::Cost(args) => cost_cmd::run(&args),
        Command::Plan(args) => plan_cmd::run(&args),
        Command::Demo(args) => demo_cmd::run(&args),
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
