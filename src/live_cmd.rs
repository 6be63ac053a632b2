//! `amg live`: the engine's live session over JSON-RPC 2.0 on stdin/stdout, one JSON
//! object a line each way, responses in order and flushed, logs on stderr only. Methods:
//! `observe`, `plan`, `save`, `status` (the README has the protocol and a transcript).
//! Everything the session computes is the engine's `Session`; this file reads the command
//! line and opens it, `live_rpc` parses, calls and prints.

use crate::cost_cmd::{FusionArgs, parse_ratio};
use crate::gp_args::GpArgs;
use crate::live_rpc::{Journal, Live};
use amg_engine::formats as fmt;
use amg_engine::session::{self, LayerSpec, Session, SessionParams};
use anyhow::Result;
use clap::Args;
use std::path::PathBuf;

/// Keep a live crowd map and replan on it, answer by answer, over JSON-RPC 2.0 on stdio.
///
/// Reads one JSON-RPC request a line on stdin and writes one response a line on stdout,
/// in order, flushed; logs go to stderr. Methods: `observe` {"answers": [{"x", "y",
/// "label", "t"}, …]}, `plan` {"start": [x, y], "goal": [x, y], "t": T}, `save`
/// {"prefix": P}, `status`. Bad input never ends the session: it is answered with an
/// error (-32700 not JSON, -32600 not a request, -32601 unknown method, -32602 bad
/// params; 1001 an answer outside the map, 1002 a start or goal outside it, 1003 one that
/// is blocked, 1004 a goal that cannot be reached, 1005 files that cannot be written (or a
/// journal), 1006 an answer's time more than a week from the newest answer's, 1007 answers
/// the session cannot hold: memory, the device) and
/// nothing already accepted is lost. A request without an id is a notification: it is
/// carried out, and not answered. End of input ends the session with exit status 0.
#[derive(Args, Debug)]
#[command(after_long_help = "\
Protocol: JSON-RPC 2.0, one request object a line on stdin, one response a line on stdout
(in order, flushed); logs on stderr. End of input ends the session (exit 0).
  observe {\"answers\": [{\"x\", \"y\", \"label\", \"t\"}, ...]}
      -> accepted, answers held, ms
  plan {\"start\": [x, y], \"goal\": [x, y], \"t\": T}
      -> route [[x, y], ...], cost, length, t, ms per stage
  save {\"prefix\": P}
      -> the files: P_crowd_mean.npy, ... (as amg map), P_cost.yaml/.pgm/.png (as amg cost)
  status
      -> answers held, cells, backend, prediction time, dirty window, timings
Errors: -32700 not JSON, -32600 not a request, -32601 unknown method, -32602 bad params;
1001 answer outside the map, 1002 start/goal outside, 1003 blocked, 1004 unreachable
(data.cell = [row, col]), 1005 cannot write (files, the journal: the answers not taken),
1006 an answer's t more than a week from the newest answer's (data: index, t, newest,
limit; send \"accept_time_jump\": true with the observe that means it), 1007 answers the
session cannot hold (memory, the device). A request without id is a notification.
Each new answer extends the GP's factor by one row and updates the layer, the cost map and
the planner in the window it changes (README: \"The live session\").")]
pub(crate) struct LiveArgs {
    /// Geometric map: a map_server YAML (+ PGM/PNG) or a Moving AI .map (1 m cells).
    #[arg(long, value_name = "MAP.yaml")]
    map: PathBuf,

    #[command(flatten)]
    fusion: FusionArgs,

    #[command(flatten)]
    gp: GpArgs,

    /// Fusion weights geometric:crowd. 1:2 by default: on the crowd replay (README, "Real
    /// crowds") a crowd weight of 2 cut exposure to 0.69× the shortest route's at 1.075×
    /// its length, against 0.74× at 1.044× for the paper's 1:1 (which avoided its staged
    /// crowd; 9:1 neglected it); 4 gained nothing more (0.69×) for longer routes (1.099×).
    #[arg(long, value_name = "G:C", default_value_t = format!("1:{}", session::DEFAULT_CROWD_WEIGHT))]
    weights: String,

    /// Take answers whatever their time. By default an answer whose `t` lies more than a
    /// week from the newest answer's, ahead or behind (nanoseconds read as seconds, another
    /// clock), is refused: under a time kernel it would move the session's clock there and
    /// forget every earlier answer. A client that means one jump sends `"accept_time_jump":
    /// true` with that `observe` instead.
    #[arg(long)]
    pub(crate) accept_time_jump: bool,

    /// Append every accepted answer to FILE (the observations CSV, with `t`), flushed one
    /// by one; a session started on an existing journal replays it first, so a session
    /// that was killed restarts with every answer it had.
    #[arg(long, value_name = "FILE")]
    journal: Option<PathBuf>,

    #[command(flatten)]
    backend: crate::backend::BackendArgs,
}

/// The session `amg live` (and `amg ros`) keeps: the map, one crowd layer with the GP
/// flags, the fusion weights, and the journal replayed into it. `who` names the command in
/// the log.
pub(crate) fn open_session(
    args: &LiveArgs,
    who: &str,
) -> Result<(Session, usize, Option<Journal>)> {
    let hyper = args.gp.hyper();
    hyper.validate()?;
    let ratio = parse_ratio(&args.weights, 1)?;
    let occ = fmt::read_geometric_map(&args.map)?;
    let params = SessionParams {
        inflation: Some(args.fusion.inflation()),
        geometric_weight: ratio[0],
        risk: args.fusion.risk,
        ..Default::default()
    };
    let mut session = Session::new(&occ, params, args.backend.open()?)?;
    let layer = session.add_gp_layer(LayerSpec {
        name: "crowd".into(),
        weight: ratio[1],
        hyper,
        fit_hyper: args.gp.fit_hyper,
        mode: args.gp.mode(),
        method: args.gp.method,
    });
    session.set_weights(ratio[0], &ratio[1..])?;
    let journal = match &args.journal {
        Some(path) => Some(Journal::open_and_replay(&mut session, layer, path, who)?),
        None => None,
    };
    // After the replay: what the journal holds was accepted once, jumps and all.
    if !args.accept_time_jump {
        session.set_time_jump_limit(Some(session::DEFAULT_TIME_JUMP_S))?;
    }
    Ok((session, layer, journal))
}

pub(crate) fn run(args: &LiveArgs) -> Result<()> {
    let (session, layer, journal) = open_session(args, "amg live")?;
    let spec = *session.spec();
    say!(
        "amg live: {}×{} cells of {} m, backend {}; reading JSON-RPC requests from stdin",
        spec.width(),
        spec.height(),
        spec.resolution(),
        session.backend().0
    );
    let mut live = Live::new(session, layer, journal);
    live.serve(&mut std::io::stdin().lock(), &mut std::io::stdout().lock())
}
