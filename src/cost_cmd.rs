//! `amg cost`: geometric map (inflated) + abstraction layers, fused by weights, → cost map.

use amg_engine::costmap::{self, Inflation};
use amg_engine::formats::{self as fmt, layer};
use amg_engine::session::{Session, SessionParams};
use anyhow::{Context, Result, bail};
use clap::Args;
use std::path::PathBuf;

/// Fuse the geometric map and abstraction layers into a cost map.
///
/// The geometric layer is the map's lethal cells inflated with nav2's decay
/// 252·exp(−a·(d − r_inscribed)) over an exact Euclidean distance transform. Each cell that
/// is not inscribed, lethal or unknown becomes round(252·(w_g·G + Σ wₖ·Lₖ)/(w_g + Σ wₖ)), G
/// the geometric cost / 252 and Lₖ a layer's value in [0, 1] (a crowd layer gives
/// clamp(μ + κ·σ, 0, 1)). Writes PREFIX.yaml + PREFIX.pgm (nav2's values, grey = 255 − cost)
/// and PREFIX.png.
#[derive(Args, Debug)]
#[command(
    after_help = "The paper's weightings: --weights 1:1 and --weights 9:1 (geometric:crowd); \
--weights 1:1:1, 2:2:1 and 4:4:1 (geometric:trial1:trial2, with two --layer flags in that order)."
)]
pub(crate) struct CostArgs {
    /// Geometric map: a map_server YAML (+ PGM/PNG) or a Moving AI .map (1 m cells).
    #[arg(long, value_name = "MAP.yaml")]
    map: PathBuf,

    /// An abstraction layer written by `amg map`, with its weight (2 unless given, the
    /// crowd weight `amg live` defaults to: see its --weights); repeat for several layers.
    /// The layer must be on the map's grid.
    #[arg(long = "layer", value_name = "PREFIX.yaml[=WEIGHT]")]
    layers: Vec<String>,

    /// w_g, the geometric layer's weight.
    #[arg(
        long,
        value_name = "W",
        allow_negative_numbers = true,
        default_value_t = 1.0
    )]
    geometric_weight: f64,

    /// All weights at once, geometric first then the layers in order, as a ratio
    /// (e.g. 4:4:1); overrides --geometric-weight and the layers' own weights.
    #[arg(long, value_name = "G:W1:...")]
    weights: Option<String>,

    #[command(flatten)]
    fusion: FusionArgs,

    /// Output prefix: PREFIX.yaml, PREFIX.pgm, PREFIX.png.
    #[arg(long, value_name = "PREFIX")]
    out: PathBuf,

    /// Print a JSON summary on stdout.
    #[arg(long)]
    json: bool,

    #[command(flatten)]
    backend: crate::backend::BackendArgs,
}

/// The geometric layer's inflation and the risk κ, shared by `amg cost` and `amg live`.
#[derive(Args, Debug, Clone)]
pub(crate) struct FusionArgs {
    /// κ, the risk: a crowd layer enters as clamp(μ + κ·σ, 0, 1). 0 is the paper's
    /// setting (the mean alone). A positive κ makes uncertain ground costly: far from every
    /// answer σ is largest, so unexplored ground costs up to κ·σf and the planner prefers
    /// routes it has seen to be free. 0 by default: on the crowd replay (README, "Real
    /// crowds") κ 0.5 reached 0.73× the shortest route's exposure and κ 1 0.82×, against
    /// 0.69× with the mean alone.
    #[arg(
        long,
        value_name = "K",
        default_value_t = amg_engine::session::DEFAULT_RISK,
        allow_negative_numbers = true
    )]
    pub(crate) risk: f64,

    /// nav2's inflation_radius, metres: beyond it from an obstacle a cell is free.
    #[arg(long, value_name = "M", allow_negative_numbers = true, default_value_t = Inflation::default().inflation_radius)]
    pub(crate) inflation_radius: f64,

    /// The robot's inscribed radius, metres (nav2 derives it from the footprint): closer to
    /// an obstacle is 253. Default: half the paper's robot's 0.58 m width.
    #[arg(long, value_name = "M", allow_negative_numbers = true, default_value_t = Inflation::default().inscribed_radius)]
    pub(crate) inscribed_radius: f64,

    /// nav2's cost_scaling_factor a, 1/metres, in 252·exp(−a·(d − r_inscribed)).
    #[arg(long, value_name = "A", allow_negative_numbers = true, default_value_t = Inflation::default().cost_scaling)]
    pub(crate) cost_scaling: f64,
}

impl FusionArgs {
    /// The inflation these flags give.
    pub(crate) fn inflation(&self) -> Inflation {
        Inflation {
            inflation_radius: self.inflation_radius,
            inscribed_radius: self.inscribed_radius,
            cost_scaling: self.cost_scaling,
        }
    }
}

fn parse_layer(arg: &str) -> Result<(PathBuf, f64)> {
    match arg.rsplit_once('=') {
        Some((path, w)) => {
            let w: f64 = w
                .parse()
                .ok()
                .filter(|w: &f64| w.is_finite() && *w >= 0.0)
                .with_context(|| format!("--layer {arg}: the weight `{w}` is not a number ≥ 0"))?;
            Ok((PathBuf::from(path), w))
        }
        None => Ok((
            PathBuf::from(arg),
            amg_engine::session::DEFAULT_CROWD_WEIGHT,
        )),
    }
}

/// Reads `--weights G:W1:...` for `n` layers.
pub(crate) fn parse_ratio(text: &str, n: usize) -> Result<Vec<f64>> {
    let w: Vec<f64> = text
        .split(':')
        .map(|s| {
            s.trim()
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite() && *v >= 0.0)
        })
        .collect::<Option<_>>()
        .with_context(|| format!("--weights {text}: expected numbers ≥ 0 separated by `:`"))?;
    if w.len() != n + 1 {
        bail!(
            "--weights {text} gives {} weights; with {n} --layer flags it needs {} (geometric first)",
            w.len(),
            n + 1
        );
    }
    Ok(w)
}

pub(crate) fn run(args: &CostArgs) -> Result<()> {
    let occ = fmt::read_geometric_map(&args.map)?;
    let mut paths = Vec::new();
    let mut weights = Vec::new();
    for l in &args.layers {
        let (p, w) = parse_layer(l)?;
        paths.push(p);
        weights.push(w);
    }
    let mut geometric_weight = args.geometric_weight;
    if let Some(ratio) = &args.weights {
        let r = parse_ratio(ratio, paths.len())?;
        geometric_weight = r[0];
        weights = r[1..].to_vec();
    }
    let params = SessionParams {
        inflation: Some(args.fusion.inflation()),
        geometric_weight,
        risk: args.fusion.risk,
        ..Default::default()
    };
    let mut session = Session::new(&occ, params, args.backend.open()?)?;
    for (p, w) in paths.iter().zip(&weights) {
        let l = layer::read(p)?;
        if l.grid != *occ.spec() {
            bail!(
                "{}: the layer's grid ({}×{} cells of {} m at {:?}) is not the map's ({}×{} of {} m at {:?}); make it with `amg map` on the same map",
                p.display(),
                l.grid.width(),
                l.grid.height(),
                l.grid.resolution(),
                l.grid.origin(),
                occ.spec().width(),
                occ.spec().height(),
                occ.spec().resolution(),
                occ.spec().origin()
            );
        }
        // A layer without a variance enters as its mean clamped to [0, 1].
        let zeros;
        let variance = match &l.variance {
            Some(v) => v,
            None => {
                zeros = vec![0.0; l.mean.len()];
                &zeros
            }
        };
        session.add_fixed_layer(&l.info.name, *w, &l.mean, variance)?;
    }
    session.set_weights(geometric_weight, &weights)?;
    let ([yaml, pgm, png], fused) = session.write_cost_map(&args.out)?;
    if args.json {
        let count = |f: &dyn Fn(u8) -> bool| fused.data().iter().filter(|c| f(**c)).count();
        println!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({
                "backend": session.backend().0,
                "cells": fused.data().len(),
                "lethal": count(&|c| c == costmap::LETHAL),
                "inscribed": count(&|c| c == costmap::INSCRIBED),
                "unknown": count(&|c| c == costmap::NO_INFORMATION),
                "geometric_weight": geometric_weight,
                "layers": paths.iter().zip(&weights).map(|(p, w)| serde_json::json!({"layer": p, "weight": w})).collect::<Vec<_>>(),
                "risk": args.fusion.risk,
                "outputs": { "yaml": yaml, "pgm": pgm, "png": png },
            }))?
        );
    }
    Ok(())
}
