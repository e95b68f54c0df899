//! Planar geometry shared by every module: the robot pose `x = (px, py, theta)`
//! of `docs/model.md` ("State, map, detections"), angle wrapping and the
//! signed bearing `beta(x, y)` used by the field-of-view test and eq. (3).
//!
//! Angles are radians throughout; `wrap_angle` maps to `[-pi, pi)`. Also the
//! outline of a covariance ellipse, for the viewer and the plots.

use std::f64::consts::{PI, TAU};

use crate::math;
use crate::math::LANES;

/// A robot pose in the map frame: position in metres, heading in radians
/// (counter-clockwise from the map's x axis). `world_from_robot` in Rerun terms.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Pose2 {
    pub x: f64,
    pub y: f64,
    pub theta: f64,
}

impl Pose2 {
    pub const fn new(x: f64, y: f64, theta: f64) -> Self {
        Self { x, y, theta }
    }

    /// True when every component is finite.
    pub fn is_finite(&self) -> bool {
        self.x.is_finite() && self.y.is_finite() && self.theta.is_finite()
    }

    /// Distance (m) and signed, wrapped bearing (rad, robot frame, CCW positive)
    /// from this pose to the point `p`: `beta(x, y)` of the model page.
    #[inline]
    pub fn range_bearing_to(&self, p: [f64; 2]) -> (f64, f64) {
        let dx = p[0] - self.x;
        let dy = p[1] - self.y;
        ((dx * dx + dy * dy).sqrt(), wrap_angle(math::atan2(dy, dx) - self.theta))
    }

    /// The world position of the point `offset` given in this pose's frame
    /// (this pose's own position, exactly, for a zero offset).
    #[inline]
    pub fn point_at(&self, offset: [f64; 2]) -> [f64; 2] {
        if offset == [0.0, 0.0] {
            return [self.x, self.y];
        }
        let (sin, cos) = math::sin_cos(self.theta);
        [self.x + cos * offset[0] - sin * offset[1], self.y + sin * offset[0] + cos * offset[1]]
    }

    /// `self ∘ other`: `other` (given in this pose's frame) in the frame this pose lives in.
    pub fn compose(&self, other: &Pose2) -> Pose2 {
        Self::from_isometry(&(self.to_isometry() * other.to_isometry()))
    }

    /// `self⁻¹ ∘ other`: `other` seen from this pose.
    pub fn between(&self, other: &Pose2) -> Pose2 {
        Self::from_isometry(&(self.to_isometry().inverse() * other.to_isometry()))
    }

    /// The pose of a nalgebra isometry (heading wrapped).
    pub fn from_isometry(iso: &nalgebra::Isometry2<f64>) -> Self {
        Self::new(iso.translation.x, iso.translation.y, wrap_angle(iso.rotation.angle()))
    }

    /// The pose as a nalgebra isometry (`world_from_robot`).
    pub fn to_isometry(&self) -> nalgebra::Isometry2<f64> {
        nalgebra::Isometry2::new(nalgebra::Vector2::new(self.x, self.y), self.theta)
    }
}

/// Whether the direction `(dx, dy)` (at squared distance `r2`) is more
/// than an angle `a` away from the unit direction `axis` (`(cos, sin)` of
/// its heading), without an atan2; `outside_cos` is [`cone_cos`]`(a)`.
/// A cheap rejection before exact angle tests: give `a` a margin over them.
#[inline]
pub fn outside_cone(axis: (f64, f64), outside_cos: f64, dx: f64, dy: f64, r2: f64) -> bool {
    axis.0 * dx + axis.1 * dy < r2.sqrt() * outside_cos
}

/// Blocks of [`Near`].
pub const NEAR_BLOCKS: usize = 2;

/// Up to `LANES * NEAR_BLOCKS` items (objects) near a camera that passed a
/// cheap test (in range, near the view: [`outside_cone`]), with their
/// offsets `(dx, dy)` and squared ranges `r2` from the camera in blocks of
/// [`LANES`] for a vectorised pass over them (`math::vectorised`).
pub(crate) struct Near<T> {
    len: usize,
    pub item: [T; LANES * NEAR_BLOCKS],
    pub dx: [[f64; LANES]; NEAR_BLOCKS],
    pub dy: [[f64; LANES]; NEAR_BLOCKS],
    pub r2: [[f64; LANES]; NEAR_BLOCKS],
}

impl<T: Copy> Near<T> {
    /// Empty, `fill` in the unused items.
    pub fn new(fill: T) -> Self {
        let zeros = [[0.0; LANES]; NEAR_BLOCKS];
        Self { len: 0, item: [fill; LANES * NEAR_BLOCKS], dx: zeros, dy: zeros, r2: zeros }
    }

    /// Adds one if `keep` (written either way, past the end when not, so
    /// that nothing branches on `keep`, which is as good as random); true
    /// when full.
    #[inline]
    pub fn push_if(&mut self, keep: bool, item: T, dx: f64, dy: f64, r2: f64) -> bool {
        let (k, b, i) = (self.len, self.len / LANES, self.len % LANES);
        self.item[k] = item;
        (self.dx[b][i], self.dy[b][i], self.r2[b][i]) = (dx, dy, r2);
        self.len += keep as usize;
        self.len == LANES * NEAR_BLOCKS
    }

    /// The count held and the blocks it fills; empties the buffer (the
    /// values stay readable until the next push).
    #[inline]
    pub fn take(&mut self) -> (usize, usize) {
        let n = std::mem::take(&mut self.len);
        (n, n.div_ceil(LANES))
    }
}

/// `cos(a)` for [`outside_cone`]; `-inf` (nothing is outside) when `a >= pi`.
pub fn cone_cos(a: f64) -> f64 {
    if a < PI { a.cos() } else { f64::NEG_INFINITY }
}

/// Wraps an angle (rad) to `[-pi, pi)`.
#[inline]
pub fn wrap_angle(a: f64) -> f64 {
    if (-PI..PI).contains(&a) { a } else { (a + PI).rem_euclid(TAU) - PI }
}

/// [`wrap_angle`] of a block of angles, the same bits, written so that the
/// block vectorises inside `math::vectorised` ([`wrap_angle_near`] for
/// each, then `wrap_angle` one by one for those beyond a turn).
#[inline(always)]
pub fn wrap_angle_block(a: &[f64; LANES]) -> [f64; LANES] {
    let (mut out, mut far) = ([0.0; LANES], [false; LANES]);
    for i in 0..LANES {
        (out[i], far[i]) = wrap_angle_near(a[i]);
    }
    if far.contains(&true) {
        (0..LANES).filter(|&i| far[i]).for_each(|i| out[i] = wrap_angle(a[i]));
    }
    out
}

/// [`wrap_angle`] for angles within one turn of `[-pi, pi)` (`a + pi` in
/// `[-2 pi, 4 pi)`), without its division and branches; the same bits as
/// `wrap_angle` there (`rem_euclid` subtracts or adds one turn, the
/// subtraction exact by Sterbenz's lemma). The flag is true where `a` is
/// farther (or NaN): the value is then not `wrap_angle`'s.
#[inline(always)]
fn wrap_angle_near(a: f64) -> (f64, bool) {
    let x = a + PI;
    let r = if x >= TAU {
        x - TAU
    } else if x < 0.0 {
        x + TAU
    } else {
        x
    };
    let far = !(-TAU..2.0 * TAU).contains(&x);
    (if (-PI..PI).contains(&a) { a } else { r - PI }, far)
}

/// Scale from standard deviations to the 95 % region of a 2-D Gaussian (sqrt of chi^2(2) at 0.95).
pub const ELLIPSE_95_SIGMAS: f64 = 2.447_746_830_680_816;

/// The closed outline (49 points) of the ellipse `sigmas` standard
/// deviations out of a 2-D Gaussian at `centre` with covariance `cov`.
pub fn ellipse_outline(centre: [f64; 2], cov: [[f64; 2]; 2], sigmas: f64) -> Vec<[f64; 2]> {
    let m = nalgebra::Matrix2::new(cov[0][0], cov[0][1], cov[1][0], cov[1][1]);
    let eig = m.symmetric_eigen();
    let (a, b) = (eig.eigenvalues[0].max(0.0).sqrt() * sigmas, eig.eigenvalues[1].max(0.0).sqrt() * sigmas);
    let (u, v) = (eig.eigenvectors.column(0).into_owned(), eig.eigenvectors.column(1).into_owned());
    (0..=48)
        .map(|k| {
            let t = k as f64 / 48.0 * std::f64::consts::TAU;
            let p = u * (a * t.cos()) + v * (b * t.sin());
            [centre[0] + p[0], centre[1] + p[1]]
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn compose_and_between_are_inverse() {
        let a = Pose2::new(1.0, -2.0, 2.5);
        let b = Pose2::new(0.3, 4.0, -3.0);
        let c = a.compose(&a.between(&b));
        assert!((c.x - b.x).abs() < 1e-12 && (c.y - b.y).abs() < 1e-12 && wrap_angle(c.theta - b.theta).abs() < 1e-12);
        // A quarter turn then one metre ahead is one metre along y.
        let d = Pose2::new(0.0, 0.0, std::f64::consts::FRAC_PI_2).compose(&Pose2::new(1.0, 0.0, 0.0));
        assert!(d.x.abs() < 1e-12 && (d.y - 1.0).abs() < 1e-12);
    }

    #[test]
    fn wrap_angle_near_is_wrap_angle_within_a_turn() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let edges = [-3.0 * PI, -TAU, -PI, -0.0, 0.0, PI, TAU, 3.0 * PI];
        let near_edges = edges
            .iter()
            .flat_map(|&e: &f64| [e, e.next_up(), e.next_down(), e.next_up().next_up(), e.next_down().next_down()]);
        let random = (0..200_000).map(|k| {
            let span = if k % 2 == 0 { 3.0 * PI } else { 1e-9 };
            let centre = edges[k % edges.len()];
            centre + rng.random_range(-span..span)
        });
        for a in near_edges.chain(random) {
            let (w, far) = wrap_angle_near(a);
            let x = a + PI;
            assert_eq!(far, !(-TAU..2.0 * TAU).contains(&x), "{a:e}");
            if !far {
                assert_eq!(w.to_bits(), wrap_angle(a).to_bits(), "{a:e}: {w:e} against {:e}", wrap_angle(a));
            }
        }
        assert!(wrap_angle_near(5.0 * PI).1 && wrap_angle_near(f64::NAN).1);
        // A block, with angles beyond a turn among them.
        let a = [0.3, 5.0 * PI, -7.5, f64::NAN, -PI, PI, 1e9, -0.0];
        let w = wrap_angle_block(&a);
        for (x, y) in a.iter().zip(w) {
            assert!(y.to_bits() == wrap_angle(*x).to_bits() || (y.is_nan() && x.is_nan()), "{x}: {y}");
        }
    }

    #[test]
    fn wrap_angle_maps_into_half_open_interval() {
        for k in -5..=5 {
            let base = 0.3;
            let w = wrap_angle(base + f64::from(k) * TAU);
            assert!((w - base).abs() < 1e-12, "k={k}: {w}");
        }
        assert!((wrap_angle(PI) + PI).abs() < 1e-15);
        assert_eq!(wrap_angle(-PI), -PI);
        assert!((wrap_angle(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-12);
    }

    #[test]
    fn bearing_is_signed_and_relative_to_heading() {
        let pose = Pose2::new(1.0, 1.0, PI / 2.0);
        // Straight ahead (north) is bearing 0; west is +90 deg (CCW positive).
        let (r, b) = pose.range_bearing_to([1.0, 3.0]);
        assert!((r - 2.0).abs() < 1e-12 && b.abs() < 1e-12);
        let (_, b) = pose.range_bearing_to([0.0, 1.0]);
        assert!((b - PI / 2.0).abs() < 1e-12);
        let (_, b) = pose.range_bearing_to([2.0, 1.0]);
        assert!((b + PI / 2.0).abs() < 1e-12);
        // Behind wraps across +-pi rather than exceeding it.
        let pose = Pose2::new(0.0, 0.0, 3.0);
        let (_, b) = pose.range_bearing_to([-1.0, -0.2]);
        assert!(b.abs() <= PI);
    }
}
