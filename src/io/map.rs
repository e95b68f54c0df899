//! Semantic map files (JSON), read into `crate::map::SemanticMap`.
//!
//! ```json
//! { "frame_id": "map",
//!   "classes": ["door", "chair"],
//!   "bounds": { "min": [0, 0], "max": [25, 25] },
//!   "free_space": [ [[0, 0], [25, 0], [25, 3], [0, 3]] ],
//!   "landmarks": [ { "id": 0, "class": "door", "x": 1.5, "y": -2.0, "yaw_rad": 1.57 } ] }
//! ```
//!
//! Positions are metres in the map frame, `yaw_rad` radians (optional,
//! default 0). `bounds` (optional) is where the robot can be; global
//! initialisation draws inside it (default: the landmarks' bounding box).
//! `free_space` (optional) is a list of simple polygons (vertices in order,
//! metres) the robot is always inside one of: corridors and rooms. Global
//! initialisation draws inside them, and particles outside the bounds or the
//! free space get zero weight (the mapped-area prior).
//! How far the map is sure of a landmark (beyond the paper;
//! `docs/inexact-maps.md`): a landmark may carry `covariance_m2` (`[[xx, xy], [xy,
//! yy]]`, m^2, as `semloc map` writes it) and `existence` (the probability
//! that the object is there, in (0, 1]). A landmark that gives neither takes
//! the map's `"landmark_defaults": {"position_sd_m": S, "existence": P}`
//! (`S` per axis), and a map that gives no defaults either (a hand-made map)
//! takes [`UNSTATED`]. `replay --map-exact` ignores all of it (the paper's
//! exact map). `detections` (expected count, written by `semloc map`) is
//! read and ignored. Unknown keys are rejected so that a typo
//! (`"yaw_deg"`) is not silently ignored.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::InputError;
use crate::map::{Landmark, LandmarkUncertainty, SemanticMap};
use crate::model::{ClassId, ModelError};

/// The uncertainty of a landmark in a map that states none, neither for
/// the landmark nor as `landmark_defaults` (a hand-made or surveyed map):
/// `crate::map::UNSTATED_POSITION_SD_M` per axis and `UNSTATED_EXISTENCE`.
pub const UNSTATED: LandmarkDefaults =
    LandmarkDefaults { position_sd_m: crate::map::UNSTATED_POSITION_SD_M, existence: crate::map::UNSTATED_EXISTENCE };

/// A map's `landmark_defaults`: the uncertainty of the landmarks that state none.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct LandmarkDefaults {
    /// Standard deviation of the position per axis, m (0: exact).
    pub position_sd_m: f64,
    /// Probability that the object exists, in (0, 1].
    pub existence: f64,
}

impl LandmarkDefaults {
    /// The paper's exact map.
    pub const EXACT: Self = Self { position_sd_m: 0.0, existence: 1.0 };

    pub fn uncertainty(&self) -> LandmarkUncertainty {
        LandmarkUncertainty::isotropic(self.position_sd_m, self.existence)
    }
}

#[derive(Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct MapFile {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    frame_id: Option<String>,
    classes: Vec<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    bounds: Option<BoundsEntry>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    free_space: Vec<Vec<[f64; 2]>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    landmark_defaults: Option<LandmarkDefaults>,
    landmarks: Vec<LandmarkEntry>,
}

#[derive(Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct BoundsEntry {
    min: [f64; 2],
    max: [f64; 2],
}

#[derive(Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct LandmarkEntry {
    id: u32,
    class: String,
    x: f64,
    y: f64,
    #[serde(default)]
    yaw_rad: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    covariance_m2: Option<[[f64; 2]; 2]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    existence: Option<f64>,
    /// Written by `semloc map`, ignored by the readers.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    detections: Option<f64>,
}

/// What `semloc map` writes beside a landmark (optional in the format,
/// ignored when a map is read): the expected number of detections it explained.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LandmarkExtras {
    pub detections: f64,
}

/// Reads and validates a map file.
pub fn read_map(path: &Path) -> Result<SemanticMap, InputError> {
    let text = std::fs::read_to_string(path).map_err(|source| InputError::Read { path: path.into(), source })?;
    parse_map(&text, path)
}

/// Parses map JSON; `path` is only used in error messages.
pub fn parse_map(text: &str, path: &Path) -> Result<SemanticMap, InputError> {
    let file: MapFile = serde_json::from_str(text)
        .map_err(|e| InputError::Parse { path: path.into(), message: format!("invalid map JSON: {e}") })?;
    let invalid = |field: String, source: ModelError| InputError::Invalid { path: path.into(), field, source };
    let defaults = file.landmark_defaults.unwrap_or(UNSTATED);
    let checks = [
        (
            "position_sd_m",
            defaults.position_sd_m,
            defaults.position_sd_m >= 0.0 && (defaults.position_sd_m * defaults.position_sd_m).is_finite(),
            "a length >= 0 (metres) whose square is finite",
        ),
        (
            "existence",
            defaults.existence,
            defaults.existence > 0.0 && defaults.existence <= 1.0,
            "a probability in (0, 1]",
        ),
    ];
    for (name, value, ok, expected) in checks {
        if !(ok && value.is_finite()) {
            return Err(invalid(
                format!("landmark_defaults.{name}"),
                ModelError::InvalidParameter { name, value, expected },
            ));
        }
    }
    let mut landmarks = Vec::with_capacity(file.landmarks.len());
    for (k, l) in file.landmarks.iter().enumerate() {
        let class = file.classes.iter().position(|c| *c == l.class).ok_or_else(|| {
            invalid(
                format!("landmarks[{k}].class"),
                ModelError::UnknownClass { name: l.class.clone(), known: file.classes.clone() },
            )
        })?;
        let fallback = defaults.uncertainty();
        let uncertainty = LandmarkUncertainty {
            covariance_m2: l.covariance_m2.unwrap_or(fallback.covariance_m2),
            existence: l.existence.unwrap_or(fallback.existence),
        };
        landmarks.push(Landmark {
            id: l.id,
            class: ClassId(class),
            position: [l.x, l.y],
            yaw_rad: l.yaw_rad,
            uncertainty,
        });
    }
    let field = |e: &ModelError| match e {
        ModelError::InvalidLandmark { index, .. } => format!("landmarks[{index}]"),
        _ => "classes".to_string(),
    };
    let map = SemanticMap::new(file.classes, landmarks).map_err(|e| invalid(field(&e), e))?;
    let map = match file.bounds {
        Some(b) => map.with_bounds(b.min, b.max).map_err(|e| invalid("bounds".into(), e))?,
        None => map,
    };
    map.with_free_space(file.free_space).map_err(|e| {
        let field = match &e {
            ModelError::InvalidFreeSpace { index, .. } => format!("free_space[{index}]"),
            _ => "free_space".into(),
        };
        invalid(field, e)
    })
}

/// The JSON text of a map (the format [`parse_map`] reads).
pub fn map_to_json(map: &SemanticMap) -> String {
    map_to_json_with(map, None)
}

/// As [`map_to_json`], with `extras[k]` beside landmark `k` when given
/// (detections rounded to a tenth).
///
/// A map whose landmarks are all exact (a simulated world) says so with
/// `landmark_defaults` of 0 m and 1; otherwise each landmark states what
/// differs from [`UNSTATED`].
pub fn map_to_json_with(map: &SemanticMap, extras: Option<&[LandmarkExtras]>) -> String {
    let all_exact = map.landmarks().iter().all(|l| l.uncertainty == LandmarkUncertainty::EXACT);
    let unstated = UNSTATED.uncertainty();
    let round = |v: f64, unit: f64| (v / unit).round() * unit;
    let file = MapFile {
        landmark_defaults: all_exact.then_some(LandmarkDefaults::EXACT),
        frame_id: Some("map".into()),
        classes: map.classes().to_vec(),
        bounds: map.declared_bounds().map(|(min, max)| BoundsEntry { min, max }),
        free_space: map.free_space().to_vec(),
        landmarks: map
            .landmarks()
            .iter()
            .enumerate()
            .map(|(k, l)| {
                let extra = extras.and_then(|e| e.get(k));
                let u = &l.uncertainty;
                let stated = |differs: bool| !all_exact && differs;
                LandmarkEntry {
                    id: l.id,
                    class: map.classes()[l.class.0].clone(),
                    x: l.position[0],
                    y: l.position[1],
                    yaw_rad: l.yaw_rad,
                    // Full precision: the model reads it back (serde_json's floats round-trip).
                    covariance_m2: stated(u.covariance_m2 != unstated.covariance_m2).then_some(u.covariance_m2),
                    existence: stated(u.existence != unstated.existence).then_some(u.existence),
                    detections: extra.map(|e| round(e.detections, 0.1)),
                }
            })
            .collect(),
    };
    serde_json::to_string_pretty(&file).expect("plain data serialises")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(s: &str) -> Result<SemanticMap, String> {
        parse_map(s, Path::new("m.json")).map_err(|e| e.to_string())
    }

    #[test]
    fn reads_a_map_and_names_bad_fields() {
        let ok = r#"{"classes":["door","chair"],"landmarks":[{"id":3,"class":"chair","x":1,"y":2}]}"#;
        let map = parse(ok).unwrap();
        assert_eq!(map.landmarks()[0].class, ClassId(1));
        assert_eq!(map.landmarks()[0].position, [1.0, 2.0]);
        let e = parse(r#"{"classes":["door"],"landmarks":[{"id":3,"class":"sofa","x":1,"y":2}]}"#).unwrap_err();
        assert!(e.contains("m.json: landmarks[0].class: unknown class \"sofa\""), "{e}");
        let e =
            parse(r#"{"classes":["door"],"landmarks":[{"id":3,"class":"door","x":1,"y":2,"yaw_deg":5}]}"#).unwrap_err();
        assert!(e.contains("m.json") && e.contains("yaw_deg"), "{e}");
        let e = parse(r#"{"classes":["door"],"landmarks":[{"id":3,"class":"door","x":"a","y":2}]}"#).unwrap_err();
        assert!(e.contains("line 1"), "{e}");
        let e = parse(r#"{"classes":["door"],"landmarks":[{"id":1,"class":"door","x":1,"y":2},{"id":1,"class":"door","x":1,"y":2}]}"#)
            .unwrap_err();
        assert!(e.contains("landmarks[1]") && e.contains("duplicate id"), "{e}");
        let e = parse(r#"{"classes":[],"landmarks":[]}"#).unwrap_err();
        assert!(e.contains("classes: the class list is empty"), "{e}");
        let e = parse(r#"{"classes":["door"],"bounds":{"min":[0,0],"max":[0,5]},"landmarks":[]}"#).unwrap_err();
        assert!(e.contains("m.json: bounds"), "{e}");
        let e = parse(r#"{"classes":["door"],"free_space":[[[0,0],[1,0],[1,1]],[[0,0],[1,1]]],"landmarks":[]}"#)
            .unwrap_err();
        assert!(e.contains("m.json: free_space[1]") && e.contains("2 vertices"), "{e}");
    }

    #[test]
    fn maps_round_trip_through_json() {
        let text = r#"{"classes":["door","chair"],"bounds":{"min":[-1,-2],"max":[30,20]},"free_space":[[[0,0],[4,0],[4,3]]],"landmarks":[{"id":3,"class":"chair","x":1.25,"y":2,"yaw_rad":0.5}]}"#;
        let map = parse(text).unwrap();
        assert_eq!(map.robot_bounds(), Some(([-1.0, -2.0], [30.0, 20.0])));
        let again = parse(&map_to_json(&map)).unwrap();
        assert_eq!(again, map);
        let extras = [LandmarkExtras { detections: 12.34 }];
        let with = map_to_json_with(&map, Some(&extras));
        assert!(!with.contains("\"covariance_m2\"") && with.contains("12.3"), "{with}");
        assert_eq!(parse(&with).unwrap(), map);
    }

    #[test]
    fn landmark_uncertainty_is_read_defaulted_and_written() {
        let lm = |extra: &str| {
            format!(
                r#"{{"classes":["door"],{extra}"landmarks":[{{"id":1,"class":"door","x":1,"y":2}},{{"id":2,"class":"door","x":3,"y":2,"covariance_m2":[[0.04,0.01],[0.01,0.09]],"existence":0.5}}]}}"#
            )
        };
        // A hand-made map: the unstated defaults; a stated landmark keeps its own.
        let map = parse(&lm("")).unwrap();
        assert_eq!(map.landmarks()[0].uncertainty, UNSTATED.uncertainty());
        let stated = LandmarkUncertainty { covariance_m2: [[0.04, 0.01], [0.01, 0.09]], existence: 0.5 };
        assert_eq!(map.landmarks()[1].uncertainty, stated);
        assert_eq!(parse(&map_to_json(&map)).unwrap(), map);
        // The map's own defaults.
        let map = parse(&lm(r#""landmark_defaults":{"position_sd_m":0.3,"existence":0.8},"#)).unwrap();
        assert_eq!(map.landmarks()[0].uncertainty, LandmarkUncertainty::isotropic(0.3, 0.8));
        assert_eq!(parse(&map_to_json(&map)).unwrap(), map);
        // An exact map says so and reads back exact.
        let exact = parse(&lm(r#""landmark_defaults":{"position_sd_m":0,"existence":1},"#)).unwrap();
        assert_eq!(exact.landmarks()[0].uncertainty, LandmarkUncertainty::EXACT);
        let exact = SemanticMap::new(exact.classes().to_vec(), vec![exact.landmarks()[0].clone()]).unwrap();
        assert!(map_to_json(&exact).contains("landmark_defaults"));
        assert_eq!(parse(&map_to_json(&exact)).unwrap(), exact);
        // Bad values name their field.
        let e = parse(&lm(r#""landmark_defaults":{"position_sd_m":-1,"existence":1},"#)).unwrap_err();
        assert!(e.contains("m.json: landmark_defaults.position_sd_m"), "{e}");
        let e = parse(&lm(r#""landmark_defaults":{"position_sd_m":0,"existence":0},"#)).unwrap_err();
        assert!(e.contains("landmark_defaults.existence"), "{e}");
        let bad = lm("").replace("0.5}", "1.5}");
        let e = parse(&bad).unwrap_err();
        assert!(e.contains("landmarks[1]") && e.contains("existence"), "{e}");
        let bad = lm("").replace("[0.01,0.09]", "[0.02,0.09]");
        let e = parse(&bad).unwrap_err();
        assert!(e.contains("landmarks[1]") && e.contains("symmetric"), "{e}");
    }
}
