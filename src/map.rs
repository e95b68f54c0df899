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
    /// Where the robot can be, when the map says so (`[min_x, min_y], [max_x, max_y]`).
    declared_bounds: Option<([f64; 2], [f64; 2])>,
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
        Ok(Self { classes, landmarks, declared_bounds: None })
    }

    /// Declares where the robot can be (global initialisation draws inside).
    pub fn with_bounds(mut self, min: [f64; 2], max: [f64; 2]) -> Result<Self, ModelError> {
        let ok = min.iter().chain(&max).all(|v| v.is_finite()) && max[0] > min[0] && max[1] > min[1];
        if !ok {
            return Err(ModelError::InvalidParameter { name: "bounds", value: f64::NAN, expected: "finite min < max in x and y" });
        }
        self.declared_bounds = Some((min, max));
        Ok(self)
    }

    /// The declared bounds, if any.
    pub fn declared_bounds(&self) -> Option<([f64; 2], [f64; 2])> {
        self.declared_bounds
    }

    pub fn classes(&self) -> &[String] {
        &self.classes
    }

    pub fn landmarks(&self) -> &[Landmark] {
        &self.landmarks
    }

    /// Where the robot can be: the declared bounds, else the landmarks' box
    /// ([`Self::landmark_bounds`]).
    pub fn robot_bounds(&self) -> Option<([f64; 2], [f64; 2])> {
        self.declared_bounds.or_else(|| self.landmark_bounds())
    }

    /// Axis-aligned bounds `([min_x, min_y], [max_x, max_y])` of the
    /// landmarks, or `None` for an empty map.
    pub fn landmark_bounds(&self) -> Option<([f64; 2], [f64; 2])> {
        let first = self.landmarks.first()?.position;
        Some(self.landmarks.iter().fold((first, first), |(lo, hi), l| {
            let p = l.position;
            ([lo[0].min(p[0]), lo[1].min(p[1])], [hi[0].max(p[0]), hi[1].max(p[1])])
        }))
    }
}

/// A uniform grid over the landmarks for "which landmarks are within `r`
/// of this point" queries (cells of side `r`, the 3 x 3 block around the
/// query cell). Candidates come back in increasing landmark order.
#[derive(Clone, Debug)]
pub struct LandmarkGrid {
    origin: [f64; 2],
    cell: f64,
    cols: usize,
    rows: usize,
    /// Landmark indices per cell, row-major; `starts[c]..starts[c + 1]` in `items`.
    starts: Vec<u32>,
    items: Vec<u32>,
}

impl LandmarkGrid {
    /// Grid with cells of `radius` metres (the detection range).
    pub fn new(map: &SemanticMap, radius: f64) -> Self {
        let (lo, hi) = map.landmark_bounds().unwrap_or(([0.0, 0.0], [0.0, 0.0]));
        // At most 4096 cells a side: larger maps get larger cells (never
        // smaller than the radius, so the 3 x 3 block still covers it).
        let extent = (hi[0] - lo[0]).max(hi[1] - lo[1]);
        let cell = radius.max(1e-3).max(extent / 4000.0);
        let cols = ((hi[0] - lo[0]) / cell).floor() as usize + 1;
        let rows = ((hi[1] - lo[1]) / cell).floor() as usize + 1;
        let cell_of = |p: [f64; 2]| {
            let c = (((p[0] - lo[0]) / cell) as usize).min(cols - 1);
            let r = (((p[1] - lo[1]) / cell) as usize).min(rows - 1);
            r * cols + c
        };
        let mut counts = vec![0u32; cols * rows + 1];
        for l in map.landmarks() {
            counts[cell_of(l.position) + 1] += 1;
        }
        for k in 1..counts.len() {
            counts[k] += counts[k - 1];
        }
        let mut fill = counts.clone();
        let mut items = vec![0u32; map.landmarks().len()];
        for (k, l) in map.landmarks().iter().enumerate() {
            let c = cell_of(l.position);
            items[fill[c] as usize] = k as u32;
            fill[c] += 1;
        }
        Self { origin: lo, cell, cols, rows, starts: counts, items }
    }

    /// Indices of all landmarks within `radius` of `p` (and possibly some
    /// farther ones), sorted, written into `out`.
    pub fn candidates(&self, p: [f64; 2], out: &mut Vec<u32>) {
        out.clear();
        let fc = ((p[0] - self.origin[0]) / self.cell).floor();
        let fr = ((p[1] - self.origin[1]) / self.cell).floor();
        if !(fc.is_finite() && fr.is_finite()) {
            return;
        }
        for r in (fr as i64 - 1)..=(fr as i64 + 1) {
            if r < 0 || r >= self.rows as i64 {
                continue;
            }
            for c in (fc as i64 - 1)..=(fc as i64 + 1) {
                if c < 0 || c >= self.cols as i64 {
                    continue;
                }
                let cell = r as usize * self.cols + c as usize;
                out.extend_from_slice(&self.items[self.starts[cell] as usize..self.starts[cell + 1] as usize]);
            }
        }
        out.sort_unstable();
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
        assert_eq!(map.landmark_bounds(), Some(([-1.0, -4.0], [3.0, 2.0])));
        assert_eq!(map.robot_bounds(), map.landmark_bounds());
        let declared = map.clone().with_bounds([0.0, 0.0], [1.0, 1.0]).unwrap();
        assert_eq!(declared.robot_bounds(), Some(([0.0, 0.0], [1.0, 1.0])));
        assert_eq!(declared.landmark_bounds(), map.landmark_bounds());
    }

    #[test]
    fn grid_returns_every_landmark_within_the_radius() {
        let classes = vec!["door".to_string()];
        let landmarks: Vec<Landmark> =
            (0..400).map(|k| lm(k, 0, ((k * 37) % 101) as f64 * 0.5 - 10.0, ((k * 53) % 97) as f64 * 0.4 - 7.0)).collect();
        let map = SemanticMap::new(classes, landmarks).unwrap();
        let grid = LandmarkGrid::new(&map, 6.0);
        let mut out = Vec::new();
        let mut wide: Vec<Landmark> = map.landmarks().to_vec();
        wide.push(lm(1000, 0, 1e5, 3.0)); // a 100 km map: cells grow beyond the radius
        let wide = SemanticMap::new(map.classes().to_vec(), wide).unwrap();
        let wide_grid = LandmarkGrid::new(&wide, 6.0);
        wide_grid.candidates([1e5 - 2.0, 1.0], &mut out);
        assert!(out.contains(&400), "{out:?}");
        for q in [[0.0, 0.0], [-12.0, -9.0], [40.0, 30.0], [15.0, -2.0], [3.3, 20.1]] {
            grid.candidates(q, &mut out);
            for (k, l) in map.landmarks().iter().enumerate() {
                let d = (l.position[0] - q[0]).hypot(l.position[1] - q[1]);
                if d <= 6.0 {
                    assert!(out.binary_search(&(k as u32)).is_ok(), "landmark {k} at {d} m from {q:?} missing");
                }
            }
        }
    }
}
