//! The settings `semloc replay` and `semloc batch` share: how a recording is
//! replayed (the filter, its parameters, the sources, what the `.rrd` holds).

use std::path::PathBuf;

use semloc::filter::{Association, Init, Preset, Technique};
use semloc::likelihood::LikelihoodMethod;
use semloc::viz::camera::Images;

/// How a recording is replayed: the settings `semloc replay` and `semloc
/// batch` share (an entry's own configuration file wins over `--config`).
#[derive(Debug, Clone, clap::Args)]
pub struct Settings {
    /// Configuration JSON (default: the recording's `semloc` metadata, else the defaults).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Particles (with the adaptive filter's KLD sampling: the most it uses).
    #[arg(long, default_value_t = semloc::filter::DEFAULT_PARTICLES)]
    pub particles: usize,
    /// Where the particles start: over the whole map, or around --initial-pose.
    #[arg(long, default_value_t = Init::Global, value_parser = super::choice::<Init>())]
    pub init: Init,
    /// Data association: random finite sets (eq. 8) or maximum-likelihood (the paper's baseline).
    #[arg(long, default_value_t = Association::Rfs, value_parser = super::choice::<Association>())]
    pub association: Association,
    /// Filter preset: adaptive (semloc's default: Algorithm 1 plus the techniques of docs/filter.md), plain (the paper's Algorithm 1), recovery (plain plus augmented-MCL uniform resets),
    /// reference (a plain implementation of the paper: eq. (8) exact with --likelihood auto, noise on distance and heading, the weighted mean; use --particles 5000).
    #[arg(long, default_value_t = Preset::Adaptive, value_parser = super::choice::<Preset>())]
    pub filter: Preset,
    /// Switch techniques of the adaptive filter off: area, proposal, augmented, kld, check (comma-separated).
    #[arg(long, value_delimiter = ',', value_parser = super::choice::<Technique>())]
    pub without: Vec<Technique>,
    /// Take the map as exact, as the paper does: ignore its landmarks' covariance_m2, existence and
    /// landmark_defaults (docs/inexact-maps.md); --filter reference always does.
    #[arg(long)]
    pub map_exact: bool,
    /// Point estimate reported: cluster (the mean of the heaviest cluster) or mean (the weighted mean of all
    /// particles); default: the preset's (cluster, reference: mean).
    #[arg(long, value_parser = super::choice::<semloc::filter::PointEstimate>())]
    pub estimate: Option<semloc::filter::PointEstimate>,
    /// Temper a global search: the likelihood to this power in (0, 1] until the filter first reports itself converged (off by default; 0.5 helped the adaptive filter at 5K particles on fig4, not everywhere: see docs/filter.md, "The filter").
    #[arg(long)]
    pub search_tempering: Option<f64>,
    /// Seed of every random draw (particle streams are derived from it, the frame and the index).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Method of the set likelihood: auto, exact, gated, approximate, theorem1-ryser.
    #[arg(long, default_value_t = LikelihoodMethod::Auto, value_parser = super::choice::<LikelihoodMethod>())]
    pub likelihood: LikelihoodMethod,
    /// Particles logged per frame (the most probable).
    #[arg(long, default_value_t = 5000)]
    pub logged_particles: usize,
    /// Camera images in the .rrd: none, frames (the image of each detection frame, with the boxes and the
    /// landmarks projected) or all (every image).
    #[arg(long, default_value_t = Images::Frames, value_parser = super::choice::<Images>())]
    pub images: Images,
    /// The ground truth, the fault policy and the topics, as `semloc map` and `calibrate` read them.
    #[command(flatten)]
    pub truth: super::paired::TruthArgs,
}
