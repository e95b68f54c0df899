//! Statistics of a series: the error statistics evo reports (`rmse`,
//! `mean`, `median`, `std`, `min`, `max`, `count`; `std` is the population
//! deviation, as evo's `numpy.std`), numpy's default quantile, and the mean /
//! deviation across seeds the evaluation tables print. One module for the
//! replay summary (`report`) and the evaluation (`eval`) alike.

use serde::{Deserialize, Serialize};

/// Statistics of a series, named as evo names them.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ErrorStats {
    pub count: usize,
    pub rmse: f64,
    pub mean: f64,
    pub median: f64,
    pub std: f64,
    pub min: f64,
    pub max: f64,
}

impl ErrorStats {
    /// `None` for an empty series.
    pub fn of(values: &[f64]) -> Option<Self> {
        if values.is_empty() {
            return None;
        }
        let n = values.len() as f64;
        let mean = values.iter().sum::<f64>() / n;
        let rmse = (values.iter().map(|v| v * v).sum::<f64>() / n).sqrt();
        let std = (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt();
        Some(Self {
            count: values.len(),
            rmse,
            mean,
            median: quantile(values, 0.5),
            std,
            min: values.iter().copied().fold(f64::INFINITY, f64::min),
            max: values.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        })
    }
}

/// The `q` quantile with linear interpolation between order statistics
/// (numpy's default), of a non-empty series.
pub fn quantile(values: &[f64], q: f64) -> f64 {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let h = q.clamp(0.0, 1.0) * (v.len() - 1) as f64;
    let (lo, hi) = (h.floor() as usize, h.ceil() as usize);
    v[lo] + (h - lo as f64) * (v[hi] - v[lo])
}

/// Mean and (population) standard deviation across seeds.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Spread {
    pub mean: f64,
    pub std: f64,
}

impl Spread {
    /// NaN for an empty series.
    pub fn of(v: &[f64]) -> Self {
        ErrorStats::of(v).map_or(Self { mean: f64::NAN, std: f64::NAN }, |e| Self { mean: e.mean, std: e.std })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spread_is_the_mean_and_population_deviation() {
        assert_eq!(Spread::of(&[1.0, 3.0]), Spread { mean: 2.0, std: 1.0 });
        assert!(Spread::of(&[]).mean.is_nan());
    }

    #[test]
    fn stats_match_numpy_on_a_small_series() {
        // numpy: rmse 2.7386, mean 2.5, median 2.5, std 1.1180, min 1, max 4
        let s = ErrorStats::of(&[4.0, 1.0, 3.0, 2.0]).unwrap();
        assert!((s.rmse - 7.5f64.sqrt()).abs() < 1e-12);
        assert_eq!((s.mean, s.median, s.min, s.max, s.count), (2.5, 2.5, 1.0, 4.0, 4));
        assert!((s.std - 1.25f64.sqrt()).abs() < 1e-12);
        assert!(ErrorStats::of(&[]).is_none());
        // numpy.percentile([1, 2, 3, 4], 95) = 3.85
        assert!((quantile(&[4.0, 1.0, 3.0, 2.0], 0.95) - 3.85).abs() < 1e-12);
    }
}
