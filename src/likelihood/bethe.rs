//! Approximate sum over matchings: the Bethe permanent by loopy belief
//! propagation (beyond the paper, which cites randomised permanent
//! approximations; see `docs/model.md`).
//!
//! In the normalised form of Theorem 1, `sum over matchings of prod Q_ij` with
//! `Q_ij = w_ij / (u_i v_j)`, the association problem with missed detections
//! and clutter is exactly the one of Williams and Lau, "Approximate
//! evaluation of marginal association probabilities with belief
//! propagation", IEEE TAES 50(4), 2014, whose iteration provably converges:
//!
//! `mu_ij = Q_ij / (1 + sum_{j' != j} Q_ij' nu_ij')`   (object i -> detection j)
//! `nu_ij = 1 / (1 + sum_{i' != i} mu_i'j)`            (detection j -> object i)
//!
//! Beliefs `g_ij = Q_ij nu_ij / (1 + sum_j' Q_ij' nu_ij')`, `g_i0 = 1 - sum_j g_ij`
//! (missed), `g_0j = 1 - sum_i g_ij` (clutter). The Bethe free energy of this
//! factor graph (binary edge variables of degree two) gives
//!
//! `ln Z_B = sum g_ij ln Q_ij - sum g_ij ln g_ij - sum_i g_i0 ln g_i0
//!           - sum_j g_0j ln g_0j + sum (1 - g_ij) ln(1 - g_ij)`,
//!
//! exact on forests (e.g. one object and one detection: `ln(1 + Q)`).
//!
//! Measured accuracy (test `bethe_error_on_random_instances`, 200 random
//! instances per size, `Q` log-uniform over [1e-3, 1e2] with a third of the
//! entries pruned, like gated filter components): `ln Z_B` is never above
//! the exact `ln Z` (Bethe is a lower bound here, as Gurvits proved for
//! permanents) and below it by at most [`DOCUMENTED_MAX_LOG_ERROR`] nats up
//! to n = m = 12; worst seen 0.39, typically a few hundredths. The marginals are within 0.25 (worst seen 0.21)
//! absolute of the exact ones on the same instances.
//!
//! Sums over the others use prefix and suffix sums, not `total - own`, so a
//! dominant entry does not cancel the rest away.

use super::exact::Block;
use super::scaled::normalised_weight;

/// Largest `ln Z - ln Z_B` seen on random instances up to n = m = 12, with margin.
pub const DOCUMENTED_MAX_LOG_ERROR: f64 = 0.5;

/// Iteration limits of the belief propagation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BetheParams {
    /// Stop after this many sweeps (default 1000).
    pub max_iterations: usize,
    /// Stop when no message changes by more than this, relatively (default 1e-10).
    pub tolerance: f64,
}

impl Default for BetheParams {
    fn default() -> Self {
        Self { max_iterations: 1000, tolerance: 1e-10 }
    }
}

/// The block's normalised weights `Q_ij` (row-major), or `None` when some
/// is not finite (`p_d = 1` or `lambda kappa = 0` where there is an edge):
/// the Bethe form needs them all.
pub(crate) fn normalised_weights(block: Block) -> Option<Vec<f64>> {
    let m = block.cols();
    if block.u.iter().chain(block.v).any(|&x| !(x > 0.0)) {
        return None;
    }
    let q: Vec<f64> =
        (0..block.w.len()).map(|k| normalised_weight(block.w[k], block.u[k / m], block.v[k % m])).collect();
    q.iter().all(|x| x.is_finite()).then_some(q)
}

/// Result of one Bethe evaluation.
pub(crate) struct Bethe {
    /// Approximate `ln` of the block's sum over matchings.
    pub log_sum: f64,
    /// Row beliefs `g_ij`, row-major.
    pub beliefs: Vec<f64>,
}

/// The Bethe approximation for a block, given its finite normalised
/// weights `q` from [`normalised_weights`].
pub(crate) fn bethe(block: Block, q: &[f64], params: &BetheParams) -> Bethe {
    let (n, m) = (block.rows(), block.cols());
    let mut log_const = 0.0;
    block.u.iter().chain(block.v).for_each(|x| log_const += x.ln());
    let mut nu = vec![1.0; n * m];
    let mut mu = vec![0.0; n * m];
    let mut vals = vec![0.0; n.max(m)];
    let mut rest = vec![0.0; n.max(m)];
    let mut iterations = 0;
    while iterations < params.max_iterations {
        iterations += 1;
        for i in 0..n {
            let row = i * m;
            for j in 0..m {
                vals[j] = q[row + j] * nu[row + j];
            }
            exclusive_sums(&vals[..m], &mut rest[..m]);
            for j in 0..m {
                mu[row + j] = q[row + j] / (1.0 + rest[j]);
            }
        }
        let mut change = 0.0f64;
        for j in 0..m {
            for i in 0..n {
                vals[i] = mu[i * m + j];
            }
            exclusive_sums(&vals[..n], &mut rest[..n]);
            for i in 0..n {
                let new = 1.0 / (1.0 + rest[i]);
                change = change.max((new - nu[i * m + j]).abs() / new);
                nu[i * m + j] = new;
            }
        }
        if change <= params.tolerance {
            break;
        }
    }
    let mut beliefs = vec![0.0; n * m];
    let xlnx = |x: f64| if x > 0.0 { x * x.ln() } else { 0.0 };
    let mut log_z = 0.0;
    let mut clutter_left = vec![1.0; m];
    for i in 0..n {
        let row = i * m;
        let denom = 1.0 + (0..m).map(|j| q[row + j] * nu[row + j]).sum::<f64>();
        let mut missed = 1.0;
        for j in 0..m {
            let g = q[row + j] * nu[row + j] / denom;
            beliefs[row + j] = g;
            missed -= g;
            clutter_left[j] -= g;
            if g > 0.0 {
                log_z += g * q[row + j].ln() - xlnx(g) + xlnx(1.0 - g);
            }
        }
        log_z -= xlnx(missed.max(0.0));
    }
    log_z -= clutter_left.iter().map(|&c| xlnx(c.max(0.0))).sum::<f64>();
    Bethe { log_sum: log_z + log_const, beliefs }
}

/// `out[k] = sum of vals[l] for l != k`, by prefix and suffix sums.
fn exclusive_sums(vals: &[f64], out: &mut [f64]) {
    let mut prefix = 0.0;
    for (o, v) in out.iter_mut().zip(vals) {
        *o = prefix;
        prefix += v;
    }
    let mut suffix = 0.0;
    for (o, v) in out.iter_mut().zip(vals).rev() {
        *o += suffix;
        suffix += v;
    }
}
