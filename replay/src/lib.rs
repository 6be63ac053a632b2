//! Real crowds replayed through the live [`Session`]: the ETH/UCY pedestrian recordings,
//! a simulated robot with a front camera that answers `crowd` or `free` as the VLM does,
//! and the crowd exposure of the routes it drives against the shortest route's.
//!
//! The protocol, for one scene (a recording and its static obstacles):
//!
//! 1. **Survey.** For the first [`Protocol::survey_fraction`] of the recording the robot
//!    tours the scene (shortest routes between places people walked, drawn at random),
//!    and every [`Protocol::spacing`] metres its camera answers.
//! 2. **Drives.** In the rest, [`Protocol::pairs`] start→goal pairs (places people
//!    walked, at least [`Protocol::min_distance`] apart), departing evenly spread over
//!    the evaluation window. Each variant drives each pair through a session holding the
//!    survey's answers: planned at departure and, when the variant replans, answering
//!    every 3 m, updating the session at the current time and replanning from where it is
//!    when the answer arrives (the camera's latency later).
//! 3. **Exposure.** A drive's exposure is the person-seconds spent within
//!    [`Protocol::exposure_radius`] of a pedestrian, summed over the recording's frames;
//!    a scene's ratio is the variant's total over its pairs against the shortest
//!    route's (driven on the geometric map alone, departing at the same time), and so is
//!    its length ratio. The pedestrians do not react to the robot: a replay, not a
//!    simulation of interaction.
//!
//! The camera ([`Camera`]): a forward view of [`Camera::fov_deg`] out to
//! [`Camera::range_m`], blocked by obstacles; the answer is `crowd` when at least
//! [`Camera::crowd_at`] people are in view, and it arrives [`Camera::latency_s`] after
//! the image was taken, stamped with the image's time and placed by the variant's
//! [`Placement`].

pub mod picture;
pub mod scene;
pub mod tracks;

use amg_engine::backend::CpuBackend;
use amg_engine::gp::{self, GpHyper, GpLayer, HyperBounds, TrainingSet};
use amg_engine::kernel::TimeKernel;
use amg_engine::observation::{Label, Observation};
use amg_engine::plan::Route;
use amg_engine::session::{LayerSpec, Session, SessionParams};
use amg_engine::{Error, Result};
pub use scene::Scene;

/// The simulated front camera and the VLM behind it.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Camera {
    /// Horizontal field of view, degrees.
    pub fov_deg: f64,
    /// How far it tells people apart, metres.
    pub range_m: f64,
    /// How many people in view make a crowd.
    pub crowd_at: usize,
    /// Seconds from the image to the answer (the VLM's round trip).
    pub latency_s: f64,
}

impl Default for Camera {
    /// A 70° front webcam seeing people to 5 m (the range whose middle `amg label`'s
    /// look-ahead of 2.5 m is), `crowd` from two people in view (a pair blocks a
    /// footpath for a robot), answering 1 s after the image (gpt-4o-mini's round trip).
    fn default() -> Self {
        Camera {
            fov_deg: 70.0,
            range_m: 5.0,
            crowd_at: 2,
            latency_s: 1.0,
        }
    }
}

impl Camera {
    /// What the camera at `pos` looking along `heading` (radians) answers at time `t`.
    pub fn answer(&self, scene: &Scene, pos: [f64; 2], heading: f64, t: f64) -> Label {
        let half = 0.5 * self.fov_deg.to_radians();
        let seen = scene
            .people_at(t)
            .iter()
            .filter(|(_, p)| {
                let (dx, dy) = (p[0] - pos[0], p[1] - pos[1]);
                let d = dx.hypot(dy);
                if d > self.range_m {
                    return false;
                }
                let off = angle_diff(dy.atan2(dx), heading);
                d < 1e-9 || (off.abs() <= half && scene.visible(pos, *p))
            })
            .count();
        if seen >= self.crowd_at {
            Label::Crowd
        } else {
            Label::Free
        }
    }
}

/// `a − b` wrapped to (−π, π].
fn angle_diff(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(std::f64::consts::TAU);
    if d > std::f64::consts::PI {
        d - std::f64::consts::TAU
    } else {
        d
    }
}

/// Where an answer is placed on the map.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub enum Placement {
    /// At the robot, as the paper did.
    Robot,
    /// This many metres ahead along the heading (`amg label --look-ahead`).
    Ahead(f64),
    /// Three answers across the camera's view, at half its range: straight ahead and a
    /// quarter of the field of view to either side.
    Footprint,
}

impl Placement {
    /// The points an answer from `pos`, `heading` is placed at.
    pub fn points(&self, camera: &Camera, pos: [f64; 2], heading: f64) -> Vec<[f64; 2]> {
        let at = |d: f64, a: f64| [pos[0] + d * a.cos(), pos[1] + d * a.sin()];
        match *self {
            Placement::Robot => vec![pos],
            Placement::Ahead(d) => vec![at(d, heading)],
            Placement::Footprint => {
                let q = 0.25 * camera.fov_deg.to_radians();
                let d = 0.5 * camera.range_m;
                vec![at(d, heading - q), at(d, heading), at(d, heading + q)]
            }
        }
    }
}

impl std::fmt::Display for Placement {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Placement::Robot => write!(f, "at the robot"),
            Placement::Ahead(d) => write!(f, "{d} m ahead"),
            Placement::Footprint => write!(f, "camera footprint"),
        }
    }
}

/// What a variant plans on besides the geometric map.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub enum Crowd {
    /// Nothing: the shortest route every other is compared with.
    None,
    /// A GP crowd layer from the camera's answers.
    Answers {
        /// The hyperparameters (the fit's start with `fit_hyper`).
        hyper: GpHyper,
        /// Fit them to the survey's answers at departure (then kept for the drive).
        fit_hyper: bool,
        /// Where each answer goes.
        placement: Placement,
        /// Answer every 3 m on the drive and replan on each answer; otherwise plan once
        /// at departure on the survey's map.
        replan: bool,
    },
    /// The true density of a window of the recording (known beforehand: an oracle),
    /// planned on once.
    Density(Window),
}

/// A part of the recording.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub enum Window {
    /// The survey: what a perfect survey would have mapped.
    Survey,
    /// The drives: where the people were while the robot drove (an oracle).
    Evaluation,
}

/// One way of planning, a row of the replay's table.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Variant {
    /// Its name in the table.
    pub name: String,
    /// The crowd layer.
    pub crowd: Crowd,
    /// The crowd layer's fusion weight (the geometric layer's is 1).
    pub weight: f64,
    /// κ on σ.
    pub risk: f64,
}

/// amg's defaults, the values `amg label`, `map`, `cost` and `live` start from: the
/// look-ahead, the time kernel and its scale, fitting or not, the crowd weight and κ.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Defaults {
    /// `amg label --look-ahead`, metres.
    pub look_ahead: f64,
    /// `--time-kernel`.
    pub time_kernel: TimeKernel,
    /// `--time-scale`, seconds.
    pub time_scale: f64,
    /// `--fit-hyper`.
    pub fit_hyper: bool,
    /// The crowd's fusion weight against the geometric layer's 1.
    pub crowd_weight: f64,
    /// `--risk`.
    pub risk: f64,
}

/// The defaults every amg command uses (each flag's `--help` says why, with the figure
/// from this replay).
pub const DEFAULTS: Defaults = Defaults {
    look_ahead: amg_engine::observation::DEFAULT_LOOK_AHEAD,
    time_kernel: amg_engine::gp::DEFAULT_TIME_KERNEL,
    time_scale: amg_engine::gp::DEFAULT_TIME_SCALE,
    fit_hyper: amg_engine::gp::DEFAULT_FIT_HYPER,
    crowd_weight: amg_engine::session::DEFAULT_CROWD_WEIGHT,
    risk: amg_engine::session::DEFAULT_RISK,
};

impl Defaults {
    /// The variant planning with these settings, answering and replanning on the drive.
    pub fn variant(&self, name: &str) -> Variant {
        Variant {
            name: name.to_string(),
            crowd: Crowd::Answers {
                hyper: GpHyper {
                    time_kernel: self.time_kernel,
                    time_scale: self.time_scale,
                    ..GpHyper::default()
                },
                fit_hyper: self.fit_hyper,
                placement: if self.look_ahead == 0.0 {
                    Placement::Robot
                } else {
                    Placement::Ahead(self.look_ahead)
                },
                replan: true,
            },
            weight: self.crowd_weight,
            risk: self.risk,
        }
    }
}

/// The shortest route (geometric map alone).
pub fn shortest() -> Variant {
    Variant {
        name: "shortest".into(),
        crowd: Crowd::None,
        weight: 1.0,
        risk: 0.0,
    }
}

/// The paper's setting: the static kernel, each answer at the robot, the map from the
/// survey, planned once at departure, weights 1:1, κ 0.
pub fn paper() -> Variant {
    Variant {
        name: "paper".into(),
        crowd: Crowd::Answers {
            hyper: GpHyper::default(),
            fit_hyper: false,
            placement: Placement::Robot,
            replan: false,
        },
        weight: 1.0,
        risk: 0.0,
    }
}

/// The oracle: the evaluation window's true density.
pub fn oracle() -> Variant {
    Variant {
        name: "oracle: density of the drives' window".into(),
        crowd: Crowd::Density(Window::Evaluation),
        weight: 1.0,
        risk: 0.0,
    }
}

/// The survey's ceiling: the survey window's true density, what a perfect survey would
/// have mapped.
pub fn survey_density() -> Variant {
    Variant {
        name: "density of the survey's window".into(),
        crowd: Crowd::Density(Window::Survey),
        weight: 1.0,
        risk: 0.0,
    }
}

/// One knob of the defaults and the values tried for it.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub enum Knob {
    /// The time kernel and its scale.
    Time(TimeKernel, f64),
    /// Where an answer goes.
    Place(Placement),
    /// Fit the hyperparameters.
    FitHyper(bool),
    /// The crowd weight.
    Weight(f64),
    /// κ.
    Risk(f64),
    /// Answer and replan on the drive, or plan once.
    Replan(bool),
    /// ℓ, metres.
    LengthScale(f64),
    /// σn².
    NoiseVar(f64),
}

impl Knob {
    /// The knobs tried, grouped by what they change, in the order the search visits them:
    /// the time kernel, the answer's place, the spatial kernel (ℓ, then σn²), fitting it,
    /// the crowd weight, κ, replanning.
    pub fn tried() -> Vec<Vec<Knob>> {
        use TimeKernel::*;
        vec![
            vec![
                Knob::Time(Static, 240.0),
                Knob::Time(Gaussian, 60.0),
                Knob::Time(Gaussian, 120.0),
                Knob::Time(Gaussian, 240.0),
                Knob::Time(Gaussian, 480.0),
                Knob::Time(Exponential, 120.0),
                Knob::Time(Exponential, 240.0),
            ],
            vec![
                Knob::Place(Placement::Robot),
                Knob::Place(Placement::Ahead(1.5)),
                Knob::Place(Placement::Ahead(2.5)),
                Knob::Place(Placement::Ahead(3.5)),
                Knob::Place(Placement::Footprint),
            ],
            vec![
                Knob::LengthScale(1.5),
                Knob::LengthScale(3.0),
                Knob::LengthScale(5.0),
                Knob::LengthScale(8.0),
            ],
            vec![
                Knob::NoiseVar(0.02),
                Knob::NoiseVar(0.05),
                Knob::NoiseVar(0.1),
                Knob::NoiseVar(0.25),
                Knob::NoiseVar(0.5),
            ],
            vec![Knob::FitHyper(false), Knob::FitHyper(true)],
            vec![
                Knob::Weight(0.5),
                Knob::Weight(1.0),
                Knob::Weight(2.0),
                Knob::Weight(4.0),
            ],
            vec![Knob::Risk(0.0), Knob::Risk(0.5), Knob::Risk(1.0)],
            vec![Knob::Replan(false), Knob::Replan(true)],
        ]
    }

    /// `v` with this knob set.
    pub fn apply(&self, v: &Variant) -> Variant {
        let mut v = v.clone();
        if let Crowd::Answers {
            hyper,
            fit_hyper,
            placement,
            replan,
        } = &mut v.crowd
        {
            match *self {
                Knob::Time(k, s) => {
                    hyper.time_kernel = k;
                    hyper.time_scale = s;
                }
                Knob::Place(p) => *placement = p,
                Knob::FitHyper(f) => *fit_hyper = f,
                Knob::Weight(w) => v.weight = w,
                Knob::Risk(r) => v.risk = r,
                Knob::Replan(r) => *replan = r,
                Knob::LengthScale(l) => hyper.length_scale = l,
                Knob::NoiseVar(n) => hyper.noise_var = n,
            }
        }
        v.name = self.to_string();
        v
    }

    /// Whether `v` already has this knob's value.
    pub fn holds(&self, v: &Variant) -> bool {
        let Crowd::Answers {
            hyper,
            fit_hyper,
            placement,
            replan,
        } = &v.crowd
        else {
            return false;
        };
        match *self {
            Knob::Time(k, s) => {
                hyper.time_kernel == k && (k == TimeKernel::Static || hyper.time_scale == s)
            }
            Knob::Place(p) => *placement == p,
            Knob::FitHyper(f) => *fit_hyper == f,
            Knob::Weight(w) => v.weight == w,
            Knob::Risk(r) => v.risk == r,
            Knob::Replan(r) => *replan == r,
            Knob::LengthScale(l) => hyper.length_scale == l,
            Knob::NoiseVar(n) => hyper.noise_var == n,
        }
    }
}

impl std::fmt::Display for Knob {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Knob::Time(TimeKernel::Static, _) => write!(f, "time: static"),
            Knob::Time(k, s) => write!(f, "time: {k} {s} s"),
            Knob::Place(p) => write!(f, "answer {p}"),
            Knob::FitHyper(true) => write!(f, "fit-hyper"),
            Knob::FitHyper(false) => write!(f, "fixed hyper"),
            Knob::Weight(w) => write!(f, "crowd weight {w}"),
            Knob::Risk(r) => write!(f, "risk {r}"),
            Knob::Replan(true) => write!(f, "replan every answer"),
            Knob::Replan(false) => write!(f, "plan once"),
            Knob::LengthScale(l) => write!(f, "length scale {l} m"),
            Knob::NoiseVar(n) => write!(f, "noise variance {n}"),
        }
    }
}

/// How the replay runs.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Protocol {
    /// Metres per cell of the scene's grid.
    pub resolution: f64,
    /// The part of the recording the robot surveys before the drives.
    pub survey_fraction: f64,
    /// Start→goal pairs per scene.
    pub pairs: usize,
    /// The robot's speed, m/s.
    pub speed: f64,
    /// Metres between answers (the paper: 3).
    pub spacing: f64,
    /// A pedestrian within this many metres of the robot counts towards its exposure.
    pub exposure_radius: f64,
    /// The least straight-line distance between a pair's start and goal, metres.
    pub min_distance: f64,
    /// Seconds kept free at the end of the recording for the last drive.
    pub tail: f64,
    /// The camera.
    pub camera: Camera,
    /// The seed of the survey tour and the pairs.
    pub seed: u64,
}

impl Protocol {
    /// The full replay: 96 pairs a scene (the bootstrap standard error of a scene's
    /// exposure ratio is then about 0.05–0.08).
    pub fn full() -> Self {
        Protocol {
            resolution: 0.1,
            survey_fraction: 0.6,
            pairs: 96,
            speed: 1.0,
            spacing: 3.0,
            exposure_radius: 1.0,
            min_distance: 8.0,
            tail: 40.0,
            camera: Camera::default(),
            seed: 2026,
        }
    }

    /// The short replay CI runs: 3 pairs.
    pub fn short() -> Self {
        Protocol {
            pairs: 3,
            ..Protocol::full()
        }
    }
}

/// A picture taken on the way: when, where, looking where, and what the camera answered.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Shot {
    /// Seconds.
    pub t: f64,
    /// Metres.
    pub pos: [f64; 2],
    /// Radians.
    pub heading: f64,
    /// The answer.
    pub label: Label,
}

impl Shot {
    /// The answers it becomes with `placement`, stamped with the image's time; points off
    /// the map are left out.
    fn answers(&self, camera: &Camera, placement: Placement, scene: &Scene) -> Vec<Observation> {
        placement
            .points(camera, self.pos, self.heading)
            .into_iter()
            .filter(|p| scene.spec().contains(p[0], p[1]))
            .map(|p| Observation::labelled(p[0], p[1], self.label, Some(self.t)))
            .collect()
    }
}

/// A start→goal pair and its departure time.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Pair {
    /// Metres.
    pub start: [f64; 2],
    /// Metres.
    pub goal: [f64; 2],
    /// Seconds.
    pub depart: f64,
}

/// One drive of one pair.
#[derive(Debug, Clone, PartialEq)]
pub struct Drive {
    /// `(t, position)` every step of the drive, departure first.
    pub samples: Vec<(f64, [f64; 2])>,
    /// Metres driven.
    pub length: f64,
    /// Person-seconds within the exposure radius.
    pub exposure: f64,
    /// Answers taken on the drive.
    pub shots: Vec<Shot>,
    /// Times the route was replanned.
    pub replans: usize,
}

/// A scene made ready: its survey and its pairs.
#[derive(Debug, Clone)]
pub struct Prepared {
    /// The scene.
    pub scene: Scene,
    /// The survey's pictures.
    pub survey: Vec<Shot>,
    /// The survey's path.
    pub survey_path: Vec<(f64, [f64; 2])>,
    /// The pairs.
    pub pairs: Vec<Pair>,
    /// The start of the evaluation window, seconds.
    pub eval_start: f64,
    /// The true density of the evaluation window: mean number of people within the
    /// exposure radius of each cell, row-major.
    pub density: Vec<f64>,
    /// The same over the survey window.
    pub survey_density: Vec<f64>,
}

impl Prepared {
    /// Surveys `scene` and draws its pairs.
    pub fn new(scene: Scene, protocol: &Protocol) -> Result<Prepared> {
        let end = scene.tracks.duration();
        let eval_start = protocol.survey_fraction * end;
        if end - eval_start <= protocol.tail {
            return Err(Error::InvalidArgument(format!(
                "scene {}: {:.0} s recorded, too short for a survey and drives",
                scene.name, end
            )));
        }
        let mut rng = fastrand::Rng::with_seed(protocol.seed ^ name_hash(&scene.name));
        let mut geometric = Session::new(
            &scene.occupancy,
            SessionParams::default(),
            Box::new(CpuBackend),
        )?;
        let places = walked_places(&scene, &geometric);
        if places.len() < 2 {
            return Err(Error::InvalidArgument(format!(
                "scene {}: fewer than two free places where people walked",
                scene.name
            )));
        }
        // The survey: a tour of shortest routes between random places people walked.
        let mut survey = Vec::new();
        let mut survey_path = Vec::new();
        let mut pos = places[rng.usize(..places.len())];
        let (mut t, mut next_shot) = (0.0, 0.0);
        let mut travelled = 0.0;
        while t < eval_start {
            let goal = places[rng.usize(..places.len())];
            if dist(pos, goal) < protocol.min_distance {
                continue;
            }
            let Ok(route) = geometric.plan(pos, goal) else {
                continue;
            };
            let path = route_path(&scene, pos, &route);
            for w in path.windows(2) {
                let (a, b) = (w[0], w[1]);
                let seg = dist(a, b);
                let heading = (b[1] - a[1]).atan2(b[0] - a[0]);
                while next_shot <= travelled + seg && t < eval_start {
                    let s = next_shot - travelled;
                    let p = lerp(a, b, s / seg.max(1e-12));
                    let ts = t + s / protocol.speed;
                    let label = protocol.camera.answer(&scene, p, heading, ts);
                    survey.push(Shot {
                        t: ts,
                        pos: p,
                        heading,
                        label,
                    });
                    next_shot += protocol.spacing;
                }
                travelled += seg;
                t += seg / protocol.speed;
                survey_path.push((t, b));
                if t >= eval_start {
                    break;
                }
            }
            pos = *path.last().unwrap_or(&pos);
        }
        // The pairs: departures evenly spread over the evaluation window.
        let mut pairs = Vec::with_capacity(protocol.pairs);
        let span = end - protocol.tail - eval_start;
        let mut tries = 0;
        while pairs.len() < protocol.pairs {
            tries += 1;
            if tries > 10_000 {
                return Err(Error::InvalidArgument(format!(
                    "scene {}: no {} start→goal pairs {} m apart",
                    scene.name, protocol.pairs, protocol.min_distance
                )));
            }
            let (a, b) = (
                places[rng.usize(..places.len())],
                places[rng.usize(..places.len())],
            );
            if dist(a, b) < protocol.min_distance || geometric.plan(a, b).is_err() {
                continue;
            }
            let k = pairs.len() as f64;
            pairs.push(Pair {
                start: a,
                goal: b,
                depart: eval_start + (k + 0.5) / protocol.pairs as f64 * span,
            });
        }
        let density = true_density(&scene, eval_start, end, protocol.exposure_radius);
        let survey_density = true_density(&scene, 0.0, eval_start, protocol.exposure_radius);
        Ok(Prepared {
            scene,
            survey,
            survey_path,
            pairs,
            eval_start,
            density,
            survey_density,
        })
    }

    /// Drives pair `k` with `variant`; with `departure_map`, also returns the crowd layer
    /// planned on at departure.
    pub fn drive(
        &self,
        protocol: &Protocol,
        variant: &Variant,
        k: usize,
        departure_map: bool,
    ) -> Result<(Drive, Option<GpLayer>)> {
        let scene = &self.scene;
        let pair = self.pairs[k];
        let params = SessionParams {
            risk: variant.risk,
            ..SessionParams::default()
        };
        let mut session = Session::new(&scene.occupancy, params, Box::new(CpuBackend))?;
        let mut replan_with = None;
        match &variant.crowd {
            Crowd::None => {}
            Crowd::Density(window) => {
                let dens = match window {
                    Window::Evaluation => &self.density,
                    Window::Survey => &self.survey_density,
                };
                let peak = dens.iter().cloned().fold(0.0, f64::max).max(1e-12);
                let mean: Vec<f64> = dens.iter().map(|d| d / peak).collect();
                let var = vec![0.0; mean.len()];
                session.add_fixed_layer("density", variant.weight, &mean, &var)?;
            }
            Crowd::Answers {
                hyper,
                fit_hyper,
                placement,
                replan,
            } => {
                let answers: Vec<Observation> = self
                    .survey
                    .iter()
                    .flat_map(|s| s.answers(&protocol.camera, *placement, scene))
                    .collect();
                session.set_time(Some(pair.depart))?;
                // Fitted once to the survey's answers in the time window at departure (what
                // the session's own fit would take), then kept for the drive.
                let hyper = if *fit_hyper {
                    let (window, _) =
                        TrainingSet::from_observations(&answers)?.window(hyper, pair.depart)?;
                    if window.is_empty() {
                        *hyper
                    } else {
                        gp::fit_hyper(&window, *hyper, HyperBounds::default())?.hyper
                    }
                } else {
                    *hyper
                };
                let spec = LayerSpec {
                    weight: variant.weight,
                    ..LayerSpec::new("crowd", hyper)
                };
                let l = session.add_gp_layer(spec);
                session.observe(l, answers)?;
                if *replan {
                    replan_with = Some((l, *placement));
                }
            }
        }
        let route = session.plan(pair.start, pair.goal)?;
        let map = if departure_map && matches!(variant.crowd, Crowd::Answers { .. }) {
            Some(session.layer(0)?)
        } else {
            None
        };
        let drive = self.follow(protocol, &mut session, pair, route, replan_with)?;
        Ok((drive, map))
    }

    /// Drives a route from `pair.start`, answering and replanning on `replan`'s layer.
    fn follow(
        &self,
        protocol: &Protocol,
        session: &mut Session,
        pair: Pair,
        route: Route,
        replan: Option<(usize, Placement)>,
    ) -> Result<Drive> {
        let scene = &self.scene;
        let cam = &protocol.camera;
        let step = scene.spec().resolution();
        let mut path = route_path(scene, pair.start, &route);
        let mut at_point = 1usize; // the next path point to reach
        let (mut pos, mut t) = (pair.start, pair.depart);
        let mut samples = vec![(t, pos)];
        let (mut length, mut next_shot) = (0.0, 0.0);
        let mut shots = Vec::new();
        let mut pending: std::collections::VecDeque<(f64, Shot)> = Default::default();
        let mut replans = 0;
        let give_up = pair.depart + 20.0 * route.length.max(1.0) / protocol.speed;
        let mut heading = path
            .get(1)
            .map_or(0.0, |b| (b[1] - pos[1]).atan2(b[0] - pos[0]));
        while at_point < path.len() {
            if t > give_up {
                return Err(Error::Numerical(format!(
                    "scene {}: the drive from {:?} to {:?} did not arrive",
                    scene.name, pair.start, pair.goal
                )));
            }
            // Move one step along the path.
            let mut left = step;
            while left > 0.0 && at_point < path.len() {
                let b = path[at_point];
                let d = dist(pos, b);
                if d > 1e-12 {
                    heading = (b[1] - pos[1]).atan2(b[0] - pos[0]);
                }
                if d <= left {
                    pos = b;
                    left -= d;
                    length += d;
                    at_point += 1;
                } else {
                    pos = lerp(pos, b, left / d);
                    length += left;
                    left = 0.0;
                }
            }
            t = pair.depart + length / protocol.speed;
            samples.push((t, pos));
            let Some((layer, placement)) = replan else {
                continue;
            };
            if length >= next_shot {
                let label = cam.answer(scene, pos, heading, t);
                pending.push_back((
                    t + cam.latency_s,
                    Shot {
                        t,
                        pos,
                        heading,
                        label,
                    },
                ));
                next_shot += protocol.spacing;
            }
            let mut arrived = Vec::new();
            while pending.front().is_some_and(|(due, _)| *due <= t) {
                if let Some((_, shot)) = pending.pop_front() {
                    arrived.extend(shot.answers(cam, placement, scene));
                    shots.push(shot);
                }
            }
            if !arrived.is_empty() && at_point < path.len() {
                session.observe(layer, arrived)?;
                session.set_time(Some(t))?;
                let here =
                    amg_engine::plan::cell_of(scene.spec(), pos, amg_engine::Endpoint::Start)?;
                let goal =
                    amg_engine::plan::cell_of(scene.spec(), pair.goal, amg_engine::Endpoint::Goal)?;
                let route = session.plan_cells(here, goal)?;
                path = route_path(scene, pos, &route);
                at_point = 1;
                replans += 1;
            }
        }
        let exposure = exposure(scene, &samples, protocol.exposure_radius);
        Ok(Drive {
            samples,
            length,
            exposure,
            shots,
            replans,
        })
    }
}

/// Person-seconds within `radius` of the robot over a drive: each frame of the recording
/// within the drive counts the people within `radius` of where the robot was then, for
/// one frame step.
pub fn exposure(scene: &Scene, samples: &[(f64, [f64; 2])], radius: f64) -> f64 {
    let (Some(first), Some(last)) = (samples.first(), samples.last()) else {
        return 0.0;
    };
    let frames = &scene.tracks.frames;
    let i0 = frames.partition_point(|f| f.t < first.0);
    let mut total = 0.0;
    for f in frames[i0..].iter().take_while(|f| f.t <= last.0) {
        let p = position_at(samples, f.t);
        let n = f
            .people
            .iter()
            .filter(|(_, q)| dist(p, *q) <= radius)
            .count();
        total += n as f64 * scene.tracks.dt;
    }
    total
}

/// The robot's position at `t`, interpolated between samples.
pub fn position_at(samples: &[(f64, [f64; 2])], t: f64) -> [f64; 2] {
    let i = samples.partition_point(|s| s.0 < t);
    if i == 0 {
        return samples[0].1;
    }
    if i >= samples.len() {
        return samples[samples.len() - 1].1;
    }
    let (a, b) = (samples[i - 1], samples[i]);
    let span = b.0 - a.0;
    if span <= 0.0 {
        return b.1;
    }
    lerp(a.1, b.1, (t - a.0) / span)
}

/// The mean number of people within `radius` of each cell's centre over the frames in
/// `[t0, t1]`, row-major.
pub fn true_density(scene: &Scene, t0: f64, t1: f64, radius: f64) -> Vec<f64> {
    let spec = *scene.spec();
    let mut counts = vec![0.0f64; spec.cells()];
    let frames = scene
        .tracks
        .frames
        .iter()
        .filter(|f| f.t >= t0 && f.t <= t1);
    for (_, p) in frames.flat_map(|f| &f.people) {
        for i in scene::cells_within(&spec, *p, radius) {
            counts[i] += 1.0;
        }
    }
    let n = ((t1 - t0) / scene.tracks.dt).max(1.0);
    counts.iter().map(|c| c / n).collect()
}

/// Free places (geometric cost 0) where people walked, one per cell, in recording order.
fn walked_places(scene: &Scene, geometric: &Session) -> Vec<[f64; 2]> {
    let spec = *scene.spec();
    let costs = geometric.geometric();
    let mut seen = vec![false; spec.cells()];
    let mut out = Vec::new();
    for f in &scene.tracks.frames {
        for (_, p) in &f.people {
            if let Some((r, c)) = spec.world_to_cell(p[0], p[1]) {
                let i = spec.index(r, c);
                if !seen[i] && costs.get(r, c) == 0 {
                    seen[i] = true;
                    out.push(spec.cell_center(r, c));
                }
            }
        }
    }
    out
}

/// A route as points to drive through: from `from`, then the centres of its cells after
/// the first (the cell `from` lies in).
fn route_path(scene: &Scene, from: [f64; 2], route: &Route) -> Vec<[f64; 2]> {
    let centre = |(r, c): &(usize, usize)| scene.spec().cell_center(*r, *c);
    let mut path = vec![from];
    // A route of one cell (already in the goal's cell) still ends at its centre.
    let skip = usize::from(route.cells.len() > 1);
    path.extend(route.cells.iter().skip(skip).map(centre));
    path
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

fn lerp(a: [f64; 2], b: [f64; 2], s: f64) -> [f64; 2] {
    [a[0] + s * (b[0] - a[0]), a[1] + s * (b[1] - a[1])]
}

fn name_hash(name: &str) -> u64 {
    name.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ b as u64).wrapping_mul(0x1000_0000_01b3)
    })
}

/// A variant's figures on one scene.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct SceneFigures {
    /// The scene.
    pub scene: String,
    /// Total exposure over the pairs, person-seconds.
    pub exposure: f64,
    /// Total length, metres.
    pub length: f64,
    /// Against the shortest route's total exposure.
    pub exposure_ratio: f64,
    /// Against the shortest route's total length.
    pub length_ratio: f64,
    /// The standard error of `exposure_ratio`: the spread of the ratio over bootstrap
    /// resamples of the pairs (each resample draws the same pairs for the variant and
    /// the shortest route).
    pub exposure_se: f64,
    /// Answers taken on the drives.
    pub answers: usize,
    /// Replans on the drives.
    pub replans: usize,
}

impl SceneFigures {
    /// Figures of `drives` against the shortest route's `reference`.
    pub fn new(scene: &str, drives: &[Drive], reference: &[Drive]) -> SceneFigures {
        let sum = |d: &[Drive], f: fn(&Drive) -> f64| d.iter().map(f).sum::<f64>();
        let (e, l) = (sum(drives, |d| d.exposure), sum(drives, |d| d.length));
        let (re, rl) = (sum(reference, |d| d.exposure), sum(reference, |d| d.length));
        SceneFigures {
            scene: scene.to_string(),
            exposure: e,
            length: l,
            exposure_ratio: if re > 0.0 { e / re } else { 1.0 },
            length_ratio: if rl > 0.0 { l / rl } else { 1.0 },
            exposure_se: bootstrap_se(drives, reference),
            answers: drives.iter().map(|d| d.shots.len()).sum(),
            replans: drives.iter().map(|d| d.replans).sum(),
        }
    }
}

/// Resamples of the pairs `bootstrap_se` draws.
pub const BOOTSTRAP: usize = 400;

/// The bootstrap standard error of the exposure ratio of `drives` against `reference`
/// (pair by pair), over [`BOOTSTRAP`] seeded resamples.
fn bootstrap_se(drives: &[Drive], reference: &[Drive]) -> f64 {
    let n = drives.len().min(reference.len());
    if n < 2 {
        return 0.0;
    }
    let mut rng = fastrand::Rng::with_seed(n as u64);
    let ratios: Vec<f64> = (0..BOOTSTRAP)
        .map(|_| {
            let (mut e, mut r) = (0.0, 0.0);
            for _ in 0..n {
                let k = rng.usize(..n);
                e += drives[k].exposure;
                r += reference[k].exposure;
            }
            if r > 0.0 { e / r } else { 1.0 }
        })
        .collect();
    let mean = ratios.iter().sum::<f64>() / ratios.len() as f64;
    (ratios.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (ratios.len() - 1) as f64).sqrt()
}

/// The mean of the per-scene ratios, `(exposure, length)`: every scene counts once,
/// however many people walked it.
pub fn mean_ratios(figures: &[&SceneFigures]) -> (f64, f64) {
    let n = figures.len().max(1) as f64;
    (
        figures.iter().map(|f| f.exposure_ratio).sum::<f64>() / n,
        figures.iter().map(|f| f.length_ratio).sum::<f64>() / n,
    )
}

/// The standard error of the mean exposure ratio over `figures` (scenes independent).
pub fn mean_se(figures: &[&SceneFigures]) -> f64 {
    let n = figures.len().max(1) as f64;
    figures
        .iter()
        .map(|f| f.exposure_se.powi(2))
        .sum::<f64>()
        .sqrt()
        / n
}

/// The scenes defaults are chosen on; the others are held out.
pub const CHOICE_SCENES: [&str; 3] = ["eth", "hotel", "zara01"];

/// The most a chosen setting may lengthen the routes, on average over the choice scenes
/// (the target's bound: 1.12× the shortest route's length).
pub const MAX_LENGTH_RATIO: f64 = 1.12;

/// The exposure amg's defaults aim at over the five scenes, against the shortest route's
/// (at most [`MAX_LENGTH_RATIO`] its length, no scene above 1.0×).
pub const TARGET_EXPOSURE: f64 = 0.45;

/// A variant's drives over every scene.
#[derive(Debug, Clone)]
pub struct Outcome {
    /// The variant.
    pub variant: Variant,
    /// Per scene, in the order of the prepared scenes: the drives, one per pair.
    pub drives: Vec<Vec<Drive>>,
    /// Per scene: the crowd layer at the first departure of the pictured pair, when asked.
    pub maps: Vec<Option<GpLayer>>,
    /// Wall-clock seconds the drives took.
    pub seconds: f64,
}

impl Outcome {
    /// Per-scene figures against `reference` (the shortest route's outcome).
    pub fn figures(&self, scenes: &[Prepared], reference: &Outcome) -> Vec<SceneFigures> {
        scenes
            .iter()
            .zip(&self.drives)
            .zip(&reference.drives)
            .map(|((p, d), r)| SceneFigures::new(&p.scene.name, d, r))
            .collect()
    }
}

/// The pair each scene's picture shows: the one whose shortest route met most people.
pub fn pictured_pair(reference: &[Drive]) -> usize {
    reference
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.exposure.total_cmp(&b.1.exposure))
        .map_or(0, |(k, _)| k)
}

/// Drives every pair of every scene with `variant` (pairs in parallel); `pictured` names
/// the pair per scene whose departure map to keep; `progress` is called once per drive.
pub fn run_variant(
    scenes: &[Prepared],
    protocol: &Protocol,
    variant: &Variant,
    pictured: Option<&[usize]>,
    progress: &(dyn Fn() + Sync),
) -> Result<Outcome> {
    use rayon::prelude::*;
    let t0 = std::time::Instant::now();
    let mut drives = Vec::with_capacity(scenes.len());
    let mut maps = Vec::with_capacity(scenes.len());
    for (s, prep) in scenes.iter().enumerate() {
        let want = pictured.map(|p| p[s]);
        let done: Vec<(Drive, Option<GpLayer>)> = (0..prep.pairs.len())
            .into_par_iter()
            .map(|k| {
                let r = prep.drive(protocol, variant, k, want == Some(k));
                progress();
                r
            })
            .collect::<Result<_>>()?;
        let mut scene_map = None;
        let mut scene_drives = Vec::with_capacity(done.len());
        for (d, m) in done {
            if m.is_some() {
                scene_map = m;
            }
            scene_drives.push(d);
        }
        drives.push(scene_drives);
        maps.push(scene_map);
    }
    Ok(Outcome {
        variant: variant.clone(),
        drives,
        maps,
        seconds: t0.elapsed().as_secs_f64(),
    })
}

/// The figures of the choice scenes, in order.
pub fn choice_figures(figures: &[SceneFigures]) -> Vec<&SceneFigures> {
    figures
        .iter()
        .filter(|f| CHOICE_SCENES.contains(&f.scene.as_str()))
        .collect()
}

/// How a variant scores on the choice scenes: the mean exposure ratio, `None` when it
/// breaks a bound (mean length ratio above [`MAX_LENGTH_RATIO`], or a scene's exposure
/// above the shortest route's).
pub fn choice_score(figures: &[SceneFigures]) -> Option<f64> {
    let chosen = choice_figures(figures);
    if chosen.is_empty() {
        return None;
    }
    let (e, l) = mean_ratios(&chosen);
    (l <= MAX_LENGTH_RATIO && chosen.iter().all(|f| f.exposure_ratio <= 1.0)).then_some(e)
}

/// One setting the search tried: the knob turned on top of the settings so far.
#[derive(Debug, Clone)]
pub struct Step {
    /// The pass over the knobs (0, 1, …).
    pub pass: usize,
    /// The knob.
    pub knob: Knob,
    /// Its drives.
    pub outcome: Outcome,
    /// [`choice_score`] of its figures.
    pub score: Option<f64>,
    /// Whether the search kept it.
    pub kept: bool,
}

/// Whether `a` scores better than `b`: a setting within the bounds beats one outside
/// them; between two within, the lower mean exposure on the choice scenes; between two
/// outside, the lower mean exposure with the length bound ignored.
fn better(a: (Option<f64>, f64), b: (Option<f64>, f64)) -> bool {
    match (a.0, b.0) {
        (Some(x), Some(y)) => x < y,
        (Some(_), None) => true,
        (None, Some(_)) => false,
        (None, None) => a.1 < b.1,
    }
}

/// The mean exposure ratio over the choice scenes, bounds ignored.
fn choice_exposure(figures: &[SceneFigures]) -> f64 {
    mean_ratios(&choice_figures(figures)).0
}

/// Coordinate descent from `start` over `groups` on the choice scenes: for each group in
/// turn, every value of it on top of the settings so far, keeping the best (by
/// [`choice_score`]); passes over the groups until one keeps nothing new or `passes` ran.
/// Returns the setting reached, its outcome (`start_outcome` when nothing changed) and
/// every step.
#[allow(clippy::too_many_arguments)]
pub fn search(
    scenes: &[Prepared],
    protocol: &Protocol,
    start: &Variant,
    start_outcome: &Outcome,
    reference: &Outcome,
    groups: &[Vec<Knob>],
    passes: usize,
    pictured: &[usize],
    progress: &(dyn Fn(&str) + Sync),
) -> Result<(Variant, Outcome, Vec<Step>)> {
    let mut best = start.clone();
    // The step whose drives `best` made (`None`: the start's).
    let mut best_step: Option<usize> = None;
    let f = start_outcome.figures(scenes, reference);
    let mut best_score = (choice_score(&f), choice_exposure(&f));
    let mut steps: Vec<Step> = Vec::new();
    for pass in 0..passes {
        let mut changed = false;
        for group in groups {
            // The group's best value so far (an index into `steps`), if any beat `best`.
            let mut kept: Option<usize> = None;
            for knob in group {
                if knob.holds(&best) {
                    continue;
                }
                let mut v = knob.apply(&best);
                v.name = knob.to_string();
                let tick = || progress(&v.name);
                let outcome = run_variant(scenes, protocol, &v, Some(pictured), &tick)?;
                let f = outcome.figures(scenes, reference);
                let score = (choice_score(&f), choice_exposure(&f));
                steps.push(Step {
                    pass,
                    knob: *knob,
                    outcome,
                    score: score.0,
                    kept: false,
                });
                if better(score, best_score) {
                    kept = Some(steps.len() - 1);
                    best_score = score;
                    changed = true;
                }
            }
            // The group's kept value becomes part of the settings.
            if let Some(k) = kept {
                steps[k].kept = true;
                best = steps[k].knob.apply(&best);
                best_step = Some(k);
            }
        }
        if !changed {
            break;
        }
    }
    best.name = "chosen".into();
    let mut best_outcome = match best_step {
        Some(k) => steps[k].outcome.clone(),
        None => start_outcome.clone(),
    };
    best_outcome.variant = best.clone();
    Ok((best, best_outcome, steps))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tracks::{Frame, Tracks};
    use amg_engine::GridSpec;
    use amg_engine::formats::OccupancyGrid;

    /// A 20 m × 10 m yard with a wall at x 12…12.5 m, y 0…10 m, and `people` in its one
    /// frame at t = 0.
    fn yard(people: &[[f64; 2]]) -> Scene {
        let spec = GridSpec::new(200, 100, 0.1, [0.0, 0.0]).expect("grid");
        let occupancy = OccupancyGrid::from_blocks(spec, 0.0, &[[12.0, 0.0, 12.5, 10.0]]);
        let frame = Frame {
            frame: 0,
            t: 0.0,
            people: people
                .iter()
                .enumerate()
                .map(|(i, p)| (i as u32, *p))
                .collect(),
        };
        Scene {
            name: "yard".into(),
            tracks: Tracks {
                dt: 0.4,
                frames: vec![frame],
            },
            occupancy,
            cleared: 0,
        }
    }

    #[test]
    fn the_camera_counts_people_in_its_view_and_not_behind_a_wall() {
        let cam = Camera::default(); // 70°, 5 m, crowd from 2
        let at = [8.0, 5.0];
        let east = 0.0;
        // Two people 3 m ahead, 30° apart: inside the 70° view.
        let two = [
            [11.0, 5.0],
            [8.0 + 3.0 * 0.5f64.cos(), 5.0 + 3.0 * 0.5f64.sin()],
        ];
        assert_eq!(cam.answer(&yard(&two), at, east, 0.0), Label::Crowd);
        // The same two seen looking north: one is 90° off, the other ~61°: not in view.
        let north = std::f64::consts::FRAC_PI_2;
        assert_eq!(cam.answer(&yard(&two), at, north, 0.0), Label::Free);
        // One at 4.9 m, one at 5.1 m: only one is within range.
        let near_far = [[6.9, 5.0], [7.1, 5.0]];
        assert_eq!(
            cam.answer(&yard(&near_far), [2.0, 5.0], east, 0.0),
            Label::Free
        );
        let near_near = [[6.9, 5.0], [6.8, 5.0]];
        assert_eq!(
            cam.answer(&yard(&near_near), [2.0, 5.0], east, 0.0),
            Label::Crowd
        );
        let far = [[12.9, 5.0], [12.9, 5.2]];
        // Behind the wall (x > 12.5) from x = 8: hidden, however close to the view's centre.
        assert_eq!(cam.answer(&yard(&far), at, east, 0.0), Label::Free);
        // A frame is only seen at its own time (within half a step).
        assert_eq!(cam.answer(&yard(&two), at, east, 0.19), Label::Crowd);
        assert_eq!(cam.answer(&yard(&two), at, east, 0.21), Label::Free);
    }

    #[test]
    fn placements_put_the_answer_where_they_say() {
        let cam = Camera::default();
        let p = Placement::Ahead(2.5).points(&cam, [1.0, 1.0], std::f64::consts::FRAC_PI_2);
        assert!((p[0][0] - 1.0).abs() < 1e-12 && (p[0][1] - 3.5).abs() < 1e-12);
        let f = Placement::Footprint.points(&cam, [0.0, 0.0], 0.0);
        assert_eq!(f.len(), 3);
        for q in &f {
            assert!((q[0].hypot(q[1]) - 2.5).abs() < 1e-12);
        }
        let side = 17.5f64.to_radians();
        assert!((f[2][1].atan2(f[2][0]) - side).abs() < 1e-12);
    }

    #[test]
    fn exposure_counts_people_within_the_radius_for_one_frame_step() {
        // Two frames 0.4 s apart; a robot standing at (5, 5) for 0.4 s.
        let mut scene = yard(&[[5.5, 5.0], [7.0, 5.0]]);
        scene.tracks.frames.push(Frame {
            frame: 10,
            t: 0.4,
            people: vec![(0, [5.0, 5.9]), (1, [5.0, 6.1])],
        });
        let samples = [(0.0, [5.0, 5.0]), (0.4, [5.0, 5.0])];
        // Frame 0: one within 1 m; frame 1: one within 1 m (0.9), one not (1.1).
        assert!((exposure(&scene, &samples, 1.0) - 0.8).abs() < 1e-12);
        assert!((exposure(&scene, &samples, 2.5) - 1.6).abs() < 1e-12);
        assert_eq!(exposure(&scene, &samples[..1], 1.0), 0.4);
    }
}
