//! Deterministic random streams. There is one seed per run and no global
//! generator: every draw comes from a ChaCha8 stream (a counter-based
//! generator) whose key is `(seed, frame, purpose)` and whose stream number is
//! the particle index (the replicate index for the predictive check), so results do not depend on thread count or order.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// What a stream is used for (part of its key, so purposes never overlap).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u64)]
pub enum Purpose {
    Init = 1,
    Motion = 2,
    Resample = 3,
    // 4 was `Inject` (reset coin flips, now drawn from the `Motion` stream): not reused.
    Simulation = 5,
    Reset = 6,
    Bootstrap = 7,
    Check = 8,
    /// The rival hypothesis's particles (`filter::rival`): motion and coin, redraws, resampling, first draw.
    RivalMotion = 9,
    RivalReset = 10,
    RivalResample = 11,
    RivalInit = 12,
}

/// The stream for `(seed, frame, purpose, index)`.
pub fn stream(seed: u64, frame: u64, purpose: Purpose, index: u64) -> ChaCha8Rng {
    let mut key = [0u8; 32];
    key[..8].copy_from_slice(&seed.to_le_bytes());
    key[8..16].copy_from_slice(&frame.to_le_bytes());
    key[16..24].copy_from_slice(&(purpose as u64).to_le_bytes());
    key[24..].copy_from_slice(b"semloc\0\0");
    let mut rng = ChaCha8Rng::from_seed(key);
    rng.set_stream(index);
    rng
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    #[test]
    fn streams_are_reproducible_and_distinct() {
        let a: u64 = stream(1, 2, Purpose::Motion, 3).random();
        assert_eq!(a, stream(1, 2, Purpose::Motion, 3).random::<u64>());
        for other in [
            stream(1, 2, Purpose::Motion, 4),
            stream(1, 3, Purpose::Motion, 3),
            stream(2, 2, Purpose::Motion, 3),
            stream(1, 2, Purpose::Init, 3),
        ] {
            let mut other = other;
            assert_ne!(a, other.random::<u64>());
        }
    }
}
