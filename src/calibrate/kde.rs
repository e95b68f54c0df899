//! Weighted kernel density estimation of detection scores on a bounded score
//! range `S = [a, b]`: the paper learns `p_s(s | c, y.class)` of eq. (3) this
//! way (Fig. 7). Here each sample carries a weight (its association
//! probability from the E-step), so the estimate is
//!
//! ```text
//! p(s) = sum_k w_k [K_h(s - s_k) + K_h(s + s_k - 2a) + K_h(s + s_k - 2b)] / sum_k w_k
//! ```
//!
//! with a Gaussian kernel `K_h` and reflection at both ends of `S` (so no
//! mass leaks outside the range and the density is not halved at its edges).
//!
//! Bandwidth: Silverman's rule of thumb (Silverman 1986, eq. (3.31)),
//! `h = 0.9 min(sd, IQR / 1.34) n_eff^(-1/5)`, with the weighted standard
//! deviation and interquartile range and Kish's effective sample size
//! `n_eff = (sum w)^2 / sum w^2`. The samples are linearly binned onto a grid
//! four times finer than the output nodes before the kernel sums (the usual
//! fast KDE; the binning error is second order in the bin width).

/// A density tabulated on evenly spaced nodes spanning the range.
#[derive(Clone, Debug, PartialEq)]
pub struct KdeFit {
    /// Density at `nodes` evenly spaced points from `a` to `b`; integrates to 1
    /// over `[a, b]` (trapezoid rule, exact for the piecewise-linear density).
    pub values: Vec<f64>,
    /// Kish's effective sample size of the weights.
    pub effective_samples: f64,
    /// Kernel bandwidth `h` (score units).
    pub bandwidth: f64,
}

/// Kish's effective sample size `(sum w)^2 / sum w^2` (0 for no weight).
pub fn effective_samples(samples: &[(f64, f64)]) -> f64 {
    let (s, s2) = samples.iter().fold((0.0, 0.0), |(s, s2), &(_, w)| (s + w, s2 + w * w));
    if s2 > 0.0 { s * s / s2 } else { 0.0 }
}

/// Silverman's bandwidth for weighted samples `(value, weight)`; at least
/// `1e-3` of the range width (all-equal scores would give 0).
pub fn silverman_bandwidth(samples: &[(f64, f64)], range: [f64; 2]) -> f64 {
    let total: f64 = samples.iter().map(|s| s.1).sum();
    let floor = 1e-3 * (range[1] - range[0]);
    if !(total > 0.0) {
        return floor;
    }
    let mean = samples.iter().map(|&(x, w)| w * x).sum::<f64>() / total;
    let sd = (samples.iter().map(|&(x, w)| w * (x - mean) * (x - mean)).sum::<f64>() / total).sqrt();
    let mut sorted: Vec<(f64, f64)> = samples.iter().copied().filter(|s| s.1 > 0.0).collect();
    sorted.sort_by(|a, b| a.0.total_cmp(&b.0));
    let quantile = |q: f64| {
        let target = q * total;
        let mut acc = 0.0;
        for &(x, w) in &sorted {
            acc += w;
            if acc >= target {
                return x;
            }
        }
        sorted.last().map_or(mean, |s| s.0)
    };
    let iqr = quantile(0.75) - quantile(0.25);
    let spread = if iqr > 0.0 { sd.min(iqr / 1.34) } else { sd };
    (0.9 * spread * effective_samples(samples).powf(-0.2)).max(floor)
}

/// The weighted, reflected KDE of `samples` on `nodes >= 2` points over
/// `range`; `None` when the samples carry no weight. Samples outside the
/// range are clamped into it.
pub fn fit(samples: &[(f64, f64)], range: [f64; 2], nodes: usize) -> Option<KdeFit> {
    let total: f64 = samples.iter().map(|s| s.1).sum();
    if !(total > 0.0) || nodes < 2 {
        return None;
    }
    let [a, b] = range;
    let width = b - a;
    let h = silverman_bandwidth(samples, range);
    // Linear binning onto a grid four times finer than the nodes.
    let bins = 4 * (nodes - 1) + 1;
    let step = width / (bins - 1) as f64;
    let mut mass = vec![0.0; bins];
    for &(x, w) in samples {
        let pos = ((x - a) / step).clamp(0.0, (bins - 1) as f64);
        let k = (pos as usize).min(bins - 2);
        let f = pos - k as f64;
        mass[k] += w * (1.0 - f);
        mass[k + 1] += w * f;
    }
    let norm = 1.0 / (total * h * (2.0 * std::f64::consts::PI).sqrt());
    let kernel = |d: f64| (-0.5 * (d / h) * (d / h)).exp();
    let node_step = width / (nodes - 1) as f64;
    let mut values: Vec<f64> = (0..nodes)
        .map(|n| {
            let s = a + n as f64 * node_step;
            let sum: f64 = mass
                .iter()
                .enumerate()
                .filter(|(_, m)| **m > 0.0)
                .map(|(k, m)| {
                    let x = a + k as f64 * step;
                    m * (kernel(s - x) + kernel(s + x - 2.0 * a) + kernel(s + x - 2.0 * b))
                })
                .sum();
            sum * norm
        })
        .collect();
    // Exact normalisation of the piecewise-linear density (the reflection
    // leaves only the mass beyond a second reflection, and the tabulation
    // a discretisation error, to correct).
    let integral = crate::model::tabulated_integral(&values, range);
    if !(integral > 0.0 && integral.is_finite()) {
        return None;
    }
    values.iter_mut().for_each(|v| *v /= integral);
    Some(KdeFit { values, effective_samples: effective_samples(samples), bandwidth: h })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_distr::{Distribution, Normal};

    #[test]
    fn silverman_matches_the_unweighted_rule_and_kish_counts_weights() {
        // Equal weights: n_eff = n, and h is 0.9 min(sd, IQR/1.34) n^(-1/5).
        let xs: Vec<(f64, f64)> = (0..1000).map(|k| ((k as f64 + 0.5) / 1000.0, 2.0)).collect();
        assert!((effective_samples(&xs) - 1000.0).abs() < 1e-9);
        let sd = (1.0f64 / 12.0).sqrt(); // uniform on [0, 1]; IQR/1.34 = 0.373 > sd = 0.289
        let h = silverman_bandwidth(&xs, [0.0, 1.0]);
        assert!((h - 0.9 * sd * 1000f64.powf(-0.2)).abs() < 1e-3 * h, "{h}");
        // Half the samples at weight 0 count for nothing.
        let halved: Vec<(f64, f64)> =
            xs.iter().enumerate().map(|(k, &(x, _))| (x, if k % 2 == 0 { 1.0 } else { 0.0 })).collect();
        assert!((effective_samples(&halved) - 500.0).abs() < 1e-9);
    }

    #[test]
    fn recovers_a_truncated_normal_and_keeps_its_mass_at_the_edge() {
        // N(0.9, 0.3) truncated to [-0.5, 1.5]: much of its mass is near the upper edge.
        let range = [-0.5, 1.5];
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let dist = Normal::new(0.9, 0.3).unwrap();
        let mut samples = Vec::new();
        while samples.len() < 20_000 {
            let s = dist.sample(&mut rng);
            if (range[0]..=range[1]).contains(&s) {
                samples.push((s, rng.random_range(0.5..1.0)));
            }
        }
        let fit = fit(&samples, range, 201).unwrap();
        assert!((crate::model::tabulated_integral(&fit.values, range) - 1.0).abs() < 1e-12);
        let cdf = |s: f64| 0.5 * libm::erfc(-(s - 0.9) / (0.3 * std::f64::consts::SQRT_2));
        let mass = cdf(1.5) - cdf(-0.5);
        let truth =
            |s: f64| (-0.5 * ((s - 0.9) / 0.3f64).powi(2)).exp() / (0.3 * (2.0 * std::f64::consts::PI).sqrt() * mass);
        // L1 distance over the range.
        let step = 2.0 / 200.0;
        let l1: f64 =
            fit.values.iter().enumerate().map(|(k, v)| (v - truth(-0.5 + k as f64 * step)).abs() * step).sum();
        assert!(l1 < 0.05, "L1 {l1}");
        // At the upper edge a plain KDE would give about half the density; the
        // reflected one is near it (reflection assumes a flat density at the
        // edge, so on this slope it overshoots somewhat).
        let edge = fit.values[200];
        assert!((edge / truth(1.5) - 1.0).abs() < 0.35, "edge {edge} vs {}", truth(1.5));
        assert!(fit.bandwidth > 0.0 && fit.bandwidth < 0.1);
    }

    #[test]
    fn no_weight_gives_no_density() {
        assert_eq!(fit(&[], [0.0, 1.0], 11), None);
        assert_eq!(fit(&[(0.5, 0.0)], [0.0, 1.0], 11), None);
        // One sample: a narrow bump, still a density.
        let one = fit(&[(0.5, 1.0)], [0.0, 1.0], 101).unwrap();
        assert!((crate::model::tabulated_integral(&one.values, [0.0, 1.0]) - 1.0).abs() < 1e-12);
        assert!(one.values.iter().all(|v| v.is_finite()));
    }
}
