//! A map as a user has it (beyond the paper, issue 31's study): the world's
//! map with seeded errors of the kinds a map built from one run, surveyed by
//! hand or a year old has. [`MapError::STUDY`] is the study's: every landmark
//! off by N(0, 0.2 m) per axis, 10 % of the objects left out, 5 % phantom
//! landmarks (each 1-3 m from a landmark drawn at random, in a uniform
//! direction, of a random class: where the robot looks, as a built map's
//! spurious landmarks are), 3 % of the kept ones with another class. Each
//! landmark's fate is drawn from its own stream, keyed by (seed, its index),
//! so the same seed leaves out and moves the same objects.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use crate::map::{Landmark, SemanticMap};
use crate::model::{ClassId, ModelError};

/// How the map departs from the world.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MapError {
    /// Standard deviation of each landmark's position error per axis, m.
    pub position_sd_m: f64,
    /// Fraction of the objects left out of the map.
    pub left_out: f64,
    /// Phantom landmarks, as a fraction of the objects (rounded, at least one when > 0).
    pub phantoms: f64,
    /// Fraction of the kept landmarks given another class.
    pub wrong_class: f64,
}

impl MapError {
    /// The study's map error (module doc).
    pub const STUDY: Self = Self { position_sd_m: 0.2, left_out: 0.10, phantoms: 0.05, wrong_class: 0.03 };
}

/// What [`perturb`] did: the world's landmark ids left out and the phantoms' ids.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Perturbation {
    pub left_out: Vec<u32>,
    pub phantoms: Vec<u32>,
    /// Ids whose class was changed.
    pub wrong_class: Vec<u32>,
}

/// The world's `map` with `error` drawn from `seed` (module doc); phantoms
/// get ids after the largest. Bounds and free space are kept.
pub fn perturb(map: &SemanticMap, error: &MapError, seed: u64) -> Result<(SemanticMap, Perturbation), ModelError> {
    let classes = map.classes().len();
    let stream = |k: u64| {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x6d61_705f_6572_726f);
        rng.set_stream(k);
        rng
    };
    let mut done = Perturbation::default();
    let mut landmarks = Vec::with_capacity(map.landmarks().len());
    for (k, l) in map.landmarks().iter().enumerate() {
        let mut rng = stream(k as u64);
        if rng.random::<f64>() < error.left_out {
            done.left_out.push(l.id);
            continue;
        }
        let (ex, ey): (f64, f64) = (rng.sample(StandardNormal), rng.sample(StandardNormal));
        let mut class = l.class;
        if classes > 1 && rng.random::<f64>() < error.wrong_class {
            class = ClassId((l.class.0 + rng.random_range(1..classes)) % classes);
            done.wrong_class.push(l.id);
        }
        let position = [l.position[0] + error.position_sd_m * ex, l.position[1] + error.position_sd_m * ey];
        landmarks.push(Landmark { position, class, ..l.clone() });
    }
    let count = if error.phantoms > 0.0 {
        ((error.phantoms * map.landmarks().len() as f64).round() as usize).max(1)
    } else {
        0
    };
    // After the largest id (a map using u32::MAX gets a duplicate id, which validation names).
    let first = map.landmarks().iter().map(|l| l.id.saturating_add(1)).max().unwrap_or(0);
    let mut rng = stream(u64::MAX);
    for p in 0..count {
        let Some(near) = map.landmarks().get(rng.random_range(0..map.landmarks().len().max(1))) else { break };
        let (d, a) = (rng.random_range(1.0..3.0), rng.random_range(-std::f64::consts::PI..std::f64::consts::PI));
        let id = first.saturating_add(p as u32);
        landmarks.push(Landmark {
            id,
            class: ClassId(rng.random_range(0..classes)),
            position: [near.position[0] + d * a.cos(), near.position[1] + d * a.sin()],
            ..Default::default()
        });
        done.phantoms.push(id);
    }
    Ok((map.with_landmarks(landmarks)?, done))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::scenarios::scenario;

    #[test]
    fn the_study_error_has_its_fractions_and_is_seeded() {
        let sc = scenario("office", 1).unwrap();
        let n = sc.map.landmarks().len();
        let (m, p) = perturb(&sc.map, &MapError::STUDY, 3).unwrap();
        assert_eq!(perturb(&sc.map, &MapError::STUDY, 3).unwrap().0, m);
        assert_ne!(perturb(&sc.map, &MapError::STUDY, 4).unwrap().0, m);
        assert_eq!(m.landmarks().len(), n - p.left_out.len() + p.phantoms.len());
        assert_eq!(p.phantoms.len(), (0.05 * n as f64).round() as usize);
        let frac = p.left_out.len() as f64 / n as f64;
        assert!((0.03..0.2).contains(&frac), "{frac}");
        assert_eq!(m.declared_bounds(), sc.map.declared_bounds());
        // Kept landmarks moved by about 0.2 m per axis.
        let moved: Vec<f64> = m
            .landmarks()
            .iter()
            .filter_map(|l| sc.map.landmarks().iter().find(|w| w.id == l.id).map(|w| l.position[0] - w.position[0]))
            .collect();
        let sd = (moved.iter().map(|d| d * d).sum::<f64>() / moved.len() as f64).sqrt();
        assert!((0.14..0.27).contains(&sd), "{sd}");
    }
}
