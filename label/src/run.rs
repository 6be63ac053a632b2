//! A labelling run: the chosen frames through a classifier into the observations CSV,
//! appended and flushed answer by answer, resumable, with answers cached so that a rerun
//! never pays twice.

use super::trajectory::Chosen;
use super::vlm::{Answer, Classifier, ClassifyError, Query};
use amg_engine::formats::observations;
use amg_engine::observation::{Label, Observation};
use amg_engine::{Error, Result};
use sha2::{Digest, Sha256};
use std::collections::HashMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::Duration;

/// The observations CSV's columns (the one schema, [`observations::COLUMNS`]).
pub const HEADER: [&str; 9] = observations::COLUMNS;

/// The column of the frame's image name, by which a resumed run finds its rows.
const IMAGE_COLUMN: usize = 7;

/// How a run treats images, the network and its files.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Images are resized so that their longer side is at most this many pixels.
    pub max_side: u32,
    /// JPEG quality, 1–100.
    pub jpeg_quality: u8,
    /// Requests in flight at once.
    pub concurrency: usize,
    /// The observations CSV (appended to and resumed from).
    pub out: PathBuf,
    /// The answer cache (JSON lines), or `None` for no cache.
    pub cache: Option<PathBuf>,
}

/// Counts so far, for a progress bar.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Progress {
    /// Frames chosen.
    pub total: usize,
    /// Frames with an answer (this run's, the cache's and those already in the CSV).
    pub done: usize,
    /// Answers already in the CSV when the run started.
    pub resumed: usize,
    /// Answers from the cache.
    pub cached: usize,
    /// Answers by label.
    pub crowd: usize,
    /// Answers by label.
    pub free: usize,
    /// Answers by label.
    pub unknown: usize,
    /// Frames that could not be answered.
    pub failed: usize,
    /// Requests sent (retries included).
    pub requests: usize,
    /// The sum of the latencies of the answers asked this run (retries and waits included).
    pub latency: Duration,
}

/// How a run ended.
#[derive(Debug, Clone, Default)]
pub struct Summary {
    /// The final counts.
    pub progress: Progress,
    /// Frames that could not be answered, each with why (naming the frame).
    pub failures: Vec<String>,
    /// Why the run stopped early, where it did (the endpoint refused or failed every retry).
    pub stopped: Option<String>,
}

/// The image at `path` resized to at most `max_side` on its longer side and JPEG-encoded.
pub fn prepare_image(path: &Path, max_side: u32, quality: u8) -> Result<Vec<u8>> {
    let img = image::ImageReader::open(path)
        .map_err(|e| Error::io(path, e))?
        .with_guessed_format()
        .map_err(|e| Error::io(path, e))?
        .decode()
        .map_err(|e| Error::format(path, None, format!("not a readable image: {e}")))?;
    encode_jpeg(img, max_side, quality)
        .map_err(|e| Error::format(path, None, format!("JPEG encoding failed: {e}")))
}

/// `img` resized to at most `max_side` on its longer side and JPEG-encoded at `quality`.
pub(crate) fn encode_jpeg(
    img: image::DynamicImage,
    max_side: u32,
    quality: u8,
) -> std::result::Result<Vec<u8>, image::ImageError> {
    let img = if img.width().max(img.height()) > max_side {
        img.resize(max_side, max_side, image::imageops::FilterType::Triangle)
    } else {
        img
    };
    let rgb = img.to_rgb8();
    let mut out = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, quality.clamp(1, 100))
        .encode_image(&rgb)?;
    Ok(out)
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// The cache key of an image for a classifier: SHA-256 over its identity (endpoint, model,
/// prompt, wire format) and the image's own SHA-256.
pub fn cache_key(identity: &str, jpeg: &[u8]) -> String {
    let image = Sha256::digest(jpeg);
    let mut h = Sha256::new();
    h.update(identity.as_bytes());
    h.update([0x1f]);
    h.update(image);
    hex(&h.finalize())
}

/// The answer cache: one JSON object a line (`key`, `label`, `raw`), appended as answers
/// come; a line that does not parse (a run killed mid-write) is skipped. Shared by the
/// threads that ask.
pub struct AnswerCache {
    inner: Mutex<Cache>,
}

struct Cache {
    path: PathBuf,
    entries: HashMap<String, (Label, String)>,
    file: std::fs::File,
}

impl AnswerCache {
    /// Opens (or creates) the cache at `path`, reading what it holds.
    pub fn open(path: &Path) -> Result<Self> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        }
        let mut entries = HashMap::new();
        if let Ok(text) = std::fs::read_to_string(path) {
            for line in text.lines() {
                let Ok(v) = serde_json::from_str::<serde_json::Value>(line) else {
                    continue;
                };
                let (Some(k), Some(l), Some(r)) =
                    (v["key"].as_str(), v["label"].as_str(), v["raw"].as_str())
                else {
                    continue;
                };
                if let Some(label) = Label::parse(l) {
                    entries.insert(k.to_string(), (label, r.to_string()));
                }
            }
        }
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .map_err(|e| Error::io(path, e))?;
        Ok(AnswerCache {
            inner: Mutex::new(Cache {
                path: path.to_path_buf(),
                entries,
                file,
            }),
        })
    }

    /// The cache at `path` for `classifier`'s answers, or `None` where there is no path
    /// or the classifier's answers are not cached (they cost nothing).
    pub fn for_classifier(
        path: Option<&Path>,
        classifier: &dyn Classifier,
    ) -> Result<Option<Self>> {
        match (path, classifier.cache_identity()) {
            (Some(p), Some(_)) => Self::open(p).map(Some),
            _ => Ok(None),
        }
    }

    fn get(&self, key: &str) -> Option<(Label, String)> {
        self.inner.lock().ok()?.entries.get(key).cloned()
    }

    fn put(&self, key: &str, a: &Answer) -> Result<()> {
        let Ok(mut c) = self.inner.lock() else {
            return Ok(());
        };
        let line = serde_json::json!({ "key": key, "label": a.label.as_str(), "raw": a.raw });
        let mut bytes = line.to_string().into_bytes();
        bytes.push(b'\n');
        let path = c.path.clone();
        c.file.write_all(&bytes).map_err(|e| Error::io(&path, e))?;
        c.entries.insert(key.to_string(), (a.label, a.raw.clone()));
        Ok(())
    }
}

/// What asking for one image came to: an answer (and whether the cache gave it), or why
/// the classifier gave none.
pub type Asked = std::result::Result<(Answer, bool), ClassifyError>;

/// One image through the answer cache and the classifier, as `amg label` asks: the cache's
/// answer where it has one for this classifier and these bytes, else the classifier's
/// (its retries included), which then goes into the cache. The error is the cache's own
/// (it could not be written).
pub fn ask(
    classifier: &dyn Classifier,
    cache: Option<&AnswerCache>,
    query: &Query<'_>,
) -> Result<Asked> {
    let key = match (cache, classifier.cache_identity()) {
        (Some(_), Some(id)) => Some(cache_key(&id, query.jpeg)),
        _ => None,
    };
    if let (Some(cache), Some(key)) = (cache, &key)
        && let Some((label, raw)) = cache.get(key)
    {
        let a = Answer {
            label,
            raw,
            latency: Duration::ZERO,
            tries: 0,
        };
        return Ok(Ok((a, true)));
    }
    match classifier.classify(query) {
        Ok(a) => {
            if let (Some(cache), Some(key)) = (cache, &key) {
                cache.put(key, &a)?;
            }
            Ok(Ok((a, false)))
        }
        Err(e) => Ok(Err(e)),
    }
}

/// A row of the observations CSV, as text.
type Row = Vec<String>;

/// The observations CSV row of a chosen frame's answer.
fn row(c: &Chosen, label: Label, raw: &str) -> Row {
    let o = Observation {
        yaw: Some(c.pose.yaw),
        image: Some(c.frame.name.clone()),
        raw: Some(raw.to_string()),
        ..Observation::labelled(c.at[0], c.at[1], label, Some(c.frame.t))
    };
    observations::record(&o).to_vec()
}

/// The rows of an existing observations CSV written by a run (by `image`), and the rows
/// the run did not write (kept, after the run's own).
fn read_existing(path: &Path) -> Result<(HashMap<String, Row>, Vec<Row>)> {
    let mut by_image = HashMap::new();
    let mut other = Vec::new();
    let file = match std::fs::File::open(path) {
        Ok(f) => f,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok((by_image, other)),
        Err(e) => return Err(Error::io(path, e)),
    };
    let mut rdr = csv::ReaderBuilder::new()
        .flexible(true)
        .from_reader(std::io::BufReader::new(file));
    let headers = match rdr.headers() {
        Ok(h) => h.clone(),
        Err(_) => return Ok((by_image, other)),
    };
    if headers.is_empty() || (headers.len() == 1 && headers[0].is_empty()) {
        return Ok((by_image, other));
    }
    if headers.iter().collect::<Vec<_>>() != HEADER {
        return Err(Error::format(
            path,
            Some(1),
            format!(
                "the output exists with columns {} rather than a labelling run's {}; choose another output file",
                headers.iter().collect::<Vec<_>>().join(","),
                HEADER.join(",")
            ),
        ));
    }
    for rec in rdr.records() {
        // A record cut short by a killed run is dropped: its frame is asked again (or
        // answered from the cache).
        let Ok(rec) = rec else { continue };
        if rec.len() != HEADER.len() || Label::parse(&rec[2]).is_none() {
            continue;
        }
        let fields: Row = rec.iter().map(str::to_string).collect();
        let image = fields[IMAGE_COLUMN].clone();
        if by_image.contains_key(&image) || image.is_empty() {
            other.push(fields);
        } else {
            by_image.insert(image, fields);
        }
    }
    Ok((by_image, other))
}

/// Writes the header and `rows` to `path` through a temporary file and a rename.
fn rewrite(path: &Path, rows: &[Row]) -> Result<()> {
    let tmp = path.with_extension("csv.partial");
    let mut bytes = observations::line_bytes(&HEADER.map(str::to_string));
    for r in rows {
        bytes.extend(observations::line_bytes(r));
    }
    std::fs::write(&tmp, &bytes).map_err(|e| Error::io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
}

/// Labels `chosen` with `classifier` into `opts.out`. Frames already in the output are
/// skipped; the others are answered from the cache or asked, `opts.concurrency` at a
/// time, each answer appended and flushed as it arrives. At the end (and at the start of
/// a resumed run) the CSV is rewritten in frame order, so an interrupted and resumed run
/// ends with the same file as an uninterrupted one. A frame whose image cannot be read is
/// a failure that names it; a refusal or exhausted retries stop the run, keeping every
/// answer so far.
pub fn label_run(
    chosen: &[Chosen],
    classifier: &dyn Classifier,
    opts: &RunOptions,
    on_progress: &(dyn Fn(&Progress) + Sync),
) -> Result<Summary> {
    if let Some(dir) = opts.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    }
    let (mut existing, other) = read_existing(&opts.out)?;
    let mut progress = Progress {
        total: chosen.len(),
        ..Progress::default()
    };
    let count = |p: &mut Progress, label: Label| match label {
        Label::Crowd => p.crowd += 1,
        Label::Free => p.free += 1,
        Label::Unknown => p.unknown += 1,
    };
    // The rows of this run's frames, in frame order; foreign rows after them.
    let mut rows: Vec<Option<Row>> = vec![None; chosen.len()];
    for (i, c) in chosen.iter().enumerate() {
        if let Some(r) = existing.remove(&c.frame.name) {
            count(&mut progress, Label::parse(&r[2]).unwrap_or(Label::Unknown));
            rows[i] = Some(r);
            progress.resumed += 1;
        }
    }
    let mut kept: Vec<Row> = existing.into_values().collect();
    kept.sort();
    kept.extend(other);
    let snapshot = |rows: &[Option<Row>]| -> Vec<Row> {
        rows.iter()
            .flatten()
            .cloned()
            .chain(kept.iter().cloned())
            .collect()
    };
    rewrite(&opts.out, &snapshot(&rows))?;
    progress.done = progress.resumed;
    on_progress(&progress);

    let todo: Vec<usize> = (0..chosen.len()).filter(|&i| rows[i].is_none()).collect();
    let cache = AnswerCache::for_classifier(opts.cache.as_deref(), classifier)?;
    // Written by this thread alone, as answers arrive from the workers.
    let mut out_file = std::fs::OpenOptions::new()
        .append(true)
        .open(&opts.out)
        .map_err(|e| Error::io(&opts.out, e))?;

    let next = AtomicUsize::new(0);
    let stop = AtomicBool::new(false);
    let requests = AtomicUsize::new(0);
    let mut summary = Summary::default();
    enum Done {
        Answer(Answer, bool),
        Failed(String),
        Stop(String),
    }
    let work = |i: usize| -> Done {
        let c = &chosen[i];
        let prepared = if classifier.needs_image() {
            prepare_image(&c.frame.path, opts.max_side, opts.jpeg_quality)
        } else {
            Ok(Vec::new())
        };
        let jpeg = match prepared {
            Ok(j) => j,
            Err(e) => {
                return Done::Failed(format!("{}: frame {}: {e}", c.frame.source, c.frame.name));
            }
        };
        let q = Query {
            name: &c.frame.name,
            t: c.frame.t,
            jpeg: &jpeg,
        };
        match ask(classifier, cache.as_ref(), &q) {
            Err(e) => Done::Stop(e.to_string()),
            Ok(Ok((a, cached))) => {
                requests.fetch_add(a.tries as usize, Ordering::Relaxed);
                Done::Answer(a, cached)
            }
            Ok(Err(ClassifyError::Frame(m))) => {
                Done::Failed(format!("{}: frame {}: {m}", c.frame.source, c.frame.name))
            }
            Ok(Err(e)) => Done::Stop(format!("frame {} ({}): {e}", c.frame.name, c.frame.source)),
        }
    };
    let mut write_error = None;
    std::thread::scope(|s| {
        let (tx, rx) = std::sync::mpsc::channel::<(usize, Done)>();
        for _ in 0..opts.concurrency.clamp(1, 64).min(todo.len().max(1)) {
            let tx = tx.clone();
            let (next, stop, todo, work) = (&next, &stop, &todo, &work);
            s.spawn(move || {
                while !stop.load(Ordering::SeqCst) {
                    let k = next.fetch_add(1, Ordering::SeqCst);
                    let Some(&i) = todo.get(k) else { break };
                    let done = work(i);
                    if matches!(done, Done::Stop(_)) {
                        // Before the next frame is taken, not once the writer hears of it.
                        stop.store(true, Ordering::SeqCst);
                    }
                    if tx.send((i, done)).is_err() {
                        break;
                    }
                }
            });
        }
        drop(tx);
        for (i, done) in rx {
            match done {
                Done::Answer(a, from_cache) => {
                    let r = row(&chosen[i], a.label, &a.raw);
                    let bytes = observations::line_bytes(&r);
                    if let Err(e) = out_file.write_all(&bytes).and_then(|()| out_file.flush()) {
                        write_error = Some(Error::io(&opts.out, e));
                        stop.store(true, Ordering::SeqCst);
                        continue;
                    }
                    rows[i] = Some(r);
                    count(&mut progress, a.label);
                    progress.done += 1;
                    if from_cache {
                        progress.cached += 1;
                    } else {
                        progress.latency += a.latency;
                    }
                }
                Done::Failed(m) => {
                    progress.failed += 1;
                    summary.failures.push(m);
                }
                Done::Stop(m) => {
                    // The worker that met it has already set `stop`.
                    progress.failed += 1;
                    if summary.stopped.is_none() {
                        summary.stopped = Some(m);
                    }
                }
            }
            progress.requests = requests.load(Ordering::Relaxed);
            on_progress(&progress);
        }
    });
    if let Some(e) = write_error {
        return Err(e);
    }
    rewrite(&opts.out, &snapshot(&rows))?;
    summary.progress = progress;
    Ok(summary)
}
