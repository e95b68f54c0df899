//! The mapped-area prior (beyond the paper): where the robot can be. The
//! paper's global initialisation is uniform over a box. A map may declare
//! bounds and free-space polygons (`map::SemanticMap::in_mapped_area`); with
//! the prior on, the initial cloud and every uniform draw come from that
//! area only, and particles outside it get zero weight, so a cloud cannot
//! walk out of the map where every detection reads as clutter.
//!
//! The uniform density over the area, `u(x) = 1 / (|A| 2 pi)`, is the
//! "robot could be anywhere" prior of the recovery proposals
//! (`filter::proposal`); `|A|` is measured once on a 512 x 512 grid of the
//! area's box (polygons may overlap).

use rand::Rng;

use crate::geometry::Pose2;
use crate::map::SemanticMap;

/// The region global draws come from, and the prior that zeroes particles outside it.
#[derive(Clone, Debug)]
pub struct MappedArea {
    lo: [f64; 2],
    hi: [f64; 2],
    /// The map, when its declared area is enforced (else only the box is used).
    enforced: Option<SemanticMap>,
    area_m2: f64,
}

/// Grid side for measuring the area of the free space.
const AREA_GRID: usize = 512;
/// Rejection-sampling attempts for one uniform draw before falling back to the box.
const MAX_TRIES: usize = 100_000;

impl MappedArea {
    /// The area of `map` inside the box `lo..hi`; `enforce` applies the map's
    /// declared bounds and free space (else the whole box is the area).
    pub fn new(map: &SemanticMap, lo: [f64; 2], hi: [f64; 2], enforce: bool) -> Result<Self, super::FilterError> {
        let box_area = (hi[0] - lo[0]).max(0.0) * (hi[1] - lo[1]).max(0.0);
        let enforced = (enforce && map.declares_area()).then(|| map.clone());
        let area_m2 = match &enforced {
            None => box_area,
            Some(m) => {
                let (dx, dy) = ((hi[0] - lo[0]) / AREA_GRID as f64, (hi[1] - lo[1]) / AREA_GRID as f64);
                let inside = (0..AREA_GRID * AREA_GRID)
                    .filter(|k| {
                        m.in_mapped_area([
                            lo[0] + (k % AREA_GRID) as f64 * dx + 0.5 * dx,
                            lo[1] + (k / AREA_GRID) as f64 * dy + 0.5 * dy,
                        ])
                    })
                    .count();
                if inside == 0 {
                    return Err(super::FilterError::InvalidParams(
                        "the map's declared bounds and free space do not overlap: the robot would be nowhere".into(),
                    ));
                }
                box_area * inside as f64 / (AREA_GRID * AREA_GRID) as f64
            }
        };
        Ok(Self { lo, hi, enforced, area_m2 })
    }

    /// Whether a particle at `p` has non-zero prior weight.
    #[inline]
    pub fn contains(&self, p: [f64; 2]) -> bool {
        self.enforced.as_ref().is_none_or(|m| m.in_mapped_area(p))
    }

    /// `ln u(x)` at `p`: [`Self::log_uniform_density`] inside the box and
    /// the area, `-inf` outside (where the global prior has no mass).
    pub fn log_uniform_at(&self, p: [f64; 2]) -> f64 {
        let in_box = p[0] >= self.lo[0] && p[0] <= self.hi[0] && p[1] >= self.lo[1] && p[1] <= self.hi[1];
        if in_box && self.contains(p) { self.log_uniform_density() } else { f64::NEG_INFINITY }
    }

    /// The area's size, m^2 (the box's when nothing is enforced).
    pub fn area_m2(&self) -> f64 {
        self.area_m2
    }

    /// `ln u(x)` of the uniform pose density over the area, `-ln(|A| 2 pi)`.
    pub fn log_uniform_density(&self) -> f64 {
        -(self.area_m2.max(f64::MIN_POSITIVE) * std::f64::consts::TAU).ln()
    }

    /// A pose uniform over the area with uniform heading (rejection sampling in the box).
    pub fn draw(&self, rng: &mut impl Rng) -> Pose2 {
        let ([x0, y0], [x1, y1]) = (self.lo, self.hi);
        let mut p = [x0, y0];
        for _ in 0..MAX_TRIES {
            p = [
                if x1 > x0 { rng.random_range(x0..x1) } else { x0 },
                if y1 > y0 { rng.random_range(y0..y1) } else { y0 },
            ];
            if self.contains(p) {
                break;
            }
        }
        Pose2::new(p[0], p[1], rng.random_range(-std::f64::consts::PI..std::f64::consts::PI))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::Landmark;
    use crate::model::ClassId;
    use rand::SeedableRng;

    #[test]
    fn draws_stay_inside_and_the_area_is_measured() {
        let map = SemanticMap::new(
            vec!["door".into()],
            vec![Landmark { id: 0, class: ClassId(0), position: [5.0, 5.0], yaw_rad: 0.0, ..Default::default() }],
        )
        .unwrap()
        // Two overlapping corridors: an L of 10 x 2 and 2 x 10 sharing a 2 x 2 corner (area 36).
        .with_free_space(vec![
            vec![[0.0, 0.0], [10.0, 0.0], [10.0, 2.0], [0.0, 2.0]],
            vec![[0.0, 0.0], [2.0, 0.0], [2.0, 10.0], [0.0, 10.0]],
        ])
        .unwrap();
        let (lo, hi) = map.robot_bounds().unwrap();
        let a = MappedArea::new(&map, lo, hi, true).unwrap();
        assert!((a.area_m2() - 36.0).abs() < 0.5, "{}", a.area_m2());
        assert!((a.log_uniform_density() + (36.0 * std::f64::consts::TAU).ln()).abs() < 0.02);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let draws: Vec<Pose2> = (0..4000).map(|_| a.draw(&mut rng)).collect();
        assert!(draws.iter().all(|p| map.in_mapped_area([p.x, p.y])));
        // Uniform over the area: the corner square holds 4 / 36 of the draws.
        let corner = draws.iter().filter(|p| p.x < 2.0 && p.y < 2.0).count() as f64 / 4000.0;
        assert!((corner - 4.0 / 36.0).abs() < 0.02, "{corner}");
        let off = MappedArea::new(&map, lo, hi, false).unwrap();
        assert!((off.area_m2() - 100.0).abs() < 1e-9 && off.contains([9.0, 9.0]));
        let nowhere = map.clone().with_bounds([20.0, 20.0], [30.0, 30.0]).unwrap();
        assert!(MappedArea::new(&nowhere, [20.0, 20.0], [30.0, 30.0], true).is_err());
    }
}
