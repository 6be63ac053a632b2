//! Seeing crowds: a recorded run (camera frames and poses) into pose-stamped crowd/free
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

pub mod answer;
pub mod run;
pub mod trajectory;
pub mod vlm;
