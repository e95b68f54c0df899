//! The realism file of `semloc simulate --realism FILE` (JSON): a preset
//! to start from and the fields to change, in `sim::Realism`'s names and
//! units (see docs/recordings.md, "Realism"); unknown keys are rejected.
//!
//! ```json
//! { "base": "realistic", "wheel_radius_error": [0.03, 0.0], "gyro_bias_rad_s": 0.005,
//!   "detector": { "object_width_m": 0.5, "duplicate_probability": 0.0,
//!                 "scores": { "matched": [5, 2], "mismatched": [2, 3], "clutter": [2, 5] } } }
//! ```

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::InputError;
use crate::model::ScoreMismatch;
use crate::sim::Realism;

#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RealismFile {
    /// The preset the other fields change (`none` or `realistic`; default `none`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub base: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wheel_radius_error: Option<[f64; 2]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gyro_bias_rad_s: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gyro_bias_walk_rad_s_sqrt_s: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub encoder_ticks_per_rev: Option<u32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stamp_jitter_s: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sample_drop_probability: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ground_truth_drift_m: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ground_truth_drift_rad: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ground_truth_drift_time_s: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ground_truth_latency_s: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub detector: Option<DetectorSection>,
}

#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DetectorSection {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub object_width_m: Option<f64>,
    /// Beta shapes `[a, b]` per kind; `null` for the configured model's scores.
    #[serde(default, skip_serializing_if = "Option::is_none", deserialize_with = "present")]
    pub scores: Option<Option<ScoresSection>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub duplicate_probability: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub duplicate_bearing_sd_rad: Option<f64>,
}

#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ScoresSection {
    pub matched: [f64; 2],
    pub mismatched: [f64; 2],
    pub clutter: [f64; 2],
}

/// A key that is present, even as `null` (`Some(None)`); absent keys are `None` by `default`.
fn present<'de, D: serde::Deserializer<'de>, T: Deserialize<'de>>(d: D) -> Result<Option<Option<T>>, D::Error> {
    Option::<T>::deserialize(d).map(Some)
}

/// A preset's name, or the path of a realism file: the realism it describes.
pub fn realism_from_arg(arg: &str) -> Result<Realism, InputError> {
    if let Some(r) = Realism::preset(arg) {
        return Ok(r);
    }
    let path = Path::new(arg);
    let text = std::fs::read_to_string(path).map_err(|source| InputError::Read { path: path.into(), source })?;
    RealismFile::parse(&text, path)?.resolve(path)
}

impl RealismFile {
    pub fn parse(text: &str, path: &Path) -> Result<Self, InputError> {
        serde_json::from_str(text)
            .map_err(|e| InputError::Parse { path: path.into(), message: format!("invalid realism file: {e}") })
    }

    /// The base preset with the file's fields applied, validated.
    pub fn resolve(&self, path: &Path) -> Result<Realism, InputError> {
        let parse_error = |message: String| InputError::Parse { path: path.into(), message };
        let base = self.base.as_deref().unwrap_or("none");
        let names = Realism::PRESETS.map(|(n, _)| n).join(", ");
        let mut r = Realism::preset(base)
            .ok_or_else(|| parse_error(format!("base: unknown realism preset {base:?} (expected one of {names})")))?;
        macro_rules! set {
            ($($field:ident),*) => { $(if let Some(v) = self.$field { r.$field = v; })* };
        }
        set!(
            wheel_radius_error,
            gyro_bias_rad_s,
            gyro_bias_walk_rad_s_sqrt_s,
            encoder_ticks_per_rev,
            stamp_jitter_s,
            sample_drop_probability,
            ground_truth_drift_m,
            ground_truth_drift_rad,
            ground_truth_drift_time_s,
            ground_truth_latency_s
        );
        if let Some(d) = &self.detector {
            let m = &mut r.detector;
            m.object_width_m = d.object_width_m.unwrap_or(m.object_width_m);
            m.duplicate_probability = d.duplicate_probability.unwrap_or(m.duplicate_probability);
            m.duplicate_bearing_sd_rad = d.duplicate_bearing_sd_rad.unwrap_or(m.duplicate_bearing_sd_rad);
            if let Some(s) = d.scores {
                m.scores = s.map(|s| ScoreMismatch {
                    matched: (s.matched[0], s.matched[1]),
                    mismatched: (s.mismatched[0], s.mismatched[1]),
                    clutter: (s.clutter[0], s.clutter[1]),
                });
            }
        }
        r.validate().map_err(|e| parse_error(e.to_string()))?;
        Ok(r)
    }

    /// Every field of `r` (what a recording's metadata records).
    pub fn describe(r: &Realism) -> Self {
        let d = &r.detector;
        Self {
            base: None,
            wheel_radius_error: Some(r.wheel_radius_error),
            gyro_bias_rad_s: Some(r.gyro_bias_rad_s),
            gyro_bias_walk_rad_s_sqrt_s: Some(r.gyro_bias_walk_rad_s_sqrt_s),
            encoder_ticks_per_rev: Some(r.encoder_ticks_per_rev),
            stamp_jitter_s: Some(r.stamp_jitter_s),
            sample_drop_probability: Some(r.sample_drop_probability),
            ground_truth_drift_m: Some(r.ground_truth_drift_m),
            ground_truth_drift_rad: Some(r.ground_truth_drift_rad),
            ground_truth_drift_time_s: Some(r.ground_truth_drift_time_s),
            ground_truth_latency_s: Some(r.ground_truth_latency_s),
            detector: Some(DetectorSection {
                object_width_m: Some(d.object_width_m),
                scores: Some(d.scores.map(|s| ScoresSection {
                    matched: [s.matched.0, s.matched.1],
                    mismatched: [s.mismatched.0, s.mismatched.1],
                    clutter: [s.clutter.0, s.clutter.1],
                })),
                duplicate_probability: Some(d.duplicate_probability),
                duplicate_bearing_sd_rad: Some(d.duplicate_bearing_sd_rad),
            }),
        }
    }

    pub fn to_json(&self) -> String {
        serde_json::to_string(self).expect("a realism file serialises")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_file_changes_its_base_and_round_trips() {
        let p = Path::new("r.json");
        let r =
            RealismFile::parse(r#"{"base": "realistic", "gyro_bias_rad_s": -0.002, "detector": {"scores": null}}"#, p)
                .unwrap()
                .resolve(p)
                .unwrap();
        assert_eq!(r.gyro_bias_rad_s, -0.002);
        assert_eq!(r.wheel_radius_error, Realism::REALISTIC.wheel_radius_error);
        assert_eq!(r.detector.scores, None);
        let back = RealismFile::parse(&RealismFile::describe(&r).to_json(), p).unwrap().resolve(p).unwrap();
        assert_eq!(back, r);
        assert_eq!(RealismFile::parse("{}", p).unwrap().resolve(p).unwrap(), Realism::NONE);
        let bad = |text: &str| RealismFile::parse(text, p).and_then(|f| f.resolve(p)).unwrap_err().to_string();
        assert!(bad(r#"{"gyro_bias": 1}"#).contains("unknown field `gyro_bias`"));
        assert!(bad(r#"{"base": "rough"}"#).contains("unknown realism preset \"rough\""));
        assert!(bad(r#"{"sample_drop_probability": 1.5}"#).contains("realism.sample_drop_probability"));
        assert!(
            bad(r#"{"detector": {"scores": {"matched": [0, 1], "mismatched": [1, 1], "clutter": [1, 1]}}}"#)
                .contains("detector.scores.matched.a")
        );
    }
}
