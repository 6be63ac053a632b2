//! A model server for the labelling tests: HTTP/1.1 on 127.0.0.1, speaking OpenAI's
//! `/chat/completions` or Ollama's `/api/chat`, answering by a script (one behaviour per
//! request, in turn; then plain answers), recording every request it receives.

#![allow(dead_code, unreachable_pub)]

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{TcpListener, TcpStream};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// What the server does with one request.
#[derive(Debug, Clone, PartialEq)]
pub enum Reply {
    /// 200 with the label the image's colour stands for (red: crowd, else free), as text.
    Answer,
    /// 200 with this content as the model's text.
    Text(String),
    /// This status and body, with `Retry-After` where given.
    Status(u16, String, Option<String>),
    /// Reads the request and says nothing for this long, then closes.
    Stall(Duration),
    /// 200 whose body is not JSON.
    Malformed,
    /// Headers announcing a body, half the body, then the connection closed.
    CloseMidBody,
    /// 401 whose body echoes the request's Authorization header (the worst a server can do).
    EchoUnauthorized,
    /// Reads the request and never answers (until the test ends).
    Hang,
}

/// One request as received.
#[derive(Debug, Clone)]
pub struct Seen {
    pub path: String,
    pub authorization: Option<String>,
    pub body: serde_json::Value,
    /// What the server replied.
    pub reply: Reply,
}

pub struct Server {
    pub url: String,
    pub seen: Arc<Mutex<Vec<Seen>>>,
    script: Arc<Mutex<std::collections::VecDeque<Reply>>>,
    default: Arc<Mutex<Reply>>,
}

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub enum Wire {
    OpenAi,
    Ollama,
}

/// The image of a request body, decoded.
pub fn image_of(wire: Wire, body: &serde_json::Value) -> image::DynamicImage {
    use base64::Engine as _;
    let b64 = match wire {
        Wire::OpenAi => body["messages"][0]["content"][1]["image_url"]["url"]
            .as_str()
            .and_then(|u| u.strip_prefix("data:image/jpeg;base64,"))
            .expect("a JPEG data URL")
            .to_string(),
        Wire::Ollama => body["messages"][0]["images"][0]
            .as_str()
            .expect("an image")
            .to_string(),
    };
    let bytes = base64::engine::general_purpose::STANDARD
        .decode(b64)
        .expect("base64");
    assert_eq!(
        image::guess_format(&bytes).expect("an image format"),
        image::ImageFormat::Jpeg
    );
    image::load_from_memory(&bytes).expect("a decodable JPEG")
}

/// The label a test image stands for: red crowd, anything else free.
pub fn label_of(img: &image::DynamicImage) -> &'static str {
    let p = img.to_rgb8().get_pixel(img.width() / 2, img.height() / 2).0;
    if p[0] > 128 && p[1] < 128 {
        "crowd"
    } else {
        "free"
    }
}

fn read_request(stream: &mut TcpStream) -> Option<(String, Option<String>, Vec<u8>)> {
    let mut reader = BufReader::new(stream.try_clone().ok()?);
    let mut line = String::new();
    reader.read_line(&mut line).ok()?;
    let path = line.split_whitespace().nth(1)?.to_string();
    let (mut len, mut chunked, mut auth) = (0usize, false, None);
    loop {
        let mut h = String::new();
        if reader.read_line(&mut h).ok()? == 0 {
            return None;
        }
        let h = h.trim_end();
        if h.is_empty() {
            break;
        }
        let (k, v) = h.split_once(':')?;
        let (k, v) = (k.trim().to_ascii_lowercase(), v.trim());
        match k.as_str() {
            "content-length" => len = v.parse().ok()?,
            "transfer-encoding" => chunked = v.eq_ignore_ascii_case("chunked"),
            "authorization" => auth = Some(v.to_string()),
            _ => {}
        }
    }
    let mut body = Vec::new();
    if chunked {
        loop {
            let mut size = String::new();
            reader.read_line(&mut size).ok()?;
            let n = usize::from_str_radix(size.trim(), 16).ok()?;
            let mut chunk = vec![0; n + 2];
            reader.read_exact(&mut chunk).ok()?;
            if n == 0 {
                break;
            }
            body.extend_from_slice(&chunk[..n]);
        }
    } else {
        body.resize(len, 0);
        reader.read_exact(&mut body).ok()?;
    }
    Some((path, auth, body))
}

fn respond(stream: &mut TcpStream, status: u16, extra: &str, body: &str) {
    let reason = match status {
        200 => "OK",
        401 => "Unauthorized",
        429 => "Too Many Requests",
        503 => "Service Unavailable",
        _ => "Status",
    };
    let _ = write!(
        stream,
        "HTTP/1.1 {status} {reason}\r\nContent-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n{extra}\r\n{body}",
        body.len()
    );
    let _ = stream.flush();
}

fn content_body(wire: Wire, text: &str) -> String {
    match wire {
        Wire::OpenAi => serde_json::json!({
            "id": "x", "object": "chat.completion",
            "choices": [{ "index": 0, "message": { "role": "assistant", "content": text }, "finish_reason": "stop" }]
        })
        .to_string(),
        Wire::Ollama => serde_json::json!({
            "model": "m", "message": { "role": "assistant", "content": text }, "done": true
        })
        .to_string(),
    }
}

impl Server {
    /// Starts a server; `script` replies to the first requests in turn, then `Reply::Answer`.
    pub fn start(wire: Wire, script: Vec<Reply>) -> Server {
        let listener = TcpListener::bind("127.0.0.1:0").expect("bind");
        let url = format!("http://{}", listener.local_addr().expect("addr"));
        let seen = Arc::new(Mutex::new(Vec::new()));
        let script = Arc::new(Mutex::new(
            script
                .into_iter()
                .collect::<std::collections::VecDeque<_>>(),
        ));
        let default = Arc::new(Mutex::new(Reply::Answer));
        let (s2, q2, d2) = (seen.clone(), script.clone(), default.clone());
        std::thread::spawn(move || {
            for stream in listener.incoming() {
                let Ok(mut stream) = stream else { continue };
                // The reply is chosen as the connection is accepted, not once its request
                // has been read: a request a killed client sent before a test changes the
                // default keeps the reply it was sent under (on a busy machine its thread
                // can read it after the change, and answer a client that is gone).
                let reply = q2
                    .lock()
                    .unwrap()
                    .pop_front()
                    .unwrap_or_else(|| d2.lock().unwrap().clone());
                let seen = s2.clone();
                std::thread::spawn(move || {
                    let Some((path, auth, body)) = read_request(&mut stream) else {
                        return;
                    };
                    let body: serde_json::Value =
                        serde_json::from_slice(&body).unwrap_or(serde_json::Value::Null);
                    let image_label = || label_of(&image_of(wire, &body)).to_string();
                    seen.lock().unwrap().push(Seen {
                        path,
                        authorization: auth.clone(),
                        body: body.clone(),
                        reply: reply.clone(),
                    });
                    match reply {
                        Reply::Answer => {
                            respond(&mut stream, 200, "", &content_body(wire, &image_label()))
                        }
                        Reply::Text(t) => respond(&mut stream, 200, "", &content_body(wire, &t)),
                        Reply::Status(code, body, after) => {
                            let extra = after
                                .map(|a| format!("Retry-After: {a}\r\n"))
                                .unwrap_or_default();
                            respond(&mut stream, code, &extra, &body)
                        }
                        Reply::Stall(d) => std::thread::sleep(d),
                        Reply::Malformed => {
                            respond(&mut stream, 200, "", "{\"choices\": [ this is not json")
                        }
                        Reply::CloseMidBody => {
                            let body = content_body(wire, &image_label());
                            let _ = write!(
                                stream,
                                "HTTP/1.1 200 OK\r\nContent-Type: application/json\r\nContent-Length: {}\r\n\r\n{}",
                                body.len(),
                                &body[..body.len() / 2]
                            );
                            let _ = stream.flush();
                        }
                        Reply::EchoUnauthorized => {
                            let echo = serde_json::json!({"error": {"message": format!("bad key: {}", auth.unwrap_or_default())}});
                            respond(&mut stream, 401, "", &echo.to_string())
                        }
                        Reply::Hang => std::thread::sleep(Duration::from_secs(3600)),
                    }
                });
            }
        });
        Server {
            url,
            seen,
            script,
            default,
        }
    }

    /// What every request after the script gets from now on.
    pub fn set_default(&self, reply: Reply) {
        *self.default.lock().unwrap() = reply;
    }

    pub fn seen(&self) -> Vec<Seen> {
        self.seen.lock().unwrap().clone()
    }

    /// Images answered with a 200 (by the label-bearing image hash of the request), with
    /// how many times each was.
    pub fn answered_per_image(&self, wire: Wire) -> std::collections::HashMap<Vec<u8>, usize> {
        let mut m = std::collections::HashMap::new();
        for s in self.seen() {
            if matches!(s.reply, Reply::Answer | Reply::Text(_)) {
                let img = image_of(wire, &s.body).to_rgb8().into_raw();
                *m.entry(img).or_insert(0) += 1;
            }
        }
        m
    }
}
