//! The classifier interface and its backends: OpenAI-compatible chat completions,
//! Ollama's native `/api/chat`, and `replay` (labels already known, from a CSV).
//!
//! Every request has connect and read timeouts; 408, 429, 5xx, timeouts and broken
//! connections are retried with exponential backoff and jitter (honouring `Retry-After`);
//! 400, 401, 403 and `insufficient_quota` are not, and stop the run. The API key goes only
//! into the `Authorization` header: it is never part of a message this module returns.

use super::answer::parse_answer;
use amg_engine::formats::{csv_error, csv_reader, required_columns};
use amg_engine::observation::Label;
use amg_engine::{Error, Result};
use base64::Engine as _;
use std::collections::HashMap;
use std::path::Path;
use std::time::{Duration, Instant};

/// A frame as the classifier sees it.
#[derive(Debug, Clone, Copy)]
pub struct Query<'a> {
    /// The image's name as listed in the run (the key of a replay).
    pub name: &'a str,
    /// The frame's time, seconds.
    pub t: f64,
    /// The image, JPEG-encoded.
    pub jpeg: &'a [u8],
}

/// What the classifier answered.
#[derive(Debug, Clone, PartialEq)]
pub struct Answer {
    /// `crowd`, `free`, or `unknown` where the answer could not be read.
    pub label: Label,
    /// The model's text, as it came.
    pub raw: String,
    /// From the first request to the answer, retries and waits included.
    pub latency: Duration,
    /// Requests it took (1 without retries).
    pub tries: u32,
}

/// Why a frame has no answer.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum ClassifyError {
    /// The endpoint refused in a way a retry does not mend (400, 401, 403,
    /// `insufficient_quota`): the run stops, keeping what it has.
    Stop(String),
    /// The endpoint failed every retry (timeouts, broken connections, 429, 5xx): it is
    /// down for now. A labelling run stops, keeping what it has; a live camera loop holds
    /// the frame and asks again later.
    Down(String),
    /// This frame alone cannot be answered (a replay without its label).
    Frame(String),
}

impl std::fmt::Display for ClassifyError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ClassifyError::Stop(m) | ClassifyError::Down(m) | ClassifyError::Frame(m) => {
                f.write_str(m)
            }
        }
    }
}

/// Image in; label, raw answer and latency out.
pub trait Classifier: Send + Sync {
    /// Classifies one frame.
    fn classify(&self, query: &Query<'_>) -> std::result::Result<Answer, ClassifyError>;

    /// What identifies this classifier's answers in the answer cache (endpoint, model,
    /// prompt, wire format), or `None` where answers cost nothing and are not cached.
    fn cache_identity(&self) -> Option<String>;

    /// Whether `classify` looks at the image (a replay does not, so the run does not
    /// decode and encode it).
    fn needs_image(&self) -> bool {
        true
    }
}

/// The wire format of an HTTP backend.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wire {
    /// OpenAI-compatible `/chat/completions`.
    OpenAi,
    /// Ollama's native `/api/chat`.
    Ollama,
}

/// Timeouts and retries of an HTTP backend.
#[derive(Debug, Clone, Copy)]
pub struct HttpPolicy {
    /// To open the connection.
    pub connect_timeout: Duration,
    /// To receive the whole response once the request is sent.
    pub read_timeout: Duration,
    /// Retries after the first request (429, 5xx, timeouts, broken connections).
    pub max_retries: u32,
    /// The first backoff; each retry doubles it, up to `max_delay`, with ±50% jitter.
    pub base_delay: Duration,
    /// The longest wait between tries, `Retry-After` included.
    pub max_delay: Duration,
}

impl Default for HttpPolicy {
    fn default() -> Self {
        HttpPolicy {
            connect_timeout: Duration::from_secs(10),
            read_timeout: Duration::from_secs(60),
            max_retries: 6,
            base_delay: Duration::from_millis(500),
            max_delay: Duration::from_secs(60),
        }
    }
}

/// What is asked of which model, where.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelSpec {
    /// The wire format.
    pub wire: Wire,
    /// A base URL such as `https://api.openai.com/v1` or `http://localhost:11434`, or the
    /// full `/chat/completions` or `/api/chat` URL.
    pub endpoint: String,
    /// The model's name, as the server knows it.
    pub model: String,
    /// The prompt sent with every image.
    pub prompt: String,
    /// Ask for `{"label": "crowd" | "free"}` by JSON schema.
    pub structured: bool,
    /// The sampling temperature, sent only where given (some models refuse any).
    pub temperature: Option<f64>,
}

/// A vision-language model behind an HTTP endpoint.
pub struct HttpClassifier {
    agent: ureq::Agent,
    spec: ModelSpec,
    url: String,
    api_key: Option<String>,
    policy: HttpPolicy,
}

/// The JSON schema of a structured answer: `{"label": "crowd" | "free"}`.
pub fn label_schema() -> serde_json::Value {
    serde_json::json!({
        "type": "object",
        "properties": { "label": { "type": "string", "enum": ["crowd", "free"] } },
        "required": ["label"],
        "additionalProperties": false
    })
}

impl HttpClassifier {
    /// A client of the model `spec` names, sending `api_key` (if any) as a Bearer token.
    pub fn new(spec: ModelSpec, api_key: Option<String>, policy: HttpPolicy) -> Result<Self> {
        let endpoint = spec.endpoint.trim_end_matches('/');
        if !(endpoint.starts_with("http://") || endpoint.starts_with("https://")) {
            return Err(Error::InvalidArgument(format!(
                "the endpoint must be an http:// or https:// URL, not {endpoint:?}"
            )));
        }
        if let Some(t) = spec.temperature
            && !(0.0..=2.0).contains(&t)
        {
            return Err(Error::InvalidArgument(format!(
                "the temperature must be within 0..=2, not {t}"
            )));
        }
        let suffix = match spec.wire {
            Wire::OpenAi => "/chat/completions",
            Wire::Ollama => "/api/chat",
        };
        let url = if endpoint.ends_with(suffix) {
            endpoint.to_string()
        } else {
            format!("{endpoint}{suffix}")
        };
        let config = ureq::Agent::config_builder()
            .http_status_as_error(false)
            .timeout_connect(Some(policy.connect_timeout))
            .timeout_recv_response(Some(policy.read_timeout))
            .timeout_recv_body(Some(policy.read_timeout))
            .timeout_send_body(Some(policy.read_timeout))
            .build();
        Ok(HttpClassifier {
            agent: config.into(),
            spec,
            url,
            api_key: api_key.filter(|k| !k.is_empty()),
            policy,
        })
    }

    /// The URL requests go to.
    pub fn url(&self) -> &str {
        &self.url
    }

    /// The request body for one image.
    pub fn body(&self, jpeg: &[u8]) -> serde_json::Value {
        let b64 = base64::engine::general_purpose::STANDARD.encode(jpeg);
        let spec = &self.spec;
        match spec.wire {
            Wire::OpenAi => {
                let mut body = serde_json::json!({
                    "model": spec.model,
                    "messages": [{
                        "role": "user",
                        "content": [
                            { "type": "text", "text": spec.prompt },
                            { "type": "image_url",
                              "image_url": { "url": format!("data:image/jpeg;base64,{b64}") } }
                        ]
                    }]
                });
                if spec.structured {
                    body["response_format"] = serde_json::json!({
                        "type": "json_schema",
                        "json_schema": { "name": "crowd_label", "strict": true, "schema": label_schema() }
                    });
                }
                if let Some(t) = spec.temperature {
                    body["temperature"] = serde_json::json!(t);
                }
                body
            }
            Wire::Ollama => {
                let mut body = serde_json::json!({
                    "model": spec.model,
                    "messages": [{ "role": "user", "content": spec.prompt, "images": [b64] }],
                    "stream": false
                });
                if spec.structured {
                    body["format"] = label_schema();
                }
                if let Some(t) = spec.temperature {
                    body["options"] = serde_json::json!({ "temperature": t });
                }
                body
            }
        }
    }

    /// The model's text from a response body, or `None` where the body is not the wire
    /// format's (malformed JSON, no message).
    fn content(&self, body: &str) -> Option<String> {
        let v: serde_json::Value = serde_json::from_str(body).ok()?;
        let content = match self.spec.wire {
            Wire::OpenAi => &v["choices"][0]["message"]["content"],
            Wire::Ollama => &v["message"]["content"],
        };
        content.as_str().map(str::to_string)
    }

    /// Removes the key from a text that is about to be shown, in case a server echoed it.
    fn redact(&self, s: &str) -> String {
        match &self.api_key {
            Some(k) => s.replace(k.as_str(), "[key]"),
            None => s.to_string(),
        }
    }

    /// The wait before retry `attempt` (0-based): `Retry-After` where given, else the
    /// doubling backoff, with ±50% jitter, at most `max_delay`.
    fn backoff(&self, attempt: u32, retry_after: Option<Duration>) -> Duration {
        if let Some(d) = retry_after {
            return d.min(self.policy.max_delay);
        }
        let base = self.policy.base_delay.as_secs_f64() * 2f64.powi(attempt.min(30) as i32);
        let jittered = base * (0.5 + fastrand::f64());
        Duration::from_secs_f64(jittered.min(self.policy.max_delay.as_secs_f64()))
    }
}

/// `Retry-After` as seconds or an HTTP date.
fn retry_after(value: &str) -> Option<Duration> {
    let value = value.trim();
    if let Ok(s) = value.parse::<f64>() {
        return (s.is_finite() && s >= 0.0).then(|| Duration::from_secs_f64(s));
    }
    let when = httpdate::parse_http_date(value).ok()?;
    Some(
        when.duration_since(std::time::SystemTime::now())
            .unwrap_or(Duration::ZERO),
    )
}

/// What one request came to.
enum Outcome {
    Answer(String),
    Retry(String, Option<Duration>),
    Stop(String),
}

/// The error text of a response body: the API's `error.message` where there is one, else
/// the first 200 characters.
fn error_text(body: &str) -> String {
    let v: Option<serde_json::Value> = serde_json::from_str(body).ok();
    let msg = v.as_ref().and_then(|v| {
        v["error"]["message"]
            .as_str()
            .or_else(|| v["error"].as_str())
            .map(str::to_string)
    });
    msg.unwrap_or_else(|| body.chars().take(200).collect())
}

impl HttpClassifier {
    fn once(&self, body: &serde_json::Value) -> Outcome {
        let mut req = self.agent.post(&self.url);
        if let Some(k) = &self.api_key {
            req = req.header("Authorization", format!("Bearer {k}"));
        }
        let mut resp = match req.send_json(body) {
            Ok(r) => r,
            Err(e) => return transport(&e),
        };
        let status = resp.status().as_u16();
        let after = resp
            .headers()
            .get("retry-after")
            .and_then(|v| v.to_str().ok())
            .and_then(retry_after);
        let text = match resp
            .body_mut()
            .with_config()
            .limit(64 << 20)
            .read_to_string()
        {
            Ok(t) => t,
            Err(e) => return transport(&e),
        };
        match status {
            200..=299 => Outcome::Answer(text),
            429 if text.contains("insufficient_quota") => Outcome::Stop(format!(
                "429 insufficient_quota: {} (not retried: the account has no quota)",
                error_text(&text)
            )),
            408 | 429 | 500..=599 => {
                Outcome::Retry(format!("{status}: {}", error_text(&text)), after)
            }
            401 | 403 => Outcome::Stop(format!(
                "{status}: {} (check the API key and its permissions)",
                error_text(&text)
            )),
            _ => Outcome::Stop(format!("{status}: {}", error_text(&text))),
        }
    }
}

/// A transport failure: timeouts and broken connections are retried, the rest stop.
fn transport(e: &ureq::Error) -> Outcome {
    match e {
        ureq::Error::Timeout(t) => Outcome::Retry(format!("timed out ({t})"), None),
        ureq::Error::Io(io) => Outcome::Retry(format!("connection failed: {io}"), None),
        ureq::Error::ConnectionFailed => Outcome::Retry("connection failed".into(), None),
        ureq::Error::Protocol(p) => Outcome::Retry(format!("broken response: {p}"), None),
        ureq::Error::BodyStalled => Outcome::Retry("the response stalled".into(), None),
        ureq::Error::HostNotFound => Outcome::Stop("host not found".into()),
        other => Outcome::Stop(other.to_string()),
    }
}

impl Classifier for HttpClassifier {
    fn classify(&self, query: &Query<'_>) -> std::result::Result<Answer, ClassifyError> {
        let body = self.body(query.jpeg);
        let start = Instant::now();
        let mut tries = 0;
        loop {
            tries += 1;
            let (why, after) = match self.once(&body) {
                Outcome::Answer(text) => {
                    // A body that is not the wire format was paid for: it is kept as the
                    // raw answer, `unknown`, not asked again.
                    let (label, raw) = match self.content(&text) {
                        Some(c) => (parse_answer(&c), c),
                        None => (Label::Unknown, text.chars().take(500).collect()),
                    };
                    return Ok(Answer {
                        label,
                        raw: self.redact(&raw),
                        latency: start.elapsed(),
                        tries,
                    });
                }
                Outcome::Stop(why) => {
                    return Err(ClassifyError::Stop(
                        self.redact(&format!("{}: {why}", self.url)),
                    ));
                }
                Outcome::Retry(why, after) => (why, after),
            };
            if tries > self.policy.max_retries {
                return Err(ClassifyError::Down(self.redact(&format!(
                    "{}: gave up after {tries} tries; the last: {why}",
                    self.url
                ))));
            }
            std::thread::sleep(self.backoff(tries - 1, after));
        }
    }

    fn cache_identity(&self) -> Option<String> {
        let s = &self.spec;
        Some(format!(
            "{:?}\u{1f}{}\u{1f}{}\u{1f}{}\u{1f}{}\u{1f}{:?}",
            s.wire, self.url, s.model, s.prompt, s.structured, s.temperature
        ))
    }
}

/// Labels already known: a CSV with `label` and `image` and/or `t` columns (an
/// observations CSV of an earlier run will do), matched by image name, else by time.
pub struct Replay {
    by_image: HashMap<String, (Label, String)>,
    by_time: HashMap<u64, (Label, String)>,
}

impl Replay {
    /// Reads the replay CSV. A label that is not `crowd|free|1|0|unknown` is an error
    /// naming its line.
    pub fn read(path: &Path) -> Result<Self> {
        let mut rdr = csv_reader(path)?;
        let headers = rdr.headers().map_err(|e| csv_error(path, e))?.clone();
        let label_col = required_columns(path, &headers, &["label"])?[0];
        let col = |n: &str| headers.iter().position(|h| h.eq_ignore_ascii_case(n));
        let (image_col, t_col) = (col("image"), col("t"));
        if image_col.is_none() && t_col.is_none() {
            return Err(Error::format(
                path,
                Some(1),
                "the header needs an `image` or a `t` column to match frames by",
            ));
        }
        let raw_col = col("raw");
        let mut by_image = HashMap::new();
        let mut by_time = HashMap::new();
        for rec in rdr.records() {
            let rec = rec.map_err(|e| csv_error(path, e))?;
            let line = rec.position().map_or(0, |p| p.line() as usize);
            let text = rec.get(label_col).unwrap_or("");
            let label = Label::parse(text).ok_or_else(|| {
                Error::format(
                    path,
                    Some(line),
                    format!("label {text:?} is not crowd, free, 1, 0 or unknown"),
                )
            })?;
            let raw = raw_col
                .and_then(|c| rec.get(c))
                .filter(|s| !s.is_empty())
                .unwrap_or(text)
                .to_string();
            if let Some(name) = image_col.and_then(|c| rec.get(c)).filter(|s| !s.is_empty()) {
                by_image.insert(name.to_string(), (label, raw.clone()));
            }
            if let Some(t) = t_col
                .and_then(|c| rec.get(c))
                .and_then(|s| s.parse::<f64>().ok())
            {
                by_time.insert(t.to_bits(), (label, raw));
            }
        }
        Ok(Replay { by_image, by_time })
    }
}

impl Classifier for Replay {
    fn classify(&self, query: &Query<'_>) -> std::result::Result<Answer, ClassifyError> {
        let start = Instant::now();
        let hit = self
            .by_image
            .get(query.name)
            .or_else(|| self.by_time.get(&query.t.to_bits()));
        match hit {
            Some((label, raw)) => Ok(Answer {
                label: *label,
                raw: raw.clone(),
                latency: start.elapsed(),
                tries: 1,
            }),
            None => Err(ClassifyError::Frame(format!(
                "the replay has no label for {} (t = {})",
                query.name, query.t
            ))),
        }
    }

    fn cache_identity(&self) -> Option<String> {
        None
    }

    fn needs_image(&self) -> bool {
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn retry_after_reads_seconds_and_dates() {
        assert_eq!(retry_after("2"), Some(Duration::from_secs(2)));
        assert_eq!(retry_after(" 0.5 "), Some(Duration::from_millis(500)));
        assert_eq!(retry_after("-1"), None);
        let past = httpdate::fmt_http_date(std::time::SystemTime::UNIX_EPOCH);
        assert_eq!(retry_after(&past), Some(Duration::ZERO));
        let soon = std::time::SystemTime::now() + Duration::from_secs(30);
        let d = retry_after(&httpdate::fmt_http_date(soon)).unwrap();
        assert!(
            d > Duration::from_secs(28) && d <= Duration::from_secs(30),
            "{d:?}"
        );
    }

    fn client(wire: Wire, endpoint: &str, policy: HttpPolicy) -> Result<HttpClassifier> {
        let spec = ModelSpec {
            wire,
            endpoint: endpoint.into(),
            model: "m".into(),
            prompt: "p".into(),
            structured: false,
            temperature: None,
        };
        HttpClassifier::new(spec, None, policy)
    }

    #[test]
    fn endpoints_get_the_wire_formats_path() {
        let p = HttpPolicy::default();
        let c = client(Wire::OpenAi, "https://api.openai.com/v1/", p).unwrap();
        assert_eq!(c.url(), "https://api.openai.com/v1/chat/completions");
        let c = client(Wire::Ollama, "http://localhost:11434/api/chat", p).unwrap();
        assert_eq!(c.url(), "http://localhost:11434/api/chat");
        assert!(client(Wire::Ollama, "localhost:11434", p).is_err());
    }

    #[test]
    fn backoff_doubles_with_jitter_and_a_cap() {
        let p = HttpPolicy {
            base_delay: Duration::from_millis(100),
            max_delay: Duration::from_secs(1),
            ..HttpPolicy::default()
        };
        let c = client(Wire::OpenAi, "http://127.0.0.1:1", p).unwrap();
        for attempt in 0..3u32 {
            let want = 0.1 * 2f64.powi(attempt as i32);
            let d = c.backoff(attempt, None).as_secs_f64();
            assert!(
                d >= 0.5 * want - 1e-9 && d <= 1.5 * want + 1e-9,
                "{attempt}: {d}"
            );
        }
        assert!(c.backoff(10, None) <= Duration::from_secs(1));
        assert_eq!(
            c.backoff(0, Some(Duration::from_secs(5))),
            Duration::from_secs(1)
        );
    }
}
