//! The semantic map `Y = {y_1..y_N}` of `../shared/docs/model.md`: landmarks with
//! a position (m, map frame), an orientation (rad) and a class. Only position
//! and class enter the observation model (eq. (2)-(3)).
//!
//! This module holds the in-memory types and their validation; reading map
//! files belongs to `io`.

use crate::model::{ClassId, ModelError};

/// One map object `y_i`.
#[derive(Clone, Debug, PartialEq)]
pub struct Landmark {
    /// Identifier from the map file (unique within a map).
    pub id: u32,
    /// Index into the map's class list.
    pub class: ClassId,
    /// Position in the map frame, metres.
    pub position: [f64; 2],
    /// Orientation in the map frame, radians (unused by the paper's model).
    pub yaw_rad: f64,
}

/// A validated semantic map: class names and landmarks.
#[derive(Clone, Debug, PartialEq)]
pub struct SemanticMap {
    classes: Vec<String>,
    landmarks: Vec<Landmark>,
}

impl SemanticMap {
    /// Builds a map, rejecting unknown classes, duplicate ids and non-finite
    /// coordinates.
    pub fn new(classes: Vec<String>, landmarks: Vec<Landmark>) -> Result<Self, ModelError> {
        crate::model::validate_class_names(&classes)?;
        let mut ids = std::collections::HashSet::new();
        for (index, l) in landmarks.iter().enumerate() {
            if l.class.0 >= classes.len() {
                return Err(ModelError::ClassIndex { index: l.class.0, classes: classes.len() });
            }
            if !(l.position[0].is_finite() && l.position[1].is_finite() && l.yaw_rad.is_finite()) {
                return Err(ModelError::InvalidLandmark { index, id: l.id, reason: "non-finite position or yaw".into() });
            }
            if !ids.insert(l.id) {
                return Err(ModelError::InvalidLandmark { index, id: l.id, reason: "duplicate id".into() });
            }
        }
        Ok(Self { classes, landmarks })
    }

    pub fn classes(&self) -> &[String] {
        &self.classes
    }

    pub fn landmarks(&self) -> &[Landmark] {
        &self.landmarks
    }

    /// Axis-aligned bounds `([min_x, min_y], [max_x, max_y])` of the landmarks,
    /// or `None` for an empty map.
    pub fn bounds(&self) -> Option<([f64; 2], [f64; 2])> {
        let first = self.landmarks.first()?.position;
        Some(self.landmarks.iter().fold((first, first), |(lo, hi), l| {
            let p = l.position;
            ([lo[0].min(p[0]), lo[1].min(p[1])], [hi[0].max(p[0]), hi[1].max(p[1])])
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lm(id: u32, class: usize, x: f64, y: f64) -> Landmark {
        Landmark { id, class: ClassId(class), position: [x, y], yaw_rad: 0.0 }
    }

    #[test]
    fn rejects_bad_landmarks() {
        let classes = vec!["door".to_string(), "chair".to_string()];
        assert!(SemanticMap::new(classes.clone(), vec![lm(0, 2, 0.0, 0.0)]).is_err());
        assert!(SemanticMap::new(classes.clone(), vec![lm(0, 0, f64::NAN, 0.0)]).is_err());
        assert!(SemanticMap::new(classes.clone(), vec![lm(0, 0, 0.0, 0.0), lm(0, 1, 1.0, 0.0)]).is_err());
        let map = SemanticMap::new(classes, vec![lm(0, 0, -1.0, 2.0), lm(1, 1, 3.0, -4.0)]).unwrap();
        assert_eq!(map.bounds(), Some(([-1.0, -4.0], [3.0, 2.0])));
    }
}
