//! `amg map`: observations CSV + geometric map → crowd layer files and a picture.

use amg_engine::formats::layer::{self, LayerInfo, LayerPaths};
use amg_engine::formats::observations::{self, Label, Observation};
use amg_engine::formats::{self as fmt, OccupancyGrid};
use amg_engine::gp::{self, GpHyper, GpModel, HyperBounds, PredictMode, TrainingSet};
use amg_engine::render;
use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use std::path::PathBuf;
use std::time::Instant;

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

    /// ℓ, the RBF length scale in metres. 3 m because answers come every 3 m: neighbouring
    /// answers then reinforce each other (kernel 0.61 at 3 m) while one 10 m away carries
    /// almost nothing (0.004).
    #[arg(long, value_name = "L", allow_negative_numbers = true, default_value_t = GpHyper::default().length_scale)]
    length_scale: f64,

    /// σf², the prior variance of the crowd field. 0.25 is the largest variance a 0/1
    /// label can have (p = ½), so σ tops out at 0.5 far from every answer.
    #[arg(long, value_name = "S", allow_negative_numbers = true, default_value_t = GpHyper::default().signal_var)]
    signal_var: f64,

    /// σn², the noise variance of one answer. The VLM's answer flips near a crowd's edge
    /// (the paper's Discussion); 0.05 lets one lone crowd answer lift the mean to 0.83,
    /// not 1, and one contrary neighbour pull it down rather than flip it.
    #[arg(long, value_name = "N", allow_negative_numbers = true, default_value_t = GpHyper::default().noise_var)]
    noise_var: f64,

    /// m, the crowd value assumed where nothing was seen. 0, as in the paper: unexplored
    /// ground is free and cost appears only where a crowd was seen; 0.5 makes it uncertain.
    #[arg(long, value_name = "M", allow_negative_numbers = true, default_value_t = GpHyper::default().prior_mean)]
    prior_mean: f64,

    /// Fit S, L and N by maximising the log marginal likelihood, starting from the values
    /// given: projected L-BFGS in log space with scikit-learn's bounds (1e-5 … 1e5 each),
    /// from that start and four others (L/4, 4L, N/10, 10N), keeping the best.
    #[arg(long)]
    fit_hyper: bool,

    /// Use only the rows whose `layer` column is NAME, and name the layer NAME (default:
    /// every row, layer `crowd`; a CSV holding several layers needs this flag).
    #[arg(long, value_name = "NAME")]
    layer: Option<String>,

    /// An observation outside the map: `warn` prints its line and leaves it out;
    /// `error` stops.
    #[arg(long, value_enum, default_value_t = Outside::Warn)]
    outside: Outside,

    /// Predict with every observation at every cell. By default observations that
    /// provably change no cell's mean or standard deviation by more than --tolerance are
    /// skipped, tile by tile, which is exact to that bound and much faster.
    #[arg(long)]
    exact: bool,

    /// τ, the largest difference from the exact posterior allowed in μ and σ at any cell.
    #[arg(long, value_name = "TAU", allow_negative_numbers = true, default_value_t = gp::DEFAULT_TOLERANCE)]
    tolerance: f64,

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

/// Keeps the observations that belong to the layer and lie on the map; warns or fails on
/// the others.
fn select(
    obs: Vec<Observation>,
    args: &MapArgs,
    occ: &OccupancyGrid,
) -> Result<(Vec<Observation>, usize)> {
    let obs: Vec<Observation> = match &args.layer {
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
    };
    let spec = occ.spec();
    let mut kept = Vec::with_capacity(obs.len());
    let mut outside = 0;
    for o in obs {
        if spec.contains(o.x, o.y) {
            kept.push(o);
            continue;
        }
        let msg = format!(
            "{}:{}: observation ({}, {}) lies outside the map ({} … {} m, {} … {} m)",
            args.observations.display(),
            o.line,
            o.x,
            o.y,
            spec.origin()[0],
            spec.origin()[0] + spec.width() as f64 * spec.resolution(),
            spec.origin()[1],
            spec.origin()[1] + spec.height() as f64 * spec.resolution()
        );
        match args.outside {
            Outside::Error => bail!("{msg}"),
            Outside::Warn => {
                eprintln!("warning: {msg}; skipped");
                outside += 1;
            }
        }
    }
    Ok((kept, outside))
}

pub(crate) fn run(args: &MapArgs) -> Result<()> {
    let start = GpHyper {
        signal_var: args.signal_var,
        length_scale: args.length_scale,
        noise_var: args.noise_var,
        prior_mean: args.prior_mean,
    };
    start.validate()?;
    let occ = fmt::read_geometric_map(&args.map)?;
    let read = observations::read(&args.observations)?;
    let n_read = read.len();
    let (obs, outside) = select(read, args, &occ)?;
    let unknown = obs.iter().filter(|o| o.label == Label::Unknown).count();
    let data = TrainingSet::from_observations(&obs)?;
    if data.is_empty() {
        bail!(
            "{}: no crowd/free observation to fit ({n_read} rows read, {outside} outside the map, {unknown} unknown{})",
            args.observations.display(),
            args.layer
                .as_ref()
                .map(|l| format!(", layer {l}"))
                .unwrap_or_default()
        );
    }

    let t_fit = Instant::now();
    let (hyper, evaluations) = if args.fit_hyper {
        let r = gp::fit_hyper(&data, start, HyperBounds::default())
            .context("fitting hyperparameters")?;
        (r.hyper, Some(r.evaluations))
    } else {
        (start, None)
    };
    let model = GpModel::fit(&data, hyper)?;
    let fit_ms = t_fit.elapsed().as_secs_f64() * 1e3;

    let spec = *occ.spec();
    let bar = crate::progress_bar(
        spec.cells() as u64,
        args.quiet,
        "predicting {bar:40} {percent:>3}% {human_pos}/{human_len} cells, eta {eta}",
    );
    let mode = if args.exact {
        PredictMode::Exact
    } else {
        PredictMode::Compact {
            tolerance: args.tolerance,
        }
    };
    let compute = args.backend.select()?;
    let t_pred = Instant::now();
    let progress = |n: u64| bar.inc(n);
    let layer_out = match compute.gpu() {
        Some(gpu) => gpu.predict(&model, &spec, mode)?,
        None => model.predict_grid(&spec, mode, Some(&progress))?,
    };
    let predict_ms = t_pred.elapsed().as_secs_f64() * 1e3;
    bar.finish_and_clear();

    let paths = LayerPaths::new(&args.out);
    if let Some(dir) = args.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let name = args.layer.clone().unwrap_or_else(|| "crowd".to_string());
    let info = LayerInfo {
        name: name.clone(),
        width: spec.width(),
        height: spec.height(),
        mean: String::new(),
        variance: None,
        hyper: Some(hyper),
        observations: data.len(),
    };
    layer::write_gp_layer(&paths, &spec, &layer_out.mean, &layer_out.variance, info)?;
    let img = render::gp_layer_image(
        &spec,
        &layer_out.mean,
        &layer_out.variance,
        hyper.signal_var,
        Some(&occ),
        &obs,
    );
    render::save_png(&img, &paths.png)?;

    if args.json {
        let summary = serde_json::json!({
            "backend": compute.name(),
            "layer": name,
            "cells": spec.cells(),
            "width": spec.width(),
            "height": spec.height(),
            "resolution": spec.resolution(),
            "observations_read": n_read,
            "observations_used": data.len(),
            "observations_outside": outside,
            "observations_unknown": unknown,
            "hyper": hyper,
            "fitted": args.fit_hyper,
            "lml_evaluations": evaluations,
            "log_marginal_likelihood": model.log_marginal_likelihood(),
            "jitter": model.jitter(),
            "mode": if args.exact { "exact" } else { "compact" },
            "tolerance": (!args.exact).then_some(args.tolerance),
            "radius_m": layer_out.radius,
            "mean_neighbours": layer_out.mean_neighbours,
            "fit_ms": fit_ms,
            "predict_ms": predict_ms,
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
            data.len(),
            hyper.length_scale,
            hyper.signal_var,
            hyper.noise_var,
            fit_ms,
            predict_ms
        );
    }
    Ok(())
}
