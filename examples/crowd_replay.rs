//! The crowd replay: the ETH/UCY pedestrian recordings replayed through amg's live
//! session (`amg_engine::replay` has the protocol), for the paper's setting, amg's
//! defaults, every setting tried one knob at a time from the defaults, the setting chosen
//! on the choice scenes, and the oracle. Prints the table, writes it (`table.md`), the
//! figures (`replay.json`), one picture per scene and the trade-off plot.
//!
//! ```text
//! cargo run --release --example crowd_replay -- --data ../shared/data/crowds --out out/replay
//! ```

use amg_engine::replay::{
    self, CHOICE_SCENES, DEFAULTS, Knob, Outcome, Prepared, Protocol, Scene, SceneFigures, Variant,
    picture,
};
use anyhow::{Context, Result, bail};
use clap::Parser;
use indicatif::{ProgressBar, ProgressStyle};
use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::Instant;

/// Replay real crowds through amg's live session and measure the routes' crowd exposure.
#[derive(Parser, Debug)]
#[command(after_help = "\
Each scene: the robot surveys the first 60% of the recording, then drives start→goal pairs
in the rest, answering every 3 m and replanning (see amg_engine::replay). Exposure is the
person-seconds within 1 m of a pedestrian, against the shortest route departing at the
same time; a scene's ratio sums its pairs; the overall ratio is the mean over scenes.
Settings are chosen on eth, hotel and zara01; zara02 and univ are held out.")]
struct Args {
    /// The crowd data directory (SOURCES.md, the tracks files, scene/).
    #[arg(long, value_name = "DIR")]
    data: PathBuf,

    /// Where the table, the figures and the pictures go.
    #[arg(long, value_name = "DIR", default_value = "out/replay")]
    out: PathBuf,

    /// The scenes, comma-separated.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "eth,hotel,zara01,zara02,univ"
    )]
    scenes: Vec<String>,

    /// Start→goal pairs per scene (16 by default; --short: 3).
    #[arg(long, value_name = "N")]
    pairs: Option<usize>,

    /// The short replay: 3 pairs a scene.
    #[arg(long)]
    short: bool,

    /// Only the shortest route, the paper's setting, amg's defaults and the oracle (no
    /// search over the knobs).
    #[arg(long)]
    no_search: bool,

    /// No progress bar.
    #[arg(long, short)]
    quiet: bool,
}

fn main() -> Result<()> {
    let args = Args::parse();
    let mut protocol = if args.short {
        Protocol::short()
    } else {
        Protocol::full()
    };
    if let Some(n) = args.pairs {
        if n == 0 {
            bail!("--pairs must be at least 1");
        }
        protocol.pairs = n;
    }
    let started = Instant::now();
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let mut scenes = Vec::new();
    for name in &args.scenes {
        let scene = Scene::load(&args.data, name, protocol.resolution)?;
        scenes.push(Prepared::new(scene, &protocol)?);
    }

    let defaults = DEFAULTS.variant("amg defaults");
    let mut plan: Vec<Variant> = vec![replay::shortest(), replay::paper(), defaults.clone()];
    let groups = Knob::tried();
    if !args.no_search {
        for g in &groups {
            for k in g {
                if !k.holds(&defaults) {
                    plan.push(k.apply(&defaults));
                }
            }
        }
    }
    plan.push(replay::oracle());

    let pairs: usize = scenes.iter().map(|s| s.pairs.len()).sum();
    let bar = if args.quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(((plan.len() + 1) * pairs) as u64)
    };
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} drives, {elapsed} ({eta} left) {msg}")
            .context("progress template")?,
    );
    let tick = || bar.inc(1);

    // The shortest route first: it picks the pair each scene's picture shows.
    bar.set_message("shortest");
    let reference = replay::run_variant(&scenes, &protocol, &plan[0], None, &tick)?;
    let pictured: Vec<usize> = reference
        .drives
        .iter()
        .map(|d| replay::pictured_pair(d))
        .collect();
    let mut outcomes: Vec<Outcome> = Vec::new();
    for v in &plan[1..] {
        bar.set_message(v.name.clone());
        outcomes.push(replay::run_variant(
            &scenes,
            &protocol,
            v,
            Some(&pictured),
            &tick,
        )?);
    }
    let figures = |o: &Outcome| o.figures(&scenes, &reference);

    // The chosen setting: from the defaults, each knob's best value on the choice scenes.
    let mut chosen = defaults.clone();
    let mut choices = Vec::new();
    if !args.no_search {
        let base = replay::choice_score(&figures(&outcomes[1]));
        for g in &groups {
            let mut best: (Option<f64>, Option<Knob>) =
                (base, g.iter().find(|k| k.holds(&defaults)).copied());
            for k in g {
                if let Some(o) = outcomes.iter().find(|o| o.variant.name == k.to_string())
                    && let Some(s) = replay::choice_score(&figures(o))
                    && best.0.is_none_or(|b| s < b)
                {
                    best = (Some(s), Some(*k));
                }
            }
            if let Some(k) = best.1 {
                chosen = k.apply(&chosen);
                choices.push(k);
            }
        }
        chosen.name = "chosen".into();
        if chosen.crowd != defaults.crowd
            || chosen.weight != defaults.weight
            || chosen.risk != defaults.risk
        {
            bar.inc_length(pairs as u64);
            bar.set_message("chosen");
            outcomes.push(replay::run_variant(
                &scenes,
                &protocol,
                &chosen,
                Some(&pictured),
                &tick,
            )?);
        }
    }
    bar.finish_and_clear();

    // The table.
    let names: Vec<&str> = scenes.iter().map(|s| s.scene.name.as_str()).collect();
    let mut table = String::new();
    write!(table, "| setting |")?;
    for n in &names {
        let held = if CHOICE_SCENES.contains(n) {
            ""
        } else {
            " (held out)"
        };
        write!(table, " {n}{held} |")?;
    }
    writeln!(table, " mean, choice scenes | mean, held out | mean, all |")?;
    writeln!(table, "|---|{}---|---|---|", "---|".repeat(names.len()))?;
    let mut json_rows = Vec::new();
    for o in &outcomes {
        let f = figures(o);
        write!(table, "| {} |", o.variant.name)?;
        for s in &f {
            write!(
                table,
                " {:.2}× / {:.3}× |",
                s.exposure_ratio, s.length_ratio
            )?;
        }
        let part = |choice: bool| -> Vec<&SceneFigures> {
            f.iter()
                .filter(|s| CHOICE_SCENES.contains(&s.scene.as_str()) == choice)
                .collect()
        };
        for group in [part(true), part(false), f.iter().collect()] {
            if group.is_empty() {
                write!(table, " – |")?;
            } else {
                let (e, l) = replay::mean_ratios(&group);
                write!(table, " {e:.2}× / {l:.3}× |")?;
            }
        }
        writeln!(table)?;
        json_rows.push(serde_json::json!({ "variant": o.variant, "scenes": f }));
    }
    let shortest: Vec<String> = reference
        .drives
        .iter()
        .zip(&names)
        .map(|(d, n)| {
            format!(
                "{n} {:.0} person-s over {:.0} m",
                d.iter().map(|x| x.exposure).sum::<f64>(),
                d.iter().map(|x| x.length).sum::<f64>()
            )
        })
        .collect();
    let elapsed = started.elapsed().as_secs_f64();
    let mut header = format!(
        "Exposure / length against the shortest route ({}); {} pairs a scene; {elapsed:.0} s.\n",
        shortest.join(", "),
        protocol.pairs
    );
    if !choices.is_empty() {
        let c: Vec<String> = choices.iter().map(|k| k.to_string()).collect();
        writeln!(
            header,
            "Chosen on {}: {}.",
            CHOICE_SCENES.join(", "),
            c.join(", ")
        )?;
    }
    print!("{header}\n{table}");
    std::fs::write(args.out.join("table.md"), format!("{header}\n{table}"))?;
    let json = serde_json::json!({
        "protocol": protocol,
        "seconds": elapsed,
        "rows": json_rows,
        "chosen": choices.iter().map(|k| k.to_string()).collect::<Vec<_>>(),
    });
    std::fs::write(
        args.out.join("replay.json"),
        serde_json::to_string_pretty(&json)?,
    )?;

    // The pictures.
    let show = outcomes
        .iter()
        .position(|o| o.variant.name == "chosen")
        .unwrap_or(1);
    for (s, prep) in scenes.iter().enumerate() {
        let k = pictured[s];
        let img = picture::scene_image(
            prep,
            &reference.drives[s][k],
            &outcomes[show].drives[s][k],
            outcomes[show].maps[s].as_ref(),
            &outcomes[show].variant.name,
        );
        let path = args.out.join(format!("{}.png", prep.scene.name));
        amg_engine::render::save_png(&img, &path)?;
    }
    let points: Vec<(String, f64, f64)> = outcomes
        .iter()
        .map(|o| {
            let f = figures(o);
            let (e, l) = replay::mean_ratios(&f.iter().collect::<Vec<_>>());
            (o.variant.name.clone(), l, e)
        })
        .collect();
    amg_engine::render::save_png(
        &picture::tradeoff_plot(&points),
        &args.out.join("tradeoff.png"),
    )?;
    println!("wrote {}", args.out.display());
    Ok(())
}
