//! The elementary functions the filter calls for every particle: `exp`
//! (eq. (2)'s detection probability, eq. (3)'s bearing Gaussian, weights
//! from log-weights), `sin_cos` (the motion model, the camera's axis),
//! `atan2` (eq. (3)'s bearing `beta(x, y)`) and `floor` (grid cells and
//! bins; exact conversions to and from `i64`).
//!
//! Written with IEEE-754 `+ - * /` and bit operations only: no FMA (Rust
//! never fuses a multiply and an add unasked), no table, no libm call, no
//! rounding-mode dependence beyond the default round-to-nearest. So:
//! - they give the same bits on every CPU and instruction set (x86-64 with
//!   or without FMA, AVX2, AVX-512, aarch64), where glibc's `hypot` and
//!   `exp2` do not, and its `exp`, `sin`, `cos` and `atan2` pick per-CPU
//!   variants (`__exp_fma`, ...) that are only claimed, not guaranteed, to
//!   agree;
//! - they inline: no call, no PLT, constants folded into the caller; the
//!   branches of `exp` and `atan2` are selects (a loop over them can
//!   vectorise), `sin_cos` has one to the standard library for huge
//!   arguments ([`sin_cos_block`] takes it after a block, which vectorises);
//! - the range reductions use round-to-nearest by the `1.5 * 2^52` shift,
//!   which needs no SSE4.1 `roundpd` on baseline x86-64.
//!
//! [`vectorised`] runs a loop over them compiled for the process's kernel
//! (AVX-512, AVX2, or the baseline's SSE2 / NEON), [`exp_in_place`] is one
//! such loop: the model's factors of eq. (2)-(3) and the proposal's density
//! take them a block of [`LANES`] at a time, with the same bits.
//!
//! The polynomials are fdlibm's (Sun Microsystems, 1993, "Permission to use,
//! copy, modify, and distribute this software is freely granted, provided
//! that this notice is preserved"; as in musl's `exp.c`, `__sin.c`,
//! `__cos.c`, `atan.c`), whose stated errors are below one ulp; the
//! reductions here are simpler than fdlibm's (no Payne-Hanek: `sin_cos`
//! falls back to the standard library beyond `|x| > 2^19 pi / 2`).
//! Measured against glibc over millions of arguments in the ranges the
//! filter uses (`tests` below): at most 2 ulp apart (a relative error of at
//! most `4.4e-16`), glibc's own being under one ulp.

use std::f64::consts::{FRAC_PI_2, PI};

use crate::permanent::Kernel;

/// `1.5 * 2^52`: adding and subtracting it rounds a double of magnitude
/// below `2^51` to the nearest integer (ties to even), and the integer sits
/// in the low bits of the sum.
const SHIFT: f64 = 6_755_399_441_055_744.0;
const SHIFT_BITS: i64 = 0x4338_0000_0000_0000;

/// `x` rounded down to an integer, the bits of `f64::floor` for every
/// input but NaN (which stays NaN; tested), without the libm call baseline
/// x86-64 makes for it (no SSE4.1 `roundsd`): the cell of a pose in the
/// landmark grid, the estimate's clusters and KLD's bins, once per particle.
#[inline]
pub fn floor(x: f64) -> f64 {
    // From 2^52 on every double is an integer (and NaN, +-inf stay).
    if !(x.abs() < 4_503_599_627_370_496.0) {
        return x;
    }
    // Truncation is exact below 2^52; one down for negative non-integers.
    let t = x as i64 as f64;
    let f = if t > x { t - 1.0 } else { t };
    // floor(-0.0) is -0.0 (truncation gives +0.0).
    if f == 0.0 { f.copysign(x) } else { f }
}

/// `e^x`, within 2 ulp of the exact value (fdlibm's rational
/// approximation on `|r| <= ln 2 / 2`); `+inf` above `709.78`, `0` below
/// `-745.13`, NaN for NaN.
#[inline]
pub fn exp(x: f64) -> f64 {
    const LOG2_E: f64 = std::f64::consts::LOG2_E;
    // ln 2 in two parts, the first with 32 significant bits, so `k * LN2_HI`
    // is exact for every `|k| <= 2^21`.
    const LN2_HI: f64 = 0.6931471803691238;
    const LN2_LO: f64 = 1.9082149292705877e-10;
    const P1: f64 = 0.16666666666666602;
    const P2: f64 = -0.0027777777777015593;
    const P3: f64 = 6.613756321437934e-05;
    const P4: f64 = -1.6533902205465252e-06;
    const P5: f64 = 4.1381367970572385e-08;
    // Past these the result is +inf or 0 either way (NaN stays NaN).
    let x = x.clamp(-745.2, 709.8);
    let t = x * LOG2_E + SHIFT;
    let kf = t - SHIFT;
    let k = (t.to_bits() as i64).wrapping_sub(SHIFT_BITS);
    let hi = x - kf * LN2_HI;
    let lo = kf * LN2_LO;
    let r = hi - lo;
    let rr = r * r;
    let c = r - rr * (P1 + rr * (P2 + rr * (P3 + rr * (P4 + rr * P5))));
    let y = 1.0 + (r * c / (2.0 - c) - lo + hi);
    // 2^k in two factors, so subnormal results and 2^1024 need no branch.
    let k1 = k >> 1;
    let k2 = k - k1;
    y * pow2(k1) * pow2(k2)
}

/// `2^k` for `-1022 <= k <= 1023`.
#[inline]
fn pow2(k: i64) -> f64 {
    f64::from_bits(((k + 1023) as u64) << 52)
}

/// `(sin x, cos x)`, each within 2 ulp (1 ulp for `|x| <= 4`), or within
/// `1e-25` absolute near a multiple of `pi / 2` where the value itself is
/// tiny, for `|x| <= 2^19 pi / 2`: a three-part Cody-Waite reduction by
/// `pi / 2` (without fdlibm's tail of the reduced argument) and fdlibm's
/// kernels on `[-pi/4, pi/4]`. Larger arguments go to
/// the standard library (not the same bits on every CPU); NaN and
/// infinities give NaN.
#[inline]
pub fn sin_cos(x: f64) -> (f64, f64) {
    if x.abs() > SIN_COS_LIMIT {
        return x.sin_cos();
    }
    sin_cos_reduced(x)
}

/// Largest `|x|` [`sin_cos`] reduces itself: 2^19 pi / 2.
const SIN_COS_LIMIT: f64 = 524_288.0 * FRAC_PI_2;

/// [`sin_cos`] for `|x| <= 2^19 pi / 2` (and NaN), without branches.
#[inline(always)]
fn sin_cos_reduced(x: f64) -> (f64, f64) {
    const INV_PIO2: f64 = std::f64::consts::FRAC_2_PI;
    // pi/2 in three parts of at most 33 significant bits (musl's
    // `__rem_pio2`): `n * PIO2_k` is exact for |n| < 2^20.
    const PIO2_1: f64 = 1.5707963267341256;
    const PIO2_2: f64 = 6.077100506303966e-11;
    const PIO2_3: f64 = 2.0222662487111665e-21;
    let t = x * INV_PIO2 + SHIFT;
    let nf = t - SHIFT;
    let q = t.to_bits() & 3;
    let r = ((x - nf * PIO2_1) - nf * PIO2_2) - nf * PIO2_3;
    let (s, c) = (kernel_sin(r), kernel_cos(r));
    let (s, c) = if q & 1 == 0 { (s, c) } else { (c, -s) };
    let (s, c) = if q & 2 == 0 { (s, c) } else { (-s, -c) };
    // |x| < 2^-27: sin x rounds to x (keeping -0), cos x to 1.
    if x.abs() < 7.450_580_596_923_828e-9 { (x, 1.0) } else { (s, c) }
}

/// [`sin_cos`] of a block of angles, the same bits, written so that the
/// block vectorises inside [`vectorised`] (arguments beyond `2^19 pi / 2`
/// go to the standard library one by one afterwards).
#[inline(always)]
pub fn sin_cos_block(x: &[f64; LANES], sin: &mut [f64; LANES], cos: &mut [f64; LANES]) {
    let mut far = false;
    for i in 0..LANES {
        (sin[i], cos[i]) = sin_cos_reduced(x[i]);
        far |= x[i].abs() > SIN_COS_LIMIT;
    }
    if far {
        for i in (0..LANES).filter(|&i| x[i].abs() > SIN_COS_LIMIT) {
            (sin[i], cos[i]) = x[i].sin_cos();
        }
    }
}

/// `sin x` on `|x| <= pi / 4` (fdlibm `__kernel_sin` without the tail).
#[inline]
fn kernel_sin(x: f64) -> f64 {
    const S1: f64 = -0.16666666666666632;
    const S2: f64 = 0.00833333333332249;
    const S3: f64 = -0.0001984126982985795;
    const S4: f64 = 2.7557313707070068e-06;
    const S5: f64 = -2.5050760253406863e-08;
    const S6: f64 = 1.58969099521155e-10;
    let z = x * x;
    let w = z * z;
    let r = S2 + z * (S3 + z * S4) + z * w * (S5 + z * S6);
    let v = z * x;
    x + v * (S1 + z * r)
}

/// `cos x` on `|x| <= pi / 4` (fdlibm `__kernel_cos` without the tail).
#[inline]
fn kernel_cos(x: f64) -> f64 {
    const C1: f64 = 0.0416666666666666;
    const C2: f64 = -0.001388888888887411;
    const C3: f64 = 2.480158728947673e-05;
    const C4: f64 = -2.7557314351390663e-07;
    const C5: f64 = 2.087572321298175e-09;
    const C6: f64 = -1.1359647557788195e-11;
    let z = x * x;
    let w = z * z;
    let r = z * (C1 + z * (C2 + z * C3)) + w * w * (C4 + z * (C5 + z * C6));
    let hz = 0.5 * z;
    let w = 1.0 - hz;
    w + (((1.0 - w) - hz) + z * r)
}

/// `atan2(y, x)` in `[-pi, pi]`, within 2 ulp: fdlibm's `atan` of the
/// smaller magnitude over the larger (three intervals of `[0, 1]`, one
/// polynomial, one division), then the octant. Signed zeros and infinities as IEEE-754
/// (`atan2(+-0, -0) = +-pi`, `atan2(+-inf, +-inf) = +-pi/4, +-3pi/4`); NaN
/// for NaN.
#[inline]
pub fn atan2(y: f64, x: f64) -> f64 {
    const ATAN_HALF_HI: f64 = 0.4636476090008061;
    const ATAN_HALF_LO: f64 = 2.2698777452961687e-17;
    const ATAN_ONE_HI: f64 = std::f64::consts::FRAC_PI_4;
    const ATAN_ONE_LO: f64 = 3.061616997868383e-17;
    const PIO2_LO: f64 = 6.123233995736766e-17;
    const PI_LO: f64 = 1.2246467991473532e-16;
    // 2^-900 and 2^100: below 2^-900, (s, l) times 2^100 are normal
    // wherever the products with 1/2 matter.
    const TINY: f64 = f64::from_bits(123 << 52);
    const INV_TINY: f64 = f64::from_bits(1123 << 52);
    let (ax, ay) = (x.abs(), y.abs());
    let swap = ay > ax;
    let (small, large) = if swap { (ax, ay) } else { (ay, ax) };
    // Both scaled by a power of two (exactly) where `l + c s` below could
    // overflow or the products with 1/2 would round (subnormals).
    let (s, l) = if large > 1e300 {
        (0.25 * small, 0.25 * large)
    } else if large < TINY {
        (small * INV_TINY, large * INV_TINY)
    } else {
        (small, large)
    };
    // atan(s / l) = atan(c) + atan((s - c l) / (l + c s)), c in {0, 1/2, 1}
    // by where s / l lies; `s - c l` is exact there (Sterbenz), so one
    // division rounds. 0/0 and inf/inf take the ratios their limits give.
    let (num, den, hi, lo) = if s < 0.4375 * l || l == 0.0 {
        (s, l, 0.0, 0.0)
    } else if s < 0.6875 * l {
        (s - 0.5 * l, l + 0.5 * s, ATAN_HALF_HI, ATAN_HALF_LO)
    } else {
        (s - l, l + s, ATAN_ONE_HI, ATAN_ONE_LO)
    };
    let t = if small == large { 0.0 } else { num / den };
    let theta = hi - ((t * atan_poly(t * t) - lo) - t);
    // The octant: pi/2 - theta, pi - theta or pi/2 + theta.
    let theta = match (swap, x.is_sign_negative()) {
        (false, false) => theta,
        (true, false) => (FRAC_PI_2 - theta) + PIO2_LO,
        (false, true) => (PI - theta) + PI_LO,
        (true, true) => (FRAC_PI_2 + theta) + PIO2_LO,
    };
    theta.copysign(y)
}

/// fdlibm's `atan(t) = t - t * atan_poly(t^2)` on `|t| < 7/16`.
#[inline]
fn atan_poly(z: f64) -> f64 {
    const AT: [f64; 11] = [
        0.3333333333333293,
        -0.19999999999876483,
        0.14285714272503466,
        -0.11111110405462356,
        0.09090887133436507,
        -0.0769187620504483,
        0.06661073137387531,
        -0.058335701337905735,
        0.049768779946159324,
        -0.036531572744216916,
        0.016285820115365782,
    ];
    let w = z * z;
    let s1 = z * (AT[0] + w * (AT[2] + w * (AT[4] + w * (AT[6] + w * (AT[8] + w * AT[10])))));
    let s2 = w * (AT[1] + w * (AT[3] + w * (AT[5] + w * (AT[7] + w * AT[9]))));
    s1 + s2
}

/// Lanes of a vectorised block: AVX-512's eight f64 (AVX2, SSE2 and NEON
/// run a block in two or four passes).
pub const LANES: usize = 8;

/// Runs `f` compiled for the instruction set of the process's kernel
/// ([`Kernel::best`]: timed at first use, or named by `SEMLOC_KERNEL`), so
/// that a loop in it over the functions above vectorises as wide as that
/// allows: eight lanes with AVX-512, four with AVX2, two with baseline
/// x86-64 (SSE2) or NEON. The functions are IEEE operations and selects,
/// and nothing is fused, so every width gives each element the bits of one
/// call at a time (`tests::every_kernel_gives_the_scalar_bits`).
#[inline(always)]
pub fn vectorised<R>(f: impl FnOnce() -> R) -> R {
    vectorised_on(Kernel::best(), f)
}

/// [`vectorised`] on a given kernel's instruction set; one this CPU does
/// not run gives baseline code.
#[inline(always)]
pub fn vectorised_on<R>(kernel: Kernel, f: impl FnOnce() -> R) -> R {
    match kernel {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: checked just before: this CPU runs AVX-512F.
        Kernel::Avx512 if kernel.supported() => unsafe { on_avx512(f) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above (AVX2 and FMA).
        Kernel::Avx2 if kernel.supported() => unsafe { on_avx2(f) },
        _ => f(),
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn on_avx512<R>(f: impl FnOnce() -> R) -> R {
    f()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn on_avx2<R>(f: impl FnOnce() -> R) -> R {
    f()
}

/// `exp` of every element, in place, vectorised ([`vectorised`]) in
/// blocks of eight (the last padded, so no element runs one at a time).
pub fn exp_in_place(xs: &mut [f64]) {
    let (blocks, tail) = xs.as_chunks_mut::<LANES>();
    vectorised(
        #[inline(always)]
        || {
            for block in blocks {
                block.iter_mut().for_each(|x| *x = exp(*x));
            }
            if !tail.is_empty() {
                let mut last = [0.0; LANES];
                last[..tail.len()].copy_from_slice(tail);
                last.iter_mut().for_each(|x| *x = exp(*x));
                tail.copy_from_slice(&last[..tail.len()]);
            }
        },
    )
}

/// `sum_i exp(xs[i] - shift)`, added in order from `-0.0` (the bits of
/// `xs.iter().map(|x| exp(x - shift)).sum()`), the exps vectorised
/// ([`vectorised`]) in blocks of eight.
pub fn exp_sum(xs: &[f64], shift: f64) -> f64 {
    if xs.len() < LANES {
        // Not worth the vectorised call (the same bits either way).
        return xs.iter().fold(-0.0, |sum, x| sum + exp(x - shift));
    }
    let (blocks, tail) = xs.as_chunks::<LANES>();
    vectorised(
        #[inline(always)]
        || {
            let mut sum = -0.0;
            for block in blocks {
                let e: [f64; LANES] = std::array::from_fn(|i| exp(block[i] - shift));
                for x in e {
                    sum += x;
                }
            }
            tail.iter().fold(sum, |sum, x| sum + exp(x - shift))
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Distance in ulp between two finite doubles of one sign (0 when equal).
    fn ulps(a: f64, b: f64) -> u64 {
        if a == b {
            return 0;
        }
        assert!(a.is_finite() && b.is_finite() && a.signum() == b.signum(), "{a} against {b}");
        (a.abs().to_bits() as i64 - b.abs().to_bits() as i64).unsigned_abs()
    }

    fn worst(args: impl Iterator<Item = f64>, f: impl Fn(f64) -> (f64, f64)) -> (u64, f64) {
        args.map(|x| {
            let (got, want) = f(x);
            (ulps(got, want), x)
        })
        .max_by_key(|(u, _)| *u)
        .unwrap()
    }

    fn uniform(seed: u64, lo: f64, hi: f64, n: usize) -> impl Iterator<Item = f64> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n).map(move |_| rng.random_range(lo..hi))
    }

    #[test]
    fn floor_is_the_standard_librarys_to_the_bit() {
        let specials = [
            0.0,
            -0.0,
            0.5,
            -0.5,
            1.0,
            -1.0,
            -1e-300,
            f64::MIN_POSITIVE,
            -f64::from_bits(1),
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::MAX,
            f64::MIN,
            4_503_599_627_370_496.0,
            -4_503_599_627_370_496.0,
            4_503_599_627_370_495.5,
            -4_503_599_627_370_495.5,
            9.3e18,
            -9.3e18,
        ];
        let near_integers = (-40i32..40).flat_map(|k| {
            let k = f64::from(k);
            [k, f64::from_bits(k.to_bits() + 1), f64::from_bits(k.to_bits().saturating_sub(1)), k + 0.5]
        });
        let args = specials
            .into_iter()
            .chain(near_integers)
            .chain(uniform(21, -1e3, 1e3, 200_000))
            .chain(uniform(22, -1e17, 1e17, 200_000));
        for x in args {
            assert_eq!(floor(x).to_bits(), x.floor().to_bits(), "floor({x:e})");
        }
        assert!(floor(f64::NAN).is_nan());
    }

    #[test]
    fn exp_is_within_two_ulp_of_glibc() {
        // The filter's arguments: -r^2 / sigma_d^2, -e^2 / (2 sigma^2), log-weights.
        for (lo, hi) in [(-745.0, 709.0), (-40.0, 0.0), (-1.0, 1.0), (-1e-6, 1e-6)] {
            let (u, x) = worst(uniform(1, lo, hi, 1_000_000), |x| (exp(x), x.exp()));
            assert!(u <= 2, "exp({x}): {u} ulp from glibc");
        }
        // Subnormal results: within 2 units of the last place there.
        for x in uniform(2, -745.0, -708.4, 100_000) {
            let (got, want) = (exp(x), x.exp());
            assert!((got.to_bits() as i64 - want.to_bits() as i64).abs() <= 2, "exp({x}) = {got} against {want}");
        }
    }

    /// The vectorised loops of every kernel this CPU runs against one call
    /// at a time, to the bit: `exp` over the filter's arguments and
    /// beyond (subnormal results, overflow), `atan2` over every octant,
    /// `sin_cos_block` with huge, tiny and NaN arguments among the blocks.
    #[test]
    fn every_kernel_gives_the_scalar_bits() {
        let args: Vec<f64> = uniform(11, -800.0, 720.0, 4000)
            .chain(uniform(12, -40.0, 0.0, 4000))
            .chain([0.0, -0.0, f64::INFINITY, f64::NEG_INFINITY, -745.2, 709.8])
            .collect();
        let ys: Vec<f64> = uniform(13, -20.0, 20.0, 4003).chain([0.0, -0.0, 1.0, -1.0, 1e-310]).collect();
        let xs: Vec<f64> = uniform(14, -20.0, 20.0, 4003).chain([-0.0, 0.0, -0.0, 0.0, -1e-310]).collect();
        let scalar_exp: Vec<u64> = args.iter().map(|&x| exp(x).to_bits()).collect();
        let scalar_atan2: Vec<u64> = ys.iter().zip(&xs).map(|(&y, &x)| atan2(y, x).to_bits()).collect();
        for kernel in Kernel::ALL.into_iter().filter(|k| k.supported()) {
            for len in [0, 1, 7, 8, 9, args.len()] {
                let mut v = args[..len].to_vec();
                vectorised_on(
                    kernel,
                    #[inline(always)]
                    || {
                        let (blocks, tail) = v.as_chunks_mut::<LANES>();
                        blocks.iter_mut().flatten().chain(tail).for_each(|x| *x = exp(*x));
                    },
                );
                let bits: Vec<u64> = v.iter().map(|x| x.to_bits()).collect();
                assert!(bits == scalar_exp[..len], "{kernel}: exp of {len} arguments");
            }
            let mut out = vec![0.0; ys.len()];
            vectorised_on(
                kernel,
                #[inline(always)]
                || {
                    for ((o, y), x) in out.iter_mut().zip(&ys).zip(&xs) {
                        *o = atan2(*y, *x);
                    }
                },
            );
            let bits: Vec<u64> = out.iter().map(|x| x.to_bits()).collect();
            assert!(bits == scalar_atan2, "{kernel}: atan2");
            // sin_cos_block, huge and tiny arguments among the blocks.
            let angles: Vec<f64> =
                ys.iter().chain(&[1e-9, -1e-300, 4e5 * PI, -1e7, 1e300, f64::NAN, 0.0, -0.0]).copied().collect();
            let (blocks, _) = angles.as_chunks::<LANES>();
            let (mut sin, mut cos) = (vec![[0.0; LANES]; blocks.len()], vec![[0.0; LANES]; blocks.len()]);
            vectorised_on(
                kernel,
                #[inline(always)]
                || {
                    for ((x, s), c) in blocks.iter().zip(&mut sin).zip(&mut cos) {
                        sin_cos_block(x, s, c);
                    }
                },
            );
            for (k, (s, c)) in sin.iter().flatten().zip(cos.iter().flatten()).enumerate() {
                let (es, ec) = sin_cos(angles[k]);
                let same = |a: f64, b: f64| a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan());
                assert!(same(*s, es) && same(*c, ec), "{kernel}: sin_cos_block({:e})", angles[k]);
            }
        }
        for (len, shift) in [(0, 0.0), (1, 3.0), (9, -2.0), (args.len(), 1.5)] {
            let want: f64 = args[..len].iter().map(|x| exp(x - shift)).sum();
            assert_eq!(exp_sum(&args[..len], shift).to_bits(), want.to_bits(), "exp_sum of {len}");
        }
        let mut v = args.clone();
        exp_in_place(&mut v);
        assert!(v.iter().map(|x| x.to_bits()).eq(scalar_exp.iter().copied()), "exp_in_place");
        // NaN stays NaN (its payload is not promised).
        let mut v = [1.0, f64::NAN, -1.0];
        exp_in_place(&mut v);
        assert!(v[1].is_nan() && v[0] == exp(1.0) && v[2] == exp(-1.0));
    }

    #[test]
    fn exp_limits() {
        assert_eq!(exp(0.0), 1.0);
        assert_eq!(exp(-0.0), 1.0);
        assert!(ulps(exp(1.0), std::f64::consts::E) <= 1);
        assert_eq!(exp(f64::NEG_INFINITY), 0.0);
        assert_eq!(exp(-746.0), 0.0);
        assert_eq!(exp(f64::INFINITY), f64::INFINITY);
        assert_eq!(exp(710.0), f64::INFINITY);
        assert!(exp(709.78).is_finite());
        assert!(exp(f64::NAN).is_nan());
    }

    #[test]
    fn sin_cos_are_within_two_ulp_of_glibc() {
        for (seed, lo, hi) in [(3, -4.0, 4.0), (4, -100.0, 100.0), (5, -8e5, 8e5), (6, -1e-3, 1e-3)] {
            let args: Vec<f64> = uniform(seed, lo, hi, 1_000_000).collect();
            let bound = if hi <= 4.0 { 1 } else { 2 };
            let (u, x) = worst(args.iter().copied(), |x| (sin_cos(x).0, x.sin()));
            assert!(u <= bound, "sin({x}): {u} ulp from glibc");
            let (u, x) = worst(args.iter().copied(), |x| (sin_cos(x).1, x.cos()));
            assert!(u <= bound, "cos({x}): {u} ulp from glibc");
        }
    }

    #[test]
    fn sin_cos_at_multiples_of_a_quarter_turn() {
        for k in -8..=8 {
            let x = f64::from(k) * FRAC_PI_2;
            let (s, c) = sin_cos(x);
            assert!((s - x.sin()).abs() <= 1e-30 + 2.0 * f64::EPSILON * x.sin().abs(), "sin({x}) = {s}");
            assert!((c - x.cos()).abs() <= 1e-30 + 2.0 * f64::EPSILON * x.cos().abs(), "cos({x}) = {c}");
        }
        assert_eq!(sin_cos(0.0), (0.0, 1.0));
        assert!(sin_cos(-0.0).0.is_sign_negative() && sin_cos(-0.0).1 == 1.0);
        assert_eq!(sin_cos(1e-9), (1e-9, 1.0));
        // Where sin or cos is tiny (near k pi / 2) the error is absolute.
        for k in 1..=200_000i32 {
            let x = f64::from(k) * FRAC_PI_2 * (1.0 + f64::EPSILON * f64::from(k % 5 - 2));
            let (s, c) = sin_cos(x);
            assert!((s - x.sin()).abs() <= 1e-25 + 4.5e-16 * x.sin().abs(), "sin({x}) = {s}, {}", x.sin());
            assert!((c - x.cos()).abs() <= 1e-25 + 4.5e-16 * x.cos().abs(), "cos({x}) = {c}, {}", x.cos());
        }
        assert_eq!(sin_cos(1e7), 1e7f64.sin_cos());
        for x in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let (s, c) = sin_cos(x);
            assert!(s.is_nan() && c.is_nan(), "{x}");
        }
    }

    #[test]
    fn atan2_is_within_two_ulp_of_glibc() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut worst = (0, 0.0, 0.0);
        for k in 0..2_000_000 {
            // Offsets of a few centimetres to tens of metres, and wide magnitudes.
            let scale = if k % 2 == 0 { 30.0 } else { 10f64.powi(rng.random_range(-12..12)) };
            let (y, x) = (rng.random_range(-scale..scale), rng.random_range(-scale..scale));
            let u = ulps(atan2(y, x), y.atan2(x));
            if u > worst.0 {
                worst = (u, y, x);
            }
        }
        assert!(worst.0 <= 2, "atan2({}, {}): {} ulp from glibc", worst.1, worst.2, worst.0);
    }

    #[test]
    fn atan2_special_values() {
        let (inf, z) = (f64::INFINITY, 0.0f64);
        for (y, x) in [
            (z, z),
            (-z, z),
            (z, -z),
            (-z, -z),
            (1.0, z),
            (-1.0, -z),
            (z, 1.0),
            (-z, -1.0),
            (inf, inf),
            (inf, -inf),
            (-inf, inf),
            (-inf, -inf),
            (1.0, inf),
            (1.0, -inf),
            (-1.0, -inf),
            (inf, 1.0),
            (-inf, -3.0),
            (1.0, 1.0),
            (-1.0, -1.0),
            (f64::MIN_POSITIVE, 1.0),
            (1.0, f64::MAX),
            (1e308, 1.5e308),
            (-f64::MAX, 0.7 * f64::MAX),
            (f64::MAX, -f64::MAX),
            (3.0 * f64::MIN_POSITIVE, 5.0 * f64::MIN_POSITIVE),
        ] {
            let (got, want) = (atan2(y, x), y.atan2(x));
            assert!(
                ulps(got, want) <= 1 && got.is_sign_negative() == want.is_sign_negative(),
                "atan2({y}, {x}) = {got}, {want}"
            );
        }
        for (y, x) in [(f64::NAN, 1.0), (1.0, f64::NAN), (f64::NAN, 0.0), (f64::NAN, -0.0), (0.0, f64::NAN)] {
            assert!(atan2(y, x).is_nan(), "atan2({y}, {x})");
        }
        // Straight up or down from any x <= 0: exactly +-pi/2, as glibc.
        for x in [-0.0, -1e-300, -1e-20] {
            assert_eq!(atan2(1.0, x), FRAC_PI_2);
            assert_eq!(atan2(-1.0, x), -FRAC_PI_2);
        }
        // Subnormal and tiny offsets: within 2 ulp too.
        let tiny = f64::from_bits(1);
        for a in 1..60u32 {
            for b in 1..60u32 {
                for (y, x) in
                    [(f64::from(a) * tiny, f64::from(b) * tiny), (f64::from(a) * 1e-310, -f64::from(b) * 1e-300)]
                {
                    let u = ulps(atan2(y, x), y.atan2(x));
                    assert!(u <= 2, "atan2({y:e}, {x:e}): {u} ulp from glibc");
                }
            }
        }
    }
}
