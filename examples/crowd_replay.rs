//! The crowd replay: the ETH/UCY pedestrian recordings replayed through amg's live
//! session (`amg_replay` has the protocol), for the paper's setting, amg's
//! defaults, every setting tried one knob at a time from the defaults, the setting chosen
//! on the choice scenes, and the oracle. Prints the table, writes it (`table.md`), the
//! figures (`replay.json`), one picture per scene and the trade-off plot.
//!
//! ```text
//! cargo run --release --example crowd_replay -- --data ../shared/data/crowds --out out/replay
//! ```

use amg_replay::{
    self as replay, CHOICE_SCENES, DEFAULTS, Knob, Outcome, Prepared, Protocol, Scene,
    SceneFigures, picture,
};
use anyhow::{Context, Result, bail};
use clap::Parser;
use indicatif::{ProgressBar, ProgressStyle};
use std::fmt::Write as _;
use std::io::Write as _;
use std::path::PathBuf;
use std::time::Instant;

/// Replay real crowds through amg's live session and measure the routes' crowd exposure.
#[derive(Parser, Debug)]
#[command(after_help = "\
Each scene: the robot surveys the first 60% of the recording, then drives start→goal pairs
in the rest, answering every 3 m and replanning (see amg_replay). Exposure is the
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

    /// Start→goal pairs per scene (96 by default; --short: 3).
    #[arg(long, value_name = "N")]
    pairs: Option<usize>,

    /// The short replay: 3 pairs a scene.
    #[arg(long)]
    short: bool,

    /// Only the shortest route, the paper's setting, amg's defaults and the oracle (no
    /// search over the knobs).
    #[arg(long)]
    no_search: bool,

    /// Passes of the search over the knobs (each tries every value of each knob on top
    /// of the settings so far); it stops early when a pass keeps nothing new.
    #[arg(long, value_name = "N", default_value_t = 1)]
    passes: usize,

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
    let fixed = [
        replay::paper(),
        defaults.clone(),
        replay::survey_density(),
        replay::oracle(),
    ];
    let groups = Knob::tried();
    let pairs: usize = scenes.iter().map(|s| s.pairs.len()).sum();
    // A pass tries every value of each group but the one held.
    let per_pass: usize = groups.iter().map(|g| g.len() - 1).sum();
    let runs = 1 + fixed.len() + if args.no_search { 0 } else { per_pass };
    let bar = if args.quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new((runs * pairs) as u64)
    };
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} drives, {elapsed} ({eta} left) {msg}")
            .context("progress template")?,
    );
    let tick = || bar.inc(1);

    // The shortest route first: it picks the pair each scene's picture shows.
    bar.set_message("shortest");
    let reference = replay::run_variant(&scenes, &protocol, &replay::shortest(), None, &tick)?;
    let pictured: Vec<usize> = reference
        .drives
        .iter()
        .map(|d| replay::pictured_pair(d))
        .collect();
    let mut outcomes: Vec<Outcome> = Vec::new();
    for v in &fixed {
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

    // The search from the defaults, on the choice scenes.
    let mut steps = Vec::new();
    let mut chosen_outcome = None;
    if !args.no_search && args.passes > 0 {
        let on_drive = |name: &str| {
            if bar.message() != name {
                bar.set_message(name.to_string());
            }
            bar.inc(1);
        };
        let (chosen, outcome, s) = replay::search(
            &scenes,
            &protocol,
            &defaults,
            &outcomes[1],
            &reference,
            &groups,
            args.passes,
            &pictured,
            &on_drive,
        )?;
        steps = s;
        if (&chosen.crowd, chosen.weight, chosen.risk)
            != (&defaults.crowd, defaults.weight, defaults.risk)
        {
            chosen_outcome = Some(outcome);
        }
    }
    bar.finish_and_clear();
    let mut rows: Vec<(String, &Outcome)> = vec![
        ("paper".into(), &outcomes[0]),
        ("amg defaults".into(), &outcomes[1]),
    ];
    for s in &steps {
        let kept = if s.kept { " (kept)" } else { "" };
        rows.push((format!("pass {}: {}{kept}", s.pass + 1, s.knob), &s.outcome));
    }
    if let Some(o) = &chosen_outcome {
        rows.push(("chosen".into(), o));
    }
    rows.push((outcomes[2].variant.name.clone(), &outcomes[2]));
    rows.push((outcomes[3].variant.name.clone(), &outcomes[3]));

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
    writeln!(
        table,
        " mean, choice scenes | mean, held out | mean, all | missed the target by |"
    )?;
    writeln!(table, "|---|{}---|---|---|---|", "---|".repeat(names.len()))?;
    let mut json_rows = Vec::new();
    for (name, o) in &rows {
        let f = figures(o);
        write!(table, "| {name} |")?;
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
                let se = replay::mean_se(&group);
                write!(table, " {e:.2}× ±{se:.2} / {l:.3}× |")?;
            }
        }
        // The issue's target over the five scenes: exposure, length, no scene above 1.
        let (e, l) = replay::mean_ratios(&f.iter().collect::<Vec<_>>());
        let worse = f.iter().filter(|s| s.exposure_ratio > 1.0).count();
        let mut miss = Vec::new();
        if e > replay::TARGET_EXPOSURE {
            miss.push(format!("exposure +{:.2}", e - replay::TARGET_EXPOSURE));
        }
        if l > replay::MAX_LENGTH_RATIO {
            miss.push(format!("length +{:.3}", l - replay::MAX_LENGTH_RATIO));
        }
        if worse > 0 {
            miss.push(format!("{worse} scene(s) above 1.0×"));
        }
        let miss = if miss.is_empty() {
            "met".to_string()
        } else {
            miss.join(", ")
        };
        writeln!(table, " {miss} |")?;
        json_rows.push(serde_json::json!({ "row": name, "variant": o.variant, "seconds": o.seconds, "scenes": f }));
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
    let surveys: Vec<String> = scenes
        .iter()
        .map(|p| {
            let crowd = p
                .survey
                .iter()
                .filter(|s| s.label == amg_engine::observation::Label::Crowd)
                .count();
            format!(
                "{} {} images, {:.0}% crowd",
                p.scene.name,
                p.survey.len(),
                100.0 * crowd as f64 / p.survey.len().max(1) as f64
            )
        })
        .collect();
    let kept: Vec<String> = steps
        .iter()
        .filter(|s| s.kept)
        .map(|s| s.knob.to_string())
        .collect();
    let elapsed = started.elapsed().as_secs_f64();
    let mut header = format!(
        "Exposure / length against the shortest route ({}); {} pairs a scene; {elapsed:.0} s.\n",
        shortest.join(", "),
        protocol.pairs
    );
    writeln!(header, "Surveys: {}.", surveys.join(", "))?;
    writeln!(
        header,
        "Each cell: exposure / length against the shortest route; the means carry the bootstrap standard error of the exposure ratio over the pairs."
    )?;
    if !steps.is_empty() {
        let outcome = if kept.is_empty() {
            "the defaults stand".to_string()
        } else {
            format!("kept {}", kept.join(", "))
        };
        writeln!(
            header,
            "Search on {} (least mean exposure with every choice scene ≤ 1.0× and mean length ≤ {}×): {outcome}.",
            CHOICE_SCENES.join(", "),
            replay::MAX_LENGTH_RATIO,
        )?;
    }
    std::fs::write(args.out.join("table.md"), format!("{header}\n{table}"))?;
    let json = serde_json::json!({
        "protocol": protocol,
        "seconds": elapsed,
        "rows": json_rows,
        "kept": kept,
    });
    std::fs::write(
        args.out.join("replay.json"),
        serde_json::to_string_pretty(&json)?,
    )?;

    // The pictures: each scene with the setting the search reached.
    let (show_name, show) = match &chosen_outcome {
        Some(o) => ("chosen", o),
        None => ("amg defaults", &outcomes[1]),
    };
    for (s, prep) in scenes.iter().enumerate() {
        let k = pictured[s];
        let img = picture::scene_image(
            prep,
            &reference.drives[s][k],
            &show.drives[s][k],
            show.maps[s].as_ref(),
            show_name,
        );
        let path = args.out.join(format!("{}.png", prep.scene.name));
        amg_engine::render::save_png(&img, &path)?;
    }
    let points: Vec<(String, f64, f64)> = rows
        .iter()
        .map(|(name, o)| {
            let f = figures(o);
            let (e, l) = replay::mean_ratios(&f.iter().collect::<Vec<_>>());
            (name.clone(), l, e)
        })
        .collect();
    amg_engine::render::save_png(
        &picture::tradeoff_plot(&points),
        &args.out.join("tradeoff.png"),
    )?;
    // Last, and quietly when stdout is closed (piped into `head`, say): the files are written.
    let mut stdout = std::io::stdout();
    let _ = write!(stdout, "{header}\n{table}wrote {}\n", args.out.display());
    Ok(())
}
