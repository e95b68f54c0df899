//! The paper's own computation of eq. (8): Theorem 1, eq. (10).
//!
//! `p(Z | Y_d, x) = e^{-lambda} prod_j lambda kappa(z_j) prod_i (1 - p_d,i)
//!                  (1 / m!) per([Q I_n; 1_{m,m} 1_{m,n}])`
//! with `Q_ij = p_d,i p_z(z_j | y_i, x) / ((1 - p_d,i) lambda kappa(z_j))`; the
//! `(n+m)`-square permanent is computed by Algorithm 2 on a row- and
//! column-balanced copy (`crate::permanent::log_permanent`). Eq. (10) is
//! 0/0 when some `p_d = 1` or `lambda = 0`, which is reported as an error.

use nalgebra::DMatrix;

use super::LikelihoodError;
use super::scaled::{LogAccumulator, Scaled};
use crate::permanent::log_permanent;

/// Largest `n + m` accepted: the permanent costs `(n+m) 2^(n+m-1)`.
pub const MAX_ORDER: usize = 30;

/// Multiplies the sum over matchings of the scaled factors into `acc`,
/// through eq. (10).
pub(crate) fn matching_sum(s: &Scaled, acc: &mut LogAccumulator) -> Result<(), LikelihoodError> {
    let (n, m) = (s.n, s.m);
    if s.u.contains(&0.0) {
        return Err(LikelihoodError::Theorem1Undefined("an object has detection probability 1"));
    }
    if s.v.contains(&0.0) {
        return Err(LikelihoodError::Theorem1Undefined("the clutter intensity lambda kappa is 0"));
    }
    if n + m > MAX_ORDER {
        return Err(LikelihoodError::TooLarge { method: "theorem1-ryser", n, m, limit: MAX_ORDER });
    }
    let size = n + m;
    let mut mat = DMatrix::zeros(size, size);
    for i in 0..n {
        for j in 0..m {
            let q = s.q(i, j);
            if !q.is_finite() {
                return Err(LikelihoodError::Theorem1Undefined("a normalised weight Q_ij overflows"));
            }
            mat[(i, j)] = q;
        }
        mat[(i, m + i)] = 1.0;
    }
    mat.view_mut((n, 0), (m, size)).fill(1.0);
    s.u.iter().chain(&s.v).for_each(|&x| acc.mul(x));
    let log_m_factorial: f64 = (1..=m).map(|k| (k as f64).ln()).sum();
    acc.add_log(log_permanent(&mat) - log_m_factorial);
    Ok(())
}
