//! Score likelihood `p_s(s | c, y.class)`, the middle factor of eq. (3).
//!
//! The paper learns these densities by kernel density estimation (Fig. 7).
//! Here they are an enum of built-in parametric models plus an extension
//! point (`ScoreDensity`) so that a learned model plugs in beside them.
//! The parametric default (a normal truncated to the score range `S`, mean
//! 0.6 / sd 0.3 when the detected class is the true class and 0.2 / 0.3
//! otherwise) is ours, not the paper's: see `../shared/docs/model.md`.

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
    /// Any other density, e.g. one learned from a calibration recording.
    Custom(Arc<dyn ScoreDensity>),
}

impl Default for ScoreModel {
    /// Truncated normals: matched N(0.6, 0.3^2), mismatched N(0.2, 0.3^2)
    /// (the suggested parametric default of `../shared/docs/model.md`).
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
        self.scale * (-0.5 * z * z).exp()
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
                if detected == truth { matched.density(s) } else { mismatched.density(s) }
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
            let integral: f64 = (0..steps)
                .map(|k| eval.density(range[0] + (k as f64 + 0.5) * h, ClassId(d), ClassId(t)) * h)
                .sum();
            assert!((integral - 1.0).abs() < 1e-6, "({d},{t}): {integral}");
        }
        // Correct-class scores are likelier high, wrong-class likelier low.
        assert!(eval.density(0.9, ClassId(0), ClassId(0)) > eval.density(0.9, ClassId(0), ClassId(1)));
        assert!(eval.density(0.0, ClassId(0), ClassId(0)) < eval.density(0.0, ClassId(0), ClassId(1)));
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
