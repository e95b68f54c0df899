//! Point estimates of a weighted particle cloud: the weighted mean with a
//! circular mean heading and the weighted covariance, the effective sample
//! size `1 / sum w^2`, and a robust estimate for multimodal clouds (the mean
//! of the heaviest cluster), so that a bimodal cloud does not report a pose
//! between its modes. Sums run in particle order, and the heaviest cluster is
//! the maximum of (weight, then smallest cell key): the results do not depend
//! on the thread count.

use nalgebra::Matrix3;
use rayon::prelude::*;
use rustc_hash::FxHashMap;

use crate::geometry::{Pose2, wrap_angle, wrap_angle_block};
use crate::math::{self, LANES, floor};

/// Which point estimate a filter reports (named `cluster` / `mean`: `crate::choice`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum PointEstimate {
    /// The mean of the heaviest cluster (semloc's default: a multimodal
    /// cloud does not report a pose between its modes).
    #[default]
    Cluster,
    /// The weighted mean of all particles (the paper's).
    Mean,
}

impl Estimate {
    /// This estimate reporting `choice` as its pose.
    pub fn reporting(self, choice: PointEstimate) -> Self {
        Self {
            pose: match choice {
                PointEstimate::Cluster => self.robust,
                PointEstimate::Mean => self.mean,
            },
            ..self
        }
    }
}

/// Cluster cells: position cell side (m) and heading sectors.
const CLUSTER_CELL_M: f64 = 1.0;
const HEADING_SECTORS: f64 = 8.0;
const SECTORS: usize = HEADING_SECTORS as usize;

/// What the filter believes after an update.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Estimate {
    /// Weighted mean position and circular mean heading.
    pub mean: Pose2,
    /// Weighted covariance of (x, y, theta), theta differences wrapped about the mean.
    pub covariance: Matrix3<f64>,
    /// Mean of the heaviest cluster (cells of 1 m x 1 m x 45 deg, with their neighbours).
    pub robust: Pose2,
    /// The point estimate the filter reports: `robust` or `mean`, as its
    /// `FilterParams::estimate` chooses (`robust` from [`estimate`]).
    pub pose: Pose2,
    /// Total weight of that cluster, in [0, 1].
    pub cluster_weight: f64,
    /// Effective sample size `1 / sum w_k^2`.
    pub ess: f64,
}

/// Weighted mean pose and covariance of `poses` under normalised weights `w`.
pub fn weighted_mean(poses: &[Pose2], w: &[f64]) -> (Pose2, Matrix3<f64>) {
    weighted_mean_with(poses, &headings(poses), w)
}

/// `(cos theta, sin theta)` of each pose, in parallel (element-wise, so
/// the same with any thread count).
fn headings(poses: &[Pose2]) -> Vec<(f64, f64)> {
    poses.par_iter().map(heading_trig).collect()
}

/// `(cos theta, sin theta)` of a pose's heading.
fn heading_trig(p: &Pose2) -> (f64, f64) {
    let (sin, cos) = crate::math::sin_cos(p.theta);
    (cos, sin)
}

/// [`weighted_mean`] with the headings' cosines and sines given.
fn weighted_mean_with(poses: &[Pose2], trig: &[(f64, f64)], w: &[f64]) -> (Pose2, Matrix3<f64>) {
    let Some((mean, total)) = mean_with(poses, trig, w) else {
        return (Pose2::default(), Matrix3::zeros());
    };
    let mut cov = Matrix3::zeros();
    for (p, &wk) in poses.iter().zip(w) {
        let d = nalgebra::Vector3::new(p.x - mean.x, p.y - mean.y, wrap_angle(p.theta - mean.theta));
        cov += wk * d * d.transpose();
    }
    (mean, cov / total)
}

/// The weighted mean pose alone and the total weight; `None` without weight.
fn mean_with(poses: &[Pose2], trig: &[(f64, f64)], w: &[f64]) -> Option<(Pose2, f64)> {
    let (mut sx, mut sy, mut sc, mut ss, mut total) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for ((p, (cos, sin)), &wk) in poses.iter().zip(trig).zip(w) {
        sx += wk * p.x;
        sy += wk * p.y;
        sc += wk * cos;
        ss += wk * sin;
        total += wk;
    }
    (total > 0.0).then(|| (Pose2::new(sx / total, sy / total, crate::math::atan2(ss, sc)), total))
}

type Cell = (i64, i64, i64);

fn cell_of(p: &Pose2) -> Cell {
    cell_at(p.x, p.y, wrap_angle(p.theta))
}

/// The cell of a pose at `(x, y)` with heading `wrapped` (in `[-pi, pi)`).
#[inline(always)]
fn cell_at(x: f64, y: f64, wrapped: f64) -> Cell {
    let sector = floor((wrapped + std::f64::consts::PI) / (2.0 * std::f64::consts::PI) * HEADING_SECTORS) as i64;
    (floor(x / CLUSTER_CELL_M) as i64, floor(y / CLUSTER_CELL_M) as i64, sector.rem_euclid(HEADING_SECTORS as i64))
}

/// Each pose's [`cell_of`] and [`heading_trig`], a block of [`LANES`] at
/// a time (vectorised: `math::vectorised`), the same bits; split between
/// threads from [`PARALLEL_MIN`] poses.
fn cells_and_headings(poses: &[Pose2]) -> Vec<(Cell, (f64, f64))> {
    const CHUNK: usize = 64 * LANES;
    let mut out = vec![((0, 0, 0), (0.0, 0.0)); poses.len()];
    out.par_chunks_mut(CHUNK).zip(poses.par_chunks(CHUNK)).with_min_len(PARALLEL_MIN.div_ceil(CHUNK)).for_each(
        |(out, poses)| {
            math::vectorised(
                #[inline(always)]
                || {
                    let (blocks, rest) = poses.as_chunks::<LANES>();
                    for (b, o) in blocks.iter().zip(out.chunks_exact_mut(LANES)) {
                        let theta = b.map(|p| p.theta);
                        let (mut sin, mut cos) = ([0.0; LANES], [0.0; LANES]);
                        math::sin_cos_block(&theta, &mut sin, &mut cos);
                        let wrapped = wrap_angle_block(&theta);
                        for i in 0..LANES {
                            o[i] = (cell_at(b[i].x, b[i].y, wrapped[i]), (cos[i], sin[i]));
                        }
                    }
                    for (p, o) in rest.iter().zip(&mut out[blocks.len() * LANES..]) {
                        *o = (cell_of(p), heading_trig(p));
                    }
                },
            )
        },
    );
    out
}

fn neighbours((cx, cy, cs): Cell) -> impl Iterator<Item = Cell> {
    let sectors = HEADING_SECTORS as i64;
    (-1..=1).flat_map(move |dx| {
        (-1..=1).flat_map(move |dy| (-1..=1).map(move |ds| (cx + dx, cy + dy, (cs + ds).rem_euclid(sectors))))
    })
}

/// Whether cell `c` is one of [`neighbours`]`(key)`.
fn is_neighbour(key: Cell, c: Cell) -> bool {
    let sectors = HEADING_SECTORS as i64;
    let ds = (c.2 - key.2).rem_euclid(sectors);
    c.0.abs_diff(key.0) <= 1 && c.1.abs_diff(key.1) <= 1 && (ds <= 1 || ds == sectors - 1)
}

/// Fewest items a parallel pass here gives one thread.
const PARALLEL_MIN: usize = 4096;

/// Where each occupied cell is in [`Cloud`]'s list: a table over the cells'
/// bounding box when that is small against the cloud (at most four slots a
/// pose, or 65,536: a cloud over a building), else a hash map with a fixed
/// hasher (SipHash was a large part of a step). The same answers either way.
enum CellIndex {
    Table { lo: (i64, i64), cols: usize, rows: usize, slots: Vec<u32> },
    Hashed(FxHashMap<Cell, u32>),
}

impl CellIndex {
    /// Empty, for the cells `keys` of `n` poses.
    fn over(keys: impl Iterator<Item = Cell>, n: usize) -> Self {
        let (mut lo, mut hi) = ((i64::MAX, i64::MAX), (i64::MIN, i64::MIN));
        for (x, y, _) in keys {
            (lo, hi) = ((lo.0.min(x), lo.1.min(y)), (hi.0.max(x), hi.1.max(y)));
        }
        let span = |a: i64, b: i64| usize::try_from(i128::from(b) - i128::from(a) + 1).ok();
        let limit = (4 * n).max(1 << 16);
        match (span(lo.0, hi.0), span(lo.1, hi.1)) {
            (Some(cols), Some(rows))
                if cols.checked_mul(rows).and_then(|a| a.checked_mul(SECTORS)).is_some_and(|v| v <= limit) =>
            {
                Self::Table { lo, cols, rows, slots: vec![u32::MAX; cols * rows * SECTORS] }
            }
            _ => Self::Hashed(FxHashMap::default()),
        }
    }

    /// The table slot of `c`; `None` outside the bounding box.
    fn slot(lo: (i64, i64), cols: usize, rows: usize, (x, y, s): Cell) -> Option<usize> {
        let (cx, cy) = (usize::try_from(x.checked_sub(lo.0)?).ok()?, usize::try_from(y.checked_sub(lo.1)?).ok()?);
        (cx < cols && cy < rows).then(|| (cy * cols + cx) * SECTORS + s as usize)
    }

    fn get(&self, c: Cell) -> Option<u32> {
        match self {
            Self::Table { lo, cols, rows, slots } => {
                Self::slot(*lo, *cols, *rows, c).map(|k| slots[k]).filter(|&i| i != u32::MAX)
            }
            Self::Hashed(map) => map.get(&c).copied(),
        }
    }

    /// The index of `c`, from `new` when `c` has none yet.
    fn get_or_insert(&mut self, c: Cell, new: impl FnOnce() -> u32) -> u32 {
        match self {
            Self::Table { lo, cols, rows, slots } => {
                let k = Self::slot(*lo, *cols, *rows, c).expect("the table covers every pose's cell");
                if slots[k] == u32::MAX {
                    slots[k] = new();
                }
                slots[k]
            }
            Self::Hashed(map) => *map.entry(c).or_insert_with(new),
        }
    }
}

/// The effective sample size `1 / sum w_k^2` of normalised weights.
pub(super) fn effective_sample_size(weights: &[f64]) -> f64 {
    1.0 / weights.iter().map(|x| x * x).sum::<f64>()
}

/// What the estimates of one set of poses share whatever the weights: the
/// headings' cosines and sines, the cluster cells the poses occupy and
/// each occupied cell's occupied neighbours, computed once (in parallel
/// where the order cannot matter) for several weightings (the filter's
/// belief, and the belief without this frame's resets).
pub struct Cloud<'a> {
    poses: &'a [Pose2],
    index: CloudIndex,
}

/// What a [`Cloud`] holds of its poses' values (not the poses), so that it
/// can be built while the poses are lent elsewhere (the filter builds it
/// beside the likelihoods) and joined to them after ([`CloudIndex::of`]).
pub(crate) struct CloudIndex {
    trig: Vec<(f64, f64)>,
    /// The occupied cells, in order of first occupant.
    cells: Vec<Cell>,
    /// Index into `cells` of each pose's cell.
    cell_of_pose: Vec<u32>,
    /// For each occupied cell, its 27 [`neighbours`] (in that order) as
    /// indices into `cells`, `u32::MAX` where unoccupied.
    neighbourhood: Vec<[u32; 27]>,
}

impl<'a> Cloud<'a> {
    pub fn new(poses: &'a [Pose2]) -> Self {
        CloudIndex::new(poses).of(poses)
    }
}

impl CloudIndex {
    /// The index of `poses`.
    pub(crate) fn new(poses: &[Pose2]) -> Self {
        // Each pose's cell and heading; split for threads only when long
        // (a few thousand poses cost less than waking a thread).
        let keyed = cells_and_headings(poses);
        let mut index = CellIndex::over(keyed.iter().map(|(c, _)| *c), poses.len());
        let mut cells = Vec::new();
        // Neighbours in particle order (resampled copies) mostly share a cell.
        let mut last: Option<(Cell, u32)> = None;
        let cell_of_pose = keyed
            .iter()
            .map(|&(c, _)| match last {
                Some((key, i)) if key == c => i,
                _ => {
                    let i = index.get_or_insert(c, || {
                        cells.push(c);
                        (cells.len() - 1) as u32
                    });
                    last = Some((c, i));
                    i
                }
            })
            .collect();
        let trig = keyed.iter().map(|(_, t)| *t).collect();
        let neighbourhood = cells
            .par_iter()
            .with_min_len(PARALLEL_MIN)
            .map(|&key| {
                let mut out = [u32::MAX; 27];
                for (slot, n) in out.iter_mut().zip(neighbours(key)) {
                    *slot = index.get(n).unwrap_or(u32::MAX);
                }
                out
            })
            .collect();
        Self { trig, cells, cell_of_pose, neighbourhood }
    }

    /// The cloud of `poses`, which must be the poses this index was built
    /// from (the same values in the same order).
    pub(crate) fn of(self, poses: &[Pose2]) -> Cloud<'_> {
        debug_assert_eq!(poses.len(), self.cell_of_pose.len(), "an index of other poses");
        Cloud { poses, index: self }
    }
}

impl Cloud<'_> {
    /// All estimates under normalised weights `w` (one per pose).
    pub fn estimate(&self, w: &[f64]) -> Estimate {
        let Self { poses, index } = self;
        let (mean, covariance) = weighted_mean_with(poses, &index.trig, w);
        let ess = effective_sample_size(w);
        // Summed in particle order per cell.
        let mut mass = vec![0.0; index.cells.len()];
        for (&c, &wk) in index.cell_of_pose.iter().zip(w) {
            mass[c as usize] += wk;
        }
        // Heaviest 3 x 3 x 3 neighbourhood; ties broken by the cell key, so the
        // result does not depend on the order of the cells or on threads.
        let best = index
            .neighbourhood
            .par_iter()
            .zip(index.cells.par_iter())
            .with_min_len(PARALLEL_MIN)
            .map(|(near, &key)| {
                (key, near.iter().map(|&n| if n == u32::MAX { 0.0 } else { mass[n as usize] }).sum::<f64>())
            })
            .reduce_with(|a, b| match b.1.total_cmp(&a.1) {
                std::cmp::Ordering::Greater => b,
                std::cmp::Ordering::Equal if b.0 < a.0 => b,
                _ => a,
            });
        let (robust, cluster_weight) = match best {
            None => (mean, 0.0),
            Some((key, _)) => {
                let cw: Vec<f64> = index
                    .cell_of_pose
                    .iter()
                    .zip(w)
                    .map(|(&c, &wk)| if is_neighbour(key, index.cells[c as usize]) { wk } else { 0.0 })
                    .collect();
                // The cluster's mean; its covariance is not reported.
                let m = mean_with(poses, &index.trig, &cw).map_or(Pose2::default(), |(m, _)| m);
                (m, cw.iter().sum())
            }
        };
        Estimate { mean, covariance, robust, pose: robust, cluster_weight, ess }
    }
}

/// All estimates for a cloud with normalised weights `w`.
pub fn estimate(poses: &[Pose2], w: &[f64]) -> Estimate {
    Cloud::new(poses).estimate(w)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_heading_is_circular_and_covariance_wraps() {
        let poses = [Pose2::new(0.0, 0.0, 3.1), Pose2::new(2.0, 0.0, -3.1)];
        let (m, c) = weighted_mean(&poses, &[0.5, 0.5]);
        assert!((m.x - 1.0).abs() < 1e-12);
        assert!((m.theta.abs() - std::f64::consts::PI).abs() < 1e-9, "{}", m.theta);
        assert!(c[(2, 2)] < 0.01, "heading variance must use wrapped differences: {}", c[(2, 2)]);
        assert!((c[(0, 0)] - 1.0).abs() < 1e-12);
    }

    #[test]
    fn the_cell_table_and_the_hash_map_give_the_same_estimates() {
        // Two clusters and scattered poses over 60 m x 30 m: the table. The
        // same cloud with one more pose 1e6 m away (weight 0): the hash map.
        let mut poses: Vec<Pose2> = (0..3000)
            .map(|k| {
                let a = k as f64 * 0.618;
                let (cx, cy) = if k % 3 == 0 { (10.0, 5.0) } else { (42.0, 21.0) };
                Pose2::new(cx + 1.5 * a.sin(), cy + 1.5 * (1.7 * a).cos(), wrap_angle(3.0 * a))
            })
            .collect();
        poses.extend(
            (0..200).map(|k| Pose2::new((k * 7 % 60) as f64 + 0.3, (k * 11 % 30) as f64 + 0.6, 0.1 * k as f64 - 3.0)),
        );
        let w: Vec<f64> = (0..poses.len()).map(|k| 1.0 + (k % 5) as f64).collect();
        let total: f64 = w.iter().sum();
        let w: Vec<f64> = w.iter().map(|x| x / total).collect();
        let table = Cloud::new(&poses);
        assert!(matches!(CellIndex::over(table.index.cells.iter().copied(), poses.len()), CellIndex::Table { .. }));
        let mut far = poses.clone();
        far.push(Pose2::new(1e6, -1e6, 0.0));
        let mut w_far = w.clone();
        w_far.push(0.0);
        let hashed = Cloud::new(&far);
        assert!(matches!(CellIndex::over(hashed.index.cells.iter().copied(), far.len()), CellIndex::Hashed(_)));
        assert_eq!(hashed.index.cells[..table.index.cells.len()], table.index.cells[..]);
        assert_eq!(hashed.index.neighbourhood[..table.index.cells.len()], table.index.neighbourhood[..]);
        assert_eq!(hashed.index.cell_of_pose[..poses.len()], table.index.cell_of_pose[..]);
        let (a, b) = (table.estimate(&w), hashed.estimate(&w_far));
        assert_eq!((a.mean, a.robust, a.covariance), (b.mean, b.robust, b.covariance));
        assert_eq!(a.cluster_weight.to_bits(), b.cluster_weight.to_bits());
    }

    #[test]
    fn cells_and_headings_in_blocks_are_the_one_at_a_time_bits() {
        let odd = [4.0 * std::f64::consts::PI, -4.0 * std::f64::consts::PI, 1e6, -1e7, f64::NAN, -0.0, 0.0, 3.2];
        for len in [0, 7, 8, 513, 5000] {
            let poses: Vec<Pose2> = (0..len)
                .map(|k| {
                    let theta = if k % 5 == 0 { odd[(k / 5) % odd.len()] } else { (k as f64 * 0.77).sin() * 3.1 };
                    Pose2 { x: (k as f64 * 0.618).fract() * 40.0 - 20.0, y: (k as f64 * 0.414).fract() * 9.0, theta }
                })
                .collect();
            let blocks = cells_and_headings(&poses);
            for (p, (cell, (cos, sin))) in poses.iter().zip(&blocks) {
                let (c, (ec, es)) = (cell_of(p), heading_trig(p));
                let same = |a: f64, b: f64| a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan());
                assert!(*cell == c && same(*cos, ec) && same(*sin, es), "{p:?}: {cell:?} {cos} {sin}");
            }
        }
    }

    #[test]
    fn is_neighbour_is_membership_of_the_neighbourhood() {
        for key in [(0, 0, 0), (3, -2, 7), (-5, 4, 3)] {
            let members: Vec<Cell> = neighbours(key).collect();
            for dx in -3..=3 {
                for dy in -3..=3 {
                    for s in 0..8 {
                        let c = (key.0 + dx, key.1 + dy, s);
                        assert_eq!(is_neighbour(key, c), members.contains(&c), "{key:?} {c:?}");
                    }
                }
            }
        }
    }

    #[test]
    fn a_cloud_estimates_as_the_plain_function_and_the_same_with_any_thread_count() {
        let poses: Vec<Pose2> = (0..3000)
            .map(|k| {
                Pose2::new(
                    (k as f64 * 0.618).fract() * 20.0,
                    (k as f64 * 0.414).fract() * 9.0,
                    (k as f64 * 0.7).sin() * 3.1,
                )
            })
            .collect();
        let raw: Vec<f64> = (0..3000).map(|k| 1.0 + (k % 7) as f64).collect();
        let total: f64 = raw.iter().sum();
        let w: Vec<f64> = raw.iter().map(|x| x / total).collect();
        let run = |threads| {
            rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap().install(|| estimate(&poses, &w))
        };
        let (one, two) = (run(1), run(2));
        assert_eq!(format!("{one:?}"), format!("{two:?}"));
        // The mean and covariance written out directly.
        let sum = |f: &dyn Fn(&Pose2) -> f64| poses.iter().zip(&w).map(|(p, wk)| wk * f(p)).sum::<f64>();
        let (mx, my) = (sum(&|p| p.x), sum(&|p| p.y));
        let mt = sum(&|p| p.theta.sin()).atan2(sum(&|p| p.theta.cos()));
        let cxy = sum(&|p| (p.x - mx) * (p.y - my));
        let ctt = sum(&|p| wrap_angle(p.theta - mt).powi(2));
        assert!(
            (one.mean.x - mx).abs() < 1e-12 && (one.mean.y - my).abs() < 1e-12 && (one.mean.theta - mt).abs() < 1e-12,
            "{:?}",
            one.mean
        );
        assert!((one.covariance[(0, 1)] - cxy).abs() < 1e-9 && (one.covariance[(2, 2)] - ctt).abs() < 1e-9);
        assert!(one.cluster_weight > 0.0 && one.cluster_weight < 1.0);
        // A cloud long enough to be split between threads, over more cells
        // than a pass gives one thread (every pass splits).
        let many: Vec<Pose2> = (0..20_000)
            .map(|k| Pose2::new((k % 97) as f64 * 0.9, (k % 89) as f64 * 0.7, (k as f64 * 0.37).sin() * 3.1))
            .collect();
        let w_many = vec![1.0 / 20_000.0; 20_000];
        let run = |threads| {
            rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap().install(|| estimate(&many, &w_many))
        };
        assert_eq!(format!("{:?}", run(1)), format!("{:?}", run(2)));
    }

    #[test]
    fn the_heaviest_neighbourhood_is_the_brute_force_one() {
        // Three overlapping blobs of different weight, one of them across
        // the heading wrap, and a few zero weights.
        let mut poses = Vec::new();
        for k in 0..600 {
            let t = k as f64;
            let (cx, cy, ch) = match k % 3 {
                0 => (2.0, 2.0, 3.1),
                1 => (8.0, 1.0, 0.2),
                _ => (5.0, 7.0, -1.5),
            };
            poses.push(Pose2::new(
                cx + (t * 0.37).sin() * 1.4,
                cy + (t * 0.91).cos() * 1.4,
                wrap_angle(ch + (t * 0.53).sin() * 0.9),
            ));
        }
        let raw: Vec<f64> = (0..600).map(|k| if k % 17 == 0 { 0.0 } else { [1.0, 1.6, 1.3][k % 3] }).collect();
        let total: f64 = raw.iter().sum();
        let w: Vec<f64> = raw.iter().map(|x| x / total).collect();
        let e = estimate(&poses, &w);
        // Brute force: every particle's cell as a centre, its neighbourhood's weight summed over all particles.
        let cells: Vec<Cell> = poses.iter().map(cell_of).collect();
        let score =
            |key: Cell| cells.iter().zip(&w).filter(|(c, _)| is_neighbour(key, **c)).map(|(_, wk)| wk).sum::<f64>();
        let scores: Vec<(Cell, f64)> = cells.iter().map(|&c| (c, score(c))).collect();
        let weight = scores.iter().map(|s| s.1).fold(0.0, f64::max);
        assert!((e.cluster_weight - weight).abs() < 1e-12, "{} vs {weight}", e.cluster_weight);
        // The robust estimate is the mean of one of the heaviest
        // neighbourhoods (ties within rounding may go either way).
        let robust_of = |key: Cell| {
            let cw: Vec<f64> =
                cells.iter().zip(&w).map(|(c, wk)| if is_neighbour(key, *c) { *wk } else { 0.0 }).collect();
            weighted_mean(&poses, &cw).0
        };
        let close = |a: Pose2, b: Pose2| {
            (a.x - b.x).abs() < 1e-9 && (a.y - b.y).abs() < 1e-9 && wrap_angle(a.theta - b.theta).abs() < 1e-9
        };
        assert!(
            scores.iter().filter(|s| s.1 > weight - 1e-12).any(|s| close(e.robust, robust_of(s.0))),
            "{:?}",
            e.robust
        );
        assert!(
            (e.robust.x - 8.0).abs() < 1.5 && (e.robust.y - 1.0).abs() < 1.5,
            "in the heaviest blob, at (8, 1): {:?}",
            e.robust
        );
    }

    #[test]
    fn bimodal_cloud_estimate_is_a_mode_not_the_midpoint() {
        // Two equal-looking modes 10 m apart; the left one slightly heavier.
        let mut poses = Vec::new();
        let mut w = Vec::new();
        for k in 0..200 {
            let jitter = (k as f64 * 0.37).sin() * 0.2;
            poses.push(Pose2::new(0.0 + jitter, 5.0 - jitter, 0.1));
            w.push(0.0026);
            poses.push(Pose2::new(10.0 - jitter, 5.0 + jitter, 0.1));
            w.push(0.0024);
        }
        let e = estimate(&poses, &w);
        assert!((e.mean.x - 5.0).abs() < 0.5, "the plain mean is between the modes");
        assert!(e.robust.x.abs() < 0.5 && (e.robust.y - 5.0).abs() < 0.5, "robust estimate {:?}", e.robust);
        assert!((e.cluster_weight - 0.52).abs() < 1e-9);
        assert!((e.ess - 1.0 / (200.0 * (0.0026f64.powi(2) + 0.0024f64.powi(2)))).abs() < 1e-6);
    }
}
