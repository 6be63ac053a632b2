//! The vision-language model's flags, shared by `amg label` and `amg ros --camera`: which
//! endpoint, model and prompt, the timeouts and retries, the answer cache, and how often
//! and where frames are asked and placed.

use amg_label::answer::DEFAULT_PROMPT;
use amg_label::vlm::{Classifier, HttpClassifier, HttpPolicy, ModelSpec, Replay, Wire};
use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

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

/// How the model is asked, and which frames.
#[derive(Args, Debug)]
pub(crate) struct VlmArgs {
    /// Base URL of the model server (default: https://api.openai.com/v1 for openai,
    /// http://localhost:11434 for ollama); a full .../chat/completions or .../api/chat
    /// URL is taken as it is.
    #[arg(long, value_name = "URL")]
    pub(crate) endpoint: Option<String>,

    /// The model's name, as the server knows it.
    #[arg(long, value_name = "NAME", default_value = "gpt-4o-mini")]
    pub(crate) model: String,

    /// The environment variable that holds the API key (sent as a Bearer token; never
    /// printed or written). Unset or empty: no key is sent (local servers).
    #[arg(long, value_name = "VAR", default_value = "OPENAI_API_KEY")]
    pub(crate) api_key_env: String,

    /// Ask for structured output: a JSON schema {"label": "crowd"|"free"}
    /// (response_format for openai, format for ollama). Without it the answer is read
    /// from plain text.
    #[arg(long)]
    pub(crate) structured: bool,

    /// The sampling temperature (0 for the most repeatable answers); not sent unless
    /// given, as some models refuse any. Part of the cache key.
    #[arg(long, value_name = "T")]
    pub(crate) temperature: Option<f64>,

    /// A file whose text replaces the paper's prompt.
    #[arg(long, value_name = "FILE")]
    pub(crate) prompt_file: Option<PathBuf>,

    /// For --vlm replay: a CSV with label and image (or t) columns, such as an earlier
    /// run's observations CSV.
    #[arg(long, value_name = "LABELS.csv")]
    pub(crate) replay: Option<PathBuf>,

    /// Metres of travel between labelled frames (the paper: 3).
    #[arg(long, value_name = "M", default_value_t = 3.0)]
    pub(crate) spacing: f64,

    /// Place each answer this many metres ahead of the robot along its heading (0: at
    /// the robot, as the paper did).
    #[arg(
        long,
        value_name = "M",
        default_value_t = amg_label::DEFAULT_LOOK_AHEAD,
        allow_negative_numbers = true
    )]
    pub(crate) look_ahead: f64,

    /// Resize images so their longer side is at most this many pixels before JPEG
    /// encoding and sending (`amg ros`: a JPEG from the camera goes as it came; another
    /// format is resized and encoded).
    #[arg(long, value_name = "PX", default_value_t = 512)]
    pub(crate) max_side: u32,

    /// Requests in flight at once.
    #[arg(long, value_name = "N", default_value_t = 4)]
    pub(crate) concurrency: usize,

    /// Seconds to wait for a connection.
    #[arg(long, value_name = "S", default_value_t = 10.0)]
    pub(crate) connect_timeout: f64,

    /// Seconds to wait for a whole response once a request is sent.
    #[arg(long, value_name = "S", default_value_t = 60.0)]
    pub(crate) read_timeout: f64,

    /// Retries of a request after 429, 5xx, a timeout or a broken connection (exponential
    /// backoff from 0.5 s with jitter, honouring Retry-After, at most --max-wait).
    #[arg(long, value_name = "N", default_value_t = 6)]
    pub(crate) retries: u32,

    /// The longest wait between retries, seconds (`amg ros --camera`: also the wait before
    /// a frame whose every retry failed is asked again).
    #[arg(long, value_name = "S", default_value_t = 60.0)]
    pub(crate) max_wait: f64,

    /// The answer cache (JSON lines). Default: $XDG_CACHE_HOME/amg/answers.jsonl, else
    /// ~/.cache/amg/answers.jsonl.
    #[arg(long, value_name = "FILE")]
    pub(crate) cache: Option<PathBuf>,

    /// Do not read or write the answer cache.
    #[arg(long)]
    pub(crate) no_cache: bool,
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

impl VlmArgs {
    /// The timeouts and retries the flags say.
    pub(crate) fn policy(&self) -> Result<HttpPolicy> {
        Ok(HttpPolicy {
            connect_timeout: seconds("connect-timeout", self.connect_timeout)?,
            read_timeout: seconds("read-timeout", self.read_timeout)?,
            max_retries: self.retries,
            base_delay: Duration::from_millis(500),
            max_delay: seconds("max-wait", self.max_wait)?,
        })
    }

    /// The answer cache the flags say, or `None` (--no-cache).
    pub(crate) fn cache_path(&self) -> Option<PathBuf> {
        if self.no_cache {
            None
        } else {
            self.cache.clone().or_else(default_cache)
        }
    }

    /// The classifier `vlm` names, with these flags.
    pub(crate) fn classifier(&self, vlm: Vlm) -> Result<Arc<dyn Classifier>> {
        if self.max_side < 16 {
            bail!(
                "--max-side must be at least 16 pixels, not {}",
                self.max_side
            );
        }
        if self.concurrency == 0 || self.concurrency > 64 {
            bail!("--concurrency must be 1..=64, not {}", self.concurrency);
        }
        let policy = self.policy()?;
        let prompt = match &self.prompt_file {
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
        let classifier: Arc<dyn Classifier> = match vlm {
            Vlm::Replay => {
                let Some(path) = &self.replay else {
                    bail!("--vlm replay needs --replay LABELS.csv");
                };
                Arc::new(Replay::read(path)?)
            }
            Vlm::Openai | Vlm::Ollama => {
                let (wire, default) = if vlm == Vlm::Openai {
                    (Wire::OpenAi, "https://api.openai.com/v1")
                } else {
                    (Wire::Ollama, "http://localhost:11434")
                };
                let key = std::env::var(&self.api_key_env)
                    .ok()
                    .filter(|k| !k.is_empty());
                if key.is_none() && self.endpoint.is_none() && wire == Wire::OpenAi {
                    eprintln!(
                        "note: ${} is not set; no API key is sent to {default}",
                        self.api_key_env
                    );
                }
                let spec = ModelSpec {
                    wire,
                    endpoint: self.endpoint.clone().unwrap_or_else(|| default.to_string()),
                    model: self.model.clone(),
                    prompt,
                    structured: self.structured,
                    temperature: self.temperature,
                };
                Arc::new(HttpClassifier::new(spec, key, policy)?)
            }
        };
        Ok(classifier)
    }
}
