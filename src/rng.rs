//! Deterministic random streams. There is one seed per run and no global
//! generator: every draw comes from a ChaCha8 stream (a counter-based
//! generator) whose key is `(seed, frame, purpose)` and whose stream number is
//! the particle index (the replicate index for the predictive check), so results do not depend on thread count or order.
//!
//! [`streams`] gives [`STREAMS`] consecutive streams of one key with their
//! first ChaCha8 block computed together, one stream per vector lane (the
//! block function of RFC 8439 section 2.3 with 8 rounds, rand_chacha's
//! 64-bit counter and 64-bit stream number): the same words as [`stream`],
//! at a fraction of the cost where each stream draws a few numbers (the
//! motion model's three normals and a coin), since `ChaCha8Rng` computes
//! four blocks at its first draw.

use rand::RngCore;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::math;
use crate::permanent::Kernel;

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
    let mut rng = ChaCha8Rng::from_seed(key(seed, frame, purpose));
    rng.set_stream(index);
    rng
}

/// Streams of a block ([`streams`]): eight, as the filter's blocks of
/// poses (sixteen, one per 32-bit lane of AVX-512, compiled to gathers and
/// ran slower on Zen 4).
pub const STREAMS: usize = math::LANES;

fn key(seed: u64, frame: u64, purpose: Purpose) -> [u8; 32] {
    let mut key = [0u8; 32];
    key[..8].copy_from_slice(&seed.to_le_bytes());
    key[8..16].copy_from_slice(&frame.to_le_bytes());
    key[16..24].copy_from_slice(&(purpose as u64).to_le_bytes());
    key[24..].copy_from_slice(b"semloc\0\0");
    key
}

/// The streams `(seed, frame, purpose, first + k)` for `k` in `0..STREAMS`,
/// their first blocks computed together (vectorised: [`math::vectorised`]).
/// Each gives the words of [`stream`] with the same index.
pub fn streams(seed: u64, frame: u64, purpose: Purpose, first: u64) -> [Stream; STREAMS] {
    streams_on(Kernel::best(), seed, frame, purpose, first)
}

/// [`streams`] with the blocks compiled for `kernel`'s instruction set ([`math::vectorised_on`]).
fn streams_on(kernel: Kernel, seed: u64, frame: u64, purpose: Purpose, first: u64) -> [Stream; STREAMS] {
    let key = key(seed, frame, purpose);
    let words: [u32; 8] = std::array::from_fn(|i| u32::from_le_bytes(key[4 * i..4 * i + 4].try_into().unwrap()));
    let blocks = math::vectorised_on(
        kernel,
        #[inline(always)]
        || first_blocks(&words, first),
    );
    // Lane by lane outside the vectorised code (in it, AVX-512 would scatter).
    std::array::from_fn(|k| Stream {
        block: std::array::from_fn(|w| blocks[w][k]),
        used: 0,
        rest: None,
        origin: (seed, frame, purpose, first.wrapping_add(k as u64)),
    })
}

/// The ChaCha8 quarter round of RFC 8439 section 2.1 on every lane.
#[inline(always)]
#[allow(clippy::needless_range_loop)] // lane `l` of four of the state's words
fn quarter_round(x: &mut [[u32; STREAMS]; 16], [a, b, c, d]: [usize; 4]) {
    for l in 0..STREAMS {
        x[a][l] = x[a][l].wrapping_add(x[b][l]);
        x[d][l] = (x[d][l] ^ x[a][l]).rotate_left(16);
        x[c][l] = x[c][l].wrapping_add(x[d][l]);
        x[b][l] = (x[b][l] ^ x[c][l]).rotate_left(12);
        x[a][l] = x[a][l].wrapping_add(x[b][l]);
        x[d][l] = (x[d][l] ^ x[a][l]).rotate_left(8);
        x[c][l] = x[c][l].wrapping_add(x[d][l]);
        x[b][l] = (x[b][l] ^ x[c][l]).rotate_left(7);
    }
}

/// Block 0 of the ChaCha8 streams `first + k` under `key`, word `w` of
/// stream `k` at `[w][k]`: the state of RFC 8439 section 2.3 with
/// rand_chacha's layout (words 12 and 13 the block counter, 14 and 15 the
/// stream number, little-endian), four double rounds, then the state added back.
#[inline(always)]
fn first_blocks(key: &[u32; 8], first: u64) -> [[u32; STREAMS]; 16] {
    const SIGMA: [u32; 4] = [0x6170_7865, 0x3320_646e, 0x7962_2d32, 0x6b20_6574];
    let index: [u64; STREAMS] = std::array::from_fn(|l| first.wrapping_add(l as u64));
    let mut x: [[u32; STREAMS]; 16] = std::array::from_fn(|w| match w {
        0..4 => [SIGMA[w]; STREAMS],
        4..12 => [key[w - 4]; STREAMS],
        12 | 13 => [0; STREAMS],
        14 => index.map(|i| i as u32),
        _ => index.map(|i| (i >> 32) as u32),
    });
    let start = x;
    for _ in 0..4 {
        quarter_round(&mut x, [0, 4, 8, 12]);
        quarter_round(&mut x, [1, 5, 9, 13]);
        quarter_round(&mut x, [2, 6, 10, 14]);
        quarter_round(&mut x, [3, 7, 11, 15]);
        quarter_round(&mut x, [0, 5, 10, 15]);
        quarter_round(&mut x, [1, 6, 11, 12]);
        quarter_round(&mut x, [2, 7, 8, 13]);
        quarter_round(&mut x, [3, 4, 9, 14]);
    }
    for (x, start) in x.iter_mut().zip(&start) {
        for (x, start) in x.iter_mut().zip(start) {
            *x = x.wrapping_add(*start);
        }
    }
    x
}

/// One stream of [`streams`]: its first block's words, then (rarely: the
/// block holds eight `u64`) a `ChaCha8Rng` set to the first word not yet
/// used, so every draw is the one [`stream`] gives.
#[derive(Clone, Debug)]
pub struct Stream {
    block: [u32; 16],
    used: usize,
    rest: Option<Box<ChaCha8Rng>>,
    origin: (u64, u64, Purpose, u64),
}

impl Stream {
    /// The generator past the first block's words used so far.
    fn rest(&mut self) -> &mut ChaCha8Rng {
        let (used, (seed, frame, purpose, index)) = (self.used, self.origin);
        self.rest.get_or_insert_with(|| {
            let mut rng = stream(seed, frame, purpose, index);
            rng.set_word_pos(used as u128);
            Box::new(rng)
        })
    }
}

impl RngCore for Stream {
    #[inline]
    fn next_u32(&mut self) -> u32 {
        if self.rest.is_none() && self.used < 16 {
            self.used += 1;
            return self.block[self.used - 1];
        }
        self.rest().next_u32()
    }

    #[inline]
    fn next_u64(&mut self) -> u64 {
        if self.rest.is_none() && self.used + 2 <= 16 {
            let (lo, hi) = (self.block[self.used], self.block[self.used + 1]);
            self.used += 2;
            return u64::from(hi) << 32 | u64::from(lo);
        }
        self.rest().next_u64()
    }

    fn fill_bytes(&mut self, dst: &mut [u8]) {
        self.rest().fill_bytes(dst);
    }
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

    /// Every stream of a block gives `stream`'s draws on every kernel the
    /// CPU runs: its block is the stream's first 16 words; after each
    /// number `used` of them, a u32, a u64 (across the block's end from
    /// word 15) and bytes (from a partly used block) are the stream's, and
    /// so are 40 draws more; the motion model's three normals and coin.
    /// Stream numbers across the 32-bit edge of words 14 and 15.
    #[test]
    fn block_streams_give_the_stream_words() {
        use rand_distr::{Distribution, StandardNormal};
        let cases = [
            (0, 1, Purpose::Motion, 0),
            (7, 123_456, Purpose::RivalMotion, 4_096),
            (u64::MAX, u64::MAX, Purpose::Check, (1 << 32) - 3),
            (3, 9, Purpose::Reset, u64::MAX - 5),
        ];
        for kernel in Kernel::ALL.into_iter().filter(|k| k.supported()) {
            for (seed, frame, purpose, first) in cases {
                let slow = |k: usize| stream(seed, frame, purpose, first.wrapping_add(k as u64));
                for (k, fast) in streams_on(kernel, seed, frame, purpose, first).iter().enumerate() {
                    let mut s = slow(k);
                    let want: [u32; 16] = std::array::from_fn(|_| s.next_u32());
                    assert_eq!(fast.block, want, "{kernel}: the block of lane {k}");
                }
                for used in 0..=16 {
                    for probe in 0..3 {
                        let mut fast = streams_on(kernel, seed, frame, purpose, first);
                        for (k, fast) in fast.iter_mut().enumerate() {
                            let mut slow = slow(k);
                            for _ in 0..used {
                                assert_eq!(fast.next_u32(), slow.next_u32());
                            }
                            let at = format!("{kernel}: lane {k}, probe {probe} after {used} words");
                            match probe {
                                0 => assert_eq!(fast.next_u32(), slow.next_u32(), "{at}"),
                                1 => assert_eq!(fast.next_u64(), slow.next_u64(), "{at}"),
                                _ => {
                                    let (mut a, mut b) = ([0u8; 13], [0u8; 13]);
                                    fast.fill_bytes(&mut a);
                                    slow.fill_bytes(&mut b);
                                    assert_eq!(a, b, "{at}");
                                }
                            }
                            for draw in 0..40 {
                                match (draw + k) % 3 {
                                    0 => assert_eq!(fast.next_u32(), slow.next_u32(), "{at}, draw {draw}"),
                                    _ => assert_eq!(fast.next_u64(), slow.next_u64(), "{at}, draw {draw}"),
                                }
                            }
                        }
                    }
                }
                // As the motion model draws: three normals and a coin.
                let mut fast = streams_on(kernel, seed, frame, purpose, first);
                for (k, fast) in fast.iter_mut().enumerate() {
                    let mut slow = slow(k);
                    for _ in 0..3 {
                        let (x, y): (f64, f64) = (StandardNormal.sample(fast), StandardNormal.sample(&mut slow));
                        assert_eq!(x.to_bits(), y.to_bits());
                    }
                    assert_eq!(fast.random::<f64>().to_bits(), slow.random::<f64>().to_bits());
                }
            }
        }
    }
}
