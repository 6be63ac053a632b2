//! The live protocol of `amg live` (and the journal `amg ros` shares): JSON-RPC 2.0
//! requests handled line by line on a [`Session`], the journal, and taking answers so that
//! what is acknowledged is what is held and journalled. No command line here: the fuzz
//! targets (`fuzz/`) and the kept-corpus test include this file as it is.

use amg_engine::formats::observations;
use amg_engine::observation::{Label, Observation};
use amg_engine::session::{self, Rejection, Session};
use amg_engine::{Error, PlanFailure};
use anyhow::{Context, Result};
use serde_json::{Value, json};
use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// JSON-RPC's error codes, and amg's own (outside the reserved −32768 … −32000).
mod code {
    pub(super) const PARSE: i64 = -32700;
    pub(super) const INVALID_REQUEST: i64 = -32600;
    pub(super) const METHOD_NOT_FOUND: i64 = -32601;
    pub(super) const INVALID_PARAMS: i64 = -32602;
    pub(super) const INTERNAL: i64 = -32603;
    pub(super) const ANSWER_OUTSIDE: i64 = 1001;
    pub(super) const ENDPOINT_OUTSIDE: i64 = 1002;
    pub(super) const BLOCKED: i64 = 1003;
    pub(super) const UNREACHABLE: i64 = 1004;
    pub(super) const CANNOT_WRITE: i64 = 1005;
    pub(super) const TIME_JUMP: i64 = 1006;
    pub(super) const CANNOT_HOLD: i64 = 1007;
}

/// A JSON-RPC error object.
#[derive(Debug)]
struct RpcError {
    code: i64,
    message: String,
    data: Option<Value>,
}

impl RpcError {
    fn new(code: i64, message: impl Into<String>) -> Self {
        RpcError {
            code,
            message: message.into(),
            data: None,
        }
    }

    fn params(message: impl Into<String>) -> Self {
        Self::new(code::INVALID_PARAMS, message)
    }

    fn with(mut self, data: Value) -> Self {
        self.data = Some(data);
        self
    }

    fn to_json(&self) -> Value {
        let mut e = json!({ "code": self.code, "message": self.message });
        if let Some(d) = &self.data {
            e["data"] = d.clone();
        }
        e
    }
}

/// An engine error as a JSON-RPC error: planning failures and answers outside the map
/// get amg's codes with the cell, the rest are internal errors.
fn engine_error(e: Error) -> RpcError {
    match &e {
        Error::Plan(f) => {
            let (code, endpoint, cell) = match *f {
                PlanFailure::OutsidePoint { endpoint, .. } => {
                    (code::ENDPOINT_OUTSIDE, Some(endpoint), None)
                }
                PlanFailure::OutsideCell { endpoint, cell, .. } => {
                    (code::ENDPOINT_OUTSIDE, Some(endpoint), Some(cell))
                }
                PlanFailure::Blocked { endpoint, cell } => {
                    (code::BLOCKED, Some(endpoint), Some(cell))
                }
                PlanFailure::Unreachable { goal, .. } => (code::UNREACHABLE, None, Some(goal)),
                _ => (code::INTERNAL, None, None),
            };
            RpcError::new(code, e.to_string()).with(json!({
                "kind": f.kind(),
                "endpoint": endpoint.map(|p| p.to_string()),
                "cell": cell.map(|c| [c.0, c.1]),
            }))
        }
        Error::Answer {
            index,
            rejection: Rejection::Outside { cell, .. },
            ..
        } => RpcError::new(
            code::ANSWER_OUTSIDE,
            format!("answers[{index}]: {}", rejection_text(&e)),
        )
        .with(json!({ "index": index, "cell": [cell.0, cell.1] })),
        Error::Answer {
            index,
            rejection: Rejection::TimeJump { t, newest, limit },
            ..
        } => RpcError::new(
            code::TIME_JUMP,
            format!(
                "answers[{index}]: {}; nothing was accepted (send \"accept_time_jump\": true to take it)",
                rejection_text(&e)
            ),
        )
        .with(json!({ "index": index, "t": t, "newest": newest, "limit": limit })),
        Error::Answer { index, .. } => {
            RpcError::params(format!("answers[{index}]: {}", rejection_text(&e)))
                .with(json!({ "index": index }))
        }
        _ => RpcError::new(code::INTERNAL, e.to_string()),
    }
}

/// The rejection of an [`Error::Answer`], in words.
fn rejection_text(e: &Error) -> String {
    match e {
        Error::Answer { rejection, .. } => rejection.to_string(),
        other => other.to_string(),
    }
}

/// The observations journal: appended and flushed answer by answer.
pub(crate) struct Journal {
    path: PathBuf,
    file: std::fs::File,
}

impl Journal {
    /// Opens the journal at `path` and replays what it holds into `session`'s layer
    /// `layer` ([`replay`]); `who` names the command in the log.
    pub(crate) fn open_and_replay(
        session: &mut Session,
        layer: usize,
        path: &Path,
        who: &str,
    ) -> Result<Journal> {
        let (j, answers) = Journal::open(path, who)?;
        replay(session, layer, answers, path, who)?;
        Ok(j)
    }

    /// Opens `path`, returning the answers it holds. A last line cut short by a killed
    /// session is dropped (its answer was never acknowledged), `who` saying so.
    fn open(path: &Path, who: &str) -> Result<(Journal, Vec<Observation>)> {
        let mut answers = Vec::new();
        match std::fs::read(path) {
            Ok(bytes) if !bytes.is_empty() => {
                let end = bytes.iter().rposition(|b| *b == b'\n').map_or(0, |i| i + 1);
                if end < bytes.len() {
                    say!(
                        "{who}: {}: dropping a partial last line ({} bytes)",
                        path.display(),
                        bytes.len() - end
                    );
                    let f = std::fs::OpenOptions::new()
                        .write(true)
                        .open(path)
                        .with_context(|| format!("opening {}", path.display()))?;
                    f.set_len(end as u64)
                        .with_context(|| format!("truncating {}", path.display()))?;
                }
                if end > 0 {
                    answers = observations::read(path)?;
                }
            }
            Ok(_) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(e).with_context(|| format!("reading {}", path.display())),
        }
        let fresh = std::fs::metadata(path).map_or(true, |m| m.len() == 0);
        let mut file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .with_context(|| format!("opening {}", path.display()))?;
        if fresh {
            file.write_all(&observations::line_bytes(&observations::COLUMNS))
                .with_context(|| format!("writing {}", path.display()))?;
        }
        Ok((
            Journal {
                path: path.to_path_buf(),
                file,
            },
            answers,
        ))
    }

    /// Appends answers, one write and flush each; where a write fails (a full disk), the
    /// file is cut back to what it held before, so that it never keeps part of a call's
    /// answers nor a partial line for the next append to run into.
    fn append(&mut self, answers: &[Observation]) -> std::io::Result<()> {
        let before = self.file.metadata()?.len();
        let written = (|| {
            for a in answers {
                self.file
                    .write_all(&observations::line_bytes(&observations::record(a)))?;
                self.file.flush()?;
            }
            Ok(())
        })();
        if written.is_err() {
            // Best effort: a cut that fails too leaves the error below to say so.
            let _ = self.file.set_len(before);
        }
        written
    }
}

/// Why answers were not taken: the session refused them or could not hold them, or the
/// journal (its path) could not be written.
pub(crate) enum NotTaken {
    Session(Error),
    Journal(PathBuf, std::io::Error),
}

/// Takes answers as `amg live` and `amg ros` do: held by the session (the layer brought up
/// to date with them, [`Session::admit`]) before they are journalled, and taken out again
/// where the journal cannot be written, so that what is held is what a restart replays and
/// nothing is acknowledged that either could not keep.
pub(crate) fn take(
    session: &mut Session,
    layer: usize,
    journal: Option<&mut Journal>,
    answers: Vec<Observation>,
) -> Result<session::Observed, NotTaken> {
    let n = answers.len();
    let copy = journal.is_some().then(|| answers.clone());
    let done = session.admit(layer, answers).map_err(NotTaken::Session)?;
    if let (Some(j), Some(copy)) = (journal, copy)
        && let Err(e) = j.append(&copy)
    {
        session
            .withdraw_newest(layer, n)
            .map_err(NotTaken::Session)?;
        return Err(NotTaken::Journal(j.path.clone(), e));
    }
    Ok(done)
}

/// The sum of `f` over the layers an update recomputed (its stages' milliseconds).
fn recomputed_ms(report: &session::UpdateReport, f: impl Fn(&session::LayerReport) -> f64) -> f64 {
    report.layers.iter().filter(|l| l.recomputed).map(f).sum()
}

/// The live session: the engine's session and its one crowd layer, and the journal.
pub(crate) struct Live {
    session: Session,
    layer: usize,
    journal: Option<Journal>,
}

fn param<'a>(params: &'a Value, name: &str) -> Result<&'a Value, RpcError> {
    params
        .get(name)
        .ok_or_else(|| RpcError::params(format!("missing param `{name}`")))
}

fn finite(v: &Value, what: &str) -> Result<f64, RpcError> {
    v.as_f64()
        .filter(|x| x.is_finite())
        .ok_or_else(|| RpcError::params(format!("{what} must be a finite number, got {v}")))
}

fn point(v: &Value, what: &str) -> Result<[f64; 2], RpcError> {
    match v.as_array().map(Vec::as_slice) {
        Some([x, y]) => Ok([finite(x, what)?, finite(y, what)?]),
        _ => Err(RpcError::params(format!(
            "{what} must be [x, y] in metres, got {v}"
        ))),
    }
}

fn optional_time(params: &Value, what: &str) -> Result<Option<f64>, RpcError> {
    match params.get("t") {
        None | Some(Value::Null) => Ok(None),
        Some(t) => finite(t, what).map(Some),
    }
}

/// A cell centre in metres to the micrometre: the shortest decimal that names it rather
/// than the float noise of `(c + ½)·res + origin` (`3.05`, not `3.0500000000000003`), which
/// halves a route's bytes on the wire and its parse in the client.
fn micrometres(p: [f64; 2]) -> [f64; 2] {
    p.map(|v| (v * 1e6).round() / 1e6)
}

/// One answer of an `observe`.
fn answer(i: usize, v: &Value) -> Result<Observation, RpcError> {
    if !v.is_object() {
        return Err(RpcError::params(format!(
            "answers[{i}] must be an object {{\"x\", \"y\", \"label\", \"t\"}}, got {v}"
        )));
    }
    let field = |name: &str| {
        v.get(name)
            .ok_or_else(|| RpcError::params(format!("answers[{i}] has no `{name}`")))
    };
    let x = finite(field("x")?, &format!("answers[{i}].x"))?;
    let y = finite(field("y")?, &format!("answers[{i}].y"))?;
    let label_value = field("label")?;
    let label = match label_value {
        Value::String(s) => Label::parse(s),
        Value::Number(n) => n.as_f64().and_then(|x| Label::parse(&x.to_string())),
        _ => None,
    }
    .ok_or_else(|| {
        RpcError::params(format!(
            "answers[{i}].label is {label_value}, not crowd, free, 1, 0 or unknown"
        ))
    })?;
    let t = optional_time(v, &format!("answers[{i}].t"))?;
    Ok(Observation::labelled(x, y, label, t))
}

impl Live {
    /// The protocol on `session`'s crowd layer `layer`, answers journalled to `journal`.
    pub(crate) fn new(session: Session, layer: usize, journal: Option<Journal>) -> Live {
        Live {
            session,
            layer,
            journal,
        }
    }

    /// The session behind the protocol.
    #[allow(
        dead_code,
        reason = "the fuzz targets and the kept-corpus test check what the session holds"
    )]
    pub(crate) fn session(&self) -> &Session {
        &self.session
    }

    /// Answers requests read from `input`, a line each, on `output` until the end of
    /// input: a line too long or not UTF-8 is answered with an error, a blank one skipped.
    /// Only a failure to read `input` or to write `output` ends it with an error.
    pub(crate) fn serve(
        &mut self,
        input: &mut impl BufRead,
        output: &mut impl Write,
    ) -> Result<()> {
        let mut buf = Vec::new();
        loop {
            buf.clear();
            let Some(whole) = read_request_line(input, &mut buf, MAX_LINE_BYTES)? else {
                return Ok(());
            };
            let response = if !whole {
                Some(failure(
                    &Value::Null,
                    &RpcError::new(
                        code::INVALID_REQUEST,
                        format!(
                            "a request line longer than {} MiB: not read (send fewer answers a request)",
                            MAX_LINE_BYTES >> 20
                        ),
                    ),
                ))
            } else {
                match std::str::from_utf8(&buf) {
                    Ok(line) if line.trim().is_empty() => continue,
                    Ok(line) => self.handle_line(line),
                    Err(e) => Some(failure(
                        &Value::Null,
                        &RpcError::new(code::PARSE, format!("not UTF-8: {e}")),
                    )),
                }
            };
            if let Some(r) = response {
                let mut text = serde_json::to_string(&r)?;
                text.push('\n');
                output
                    .write_all(text.as_bytes())
                    .context("writing stdout")?;
                output.flush().context("writing stdout")?;
            }
        }
    }

    fn call(&mut self, method: &str, params: &Value) -> Result<Value, RpcError> {
        match method {
            "observe" => self.observe(params),
            "plan" => self.plan(params),
            "save" => self.save(params),
            "status" => Ok(self.status()),
            _ => Err(RpcError::new(
                code::METHOD_NOT_FOUND,
                format!("unknown method `{method}`: observe, plan, save or status"),
            )),
        }
    }

    fn observe(&mut self, params: &Value) -> Result<Value, RpcError> {
        let t0 = Instant::now();
        let list = param(params, "answers")?
            .as_array()
            .ok_or_else(|| RpcError::params("`answers` must be an array"))?;
        let answers: Vec<Observation> = list
            .iter()
            .enumerate()
            .map(|(i, v)| answer(i, v))
            .collect::<Result<_, _>>()?;
        let jump = match params.get("accept_time_jump") {
            None | Some(Value::Bool(false)) => false,
            Some(Value::Bool(true)) => true,
            Some(v) => {
                return Err(RpcError::params(format!(
                    "`accept_time_jump` must be true or false, got {v}"
                )));
            }
        };
        let limit = self.session.time_jump_limit();
        if jump {
            self.session
                .set_time_jump_limit(None)
                .map_err(engine_error)?;
        }
        let done = take(
            &mut self.session,
            self.layer,
            self.journal.as_mut(),
            answers,
        );
        if jump {
            self.session
                .set_time_jump_limit(limit)
                .map_err(engine_error)?;
        }
        let done = done.map_err(|e| match e {
            NotTaken::Session(e @ Error::Answer { .. }) => engine_error(e),
            NotTaken::Session(other) => RpcError::new(
                code::CANNOT_HOLD,
                format!("the session cannot hold these answers, none was accepted: {other}"),
            ),
            NotTaken::Journal(path, e) => {
                say!("amg live: {}: {e}", path.display());
                RpcError::new(
                    code::CANNOT_WRITE,
                    format!(
                        "the journal cannot be written, none of the answers was accepted: {}: {e}",
                        path.display()
                    ),
                )
            }
        })?;
        let report = self.session.last_report();
        Ok(json!({
            "accepted": done.accepted,
            "answers": done.held,
            "ms": t0.elapsed().as_secs_f64() * 1e3,
            // The layer's update with them (the plan's `ms` has what is left).
            "stages": {
                "fit": recomputed_ms(report, |l| l.fit_ms),
                "predict": recomputed_ms(report, |l| l.predict_ms),
            },
        }))
    }

    fn plan(&mut self, params: &Value) -> Result<Value, RpcError> {
        let t0 = Instant::now();
        let start = point(param(params, "start")?, "start")?;
        let goal = point(param(params, "goal")?, "goal")?;
        let t = optional_time(params, "t")?;
        // `t` is finite here: the session refuses it only beyond its time-jump limit.
        self.session.set_time(t).map_err(|e| match e {
            Error::InvalidArgument(m) => RpcError::new(code::TIME_JUMP, m),
            e => engine_error(e),
        })?;
        let report = self.session.update(None).map_err(engine_error)?.clone();
        let t1 = Instant::now();
        let route = self.session.plan(start, goal).map_err(engine_error)?;
        let plan_ms = t1.elapsed().as_secs_f64() * 1e3;
        let spec = *self.session.spec();
        Ok(json!({
            "route": route.cells.iter().map(|&(r, c)| micrometres(spec.cell_center(r, c))).collect::<Vec<_>>(),
            "cost": route.cost,
            "units": route.units,
            "length": route.length,
            "t": self.session.at(),
            "work": route.work,
            "ms": {
                "fit": recomputed_ms(&report, |l| l.fit_ms),
                "predict": recomputed_ms(&report, |l| l.predict_ms),
                "fuse": report.fuse_ms,
                "plan": plan_ms,
                "total": t0.elapsed().as_secs_f64() * 1e3,
            },
        }))
    }

    fn save(&mut self, params: &Value) -> Result<Value, RpcError> {
        let prefix = param(params, "prefix")?
            .as_str()
            .filter(|s| !s.is_empty())
            .ok_or_else(|| RpcError::params("`prefix` must be a non-empty string"))?;
        match self.session.save(self.layer, prefix) {
            Ok(files) => Ok(json!({ "files": files })),
            Err(e @ (Error::Io { .. } | Error::Format { .. })) => {
                Err(RpcError::new(code::CANNOT_WRITE, e.to_string()))
            }
            Err(e) => Err(engine_error(e)),
        }
    }

    fn status(&self) -> Value {
        let mut status = json!(self.session.status(self.layer));
        status["journal"] = json!(self.journal.as_ref().map(|j| j.path.clone()));
        status
    }

    /// The response to one request object, or `None` for a notification.
    fn handle(&mut self, request: &Value) -> Option<Value> {
        let Some(obj) = request.as_object() else {
            return Some(failure(
                &Value::Null,
                &RpcError::new(code::INVALID_REQUEST, "a request must be a JSON object"),
            ));
        };
        let id = obj.get("id");
        let id_ok = matches!(
            id,
            None | Some(Value::Null | Value::String(_) | Value::Number(_))
        );
        let invalid = |m: &str| {
            Some(failure(
                if id_ok {
                    id.unwrap_or(&Value::Null)
                } else {
                    &Value::Null
                },
                &RpcError::new(code::INVALID_REQUEST, m),
            ))
        };
        if !id_ok {
            return invalid("`id` must be a string, a number or null");
        }
        if obj.get("jsonrpc").and_then(Value::as_str) != Some("2.0") {
            return invalid("`jsonrpc` must be \"2.0\"");
        }
        let Some(method) = obj.get("method").and_then(Value::as_str) else {
            return invalid("`method` must be a string");
        };
        let empty = json!({});
        let params = match obj.get("params") {
            None => &empty,
            Some(p @ Value::Object(_)) => p,
            Some(_) => {
                let e = RpcError::params("`params` must be an object");
                return id.map(|id| failure(id, &e));
            }
        };
        let result = self.call(method, params);
        let id = id?;
        Some(match result {
            Ok(r) => json!({ "jsonrpc": "2.0", "id": id, "result": r }),
            Err(e) => failure(id, &e),
        })
    }

    /// The response to one line: a request, a batch (an array), or something that is
    /// not JSON; `None` when nothing is to be answered.
    pub(crate) fn handle_line(&mut self, line: &str) -> Option<Value> {
        let v: Value = match serde_json::from_str(line) {
            Ok(v) => v,
            Err(e) => {
                return Some(failure(
                    &Value::Null,
                    &RpcError::new(code::PARSE, format!("not JSON: {e}")),
                ));
            }
        };
        match v {
            Value::Array(items) if items.is_empty() => Some(failure(
                &Value::Null,
                &RpcError::new(code::INVALID_REQUEST, "an empty batch"),
            )),
            Value::Array(items) => {
                let out: Vec<Value> = items.iter().filter_map(|r| self.handle(r)).collect();
                (!out.is_empty()).then_some(Value::Array(out))
            }
            other => self.handle(&other),
        }
    }
}

fn failure(id: &Value, e: &RpcError) -> Value {
    json!({ "jsonrpc": "2.0", "id": id, "error": e.to_json() })
}

/// Replays a journal into a new session, starting with what it can hold: an answer that
/// cannot enter this session (outside this map, no time under a time kernel) is left out,
/// its line named; where the session cannot hold them all (memory), it keeps the newest
/// half, then a quarter, …, naming the lines left out. Each way ends: never a loop.
fn replay(
    session: &mut Session,
    layer: usize,
    answers: Vec<Observation>,
    path: &Path,
    who: &str,
) -> Result<()> {
    let total = answers.len();
    let mut good = Vec::with_capacity(total);
    for a in answers {
        match session.check_answer(layer, &a)? {
            None => good.push(a),
            Some(r) => say!(
                "{who}: {}:{}: the journal's answer cannot enter this session ({r}): left out",
                path.display(),
                a.line
            ),
        }
    }
    let mut from = 0;
    loop {
        let part = good[from..].to_vec();
        let n = part.len();
        match session.admit(layer, part) {
            Ok(_) => {
                say!(
                    "{who}: replayed {n} of the {total} answers in {}",
                    path.display()
                );
                return Ok(());
            }
            Err(e) if n > 0 => {
                let keep = n / 2;
                let cut = good.len() - keep;
                say!(
                    "{who}: {}: the session cannot hold the journal's {n} answers from line {} ({e}); starting from line {} instead",
                    path.display(),
                    good[from].line,
                    good.get(cut)
                        .map_or_else(|| "(none)".to_string(), |a| a.line.to_string())
                );
                from = cut;
            }
            Err(e) => return Err(e.into()),
        }
    }
}

/// The longest request line read: 64 MiB, about a million answers in one `observe`. A
/// longer one is skipped to its end, never held.
const MAX_LINE_BYTES: usize = 64 << 20;

/// Reads one line into `buf` (its newline included), up to `limit` bytes: `None` at the end
/// of input, `Some(false)` where the line was longer (the rest of it read and dropped, so
/// that the next request starts on a line of its own), `Some(true)` otherwise.
fn read_request_line(
    input: &mut impl BufRead,
    buf: &mut Vec<u8>,
    limit: usize,
) -> Result<Option<bool>> {
    let n = std::io::Read::take(&mut *input, limit as u64)
        .read_until(b'\n', buf)
        .context("reading stdin")?;
    if n == 0 {
        return Ok(None);
    }
    if buf.last() == Some(&b'\n') || n < limit {
        return Ok(Some(true));
    }
    // Too long: the rest of the line goes, a buffer at a time.
    loop {
        let chunk = input.fill_buf().context("reading stdin")?;
        if chunk.is_empty() {
            break;
        }
        match chunk.iter().position(|&b| b == b'\n') {
            Some(i) => {
                input.consume(i + 1);
                break;
            }
            None => {
                let len = chunk.len();
                input.consume(len);
            }
        }
    }
    buf.clear();
    Ok(Some(false))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Lines within the limit come whole; a longer one is dropped to its end and the next
    /// line read as it was sent; the end of input ends.
    #[test]
    fn a_request_line_is_read_up_to_its_limit() {
        let text = format!("{{\"a\":1}}\n{}\n{{\"b\":2}}\nlast", "x".repeat(100));
        let mut input = std::io::BufReader::with_capacity(7, text.as_bytes());
        let mut buf = Vec::new();
        let mut got = Vec::new();
        while let Some(whole) = read_request_line(&mut input, &mut buf, 16).unwrap() {
            got.push((whole, String::from_utf8(buf.clone()).unwrap()));
            buf.clear();
        }
        assert_eq!(
            got,
            vec![
                (true, "{\"a\":1}\n".to_string()),
                (false, String::new()),
                (true, "{\"b\":2}\n".to_string()),
                (true, "last".to_string()),
            ]
        );
    }
}
