//! Births ("Births" in the module doc of `mapping`): the birth score of one
//! more landmark, eq. (8) with a single object, `sum_f ln(1 - p_d + p_d
//! sum_j P(z_j clutter) p_z(z_j | y) / (lambda kappa))` over the frames that
//! see it, evaluated on a grid of cells over the area the camera saw, per
//! class; the grid's local maxima, the candidates `build_map` gives
//! birth to; and the same score of one landmark alone, with the others
//! fixed, over a window around it, where EM's local optima jump to
//! (`relocate`).

use rayon::prelude::*;

use super::em::{FrameE, Problem, observations};
use super::{Candidate, Current, MappingError, area, as_landmarks, distance};
use crate::geometry::{outside_cone, wrap_angle_block};
use crate::likelihood::Scratch;
use crate::map::Landmark;
use crate::math;
use crate::math::LANES;
use crate::model::{ClassId, SensorModel};

/// The birth grid's cells (times classes) at most (8 bytes each, twice).
pub(super) const MAX_GRID_CELLS: f64 = 5e7;

impl Problem<'_> {
    /// The birth score of a landmark of each class at each cell of `grid`
    /// (index `(t * rows + r) * cols + c`), detections counted with their
    /// clutter probabilities in `e`. Rows in parallel; each cell sums its
    /// frames in order, so the result does not depend on the thread count.
    pub(super) fn birth_scores(&self, e: &[Option<FrameE>], grid: &Grid) -> Vec<f64> {
        let k = self.model.classes().len();
        let range = self.model.params().detection.max_range_m;
        let cut = Cut::of(self.model);
        // Per frame: (bearing, weight per class) of each detection that clutter may explain.
        let weighted: Vec<Vec<(f64, Vec<f64>)>> = e
            .iter()
            .enumerate()
            .map(|(f, fe)| {
                let Some(fe) = fe else { return Vec::new() };
                let p = &self.prepared[f];
                let scale = 1.0 / p.clutter_intensity().max(1e-300);
                (0..p.len())
                    .filter(|&j| fe.clutter[j] > 1e-4)
                    .map(|j| {
                        (
                            p.detections()[j].bearing_rad,
                            (0..k).map(|t| fe.clutter[j] * p.class_score(j, ClassId(t)) * scale).collect(),
                        )
                    })
                    .collect()
            })
            .collect();
        let rows: Vec<Vec<f64>> = (0..grid.rows)
            .into_par_iter()
            .map(|r| {
                let mut row = vec![0.0; k * grid.cols];
                let y = grid.origin[1] + (r as f64 + 0.5) * grid.cell;
                let mut sums = vec![[0.0; LANES]; k];
                math::vectorised(
                    #[inline(always)]
                    || {
                        for (f, fe) in e.iter().enumerate() {
                            if fe.is_none() {
                                continue;
                            }
                            let c = self.cameras[f];
                            let dy = y - c[1];
                            if dy.abs() > range {
                                continue;
                            }
                            let half = (range * range - dy * dy).sqrt();
                            let (mut x0, mut x1) = (c[0] - half, c[0] + half);
                            if let Some(w) = &self.wedges[f] {
                                (x0, x1) = w.clip(c, dy, x0, x1);
                            }
                            // One cell more on each side: the field-of-view test is the cells' to decide.
                            let lo = (((x0 - grid.origin[0]) / grid.cell).floor() - 1.0).max(0.0) as usize;
                            let hi =
                                ((((x1 - grid.origin[0]) / grid.cell).ceil() + 1.0).max(0.0) as usize).min(grid.cols);
                            let mut col = lo;
                            while col < hi {
                                let width = (hi - col).min(LANES);
                                self.add_frame_to_cells(
                                    f,
                                    &weighted[f],
                                    grid,
                                    dy,
                                    [col, width],
                                    &cut,
                                    &mut sums,
                                    &mut row,
                                );
                                col += width;
                            }
                        }
                    },
                );
                row
            })
            .collect();
        let mut out = vec![0.0; k * grid.rows * grid.cols];
        for (r, row) in rows.iter().enumerate() {
            for t in 0..k {
                let at = (t * grid.rows + r) * grid.cols;
                out[at..at + grid.cols].copy_from_slice(&row[t * grid.cols..(t + 1) * grid.cols]);
            }
        }
        out
    }
}

/// The camera's field of view widened by [`Wedge::MARGIN_RAD`], as two half
/// planes through the camera: a cheap rejection of the cells of a row that
/// no view test can pass, so that a row skips the blocks of cells behind or
/// beside the camera (most of a frame's range circle) without their atan2.
pub(super) struct Wedge {
    /// The outward normals of the two boundary rays (a point `q` is outside
    /// when `n . (q - camera) > 0` for either).
    normals: [[f64; 2]; 2],
}

impl Wedge {
    /// Widening over the half field of view (rad): far above the bearing's
    /// rounding, so the cells the exact test keeps are always in the wedge.
    pub(super) const MARGIN_RAD: f64 = 1e-3;

    /// The wedge of a camera heading `heading`, for a half field of view
    /// `alpha`; none where the widened view is not convex (`alpha` near or
    /// above 90 degrees), which is then not clipped.
    pub(super) fn of(heading: f64, alpha: f64) -> Option<Self> {
        let a = alpha + Self::MARGIN_RAD;
        if !(a < 0.5 * std::f64::consts::PI - Self::MARGIN_RAD) {
            return None;
        }
        let (s1, c1) = (heading + a).sin_cos();
        let (s2, c2) = (heading - a).sin_cos();
        Some(Self { normals: [[-s1, c1], [s2, -c2]] })
    }

    /// The part of `[x0, x1]` on the row `dy` from `camera` inside the
    /// wedge (empty when `x0 > x1`: then no cell at all).
    pub(super) fn clip(&self, camera: [f64; 2], dy: f64, mut x0: f64, mut x1: f64) -> (f64, f64) {
        for [nx, ny] in self.normals {
            // Inside this half plane: nx (x - camera_x) + ny dy <= 0.
            let rest = ny * dy;
            if nx > 0.0 {
                x1 = x1.min(camera[0] - rest / nx);
            } else if nx < 0.0 {
                x0 = x0.max(camera[0] - rest / nx);
            } else if rest > 0.0 {
                return (f64::INFINITY, f64::NEG_INFINITY);
            }
        }
        (x0, x1)
    }
}

/// Bearing factors of eq. (3) at or below this count as none in the birth score.
pub(super) const BEARING_FACTOR_CUT: f64 = 1e-12;

/// The tests [`Problem::birth_scores`] puts a cell and a detection to.
struct Cut {
    /// The detection range, squared.
    range2: f64,
    /// Half the field of view.
    alpha: f64,
    /// The cone test's cosine (`SensorModel::outside_cos`).
    outside_cos: f64,
    /// Bearing factors at or below it count as none.
    cut: f64,
    /// A bearing error whose factor is surely at or below `cut`.
    e_cut: f64,
}

impl Cut {
    /// The exact tests (range, field of view, [`BEARING_FACTOR_CUT`]) and
    /// cheap rejections with a margin over them, which leave the exact
    /// tests to decide every cell and detection they do not reject (so the
    /// scores are the same bits): the cone test, and the bearing error
    /// whose factor is surely below the cut (a block of cells skips a
    /// detection's factors when none of its cells is that close).
    fn of(model: &SensorModel) -> Self {
        let range = model.params().detection.max_range_m;
        Self {
            range2: range * range,
            alpha: model.half_fov_rad(),
            outside_cos: model.outside_cos(),
            cut: BEARING_FACTOR_CUT,
            e_cut: model.bearing_error_beyond(BEARING_FACTOR_CUT),
        }
    }
}

impl Problem<'_> {
    /// Frame `f`'s term of the birth score at `width` (at most `LANES`)
    /// cells of one row from column `col`, all of them in one vectorised
    /// pass (eq. (3)'s bearing and eq. (2)'s `p_d`, then each detection's
    /// bearing factor), added to `row` (index `t * cols + col`) in the same
    /// order and with the same bits as one cell at a time: a cell the
    /// tests reject, or a detection too far off in bearing, adds nothing
    /// and takes no logarithm. `sums` is work space, one block per class.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn add_frame_to_cells(
        &self,
        f: usize,
        weighted: &[(f64, Vec<f64>)],
        grid: &Grid,
        dy: f64,
        [col, width]: [usize; 2],
        cut: &Cut,
        sums: &mut [[f64; LANES]],
        row: &mut [f64],
    ) {
        let (c, axis, heading) = (self.cameras[f], self.axes[f], self.headings[f]);
        let (mut off_axis, mut pd, mut ok) = ([0.0; LANES], [0.0; LANES], [false; LANES]);
        for i in 0..LANES {
            let dx = grid.origin[0] + ((col + i) as f64 + 0.5) * grid.cell - c[0];
            let r2 = dx * dx + dy * dy;
            off_axis[i] = math::atan2(dy, dx) - heading;
            pd[i] = self.model.detection_probability_at(r2.sqrt());
            ok[i] = (i < width) & !(r2 > cut.range2) & !outside_cone(axis, cut.outside_cos, dx, dy, r2);
        }
        let beta = wrap_angle_block(&off_axis);
        for i in 0..LANES {
            ok[i] &= !(beta[i].abs() > cut.alpha);
        }
        if !ok.contains(&true) {
            return;
        }
        sums.iter_mut().for_each(|s| *s = [0.0; LANES]);
        let mut seen = [false; LANES];
        for (b, w) in weighted {
            let mut g = wrap_angle_block(&std::array::from_fn(|i| b - beta[i]));
            let mut hit = [false; LANES];
            for i in 0..LANES {
                hit[i] = ok[i] & !(g[i].abs() > cut.e_cut);
            }
            if !hit.contains(&true) {
                continue;
            }
            for i in 0..LANES {
                g[i] = self.model.bearing_factor(g[i]);
                hit[i] &= g[i] > cut.cut;
                seen[i] |= hit[i];
            }
            for (s, w) in sums.iter_mut().zip(w) {
                for i in 0..LANES {
                    s[i] += if hit[i] { w * g[i] } else { 0.0 };
                }
            }
        }
        let cols = grid.cols;
        for i in (0..width).filter(|&i| ok[i]) {
            if seen[i] {
                for (t, s) in sums.iter().enumerate() {
                    row[t * cols + col + i] += (pd[i] * (s[i] - 1.0)).ln_1p();
                }
            } else {
                // Every sum is 0: one value for all classes.
                let none = (pd[i] * (0.0 - 1.0)).ln_1p();
                (0..sums.len()).for_each(|t| row[t * cols + col + i] += none);
            }
        }
    }
}

/// The birth grid: cells of side `cell` from `origin`.
#[derive(Clone, Copy, Debug)]
pub(super) struct Grid {
    pub(super) origin: [f64; 2],
    pub(super) cell: f64,
    pub(super) cols: usize,
    pub(super) rows: usize,
}

impl Grid {
    pub(super) fn centre(&self, r: usize, c: usize) -> [f64; 2] {
        [self.origin[0] + (c as f64 + 0.5) * self.cell, self.origin[1] + (r as f64 + 0.5) * self.cell]
    }
}

/// Cells over the area the camera saw: its positions padded by the range.
pub(super) fn birth_grid(problem: &Problem, cell: f64) -> Grid {
    let range = problem.model.params().detection.max_range_m;
    let (lo, hi) = area::bounds_of(problem.cameras.iter().copied(), range);
    let cols = (((hi[0] - lo[0]) / cell).ceil() as usize).max(1);
    let rows = (((hi[1] - lo[1]) / cell).ceil() as usize).max(1);
    Grid { origin: lo, cell, cols, rows }
}

/// Local maxima of the birth score (strictly above their 8 neighbours,
/// ties to the lower index) above `floor`, best first.
pub(super) fn local_maxima(scores: &[f64], grid: &Grid, classes: usize, floor: f64) -> Vec<Candidate> {
    let mut out = Vec::new();
    for t in 0..classes {
        let at = |r: usize, c: usize| scores[(t * grid.rows + r) * grid.cols + c];
        for r in 0..grid.rows {
            for c in 0..grid.cols {
                let v = at(r, c);
                if !(v > floor) {
                    continue;
                }
                let mut peak = true;
                'n: for dr in -1i64..=1 {
                    for dc in -1i64..=1 {
                        let (nr, nc) = (r as i64 + dr, c as i64 + dc);
                        if (dr, dc) == (0, 0) || nr < 0 || nc < 0 || nr >= grid.rows as i64 || nc >= grid.cols as i64 {
                            continue;
                        }
                        let u = at(nr as usize, nc as usize);
                        let earlier = (nr, nc) < (r as i64, c as i64);
                        if u > v || (u == v && earlier) {
                            peak = false;
                            break 'n;
                        }
                    }
                }
                if peak {
                    out.push(Candidate { class: ClassId(t), position: grid.centre(r, c), score_nats: v, born: false });
                }
            }
        }
    }
    out.sort_by(|a, b| {
        b.score_nats
            .total_cmp(&a.score_nats)
            .then(a.position[0].total_cmp(&b.position[0]))
            .then(a.position[1].total_cmp(&b.position[1]))
    });
    out
}

/// Half the side of the window a landmark may jump within (m), and its cells (m).
const RELOCATE_RADIUS_M: f64 = 2.0;
const RELOCATE_CELL_M: f64 = 0.1;

/// Escapes EM's local optima one landmark at a time: with the others
/// fixed, the birth score of a landmark alone over a window around it
/// (their clutter probabilities without it) points to where it explains
/// most; it jumps there (and takes that class) when, after a Newton
/// refinement, the frames' log-likelihood is higher. A landmark between two
/// objects, explaining part of each, moves onto one of them; the other is
/// born next round. Returns the jumps made.
pub(super) fn relocate(problem: &Problem, current: &mut [Current]) -> Result<usize, MappingError> {
    let range = problem.model.params().detection.max_range_m;
    let cells = (2.0 * RELOCATE_RADIUS_M / RELOCATE_CELL_M).round() as usize;
    let k = problem.model.classes().len();
    let mut scratch = Scratch::default();
    let mut jumps = 0;
    for i in 0..current.len() {
        let p = current[i].position;
        let near: Vec<bool> = problem.cameras.iter().map(|c| distance(*c, p) <= range + RELOCATE_RADIUS_M).collect();
        let frames: Vec<usize> = (0..near.len()).filter(|&f| near[f]).collect();
        if frames.is_empty() {
            continue;
        }
        let landmarks = as_landmarks(current);
        let all: Vec<u32> = (0..current.len() as u32).collect();
        let others: Vec<Landmark> =
            landmarks.iter().enumerate().filter(|(k, _)| *k != i).map(|(_, l)| l.clone()).collect();
        let e = problem.e_step_on(&others, Some(&near))?;
        let grid = Grid {
            origin: [p[0] - RELOCATE_RADIUS_M, p[1] - RELOCATE_RADIUS_M],
            cell: RELOCATE_CELL_M,
            cols: cells,
            rows: cells,
        };
        let scores = problem.birth_scores(&e, &grid);
        // A prior landmark keeps its class.
        let classes = if current[i].prior.is_some() { current[i].class.0..current[i].class.0 + 1 } else { 0..k };
        let best = (classes.start * cells * cells..classes.end * cells * cells)
            .max_by(|&a, &b| scores[a].total_cmp(&scores[b]).then(b.cmp(&a)))
            .expect("a window has cells");
        let (t, cell) = (best / (cells * cells), best % (cells * cells));
        let q = grid.centre(cell / cells, cell % cells);
        if distance(p, q) < 0.3 {
            continue;
        }
        // Refine at the new place, then compare.
        let mut trial = landmarks.clone();
        trial[i].position = q;
        trial[i].class = ClassId(t);
        let et = problem.e_step_on(&trial, Some(&near))?;
        let (obs, views) = observations(&et, current.len(), &problem.prepared);
        if obs[i].is_empty() {
            continue;
        }
        let (refined, covariance) = problem.refine(q, &obs[i], &views[i], 0.5);
        trial[i].position = refined;
        let now = problem.log_likelihood_of(&landmarks, &all, &frames, &mut scratch)?;
        let then = problem.log_likelihood_of(&trial, &all, &frames, &mut scratch)?;
        if then > now + 1e-6 {
            current[i].position = refined;
            current[i].class = ClassId(t);
            current[i].covariance = covariance;
            jumps += 1;
        }
    }
    Ok(jumps)
}
