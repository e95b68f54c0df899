//! The map's health in the summary (`crate::health`): the suspects as the
//! JSON's `map_suspects` and the printed lines.

use serde::Serialize;

use crate::health::{MapHealth, Suspect};
use crate::map::SemanticMap;

/// A place where the map looks wrong.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MapSuspect {
    /// `missing`, `moved` or `unmapped`.
    pub kind: String,
    /// The landmark's id (none for an unmapped object).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub landmark: Option<u32>,
    pub class: String,
    /// Where the object is thought to be (map frame, m).
    pub position_m: [f64; 2],
    pub evidence: String,
}

impl MapSuspect {
    pub fn new(s: &Suspect, classes: &[String]) -> Self {
        Self {
            kind: s.kind.name().into(),
            landmark: s.landmark,
            class: classes.get(s.class.0).cloned().unwrap_or_default(),
            position_m: s.position,
            evidence: s.evidence.clone(),
        }
    }

    /// One printed line.
    pub fn line(&self) -> String {
        let what = match self.landmark {
            Some(id) => format!("landmark {id} ({}) {}", self.class, self.kind),
            None => format!("{} {} at ({:.2}, {:.2}) m", self.kind, self.class, self.position_m[0], self.position_m[1]),
        };
        format!("{what}: {}", self.evidence)
    }
}

/// One landmark's evidence over the run (`crate::health::LandmarkHealth`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LandmarkEvidence {
    pub id: u32,
    pub class: String,
    /// `unjudged`, `healthy`, `missing` or `moved`.
    pub health: String,
    /// Detections expected at the estimates (sum of eq. (2)'s `p_d`).
    pub expected_detections: f64,
    /// Detections associated (sum of eq. (8)'s association marginals).
    pub associated_detections: f64,
    /// Mean bearing residual of the associated detections, degrees.
    pub mean_bearing_residual_deg: f64,
    /// How much better the frames fit without it (nats; `missing` from 3).
    pub removal_gain_nats: f64,
    /// The position offset that explains the residuals (m, map frame).
    pub offset_m: [f64; 2],
}

/// What the summary holds of the map's health.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct HealthReport {
    /// Landmarks with enough expected detections to be judged.
    pub judged: usize,
    pub suspects: Vec<MapSuspect>,
    /// Every landmark seen at all (expected detections above 0), map order.
    pub landmarks: Vec<LandmarkEvidence>,
}

impl HealthReport {
    /// The landmarks judged and `suspects` (`MapHealth::suspects`).
    pub fn new(health: &MapHealth, map: &SemanticMap, suspects: &[Suspect]) -> Self {
        let judged =
            (0..map.landmarks().len()).filter(|&k| health.health(k) != crate::health::Health::Unjudged).count();
        let round = |v: f64, unit: f64| (v / unit).round() * unit;
        let landmarks = map
            .landmarks()
            .iter()
            .zip(&health.landmarks)
            .enumerate()
            .filter(|(_, (_, h))| h.expected > 0.0)
            .map(|(k, (l, h))| {
                let (d, _) = h.offset(&health.params);
                LandmarkEvidence {
                    id: l.id,
                    class: map.classes()[l.class.0].clone(),
                    health: health.health(k).name().into(),
                    expected_detections: round(h.expected, 0.01),
                    associated_detections: round(h.associated, 0.01),
                    mean_bearing_residual_deg: round(h.mean_residual_rad().to_degrees(), 0.01),
                    removal_gain_nats: round(h.removal_gain_nats, 0.01),
                    offset_m: d.map(|v| round(v, 0.001)),
                }
            })
            .collect();
        Self { judged, suspects: suspects.iter().map(|s| MapSuspect::new(s, map.classes())).collect(), landmarks }
    }
}
