//! The matrix permanent, paper Definition 1 and Algorithm 2.
//!
//! Square matrices use the Nijenhuis-Wilf Gray-code form of Ryser's formula
//! (Algorithm 2 of the paper), which is algebraically Glynn's formula:
//!
//! `per(A) = 2 * sum over delta in {+-1}^n with delta_n = +1 of
//!           (prod_k delta_k) * prod_i x_i(delta)`,  `x_i = (1/2) sum_k delta_k a_ik`.
//!
//! Consecutive sign vectors differ in one column (binary-reflected Gray code),
//! so each term costs one column update of `x` and an `n`-fold product.
//! For `n >= 12` the sign vectors are split into 8 SIMD lanes that share the
//! low (Gray-code) columns and differ in three higher columns, so one vector
//! instruction advances eight terms; higher columns again split the work into
//! blocks that run on all cores and restart `x` from scratch, which bounds the
//! rounding error a long Gray-code walk would accumulate. The instruction set
//! (AVX-512, AVX2+FMA, or portable code) is chosen at run time.
//!
//! Rectangular `r x c` matrices (`r <= c`) follow Definition 1 (the sum over
//! injective maps from rows to columns) via Lemma 2: `per(A) = per([A; 1]) / (c - r)!`;
//! a matrix with more rows than columns is transposed first. A 0 x 0 matrix
//! has permanent 1.

use nalgebra::DMatrix;
use rayon::prelude::*;

/// SIMD lanes: sign vectors evaluated together.
const LANES: usize = 8;
const LANE_BITS: usize = 3;
/// Smallest order that uses the lane kernel.
const LANE_MIN_N: usize = 12;
/// Smallest order that splits the work over threads.
const PARALLEL_MIN_N: usize = 18;
/// Gray-code columns walked inside one block (at most).
const MAX_INNER_BITS: usize = 10;

/// The permanent of any real matrix (Definition 1; square by Algorithm 2).
pub fn permanent(a: &DMatrix<f64>) -> f64 {
    let (r, c) = a.shape();
    if r > c {
        return permanent(&a.transpose());
    }
    if r == c {
        return permanent_square(a.as_slice(), r);
    }
    if r == 0 {
        return 1.0;
    }
    // Lemma 2: pad with c - r rows of ones; the padding contributes (c - r)!.
    let mut padded = DMatrix::from_element(c, c, 1.0);
    padded.view_mut((0, 0), (r, c)).copy_from(a);
    let fact: f64 = (1..=c - r).map(|k| k as f64).product();
    permanent_square(padded.as_slice(), c) / fact
}

/// The natural logarithm of the permanent of a non-negative matrix, computed
/// on a row- and column-balanced copy so that entries of any magnitude
/// (1e-300 or 1e300) neither under- nor overflow: for square matrices
/// `per(D_r A D_c) = prod(d_r) prod(d_c) per(A)` exactly (paper Sec. IV, scaling).
/// Returns `-inf` when the permanent is zero.
pub fn log_permanent(a: &DMatrix<f64>) -> f64 {
    let (r, c) = a.shape();
    if r > c {
        return log_permanent(&a.transpose());
    }
    if r < c {
        let mut padded = DMatrix::from_element(c, c, 1.0);
        padded.view_mut((0, 0), (r, c)).copy_from(a);
        let log_fact: f64 = (1..=c - r).map(|k| (k as f64).ln()).sum();
        return log_permanent(&padded) - log_fact;
    }
    let n = r;
    let mut m = a.clone();
    let mut log_scale = 0.0;
    for _ in 0..3 {
        for i in 0..n {
            let max = m.row(i).max();
            if !(max > 0.0) {
                return f64::NEG_INFINITY;
            }
            m.row_mut(i).scale_mut(1.0 / max);
            log_scale += max.ln();
        }
        for j in 0..n {
            let max = m.column(j).max();
            if !(max > 0.0) {
                return f64::NEG_INFINITY;
            }
            m.column_mut(j).scale_mut(1.0 / max);
            log_scale += max.ln();
        }
    }
    let p = permanent_square(m.as_slice(), n);
    if p > 0.0 { p.ln() + log_scale } else { f64::NEG_INFINITY }
}

/// Permanent of the `n x n` matrix stored column-major in `a`.
fn permanent_square(a: &[f64], n: usize) -> f64 {
    debug_assert_eq!(a.len(), n * n);
    match n {
        0 => 1.0,
        1 => a[0],
        2 => a[0] * a[3] + a[1] * a[2],
        _ if n < LANE_MIN_N => glynn_scalar(a, n),
        _ => glynn_lanes(a, n),
    }
}

/// Algorithm 2 as printed in the paper (and `docs/model.md`), for small `n`.
fn glynn_scalar(a: &[f64], n: usize) -> f64 {
    let col = |j: usize| &a[j * n..(j + 1) * n];
    // x_i = A(i, n) - (1/2) sum_j A(i, j): all free columns start with delta = -1.
    let mut x: Vec<f64> = (0..n)
        .map(|i| a[(n - 1) * n + i] - 0.5 * (0..n).map(|j| a[j * n + i]).sum::<f64>())
        .collect();
    let mut sign = -1.0;
    let mut p = sign * x.iter().product::<f64>();
    let mut g: u64 = 0;
    for k in 1u64..(1u64 << (n - 1)) {
        let j = k.trailing_zeros() as usize;
        g ^= 1 << j;
        sign = -sign;
        let c = col(j);
        if g & (1 << j) != 0 {
            x.iter_mut().zip(c).for_each(|(x, c)| *x += c);
        } else {
            x.iter_mut().zip(c).for_each(|(x, c)| *x -= c);
        }
        p += sign * x.iter().product::<f64>();
    }
    let parity = if n % 2 == 0 { 1.0 } else { -1.0 };
    2.0 * parity * p
}

/// Work layout of the lane kernel for an `n x n` matrix.
struct LanePlan<'a> {
    n: usize,
    /// Columns, column-major, and their negations.
    plus: &'a [f64],
    minus: Vec<f64>,
    inner_bits: usize,
}

fn glynn_lanes(a: &[f64], n: usize) -> f64 {
    let free = n - 1; // delta of the last column is fixed to +1
    let upper = free - LANE_BITS; // bits above the lanes' three
    let inner_bits = upper.min(MAX_INNER_BITS);
    let block_bits = upper - inner_bits;
    let plan = LanePlan { n, plus: a, minus: a.iter().map(|v| -v).collect(), inner_bits };
    let blocks = 1usize << block_bits;
    let sum = if n >= PARALLEL_MIN_N && blocks > 1 {
        // Fixed-order reduction: the result does not depend on the thread count.
        let parts: Vec<f64> = (0..blocks).into_par_iter().map(|b| run_block(&plan, b)).collect();
        parts.iter().sum::<f64>()
    } else {
        (0..blocks).map(|b| run_block(&plan, b)).sum::<f64>()
    };
    2.0 * sum
}

fn run_block(plan: &LanePlan, block: usize) -> f64 {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports AVX-512F, checked just above.
            return unsafe { block_avx512(plan, block) };
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
            // SAFETY: the CPU supports AVX2 and FMA, checked just above.
            return unsafe { block_avx2(plan, block) };
        }
    }
    block_kernel::<[f64; LANES]>(plan, block)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn block_avx512(plan: &LanePlan, block: usize) -> f64 {
    block_kernel::<simd::Avx512>(plan, block)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn block_avx2(plan: &LanePlan, block: usize) -> f64 {
    block_kernel::<simd::Avx2>(plan, block)
}

/// Eight f64 lanes: the operations the kernel needs.
trait Lanes: Copy {
    fn splat(x: f64) -> Self;
    fn from_array(a: [f64; LANES]) -> Self;
    fn to_array(self) -> [f64; LANES];
    fn add(self, o: Self) -> Self;
    fn sub(self, o: Self) -> Self;
    fn mul(self, o: Self) -> Self;
}

impl Lanes for [f64; LANES] {
    #[inline(always)]
    fn splat(x: f64) -> Self {
        [x; LANES]
    }
    #[inline(always)]
    fn from_array(a: [f64; LANES]) -> Self {
        a
    }
    #[inline(always)]
    fn to_array(self) -> [f64; LANES] {
        self
    }
    #[inline(always)]
    fn add(self, o: Self) -> Self {
        std::array::from_fn(|l| self[l] + o[l])
    }
    #[inline(always)]
    fn sub(self, o: Self) -> Self {
        std::array::from_fn(|l| self[l] - o[l])
    }
    #[inline(always)]
    fn mul(self, o: Self) -> Self {
        std::array::from_fn(|l| self[l] * o[l])
    }
}

/// x86-64 vector types for the kernel. Their methods are only reached from
/// `block_avx512` / `block_avx2`, which run after the CPU was checked for the
/// instruction set, and are inlined into them.
#[cfg(target_arch = "x86_64")]
mod simd {
    use super::{LANES, Lanes};
    use std::arch::x86_64::*;

    #[derive(Clone, Copy)]
    pub(super) struct Avx512(__m512d);

    // SAFETY (every block below): reached only on CPUs with AVX-512F (see the
    // module doc); loads and stores touch exactly the 8 f64 of `a`.
    impl Lanes for Avx512 {
        #[inline(always)]
        fn splat(x: f64) -> Self {
            Self(unsafe { _mm512_set1_pd(x) })
        }
        #[inline(always)]
        fn from_array(a: [f64; LANES]) -> Self {
            Self(unsafe { _mm512_loadu_pd(a.as_ptr()) })
        }
        #[inline(always)]
        fn to_array(self) -> [f64; LANES] {
            let mut a = [0.0; LANES];
            unsafe { _mm512_storeu_pd(a.as_mut_ptr(), self.0) };
            a
        }
        #[inline(always)]
        fn add(self, o: Self) -> Self {
            Self(unsafe { _mm512_add_pd(self.0, o.0) })
        }
        #[inline(always)]
        fn sub(self, o: Self) -> Self {
            Self(unsafe { _mm512_sub_pd(self.0, o.0) })
        }
        #[inline(always)]
        fn mul(self, o: Self) -> Self {
            Self(unsafe { _mm512_mul_pd(self.0, o.0) })
        }
    }

    #[derive(Clone, Copy)]
    pub(super) struct Avx2(__m256d, __m256d);

    // SAFETY (every block below): reached only on CPUs with AVX2 and FMA (see
    // the module doc); loads and stores touch exactly the 8 f64 of `a`.
    impl Lanes for Avx2 {
        #[inline(always)]
        fn splat(x: f64) -> Self {
            unsafe { Self(_mm256_set1_pd(x), _mm256_set1_pd(x)) }
        }
        #[inline(always)]
        fn from_array(a: [f64; LANES]) -> Self {
            unsafe { Self(_mm256_loadu_pd(a.as_ptr()), _mm256_loadu_pd(a.as_ptr().add(4))) }
        }
        #[inline(always)]
        fn to_array(self) -> [f64; LANES] {
            let mut a = [0.0; LANES];
            unsafe {
                _mm256_storeu_pd(a.as_mut_ptr(), self.0);
                _mm256_storeu_pd(a.as_mut_ptr().add(4), self.1);
            }
            a
        }
        #[inline(always)]
        fn add(self, o: Self) -> Self {
            unsafe { Self(_mm256_add_pd(self.0, o.0), _mm256_add_pd(self.1, o.1)) }
        }
        #[inline(always)]
        fn sub(self, o: Self) -> Self {
            unsafe { Self(_mm256_sub_pd(self.0, o.0), _mm256_sub_pd(self.1, o.1)) }
        }
        #[inline(always)]
        fn mul(self, o: Self) -> Self {
            unsafe { Self(_mm256_mul_pd(self.0, o.0), _mm256_mul_pd(self.1, o.1)) }
        }
    }
}

/// Sum over the `LANES * 2^inner_bits` sign vectors of one block of
/// `(prod_k delta_k) prod_i x_i`. Columns `0..inner_bits` follow the Gray
/// code (starting at delta = -1); the next three columns pick the lane, the
/// columns above them the block (bit 0 -> delta = +1, bit 1 -> delta = -1).
#[inline(always)]
fn block_kernel<V: Lanes>(plan: &LanePlan, block: usize) -> f64 {
    // Fixed sizes let the compiler keep `x` in vector registers.
    macro_rules! fixed {
        ($($n:literal)*) => {
            match plan.n {
                $($n => block_kernel_with::<V, [V; $n]>(plan, block, [V::splat(0.0); $n]),)*
                _ => block_kernel_with::<V, Vec<V>>(plan, block, vec![V::splat(0.0); plan.n]),
            }
        };
    }
    fixed!(12 13 14 15 16 17 18 19 20 21 22 23 24 25 26 27 28)
}

#[inline(always)]
fn block_kernel_with<V: Lanes, X: AsMut<[V]>>(plan: &LanePlan, block: usize, mut storage: X) -> f64 {
    let x = storage.as_mut();
    let n = x.len();
    let ib = plan.inner_bits;
    let a = plan.plus;
    let mut x0 = vec![[0.0f64; LANES]; n];
    let mut lane_sign = [1.0f64; LANES];
    for (l, sign) in lane_sign.iter_mut().enumerate() {
        let upper = l | (block << LANE_BITS);
        let mut s = 1.0;
        for j in 0..n {
            let delta = if j == n - 1 {
                1.0
            } else if j < ib {
                -1.0
            } else if (upper >> (j - ib)) & 1 == 0 {
                1.0
            } else {
                -1.0
            };
            s *= delta;
            for (i, xi) in x0.iter_mut().enumerate() {
                xi[l] += 0.5 * delta * a[j * n + i];
            }
        }
        *sign = s;
    }
    for (xv, xi) in x.iter_mut().zip(&x0) {
        *xv = V::from_array(*xi);
    }
    let one = V::splat(1.0);
    let zero = V::splat(0.0);
    let (mut acc, mut comp) = (zero, zero);
    // acc += (+-) p0 * p1 with Kahan compensation (the terms alternate in sign).
    let mut kahan_add = |plus: bool, p0: V, p1: V| {
        let t = p0.mul(p1);
        let y = if plus { t.sub(comp) } else { zero.sub(t).sub(comp) };
        let s = acc.add(y);
        comp = s.sub(acc).sub(y);
        acc = s;
    };
    let (mut p0, mut p1) = (one, one);
    for (i, xi) in x.iter().enumerate() {
        if i % 2 == 0 { p0 = p0.mul(*xi) } else { p1 = p1.mul(*xi) }
    }
    kahan_add(true, p0, p1);
    let mut gray: u64 = 0;
    for k in 1u64..(1u64 << ib) {
        let j = k.trailing_zeros() as usize;
        gray ^= 1 << j;
        let col = if gray & (1 << j) != 0 { &plan.plus[j * n..(j + 1) * n] } else { &plan.minus[j * n..(j + 1) * n] };
        // Update x by the flipped column and multiply it out in the same pass,
        // with two partial products to halve the multiply dependency chain.
        let (mut p0, mut p1) = (one, one);
        for (xs, cs) in x.chunks_exact_mut(2).zip(col.chunks_exact(2)) {
            xs[0] = xs[0].add(V::splat(cs[0]));
            p0 = p0.mul(xs[0]);
            xs[1] = xs[1].add(V::splat(cs[1]));
            p1 = p1.mul(xs[1]);
        }
        if n % 2 == 1 {
            x[n - 1] = x[n - 1].add(V::splat(col[n - 1]));
            p0 = p0.mul(x[n - 1]);
        }
        kahan_add(k % 2 == 0, p0, p1);
    }
    let acc = acc.to_array();
    (0..LANES).map(|l| lane_sign[l] * acc[l]).sum()
}

/// Reference: the permanent as the sum over all `n!` permutations (tests only).
#[cfg(test)]
pub(crate) fn permanent_by_permutations(a: &DMatrix<f64>) -> f64 {
    fn rec(a: &DMatrix<f64>, row: usize, used: &mut Vec<bool>, acc: f64) -> f64 {
        if row == a.nrows() {
            return acc;
        }
        let mut s = 0.0;
        for j in 0..a.ncols() {
            if !used[j] {
                used[j] = true;
                s += rec(a, row + 1, used, acc * a[(row, j)]);
                used[j] = false;
            }
        }
        s
    }
    rec(a, 0, &mut vec![false; a.ncols()], 1.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng, rngs::StdRng};

    fn random(rng: &mut StdRng, r: usize, c: usize, lo: f64, hi: f64) -> DMatrix<f64> {
        DMatrix::from_fn(r, c, |_, _| rng.random_range(lo..hi))
    }

    fn rel(a: f64, b: f64) -> f64 {
        (a - b).abs() / b.abs().max(f64::MIN_POSITIVE)
    }

    #[test]
    fn empty_and_tiny() {
        assert_eq!(permanent(&DMatrix::zeros(0, 0)), 1.0);
        assert_eq!(permanent(&DMatrix::from_element(1, 1, 3.5)), 3.5);
        assert_eq!(permanent(&DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 3.0, 4.0])), 10.0);
        assert_eq!(permanent(&DMatrix::zeros(0, 3)), 1.0);
    }

    #[test]
    fn equals_the_sum_over_permutations_up_to_8() {
        let mut rng = StdRng::seed_from_u64(1);
        for n in 1..=8 {
            for _ in 0..5 {
                let a = random(&mut rng, n, n, -1.0, 2.0);
                let (p, q) = (permanent(&a), permanent_by_permutations(&a));
                assert!((p - q).abs() <= 1e-12 * q.abs().max(1.0), "n={n}: {p} vs {q}");
            }
        }
    }

    #[test]
    fn identity_ones_and_permutation_invariance() {
        let mut rng = StdRng::seed_from_u64(2);
        for n in 1..=16 {
            assert!((permanent(&DMatrix::identity(n, n)) - 1.0).abs() < 1e-12, "per(I_{n})");
            let fact: f64 = (1..=n).map(|k| k as f64).product();
            let p = permanent(&DMatrix::from_element(n, n, 1.0));
            assert!(rel(p, fact) < 1e-12, "per(ones({n})) = {p}, expected {fact}");
            let a = random(&mut rng, n, n, 0.0, 1.0);
            let p = permanent(&a);
            let mut b = a.clone();
            b.swap_rows(0, n - 1);
            if n > 2 {
                b.swap_columns(1, n - 2);
            }
            assert!(rel(permanent(&b), p) < 1e-12, "n={n}");
            assert!(rel(permanent(&a.transpose()), p) < 1e-12, "n={n} transpose");
        }
    }

    /// Definition 1: the sum over injective maps rows -> columns.
    fn rectangular_by_definition(a: &DMatrix<f64>) -> f64 {
        fn rec(a: &DMatrix<f64>, row: usize, used: &mut Vec<bool>) -> f64 {
            if row == a.nrows() {
                return 1.0;
            }
            let mut s = 0.0;
            for j in 0..a.ncols() {
                if !used[j] {
                    used[j] = true;
                    s += a[(row, j)] * rec(a, row + 1, used);
                    used[j] = false;
                }
            }
            s
        }
        let t;
        let a = if a.nrows() > a.ncols() {
            t = a.transpose();
            &t
        } else {
            a
        };
        rec(a, 0, &mut vec![false; a.ncols()])
    }

    #[test]
    fn rectangular_follows_definition_1() {
        let mut rng = StdRng::seed_from_u64(3);
        for (r, c) in [(1, 3), (2, 5), (3, 4), (4, 7), (5, 2), (6, 3), (3, 8)] {
            let a = random(&mut rng, r, c, 0.0, 2.0);
            let (p, q) = (permanent(&a), rectangular_by_definition(&a));
            assert!(rel(p, q) < 1e-12, "{r}x{c}: {p} vs {q}");
            assert!((log_permanent(&a) - q.ln()).abs() < 1e-12, "{r}x{c} log");
        }
    }

    #[test]
    fn log_permanent_survives_extreme_scales() {
        let mut rng = StdRng::seed_from_u64(4);
        for n in [3, 7, 13] {
            let a = random(&mut rng, n, n, 0.1, 1.0);
            let reference = permanent(&a).ln();
            // Scale rows by 1e-120 and columns by 1e+90: a plain permanent under/overflows.
            let mut b = a.clone();
            let mut shift = 0.0;
            for i in 0..n {
                let f = if i % 2 == 0 { 1e-120 } else { 1e-200 };
                b.row_mut(i).scale_mut(f);
                shift += f.ln();
            }
            assert_eq!(permanent(&b), 0.0, "the unbalanced permanent underflows");
            let got = log_permanent(&b) - shift;
            assert!((got - reference).abs() < 1e-10, "n={n}: {got} vs {reference}");
        }
        let mut z = DMatrix::from_element(4, 4, 1.0);
        z.row_mut(2).fill(0.0);
        assert_eq!(log_permanent(&z), f64::NEG_INFINITY);
    }

    /// Exact permanent of an integer matrix by Ryser's formula in wrapping
    /// 128-bit arithmetic: exact whenever |per| < 2^127.
    fn exact_integer_permanent(a: &[i64], n: usize) -> i128 {
        let mut row_sums = vec![0i128; n];
        let mut total: i128 = 0;
        let mut gray: u64 = 0;
        for k in 1u64..(1u64 << n) {
            let j = k.trailing_zeros() as usize;
            gray ^= 1 << j;
            let add = gray & (1 << j) != 0;
            for i in 0..n {
                let v = a[i * n + j] as i128;
                row_sums[i] = if add { row_sums[i].wrapping_add(v) } else { row_sums[i].wrapping_sub(v) };
            }
            let prod = row_sums.iter().fold(1i128, |p, &s| p.wrapping_mul(s));
            let odd = gray.count_ones() % 2 == 1;
            total = if odd { total.wrapping_sub(prod) } else { total.wrapping_add(prod) };
        }
        if n % 2 == 1 { total.wrapping_neg() } else { total }
    }

    #[test]
    fn lane_kernel_matches_exact_arithmetic_for_every_order_12_to_19() {
        let mut rng = StdRng::seed_from_u64(6);
        for n in 12usize..=19 {
            let ints: Vec<i64> = (0..n * n).map(|_| rng.random_range(0..=3)).collect();
            let exact = exact_integer_permanent(&ints, n) as f64;
            let a = DMatrix::from_fn(n, n, |i, j| ints[i * n + j] as f64);
            let err = rel(permanent(&a), exact);
            assert!(err < 1e-12, "n={n}: relative error {err:e}");
        }
    }

    #[test]
    fn keeps_1e12_precision_at_n_20_to_24_against_exact_arithmetic() {
        let mut rng = StdRng::seed_from_u64(5);
        for n in [20usize, 21, 22, 23, 24] {
            let ints: Vec<i64> = (0..n * n).map(|_| rng.random_range(1..=3)).collect();
            let exact = exact_integer_permanent(&ints, n);
            assert!(exact > 0);
            // Scale rows and columns by non-integer factors: per scales by their product.
            let rs: Vec<f64> = (0..n).map(|i| 0.5 + (i as f64) / 17.0).collect();
            let cs: Vec<f64> = (0..n).map(|j| 1.3 - (j as f64) / 41.0).collect();
            let a = DMatrix::from_fn(n, n, |i, j| ints[i * n + j] as f64 * rs[i] * cs[j]);
            let expected = (exact as f64) * rs.iter().product::<f64>() * cs.iter().product::<f64>();
            let got = permanent(&a);
            let err = rel(got, expected);
            eprintln!("n={n}: relative error {err:e}");
            assert!(err < 1e-12, "n={n}: relative error {err:e}");
        }
    }
}
