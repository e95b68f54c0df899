//! Detection-driven proposals (beyond the paper): sensor-resetting
//! localization (Lenser and Veloso 2000) made a proper importance sampler,
//! as in Mixture-MCL's dual proposal (Thrun, Fox, Burgard and Dellaert 2001).
//!
//! Given one frame's detections `Z`, a pose is drawn from
//!
//! `q(x | Z) = sum_(j, i) w_ji q_r(|p - y_i|) N(theta - theta_ji(p); sigma_q)`
//!
//! over pairs of a detection `z_j` and a map object `y_i`, with pair weights
//! `w_ji` proportional to the pose-free part of eq. (3), `p_c(c_j | y_i)
//! p_s(s_j | c_j, y_i)` (normalised over all pairs). The position is drawn
//! around `y_i` with a density proportional to the detection probability of
//! eq. (2), `q_r(r) = exp(-r^2 / sigma_d^2) / (pi sigma_d^2 (1 - exp(-r_max^2
//! / sigma_d^2)))` for `r <= r_max` (uniform direction); the bearing then
//! fixes the heading, `theta_ji(p) = atan2(y_i - p) - camera_yaw - b_j`, with
//! Gaussian spread `sigma_q` (default twice the bearing noise).
//!
//! The filter (`filter::ParticleFilter`) uses `q` for the "robot could be
//! anywhere" part of its prior: with reset mass `epsilon`, the prior is
//! `(1 - epsilon) bel(x) + epsilon u(x)` (`u` uniform over the mapped area)
//! and the `n_q` particles drawn from `q` carry importance weight
//! `epsilon / n_q * u(x) / q(x | Z)` before the likelihood, so the filter
//! stays a consistent estimator of that posterior (tests below check the
//! density integrates to 1 and that the weights are unbiased). `q` has no
//! mass farther than `r_max` from every compatible object, so the filter
//! draws from the defensive mixture `beta u + (1 - beta) q` (Hesterberg 1995).

use rand::Rng;
use rand_distr::StandardNormal;

use crate::geometry::{NEAR_BLOCKS, Near, Pose2, cone_cos, outside_cone, wrap_angle};
use crate::map::{LandmarkGrid, SemanticMap};
use crate::math;
use crate::math::LANES;
use crate::model::{PreparedDetections, SensorModel};

/// Settings of the detection-driven proposal.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DetectionProposal {
    /// Heading spread `sigma_q` as a multiple of the bearing noise `sigma_b`
    /// (default 2: wider than the likelihood, so the proposal's tails cover it).
    pub heading_sigma_scale: f64,
    /// Fraction of the particles drawn from the proposal while searching: a
    /// global start not converged yet, or a cloud uncertain again after
    /// converging (default 0.1).
    pub startup_fraction: f64,
    /// Fraction drawn while the filter reports itself lost (default 0.3).
    pub lost_fraction: f64,
    /// Fraction drawn otherwise (converged, or a local start; default
    /// 0.05): explorers, which re-localise a kidnapped filter before its
    /// check has the evidence to report it lost. Their prior mass stays
    /// `kidnap_prior` whatever their number. fig4 kidnapped at frame 150,
    /// seeds 1-20, re-converged within 60 s: 15 at 0.05, 8 at 0.01.
    pub tracking_fraction: f64,
    /// Smallest prior mass `epsilon` of "the robot is elsewhere" per frame (default 1e-3).
    pub kidnap_prior: f64,
    /// Share `beta` of the draws taken from the uniform prior `u` instead
    /// (defensive importance sampling, Hesterberg 1995; default 0.2): `q`
    /// alone has no mass beyond the detection range of every compatible
    /// object, where the prior still has some, and the evidence estimate
    /// would be biased without it.
    pub defensive_fraction: f64,
    /// Prior mass `epsilon` while lost (default 0.05: 0.02 re-converged
    /// later after a kidnapping, 0.1 tracked worse; tracking accuracy was the
    /// same at 0.001-0.05 on hallway, fig4 and office seeds 1-3).
    pub lost_prior: f64,
}

impl Default for DetectionProposal {
    fn default() -> Self {
        Self {
            heading_sigma_scale: 2.0,
            startup_fraction: 0.1,
            lost_fraction: 0.3,
            tracking_fraction: 0.05,
            defensive_fraction: 0.2,
            kidnap_prior: 1e-3,
            lost_prior: 0.05,
        }
    }
}

impl DetectionProposal {
    pub fn validate(&self) -> Result<(), super::FilterError> {
        // At most 5 sigma_b (20 deg by default): the density keeps only the
        // central term of the wrapped normal, exact while sigma_q << pi.
        let ok = self.heading_sigma_scale.is_finite()
            && self.heading_sigma_scale > 0.0
            && self.heading_sigma_scale <= 5.0
            && [self.startup_fraction, self.lost_fraction, self.tracking_fraction, self.kidnap_prior, self.lost_prior]
                .iter()
                .all(|f| (0.0..=1.0).contains(f))
            && self.defensive_fraction > 0.0
            && self.defensive_fraction <= 1.0;
        if ok {
            Ok(())
        } else {
            Err(super::FilterError::InvalidParams(format!(
                "proposal needs heading_sigma_scale in (0, 5], fractions in [0, 1] and defensive_fraction in (0, 1], got {self:?}"
            )))
        }
    }
}

/// `q(x | Z)` for one frame: its pairs, a sampler and the density.
#[derive(Clone, Debug)]
pub struct ProposalDensity {
    /// Cumulative pair weights (normalised), pairs ordered landmark-major.
    cumulative: Vec<f64>,
    /// `(landmark, detection)` of each pair with non-zero weight.
    pairs: Vec<(u32, u32)>,
    /// Normalised weight of pair (landmark i, detection j) at `i * m + j`.
    weights: Vec<f64>,
    bearings: Vec<f64>,
    m: usize,
    sigma_d_sq: f64,
    max_range: f64,
    /// `1 - exp(-r_max^2 / sigma_d^2)`.
    range_mass: f64,
    camera_yaw: f64,
    /// The camera's position in the robot frame (`DetectionParams::camera_offset`).
    camera_offset: [f64; 2],
    sigma_q: f64,
    /// The radial factor's normalisation, `1 / (pi sigma_d^2 range_mass)`.
    radial_norm: f64,
    /// The heading factor's, `1 / (sigma_q sqrt(2 pi))`.
    heading_norm: f64,
    /// `1 / (2 sigma_q^2)`.
    inv_two_sq: f64,
    /// `cone_cos(max_j |b_j| + HEADING_CUT sigma_q)`: an object farther than
    /// that from the optical axis is farther than `HEADING_CUT sigma_q` from
    /// every detection's bearing (the bearings are within `max_j |b_j|` of
    /// the axis).
    outside_cos: f64,
}

/// `log_density` skips objects whose bearing from the pose is more than this
/// many `sigma_q` from every detection's (tested as: outside the cone of
/// half-angle `max_j |b_j| + HEADING_CUT sigma_q` about the optical axis,
/// which implies it). Each skipped term is below `exp(-32)` = 1.3e-14 of
/// its kernel's peak; the radial factor is at most its peak and the pair
/// weights sum to 1, so `q` is low by less than 1.3e-14 of `radial_norm x
/// heading_norm`.
const HEADING_CUT: f64 = 8.0;

impl ProposalDensity {
    /// The proposal for `detections` on `map`, or `None` when no detection
    /// can be paired with any object (empty set, or classes never confused).
    pub fn new(
        params: &DetectionProposal,
        model: &SensorModel,
        map: &SemanticMap,
        detections: &PreparedDetections,
    ) -> Option<Self> {
        let dets = detections.detections();
        let m = dets.len();
        if m == 0 {
            return None;
        }
        let mut weights = Vec::with_capacity(map.landmarks().len() * m);
        for l in map.landmarks() {
            weights.extend(dets.iter().map(|d| model.class_score_term(d, l.class)));
        }
        let total: f64 = weights.iter().sum();
        if !(total > 0.0 && total.is_finite()) {
            return None;
        }
        weights.iter_mut().for_each(|w| *w /= total);
        let (mut cumulative, mut pairs, mut acc) = (Vec::new(), Vec::new(), 0.0);
        for (k, &w) in weights.iter().enumerate() {
            if w > 0.0 {
                acc += w;
                cumulative.push(acc);
                pairs.push(((k / m) as u32, (k % m) as u32));
            }
        }
        let d = &model.params().detection;
        let sigma_d_sq = d.sigma_d_m * d.sigma_d_m;
        let sigma_q = params.heading_sigma_scale * model.params().observation.sigma_bearing_rad;
        let range_mass = -(-d.max_range_m * d.max_range_m / sigma_d_sq).exp_m1();
        Some(Self {
            cumulative,
            pairs,
            weights,
            bearings: dets.iter().map(|d| d.bearing_rad).collect(),
            m,
            sigma_d_sq,
            max_range: d.max_range_m,
            range_mass,
            camera_yaw: d.camera_yaw_rad,
            camera_offset: d.camera_offset(),
            sigma_q,
            radial_norm: 1.0 / (std::f64::consts::PI * sigma_d_sq * range_mass),
            heading_norm: 1.0 / (sigma_q * std::f64::consts::TAU.sqrt()),
            inv_two_sq: 0.5 / (sigma_q * sigma_q),
            outside_cos: cone_cos(dets.iter().map(|d| d.bearing_rad.abs()).fold(0.0, f64::max) + HEADING_CUT * sigma_q),
        })
    }

    /// One draw from `q`.
    pub fn sample(&self, map: &SemanticMap, rng: &mut impl Rng) -> Pose2 {
        let u = rng.random::<f64>() * self.cumulative.last().copied().unwrap_or(1.0);
        let k = self.cumulative.partition_point(|&c| c <= u).min(self.pairs.len() - 1);
        let (i, j) = self.pairs[k];
        let y = map.landmarks()[i as usize].position;
        // r^2 from the truncated exponential: q_r(r) 2 pi r dr is exp(-r^2 / s^2) d(r^2) up to a constant.
        let r = (-self.sigma_d_sq * (-rng.random::<f64>() * self.range_mass).ln_1p()).sqrt();
        let phi = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
        let (sin, cos) = math::sin_cos(phi);
        let (x, yy) = (y[0] + r * cos, y[1] + r * sin);
        let noise: f64 = rng.sample(StandardNormal);
        let theta = wrap_angle(
            math::atan2(y[1] - yy, y[0] - x) - self.camera_yaw - self.bearings[j as usize] + self.sigma_q * noise,
        );
        // (x, yy) is the camera's position: the robot's is the offset back
        // (a shift at fixed heading, so the density keeps its value).
        let [ox, oy] = Pose2::new(0.0, 0.0, theta).point_at(self.camera_offset);
        Pose2::new(x - ox, yy - oy, theta)
    }

    /// `ln q(x | Z)` over the grid's landmarks near `x`, without the objects
    /// `HEADING_CUT` skips (low by less than 1.3e-14 of the density's peak
    /// scale, far below the uniform part of the filter's defensive
    /// mixture). `-inf` where no pair reaches.
    pub fn log_density(&self, pose: &Pose2, map: &SemanticMap, grid: &LandmarkGrid) -> f64 {
        let (sin, cos) = math::sin_cos(wrap_angle(pose.theta + self.camera_yaw));
        let mut q = 0.0;
        let [px, py] = pose.point_at(self.camera_offset);
        let mut near = Near::new(0u32);
        for &i in grid.candidates([px, py]) {
            let y = map.landmarks()[i as usize].position;
            let (dx, dy) = (y[0] - px, y[1] - py);
            let r2 = dx * dx + dy * dy;
            let row = &self.weights[i as usize * self.m..(i as usize + 1) * self.m];
            // An object no detection can have come from adds nothing (and costs an atan2).
            let keep = !(r2 > self.max_range * self.max_range)
                & !outside_cone((cos, sin), self.outside_cos, dx, dy, r2)
                & !row.iter().all(|w| *w <= 0.0);
            if near.push_if(keep, i, dx, dy, r2) {
                q = self.add_near(q, pose.theta, &mut near);
            }
        }
        self.add_near(q, pose.theta, &mut near).ln()
    }

    /// `q` plus the terms of the objects in `near` (empties it), in order:
    /// their radial and heading factors vectorised (`math::vectorised`),
    /// the sum as one object and detection at a time would take it.
    fn add_near(&self, mut q: f64, theta: f64, near: &mut Near<u32>) -> f64 {
        let (n, blocks) = near.take();
        let (mut radial, mut toward) = ([[0.0; LANES]; NEAR_BLOCKS], [[0.0; LANES]; NEAR_BLOCKS]);
        math::vectorised(
            #[inline(always)]
            || {
                for b in 0..blocks {
                    self.radial_and_toward([&near.dx[b], &near.dy[b], &near.r2[b]], &mut radial[b], &mut toward[b]);
                }
            },
        );
        let mut heading = [0.0; 4 * LANES];
        for k in 0..n {
            let (b, l) = (k / LANES, k % LANES);
            let i = near.item[k] as usize;
            let row = &self.weights[i * self.m..(i + 1) * self.m];
            for (row, bearings) in row.chunks(heading.len()).zip(self.bearings.chunks(heading.len())) {
                let heading = &mut heading[..row.len()];
                for (h, bj) in heading.iter_mut().zip(bearings) {
                    let e = wrap_angle(theta - (toward[b][l] - bj));
                    *h = -e * e * self.inv_two_sq;
                }
                math::exp_in_place(heading);
                for (w, h) in row.iter().zip(heading.iter()) {
                    if *w > 0.0 {
                        q += w * radial[b][l] * self.heading_norm * h;
                    }
                }
            }
        }
        q
    }

    /// The radial density and the direction to the object (less the
    /// camera's yaw) for one block of offsets `[dx, dy, r2]`.
    #[inline(always)]
    fn radial_and_toward(
        &self,
        [dx, dy, r2]: [&[f64; LANES]; 3],
        radial: &mut [f64; LANES],
        toward: &mut [f64; LANES],
    ) {
        for i in 0..LANES {
            radial[i] = self.radial_norm * math::exp(-r2[i] / self.sigma_d_sq);
            toward[i] = math::atan2(dy[i], dx[i]) - self.camera_yaw;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::Landmark;
    use crate::model::{ClassId, Detection, SensorModelParams};
    use rand::SeedableRng;

    fn world() -> (SensorModel, SemanticMap, LandmarkGrid, PreparedDetections) {
        let model = SensorModel::new(SensorModelParams::default()).unwrap();
        let lm = |id: u32, c: usize, x: f64, y: f64| Landmark {
            id,
            class: ClassId(c),
            position: [x, y],
            yaw_rad: 0.0,
            ..Default::default()
        };
        let map = SemanticMap::new(
            model.classes().to_vec(),
            vec![lm(0, 0, 0.0, 0.0), lm(1, 1, 6.0, 1.0), lm(2, 0, 3.0, 8.0)],
        )
        .unwrap();
        let grid = LandmarkGrid::new(&map, model.params().detection.max_range_m);
        let dets = [
            Detection { class: ClassId(0), score: 0.8, bearing_rad: 0.3 },
            Detection { class: ClassId(1), score: 0.4, bearing_rad: -0.5 },
        ];
        (model.clone(), map, grid, model.prepare(&dets).unwrap())
    }

    /// A likelihood peaked where the proposal is: the single-detection
    /// likelihood of eq. (2)-(3) of the first detection, summed over objects.
    fn single_likelihood(model: &SensorModel, map: &SemanticMap, dets: &PreparedDetections, pose: &Pose2) -> f64 {
        let z = &dets.detections()[0];
        map.landmarks()
            .iter()
            .map(|l| model.detection_probability(pose, l) * model.observation_likelihood(pose, l, z))
            .sum()
    }

    #[test]
    fn density_integrates_to_one_and_importance_weights_are_unbiased() {
        let (model, map, grid, dets) = world();
        let q = ProposalDensity::new(&DetectionProposal::default(), &model, &map, &dets).unwrap();
        // Midpoint rule over x in [-11, 17], y in [-11, 19], theta in [-pi, pi)
        // (the support of q and of the likelihood): the integral of q, and of
        // u(x) L(x) with u uniform over that box.
        let (h, nt) = (0.2, 180);
        let dt = std::f64::consts::TAU / nt as f64;
        let box_volume = 28.0 * 30.0 * std::f64::consts::TAU;
        let (mut total, mut target) = (0.0, 0.0);
        for ix in 0..140 {
            for iy in 0..150 {
                let (x, y) = (-11.0 + (ix as f64 + 0.5) * h, -11.0 + (iy as f64 + 0.5) * h);
                for it in 0..nt {
                    let pose = Pose2::new(x, y, -std::f64::consts::PI + (it as f64 + 0.5) * dt);
                    let l = q.log_density(&pose, &map, &grid);
                    if l.is_finite() {
                        total += l.exp() * h * h * dt;
                    }
                    target += single_likelihood(&model, &map, &dets, &pose) / box_volume * h * h * dt;
                }
            }
        }
        assert!((total - 1.0).abs() < 0.01, "integral of q = {total}");
        // E_q[u L / q] = integral of u L: the weights the filter gives reset particles.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let n = 100_000;
        let mut sum = 0.0;
        for _ in 0..n {
            let p = q.sample(&map, &mut rng);
            let inside = p.x >= -11.0 && p.x < 17.0 && p.y >= -11.0 && p.y < 19.0;
            if inside {
                sum +=
                    single_likelihood(&model, &map, &dets, &p) / box_volume * (-q.log_density(&p, &map, &grid)).exp();
            }
        }
        let estimate = sum / n as f64;
        assert!((estimate / target - 1.0).abs() < 0.03, "E_q[u L / q] = {estimate:e}, integral of u L = {target:e}");
    }

    #[test]
    fn the_density_with_its_heading_cut_is_the_full_sum() {
        let (model, map, grid, dets) = world();
        let q = ProposalDensity::new(&DetectionProposal::default(), &model, &map, &dets).unwrap();
        // The module doc's sum over every (detection, object) pair, no cut.
        let full = |p: &Pose2| -> f64 {
            let mut sum = 0.0;
            for (i, l) in map.landmarks().iter().enumerate() {
                let (dx, dy) = (l.position[0] - p.x, l.position[1] - p.y);
                let r2 = dx * dx + dy * dy;
                if r2 > q.max_range * q.max_range {
                    continue;
                }
                for (j, b) in q.bearings.iter().enumerate() {
                    let e = wrap_angle(p.theta - (dy.atan2(dx) - q.camera_yaw - b));
                    sum += q.weights[i * q.m + j] * (-r2 / q.sigma_d_sq).exp()
                        / (std::f64::consts::PI * q.sigma_d_sq * q.range_mass)
                        * (-e * e / (2.0 * q.sigma_q * q.sigma_q)).exp()
                        / (q.sigma_q * std::f64::consts::TAU.sqrt());
                }
            }
            sum
        };
        // Scale of the density: the peak of one pair's kernel at full weight.
        let peak =
            1.0 / (std::f64::consts::PI * q.sigma_d_sq * q.range_mass) / (q.sigma_q * std::f64::consts::TAU.sqrt());
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let mut cut_all = false;
        for k in 0..4000 {
            // Draws from q, and poses around the objects at any heading.
            let p = if k % 2 == 0 {
                q.sample(&map, &mut rng)
            } else {
                Pose2::new(rng.random_range(-6.0..12.0), rng.random_range(-6.0..14.0), rng.random_range(-3.2..3.2))
            };
            let (got, want) = (q.log_density(&p, &map, &grid).exp(), full(&p));
            // The cut's bound, plus rounding (the sums are ordered differently).
            assert!((got - want).abs() <= 1.3e-14 * peak + 1e-14 * want, "{p:?}: {got:e} vs {want:e}");
            // Objects in range but only behind: all their terms are cut.
            cut_all |= got == 0.0 && want > 0.0;
        }
        assert!(cut_all, "some pose must have had all its terms cut");
    }

    #[test]
    fn no_pairs_no_proposal() {
        let (model, map, _, _) = world();
        assert!(
            ProposalDensity::new(&DetectionProposal::default(), &model, &map, &model.prepare(&[]).unwrap()).is_none()
        );
        assert!(DetectionProposal { startup_fraction: 1.5, ..Default::default() }.validate().is_err());
    }
}
