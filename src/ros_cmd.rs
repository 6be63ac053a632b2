//! `amg ros`: the live session as a ROS 2 node named `amg`, on the pure-Rust ros2-client
//! (RustDDS): no ROS install. It takes crowd/free answers as points and goals as poses,
//! and publishes the fused cost map as a nav2 costmap-filter mask, the crowd mean and the
//! route. Everything it computes is the engine's `Session` (through `amg live`'s setup)
//! and `amg_ros`'s encoders; this file moves messages.

use crate::live_cmd::{LiveArgs, open_session};
use crate::live_rpc::{Journal, NotTaken, take};
use crate::vlm_args::{Vlm, VlmArgs};
use amg_engine::observation::{Label, Observation};
use amg_engine::plan::{Cell, cell_of};
use amg_engine::session::{Rejection, Session};
use amg_engine::{Endpoint, GridSpec};
use amg_label::camera::{CameraEvent, CameraLoop, CameraOptions, Image};
use amg_label::trajectory::Pose;
use amg_ros::{self as ros, msg};
use anyhow::{Result, anyhow};
use clap::{Args, ValueEnum};
use ros2_client::qos::{Durability, History, WhenFull};
use ros2_client::{
    Context, MessageTypeName, Name, Node, NodeName, NodeOptions, Publisher, QosProfile,
    Subscription,
};
use serde::Serialize;
use serde::de::DeserializeOwned;
use std::time::{Duration, Instant};

/// The live session as a ROS 2 node (`/amg`): answers in, cost map and routes out.
///
/// In: `geometry_msgs/PointStamped` answers on /amg/crowd and /amg/free (RViz's "Publish
/// Point" sends the same type), goals as `geometry_msgs/PoseStamped` on /goal_pose, the
/// robot's pose on --pose. Out: /amg/costmap (`nav_msgs/OccupancyGrid`, the fused cost as
/// a nav2 costmap-filter mask, v = round(c·100/254), −1 unknown, row 0 at the bottom) with
/// /amg/costmap_filter_info (`nav2_msgs/CostmapFilterInfo`: keepout, base 0, multiplier
/// 1), both reliable and transient-local as map_server's; /amg/costmap_updates
/// (`map_msgs/OccupancyGridUpdate`): each change's window at once, the full grid following
/// at most --publish-rate Hz;
/// /amg/crowd_mean (the GP mean, 0–100); /amg/plan (`nav_msgs/Path`). Bad input is logged
/// and dropped; the node goes on.
#[derive(Args, Debug)]
#[command(after_long_help = "\
Topics (node /amg, frame --frame):
  in   /amg/crowd, /amg/free  geometry_msgs/PointStamped (an answer; stamp = its time)
  in   /goal_pose             geometry_msgs/PoseStamped (RViz's 2D Goal Pose)
  in   --pose                 PoseWithCovarianceStamped (amcl) or nav_msgs/Odometry
  in   --camera               sensor_msgs/CompressedImage, asked every --spacing m (--vlm)
  out  /amg/costmap           nav_msgs/OccupancyGrid: the fused cost as a nav2 filter mask,
                              v = round(c*100/254), -1 unknown, row 0 at the bottom; latched
  out  /amg/costmap_filter_info  nav2_msgs/CostmapFilterInfo (keepout, base 0, multiplier 1)
  out  /amg/costmap_updates   map_msgs/OccupancyGridUpdate: each change's window, at once
  out  /amg/crowd_mean        nav_msgs/OccupancyGrid: the GP mean 0-100, for RViz
  out  /amg/plan              nav_msgs/Path from the pose to the goal
  out  /amg/camera/crowd, /amg/camera/free  PointStamped: the camera's answers, placed
nav2: add a nav2_costmap_2d::KeepoutFilter with filter_info_topic /amg/costmap_filter_info
to the costmap's filters (README: \"On a ROS 2 robot\"). Ctrl-C stops the node (status 0);
every accepted answer is already in --journal.")]
pub(crate) struct RosArgs {
    #[command(flatten)]
    live: LiveArgs,

    /// The map frame: answers and goals in any other frame are refused (logged).
    #[arg(long, value_name = "F", default_value = "map")]
    frame: String,

    /// The robot's pose topic, the start of every route.
    #[arg(long, value_name = "TOPIC", default_value = "/amcl_pose")]
    pose: String,

    /// The pose topic's type: amcl's `geometry_msgs/PoseWithCovarianceStamped`, or
    /// `nav_msgs/Odometry`. Its frame must be the map frame (--frame).
    #[arg(long, value_enum, default_value_t = PoseType::Amcl)]
    pose_type: PoseType,

    /// The front camera (`sensor_msgs/CompressedImage`, subscribed best-effort as camera
    /// drivers publish): the paper's loop. Every --spacing metres of travel (by --pose) a
    /// frame goes to --vlm with the paper's prompt, as `amg label` asks (retries, cache);
    /// its answer is placed --look-ahead metres ahead of the pose at the image's stamp and
    /// enters the map as an answer on /amg/crowd or /amg/free would, also published on
    /// /amg/camera/crowd or /amg/camera/free. Requests run beside the node, never in its
    /// way; a model that fails every retry holds its frame and asks again after --max-wait.
    #[arg(long, value_name = "TOPIC", requires = "vlm")]
    camera: Option<String>,

    /// Which model answers the camera's frames (with --camera).
    #[arg(long, value_enum, requires = "camera")]
    vlm: Option<Vlm>,

    #[command(flatten)]
    vlm_args: VlmArgs,

    /// Full grids at most this often, Hz (nav2's costmap publisher: 1), and only after a
    /// change; each change goes out at once as an update of its window. A 4096² grid is
    /// 16.8 MB: it took 43.8 s to a Cyclone DDS subscriber at its default receive buffer,
    /// 0.75 s at 4 MB (BENCHMARKS.md), where an update took 15 ms.
    #[arg(long, value_name = "HZ", default_value_t = 1.0)]
    publish_rate: f64,
}

#[derive(Clone, Copy, Debug, PartialEq, ValueEnum)]
enum PoseType {
    /// geometry_msgs/PoseWithCovarianceStamped.
    Amcl,
    /// nav_msgs/Odometry.
    Odom,
}

/// map_server's QoS: reliable, transient-local, keep the last 1.
fn latched() -> QosProfile {
    QosProfile::publisher_default()
        .reliability_reliable(WhenFull::DEFAULT)
        .durability(Durability::TransientLocal)
        .history(History::KeepLast { depth: 1 })
}

/// Inputs: reliable, volatile, keep the last 10.
fn input() -> QosProfile {
    QosProfile::publisher_default()
        .reliability_reliable(WhenFull::DEFAULT)
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 10 })
}

/// Answers: reliable, volatile, keep the last 10,000 — what arrives while the node is busy
/// (a long update, a burst from a fleet) waits to be taken rather than being overwritten
/// (at 10, a burst of 200 lost 127 of them); 10,000 answers are ~1 MB.
fn answers_qos() -> QosProfile {
    QosProfile::publisher_default()
        .reliability_reliable(WhenFull::DEFAULT)
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 10_000 })
}

/// Sensors (camera, pose): best effort, volatile, keep the last 5, as camera drivers
/// publish; it also matches a reliable publisher.
fn sensor() -> QosProfile {
    QosProfile::publisher_default()
        .reliability_best_effort()
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 5 })
}

fn name(full: &str) -> Result<Name> {
    Name::parse(full).map_err(|e| anyhow!("topic {full}: {e:?}"))
}

fn publisher<M: Serialize>(
    node: &mut Node,
    topic: &str,
    (pkg, ty): (&str, &str),
    qos: QosProfile,
) -> Result<Publisher<M>> {
    let t = node
        .create_topic(&name(topic)?, MessageTypeName::new(pkg, ty), &qos)
        .map_err(|e| anyhow!("topic {topic}: {e:?}"))?;
    node.create_publisher::<M>(&t, None)
        .map_err(|e| anyhow!("publisher {topic}: {e:?}"))
}

fn subscription<M: 'static>(
    node: &mut Node,
    topic: &str,
    (pkg, ty): (&str, &str),
    qos: QosProfile,
) -> Result<Subscription<M>> {
    let t = node
        .create_topic(&name(topic)?, MessageTypeName::new(pkg, ty), &qos)
        .map_err(|e| anyhow!("topic {topic}: {e:?}"))?;
    node.create_subscription::<M>(&t, None)
        .map_err(|e| anyhow!("subscription {topic}: {e:?}"))
}

/// Every message waiting on `sub`; a sample that does not deserialize is logged.
fn drain<M: 'static + DeserializeOwned>(sub: &Subscription<M>, topic: &str) -> Vec<M> {
    let mut out = Vec::new();
    loop {
        match sub.take() {
            Ok(Some((m, _))) => out.push(m),
            Ok(None) => return out,
            Err(e) => {
                say!("amg ros: {topic}: a message that does not read: {e:?}");
                return out;
            }
        }
    }
}

/// What the node holds besides the session.
struct Amg {
    session: Session,
    layer: usize,
    journal: Option<Journal>,
    frame: String,
    pose: Option<[f64; 2]>,
    goal: Option<[f64; 2]>,
    route: Option<Vec<Cell>>,
}

impl Amg {
    fn header(&self, stamp: msg::Time) -> msg::Header {
        msg::Header {
            stamp,
            frame_id: self.frame.clone(),
        }
    }

    /// An answer from a point on `topic`, or why not.
    fn answer(&self, m: &msg::PointStamped, label: Label, topic: &str) -> Result<Observation> {
        if m.header.frame_id != self.frame {
            return Err(anyhow!(
                "{topic}: a point in frame `{}`, not the map frame `{}`: dropped",
                m.header.frame_id,
                self.frame
            ));
        }
        let (x, y) = (m.point.x, m.point.y);
        let t = m.header.stamp.secs();
        let a = Observation::labelled(x, y, label, Some(t));
        if let Some(r) = self.session.check_answer(self.layer, &a)? {
            let why = match r {
                Rejection::NotFinite => format!("({x}, {y}): {r}"),
                _ => r.to_string(),
            };
            return Err(anyhow!("{topic}: an answer dropped: {why}"));
        }
        Ok(a)
    }

    /// Plans from the pose to the goal; the route, or why not.
    fn replan(&mut self) -> Result<Option<Vec<Cell>>> {
        let (Some(start), Some(goal)) = (self.pose, self.goal) else {
            return Ok(None);
        };
        let spec = *self.session.spec();
        let s = cell_of(&spec, start, Endpoint::Start)?;
        let g = cell_of(&spec, goal, Endpoint::Goal)?;
        Ok(Some(self.session.plan_cells(s, g)?.cells))
    }
}

fn now() -> msg::Time {
    let t = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64());
    msg::Time::from_secs(t)
}

pub(crate) fn run(args: &RosArgs) -> Result<()> {
    if !(args.publish_rate.is_finite() && args.publish_rate > 0.0) {
        anyhow::bail!(
            "--publish-rate must be a positive number of Hz, got {}",
            args.publish_rate
        );
    }
    let built = ros2_client::COMPILED_ROS_DISTRO;
    if let Ok(distro) = std::env::var("ROS_DISTRO")
        && distro != built.as_str()
        && distro != "rolling"
    {
        say!(
            "amg ros: warning: ROS_DISTRO is {distro}, and this amg speaks ROS 2 {built}{}",
            if distro == "humble" {
                " (for Humble build it with --features ros-humble)"
            } else {
                ""
            }
        );
    }
    let (session, layer, journal) = open_session(&args.live, "amg ros")?;
    let spec: GridSpec = *session.spec();
    // The model flags are checked (and the cache opened) before DDS announces the node.
    let mut camera = match args.vlm {
        Some(vlm) => {
            let v = &args.vlm_args;
            let opts = CameraOptions {
                spacing: v.spacing,
                look_ahead: v.look_ahead,
                max_side: v.max_side,
                concurrency: v.concurrency,
                cache: v.cache_path(),
                retry_pause: v.policy()?.max_delay,
                ..CameraOptions::default()
            };
            Some(CameraLoop::new(v.classifier(vlm)?, opts)?)
        }
        None => None,
    };
    let context = Context::new().map_err(|e| anyhow!("cannot start DDS: {e:?}"))?;
    let node_name = NodeName::new("/", "amg").map_err(|e| anyhow!("node name: {e:?}"))?;
    let mut node = context
        .new_node(node_name, NodeOptions::new())
        .map_err(|e| anyhow!("cannot create the node: {e:?}"))?;
    let costmap_pub = publisher::<msg::OccupancyGrid>(
        &mut node,
        "/amg/costmap",
        ("nav_msgs", "OccupancyGrid"),
        latched(),
    )?;
    let info_pub = publisher::<msg::CostmapFilterInfo>(
        &mut node,
        "/amg/costmap_filter_info",
        ("nav2_msgs", "CostmapFilterInfo"),
        latched(),
    )?;
    let updates_pub = publisher::<msg::OccupancyGridUpdate>(
        &mut node,
        "/amg/costmap_updates",
        ("map_msgs", "OccupancyGridUpdate"),
        input(),
    )?;
    let mean_pub = publisher::<msg::OccupancyGrid>(
        &mut node,
        "/amg/crowd_mean",
        ("nav_msgs", "OccupancyGrid"),
        latched(),
    )?;
    let plan_pub = publisher::<msg::Path>(&mut node, "/amg/plan", ("nav_msgs", "Path"), latched())?;
    let crowd_sub = subscription::<msg::PointStamped>(
        &mut node,
        "/amg/crowd",
        ("geometry_msgs", "PointStamped"),
        answers_qos(),
    )?;
    let free_sub = subscription::<msg::PointStamped>(
        &mut node,
        "/amg/free",
        ("geometry_msgs", "PointStamped"),
        answers_qos(),
    )?;
    let goal_sub = subscription::<msg::PoseStamped>(
        &mut node,
        "/goal_pose",
        ("geometry_msgs", "PoseStamped"),
        input(),
    )?;
    let amcl_sub = match args.pose_type {
        PoseType::Amcl => Some(subscription::<msg::PoseWithCovarianceStamped>(
            &mut node,
            &args.pose,
            ("geometry_msgs", "PoseWithCovarianceStamped"),
            sensor(),
        )?),
        PoseType::Odom => None,
    };
    let odom_sub = match args.pose_type {
        PoseType::Odom => Some(subscription::<msg::Odometry>(
            &mut node,
            &args.pose,
            ("nav_msgs", "Odometry"),
            sensor(),
        )?),
        PoseType::Amcl => None,
    };
    let camera_sub = match &args.camera {
        Some(topic) => Some(subscription::<msg::CompressedImage>(
            &mut node,
            topic,
            ("sensor_msgs", "CompressedImage"),
            sensor(),
        )?),
        None => None,
    };
    let camera_pubs = match &args.camera {
        Some(_) => Some((
            publisher::<msg::PointStamped>(
                &mut node,
                "/amg/camera/crowd",
                ("geometry_msgs", "PointStamped"),
                input(),
            )?,
            publisher::<msg::PointStamped>(
                &mut node,
                "/amg/camera/free",
                ("geometry_msgs", "PointStamped"),
                input(),
            )?,
        )),
        None => None,
    };
    say!(
        "amg ros: node /amg (ROS 2 {built}), {}×{} cells of {} m in frame `{}`; answers on /amg/crowd and /amg/free, goals on /goal_pose, pose on {}",
        spec.width(),
        spec.height(),
        spec.resolution(),
        args.frame,
        args.pose
    );
    if let (Some(topic), Some(vlm)) = (&args.camera, args.vlm) {
        say!(
            "amg ros: the camera on {topic}: a frame to the model ({}) every {} m of travel, its answer {} m ahead",
            vlm.to_possible_value()
                .map_or_else(String::new, |v| v.get_name().to_string()),
            args.vlm_args.spacing,
            args.vlm_args.look_ahead
        );
    }
    // Poses dropped, said once for each reason (they come tens a second).
    let mut said = std::collections::HashSet::new();
    let mut n = Amg {
        session,
        layer,
        journal,
        frame: args.frame.clone(),
        pose: None,
        goal: None,
        route: None,
    };
    let load_time = now();
    let period = Duration::from_secs_f64(1.0 / args.publish_rate);
    let mut last_full: Option<Instant> = None;
    let mut pending: Option<[usize; 4]> = None;
    let (mut first, mut stale) = (true, false);
    // Ctrl-C (or a SIGTERM) ends the loop; every accepted answer is already in the journal,
    // written and flushed one by one.
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let flag = stop.clone();
    ctrlc::set_handler(move || flag.store(true, std::sync::atomic::Ordering::SeqCst))
        .map_err(|e| anyhow!("cannot catch Ctrl-C: {e}"))?;
    while !stop.load(std::sync::atomic::Ordering::SeqCst) {
        // The camera's images and the poses, before the answers of this tick.
        if let (Some(sub), Some(cam)) = (&camera_sub, &mut camera) {
            for m in drain(sub, args.camera.as_deref().unwrap_or_default()) {
                cam.image(Image {
                    t: m.header.stamp.secs(),
                    data: m.data,
                });
            }
        }
        let poses: Vec<(msg::Header, msg::Pose)> = match (&amcl_sub, &odom_sub) {
            (Some(sub), _) => drain(sub, &args.pose)
                .into_iter()
                .map(|m| (m.header, m.pose.pose))
                .collect(),
            (_, Some(sub)) => drain(sub, &args.pose)
                .into_iter()
                .map(|m| (m.header, m.pose.pose))
                .collect(),
            _ => Vec::new(),
        };
        for (h, p) in poses {
            let (x, y) = (p.position.x, p.position.y);
            let why = if h.frame_id != n.frame {
                Some(format!(
                    "a pose in frame `{}`, not the map frame `{}`",
                    h.frame_id, n.frame
                ))
            } else if !(x.is_finite() && y.is_finite()) {
                Some("a pose that is not finite".to_string())
            } else {
                None
            };
            if let Some(why) = why {
                if said.insert(why.clone()) {
                    say!("amg ros: {}: {why}: dropped (said once)", args.pose);
                }
                continue;
            }
            n.pose = Some([x, y]);
            if let Some(cam) = &mut camera {
                cam.pose(Pose {
                    t: h.stamp.secs(),
                    x,
                    y,
                    yaw: p.orientation.yaw(),
                });
            }
        }
        // Answers: points, and the camera's.
        let mut accepted = Vec::new();
        for (sub, label, topic) in [
            (&crowd_sub, Label::Crowd, "/amg/crowd"),
            (&free_sub, Label::Free, "/amg/free"),
        ] {
            for m in drain(sub, topic) {
                match n.answer(&m, label, topic) {
                    Ok(a) => accepted.push(a),
                    Err(e) => say!("amg ros: {e:#}"),
                }
            }
        }
        let mut seen = Vec::new();
        for e in camera.as_mut().map(CameraLoop::poll).unwrap_or_default() {
            match e {
                CameraEvent::Notice(m) => say!("amg ros: camera: {m}"),
                CameraEvent::Answer {
                    observation: a,
                    tries,
                    latency,
                    cached,
                } => {
                    let how = if cached {
                        "from the cache".to_string()
                    } else {
                        format!("asked {tries}×, {:.2} s", latency.as_secs_f64())
                    };
                    let what = format!(
                        "{} at ({:.2}, {:.2}) from {} ({how})",
                        a.label.as_str(),
                        a.x,
                        a.y,
                        a.image.as_deref().unwrap_or("?")
                    );
                    match n.session.check_answer(n.layer, &a)? {
                        Some(r) => say!("amg ros: camera: {what}: dropped, {r}"),
                        None => {
                            say!("amg ros: camera: {what}");
                            seen.push(a.clone());
                            accepted.push(a);
                        }
                    }
                }
            }
        }
        let mut replan = false;
        // One by one, so that an answer the session refuses (a stamp a week from the
        // others, one it cannot hold) is dropped alone, with a line in the log; each held
        // (the layer brought up to date with it) before it is journalled.
        let mut kept = Vec::with_capacity(accepted.len());
        for a in accepted {
            match take(&mut n.session, n.layer, n.journal.as_mut(), vec![a.clone()]) {
                Ok(_) => kept.push(a),
                Err(e) => {
                    seen.retain(|s| s != &a);
                    say!(
                        "amg ros: an answer at ({}, {}) dropped: {}",
                        a.x,
                        a.y,
                        match &e {
                            NotTaken::Session(amg_engine::Error::Answer { rejection, .. }) => {
                                rejection.to_string()
                            }
                            NotTaken::Session(other) => other.to_string(),
                            NotTaken::Journal(path, e) =>
                                format!("the journal {}: {e}", path.display()),
                        }
                    );
                }
            }
        }
        if !kept.is_empty() {
            if let Some((crowd, free)) = &camera_pubs {
                for a in &seen {
                    let p = ros::point(
                        [a.x, a.y],
                        n.header(msg::Time::from_secs(a.t.unwrap_or(0.0))),
                    );
                    let r = match a.label {
                        Label::Crowd => crowd.publish(p),
                        Label::Free => free.publish(p),
                        Label::Unknown => Ok(()),
                    };
                    if let Err(e) = r {
                        say!("amg ros: /amg/camera: {e:?}");
                    }
                }
            }
            // The layers took the answers in `take`; this fuses them. An engine error here
            // (memory, the device) is logged and the node goes on: the answers are held,
            // and what was left to fuse is fused by the next update.
            match n
                .session
                .set_time(None)
                .and_then(|()| n.session.update(None).map(|r| r.dirty))
            {
                Ok(dirty) => {
                    if let Some(w) = dirty {
                        pending = Some(match pending {
                            Some(p) => [
                                p[0].min(w[0]),
                                p[1].max(w[1]),
                                p[2].min(w[2]),
                                p[3].max(w[3]),
                            ],
                            None => w,
                        });
                    }
                    replan = true;
                }
                Err(e) => say!("amg ros: updating the crowd layer: {e}"),
            }
        }
        // Goals.
        for g in drain(&goal_sub, "/goal_pose") {
            if g.header.frame_id != n.frame {
                say!(
                    "amg ros: /goal_pose: a goal in frame `{}`, not the map frame `{}`: dropped",
                    g.header.frame_id,
                    n.frame
                );
                continue;
            }
            n.goal = Some([g.pose.position.x, g.pose.position.y]);
            n.route = None;
            replan = true;
            if n.pose.is_none() {
                say!(
                    "amg ros: a goal, and no pose yet on {}: planned when one arrives",
                    args.pose
                );
            }
        }
        if n.pose.is_some() && n.goal.is_some() && n.route.is_none() {
            replan = true;
        }
        if replan {
            match n.replan() {
                Ok(Some(cells)) => {
                    if n.route.as_ref() != Some(&cells) {
                        let stamp = now();
                        let path = ros::path(&spec, &cells, n.header(stamp));
                        if let Err(e) = plan_pub.publish(path) {
                            say!("amg ros: /amg/plan: {e:?}");
                        }
                        n.route = Some(cells);
                    }
                }
                Ok(None) => {}
                Err(e) => {
                    say!("amg ros: no route, the goal dropped: {e:#}");
                    // Unreachable or outside: forget the goal rather than retry every tick.
                    n.goal = None;
                    n.route = None;
                }
            }
        }
        // The grids. A change goes out at once as an update of its window (small); the
        // full grids, which late joiners get (latched) and which a 4096² map makes 16 MB,
        // follow at most every `period`, and only when something changed since the last.
        let full = (first || stale || pending.is_some())
            && last_full.is_none_or(|t| t.elapsed() >= period);
        // The cost map read back once a tick, for the update and the full grid alike.
        let costs = if pending.is_some() || full {
            match n.session.cost_map() {
                Ok(c) => Some(c),
                Err(e) => {
                    // Logged, and tried again next tick (what changed stays pending).
                    say!("amg ros: the cost map: {e}");
                    None
                }
            }
        } else {
            None
        };
        if let Some(costs) = &costs
            && let Some(w) = pending.take()
        {
            if let Err(e) = updates_pub.publish(ros::cost_update(costs, w, n.header(now()))) {
                say!("amg ros: /amg/costmap_updates: {e:?}");
            }
            stale = true;
        }
        if let (true, Some(costs)) = (full, &costs) {
            let stamp = now();
            let layer = match n.session.layer(n.layer) {
                Ok(l) => l,
                Err(e) => {
                    say!("amg ros: the crowd layer: {e}");
                    std::thread::sleep(Duration::from_millis(20));
                    continue;
                }
            };
            costmap_pub
                .publish(ros::cost_mask(costs, n.header(stamp), load_time))
                .map_err(|e| anyhow!("/amg/costmap: {e:?}"))?;
            mean_pub
                .publish(ros::mean_grid(
                    &spec,
                    &layer.mean,
                    n.header(stamp),
                    load_time,
                ))
                .map_err(|e| anyhow!("/amg/crowd_mean: {e:?}"))?;
            if first {
                info_pub
                    .publish(ros::filter_info("/amg/costmap", n.header(stamp)))
                    .map_err(|e| anyhow!("/amg/costmap_filter_info: {e:?}"))?;
            }
            last_full = Some(Instant::now());
            (first, stale) = (false, false);
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    // The camera's requests in flight are abandoned with it.
    drop(camera);
    say!(
        "amg ros: stopped, {} answers held",
        n.session.answers(n.layer).map_or(0, |a| a.len())
    );
    Ok(())
}
