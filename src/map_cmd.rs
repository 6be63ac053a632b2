//! `amg map`: observations CSV + geometric map → crowd layer files and a picture.

use amg_engine::formats::{self as fmt, observations};
use amg_engine::kernel::TimeKernel;
use amg_engine::observation::{Label, Observation};
use amg_engine::session::{LayerSpec, Rejection, Session, SessionParams};
use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use std::path::PathBuf;

/// What to do with an observation that lies outside the map.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub(crate) enum Outside {
    /// Print a warning naming its line and leave it out.
    Warn,
    /// Stop with an error naming its line.
    Error,
}

/// Build a crowd layer from pose-stamped crowd/free answers.
///
/// Writes PREFIX_mean.npy and PREFIX_var.npy (f64, shape (height, width), row 0 = top
/// of the map), PREFIX.yaml + PREFIX.pgm (the mean as an 8-bit map_server map, mode
/// scale: 0 = free … 100 = crowd; the YAML also describes the layer for amg) and PREFIX.png
/// (the mean and the standard deviation side by side, observations marked).
#[derive(Args, Debug)]
#[command(
    after_help = "Defaults follow the paper: answers every 3 m, labels crowd = 1 and free = 0."
)]
pub(crate) struct MapArgs {
    /// Geometric map: a map_server YAML (+ PGM/PNG) or a Moving AI .map (1 m cells).
    #[arg(long, value_name = "MAP.yaml")]
    map: PathBuf,

    /// Observations CSV with header x,y,label[,t,yaw,layer,weight,image,raw]; x, y in
    /// metres in the map's frame; label crowd|free|1|0|unknown (unknown is not fitted).
    #[arg(long, value_name = "OBS.csv")]
    observations: PathBuf,

    /// Output prefix: PREFIX_mean.npy, PREFIX_var.npy, PREFIX.yaml, PREFIX.pgm, PREFIX.png.
    #[arg(long, value_name = "PREFIX")]
    out: PathBuf,

    #[command(flatten)]
    gp: crate::gp_args::GpArgs,

    /// T, the time (seconds, on the answers' clock) to predict the crowd map at. Default:
    /// the newest answer's time. Answers whose time weight at T is below 1e-6 are left
    /// out (42 minutes from T at ℓt = 480 s, Gaussian).
    #[arg(long, value_name = "T", allow_negative_numbers = true)]
    at: Option<f64>,

    /// Use only the rows whose `layer` column is NAME, and name the layer NAME (default:
    /// every row, layer `crowd`; a CSV holding several layers needs this flag).
    #[arg(long, value_name = "NAME")]
    layer: Option<String>,

    /// An observation outside the map: `warn` prints its line and leaves it out;
    /// `error` stops.
    #[arg(long, value_enum, default_value_t = Outside::Warn)]
    outside: Outside,

    /// Print a JSON summary on stdout: cells, observations used, hyperparameters, fit and
    /// predict times.
    #[arg(long)]
    json: bool,

    /// No progress bar.
    #[arg(long, short)]
    quiet: bool,

    #[command(flatten)]
    backend: crate::backend::BackendArgs,
}

/// The rows that belong to the layer (`--layer`, or every row when the file holds one).
fn select_layer(obs: Vec<Observation>, args: &MapArgs) -> Result<Vec<Observation>> {
    Ok(match &args.layer {
        Some(name) => obs
            .into_iter()
            .filter(|o| o.layer.as_deref() == Some(name))
            .collect(),
        None => {
            let mut names: Vec<&str> = obs.iter().filter_map(|o| o.layer.as_deref()).collect();
            names.sort_unstable();
            names.dedup();
            if names.len() > 1 {
                bail!(
                    "{}: the observations hold several layers ({}); pick one with --layer",
                    args.observations.display(),
                    names.join(", ")
                );
            }
            obs
        }
    })
}

/// The time kernel for `obs` when none was asked for: the default where every fitted answer
/// has a time, static where none has (said on stderr; the layer's YAML records the kernel),
/// an error naming the lines where some have and some have not.
fn time_kernel_for(obs: &[Observation], args: &MapArgs) -> Result<TimeKernel> {
    let fitted = || obs.iter().filter(|o| o.label != Label::Unknown);
    let timed = fitted().find(|o| o.t.is_some());
    let untimed = fitted().find(|o| o.t.is_none());
    Ok(match (timed, untimed) {
        (Some(a), Some(b)) => bail!(
            "{}: the answer on line {} has no time t but the one on line {} has one: give every answer a `t`, or none (a static layer), or pass --time-kernel static to leave the times out",
            args.observations.display(),
            b.line,
            a.line
        ),
        (None, Some(_)) => {
            if !args.quiet {
                eprintln!(
                    "note: no answer in {} has a time t: the crowd layer is static (--time-kernel static){}",
                    args.observations.display(),
                    if args.at.is_some() {
                        "; --at changes nothing"
                    } else {
                        ""
                    }
                );
            }
            TimeKernel::Static
        }
        _ => amg_engine::gp::DEFAULT_TIME_KERNEL,
    })
}

pub(crate) fn run(args: &MapArgs) -> Result<()> {
    let mut start = args.gp.hyper();
    start.validate()?;
    let occ = fmt::read_geometric_map(&args.map)?;
    let read = observations::read(&args.observations)?;
    let n_read = read.len();
    let obs = select_layer(read, args)?;
    if args.gp.time_kernel.is_none() {
        start.time_kernel = time_kernel_for(&obs, args)?;
    }
    // The layer alone: no fusion, so no inflation either.
    let params = SessionParams {
        inflation: None,
        ..Default::default()
    };
    let mut session = Session::new(&occ, params, args.backend.open()?)?;
    if let Some(t) = args.at {
        session.set_time(Some(t))?;
    }
    let name = args.layer.clone().unwrap_or_else(|| "crowd".to_string());
    let layer = session.add_gp_layer(LayerSpec {
        name: name.clone(),
        weight: 1.0,
        hyper: start,
        fit_hyper: args.gp.fit_hyper,
        mode: args.gp.mode(),
        method: args.gp.method,
    });
    let file = args.observations.display();
    let mut kept = Vec::with_capacity(obs.len());
    let mut outside = 0;
    for o in obs {
        match session.check_answer(layer, &o)? {
            None => kept.push(o),
            Some(r @ Rejection::Outside { .. }) => {
                let msg = format!("{file}:{}: observation {r}", o.line);
                match args.outside {
                    Outside::Error => bail!("{msg}"),
                    Outside::Warn => {
                        eprintln!("warning: {msg}; skipped");
                        outside += 1;
                    }
                }
            }
            Some(r) => bail!(
                "{file}: the answer on line {} {r}; {}",
                o.line,
                crate::gp_args::MISSING_TIME_HINT
            ),
        }
    }
    let unknown = kept.iter().filter(|o| o.label == Label::Unknown).count();
    // The prediction time is the session's (--at, or the newest answer's).
    let no_fit = |retired: usize, at: f64| {
        anyhow::anyhow!(
            "{file}: no crowd/free observation to fit ({n_read} rows read, {outside} outside the map, {unknown} unknown{}{})",
            if retired > 0 {
                format!(", {retired} older than the time window at t = {at}")
            } else {
                String::new()
            },
            args.layer
                .as_ref()
                .map(|l| format!(", layer {l}"))
                .unwrap_or_default()
        )
    };
    if kept.len() == unknown {
        return Err(no_fit(0, 0.0));
    }
    session.observe(layer, kept)?;

    let bar = crate::progress_bar(
        session.spec().cells() as u64,
        args.quiet,
        "predicting {bar:40} {percent:>3}% {human_pos}/{human_len} cells, eta {eta}",
    );
    let progress = |n: u64| bar.inc(n);
    // The layers alone: `amg map` writes no cost map.
    let report = session
        .update_layers(Some(&progress))
        .context("fitting the crowd layer")?
        .layers[0]
        .clone();
    bar.finish_and_clear();
    if report.used == 0 {
        return Err(no_fit(report.retired, report.at));
    }
    let paths = session.write_layer(layer, &args.out)?;
    let spec = *session.spec();
    let hyper = report.hyper;

    if args.json {
        let summary = serde_json::json!({
            "backend": session.backend().0,
            "layer": name,
            "cells": spec.cells(),
            "width": spec.width(),
            "height": spec.height(),
            "resolution": spec.resolution(),
            "observations_read": n_read,
            "observations_used": report.used,
            "observations_outside": outside,
            "observations_unknown": unknown,
            "observations_retired": report.retired,
            "hyper": hyper,
            "fitted": args.gp.fit_hyper,
            "at": report.at,
            "lml_evaluations": report.lml_evaluations,
            "log_marginal_likelihood": report.log_marginal_likelihood,
            "jitter": report.jitter,
            "mode": if args.gp.exact { "exact" } else { "compact" },
            "method": report.method,
            "bounds": report.bounds,
            "on_host": report.on_host,
            "tolerance": (!args.gp.exact).then_some(args.gp.tolerance),
            "radius_m": report.radius_m,
            "mean_neighbours": report.mean_neighbours,
            "fit_ms": report.fit_ms,
            "predict_ms": report.predict_ms,
            "outputs": {
                "mean": paths.mean, "variance": paths.variance, "yaml": paths.yaml,
                "pgm": paths.pgm, "png": paths.png,
            },
        });
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else if !args.quiet {
        eprintln!(
            "{}: {}×{} cells from {} observations (ℓ = {:.3} m, σf² = {:.4}, σn² = {:.4}) in {:.0} ms fit + {:.0} ms predict",
            paths.yaml.display(),
            spec.width(),
            spec.height(),
            report.used,
            hyper.length_scale,
            hyper.signal_var,
            hyper.noise_var,
            report.fit_ms,
            report.predict_ms
        );
        if let Some([m, v]) = report.bounds {
            if m > args.gp.tolerance || v > args.gp.tolerance {
                eprintln!(
                    "warning: the local model's bounds ({m:.1e} on the mean, {v:.1e} on the variance) exceed --tolerance {:.1e}: the noise variance is small against the answers' density",
                    args.gp.tolerance
                );
            }
            eprintln!(
                "local model: within {m:.1e} of the exact GP's mean and {v:.1e} of its variance at every cell"
            );
        }
        if let Some(why) = &report.on_host {
            eprintln!("note: {} computed on the host: {why}", report.name);
        }
    }
    Ok(())
}
