//! Reference implementations by explicit enumeration of eq. (8) over every
//! partial matching (every injective assignment of detections to objects or
//! clutter). Exponential cost: for tests and for checking other methods.

use crate::model::AssociationTerms;

use super::AssociationMarginals;

/// Calls `visit(assignment, ln term)` for every partial matching;
/// `assignment[j]` is `Some(i)` or `None` (clutter). Zero terms are skipped.
fn enumerate(t: &AssociationTerms, visit: &mut dyn FnMut(&[Option<usize>], f64)) {
    fn rec(
        t: &AssociationTerms,
        j: usize,
        used: &mut [bool],
        assign: &mut Vec<Option<usize>>,
        log_term: f64,
        visit: &mut dyn FnMut(&[Option<usize>], f64),
    ) {
        if log_term == f64::NEG_INFINITY {
            return;
        }
        if j == t.m() {
            let missed: f64 = (0..t.n()).filter(|&i| !used[i]).map(|i| t.miss[i].ln()).sum();
            if missed > f64::NEG_INFINITY {
                visit(assign, log_term + missed);
            }
            return;
        }
        assign.push(None);
        rec(t, j + 1, used, assign, log_term + t.clutter[j].ln(), visit);
        assign.pop();
        for i in 0..t.n() {
            if !used[i] {
                used[i] = true;
                assign.push(Some(i));
                rec(t, j + 1, used, assign, log_term + t.w(i, j).ln(), visit);
                assign.pop();
                used[i] = false;
            }
        }
    }
    rec(t, 0, &mut vec![false; t.n()], &mut Vec::new(), 0.0, visit);
}

/// `ln p(Z | Y_d(x), x)` by enumeration of eq. (8), summed with log-sum-exp.
pub fn brute_force_log_likelihood(t: &AssociationTerms) -> f64 {
    let mut logs = Vec::new();
    enumerate(t, &mut |_, l| logs.push(l));
    -t.lambda + log_sum_exp(&logs)
}

/// Association marginals by enumeration of eq. (8).
pub fn brute_force_marginals(t: &AssociationTerms) -> AssociationMarginals {
    let (n, m) = (t.n(), t.m());
    let mut terms = Vec::new();
    enumerate(t, &mut |a, l| terms.push((a.to_vec(), l)));
    let max = terms.iter().map(|(_, l)| *l).fold(f64::NEG_INFINITY, f64::max);
    let mut out = AssociationMarginals::empty(t.objects.clone(), m);
    out.missed = vec![0.0; n];
    out.assoc = vec![0.0; n * m];
    let mut total = 0.0;
    for (a, l) in &terms {
        let p = (l - max).exp();
        total += p;
        let mut matched = vec![false; n];
        for (j, ai) in a.iter().enumerate() {
            match ai {
                Some(i) => {
                    out.assoc[i * m + j] += p;
                    matched[*i] = true;
                }
                None => out.clutter[j] += p,
            }
        }
        for i in (0..n).filter(|&i| !matched[i]) {
            out.missed[i] += p;
        }
    }
    out.assoc.iter_mut().chain(&mut out.clutter).chain(&mut out.missed).for_each(|x| *x /= total);
    out
}

/// `ln sum exp(x)`; `-inf` for an empty slice.
pub fn log_sum_exp(xs: &[f64]) -> f64 {
    let max = xs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if max == f64::NEG_INFINITY {
        return max;
    }
    max + crate::math::exp_sum(xs, max).ln()
}
