//! The paper's loop, live: camera images and the robot's poses as they arrive, a frame
//! asked every `spacing` metres of travel, its answer placed `look_ahead` metres ahead of
//! the pose at the image's time, through the same classifier, prompt, retries and answer
//! cache as a labelling run ([`super::run`]). Requests go out on worker threads, so the
//! caller (a ROS 2 node's loop) never waits on the model.
//!
//! An image is placed at the pose interpolated at its stamp, so it waits for the first
//! pose after it. A frame chosen whose image does not decode is logged and the next image
//! is taken in its place. A model that fails every retry (down, overloaded) holds its
//! frame and asks again after [`CameraOptions::retry_pause`], for as long as the loop
//! lives: no chosen frame is lost to an outage. A refusal that a retry does not mend
//! (a bad key, a bad request) drops the frame, saying why.

use super::run::{AnswerCache, ask, encode_jpeg};
use super::trajectory::Pose;
use super::vlm::{Classifier, ClassifyError, Query};
use amg_engine::Result;
use amg_engine::observation::Observation;
use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, Sender};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// How the loop chooses frames and asks.
#[derive(Debug, Clone)]
pub struct CameraOptions {
    /// Metres of travel between asked frames (the paper: 3).
    pub spacing: f64,
    /// Metres ahead of the robot, along its heading, where an answer is placed.
    pub look_ahead: f64,
    /// An image that is not JPEG (a PNG, say) is decoded, resized to at most this many
    /// pixels on its longer side and JPEG-encoded; a JPEG goes to the model as it came.
    pub max_side: u32,
    /// JPEG quality of such a re-encoding, 1–100.
    pub jpeg_quality: u8,
    /// Requests in flight at once.
    pub concurrency: usize,
    /// The answer cache (JSON lines, shared with `amg label`), or `None`.
    pub cache: Option<PathBuf>,
    /// The wait before a frame whose every retry failed is asked again.
    pub retry_pause: Duration,
    /// Seconds of poses kept, for images stamped before the newest pose.
    pub pose_window: f64,
    /// Images held waiting for a pose after them (the oldest goes first).
    pub max_held: usize,
}

impl Default for CameraOptions {
    fn default() -> Self {
        CameraOptions {
            spacing: 3.0,
            look_ahead: super::DEFAULT_LOOK_AHEAD,
            max_side: 512,
            jpeg_quality: 85,
            concurrency: 1,
            cache: None,
            retry_pause: Duration::from_secs(60),
            pose_window: 30.0,
            max_held: 64,
        }
    }
}

/// A camera image as it arrived.
#[derive(Debug, Clone)]
pub struct Image {
    /// Its stamp, seconds.
    pub t: f64,
    /// The compressed bytes (JPEG, PNG, … as the `format` of a ROS CompressedImage says;
    /// the bytes themselves decide).
    pub data: Vec<u8>,
}

/// What the loop has to say.
#[derive(Debug, Clone, PartialEq)]
pub enum CameraEvent {
    /// An answer, placed and stamped, for the session (an `unknown` one is held there,
    /// never fitted).
    Answer {
        /// The answer: position, label, time (the image's stamp), heading, image name, the
        /// model's raw text.
        observation: Observation,
        /// Times the frame was asked, each with the classifier's own retries (more than 1
        /// after an outage; 0 from the cache).
        tries: u32,
        /// From the first request to the answer, retries and holds included.
        latency: Duration,
        /// Whether the answer cache gave it.
        cached: bool,
    },
    /// Something to log: a pose or image that was dropped and why, a model that is down
    /// (the frame held), a refusal (the frame dropped).
    Notice(String),
}

/// One chosen frame on its way to the model.
struct Job {
    name: String,
    t: f64,
    pose: Pose,
    at: [f64; 2],
    jpeg: Vec<u8>,
}

/// The loop: feed it poses and images, poll it for answers.
pub struct CameraLoop {
    opts: CameraOptions,
    /// Recent poses with the distance travelled up to each, times strictly rising.
    poses: VecDeque<(Pose, f64)>,
    /// Images stamped after the newest pose.
    held: VecDeque<Image>,
    /// Distance travelled at the last frame asked.
    last_asked: Option<f64>,
    notices: Vec<String>,
    jobs: Option<Sender<Job>>,
    events: Receiver<CameraEvent>,
    stop: Arc<AtomicBool>,
    asked: usize,
    /// Whether "no pose yet" was said, and the pose frames already complained of.
    said_no_pose: bool,
    said_late_pose: bool,
}

/// The pose at `t` between `a` and `b` (`a.t ≤ t ≤ b.t`), with the distance travelled.
fn between(a: (Pose, f64), b: (Pose, f64), t: f64) -> (Pose, f64) {
    let ((pa, da), (pb, db)) = (a, b);
    let s = if pb.t > pa.t {
        (t - pa.t) / (pb.t - pa.t)
    } else {
        0.0
    };
    let pose = super::trajectory::interpolate(&pa, &pb, s, t);
    (pose, da + s * (db - da))
}

impl CameraLoop {
    /// A loop asking `classifier`, `opts.concurrency` requests at a time.
    pub fn new(classifier: Arc<dyn Classifier>, opts: CameraOptions) -> Result<Self> {
        super::trajectory::check_spacing(opts.spacing, opts.look_ahead)?;
        let cache = AnswerCache::for_classifier(opts.cache.as_deref(), &*classifier)?.map(Arc::new);
        let (job_tx, job_rx) = std::sync::mpsc::channel::<Job>();
        let (event_tx, events) = std::sync::mpsc::channel();
        let job_rx = Arc::new(Mutex::new(job_rx));
        let stop = Arc::new(AtomicBool::new(false));
        for _ in 0..opts.concurrency.clamp(1, 64) {
            let (classifier, cache, jobs, events, stop) = (
                classifier.clone(),
                cache.clone(),
                job_rx.clone(),
                event_tx.clone(),
                stop.clone(),
            );
            let pause = opts.retry_pause;
            std::thread::spawn(move || {
                worker(&*classifier, cache.as_deref(), &jobs, &events, &stop, pause)
            });
        }
        Ok(CameraLoop {
            opts,
            poses: VecDeque::new(),
            held: VecDeque::new(),
            last_asked: None,
            notices: Vec::new(),
            jobs: Some(job_tx),
            events,
            stop,
            asked: 0,
            said_no_pose: false,
            said_late_pose: false,
        })
    }

    /// Frames sent to the model so far.
    pub fn asked(&self) -> usize {
        self.asked
    }

    /// A pose of the robot in the map frame. One not finite is dropped, saying so; one no
    /// newer than the newest is dropped quietly after the first (a repeated stamp).
    pub fn pose(&mut self, p: Pose) {
        if !(p.t.is_finite() && p.x.is_finite() && p.y.is_finite() && p.yaw.is_finite()) {
            self.notices.push(format!(
                "a pose dropped: not finite (t {}, x {}, y {}, yaw {})",
                p.t, p.x, p.y, p.yaw
            ));
            return;
        }
        let travelled = match self.poses.back() {
            Some((last, _)) if p.t <= last.t => {
                if !self.said_late_pose {
                    self.said_late_pose = true;
                    self.notices.push(format!(
                        "a pose stamped {} dropped: no newer than the last, {} (said once)",
                        p.t, last.t
                    ));
                }
                return;
            }
            Some((last, d)) => d + (p.x - last.x).hypot(p.y - last.y),
            None => 0.0,
        };
        self.poses.push_back((p, travelled));
        while self
            .poses
            .front()
            .is_some_and(|(q, _)| q.t < p.t - self.opts.pose_window)
            && self.poses.len() > 2
        {
            self.poses.pop_front();
        }
        // Held images the new pose now covers, in their order.
        while self.held.front().is_some_and(|i| i.t <= p.t) {
            if let Some(img) = self.held.pop_front() {
                self.consider(img);
            }
        }
    }

    /// A camera image. Asked if it is the first at least `spacing` metres of travel past
    /// the last one asked (the first image of all is asked); else dropped.
    pub fn image(&mut self, img: Image) {
        if !img.t.is_finite() {
            self.notices.push(format!(
                "an image dropped: its stamp {} is not finite",
                img.t
            ));
            return;
        }
        match self.poses.back() {
            Some((last, _)) if img.t <= last.t => self.consider(img),
            newest => {
                if newest.is_none() && !self.said_no_pose {
                    self.said_no_pose = true;
                    self.notices.push(
                        "images arrive and no pose yet: they wait for one (said once)".into(),
                    );
                }
                if self.held.len() >= self.opts.max_held.max(1) {
                    self.held.pop_front();
                }
                self.held.push_back(img);
            }
        }
    }

    /// The pose at `t`, interpolated, and the distance travelled by then; `None` before the
    /// poses kept.
    fn pose_at(&self, t: f64) -> Option<(Pose, f64)> {
        let i = self.poses.partition_point(|(p, _)| p.t < t);
        let b = *self.poses.get(i)?;
        if b.0.t == t {
            Some(b)
        } else if i == 0 {
            None
        } else {
            Some(between(self.poses[i - 1], b, t))
        }
    }

    fn consider(&mut self, img: Image) {
        let Some((pose, travelled)) = self.pose_at(img.t) else {
            self.notices.push(format!(
                "an image stamped {} dropped: older than the poses kept (from {})",
                img.t,
                self.poses.front().map_or(f64::NAN, |(p, _)| p.t)
            ));
            return;
        };
        if self
            .last_asked
            .is_some_and(|d| travelled < d + self.opts.spacing)
        {
            return;
        }
        let jpeg = match self.for_the_model(&img.data) {
            Ok(j) => j,
            Err(why) => {
                let why = why.trim();
                self.notices.push(format!(
                    "the image stamped {:.3} ({} bytes) does not decode ({why}): the next image is asked instead",
                    img.t,
                    img.data.len()
                ));
                return;
            }
        };
        self.last_asked = Some(travelled);
        let job = Job {
            name: format!("camera@{:.3}", img.t),
            t: img.t,
            pose,
            at: pose.ahead(self.opts.look_ahead),
            jpeg,
        };
        if let Some(tx) = &self.jobs
            && tx.send(job).is_ok()
        {
            self.asked += 1;
        }
    }

    /// The bytes the model gets: a JPEG that decodes goes as it is; another image that
    /// decodes is resized and JPEG-encoded; one that does not decode is refused.
    fn for_the_model(&self, data: &[u8]) -> std::result::Result<Vec<u8>, String> {
        let format = image::guess_format(data).map_err(|e| e.to_string())?;
        let img = image::load_from_memory_with_format(data, format).map_err(|e| e.to_string())?;
        if format == image::ImageFormat::Jpeg {
            Ok(data.to_vec())
        } else {
            encode_jpeg(img, self.opts.max_side, self.opts.jpeg_quality).map_err(|e| e.to_string())
        }
    }

    /// What happened since the last poll: answers, and notices to log.
    pub fn poll(&mut self) -> Vec<CameraEvent> {
        let mut out: Vec<CameraEvent> = self.notices.drain(..).map(CameraEvent::Notice).collect();
        out.extend(self.events.try_iter());
        out
    }
}

impl Drop for CameraLoop {
    /// Tells the workers to stop: a request in flight is abandoned with the loop.
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        self.jobs = None;
    }
}

/// Sleeps `d` in steps, returning early (false) when `stop` is set.
fn pause(d: Duration, stop: &AtomicBool) -> bool {
    let step = Duration::from_millis(50);
    let mut left = d;
    while !left.is_zero() {
        if stop.load(Ordering::SeqCst) {
            return false;
        }
        let s = left.min(step);
        std::thread::sleep(s);
        left -= s;
    }
    !stop.load(Ordering::SeqCst)
}

fn worker(
    classifier: &dyn Classifier,
    cache: Option<&AnswerCache>,
    jobs: &Mutex<Receiver<Job>>,
    events: &Sender<CameraEvent>,
    stop: &AtomicBool,
    retry_pause: Duration,
) {
    loop {
        let job = {
            let Ok(rx) = jobs.lock() else { return };
            match rx.recv() {
                Ok(j) => j,
                Err(_) => return,
            }
        };
        let q = Query {
            name: &job.name,
            t: job.t,
            jpeg: &job.jpeg,
        };
        // The answer's latency and its count of asks span every round, holds included.
        let (start, mut tries) = (std::time::Instant::now(), 0);
        let event = loop {
            if stop.load(Ordering::SeqCst) {
                return;
            }
            match ask(classifier, cache, &q) {
                Ok(Ok((a, cached))) => {
                    tries += u32::from(!cached);
                    let observation = Observation {
                        yaw: Some(job.pose.yaw),
                        image: Some(job.name.clone()),
                        raw: Some(a.raw.clone()),
                        ..Observation::labelled(job.at[0], job.at[1], a.label, Some(job.t))
                    };
                    break CameraEvent::Answer {
                        observation,
                        tries,
                        latency: if cached {
                            Duration::ZERO
                        } else {
                            start.elapsed()
                        },
                        cached,
                    };
                }
                Ok(Err(ClassifyError::Down(why))) => {
                    tries += 1;
                    let note = format!(
                        "the model is down ({why}): the frame {} is held and asked again in {:.1} s",
                        job.name,
                        retry_pause.as_secs_f64()
                    );
                    if events.send(CameraEvent::Notice(note)).is_err() || !pause(retry_pause, stop)
                    {
                        return;
                    }
                }
                Ok(Err(e)) => {
                    break CameraEvent::Notice(format!(
                        "the frame {} has no answer, dropped: {e}",
                        job.name
                    ));
                }
                Err(e) => {
                    break CameraEvent::Notice(format!(
                        "the answer cache: {e} (the frame {})",
                        job.name
                    ));
                }
            }
        };
        if events.send(event).is_err() {
            return;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vlm::Answer;
    use amg_engine::observation::Label;

    /// Answers `crowd` for a red centre pixel, else `free`; fails the first `down`
    /// requests as a model that is down would, after its retries; refuses a green image
    /// as a server refuses a request it will never take.
    struct Colour {
        down: Mutex<usize>,
        seen: Mutex<Vec<(String, Vec<u8>)>>,
    }

    impl Classifier for Colour {
        fn classify(&self, q: &Query<'_>) -> std::result::Result<Answer, ClassifyError> {
            self.seen
                .lock()
                .unwrap()
                .push((q.name.to_string(), q.jpeg.to_vec()));
            let mut down = self.down.lock().unwrap();
            if *down > 0 {
                *down -= 1;
                return Err(ClassifyError::Down("connection refused".into()));
            }
            let img = image::load_from_memory(q.jpeg).unwrap().to_rgb8();
            let p = img.get_pixel(img.width() / 2, img.height() / 2).0;
            if p[1] > 128 && p[0] < 128 {
                return Err(ClassifyError::Stop("400: the image is too green".into()));
            }
            let label = if p[0] > 128 && p[1] < 128 {
                Label::Crowd
            } else {
                Label::Free
            };
            Ok(Answer {
                label,
                raw: label.as_str().into(),
                latency: Duration::from_millis(1),
                tries: 1,
            })
        }
        fn cache_identity(&self) -> Option<String> {
            Some("colour".into())
        }
    }

    /// A picture of one colour, but for a corner pixel that tells frame `k` apart.
    fn picture(rgb: [u8; 3], png: bool, k: u8) -> Vec<u8> {
        let mut img = image::RgbImage::from_pixel(32, 24, image::Rgb(rgb));
        img.put_pixel(0, 0, image::Rgb([k, k, k]));
        let mut out = std::io::Cursor::new(Vec::new());
        let f = if png {
            image::ImageFormat::Png
        } else {
            image::ImageFormat::Jpeg
        };
        image::DynamicImage::ImageRgb8(img)
            .write_to(&mut out, f)
            .unwrap();
        out.into_inner()
    }

    fn wait_answers(l: &mut CameraLoop, n: usize) -> (Vec<Observation>, Vec<String>) {
        let (mut obs, mut notes) = (Vec::new(), Vec::new());
        for _ in 0..400 {
            for e in l.poll() {
                match e {
                    CameraEvent::Answer { observation, .. } => obs.push(observation),
                    CameraEvent::Notice(m) => notes.push(m),
                }
            }
            if obs.len() >= n {
                break;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        obs.sort_by(|a, b| a.t.partial_cmp(&b.t).unwrap());
        (obs, notes)
    }

    #[test]
    fn frames_every_spacing_placed_ahead_as_a_labelling_run_places_them() {
        let c = Arc::new(Colour {
            down: Mutex::new(2),
            seen: Mutex::new(Vec::new()),
        });
        let dir = std::env::temp_dir().join(format!("amg-camera-{}", std::process::id()));
        let opts = CameraOptions {
            cache: Some(dir.join("answers.jsonl")),
            retry_pause: Duration::from_millis(10),
            ..CameraOptions::default()
        };
        let mut l = CameraLoop::new(c.clone(), opts.clone()).unwrap();
        // East at 1 m/s along y = 2, poses every 0.5 s; images every 0.25 s, red while
        // x is in [4, 7), one that does not decode at t = 6 (a frame that would be asked).
        let red = |k: usize| picture([220, 20, 20], false, k as u8);
        let blue = |k: usize| picture([20, 20, 220], true, k as u8);
        let mut want = Vec::new();
        for k in 0..=48 {
            let t = 100.0 + k as f64 * 0.25;
            let x = t - 100.0;
            // Each image before its poses: it waits for the pose after it.
            let data = if k == 24 {
                b"\xff\xd8 not a jpeg".to_vec()
            } else if (4.0..7.0).contains(&x) {
                red(k)
            } else {
                blue(k)
            };
            l.image(Image { t, data });
            if k % 2 == 0 {
                l.pose(Pose {
                    t,
                    x,
                    y: 2.0,
                    yaw: 0.0,
                });
            }
        }
        // Asked at x = 0, 3, 6 → 6.25 (the bad image's place), 9.25: four frames.
        for x in [0.0, 3.0, 6.25, 9.25] {
            want.push((x + 2.5, (4.0..7.0).contains(&x)));
        }
        let (obs, notes) = wait_answers(&mut l, 4);
        assert_eq!(obs.len(), 4, "{notes:?}");
        for (o, (x, crowd)) in obs.iter().zip(&want) {
            assert!((o.x - x).abs() < 1e-9 && (o.y - 2.0).abs() < 1e-9, "{o:?}");
            assert_eq!(o.label, if *crowd { Label::Crowd } else { Label::Free });
            assert!((o.t.unwrap() - (100.0 + x - 2.5)).abs() < 1e-9);
            assert_eq!(o.yaw, Some(0.0));
        }
        assert!(
            notes.iter().any(|n| n.contains("does not decode")),
            "{notes:?}"
        );
        assert_eq!(
            notes.iter().filter(|n| n.contains("is down")).count(),
            2,
            "{notes:?}"
        );
        // The JPEG went as it came; the PNG was encoded to JPEG.
        let seen = c.seen.lock().unwrap().clone();
        assert_eq!(seen.len(), 4 + 2);
        assert!(
            seen.iter()
                .all(|(_, j)| image::guess_format(j).unwrap() == image::ImageFormat::Jpeg)
        );
        assert!(seen.iter().any(|(_, j)| *j == red(25)));
        drop(l);
        // The same drive again: every answer from the cache, none asked.
        let mut l = CameraLoop::new(c.clone(), opts).unwrap();
        for k in 0..=48 {
            let t = 100.0 + k as f64 * 0.25;
            l.pose(Pose {
                t,
                x: t - 100.0,
                y: 2.0,
                yaw: 0.0,
            });
            let data = if (4.0..7.0).contains(&(t - 100.0)) {
                red(k)
            } else {
                blue(k)
            };
            if k != 24 {
                l.image(Image { t, data });
            }
        }
        let (again, _) = wait_answers(&mut l, 4);
        assert_eq!(again.len(), 4);
        assert_eq!(
            c.seen.lock().unwrap().len(),
            6,
            "asked again despite the cache"
        );
        let _ = std::fs::remove_dir_all(dir);
    }

    #[test]
    fn a_refused_frame_is_dropped_saying_why_and_the_loop_goes_on() {
        let c = Arc::new(Colour {
            down: Mutex::new(0),
            seen: Mutex::new(Vec::new()),
        });
        let mut l = CameraLoop::new(c.clone(), CameraOptions::default()).unwrap();
        for (k, rgb) in [[20, 220, 20], [220, 20, 20]].into_iter().enumerate() {
            let t = k as f64 * 4.0;
            l.pose(Pose {
                t,
                x: t,
                y: 0.0,
                yaw: 0.0,
            });
            l.image(Image {
                t,
                data: picture(rgb, false, k as u8),
            });
        }
        let (obs, notes) = wait_answers(&mut l, 1);
        assert_eq!(obs.len(), 1, "{notes:?}");
        assert_eq!((obs[0].label, obs[0].x), (Label::Crowd, 6.5));
        assert!(
            notes
                .iter()
                .any(|n| n
                    .contains("camera@0.000 has no answer, dropped: 400: the image is too green")),
            "{notes:?}"
        );
        assert_eq!(
            c.seen.lock().unwrap().len(),
            2,
            "the refused frame was asked again"
        );
    }

    #[test]
    fn bad_poses_and_late_images_are_said_and_dropped() {
        let c = Arc::new(Colour {
            down: Mutex::new(0),
            seen: Mutex::new(Vec::new()),
        });
        let mut l = CameraLoop::new(c, CameraOptions::default()).unwrap();
        l.pose(Pose {
            t: 10.0,
            x: f64::NAN,
            y: 0.0,
            yaw: 0.0,
        });
        l.pose(Pose {
            t: 10.0,
            x: 0.0,
            y: 0.0,
            yaw: 0.0,
        });
        l.pose(Pose {
            t: 9.0,
            x: 0.0,
            y: 0.0,
            yaw: 0.0,
        });
        l.image(Image {
            t: 5.0,
            data: picture([0, 0, 0], false, 0),
        });
        let notes: Vec<String> = l
            .poll()
            .into_iter()
            .map(|e| match e {
                CameraEvent::Notice(m) => m,
                other => panic!("{other:?}"),
            })
            .collect();
        assert_eq!(notes.len(), 3, "{notes:?}");
        assert!(notes[0].contains("not finite"));
        assert!(notes[1].contains("no newer than the last"));
        assert!(notes[2].contains("older than the poses kept"));
        assert_eq!(l.asked(), 0);
    }
}
