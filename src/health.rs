//! Map health without ground truth (beyond the paper; `docs/inexact-maps.md`,
//! "Map health"): where the replay's map disagrees with what the camera saw,
//! judged at the filter's estimate frame by frame.
//!
//! Per landmark over the run ([`LandmarkHealth`]):
//! - expected detections: `sum_f p_d(y | x_f)`, eq. (2) at the estimate
//!   `x_f` (without the landmark's existence probability: what it would
//!   give if it were there);
//! - associated detections: `sum_f sum_j P(z_j from y | Z_f, x_f)`, the
//!   association marginals of eq. (8);
//! - the bearing residuals `b_j - beta(x_f, y)` weighted by those marginals,
//!   with their mean and the position offset that explains them in least
//!   squares: a residual `e` at range `r` is a displacement `r e` across the
//!   line of sight (unit normal `u`) with variance `r^2 sigma_b^2`, so the
//!   offset is `d = A^-1 b`, `A = sum w u u^T / (r^2 sigma_b^2) + I / s0^2`,
//!   `b = sum w u e / (r sigma_b^2)`, with a weak prior `s0` = 2 m for the
//!   directions no view constrains.
//!
//! - the removal gain: `sum_f ln L_f(Y \ y) - ln L_f(Y)`, how much better
//!   the frames fit eq. (8) without the landmark, from the marginals alone:
//!   `L(Y \ y) / L(Y) = P(y missed | Z) / (1 - e p_d(y))`, since the
//!   associations that miss `y` are `(1 - e p_d) L(Y \ y)` of `L(Y)` (`e`
//!   its existence probability).
//!
//! Flags ([`Health`]): `missing` where at least `min_expected` detections
//! were expected and the removal gain is at least `missing_nats`; `moved`
//! where the offset is longer than `moved_m` and significant (`d^T A d`
//! above `moved_chi2`, 2 degrees of freedom). Unmapped objects (clusters of
//! detections no landmark explains) are located at the end by the map
//! builder (`mapping::build_map` with this map as the prior, the estimates
//! as the poses): its `Added` landmarks.

use crate::calibrate::CalibrationFrame;
use crate::geometry::{Pose2, wrap_angle};
use crate::likelihood::AssociationMarginals;
use crate::map::SemanticMap;
use crate::mapping::{Change, MappingError, MappingParams, build_map};
use crate::model::{ClassId, Detection, SensorModel};

/// When a landmark is flagged.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HealthParams {
    /// A landmark is judged only where this many detections were expected (default 5).
    pub min_expected: f64,
    /// Missing: the frames fit this much better without it (nats; default 3, odds of 20 to 1, as
    /// `mapping::MappingParams::change_nats`).
    pub missing_nats: f64,
    /// Moved: an offset longer than this (m; default 0.4) ...
    pub moved_m: f64,
    /// ... and this significant (`d^T A d`, chi-square with 2 degrees of freedom; default 13.8, p = 0.001).
    pub moved_chi2: f64,
    /// At least this many associated detections for a move (default 5).
    pub moved_min_associated: f64,
    /// Prior standard deviation of an offset (m; default 2): keeps `A` invertible.
    pub prior_sd_m: f64,
    /// An unmapped object this close to a landmark of its class is that landmark's (m; default 1).
    pub near_landmark_m: f64,
}

impl Default for HealthParams {
    fn default() -> Self {
        Self {
            min_expected: 5.0,
            missing_nats: 3.0,
            moved_m: 0.4,
            moved_chi2: 13.8,
            moved_min_associated: 5.0,
            prior_sd_m: 2.0,
            near_landmark_m: 1.0,
        }
    }
}

/// One landmark's evidence so far.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LandmarkHealth {
    /// `sum_f p_d(y | x_f)`.
    pub expected: f64,
    /// `sum_f sum_j P(z_j from y)`.
    pub associated: f64,
    /// `sum w e` (rad): with `associated`, the mean bearing residual.
    pub residual_sum_rad: f64,
    /// `sum_f ln L_f(Y \ y) - ln L_f(Y)` (module doc), nats.
    pub removal_gain_nats: f64,
    /// The offset's information `A` without its prior (`[xx, xy, yy]`) and `b`.
    info: [f64; 3],
    rhs: [f64; 2],
}

/// What the evidence says of a landmark.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Health {
    /// Fewer than `min_expected` detections expected: not judged.
    Unjudged,
    Healthy,
    Missing,
    /// The object stands `offset_m` (map frame) from the landmark.
    Moved {
        offset_m: [f64; 2],
    },
}

impl Health {
    pub fn name(&self) -> &'static str {
        match self {
            Health::Unjudged => "unjudged",
            Health::Healthy => "healthy",
            Health::Missing => "missing",
            Health::Moved { .. } => "moved",
        }
    }
}

impl LandmarkHealth {
    /// Mean bearing residual (rad), 0 without associations.
    pub fn mean_residual_rad(&self) -> f64 {
        if self.associated > 0.0 { self.residual_sum_rad / self.associated } else { 0.0 }
    }

    /// The least-squares offset (m) and its significance `d^T A d`.
    pub fn offset(&self, params: &HealthParams) -> ([f64; 2], f64) {
        let p = 1.0 / (params.prior_sd_m * params.prior_sd_m);
        let [xx, xy, yy] = [self.info[0] + p, self.info[1], self.info[2] + p];
        let det = xx * yy - xy * xy;
        let d = [(yy * self.rhs[0] - xy * self.rhs[1]) / det, (xx * self.rhs[1] - xy * self.rhs[0]) / det];
        let chi2 = d[0] * (xx * d[0] + xy * d[1]) + d[1] * (xy * d[0] + yy * d[1]);
        (d, chi2)
    }

    pub fn health(&self, params: &HealthParams) -> Health {
        if self.expected < params.min_expected {
            return Health::Unjudged;
        }
        if self.removal_gain_nats >= params.missing_nats {
            return Health::Missing;
        }
        let (d, chi2) = self.offset(params);
        if self.associated >= params.moved_min_associated
            && d[0].hypot(d[1]) > params.moved_m
            && chi2 > params.moved_chi2
        {
            return Health::Moved { offset_m: d };
        }
        Health::Healthy
    }
}

/// The map's health over a replay: one [`LandmarkHealth`] per landmark (in
/// the map's order), and the frames seen (detections at the estimates) for
/// the unmapped objects.
#[derive(Clone, Debug)]
pub struct MapHealth {
    pub params: HealthParams,
    pub landmarks: Vec<LandmarkHealth>,
    pub frames: Vec<CalibrationFrame>,
}

impl MapHealth {
    pub fn new(map: &SemanticMap, params: HealthParams) -> Self {
        Self { params, landmarks: vec![LandmarkHealth::default(); map.landmarks().len()], frames: Vec::new() }
    }

    /// Adds one frame seen from `pose` (the estimate) at `t_ns`, with the
    /// association marginals of eq. (8) there
    /// (`crate::likelihood::association_marginals`, RFS: probabilities, not
    /// MLD's 0/1 choice; their rows name the detectable objects). The caller
    /// adds the frames where the filter reports itself converged: elsewhere
    /// the estimate says little.
    pub fn observe(
        &mut self,
        model: &SensorModel,
        map: &SemanticMap,
        (t_ns, pose): (i64, &Pose2),
        detections: &[Detection],
        marginals: &AssociationMarginals,
    ) {
        // Marginals that say nothing (the estimate explained nothing: every
        // probability 0) are not evidence.
        if marginals.missed.iter().chain(&marginals.clutter).all(|&p| p == 0.0) {
            return;
        }
        self.frames.push(CalibrationFrame { t_ns, pose: *pose, detections: detections.to_vec() });
        let landmarks = map.landmarks();
        let sb2 = model.params().observation.sigma_bearing_rad.powi(2);
        let camera = model.camera_position(pose);
        let m = marginals.detections.min(detections.len());
        for (row, &index) in marginals.objects.iter().enumerate() {
            let (Some(l), Some(h)) = (landmarks.get(index), self.landmarks.get_mut(index)) else { continue };
            let Some((r, beta)) = model.observe(pose, l.position) else { continue };
            let pd = model.detection_probability_at(r);
            h.expected += pd;
            let missed = marginals.missed.get(row).copied().unwrap_or(1.0).max(f64::MIN_POSITIVE);
            h.removal_gain_nats += missed.ln() - (1.0 - pd * l.uncertainty.existence).ln();
            let (dx, dy) = (l.position[0] - camera[0], l.position[1] - camera[1]);
            let r = r.max(1e-6);
            let u = [-dy / r, dx / r];
            for (j, d) in detections.iter().enumerate().take(m) {
                let w = marginals.assoc.get(row * marginals.detections + j).copied().unwrap_or(0.0);
                if !(w > 0.0) {
                    continue;
                }
                let e = wrap_angle(d.bearing_rad - beta);
                h.associated += w;
                h.residual_sum_rad += w * e;
                let a = w / (r * r * sb2);
                h.info[0] += a * u[0] * u[0];
                h.info[1] += a * u[0] * u[1];
                h.info[2] += a * u[1] * u[1];
                h.rhs[0] += a * u[0] * r * e;
                h.rhs[1] += a * u[1] * r * e;
            }
        }
    }

    pub fn health(&self, k: usize) -> Health {
        self.landmarks[k].health(&self.params)
    }
}

/// A place where the map is wrong, for the summary.
#[derive(Clone, Debug, PartialEq)]
pub struct Suspect {
    pub kind: SuspectKind,
    /// The landmark's id (`None`: an unmapped object).
    pub landmark: Option<u32>,
    pub class: ClassId,
    /// Where the object is thought to be (map frame, m): the landmark's
    /// position, moved by the offset, or the unmapped object's.
    pub position: [f64; 2],
    /// The evidence in words.
    pub evidence: String,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SuspectKind {
    Missing,
    Moved,
    Unmapped,
}

impl SuspectKind {
    pub fn name(&self) -> &'static str {
        match self {
            SuspectKind::Missing => "missing",
            SuspectKind::Moved => "moved",
            SuspectKind::Unmapped => "unmapped",
        }
    }
}

impl MapHealth {
    /// The flagged landmarks, map order.
    pub fn landmark_suspects(&self, map: &SemanticMap) -> Vec<Suspect> {
        map.landmarks()
            .iter()
            .zip(&self.landmarks)
            .filter_map(|(l, h)| {
                let evidence = format!(
                    "expected {:.1} detections, associated {:.1}, mean bearing residual {:.1} deg, the frames fit {:.1} nats better without it",
                    h.expected,
                    h.associated,
                    h.mean_residual_rad().to_degrees(),
                    h.removal_gain_nats
                );
                let (kind, position) = match h.health(&self.params) {
                    Health::Missing => (SuspectKind::Missing, l.position),
                    Health::Moved { offset_m: d } => (SuspectKind::Moved, [l.position[0] + d[0], l.position[1] + d[1]]),
                    _ => return None,
                };
                let evidence = match kind {
                    SuspectKind::Moved => format!(
                        "{evidence}; offset ({:.2}, {:.2}) m",
                        position[0] - l.position[0],
                        position[1] - l.position[1]
                    ),
                    _ => evidence,
                };
                Some(Suspect { kind, landmark: Some(l.id), class: l.class, position, evidence })
            })
            .collect()
    }
}

impl MapHealth {
    /// The unmapped objects: clusters of detections no landmark explains in
    /// the frames seen, located by the map builder with `map` as its prior
    /// (its `Added` landmarks; module doc), leaving out those within
    /// `HealthParams::near_landmark_m` of a landmark of their class (that
    /// landmark displaced, or an object reported twice: the landmark's own
    /// verdict speaks for it). None from fewer than `MIN_FRAMES_FOR_UNMAPPED`
    /// frames or without a clutter rate.
    pub fn unmapped(&self, model: &SensorModel, map: &SemanticMap) -> Result<Vec<Suspect>, MappingError> {
        let frames = &self.frames;
        if frames.len() < MIN_FRAMES_FOR_UNMAPPED
            || frames.iter().all(|f| f.detections.is_empty())
            || !(model.clutter_rate() > 0.0)
        {
            return Ok(Vec::new());
        }
        let result = build_map(model, frames, Some(map), &MappingParams::default(), &mut |_| {})?;
        let near = |class: ClassId, p: &[f64; 2]| {
            map.landmarks().iter().any(|l| {
                l.class == class && (l.position[0] - p[0]).hypot(l.position[1] - p[1]) < self.params.near_landmark_m
            })
        };
        Ok(result
            .changes
            .iter()
            .filter_map(|c| match c {
                Change::Added { id, class, position } if !near(*class, position) => {
                    let explained =
                        result.landmarks.iter().find(|l| l.landmark.id == *id).map_or(0.0, |l| l.detections);
                    Some(Suspect {
                        kind: SuspectKind::Unmapped,
                        landmark: None,
                        class: *class,
                        position: *position,
                        evidence: format!(
                            "{explained:.1} detections no landmark explains agree on this place (the map builder with this map as its prior)"
                        ),
                    })
                }
                _ => None,
            })
            .collect())
    }

    /// Every suspect: the flagged landmarks, then the unmapped objects.
    pub fn suspects(&self, model: &SensorModel, map: &SemanticMap) -> Result<Vec<Suspect>, MappingError> {
        let mut all = self.landmark_suspects(map);
        all.extend(self.unmapped(model, map)?);
        Ok(all)
    }
}

/// Frames [`unmapped`] needs at least.
pub const MIN_FRAMES_FOR_UNMAPPED: usize = 10;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::likelihood::{LikelihoodConfig, Scratch, set_association_marginals};
    use crate::map::Landmark;
    use crate::model::SensorModelParams;

    fn one_landmark(at: [f64; 2]) -> SemanticMap {
        SemanticMap::new(
            vec!["door".into(), "chair".into()],
            vec![Landmark { id: 7, class: ClassId(0), position: at, ..Default::default() }],
        )
        .unwrap()
    }

    /// The removal gain from the marginals is `ln L(Y \ y) - ln L(Y)`
    /// computed by eq. (8) with and without the landmark, frame by frame,
    /// for uncertain landmarks (existence 0.7) and clutter.
    #[test]
    fn the_removal_gain_is_the_likelihood_ratio_without_the_landmark() {
        let model = SensorModel::new(SensorModelParams::default()).unwrap();
        let u = crate::map::LandmarkUncertainty::isotropic(0.2, 0.7);
        let at = |id: u32, class: usize, x: f64, y: f64| Landmark {
            id,
            class: ClassId(class),
            position: [x, y],
            uncertainty: u,
            ..Default::default()
        };
        let map = SemanticMap::new(
            vec!["door".into(), "chair".into()],
            vec![at(0, 0, 3.0, 0.5), at(1, 1, 4.0, -1.0), at(2, 0, 2.5, 1.5)],
        )
        .unwrap();
        let config = LikelihoodConfig::default();
        let mut scratch = Scratch::default();
        let pose = Pose2::new(0.0, 0.0, 0.0);
        let frames: [&[Detection]; 3] = [
            &[],
            &[Detection { class: ClassId(0), score: 0.8, bearing_rad: 0.17 }],
            &[
                Detection { class: ClassId(1), score: 0.6, bearing_rad: -0.25 },
                Detection { class: ClassId(0), score: 0.2, bearing_rad: 0.5 },
            ],
        ];
        for dets in frames {
            let frame = model.prepare(dets).unwrap();
            let marginals =
                set_association_marginals(&model, &pose, map.landmarks(), &frame, &config, &mut scratch).unwrap();
            let full =
                crate::likelihood::set_log_likelihood(&model, &pose, map.landmarks(), &frame, &config, &mut scratch)
                    .unwrap()
                    .log_likelihood;
            for k in 0..3 {
                let mut h = MapHealth::new(&map, HealthParams::default());
                h.observe(&model, &map, (0, &pose), dets, &marginals);
                let without: Vec<Landmark> =
                    map.landmarks().iter().enumerate().filter(|(i, _)| *i != k).map(|(_, l)| l.clone()).collect();
                let less =
                    crate::likelihood::set_log_likelihood(&model, &pose, &without, &frame, &config, &mut scratch)
                        .unwrap()
                        .log_likelihood;
                let gain = h.landmarks[k].removal_gain_nats;
                assert!(
                    (gain - (less - full)).abs() < 1e-9,
                    "landmark {k}, {} detections: {gain} against {}",
                    dets.len(),
                    less - full
                );
            }
        }
    }

    /// Seen from a circle of poses, an object 0.8 m from its landmark is
    /// found moved by about that offset; where it stands, healthy; never
    /// seen, missing.
    #[test]
    fn moved_missing_and_healthy_landmarks() {
        let model = SensorModel::new(SensorModelParams {
            clutter: crate::model::ClutterParams { rate: 0.5 },
            ..Default::default()
        })
        .unwrap();
        let map = one_landmark([0.0, 0.0]);
        let config = LikelihoodConfig::default();
        let mut scratch = Scratch::default();
        let mut run = |object: Option<[f64; 2]>| {
            let mut h = MapHealth::new(&map, HealthParams::default());
            for k in 0..40 {
                let a = k as f64 * 0.3;
                let pose = Pose2::new(4.0 * a.cos(), 4.0 * a.sin(), a + std::f64::consts::PI);
                let dets: Vec<Detection> = object
                    .and_then(|o| model.observe(&pose, o))
                    .map(|(_, beta)| Detection { class: ClassId(0), score: 0.9, bearing_rad: beta })
                    .into_iter()
                    .collect();
                let frame = model.prepare(&dets).unwrap();
                let marginals =
                    set_association_marginals(&model, &pose, map.landmarks(), &frame, &config, &mut scratch).unwrap();
                h.observe(&model, &map, (k as i64, &pose), &dets, &marginals);
            }
            h
        };
        assert_eq!(run(Some([0.0, 0.0])).health(0), Health::Healthy);
        assert_eq!(run(None).health(0), Health::Missing);
        match run(Some([0.8, 0.3])).health(0) {
            Health::Moved { offset_m } => {
                assert!((offset_m[0] - 0.8).abs() < 0.15 && (offset_m[1] - 0.3).abs() < 0.15, "{offset_m:?}")
            }
            other => panic!("{other:?}"),
        }
        let h = run(None);
        let s = h.landmark_suspects(&map);
        assert_eq!(s.len(), 1);
        assert_eq!((s[0].kind, s[0].landmark), (SuspectKind::Missing, Some(7)));
    }
}
