//! The evaluation of the paper's Sec. V: a grid of (scenario) x (association)
//! x (initialisation) x (particles) x (seed) runs, each a fresh simulation of
//! the scenario (`sim::scenarios`) through Algorithm 1 in memory, summarised
//! as in Table I (NP particles, PE / OE position and orientation error
//! averaged over all frames, UT update time), with the per-frame errors kept
//! for Fig. 6 (RMSE per iteration across repetitions). No I/O: `cli::eval`
//! writes the files.
//!
//! Grids are enumerated in a fixed order, so `shard::slice(.., i, n)` (every n-th cell
//! from i) is a deterministic slice and merged shards equal the whole grid
//! (timing fields aside: results do not depend on thread count).

pub mod alias;
pub mod kidnap;
pub mod mapping;
mod run;
pub mod runs;
pub mod study;
mod summary;
pub mod table;

pub use kidnap::kidnap_pose;
pub use run::{filter_frames, run_cell, run_cell_in, run_cell_with};
pub use summary::{ColumnSummary, RmseCurve, ScalingRow, groups, rmse_per_iteration, scaling_point, summarise};

use serde::{Deserialize, Serialize};

use crate::filter::{Association, FilterParams, Init, Preset, Technique};
// `study` takes `Spread` from here (`super::Spread`).
use crate::stats::Spread;

/// Why a cell, a study or a merge cannot be run.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error(transparent)]
    Sim(#[from] crate::sim::SimError),
    #[error(transparent)]
    Model(#[from] crate::model::ModelError),
    #[error(transparent)]
    Filter(#[from] crate::filter::FilterError),
    #[error(transparent)]
    Likelihood(#[from] crate::likelihood::LikelihoodError),
    #[error(transparent)]
    Motion(#[from] crate::motion::InvalidSample),
    #[error(transparent)]
    Mapping(#[from] crate::mapping::MappingError),
    /// A cell this study cannot run (what it needs, or why not).
    #[error("{0}")]
    Cell(String),
    /// Shards that do not merge into one grid.
    #[error("{0}")]
    Merge(String),
}

/// Which filter a run uses: the paper's Algorithm 1 (`plain`), semloc's
/// default mix (`adaptive`, `filter::FilterParams::adaptive`), that mix
/// with one technique off (the ablation) or with the tempered search, or an
/// oracle (no filter).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Filter {
    #[default]
    Plain,
    Adaptive,
    NoArea,
    NoProposal,
    NoAugmented,
    NoKld,
    NoCheck,
    /// The default with a tempered search (`FilterParams::SEARCH_TEMPERING`; not in the study).
    Tempered,
    /// A plain reference implementation of the paper (`FilterParams::reference`).
    Reference,
    /// No filter: the copy of the true path the exact alias posterior favours (`alias`).
    AliasOracle,
    /// No filter: the kidnapping's clairvoyant detector (`kidnap`), knowing both poses.
    KidnapOracle,
}

impl Filter {
    /// The global-localization study's filters: the default, the paper's, and each technique off in turn.
    pub const STUDY: [Filter; 7] = [
        Filter::Adaptive,
        Filter::Plain,
        Filter::NoArea,
        Filter::NoProposal,
        Filter::NoAugmented,
        Filter::NoKld,
        Filter::NoCheck,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Filter::Plain => "plain",
            Filter::Adaptive => "adaptive",
            Filter::NoArea => "adaptive without area prior",
            Filter::NoProposal => "adaptive without proposals",
            Filter::NoAugmented => "adaptive without augmented MCL",
            Filter::NoKld => "adaptive without KLD",
            Filter::NoCheck => "adaptive without predictive check",
            Filter::Tempered => "adaptive with tempered search",
            Filter::Reference => "plain reference",
            Filter::AliasOracle => "exact alias posterior (oracle)",
            Filter::KidnapOracle => "likelihood ratio knowing both poses (oracle)",
        }
    }

    /// No filter runs: an oracle that knows the truth.
    pub fn is_oracle(self) -> bool {
        matches!(self, Filter::AliasOracle | Filter::KidnapOracle)
    }

    /// The filter settings with at most `particles` particles (`None` for an oracle).
    pub fn params(self, particles: usize) -> Option<FilterParams> {
        let a = Preset::Adaptive.params(particles);
        Some(match self {
            Filter::AliasOracle | Filter::KidnapOracle => return None,
            Filter::Plain => Preset::Plain.params(particles),
            Filter::Adaptive => a,
            Filter::NoArea => a.without(Technique::AreaPrior),
            Filter::NoProposal => a.without(Technique::Proposal),
            Filter::NoAugmented => a.without(Technique::Augmented),
            Filter::NoKld => a.without(Technique::Kld),
            Filter::NoCheck => a.without(Technique::Check),
            Filter::Tempered => FilterParams { search_tempering: Some(FilterParams::SEARCH_TEMPERING), ..a },
            Filter::Reference => Preset::Reference.params(particles),
        })
    }
}

/// One column of Table I: association, initialisation, particle count (and filter).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct Column {
    pub association: Association,
    pub init: Init,
    pub particles: usize,
    #[serde(default, skip_serializing_if = "is_plain")]
    pub filter: Filter,
}

fn is_plain(f: &Filter) -> bool {
    *f == Filter::Plain
}

impl Column {
    /// `RFS(G)`, `MLD(L)`, ... (the paper's plain filter).
    pub fn plain(association: Association, init: Init, particles: usize) -> Self {
        Self { association, init, particles, filter: Filter::Plain }
    }

    /// `RFS(G)`, `MLD(L)`, ..., then the filter unless plain.
    pub fn label(&self) -> String {
        let a = match self.association {
            Association::Mld => "MLD",
            Association::Rfs => "RFS",
        };
        let i = match self.init {
            Init::Local => "L",
            Init::Global => "G",
        };
        match self.filter {
            Filter::Plain => format!("{a}({i})"),
            f => format!("{a}({i}) {}", f.name()),
        }
    }
}

/// One run of the grid.
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct Cell {
    pub scenario: String,
    pub column: Column,
    pub seed: u64,
    /// The robot is teleported at this camera frame ([`kidnap_pose`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kidnap_frame: Option<usize>,
}

/// Scenarios of the sim-to-real study (`semloc eval --realistic-seeds`):
/// each as the model draws it and with the realistic preset.
pub const REALISTIC_SCENARIOS: [&str; 6] =
    ["hallway", "hallway-realistic", "fig4", "fig4-realistic", "office", "office-realistic"];

/// Scenarios of the global-localization study (`semloc eval --global-seeds`).
pub const GLOBAL_SCENARIOS: [&str; 4] = ["hallway", "fig4", "fig9", "office"];
/// The kidnapping study (`semloc eval --kidnap-seeds`): scenario, camera
/// frame of the kidnapping, frames per run.
pub const KIDNAP: (&str, usize, usize) = ("fig4", 150, 300);

/// Table I's columns for a scenario, with the paper's particle counts
/// (hallway stands for its real-robot column).
pub fn table1_columns(scenario: &str) -> Vec<Column> {
    let (g, big) = match scenario {
        "hallway" => (3000, 40_000),
        "fig9" => (24_000, 100_000),
        _ => (5000, 100_000),
    };
    let c = Column::plain;
    vec![
        c(Association::Mld, Init::Local, 500),
        c(Association::Mld, Init::Global, g),
        c(Association::Mld, Init::Global, big),
        c(Association::Rfs, Init::Local, 500),
        c(Association::Rfs, Init::Global, g),
    ]
}

/// Every cell of `scenarios` x `columns(scenario)` x `seeds`, in a fixed order.
pub fn grid(scenarios: &[String], columns: impl Fn(&str) -> Vec<Column>, seeds: &[u64]) -> Vec<Cell> {
    let mut cells = Vec::new();
    for s in scenarios {
        for column in columns(s) {
            for &seed in seeds {
                cells.push(Cell { scenario: s.clone(), column, seed, kidnap_frame: None });
            }
        }
    }
    cells
}

/// What one run gives.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CellResult {
    pub cell: Cell,
    pub frames: usize,
    /// Position error (m) and orientation error (deg) averaged over all frames (Table I's PE, OE).
    pub pe_m: f64,
    pub oe_deg: f64,
    /// First frame of 10 consecutive frames under 1 m (`replay::divergence`).
    pub convergence_frame: Option<u64>,
    /// Seconds from the recording's start to the last of those 10 frames.
    #[serde(default)]
    pub converged_by_s: Option<f64>,
    /// Position RMSE (m) from the convergence frame on.
    #[serde(default)]
    pub rmse_after_convergence_m: Option<f64>,
    /// First frame the filter itself reported converged, and the frames it reported itself lost.
    #[serde(default)]
    pub self_converged_frame: Option<u64>,
    #[serde(default)]
    pub lost_frames: Vec<u64>,
    /// Frames where the filter stopped reporting itself converged (to uncertain or lost).
    #[serde(default)]
    pub unconverged_frames: Vec<u64>,
    /// First frames of the divergences after a convergence (3 frames over 2 m, `replay::divergence`).
    #[serde(default)]
    pub diverged_frames: Vec<u64>,
    /// Kidnapped runs: the first frame of 10 under 1 m after the kidnapping,
    /// and seconds from the kidnapping to the last of those 10 frames.
    #[serde(default)]
    pub reconvergence_frame: Option<u64>,
    #[serde(default)]
    pub reconverged_after_s: Option<f64>,
    /// Mean particle count over the frames (KLD sampling varies it).
    #[serde(default)]
    pub mean_particles: f64,
    /// The kidnapping oracle's per-frame log-likelihood ratios (nats,
    /// `eval::kidnap::log_ratios`; empty for every other column).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub log_ratios_nats: Vec<f64>,
    /// Per-frame errors (m, deg), for Fig. 6.
    pub position_errors_m: Vec<f64>,
    pub orientation_errors_deg: Vec<f64>,
    /// Timing: median and mean filter step (ms). Differ run to run.
    pub ut_median_ms: f64,
    pub ut_mean_ms: f64,
}

impl CellResult {
    /// The result without its timing fields (for comparing runs).
    pub fn without_timing(&self) -> Self {
        Self { ut_median_ms: 0.0, ut_mean_ms: 0.0, ..self.clone() }
    }
}

#[cfg(test)]
mod tests;
