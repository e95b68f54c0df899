//! The likelihood of a whole detection set, eq. (5)-(8) and Theorem 1, and
//! the association marginals derived from it.
//!
//! `p(Z | Y_d(x), x) = e^{-lambda} sum over partial matchings pi of
//!   prod_{(i,j) in pi} p_d,i p_z(z_j | y_i, x) prod_{i unmatched} (1 - p_d,i)
//!   prod_{j unmatched} lambda kappa(z_j)`                               (8)
//!
//! with the special cases `n = 0` (eq. (5)) and `m = 0` (eq. (7) times
//! `e^{-lambda}`) falling out of the same sum. All results are natural
//! logarithms. The methods, selected by [`LikelihoodMethod`], all go through
//! [`log_likelihood`]:
//!
//! - `Theorem1Ryser`: the paper's `(n+m)`-square permanent, eq. (10), by Algorithm 2;
//! - `Exact`: dynamic programming over subsets of the smaller side (module `exact`);
//! - `Gated`: drop normalised weights `Q_ij` below `gate_cap / (n m)`, split the
//!   association graph into connected components, `Exact` on each; the relative
//!   error is at most the sum of the dropped `Q_ij` (reported, at most `gate_cap`);
//! - `Approximate`: like `Gated` but the Bethe permanent (module `bethe`) on every component;
//! - `Auto` (default): `Exact` outright when the smaller side has at most
//!   [`AUTO_DIRECT_MIN_SIDE`] elements (cheaper than finding components), else
//!   `Gated` with `Approximate` only for components whose smaller side exceeds
//!   `exact_max_min_side` (cost above `2^12 r c` by default).

mod bethe;
mod exact;
pub mod reference;
mod scaled;
pub mod theorem1;

use std::fmt;
use std::str::FromStr;

pub use bethe::{BetheParams, DOCUMENTED_MAX_LOG_ERROR as BETHE_DOCUMENTED_MAX_LOG_ERROR};
use exact::{Block, DpBuffers};
use scaled::{LogAccumulator, Scaled};

use crate::geometry::Pose2;
use crate::map::Landmark;
use crate::model::{AssociationTerms, ModelError, PreparedDetections, SensorModel};

/// Below or at this smaller-side size `Auto` runs `Exact` on the whole problem.
pub const AUTO_DIRECT_MIN_SIDE: usize = 4;

/// How eq. (8) is computed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum LikelihoodMethod {
    #[default]
    Auto,
    Exact,
    Gated,
    Approximate,
    Theorem1Ryser,
}

impl LikelihoodMethod {
    pub const ALL: [LikelihoodMethod; 5] =
        [Self::Auto, Self::Exact, Self::Gated, Self::Approximate, Self::Theorem1Ryser];

    /// The name used on the command line and in configuration files.
    pub fn name(self) -> &'static str {
        match self {
            Self::Auto => "auto",
            Self::Exact => "exact",
            Self::Gated => "gated",
            Self::Approximate => "approximate",
            Self::Theorem1Ryser => "theorem1-ryser",
        }
    }
}

impl fmt::Display for LikelihoodMethod {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for LikelihoodMethod {
    type Err = LikelihoodError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL.into_iter().find(|m| m.name() == s).ok_or_else(|| {
            LikelihoodError::InvalidConfig(format!(
                "unknown likelihood method {s:?} (expected one of auto, exact, gated, approximate, theorem1-ryser)"
            ))
        })
    }
}

/// Settings of the set likelihood.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LikelihoodConfig {
    pub method: LikelihoodMethod,
    /// `Gated`, `Approximate`, `Auto`: the largest sum of dropped normalised
    /// weights `Q_ij`, i.e. the bound on the relative error of the likelihood
    /// (default 1e-9). Entries below `gate_cap / (n m)` are dropped.
    pub gate_cap: f64,
    /// `Auto`: components whose smaller side exceeds this are approximated
    /// (exact cost `2^k r c` for a smaller side `k`; default 12).
    pub exact_max_min_side: usize,
    /// Belief-propagation limits of the Bethe approximation.
    pub bethe: BetheParams,
}

impl Default for LikelihoodConfig {
    fn default() -> Self {
        Self { method: LikelihoodMethod::Auto, gate_cap: 1e-9, exact_max_min_side: 12, bethe: BetheParams::default() }
    }
}

impl LikelihoodConfig {
    pub fn with_method(method: LikelihoodMethod) -> Self {
        Self { method, ..Self::default() }
    }

    pub fn validate(&self) -> Result<(), LikelihoodError> {
        if !(self.gate_cap >= 0.0 && self.gate_cap < 0.5) {
            return Err(LikelihoodError::InvalidConfig(format!("gate_cap = {} must be in [0, 0.5)", self.gate_cap)));
        }
        if self.exact_max_min_side > exact::MAX_MIN_SIDE {
            return Err(LikelihoodError::InvalidConfig(format!(
                "exact_max_min_side = {} exceeds the exact method's limit {}",
                self.exact_max_min_side,
                exact::MAX_MIN_SIDE
            )));
        }
        if self.bethe.max_iterations == 0 || !(self.bethe.tolerance > 0.0) {
            return Err(LikelihoodError::InvalidConfig("bethe needs max_iterations > 0 and tolerance > 0".into()));
        }
        Ok(())
    }
}

/// Errors of the set likelihood.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LikelihoodError {
    #[error("invalid likelihood configuration: {0}")]
    InvalidConfig(String),
    #[error("invalid association terms: {0}")]
    InvalidTerms(String),
    #[error("theorem 1 (eq. 10) is undefined here: {0}; use the exact method")]
    Theorem1Undefined(&'static str),
    #[error("{method}: {n} objects x {m} detections exceeds its limit of {limit}")]
    TooLarge { method: &'static str, n: usize, m: usize, limit: usize },
    #[error(transparent)]
    Model(#[from] ModelError),
}

/// One evaluation of eq. (8).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SetLikelihood {
    /// `ln p(Z | Y_d(x), x)`; `-inf` when the likelihood is exactly zero.
    pub log_likelihood: f64,
    /// Bound `delta` on the relative error `(L - L_reported) / L` from gating
    /// (the sum of the dropped `Q_ij`); 0 for exact methods. Does not cover
    /// approximated components.
    pub relative_error_bound: f64,
    /// Connected components of the (gated) association graph that had edges.
    pub components: usize,
    /// Components computed by the Bethe approximation.
    pub approximate_components: usize,
    /// Detectable objects `n`.
    pub objects: usize,
    /// Detections `m`.
    pub detections: usize,
}

impl SetLikelihood {
    /// Bound on `ln L_true - ln L_reported` implied by `relative_error_bound`.
    pub fn log_error_bound(&self) -> f64 {
        -(-self.relative_error_bound).ln_1p()
    }
}

/// Association probabilities of one detection set at one pose.
#[derive(Clone, Debug, PartialEq)]
pub struct AssociationMarginals {
    /// Landmark indices of the detectable objects (rows), as in `AssociationTerms::objects`.
    pub objects: Vec<usize>,
    /// Number of detections (columns).
    pub detections: usize,
    /// `P(detection j came from object i)`, row-major `n x m`.
    pub assoc: Vec<f64>,
    /// `P(detection j is clutter)`; with column j of `assoc` it sums to 1.
    pub clutter: Vec<f64>,
    /// `P(object i was missed)`; with row i of `assoc` it sums to 1.
    pub missed: Vec<f64>,
    /// True when some component used the Bethe approximation.
    pub approximate: bool,
}

impl AssociationMarginals {
    /// No association at all (every probability 0), for `detections` detections.
    pub fn empty(objects: Vec<usize>, detections: usize) -> Self {
        let n = objects.len();
        Self {
            assoc: vec![0.0; n * detections],
            clutter: vec![0.0; detections],
            missed: vec![0.0; n],
            objects,
            detections,
            approximate: false,
        }
    }

    /// `P(detection j came from object row i)`.
    pub fn p(&self, i: usize, j: usize) -> f64 {
        self.assoc[i * self.detections + j]
    }

    /// For detection j, the most likely object row (or `None` for clutter) and its probability.
    pub fn best_for_detection(&self, j: usize) -> (Option<usize>, f64) {
        (0..self.objects.len())
            .map(|i| (Some(i), self.p(i, j)))
            .fold((None, self.clutter[j]), |best, c| if c.1 > best.1 { c } else { best })
    }
}

/// Reusable buffers: pass the same one to every call on a thread.
#[derive(Clone, Debug, Default)]
pub struct Scratch {
    /// The factors of eq. (8) for the last pose evaluated.
    pub terms: AssociationTerms,
    work: Workspace,
}

impl Scratch {
    /// Eq. (8) for the factors in [`Self::terms`] (as a `SensorModel`'s
    /// `association_terms*` or `terms_in_view` left them).
    pub fn log_likelihood(&mut self, config: &LikelihoodConfig) -> Result<SetLikelihood, LikelihoodError> {
        evaluate(&self.terms, config, &mut self.work)
    }
}

#[derive(Clone, Debug, Default)]
struct Workspace {
    scaled: Scaled,
    dp: DpBuffers,
    keep: Vec<bool>,
    parent: Vec<usize>,
    sub_u: Vec<f64>,
    sub_v: Vec<f64>,
    sub_w: Vec<f64>,
    rows: Vec<usize>,
    cols: Vec<usize>,
}

/// `ln p(Z | Y_d(x), x)` for a pose: finds the detectable objects among
/// `landmarks`, builds the factors of eq. (8) and sums them by `config.method`.
pub fn set_log_likelihood(
    model: &SensorModel,
    pose: &Pose2,
    landmarks: &[Landmark],
    frame: &PreparedDetections,
    config: &LikelihoodConfig,
    scratch: &mut Scratch,
) -> Result<SetLikelihood, LikelihoodError> {
    model.association_terms(pose, landmarks, frame, &mut scratch.terms)?;
    evaluate(&scratch.terms, config, &mut scratch.work)
}

/// As [`set_log_likelihood`], considering only `landmarks[k]` for `k` in
/// `candidates` (e.g. from `map::LandmarkGrid`).
pub fn set_log_likelihood_among(
    model: &SensorModel,
    pose: &Pose2,
    landmarks: &[Landmark],
    candidates: &[u32],
    frame: &PreparedDetections,
    config: &LikelihoodConfig,
    scratch: &mut Scratch,
) -> Result<SetLikelihood, LikelihoodError> {
    model.association_terms_among(pose, landmarks, candidates, frame, &mut scratch.terms)?;
    evaluate(&scratch.terms, config, &mut scratch.work)
}

/// `ln` of eq. (8) for given factors (from [`SensorModel::association_terms`]
/// or any other model).
pub fn log_likelihood(
    terms: &AssociationTerms,
    config: &LikelihoodConfig,
    scratch: &mut Scratch,
) -> Result<SetLikelihood, LikelihoodError> {
    evaluate(terms, config, &mut scratch.work)
}

/// Association marginals at a pose (see [`association_marginals`]).
pub fn set_association_marginals(
    model: &SensorModel,
    pose: &Pose2,
    landmarks: &[Landmark],
    frame: &PreparedDetections,
    config: &LikelihoodConfig,
    scratch: &mut Scratch,
) -> Result<AssociationMarginals, LikelihoodError> {
    model.association_terms(pose, landmarks, frame, &mut scratch.terms)?;
    marginals(&scratch.terms, config, &mut scratch.work)
}

/// Marginals of the matching distribution of eq. (8): for each detection the
/// probability of each object and of clutter, for each object of being missed.
/// Exact per gated component (one dynamic programme per element of the larger
/// side); Bethe beliefs where `config` approximates. `Theorem1Ryser` and
/// `Exact` both give the exact marginals without gating.
pub fn association_marginals(
    terms: &AssociationTerms,
    config: &LikelihoodConfig,
    scratch: &mut Scratch,
) -> Result<AssociationMarginals, LikelihoodError> {
    marginals(terms, config, &mut scratch.work)
}

fn zero_likelihood() -> LikelihoodError {
    LikelihoodError::InvalidTerms(
        "the likelihood is exactly zero (objects with p_d = 1 that no detection can explain, or detections with no source and lambda = 0): no marginals".into(),
    )
}

/// What to do with one component.
enum Solver {
    Exact,
    /// With the block's normalised weights.
    Bethe(Vec<f64>),
}

fn evaluate(
    terms: &AssociationTerms,
    config: &LikelihoodConfig,
    ws: &mut Workspace,
) -> Result<SetLikelihood, LikelihoodError> {
    config.validate()?;
    ws.scaled.fill(terms)?;
    let s = &ws.scaled;
    let mut result = SetLikelihood {
        log_likelihood: f64::NEG_INFINITY,
        relative_error_bound: 0.0,
        components: 0,
        approximate_components: 0,
        objects: s.n,
        detections: s.m,
    };
    let method = config.method;
    // ln L = -lambda + ln(scale) + ln(sum over matchings of the scaled factors).
    let mut acc = s.scale;
    acc.add_log(-terms.lambda);
    let finish = |acc: LogAccumulator| if s.zero { f64::NEG_INFINITY } else { acc.ln() };
    if method == LikelihoodMethod::Theorem1Ryser {
        theorem1::matching_sum(s, &mut acc)?;
        result.components = usize::from(s.n > 0 && s.m > 0);
        result.log_likelihood = finish(acc);
        return Ok(result);
    }
    if s.zero {
        return Ok(result); // a row or column with nothing possible: L = 0 exactly
    }
    let whole = Block { u: &s.u, v: &s.v, w: &s.w };
    let direct = match method {
        LikelihoodMethod::Exact => true,
        LikelihoodMethod::Auto => whole.min_side() <= AUTO_DIRECT_MIN_SIDE,
        _ => false,
    };
    if direct {
        check_exact_size(whole, "exact")?;
        result.components = usize::from(s.n > 0 && s.m > 0);
        exact::matching_sum(whole, &mut ws.dp, &mut acc);
        result.log_likelihood = finish(acc);
        return Ok(result);
    }
    result.relative_error_bound = gate_and_split(ws, config.gate_cap);
    let Workspace { scaled, dp, keep, parent, sub_u, sub_v, sub_w, rows, cols } = ws;
    let mut status = Ok(());
    for_each_component(scaled, keep, parent, rows, cols, |rows, cols| {
        if status.is_err() {
            return;
        }
        match (rows.len(), cols.len()) {
            (0, _) => acc.mul(scaled.v[cols[0]]),
            (_, 0) => acc.mul(scaled.u[rows[0]]),
            _ => {
                let block = sub_block(scaled, keep, rows, cols, sub_u, sub_v, sub_w);
                result.components += 1;
                match choose_solver(method, config, block) {
                    Err(e) => status = Err(e),
                    Ok(Solver::Exact) => exact::matching_sum(block, dp, &mut acc),
                    Ok(Solver::Bethe(q)) => {
                        result.approximate_components += 1;
                        acc.add_log(bethe::bethe(block, &q, &config.bethe).log_sum);
                    }
                }
            }
        }
    });
    status?;
    result.log_likelihood = acc.ln();
    Ok(result)
}

fn check_exact_size(block: Block, method: &'static str) -> Result<(), LikelihoodError> {
    if block.min_side() > exact::MAX_MIN_SIDE {
        Err(LikelihoodError::TooLarge { method, n: block.rows(), m: block.cols(), limit: exact::MAX_MIN_SIDE })
    } else {
        Ok(())
    }
}

fn choose_solver(method: LikelihoodMethod, config: &LikelihoodConfig, block: Block) -> Result<Solver, LikelihoodError> {
    let wants_bethe = match method {
        LikelihoodMethod::Approximate => true,
        LikelihoodMethod::Auto => block.min_side() > config.exact_max_min_side,
        _ => false,
    };
    if wants_bethe && let Some(q) = bethe::normalised_weights(block) {
        return Ok(Solver::Bethe(q));
    }
    // The Bethe form needs p_d < 1 and lambda > 0; otherwise only exact is possible.
    check_exact_size(block, method.name())?;
    Ok(Solver::Exact)
}

/// Marks the kept edges (`w > 0` and not gated away) in `ws.keep` and
/// returns the sum of the dropped normalised weights.
fn gate_and_split(ws: &mut Workspace, cap: f64) -> f64 {
    let s = &ws.scaled;
    let (n, m) = (s.n, s.m);
    let threshold = if n * m > 0 { cap / (n * m) as f64 } else { 0.0 };
    ws.keep.clear();
    let mut dropped = 0.0;
    for i in 0..n {
        for j in 0..m {
            let w = s.w(i, j);
            let mut keep = w > 0.0;
            if keep && threshold > 0.0 {
                let q = s.q(i, j);
                if q < threshold {
                    dropped += q;
                    keep = false;
                }
            }
            ws.keep.push(keep);
        }
    }
    dropped
}

/// Union-find over objects `0..n` and detections `n..n+m` joined by kept
/// edges; calls `visit(rows, cols)` once per connected component (singletons
/// included), in a deterministic order.
fn for_each_component(
    s: &Scaled,
    keep: &[bool],
    parent: &mut Vec<usize>,
    rows: &mut Vec<usize>,
    cols: &mut Vec<usize>,
    mut visit: impl FnMut(&[usize], &[usize]),
) {
    let (n, m) = (s.n, s.m);
    parent.clear();
    parent.extend(0..n + m);
    fn find(p: &mut [usize], mut x: usize) -> usize {
        while p[x] != x {
            p[x] = p[p[x]];
            x = p[x];
        }
        x
    }
    for i in 0..n {
        for j in 0..m {
            if keep[i * m + j] {
                let (a, b) = (find(parent, i), find(parent, n + j));
                if a != b {
                    parent[a.max(b)] = a.min(b);
                }
            }
        }
    }
    for root in 0..n + m {
        if find(parent, root) != root {
            continue;
        }
        rows.clear();
        cols.clear();
        for k in root..n + m {
            if find(parent, k) == root {
                if k < n { rows.push(k) } else { cols.push(k - n) }
            }
        }
        visit(rows, cols);
    }
}

/// Copies one component into the sub-block buffers (dropped edges as 0).
fn sub_block<'a>(
    s: &Scaled,
    keep: &[bool],
    rows: &[usize],
    cols: &[usize],
    u: &'a mut Vec<f64>,
    v: &'a mut Vec<f64>,
    w: &'a mut Vec<f64>,
) -> Block<'a> {
    u.clear();
    v.clear();
    w.clear();
    u.extend(rows.iter().map(|&i| s.u[i]));
    v.extend(cols.iter().map(|&j| s.v[j]));
    for &i in rows {
        w.extend(cols.iter().map(|&j| if keep[i * s.m + j] { s.w(i, j) } else { 0.0 }));
    }
    Block { u, v, w }
}

fn marginals(
    terms: &AssociationTerms,
    config: &LikelihoodConfig,
    ws: &mut Workspace,
) -> Result<AssociationMarginals, LikelihoodError> {
    config.validate()?;
    ws.scaled.fill(terms)?;
    let (n, m) = (ws.scaled.n, ws.scaled.m);
    let mut out = AssociationMarginals::empty(terms.objects.clone(), m);
    if ws.scaled.zero {
        return Err(zero_likelihood());
    }
    let exact_only = matches!(config.method, LikelihoodMethod::Exact | LikelihoodMethod::Theorem1Ryser);
    if exact_only {
        ws.keep.clear();
        ws.keep.resize(n * m, true);
        for (k, keep) in ws.keep.iter_mut().enumerate() {
            *keep = ws.scaled.w[k] > 0.0;
        }
    } else {
        gate_and_split(ws, config.gate_cap);
    }
    let method = if exact_only { LikelihoodMethod::Exact } else { config.method };
    let Workspace { scaled, dp, keep, parent, sub_u, sub_v, sub_w, rows, cols } = ws;
    let mut status = Ok(());
    let (mut a, mut mi, mut cl) = (Vec::new(), Vec::new(), Vec::new());
    for_each_component(scaled, keep, parent, rows, cols, |rows, cols| {
        if status.is_err() {
            return;
        }
        match (rows.len(), cols.len()) {
            (0, _) => out.clutter[cols[0]] = 1.0,
            (_, 0) => out.missed[rows[0]] = 1.0,
            (r, c) => {
                let block = sub_block(scaled, keep, rows, cols, sub_u, sub_v, sub_w);
                a.clear();
                a.resize(r * c, 0.0);
                mi.clear();
                mi.resize(r, 0.0);
                cl.clear();
                cl.resize(c, 0.0);
                match choose_solver(method, config, block) {
                    Err(e) => status = Err(e),
                    Ok(Solver::Exact) => {
                        if !exact::marginals(block, dp, &mut a, &mut mi, &mut cl) {
                            status = Err(zero_likelihood());
                        }
                    }
                    Ok(Solver::Bethe(q)) => {
                        out.approximate = true;
                        let b = bethe::bethe(block, &q, &config.bethe);
                        a.copy_from_slice(&b.beliefs);
                        for x in 0..r {
                            mi[x] = (1.0 - a[x * c..(x + 1) * c].iter().sum::<f64>()).max(0.0);
                        }
                        for y in 0..c {
                            cl[y] = (1.0 - (0..r).map(|x| a[x * c + y]).sum::<f64>()).max(0.0);
                        }
                    }
                }
                for (x, &i) in rows.iter().enumerate() {
                    out.missed[i] = mi[x];
                    for (y, &j) in cols.iter().enumerate() {
                        out.assoc[i * m + j] = a[x * c + y];
                    }
                }
                for (y, &j) in cols.iter().enumerate() {
                    out.clutter[j] = cl[y];
                }
            }
        }
    });
    status?;
    Ok(out)
}

/// The maximum-likelihood data association baseline (paper Sec. V-E), in
/// logs: each detection is explained by its single most likely detectable
/// object, `q_j = max_i p_z(z_j | y_i, x)`, and `ln L = sum_j ln q_j`. With no
/// detectable object the clutter intensity `lambda kappa(z_j)` stands in (the
/// paper is silent there; see `docs/model.md`). Misses and clutter
/// are otherwise ignored, which is why it fails under global initialisation.
pub fn mld_log_likelihood(terms: &AssociationTerms) -> f64 {
    let mut acc = LogAccumulator::new();
    for j in 0..terms.m() {
        acc.mul(mld_best(terms, j).map_or(terms.clutter[j], |(_, q)| q));
    }
    acc.ln()
}

/// MLD's choice for detection j: the object row maximising `p_z(z_j | y_i, x)`
/// and that value (`None` when nothing is detectable).
fn mld_best(terms: &AssociationTerms, j: usize) -> Option<(usize, f64)> {
    (0..terms.n()).map(|i| (i, terms.w(i, j) / terms.detection_prob[i])).fold(None, |best, c| match best {
        Some((_, q)) if q >= c.1 => best,
        _ => Some(c),
    })
}

/// The association MLD uses, as 0/1 "marginals": each detection to its best
/// object (clutter only when nothing is detectable); objects no detection
/// chose are missed. For display next to the RFS marginals.
pub fn mld_assignment(terms: &AssociationTerms) -> AssociationMarginals {
    let (n, m) = (terms.n(), terms.m());
    let mut out = AssociationMarginals::empty(terms.objects.clone(), m);
    out.missed = vec![1.0; n];
    for j in 0..m {
        match mld_best(terms, j) {
            Some((i, _)) => {
                out.assoc[i * m + j] = 1.0;
                out.missed[i] = 0.0;
            }
            None => out.clutter[j] = 1.0,
        }
    }
    out
}

#[cfg(test)]
mod tests;
