//! Row and column scaling of the factors of eq. (8), and the logarithm
//! accumulator used by every method.
//!
//! Every term of eq. (8) holds exactly one factor per detection (its clutter
//! intensity or one match weight in its column) and exactly one per object
//! (its miss probability or one match weight in its row). Dividing column j
//! by `s_j` and row i by `r_i` therefore divides the whole sum by
//! `prod s_j prod r_i` exactly; choosing each as the column's / row's maximum
//! leaves all entries in [0, 1] with a 1 in every row and column, so the
//! combinatorial sums that follow neither under- nor overflow (the paper's
//! scaling remark at the end of Sec. IV, applied to rows and columns).

use crate::model::AssociationTerms;

use super::LikelihoodError;

/// Sum of logarithms of many positive factors with one `ln` per ~300 decades.
#[derive(Clone, Copy, Debug)]
pub(crate) struct LogAccumulator {
    // Invariant: `product` in [1e-150, 1e150]; a zero factor makes `log` -inf.
    product: f64,
    log: f64,
}

impl Default for LogAccumulator {
    fn default() -> Self {
        Self::new()
    }
}

impl LogAccumulator {
    pub(crate) fn new() -> Self {
        Self { product: 1.0, log: 0.0 }
    }

    #[inline]
    pub(crate) fn mul(&mut self, x: f64) {
        if !(1e-150..=1e150).contains(&x) {
            // Extreme (or zero) factors go straight to the log: the product
            // stays within [1e-300, 1e300] and never under- or overflows.
            self.log += x.ln();
            return;
        }
        self.product *= x;
        if !(1e-150..=1e150).contains(&self.product) {
            self.log += self.product.ln();
            self.product = 1.0;
        }
    }

    #[inline]
    pub(crate) fn add_log(&mut self, l: f64) {
        self.log += l;
    }

    pub(crate) fn ln(self) -> f64 {
        self.log + self.product.ln()
    }
}

/// `Q = w / (u v)`, divided in two steps so that `u v` cannot underflow;
/// `inf` where `u` or `v` is zero (and `w` is not).
#[inline]
pub(crate) fn normalised_weight(w: f64, u: f64, v: f64) -> f64 {
    if w == 0.0 {
        0.0
    } else if u > 0.0 && v > 0.0 {
        (w / u) / v
    } else {
        f64::INFINITY
    }
}

/// The factors of eq. (8) after scaling: `sum(terms) = exp(log_scale) * sum(scaled)`.
#[derive(Clone, Debug, Default)]
pub(crate) struct Scaled {
    pub n: usize,
    pub m: usize,
    /// Miss weights, one per object.
    pub u: Vec<f64>,
    /// Clutter weights, one per detection.
    pub v: Vec<f64>,
    /// Match weights, row-major `n x m`.
    pub w: Vec<f64>,
    /// Column scale reciprocals (work space).
    col: Vec<f64>,
    /// `prod s_j prod r_i`.
    pub scale: LogAccumulator,
    /// Some row or column is all zero: the likelihood is exactly zero.
    pub zero: bool,
}

impl Scaled {
    #[inline]
    pub(crate) fn w(&self, i: usize, j: usize) -> f64 {
        self.w[i * self.m + j]
    }

    /// `Q_ij = w_ij / (u_i v_j)`, the normalised weight of Theorem 1 (invariant
    /// under the scaling); `inf` where `u_i` or `v_j` is zero.
    #[inline]
    pub(crate) fn q(&self, i: usize, j: usize) -> f64 {
        normalised_weight(self.w(i, j), self.u[i], self.v[j])
    }

    /// Scales `terms` into `self`, checking at the boundary that every factor
    /// is finite and non-negative and that miss probabilities are at most 1.
    pub(crate) fn fill(&mut self, t: &AssociationTerms) -> Result<(), LikelihoodError> {
        let (n, m) = (t.n(), t.m());
        if t.weight.len() != n * m || t.detection_prob.len() != n {
            return Err(LikelihoodError::InvalidTerms(format!(
                "{} objects and {} detections need {} match weights, got {}",
                n,
                m,
                n * m,
                t.weight.len()
            )));
        }
        if !(t.lambda.is_finite() && t.lambda >= 0.0) {
            return Err(LikelihoodError::InvalidTerms(format!("clutter rate lambda = {}", t.lambda)));
        }
        let bad = |what: &str, k: usize, x: f64| {
            LikelihoodError::InvalidTerms(format!("{what}[{k}] = {x} (must be finite and >= 0)"))
        };
        self.n = n;
        self.m = m;
        self.u.clear();
        self.u.extend_from_slice(&t.miss);
        self.v.clear();
        self.v.extend_from_slice(&t.clutter);
        self.w.clear();
        self.w.extend_from_slice(&t.weight);
        // One branch-free validity pass; the slow search only names the culprit.
        let valid = |x: f64| (0.0..f64::INFINITY).contains(&x);
        if !(self.v.iter().all(|&x| valid(x)) && self.w.iter().all(|&x| valid(x))) {
            let j = self.v.iter().position(|&x| !valid(x));
            return Err(match j {
                Some(j) => bad("clutter", j, self.v[j]),
                None => {
                    let k = self.w.iter().position(|&x| !valid(x)).unwrap_or(0);
                    bad("weight", k, self.w[k])
                }
            });
        }
        if let Some(i) = self.u.iter().position(|&x| !(0.0..=1.0).contains(&x)) {
            return Err(LikelihoodError::InvalidTerms(format!("miss[{i}] = {} (must be in [0, 1])", self.u[i])));
        }
        let mut acc = LogAccumulator::new();
        let mut zero = false;
        // Columns: s_j = max(v_j, max_i w_ij); `v` then holds 1 / s_j until rescaled.
        self.col.clear();
        self.col.extend_from_slice(&self.v);
        for row in self.w.chunks_exact(m.max(1)).take(n) {
            for (c, &x) in self.col.iter_mut().zip(row) {
                *c = if x > *c { x } else { *c };
            }
        }
        for (c, v) in self.col.iter_mut().zip(self.v.iter_mut()) {
            if *c > 0.0 {
                acc.mul(*c);
                *c = 1.0 / *c;
                *v *= *c;
            } else {
                zero = true;
            }
        }
        // Rows: r_i = max(u_i, max_j w_ij / s_j).
        for (row, u) in self.w.chunks_exact_mut(m.max(1)).zip(self.u.iter_mut()) {
            let mut r = *u;
            for (x, &c) in row.iter_mut().zip(&self.col) {
                *x *= c;
                r = if *x > r { *x } else { r };
            }
            if r > 0.0 {
                acc.mul(r);
                let inv = 1.0 / r;
                *u *= inv;
                row.iter_mut().for_each(|x| *x *= inv);
            } else {
                zero = true;
            }
        }
        if m == 0 {
            // No columns: rows hold only their miss weight.
            for u in self.u.iter_mut() {
                if *u > 0.0 {
                    acc.mul(*u);
                    *u = 1.0;
                } else {
                    zero = true;
                }
            }
        }
        self.scale = acc;
        self.zero = zero;
        Ok(())
    }
}
