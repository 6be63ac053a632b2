//! `amg plan`: least-cost routes on a cost map (or on an occupancy map's lethal cells).

use amg_engine::costmap::CostMap;
use amg_engine::formats::{self as fmt, npy};
use amg_engine::plan::{self, Cell, NAVFN_FACTOR, NAVFN_NEUTRAL, PlanParams, Route};
use amg_engine::render;
use amg_engine::session::{Session, SessionParams};
use amg_engine::{Endpoint, Error, GridSpec};
use anyhow::{Context, Result, bail};
use clap::{ArgGroup, Args};
use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

/// Plan least-cost routes.
///
/// An 8-connected grid; a cell of cost c ≤ 252 weighs neutral + factor·c, 253 and 254 are
/// blocked, 255 is blocked unless --allow-unknown; a step costs its length times the mean
/// weight of its two cells, in integer units (each cell's half rounded to the unit; `cost`
/// is units × unit, --json prints both). Point to point is A* run backwards from the goal
/// (octile heuristic, exact; ties go to the first neighbour in a fixed move order, so the
/// CPU and the GPU give the same route), kept between the queries of a batch that share a
/// goal; --field-out is Dijkstra to every cell.
#[derive(Args, Debug)]
#[command(group(ArgGroup::new("source").required(true).args(["map", "cost"])))]
#[command(group(ArgGroup::new("queries").required(true).args(["start", "batch"])))]
pub(crate) struct PlanArgs {
    /// Occupancy map (map_server YAML or Moving AI .map): its occupied cells are lethal,
    /// unknown cells 255, the rest free, with no inflation (use `amg cost` for that).
    #[arg(long, value_name = "MAP.yaml|MAP.map")]
    map: Option<PathBuf>,

    /// Cost map written by `amg cost`.
    #[arg(long, value_name = "COST.yaml")]
    cost: Option<PathBuf>,

    /// Start, X,Y in metres (or col,row with --cells).
    #[arg(
        long,
        value_name = "X,Y",
        allow_hyphen_values = true,
        requires = "goal"
    )]
    start: Option<String>,

    /// Goal, X,Y in metres (or col,row with --cells).
    #[arg(long, value_name = "X,Y", allow_hyphen_values = true)]
    goal: Option<String>,

    /// Queries: a CSV with header sx,sy,gx,gy; the results go to --out as
    /// sx,sy,gx,gy,status,cost,length.
    #[arg(long, value_name = "QUERIES.csv", conflicts_with_all = ["start", "field_out"], requires = "out")]
    batch: Option<PathBuf>,

    /// Coordinates are cells, col,row (Moving AI's x,y), not metres.
    #[arg(long)]
    cells: bool,

    /// Write the f64 cost-to-go from the start to every cell (inf where unreachable), shape
    /// (height, width), row 0 = top.
    #[arg(long, value_name = "FIELD.npy")]
    field_out: Option<PathBuf>,

    /// NavFn's neutral cost: the weight of a free cell (1 with factor 0 makes the cost the
    /// route's length).
    #[arg(long, allow_negative_numbers = true, default_value_t = NAVFN_NEUTRAL)]
    neutral: f64,

    /// NavFn's cost factor: the weight added per unit of cost.
    #[arg(long, allow_negative_numbers = true, default_value_t = NAVFN_FACTOR)]
    factor: f64,

    /// Allow a diagonal step past a blocked orthogonal neighbour.
    #[arg(long)]
    corner_cutting: bool,

    /// Let routes cross unknown cells (255), at the weight of cost 252.
    #[arg(long)]
    allow_unknown: bool,

    /// The route as CSV x,y,row,col (or, with --batch, the batch results).
    #[arg(long, value_name = "PATH.csv")]
    out: Option<PathBuf>,

    /// A picture of the cost map with the route.
    #[arg(long, value_name = "PATH.png")]
    png: Option<PathBuf>,

    /// Print a JSON summary on stdout: cost, length in metres, cells, the planner's work
    /// (`work.expanded`: nodes expanded on the CPU; `work.passes` and `work.tile_visits`:
    /// the device field's relaxation passes and tiles dispatched on the GPU), backend and
    /// milliseconds.
    #[arg(long)]
    json: bool,

    #[command(flatten)]
    backend: crate::backend::BackendArgs,
}

impl PlanArgs {
    fn params(&self) -> PlanParams {
        PlanParams {
            neutral: self.neutral,
            factor: self.factor,
            corner_cutting: self.corner_cutting,
            allow_unknown: self.allow_unknown,
        }
    }
}

/// Parses "A,B" into two numbers.
fn pair(text: &str, what: &str) -> Result<(f64, f64)> {
    let (a, b) = text
        .split_once(',')
        .with_context(|| format!("{what} `{text}`: expected X,Y"))?;
    let p = |s: &str| s.trim().parse::<f64>().ok().filter(|v| v.is_finite());
    match (p(a), p(b)) {
        (Some(a), Some(b)) => Ok((a, b)),
        _ => bail!("{what} `{text}`: expected two numbers X,Y"),
    }
}

/// The cell of a point given in metres or (with `cells`) as col,row.
fn to_cell(spec: &GridSpec, (a, b): (f64, f64), cells: bool, endpoint: Endpoint) -> Result<Cell> {
    if cells {
        if a < 0.0
            || b < 0.0
            || a.fract() != 0.0
            || b.fract() != 0.0
            || a as usize >= spec.width()
            || b as usize >= spec.height()
        {
            bail!(
                "{endpoint} cell (col {a}, row {b}) is outside the {}×{} map",
                spec.width(),
                spec.height()
            );
        }
        return Ok((b as usize, a as usize));
    }
    Ok(plan::cell_of(spec, [a, b], endpoint)?)
}

fn write_route(path: &PathBuf, spec: &GridSpec, route: &Route) -> Result<()> {
    let mut f = std::io::BufWriter::new(
        std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?,
    );
    writeln!(f, "x,y,row,col")?;
    for &(r, c) in &route.cells {
        let [x, y] = spec.cell_center(r, c);
        writeln!(f, "{x},{y},{r},{c}")?;
    }
    f.flush()
        .with_context(|| format!("writing {}", path.display()))
}

fn run_batch(args: &PlanArgs, session: &mut Session, batch: &PathBuf, out: &PathBuf) -> Result<()> {
    let spec = *session.spec();
    let mut rdr = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_path(batch)
        .with_context(|| format!("reading {}", batch.display()))?;
    let headers = rdr
        .headers()
        .with_context(|| format!("reading {}", batch.display()))?
        .clone();
    let col = |n: &str| {
        headers.iter().position(|h| h == n).with_context(|| {
            format!(
                "{}:1: the header has no `{n}` column (needs sx,sy,gx,gy)",
                batch.display()
            )
        })
    };
    let idx = [col("sx")?, col("sy")?, col("gx")?, col("gy")?];
    let mut w =
        csv::Writer::from_path(out).with_context(|| format!("creating {}", out.display()))?;
    w.write_record(["sx", "sy", "gx", "gy", "status", "cost", "length"])?;
    let t = Instant::now();
    let (mut solved, mut total) = (0usize, 0usize);
    for rec in rdr.records() {
        let rec = rec.with_context(|| format!("reading {}", batch.display()))?;
        let line = rec.position().map_or(0, |p| p.line());
        let v: Vec<f64> = idx
            .iter()
            .map(|i| {
                rec.get(*i)
                    .and_then(|s| s.parse::<f64>().ok())
                    .filter(|v| v.is_finite())
            })
            .collect::<Option<_>>()
            .with_context(|| format!("{}:{line}: sx,sy,gx,gy must be numbers", batch.display()))?;
        total += 1;
        let cells = to_cell(&spec, (v[0], v[1]), args.cells, Endpoint::Start)
            .and_then(|s| Ok((s, to_cell(&spec, (v[2], v[3]), args.cells, Endpoint::Goal)?)));
        let status = match cells {
            // A --cells pair off the grid.
            Err(_) => Err("outside"),
            Ok((s, g)) => match session.plan_cells(s, g) {
                Ok(r) => Ok(r),
                Err(Error::Plan(f)) => Err(f.kind()),
                Err(e) => return Err(e.into()),
            },
        };
        let mut fields: Vec<String> = v.iter().map(|x| x.to_string()).collect();
        match status {
            Ok(r) => {
                solved += 1;
                fields.extend(["ok".into(), r.cost.to_string(), r.length.to_string()]);
            }
            Err(kind) => fields.extend([kind.to_string(), String::new(), String::new()]),
        }
        w.write_record(&fields)?;
    }
    w.flush()?;
    if args.json {
        println!(
            "{}",
            serde_json::json!({ "queries": total, "solved": solved, "backend": session.backend().0, "ms": t.elapsed().as_secs_f64() * 1e3 })
        );
    }
    Ok(())
}

pub(crate) fn run(args: &PlanArgs) -> Result<()> {
    let costs = match (&args.map, &args.cost) {
        (Some(m), _) => CostMap::from_occupancy(&fmt::read_geometric_map(m)?),
        (None, Some(c)) => CostMap::read(c)?,
        (None, None) => bail!("give --map or --cost"),
    };
    let params = SessionParams {
        inflation: None,
        plan: args.params(),
        ..Default::default()
    };
    params.plan.validate()?;
    let spec = *costs.spec();
    if let Some(batch) = &args.batch {
        let out = args.out.as_ref().context("--batch needs --out")?;
        let mut session = Session::from_costs(costs, params, args.backend.open()?)?;
        return run_batch(args, &mut session, batch, out);
    }
    let (Some(start), Some(goal)) = (&args.start, &args.goal) else {
        bail!("give --start and --goal, or --batch")
    };
    let s = to_cell(&spec, pair(start, "--start")?, args.cells, Endpoint::Start)?;
    let g = to_cell(&spec, pair(goal, "--goal")?, args.cells, Endpoint::Goal)?;
    let mut session = Session::from_costs(costs, params, args.backend.open()?)?;
    session.check_cell(s, Endpoint::Start)?;
    session.check_cell(g, Endpoint::Goal)?;
    let t = Instant::now();
    let route = session.plan_cells(s, g)?;
    let ms = t.elapsed().as_secs_f64() * 1e3;
    if let Some(path) = &args.field_out {
        npy::write(path, spec.height(), spec.width(), &session.field(s)?)?;
    }
    if let Some(out) = &args.out {
        write_route(out, &spec, &route)?;
    }
    if let Some(png) = &args.png {
        render::save_png(
            &render::costmap_image(
                session.geometric(),
                &[(&route.cells, image::Rgb([20, 90, 255]), "ROUTE")],
            ),
            png,
        )?;
    }
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({
                "cost": route.cost,
                "units": route.units,
                "length_m": route.length,
                "cells": route.cells.len(),
                "work": route.work,
                "backend": session.backend().0,
                "ms": ms,
                "start": { "row": s.0, "col": s.1 },
                "goal": { "row": g.0, "col": g.1 },
            }))?
        );
    } else {
        eprintln!(
            "route: {} cells, {:.3} m, cost {:.3} in {ms:.1} ms ({})",
            route.cells.len(),
            route.length,
            route.cost,
            route.work
        );
    }
    Ok(())
}
