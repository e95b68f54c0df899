//! Score likelihood `p_s(s | c, y.class)`, the middle factor of eq. (3).
//!
//! The paper learns these densities by kernel density estimation (Fig. 7).
//! Here they are an enum: built-in parametric models, a tabulated density
//! (what `semloc calibrate` learns by kernel density estimation, stored as
//! values on a grid over `S`), and an extension point (`ScoreDensity`).
//! The parametric default (a normal truncated to the score range `S`, mean
//! 0.6 / sd 0.3 when the detected class is the true class and 0.2 / 0.3
//! otherwise) is ours, not the paper's: see `docs/model.md`.

use std::fmt::Debug;
use std::sync::Arc;

use super::ClassId;

/// A score density over `S = [s_min, s_max]` for each (detected, true) class pair.
pub trait ScoreDensity: Send + Sync + Debug {
    /// Density of `score` given the detected class and the true class of the
    /// object that produced it. Must be finite and non-negative on `S`.
    fn density(&self, score: f64, detected: ClassId, truth: ClassId) -> f64;

    /// Checks the density against the model's class count and score range.
    fn validate(&self, classes: usize, score_range: [f64; 2]) -> Result<(), String>;
}

/// Mean and standard deviation of a normal before truncation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Normal {
    pub mean: f64,
    pub sd: f64,
}

/// The score likelihood used by eq. (3).
#[derive(Clone, Debug)]
pub enum ScoreModel {
    /// Scores carry no information: `p_s = 1 / |S|` for every class pair.
    Uniform,
    /// A normal truncated to `S`, one for a correct class, one for a wrong one.
    TruncatedNormal { matched: Normal, mismatched: Normal },
    /// One density per (detected, true) class pair, tabulated on a grid over
    /// `S` (e.g. learned by `semloc calibrate`).
    Tabulated(ScoreTable),
    /// Any other density.
    Custom(Arc<dyn ScoreDensity>),
}

/// Score densities tabulated on `n >= 2` evenly spaced nodes spanning the
/// score range `S` (the first node at `s_min`, the last at `s_max`), linear
/// between nodes: `densities[detected * classes + truth]`. Each must be
/// finite, non-negative and integrate to 1 over `S` within 1 % (it is then
/// normalised exactly).
#[derive(Clone, Debug, PartialEq)]
pub struct ScoreTable {
    pub classes: usize,
    pub densities: Vec<Vec<f64>>,
}

impl ScoreTable {
    /// The tabulated value at `score` (linear between nodes; the end nodes
    /// outside `range`), as stored (before the exact normalisation).
    pub fn value_at(&self, range: [f64; 2], score: f64, detected: ClassId, truth: ClassId) -> f64 {
        let v = &self.densities[detected.0 * self.classes + truth.0];
        interpolate(v, range[0], (v.len() - 1) as f64 / (range[1] - range[0]), score)
    }

    /// The largest stored value of one pair's density (an envelope for rejection sampling).
    pub fn max_value(&self, detected: ClassId, truth: ClassId) -> f64 {
        self.densities[detected.0 * self.classes + truth.0].iter().copied().fold(0.0, f64::max)
    }

    fn normalised(&self, classes: usize, range: [f64; 2]) -> Result<Vec<Vec<f64>>, String> {
        if self.classes != classes || self.densities.len() != classes * classes {
            return Err(format!(
                "the table has {} densities for {} classes; expected one per (detected, true) pair: {}",
                self.densities.len(),
                self.classes,
                classes * classes
            ));
        }
        let nodes = self.densities[0].len();
        self.densities
            .iter()
            .enumerate()
            .map(|(k, v)| {
                let pair = format!("density #{k} (detected class {}, true class {})", k / classes, k % classes);
                if v.len() < 2 {
                    return Err(format!("{pair} has {} values; expected at least 2", v.len()));
                }
                if v.len() != nodes {
                    return Err(format!(
                        "{pair} has {} values, density #0 {nodes}; every density needs the same nodes",
                        v.len()
                    ));
                }
                if let Some(bad) = v.iter().find(|x| !(x.is_finite() && **x >= 0.0)) {
                    return Err(format!("{pair} has the value {bad}; expected finite values >= 0"));
                }
                let integral = tabulated_integral(v, range);
                if !((integral - 1.0).abs() <= 0.01) {
                    return Err(format!("{pair} integrates to {integral:.4} over the score range, expected 1"));
                }
                Ok(v.iter().map(|x| x / integral).collect())
            })
            .collect()
    }
}

/// Integral over `range` of the piecewise-linear function with `values` at
/// evenly spaced nodes spanning it (the trapezoid rule, exact for it); at least 2 values.
pub fn tabulated_integral(values: &[f64], range: [f64; 2]) -> f64 {
    let h = (range[1] - range[0]) / (values.len() - 1) as f64;
    h * (values.iter().sum::<f64>() - 0.5 * (values[0] + values[values.len() - 1]))
}

#[inline]
fn interpolate(v: &[f64], s0: f64, inv_step: f64, s: f64) -> f64 {
    let pos = ((s - s0) * inv_step).clamp(0.0, (v.len() - 1) as f64);
    let k = (pos as usize).min(v.len() - 2);
    let f = pos - k as f64;
    v[k] + f * (v[k + 1] - v[k])
}

impl Default for ScoreModel {
    /// Truncated normals: matched N(0.6, 0.3^2), mismatched N(0.2, 0.3^2)
    /// (the suggested parametric default of `docs/model.md`).
    fn default() -> Self {
        ScoreModel::TruncatedNormal {
            matched: Normal { mean: 0.6, sd: 0.3 },
            mismatched: Normal { mean: 0.2, sd: 0.3 },
        }
    }
}

/// A validated score model with its normalising constants precomputed.
#[derive(Clone, Debug)]
pub(crate) enum ScoreEval {
    Uniform { density: f64 },
    TruncatedNormal { matched: TruncNormal, mismatched: TruncNormal },
    Tabulated { classes: usize, s0: f64, inv_step: f64, densities: Vec<Vec<f64>> },
    Custom(Arc<dyn ScoreDensity>),
}

#[derive(Clone, Copy, Debug)]
pub(crate) struct TruncNormal {
    mean: f64,
    inv_sd: f64,
    /// 1 / (sd * sqrt(2 pi) * (Phi(b) - Phi(a))).
    scale: f64,
}

impl TruncNormal {
    fn new(n: Normal, range: [f64; 2]) -> Result<Self, String> {
        if !(n.mean.is_finite() && n.sd.is_finite() && n.sd > 0.0) {
            return Err(format!("truncated normal needs a finite mean and sd > 0, got mean {} sd {}", n.mean, n.sd));
        }
        let cdf = |s: f64| 0.5 * libm::erfc(-(s - n.mean) / (n.sd * std::f64::consts::SQRT_2));
        let mass = cdf(range[1]) - cdf(range[0]);
        if !(mass > 1e-300) {
            return Err(format!(
                "normal (mean {}, sd {}) has no mass on the score range [{}, {}]",
                n.mean, n.sd, range[0], range[1]
            ));
        }
        let scale = 1.0 / (n.sd * (2.0 * std::f64::consts::PI).sqrt() * mass);
        Ok(Self { mean: n.mean, inv_sd: 1.0 / n.sd, scale })
    }

    #[inline]
    fn density(&self, s: f64) -> f64 {
        let z = (s - self.mean) * self.inv_sd;
        self.scale * crate::math::exp(-0.5 * z * z)
    }
}

impl ScoreEval {
    pub(crate) fn new(model: &ScoreModel, classes: usize, range: [f64; 2]) -> Result<Self, String> {
        Ok(match model {
            ScoreModel::Uniform => ScoreEval::Uniform { density: 1.0 / (range[1] - range[0]) },
            ScoreModel::TruncatedNormal { matched, mismatched } => ScoreEval::TruncatedNormal {
                matched: TruncNormal::new(*matched, range).map_err(|e| format!("matched: {e}"))?,
                mismatched: TruncNormal::new(*mismatched, range).map_err(|e| format!("mismatched: {e}"))?,
            },
            ScoreModel::Tabulated(t) => {
                let densities = t.normalised(classes, range)?;
                let inv_step = (densities[0].len() - 1) as f64 / (range[1] - range[0]);
                ScoreEval::Tabulated { classes, s0: range[0], inv_step, densities }
            }
            ScoreModel::Custom(d) => {
                d.validate(classes, range)?;
                ScoreEval::Custom(d.clone())
            }
        })
    }

    /// `p_s(s | detected, truth)` for a score inside the range.
    #[inline]
    pub(crate) fn density(&self, s: f64, detected: ClassId, truth: ClassId) -> f64 {
        match self {
            ScoreEval::Uniform { density } => *density,
            ScoreEval::TruncatedNormal { matched, mismatched } => {
                if detected == truth {
                    matched.density(s)
                } else {
                    mismatched.density(s)
                }
            }
            ScoreEval::Tabulated { classes, s0, inv_step, densities } => {
                interpolate(&densities[detected.0 * classes + truth.0], *s0, *inv_step, s)
            }
            ScoreEval::Custom(d) => d.density(s, detected, truth),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn truncated_normal_integrates_to_one_on_the_range() {
        let range = [-0.5, 1.5];
        let eval = ScoreEval::new(&ScoreModel::default(), 2, range).unwrap();
        for (d, t) in [(0, 0), (0, 1)] {
            let steps = 20_000;
            let h = (range[1] - range[0]) / steps as f64;
            let integral: f64 =
                (0..steps).map(|k| eval.density(range[0] + (k as f64 + 0.5) * h, ClassId(d), ClassId(t)) * h).sum();
            assert!((integral - 1.0).abs() < 1e-6, "({d},{t}): {integral}");
        }
        // Correct-class scores are likelier high, wrong-class likelier low.
        assert!(eval.density(0.9, ClassId(0), ClassId(0)) > eval.density(0.9, ClassId(0), ClassId(1)));
        assert!(eval.density(0.0, ClassId(0), ClassId(0)) < eval.density(0.0, ClassId(0), ClassId(1)));
    }

    #[test]
    fn tabulated_densities_interpolate_and_are_normalised() {
        let range = [0.0, 2.0];
        // Detected-major: (0,0) rises linearly, (0,1) and (1,1) flat, (1,0) falls; each integrates to 1.
        let table = ScoreTable {
            classes: 2,
            densities: vec![vec![0.0, 0.5, 1.0], vec![0.5; 3], vec![1.0, 0.5, 0.0], vec![0.5; 3]],
        };
        let eval = ScoreEval::new(&ScoreModel::Tabulated(table.clone()), 2, range).unwrap();
        assert!((eval.density(0.5, ClassId(0), ClassId(0)) - 0.25).abs() < 1e-12);
        assert!((eval.density(1.5, ClassId(1), ClassId(0)) - 0.25).abs() < 1e-12);
        assert!((eval.density(2.0, ClassId(0), ClassId(0)) - 1.0).abs() < 1e-12);
        assert!((eval.density(0.3, ClassId(0), ClassId(1)) - 0.5).abs() < 1e-12);
        assert!((table.value_at(range, 1.0, ClassId(0), ClassId(0)) - 0.5).abs() < 1e-12);
        // Within 1 % of 1 is normalised exactly; anything else names the pair.
        let mut off = table.clone();
        off.densities[3] = vec![0.504; 3];
        let eval = ScoreEval::new(&ScoreModel::Tabulated(off.clone()), 2, range).unwrap();
        assert!((eval.density(1.0, ClassId(1), ClassId(1)) - 0.5).abs() < 1e-12);
        off.densities[3] = vec![0.6; 3];
        let err = ScoreEval::new(&ScoreModel::Tabulated(off.clone()), 2, range).unwrap_err();
        assert!(err.contains("density #3 (detected class 1, true class 1) integrates to 1.2000"), "{err}");
        off.densities[3] = vec![0.5, f64::NAN, 0.5];
        assert!(ScoreEval::new(&ScoreModel::Tabulated(off.clone()), 2, range).unwrap_err().contains("NaN"));
        // A sloped density on other nodes would be read on the wrong grid: rejected.
        off.densities[3] = vec![0.0, 0.25, 0.5, 0.75, 1.0];
        let err = ScoreEval::new(&ScoreModel::Tabulated(off.clone()), 2, range).unwrap_err();
        assert!(err.contains("density #3") && err.contains("same nodes"), "{err}");
        off.densities.pop();
        assert!(ScoreEval::new(&ScoreModel::Tabulated(off), 2, range).unwrap_err().contains("3 densities"));
    }

    #[test]
    fn rejects_degenerate_normals() {
        let bad = ScoreModel::TruncatedNormal {
            matched: Normal { mean: 0.6, sd: -0.3 },
            mismatched: Normal { mean: 0.2, sd: 0.3 },
        };
        assert!(ScoreEval::new(&bad, 2, [-0.5, 1.5]).unwrap_err().contains("sd > 0"));
        let far = ScoreModel::TruncatedNormal {
            matched: Normal { mean: 1e6, sd: 1e-3 },
            mismatched: Normal { mean: 0.2, sd: 0.3 },
        };
        assert!(ScoreEval::new(&far, 2, [-0.5, 1.5]).unwrap_err().contains("no mass"));
    }
}
