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
    /// almost nothing (0.004).
    #[arg(long, value_name = "L", allow_negative_numbers = true, default_value_t = GpHyper::default().length_scale)]
    pub(crate) length_scale: f64,

    /// σf², the prior variance of the crowd field. 0.25 is the largest variance a 0/1
    /// label can have (p = ½), so σ tops out at 0.5 far from every answer.
    #[arg(long, value_name = "S", allow_negative_numbers = true, default_value_t = GpHyper::default().signal_var)]
    pub(crate) signal_var: f64,

    /// σn², the noise variance of one answer. The VLM's answer flips near a crowd's edge
    /// (the paper's Discussion); 0.05 lets one lone crowd answer lift the mean to 0.83,
    /// not 1, and one contrary neighbour pull it down rather than flip it.
    #[arg(long, value_name = "N", allow_negative_numbers = true, default_value_t = GpHyper::default().noise_var)]
    pub(crate) noise_var: f64,

    /// m, the crowd value assumed where nothing was seen. 0, as in the paper: unexplored
    /// ground is free and cost appears only where a crowd was seen; 0.5 makes it uncertain.
    #[arg(long, value_name = "M", allow_negative_numbers = true, default_value_t = GpHyper::default().prior_mean)]
    pub(crate) prior_mean: f64,

    /// The kernel's time factor kt(Δt) on the answers' `t` (seconds): `static` (kt = 1,
    /// the paper's: an answer an hour old weighs as much as one a second old), `gaussian`
    /// (exp(−Δt²/2ℓt²)) or `exponential` (exp(−|Δt|/ℓt)). Every answer needs a `t` under
    /// the last two. Default gaussian: crowds move, and on the ETH/UCY pedestrian
    /// recordings (a NumPy model of this method: survey the first 60% of each recording,
    /// then drive start→goal pairs; exposure against the shortest route) a Gaussian
    /// factor took exposure from 0.65× (static) to 0.52× when planned once and 0.48×
    /// when replanned every 3 m, where the exponential factor reached 0.59×.
    #[arg(long, value_name = "static|gaussian|exponential", default_value = "gaussian", value_parser = parse_time_kernel)]
    pub(crate) time_kernel: TimeKernel,

    /// ℓt, the time scale of the time factor, seconds. 240 s: on the same recordings
    /// 240 s did better than 120 s (0.52× against 0.54× planned once, 0.48× against 0.52×
    /// replanned), about the time a crowd of pedestrians takes to disperse.
    #[arg(long, value_name = "S", allow_negative_numbers = true, default_value_t = gp::DEFAULT_TIME_SCALE)]
    pub(crate) time_scale: f64,

    /// Fit S, L and N (and ℓt under a time factor) by maximising the log marginal
    /// likelihood, starting from the values given: projected L-BFGS in log space with
    /// scikit-learn's bounds (1e-5 … 1e5 each), from that start and four others (L/4, 4L,
    /// N/10, 10N; and ℓt/4, 4ℓt), keeping the best.
    #[arg(long)]
    pub(crate) fit_hyper: bool,

    /// Predict with every observation at every cell. By default observations that
    /// provably change no cell's mean or standard deviation by more than --tolerance are
    /// skipped, tile by tile, which is exact to that bound and much faster.
    #[arg(long)]
    pub(crate) exact: bool,

    /// τ, the largest difference from the exact posterior allowed in μ and σ at any cell.
    #[arg(long, value_name = "TAU", allow_negative_numbers = true, default_value_t = gp::DEFAULT_TOLERANCE)]
    pub(crate) tolerance: f64,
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
            time_kernel: self.time_kernel,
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
