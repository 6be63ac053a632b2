//! The crowd layer's GP flags, shared by `amg map` and `amg live`: the spatial kernel, the
//! time factor, the fit of the hyperparameters and the compact path's tolerance.

use amg_engine::gp::{self, GpHyper, PredictMode};
use amg_engine::kernel::TimeKernel;
use clap::Args;

/// The GP's hyperparameters and prediction flags.
#[derive(Args, Debug, Clone)]
pub(crate) struct GpArgs {
    /// ℓ, the RBF length scale in metres. 3 m because answers come every 3 m: neighbouring
    /// answers then reinforce each other (kernel 0.61 at 3 m) while one 10 m away carries
    /// almost nothing (0.004). On the crowd replay (README, "Real crowds") 3 m gave 0.69×
    /// the shortest route's exposure; 1.5 m 0.77×, 5 m 0.87×, 8 m 0.93×.
    #[arg(long, value_name = "L", allow_negative_numbers = true, default_value_t = GpHyper::default().length_scale)]
    pub(crate) length_scale: f64,

    /// σf², the prior variance of the crowd field. 0.25 is the largest variance a 0/1
    /// label can have (p = ½), so σ tops out at 0.5 far from every answer.
    #[arg(long, value_name = "S", allow_negative_numbers = true, default_value_t = GpHyper::default().signal_var)]
    pub(crate) signal_var: f64,

    /// σn², the noise variance of one answer. The VLM's answer flips near a crowd's edge
    /// (the paper's Discussion); 0.05 lets one lone crowd answer lift the mean to 0.83,
    /// not 1, and one contrary neighbour pull it down rather than flip it. On the crowd
    /// replay: 0.69× exposure; 0.02 0.70×, 0.1 0.72×, 0.25 0.79×, 0.5 0.82×.
    #[arg(long, value_name = "N", allow_negative_numbers = true, default_value_t = GpHyper::default().noise_var)]
    pub(crate) noise_var: f64,

    /// m, the crowd value assumed where nothing was seen. 0, as in the paper: unexplored
    /// ground is free and cost appears only where a crowd was seen; 0.5 makes it uncertain.
    #[arg(long, value_name = "M", allow_negative_numbers = true, default_value_t = GpHyper::default().prior_mean)]
    pub(crate) prior_mean: f64,

    /// The kernel's time factor kt(Δt) on the answers' `t` (seconds): `static` (kt = 1,
    /// the paper's: an answer an hour old weighs as much as one a second old), `gaussian`
    /// (exp(−Δt²/2ℓt²)) or `exponential` (exp(−|Δt|/ℓt)). Every answer needs a `t` under
    /// the last two. Default gaussian: on the crowd replay (README, "Real crowds": the
    /// ETH/UCY pedestrians; a robot surveys the first 60% of each recording, then drives
    /// start→goal pairs answering every 3 m; exposure against the shortest route, mean
    /// over the three scenes the defaults were chosen on) it reached 0.69× at 1.075× the
    /// length, the static kernel 0.70× (within the ±0.04 noise: crowds here keep their
    /// paths for minutes) and the exponential 0.90×; a Gaussian forgets what a static map
    /// would keep forever. `amg map` given no flag and answers none of which has a `t`
    /// makes a static layer (and says so).
    #[arg(long, value_name = "static|gaussian|exponential", value_parser = parse_time_kernel)]
    pub(crate) time_kernel: Option<TimeKernel>,

    /// ℓt, the time scale of the time factor, seconds. 480 s: on the crowd replay 480 s
    /// reached 0.69× exposure, 240 s 0.75×, 120 s 0.89×, 60 s 0.95×: an answer carries
    /// where people walk for minutes, and forgetting it sooner costs more than it gains.
    #[arg(long, value_name = "S", allow_negative_numbers = true, default_value_t = gp::DEFAULT_TIME_SCALE)]
    pub(crate) time_scale: f64,

    /// Fit S, L and N (and ℓt under a time factor) by maximising the log marginal
    /// likelihood, starting from the values given: projected L-BFGS in log space with
    /// scikit-learn's bounds (1e-5 … 1e5 each), from that start and four others (L/4, 4L,
    /// N/10, 10N; and ℓt/4, 4ℓt), keeping the best. Off by default: on the crowd replay
    /// the fit (to the survey's answers at departure) left exposure at 0.91× against the
    /// fixed defaults' 0.69× (the likelihood favours a smooth map that routes avoid less).
    #[arg(long)]
    pub(crate) fit_hyper: bool,

    /// Predict with every observation at every cell. By default observations that
    /// provably change no cell's mean or standard deviation by more than --tolerance are
    /// skipped, tile by tile, which is exact to that bound and much faster.
    #[arg(long)]
    pub(crate) exact: bool,

    /// τ, the largest difference from the exact posterior allowed in μ and σ at any cell
    /// (in μ and σ² for the local model).
    #[arg(long, value_name = "TAU", allow_negative_numbers = true, default_value_t = gp::DEFAULT_TOLERANCE)]
    pub(crate) tolerance: f64,

    /// How to fit the layer: `dense`, the exact GP (a Cholesky of every answer: O(n³)
    /// time, 16n² bytes: 20,000 answers take minutes and 10 GB); `local`, a sparse
    /// factor of the covariance truncated where the kernel is below 1e-15 and its
    /// selected inverse (time and memory grow with the answers near each place), within
    /// a bound of the exact GP that it computes and reports (the layer's YAML, `bounds`);
    /// `auto`, dense up to 4096 answers and local beyond (dense with --fit-hyper).
    #[arg(long = "gp-method", value_name = "auto|dense|local", default_value = "auto", value_parser = parse_method)]
    pub(crate) method: gp::FitMethod,
}

fn parse_method(s: &str) -> Result<gp::FitMethod, String> {
    s.parse().map_err(|e: amg_engine::Error| e.to_string())
}

fn parse_time_kernel(s: &str) -> Result<TimeKernel, String> {
    s.parse().map_err(|e: amg_engine::Error| e.to_string())
}

impl GpArgs {
    /// The hyperparameters as given (the start of a fit with --fit-hyper).
    pub(crate) fn hyper(&self) -> GpHyper {
        GpHyper {
            signal_var: self.signal_var,
            length_scale: self.length_scale,
            noise_var: self.noise_var,
            prior_mean: self.prior_mean,
            time_kernel: self.time_kernel.unwrap_or(gp::DEFAULT_TIME_KERNEL),
            time_scale: self.time_scale,
        }
    }

    /// The prediction mode: exact, or compact to --tolerance.
    pub(crate) fn mode(&self) -> PredictMode {
        if self.exact {
            PredictMode::Exact
        } else {
            PredictMode::Compact {
                tolerance: self.tolerance,
            }
        }
    }
}

/// The hint the CLI adds to an answer without time under a time kernel.
pub(crate) const MISSING_TIME_HINT: &str =
    "give every answer a `t` column, or pass --time-kernel static for answers without time";
