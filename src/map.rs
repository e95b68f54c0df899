//! The semantic map `Y = {y_1..y_N}` of `docs/model.md`: landmarks with
//! a position (m, map frame), an orientation (rad) and a class. Only position
//! and class enter the observation model (eq. (2)-(3)), and beyond the
//! paper how sure the map is of each landmark (`LandmarkUncertainty`: a
//! position covariance and an existence probability).
//!
//! Beyond the paper, a map may say where the robot can be (the mapped area):
//! declared bounds and/or free-space polygons. The filter draws its global
//! prior there and gives particles outside zero prior weight.
//!
//! This module holds the in-memory types and their validation; reading map
//! files belongs to `io`.

use crate::model::ModelError;
pub use crate::model::{Landmark, LandmarkUncertainty};

/// The uncertainty of a landmark whose map states none (a hand-made or
/// surveyed map; `io::map`'s `UNSTATED`): its position's standard deviation
/// per axis (m) and its existence probability, measured in
/// `docs/inexact-maps.md`.
pub const UNSTATED_POSITION_SD_M: f64 = 0.1;
pub const UNSTATED_EXISTENCE: f64 = 0.98;

/// A validated semantic map: class names and landmarks.
#[derive(Clone, Debug, PartialEq)]
pub struct SemanticMap {
    classes: Vec<String>,
    landmarks: Vec<Landmark>,
    /// Where the robot can be, when the map says so (`[min_x, min_y], [max_x, max_y]`).
    declared_bounds: Option<([f64; 2], [f64; 2])>,
    /// Free space: the robot is inside one of these simple polygons (vertices in order).
    free_space: Vec<Vec<[f64; 2]>>,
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
                return Err(ModelError::InvalidLandmark {
                    index,
                    id: l.id,
                    reason: "non-finite position or yaw".into(),
                });
            }
            if let Some(reason) = l.uncertainty.invalid() {
                return Err(ModelError::InvalidLandmark { index, id: l.id, reason: reason.into() });
            }
            if !ids.insert(l.id) {
                return Err(ModelError::InvalidLandmark { index, id: l.id, reason: "duplicate id".into() });
            }
        }
        Ok(Self { classes, landmarks, declared_bounds: None, free_space: Vec::new() })
    }

    /// Whether every landmark is exact (the paper's map: no position
    /// covariance, certain to exist).
    pub fn is_exact(&self) -> bool {
        self.landmarks.iter().all(|l| l.uncertainty == LandmarkUncertainty::EXACT)
    }

    /// The same map with every landmark's uncertainty set to `u`
    /// ([`LandmarkUncertainty::EXACT`]: the paper's exact map).
    pub fn with_uncertainty(mut self, u: LandmarkUncertainty) -> Self {
        self.landmarks.iter_mut().for_each(|l| l.uncertainty = u);
        self
    }

    /// The same classes, bounds and free space with other landmarks (validated as by [`Self::new`]).
    pub fn with_landmarks(&self, landmarks: Vec<Landmark>) -> Result<Self, ModelError> {
        let map = Self::new(self.classes.clone(), landmarks)?;
        Ok(Self { declared_bounds: self.declared_bounds, free_space: self.free_space.clone(), ..map })
    }

    /// Declares where the robot can be (global initialisation draws inside).
    pub fn with_bounds(mut self, min: [f64; 2], max: [f64; 2]) -> Result<Self, ModelError> {
        let ok = min.iter().chain(&max).all(|v| v.is_finite()) && max[0] > min[0] && max[1] > min[1];
        if !ok {
            return Err(ModelError::InvalidParameter {
                name: "bounds",
                value: f64::NAN,
                expected: "finite min < max in x and y",
            });
        }
        self.declared_bounds = Some((min, max));
        Ok(self)
    }

    /// The declared bounds, if any.
    pub fn declared_bounds(&self) -> Option<([f64; 2], [f64; 2])> {
        self.declared_bounds
    }

    /// Declares the free space: simple polygons (at least 3 finite
    /// vertices, non-zero area) the robot is always inside one of.
    pub fn with_free_space(mut self, polygons: Vec<Vec<[f64; 2]>>) -> Result<Self, ModelError> {
        for (index, poly) in polygons.iter().enumerate() {
            let reason = if poly.len() < 3 {
                Some(format!("has {} vertices, expected at least 3", poly.len()))
            } else if !poly.iter().flatten().all(|v| v.is_finite()) {
                Some("has a non-finite vertex".to_string())
            } else if polygon_area(poly) <= 1e-9 {
                Some("has zero area".to_string())
            } else {
                None
            };
            if let Some(reason) = reason {
                return Err(ModelError::InvalidFreeSpace { index, reason });
            }
        }
        self.free_space = polygons;
        Ok(self)
    }

    /// The declared free-space polygons (empty when none).
    pub fn free_space(&self) -> &[Vec<[f64; 2]>] {
        &self.free_space
    }

    /// Whether the map declares where the robot can be (bounds or free space).
    pub fn declares_area(&self) -> bool {
        self.declared_bounds.is_some() || !self.free_space.is_empty()
    }

    /// Whether `p` is in the mapped area: inside the declared bounds (if
    /// any) and inside one of the free-space polygons (if any). A map that
    /// declares neither contains every point.
    pub fn in_mapped_area(&self, p: [f64; 2]) -> bool {
        if let Some((lo, hi)) = self.declared_bounds
            && !(p[0] >= lo[0] && p[0] <= hi[0] && p[1] >= lo[1] && p[1] <= hi[1])
        {
            return false;
        }
        self.free_space.is_empty() || self.free_space.iter().any(|poly| polygon_contains(poly, p))
    }

    pub fn classes(&self) -> &[String] {
        &self.classes
    }

    pub fn landmarks(&self) -> &[Landmark] {
        &self.landmarks
    }

    /// The box the robot can be in: the declared bounds, else the free
    /// space's box, else the landmarks' box ([`Self::landmark_bounds`]).
    pub fn robot_bounds(&self) -> Option<([f64; 2], [f64; 2])> {
        self.declared_bounds
            .or_else(|| bounding_box(self.free_space.iter().flatten().copied()))
            .or_else(|| self.landmark_bounds())
    }

    /// Axis-aligned bounds `([min_x, min_y], [max_x, max_y])` of the
    /// landmarks, or `None` for an empty map.
    pub fn landmark_bounds(&self) -> Option<([f64; 2], [f64; 2])> {
        bounding_box(self.landmarks.iter().map(|l| l.position))
    }
}

fn bounding_box(mut points: impl Iterator<Item = [f64; 2]>) -> Option<([f64; 2], [f64; 2])> {
    let first = points.next()?;
    Some(
        points.fold((first, first), |(lo, hi), p| {
            ([lo[0].min(p[0]), lo[1].min(p[1])], [hi[0].max(p[0]), hi[1].max(p[1])])
        }),
    )
}

/// Area of a simple polygon (shoelace formula), m^2.
pub fn polygon_area(poly: &[[f64; 2]]) -> f64 {
    let n = poly.len();
    0.5 * (0..n)
        .map(|k| {
            let (a, b) = (poly[k], poly[(k + 1) % n]);
            a[0] * b[1] - b[0] * a[1]
        })
        .sum::<f64>()
        .abs()
}

/// Whether `p` is inside the simple polygon `poly` (even-odd rule; points
/// on an edge may fall either side).
pub fn polygon_contains(poly: &[[f64; 2]], p: [f64; 2]) -> bool {
    let mut inside = false;
    let mut j = poly.len() - 1;
    for i in 0..poly.len() {
        let (a, b) = (poly[i], poly[j]);
        if (a[1] > p[1]) != (b[1] > p[1]) && p[0] < (b[0] - a[0]) * (p[1] - a[1]) / (b[1] - a[1]) + a[0] {
            inside = !inside;
        }
        j = i;
    }
    inside
}

/// Cells per query radius in [`LandmarkGrid`].
const GRID_SUBDIVISIONS: usize = 4;

/// A uniform grid over the landmarks for "which landmarks are within `r`
/// of this point" queries: cells of side `r / 4`, and for each cell the
/// block of cells up to 4 away whose nearest point is within `r` of it (77
/// cells, 4.8 r^2, against 9 r^2 for the 3 x 3 block of cells of side `r`:
/// about half the candidates to test). Each cell's block is gathered and
/// sorted once, when the grid is built, so a query is a slice: candidates
/// come back in increasing landmark order.
#[derive(Clone, Debug)]
pub struct LandmarkGrid {
    /// The landmarks' lower corner.
    origin: [f64; 2],
    cell: f64,
    /// How many cells the block reaches (the ring's width).
    reach: usize,
    /// The landmarks' cells plus a ring of empty cells around them (as wide
    /// as the block's reach), so a point up to `r` outside still sees the
    /// border landmarks.
    cols: usize,
    rows: usize,
    /// The block of cell `c` (row-major, ring included) is
    /// `items[starts[c]..starts[c + 1]]`.
    starts: Vec<u32>,
    items: Vec<u32>,
}

impl LandmarkGrid {
    /// Grid for queries of `radius` metres (the detection range).
    pub fn new(map: &SemanticMap, radius: f64) -> Self {
        let (lo, hi) = map.landmark_bounds().unwrap_or(([0.0, 0.0], [0.0, 0.0]));
        // Cells of r / 4 up to about 1000 a side (77 offsets each to gather);
        // larger maps get larger cells and a shorter reach, and from
        // 1000 r on the 3 x 3 block of cells of side max(r, extent / 4000),
        // so building never costs more than that block did.
        let extent = (hi[0] - lo[0]).max(hi[1] - lo[1]);
        let radius = radius.max(1e-3);
        let coarsest = radius.max(extent / 4000.0);
        let cell = (radius / GRID_SUBDIVISIONS as f64).max(extent / 1000.0).min(coarsest);
        let reach = ((radius / cell).ceil() as usize).max(1);
        let inner_cols = ((hi[0] - lo[0]) / cell).floor() as usize + 1;
        let inner_rows = ((hi[1] - lo[1]) / cell).floor() as usize + 1;
        let (cols, rows) = (inner_cols + 2 * reach, inner_rows + 2 * reach);
        let cell_of = |p: [f64; 2]| {
            let c = (((p[0] - lo[0]) / cell) as usize).min(inner_cols - 1) + reach;
            let r = (((p[1] - lo[1]) / cell) as usize).min(inner_rows - 1) + reach;
            r * cols + c
        };
        // The cell offsets whose cells come within `radius` of the centre
        // cell (the nearest points of two cells `d` apart are `d - 1` cells
        // apart in each axis); a hair of slack keeps it a superset.
        let offsets: Vec<(isize, isize)> = (-(reach as isize)..=reach as isize)
            .flat_map(|dr| (-(reach as isize)..=reach as isize).map(move |dc| (dr, dc)))
            .filter(|&(dr, dc)| {
                let gap = |d: isize| (d.unsigned_abs().saturating_sub(1)) as f64 * cell;
                gap(dr).hypot(gap(dc)) <= radius * (1.0 + 1e-9)
            })
            .collect();
        // Landmarks by cell (a counting sort: `members[first[c]..first[c + 1]]`).
        let mut first = vec![0u32; cols * rows + 1];
        for l in map.landmarks() {
            first[cell_of(l.position) + 1] += 1;
        }
        for k in 1..first.len() {
            first[k] += first[k - 1];
        }
        let mut fill = first.clone();
        let mut members = vec![0u32; map.landmarks().len()];
        for (k, l) in map.landmarks().iter().enumerate() {
            let c = cell_of(l.position);
            members[fill[c] as usize] = k as u32;
            fill[c] += 1;
        }
        let mut starts = Vec::with_capacity(cols * rows + 1);
        let mut items = Vec::new();
        let mut block = Vec::new();
        starts.push(0);
        for r in 0..rows {
            for c in 0..cols {
                block.clear();
                for &(dr, dc) in &offsets {
                    let (nr, nc) = (r as isize + dr, c as isize + dc);
                    if nr >= 0 && nc >= 0 && (nr as usize) < rows && (nc as usize) < cols {
                        let n = nr as usize * cols + nc as usize;
                        block.extend_from_slice(&members[first[n] as usize..first[n + 1] as usize]);
                    }
                }
                block.sort_unstable();
                items.extend_from_slice(&block);
                starts.push(items.len() as u32);
            }
        }
        Self { origin: lo, cell, reach, cols, rows, starts, items }
    }

    /// Indices of all landmarks within `radius` of `p` (and possibly some
    /// farther ones), sorted.
    pub fn candidates(&self, p: [f64; 2]) -> &[u32] {
        // The landmarks' cell, shifted by the ring.
        let fc = crate::math::floor((p[0] - self.origin[0]) / self.cell) + self.reach as f64;
        let fr = crate::math::floor((p[1] - self.origin[1]) / self.cell) + self.reach as f64;
        // Also false for NaN.
        if !(fc >= 0.0 && fr >= 0.0 && fc < self.cols as f64 && fr < self.rows as f64) {
            return &[];
        }
        let cell = fr as usize * self.cols + fc as usize;
        &self.items[self.starts[cell] as usize..self.starts[cell + 1] as usize]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::ClassId;

    fn lm(id: u32, class: usize, x: f64, y: f64) -> Landmark {
        Landmark { id, class: ClassId(class), position: [x, y], yaw_rad: 0.0, ..Default::default() }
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
    fn free_space_restricts_the_mapped_area() {
        let classes = vec!["door".to_string()];
        let map = SemanticMap::new(classes, vec![lm(0, 0, 1.0, 1.0)]).unwrap();
        assert!(map.in_mapped_area([1e6, -1e6]), "no declaration: everywhere");
        // An L-shaped free space: two corridors.
        let l_shape = vec![
            vec![[0.0, 0.0], [10.0, 0.0], [10.0, 2.0], [0.0, 2.0]],
            vec![[0.0, 0.0], [2.0, 0.0], [2.0, 8.0], [0.0, 8.0]],
        ];
        let m = map.clone().with_free_space(l_shape).unwrap();
        assert!(m.in_mapped_area([5.0, 1.0]) && m.in_mapped_area([1.0, 7.0]));
        assert!(!m.in_mapped_area([5.0, 5.0]) && !m.in_mapped_area([-0.1, 1.0]));
        assert_eq!(m.robot_bounds(), Some(([0.0, 0.0], [10.0, 8.0])));
        let both = m.clone().with_bounds([0.0, 0.0], [4.0, 8.0]).unwrap();
        assert!(!both.in_mapped_area([5.0, 1.0]) && both.in_mapped_area([3.0, 1.0]));
        // A concave polygon (a U) and the shoelace area.
        let u = vec![[0.0, 0.0], [3.0, 0.0], [3.0, 3.0], [2.0, 3.0], [2.0, 1.0], [1.0, 1.0], [1.0, 3.0], [0.0, 3.0]];
        assert!((polygon_area(&u) - 7.0).abs() < 1e-12);
        assert!(
            polygon_contains(&u, [0.5, 2.5]) && !polygon_contains(&u, [1.5, 2.0]) && polygon_contains(&u, [1.5, 0.5])
        );
        for (bad, what) in [
            (vec![[0.0, 0.0], [1.0, 1.0]], "2 vertices"),
            (vec![[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]], "zero area"),
            (vec![[0.0, 0.0], [f64::NAN, 1.0], [2.0, 0.0]], "non-finite"),
        ] {
            let e = map.clone().with_free_space(vec![u.clone(), bad]).unwrap_err().to_string();
            assert!(e.contains("polygon #1") && e.contains(what), "{e}");
        }
    }

    #[test]
    fn grid_returns_every_landmark_within_the_radius() {
        let classes = vec!["door".to_string()];
        let landmarks: Vec<Landmark> = (0..400)
            .map(|k| lm(k, 0, ((k * 37) % 101) as f64 * 0.5 - 10.0, ((k * 53) % 97) as f64 * 0.4 - 7.0))
            .collect();
        let map = SemanticMap::new(classes, landmarks).unwrap();
        let grid = LandmarkGrid::new(&map, 6.0);
        let mut wide: Vec<Landmark> = map.landmarks().to_vec();
        wide.push(lm(1000, 0, 1e5, 3.0)); // a 100 km map: cells grow beyond the radius
        let wide = SemanticMap::new(map.classes().to_vec(), wide).unwrap();
        let wide_grid = LandmarkGrid::new(&wide, 6.0);
        let out = wide_grid.candidates([1e5 - 2.0, 1.0]);
        assert!(out.contains(&400), "{out:?}");
        // A 3 km map: cells between r / 4 and r (here 3 m, a reach of 2).
        let spread: Vec<Landmark> =
            (0..400).map(|k| lm(k, 0, ((k * 37) % 101) as f64 * 30.0, ((k * 53) % 97) as f64 * 0.4)).collect();
        let spread = SemanticMap::new(map.classes().to_vec(), spread).unwrap();
        let spread_grid = LandmarkGrid::new(&spread, 6.0);
        assert!(
            spread_grid.cell > 1.5 && spread_grid.cell < 6.0 && spread_grid.reach == 2,
            "{} {}",
            spread_grid.cell,
            spread_grid.reach
        );
        for q in (0..200).map(|i| [i as f64 * 15.37 - 10.0, (i % 9) as f64 * 5.1 - 8.0]) {
            let out = spread_grid.candidates(q);
            for (k, l) in spread.landmarks().iter().enumerate() {
                if (l.position[0] - q[0]).hypot(l.position[1] - q[1]) <= 6.0 {
                    assert!(out.binary_search(&(k as u32)).is_ok(), "landmark {k} missing at {q:?}");
                }
            }
        }
        assert!(grid.candidates([f64::NAN, 0.0]).is_empty() && grid.candidates([1e9, 0.0]).is_empty());
        // In the ring: 3 m beyond the westmost and the eastmost landmarks.
        let west = map
            .landmarks()
            .iter()
            .map(|l| l.position)
            .fold([f64::INFINITY, 0.0], |a, p| if p[0] < a[0] { p } else { a });
        let east = map
            .landmarks()
            .iter()
            .map(|l| l.position)
            .fold([f64::NEG_INFINITY, 0.0], |a, p| if p[0] > a[0] { p } else { a });
        for q in [
            [0.0, 0.0],
            [-12.0, -9.0],
            [west[0] - 3.0, west[1]],
            [east[0] + 3.0, east[1]],
            [40.0, 30.0],
            [15.0, -2.0],
            [3.3, 20.1],
        ] {
            let out = grid.candidates(q);
            assert!(out.windows(2).all(|w| w[0] < w[1]), "sorted, no repeats");
            for (k, l) in map.landmarks().iter().enumerate() {
                let d = (l.position[0] - q[0]).hypot(l.position[1] - q[1]);
                if d <= 6.0 {
                    assert!(out.binary_search(&(k as u32)).is_ok(), "landmark {k} at {d} m from {q:?} missing");
                }
            }
        }
    }
}
