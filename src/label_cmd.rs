//! `amg label`: a recorded run (camera frames + poses) → the observations CSV, through a
//! vision-language model.

use amg_engine::label::answer::DEFAULT_PROMPT;
use amg_engine::label::run::{self, Progress, RunOptions};
use amg_engine::label::trajectory::{self, Trajectory};
use amg_engine::label::vlm::{Classifier, HttpClassifier, HttpPolicy, ModelSpec, Replay, Wire};
use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use std::path::PathBuf;
use std::time::Duration;

/// What to do with a frame outside the poses' time range.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub(crate) enum Outside {
    /// Stop with an error naming the frame and its line, before anything is sent.
    Error,
    /// Leave such frames out, saying how many and which on stderr.
    Warn,
}

/// Which model answers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub(crate) enum Vlm {
    /// An OpenAI-compatible chat-completions endpoint (OpenAI, vLLM, llama.cpp server,
    /// LM Studio, Ollama's /v1).
    Openai,
    /// Ollama's native /api/chat.
    Ollama,
    /// Labels read from a CSV (--replay), for rerunning a run whose answers are known.
    Replay,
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

    /// Base URL of the model server (default: https://api.openai.com/v1 for openai,
    /// http://localhost:11434 for ollama); a full .../chat/completions or .../api/chat
    /// URL is taken as it is.
    #[arg(long, value_name = "URL")]
    endpoint: Option<String>,

    /// The model's name, as the server knows it.
    #[arg(long, value_name = "NAME", default_value = "gpt-4o-mini")]
    model: String,

    /// The environment variable that holds the API key (sent as a Bearer token; never
    /// printed or written). Unset or empty: no key is sent (local servers).
    #[arg(long, value_name = "VAR", default_value = "OPENAI_API_KEY")]
    api_key_env: String,

    /// Ask for structured output: a JSON schema {"label": "crowd"|"free"}
    /// (response_format for openai, format for ollama). Without it the answer is read
    /// from plain text.
    #[arg(long)]
    structured: bool,

    /// The sampling temperature (0 for the most repeatable answers); not sent unless
    /// given, as some models refuse any. Part of the cache key.
    #[arg(long, value_name = "T")]
    temperature: Option<f64>,

    /// A file whose text replaces the paper's prompt.
    #[arg(long, value_name = "FILE")]
    prompt_file: Option<PathBuf>,

    /// For --vlm replay: a CSV with label and image (or t) columns, such as an earlier
    /// run's observations CSV.
    #[arg(long, value_name = "LABELS.csv")]
    replay: Option<PathBuf>,

    /// Metres of travel between labelled frames (the paper: 3).
    #[arg(long, value_name = "M", default_value_t = 3.0)]
    spacing: f64,

    /// Place each answer this many metres ahead of the robot along its heading (0: at
    /// the robot, as the paper did).
    #[arg(
        long,
        value_name = "M",
        default_value_t = amg_engine::label::DEFAULT_LOOK_AHEAD,
        allow_negative_numbers = true
    )]
    look_ahead: f64,

    /// A frame outside the poses' time range (a camera started before the localisation,
    /// say): `error` stops naming it, `warn` leaves it out.
    #[arg(long, value_enum, default_value_t = Outside::Error)]
    outside: Outside,

    /// Resize images so their longer side is at most this many pixels before JPEG
    /// encoding and sending.
    #[arg(long, value_name = "PX", default_value_t = 512)]
    max_side: u32,

    /// Requests in flight at once.
    #[arg(long, value_name = "N", default_value_t = 4)]
    concurrency: usize,

    /// Seconds to wait for a connection.
    #[arg(long, value_name = "S", default_value_t = 10.0)]
    connect_timeout: f64,

    /// Seconds to wait for a whole response once a request is sent.
    #[arg(long, value_name = "S", default_value_t = 60.0)]
    read_timeout: f64,

    /// Retries of a request after 429, 5xx, a timeout or a broken connection (exponential
    /// backoff from 0.5 s with jitter, honouring Retry-After, at most --max-wait).
    #[arg(long, value_name = "N", default_value_t = 6)]
    retries: u32,

    /// The longest wait between retries, seconds.
    #[arg(long, value_name = "S", default_value_t = 60.0)]
    max_wait: f64,

    /// The answer cache (JSON lines). Default: $XDG_CACHE_HOME/amg/answers.jsonl, else
    /// ~/.cache/amg/answers.jsonl.
    #[arg(long, value_name = "FILE")]
    cache: Option<PathBuf>,

    /// Do not read or write the answer cache.
    #[arg(long)]
    no_cache: bool,

    /// No progress bar.
    #[arg(long, short)]
    quiet: bool,
}

fn seconds(name: &str, v: f64) -> Result<Duration> {
    if !(v.is_finite() && v > 0.0) {
        bail!("--{name} must be a positive number of seconds, not {v}");
    }
    Ok(Duration::from_secs_f64(v))
}

fn default_cache() -> Option<PathBuf> {
    let base = std::env::var_os("XDG_CACHE_HOME")
        .filter(|v| !v.is_empty())
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache")))?;
    Some(base.join("amg").join("answers.jsonl"))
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
    if args.max_side < 16 {
        bail!(
            "--max-side must be at least 16 pixels, not {}",
            args.max_side
        );
    }
    if args.concurrency == 0 || args.concurrency > 64 {
        bail!("--concurrency must be 1..=64, not {}", args.concurrency);
    }
    let policy = HttpPolicy {
        connect_timeout: seconds("connect-timeout", args.connect_timeout)?,
        read_timeout: seconds("read-timeout", args.read_timeout)?,
        max_retries: args.retries,
        base_delay: Duration::from_millis(500),
        max_delay: seconds("max-wait", args.max_wait)?,
    };
    let prompt = match &args.prompt_file {
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("reading the prompt file {}", p.display()))?;
            if text.trim().is_empty() {
                bail!("{}: the prompt file is empty", p.display());
            }
            text.trim().to_string()
        }
        None => DEFAULT_PROMPT.to_string(),
    };
    let classifier: Box<dyn Classifier> = match args.vlm {
        Vlm::Replay => {
            let Some(path) = &args.replay else {
                bail!("--vlm replay needs --replay LABELS.csv");
            };
            Box::new(Replay::read(path)?)
        }
        Vlm::Openai | Vlm::Ollama => {
            let (wire, default) = if args.vlm == Vlm::Openai {
                (Wire::OpenAi, "https://api.openai.com/v1")
            } else {
                (Wire::Ollama, "http://localhost:11434")
            };
            let key = std::env::var(&args.api_key_env)
                .ok()
                .filter(|k| !k.is_empty());
            if key.is_none() && args.endpoint.is_none() && wire == Wire::OpenAi {
                eprintln!(
                    "note: ${} is not set; no API key is sent to {default}",
                    args.api_key_env
                );
            }
            let spec = ModelSpec {
                wire,
                endpoint: args.endpoint.clone().unwrap_or_else(|| default.to_string()),
                model: args.model.clone(),
                prompt,
                structured: args.structured,
                temperature: args.temperature,
            };
            Box::new(HttpClassifier::new(spec, key, policy)?)
        }
    };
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
    let chosen = trajectory::choose(&frames, &traj, args.spacing, args.look_ahead)?;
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
        max_side: args.max_side,
        jpeg_quality: 85,
        concurrency: args.concurrency,
        out: args.out.clone(),
        cache: if args.no_cache {
            None
        } else {
            args.cache.clone().or_else(default_cache)
        },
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
