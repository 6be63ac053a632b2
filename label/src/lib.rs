//! amg-label, seeing crowds: a recorded run (camera frames and poses) into pose-stamped crowd/free
//! observations through a vision-language model, the paper's first stage.
//!
//! - [`trajectory`]: the frames and poses of a run, the pose at each frame's time (yaw on
//!   the circle), the frames chosen every `spacing` metres of travel, each answer placed
//!   `look_ahead` metres ahead of the robot.
//! - [`answer`]: the paper's prompt and the reading of an answer into `crowd`, `free` or
//!   `unknown`.
//! - [`vlm`]: the [`Classifier`](vlm::Classifier) interface and its backends (OpenAI-
//!   compatible chat completions, Ollama's `/api/chat`, replay), with timeouts, retries
//!   and backoff.
//! - [`run`]: the run itself: resumable, cached, concurrent, answer by answer into the
//!   observations CSV that `amg map` reads.
//! - [`camera`]: the same live, image by image and pose by pose as a robot drives (what
//!   `amg ros --camera` runs), the requests on worker threads.
//!
//! # Example
//!
//! ```
//! use amg_engine::observation::Label;
//! use amg_label::answer::parse_answer;
//! use amg_label::trajectory::{Frame, Pose, Trajectory, choose};
//!
//! // A robot driving east at 1 m/s for 10 s, a frame every 0.5 s.
//! let traj = Trajectory::new(vec![
//!     Pose { t: 0.0, x: 0.0, y: 0.0, yaw: 0.0 },
//!     Pose { t: 10.0, x: 10.0, y: 0.0, yaw: 0.0 },
//! ])
//! .unwrap();
//! let frames: Vec<Frame> = (0..=20)
//!     .map(|i| Frame {
//!         t: i as f64 * 0.5,
//!         path: format!("img/{i}.jpg").into(),
//!         name: format!("img/{i}.jpg"),
//!         source: format!("frames.csv:{}", i + 2),
//!     })
//!     .collect();
//! // Every 3 m, each answer placed 2.5 m ahead of the robot.
//! let chosen = choose(&frames, &traj, 3.0, 2.5).unwrap();
//! let xs: Vec<f64> = chosen.iter().map(|c| c.at[0]).collect();
//! assert_eq!(xs, [2.5, 5.5, 8.5, 11.5]);
//! // Answers are read leniently as to form, strictly as to meaning.
//! assert_eq!(parse_answer("Crowd."), Label::Crowd);
//! assert_eq!(parse_answer("{\"label\": \"free\"}"), Label::Free);
//! assert_eq!(parse_answer("There is no crowd."), Label::Unknown);
//! ```

/// Metres ahead of the robot an answer is placed by default (`amg label --look-ahead`).
pub use amg_engine::observation::DEFAULT_LOOK_AHEAD;

pub mod answer;
pub mod camera;
pub mod run;
pub mod trajectory;
pub mod vlm;
