//! KLD-adaptive particle counts (beyond the paper; Fox, "Adapting the sample
//! size in particle filters through KLD-sampling", IJRR 2003). When the filter
//! resamples, it draws particles from the weighted cloud one at a time and
//! counts the histogram bins they fall in; it stops once the count reaches
//!
//! `n(k) = (k - 1) / (2 eps) * (1 - 2 / (9 (k - 1)) + sqrt(2 / (9 (k - 1))) z_(1 - delta))^3`
//!
//! for `k` occupied bins (Fox's eq. (7): with probability `1 - delta` the
//! Kullback-Leibler distance between the sample-based and the true belief
//! stays below `eps`), clamped to `[min_particles, max_particles]`. A
//! spread cloud occupies many bins and keeps many particles; a converged one
//! needs few. The filter applies it only while it reports itself converged
//! (`filter::status`): during a global search the cloud can collapse on a
//! few wrong modes, which occupy few bins too. Fox draws the new cloud
//! itself one sample at a time; here the count comes from such draws and
//! the cloud from a systematic resample to that count (lower variance),
//! which approximates his procedure.

use rustc_hash::FxHashSet;

use rand::Rng;
use rayon::prelude::*;

use crate::geometry::Pose2;
use crate::math::floor;

/// KLD-sampling settings (Fox 2003's Sec. 4 values where given).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KldSampling {
    /// Bound `eps` on the KL distance (Fox: 0.05).
    pub epsilon: f64,
    /// Upper `1 - delta` quantile of the standard normal (Fox: delta = 0.01, z = 2.326).
    pub z: f64,
    /// Bin size in x and y, metres (Fox: 0.5 m).
    pub bin_m: f64,
    /// Bin size in heading, radians (Fox: 10 deg).
    pub bin_rad: f64,
    /// Fewest particles kept (default 5000: with 2000 the fig4 RMSE after
    /// convergence over seeds 1-10 was 0.41 m against the plain filter's
    /// 0.33 m, with 5000 0.32 m; a 1 Hz camera sees one or two objects per
    /// frame, and a small cloud drifts off between them).
    pub min_particles: usize,
}

impl Default for KldSampling {
    fn default() -> Self {
        Self { epsilon: 0.05, z: 2.326, bin_m: 0.5, bin_rad: 10f64.to_radians(), min_particles: 5000 }
    }
}

impl KldSampling {
    pub fn validate(&self) -> Result<(), super::FilterError> {
        let ok = self.epsilon > 0.0
            && self.epsilon.is_finite()
            && self.z.is_finite()
            && self.bin_m > 0.0
            && self.bin_m.is_finite()
            && self.bin_rad > 0.0
            && self.bin_rad.is_finite()
            && self.min_particles >= 1;
        if ok {
            Ok(())
        } else {
            Err(super::FilterError::InvalidParams(format!(
                "KLD sampling needs eps > 0, finite z, bins > 0 and min_particles >= 1, got {self:?}"
            )))
        }
    }

    /// Fox's bound `n(k)` for `k` occupied bins.
    pub fn bound(&self, k: usize) -> f64 {
        if k < 2 {
            return 0.0;
        }
        let km1 = (k - 1) as f64;
        let a = 2.0 / (9.0 * km1);
        km1 / (2.0 * self.epsilon) * (1.0 - a + a.sqrt() * self.z).powi(3)
    }

    fn bin(&self, p: &Pose2) -> (i64, i64, i64) {
        (floor(p.x / self.bin_m) as i64, floor(p.y / self.bin_m) as i64, floor(p.theta / self.bin_rad) as i64)
    }

    /// How many particles to resample to: draws from `weights` (normalised,
    /// multinomial, with `rng`) until the count reaches the bound for the
    /// bins of `poses` drawn so far, within `[min_particles, max_particles]`.
    pub fn sample_size(&self, poses: &[Pose2], weights: &[f64], max_particles: usize, rng: &mut impl Rng) -> usize {
        let least = self.min_particles.min(max_particles);
        let mut cumulative = Vec::with_capacity(weights.len());
        let mut acc = 0.0;
        for w in weights {
            acc += w;
            cumulative.push(acc);
        }
        let inverse = Inverse::new(&cumulative);
        let draw = |u: f64| inverse.index(u).min(poses.len() - 1);
        // Only the count of distinct bins is read: the hasher cannot change the result.
        let mut bins = FxHashSet::default();
        // The count never stops before `least` draws: those in bulk, the
        // same draws in the same order (one stream), their searches and bins
        // in parallel (each element alone, so with any thread count).
        // (At least one draw while any is allowed: with `least` 0 the count is 1.)
        let first: Vec<f64> = (0..least.max(1).min(max_particles)).map(|_| rng.random::<f64>() * acc).collect();
        let first_bins: Vec<_> = first.par_iter().map(|&u| self.bin(&poses[draw(u)])).collect();
        bins.extend(first_bins);
        let (mut n, mut bound) = (first.len(), self.bound(bins.len()));
        if n >= least && n as f64 >= bound {
            return n;
        }
        while n < max_particles {
            if bins.insert(self.bin(&poses[draw(rng.random::<f64>() * acc)])) {
                bound = self.bound(bins.len());
            }
            n += 1;
            if n >= least && n as f64 >= bound {
                break;
            }
        }
        n
    }
}

/// The inverse of a cumulative sum by a guide table (Chen and Asau 1974):
/// for a draw `u`, the first index whose cumulative sum exceeds `u`
/// (`partition_point(|c| c <= u)`, the same index), in expected constant
/// time instead of a binary search. Bucket `b` of `n` over `[0, total]`
/// holds the first index whose sum falls in bucket `b` or later; the
/// bucket of a value is monotone in it, so no earlier index can be the
/// answer and a forward scan from there finds it.
struct Inverse<'a> {
    cumulative: &'a [f64],
    /// Buckets per unit of the sum (0 when the sum is not positive).
    per_unit: f64,
    guide: Vec<usize>,
}

impl<'a> Inverse<'a> {
    fn new(cumulative: &'a [f64]) -> Self {
        let n = cumulative.len().max(1);
        let total = cumulative.last().copied().unwrap_or(0.0);
        let per_unit = if total > 0.0 && total.is_finite() { n as f64 / total } else { 0.0 };
        let mut guide = Vec::with_capacity(n);
        for (i, &c) in cumulative.iter().enumerate() {
            let b = Self::bucket(c, per_unit, n);
            while guide.len() <= b {
                guide.push(i);
            }
        }
        guide.resize(n, cumulative.len());
        Self { cumulative, per_unit, guide }
    }

    /// `floor(x * per_unit)` within `[0, n)`: monotone in `x` (a NaN sum is
    /// bucket 0, from where the scan is the binary search's answer too).
    #[inline]
    fn bucket(x: f64, per_unit: f64, n: usize) -> usize {
        ((x * per_unit).max(0.0) as usize).min(n - 1)
    }

    #[inline]
    fn index(&self, u: f64) -> usize {
        let mut i = self.guide[Self::bucket(u, self.per_unit, self.guide.len())];
        while i < self.cumulative.len() && self.cumulative[i] <= u {
            i += 1;
        }
        i
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn bound_matches_fox() {
        let k = KldSampling::default();
        // Fox 2003, eq. (7) by hand for k = 2 and k = 100 (eps 0.05, z 2.326).
        let a: f64 = 2.0 / 9.0;
        assert!((k.bound(2) - 10.0 * (1.0 - a + a.sqrt() * 2.326).powi(3)).abs() < 1e-9);
        let b = 2.0 / (9.0 * 99.0);
        assert!((k.bound(100) - 990.0 * (1.0 - b + f64::sqrt(b) * 2.326).powi(3)).abs() < 1e-9);
        assert!(k.bound(1000) > k.bound(100) && k.bound(1) == 0.0);
    }

    /// Fox's procedure one draw at a time, as `sample_size` was first written.
    fn one_at_a_time(kld: &KldSampling, poses: &[Pose2], weights: &[f64], max: usize, rng: &mut impl Rng) -> usize {
        let least = kld.min_particles.min(max);
        let cumulative: Vec<f64> = weights
            .iter()
            .scan(0.0, |acc, w| {
                *acc += w;
                Some(*acc)
            })
            .collect();
        let acc = *cumulative.last().unwrap();
        let mut bins = std::collections::HashSet::new();
        let (mut n, mut bound) = (0, 0.0);
        while n < max {
            let u = rng.random::<f64>() * acc;
            let i = cumulative.partition_point(|&c| c <= u).min(poses.len() - 1);
            if bins.insert(kld.bin(&poses[i])) {
                bound = kld.bound(bins.len());
            }
            n += 1;
            if n >= least && n as f64 >= bound {
                break;
            }
        }
        n
    }

    #[test]
    fn the_first_draws_in_bulk_give_fox_s_count() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for spread in [0.05, 0.5, 3.0, 20.0] {
            let poses: Vec<Pose2> = (0..4000)
                .map(|_| {
                    Pose2::new(
                        rng.random_range(-spread..spread),
                        rng.random_range(-spread..spread),
                        rng.random_range(-3.0..3.0),
                    )
                })
                .collect();
            let w: Vec<f64> = (0..4000).map(|k| 1.0 + (k % 7) as f64).collect();
            let total: f64 = w.iter().sum();
            let w: Vec<f64> = w.iter().map(|x| x / total).collect();
            for (least, max) in
                [(1, 4000), (100, 4000), (1000, 4000), (5000, 4000), (1, 0), (0, 4000), (0, 0), (300, 300)]
            {
                let kld = KldSampling { min_particles: least, ..Default::default() };
                let seed = (spread * 100.0) as u64 + least as u64;
                let bulk = kld.sample_size(&poses, &w, max, &mut rand_chacha::ChaCha8Rng::seed_from_u64(seed));
                let plain = one_at_a_time(&kld, &poses, &w, max, &mut rand_chacha::ChaCha8Rng::seed_from_u64(seed));
                assert_eq!(bulk, plain, "spread {spread}, least {least}, max {max}");
            }
        }
    }

    /// The guide table gives the binary search's index for every draw:
    /// smooth, flat (zero weights), concentrated and degenerate sums, draws
    /// on and beside every cumulative value, 0 and the total.
    #[test]
    fn the_guide_table_inverts_as_the_binary_search() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let smooth: Vec<f64> = (0..1000).map(|_| rng.random::<f64>()).collect();
        let flat: Vec<f64> = (0..1000).map(|k| if k % 3 == 0 { 0.0 } else { rng.random::<f64>() }).collect();
        let heavy: Vec<f64> = (0..1000).map(|k| if k == 617 { 1e6 } else { rng.random::<f64>() * 1e-9 }).collect();
        let tiny: Vec<f64> = (0..1000).map(|_| rng.random::<f64>() * 1e-300).collect();
        for weights in [smooth, flat, heavy, tiny, vec![0.0; 5], vec![1.0], vec![], vec![f64::NAN, 1.0]] {
            let cumulative: Vec<f64> = weights
                .iter()
                .scan(0.0, |acc, w| {
                    *acc += w;
                    Some(*acc)
                })
                .collect();
            let inverse = Inverse::new(&cumulative);
            let total = cumulative.last().copied().unwrap_or(0.0);
            let mut draws: Vec<f64> = (0..5000).map(|_| rng.random::<f64>() * total).collect();
            for &c in &cumulative {
                draws.extend([c, c.next_down(), c.next_up()]);
            }
            draws.extend([0.0, -0.0, total, f64::MIN_POSITIVE]);
            for u in draws {
                let expected = cumulative.partition_point(|&c| c <= u);
                assert_eq!(inverse.index(u), expected, "u = {u:e} of {} weights (total {total:e})", weights.len());
            }
        }
    }

    #[test]
    fn concentrated_clouds_need_fewer_particles() {
        let kld = KldSampling { min_particles: 100, ..Default::default() };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let spread: Vec<Pose2> = (0..20_000)
            .map(|k| Pose2::new((k % 150) as f64 * 0.2, (k / 150) as f64 * 0.2, (k % 7) as f64 - 3.0))
            .collect();
        let tight: Vec<Pose2> =
            (0..20_000).map(|k| Pose2::new(5.0 + (k % 10) as f64 * 0.03, 5.0 + (k % 13) as f64 * 0.03, 0.1)).collect();
        let w = vec![1.0 / 20_000.0; 20_000];
        let n_spread = kld.sample_size(&spread, &w, 20_000, &mut rng);
        let n_tight = kld.sample_size(&tight, &w, 20_000, &mut rng);
        assert_eq!(n_spread, 20_000, "a spread cloud keeps the maximum");
        assert!(n_tight == 100, "one bin: the minimum, got {n_tight}");
        assert_eq!(kld.sample_size(&tight, &w, 50, &mut rng), 50, "bounded above");
    }
}
