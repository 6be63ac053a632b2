//! `amg label`: a recorded run (camera frames + poses) → the observations CSV, through a
//! vision-language model.

use crate::vlm_args::{Vlm, VlmArgs};
use amg_label::run::{self, Progress, RunOptions};
use amg_label::trajectory::{self, Trajectory};
use anyhow::{Result, bail};
use clap::{Args, ValueEnum};
use std::path::PathBuf;

/// What to do with a frame outside the poses' time range.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub(crate) enum Outside {
    /// Stop with an error naming the frame and its line, before anything is sent.
    Error,
    /// Leave such frames out, saying how many and which on stderr.
    Warn,
}

/// Label a recorded run: every --spacing metres of travel, the camera frame and the
/// paper's prompt go to a vision-language model, and its crowd/free answer is stamped
/// with the robot's interpolated pose.
///
/// Writes OBS.csv with columns x,y,label,t,yaw,layer,weight,image,raw (what `amg map --observations`
/// reads), appending and flushing each answer as it arrives. Rerunning with the same
/// --out resumes: frames already answered are skipped, and answers are cached by
/// (endpoint, model, prompt, image) so no image is paid for twice. An answer that is
/// neither crowd nor free is written as `unknown` with its raw text and is never fitted.
#[derive(Args, Debug)]
#[command(after_help = "\
The paper (Saito et al., RCAR 2025) asked gpt-4o-mini every 3 m and placed each answer at
the robot's own position: --look-ahead 0 reproduces that. A front camera sees the crowd
ahead of the robot, so the paper's crowd peaks landed behind the real crowds. Placing the
answer 2.5 m ahead (the default, the middle of a front webcam's useful range) cut the
routes' crowd exposure on the crowd replay (README, \"Real crowds\": the ETH/UCY
pedestrians, against the shortest route) to 0.69x, from 0.85x at the robot; 1.5 m ahead
gave 0.77x, 3.5 m 0.78x, and three answers across the camera's view 0.78x.

Examples:
  OPENAI_API_KEY=... amg label --frames run/frames.csv --poses run/poses.csv \\
      --vlm openai --model gpt-4o-mini --out run/obs.csv
  amg label --frames run/images/ --poses run/poses.csv --vlm ollama \\
      --model llava:13b --structured --out run/obs.csv
  amg label --frames run/frames.csv --poses run/poses.csv --vlm replay \\
      --replay earlier/obs.csv --look-ahead 0 --out run/obs_paper.csv")]
pub(crate) struct LabelArgs {
    /// The camera frames: a CSV with header t,image (seconds; image paths relative to
    /// the CSV), or a folder of .jpg/.jpeg/.png images whose names end in their timestamp
    /// (1700000123.250.jpg, frame_0042_17.5.png).
    #[arg(long, value_name = "FRAMES.csv|DIR")]
    frames: PathBuf,

    /// The robot's poses: a CSV with header t,x,y,yaw (seconds, metres in the map's
    /// frame, radians counter-clockwise from +x), times strictly rising. The pose at each
    /// frame's time is interpolated (the heading along the shorter arc).
    #[arg(long, value_name = "POSES.csv")]
    poses: PathBuf,

    /// Which model answers.
    #[arg(long, value_enum)]
    vlm: Vlm,

    /// The observations CSV to write (and to resume from).
    #[arg(long, value_name = "OBS.csv")]
    out: PathBuf,

    #[command(flatten)]
    vlm_args: VlmArgs,

    /// A frame outside the poses' time range (a camera started before the localisation,
    /// say): `error` stops naming it, `warn` leaves it out.
    #[arg(long, value_enum, default_value_t = Outside::Error)]
    outside: Outside,

    /// No progress bar.
    #[arg(long, short)]
    quiet: bool,
}

fn bar_message(p: &Progress) -> String {
    format!(
        "crowd {} · free {} · unknown {} · failed {}{}",
        p.crowd,
        p.free,
        p.unknown,
        p.failed,
        if p.cached + p.resumed > 0 {
            format!(" · {} resumed, {} cached", p.resumed, p.cached)
        } else {
            String::new()
        }
    )
}

pub(crate) fn run(args: &LabelArgs) -> Result<()> {
    let classifier = args.vlm_args.classifier(args.vlm)?;
    let frames = if args.frames.is_dir() {
        trajectory::read_frame_folder(&args.frames)?
    } else {
        trajectory::read_frames(&args.frames)?
    };
    let traj = Trajectory::new(trajectory::read_poses(&args.poses)?)?;
    let frames = if args.outside == Outside::Warn {
        let (t0, t1) = traj.span();
        let (inside, out): (Vec<_>, Vec<_>) = frames.into_iter().partition(|f| traj.covers(f.t));
        if let (Some(first), Some(last)) = (out.first(), out.last()) {
            eprintln!(
                "warning: {} frame(s) outside the poses' time range [{t0}, {t1}] left out ({} … {})",
                out.len(),
                first.source,
                last.source
            );
        }
        inside
    } else {
        frames
    };
    let chosen = trajectory::choose(
        &frames,
        &traj,
        args.vlm_args.spacing,
        args.vlm_args.look_ahead,
    )?;
    // Every chosen image must exist before anything is sent.
    if let Some(c) = chosen.iter().find(|c| !c.frame.path.is_file()) {
        bail!(
            "{}: frame {}: the image {} does not exist",
            c.frame.source,
            c.frame.name,
            c.frame.path.display()
        );
    }
    let opts = RunOptions {
        max_side: args.vlm_args.max_side,
        jpeg_quality: 85,
        concurrency: args.vlm_args.concurrency,
        out: args.out.clone(),
        cache: args.vlm_args.cache_path(),
    };
    let bar = crate::progress_bar(
        chosen.len() as u64,
        args.quiet,
        "labelling {bar:30} {pos}/{len} frames, {per_sec}, eta {eta} · {msg}",
    );
    let on_progress = |p: &Progress| {
        bar.set_position(p.done as u64);
        bar.set_message(bar_message(p));
    };
    let summary = run::label_run(&chosen, classifier.as_ref(), &opts, &on_progress)?;
    bar.finish_and_clear();
    let p = summary.progress;
    let asked = p.done - p.resumed - p.cached;
    let latency = if asked > 0 {
        format!(
            ", {:.2} s an answer",
            p.latency.as_secs_f64() / asked as f64
        )
    } else {
        String::new()
    };
    eprintln!(
        "{}: {} of {} frames answered ({} crowd, {} free, {} unknown; {} resumed, {} from the cache, {} requests{latency}), {} failed",
        args.out.display(),
        p.done,
        p.total,
        p.crowd,
        p.free,
        p.unknown,
        p.resumed,
        p.cached,
        p.requests,
        p.failed
    );
    for f in &summary.failures {
        eprintln!("failed: {f}");
    }
    if let Some(why) = summary.stopped {
        bail!(
            "stopped: {why}; the answers so far are kept in {} (rerun to resume)",
            args.out.display()
        );
    }
    if !summary.failures.is_empty() {
        bail!(
            "{} frame(s) have no answer (listed above); rerun to retry them",
            summary.failures.len()
        );
    }
    Ok(())
}
