//! The matrix permanent, paper Definition 1 and Algorithm 2.
//!
//! Square matrices use Glynn's formula with a Gray code, which is Algorithm
//! 2 of the paper (the Nijenhuis-Wilf form of Ryser's formula):
//!
//! `per(A) = 2 * sum over delta in {+-1}^n with delta_n = +1 of
//!           (prod_k delta_k) * prod_i x_i(delta)`,  `x_i = (1/2) sum_k delta_k a_ik`.
//!
//! Small orders walk the sign vectors in Gray-code order, one column update
//! and one `n`-fold product per term (`glynn_scalar`, the algorithm as
//! printed). From the order where a group of patterns fills the vector
//! registers, `kernel` tabulates the low columns and runs a SIMD kernel
//! (AVX-512F, AVX2 + FMA, NEON or portable code: the fastest this CPU runs,
//! timed at first use, [`Pick`]), on all cores from `kernel::PARALLEL_MIN_N`.
//! Every kernel and thread count gives the same bits.
//!
//! Rectangular `r x c` matrices (`r <= c`) follow Definition 1 (the sum over
//! injective maps from rows to columns) via Lemma 2: `per(A) = per([A; 1]) / (c - r)!`;
//! a matrix with more rows than columns is transposed first. A 0 x 0 matrix
//! has permanent 1.

mod kernel;

pub use kernel::{KERNEL_ENV, Kernel, KernelChoiceError, Pick, Threads};

use nalgebra::DMatrix;

/// The permanent of any real matrix (Definition 1; square by Algorithm 2),
/// with the fastest kernel of this CPU on all threads.
pub fn permanent(a: &DMatrix<f64>) -> f64 {
    permanent_with(a, Kernel::best(), Threads::All).expect("the best kernel is supported")
}

/// The permanent with a chosen kernel and threading; `None` when this CPU
/// cannot run `kernel` (see [`Kernel::supported`]).
pub fn permanent_with(a: &DMatrix<f64>, kernel: Kernel, threads: Threads) -> Option<f64> {
    if !kernel.supported() {
        return None;
    }
    let (r, c) = a.shape();
    if r > c {
        return permanent_with(&a.transpose(), kernel, threads);
    }
    if r == c {
        return Some(permanent_square(a.as_slice(), r, kernel, threads));
    }
    if r == 0 {
        return Some(1.0);
    }
    // Lemma 2: pad with c - r rows of ones; the padding contributes (c - r)!.
    let mut padded = DMatrix::from_element(c, c, 1.0);
    padded.view_mut((0, 0), (r, c)).copy_from(a);
    let fact: f64 = (1..=c - r).map(|k| k as f64).product();
    Some(permanent_square(padded.as_slice(), c, kernel, threads) / fact)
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
    let p = permanent_square(m.as_slice(), n, Kernel::best(), Threads::All);
    if p > 0.0 { p.ln() + log_scale } else { f64::NEG_INFINITY }
}

/// Permanent of the `n x n` matrix stored column-major in `a`.
fn permanent_square(a: &[f64], n: usize, kernel: Kernel, threads: Threads) -> f64 {
    debug_assert_eq!(a.len(), n * n);
    match n {
        0 => 1.0,
        1 => a[0],
        2 => a[0] * a[3] + a[1] * a[2],
        _ => match kernel::Plan::new(a, n) {
            Some(plan) => 2.0 * plan.half_permanent(kernel, threads),
            None => glynn_scalar(a, n),
        },
    }
}

/// Algorithm 2 as printed in the paper (and `docs/model.md`), for small `n`.
fn glynn_scalar(a: &[f64], n: usize) -> f64 {
    let col = |j: usize| &a[j * n..(j + 1) * n];
    // x_i = A(i, n) - (1/2) sum_j A(i, j): all free columns start with delta = -1.
    let mut x: Vec<f64> =
        (0..n).map(|i| a[(n - 1) * n + i] - 0.5 * (0..n).map(|j| a[j * n + i]).sum::<f64>()).collect();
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
    let parity = if n.is_multiple_of(2) { 1.0 } else { -1.0 };
    2.0 * parity * p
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

    /// The kernels this CPU can run (the portable one always).
    fn kernels() -> Vec<Kernel> {
        let ks: Vec<Kernel> = Kernel::ALL.into_iter().filter(|k| k.supported()).collect();
        assert!(ks.contains(&Kernel::Portable) && ks.contains(&Kernel::best()));
        eprintln!("kernels on this CPU: {ks:?}");
        ks
    }

    #[test]
    fn every_kernel_matches_exact_arithmetic_for_every_order_3_to_19() {
        let mut rng = StdRng::seed_from_u64(6);
        for n in 3usize..=19 {
            let ints: Vec<i64> = (0..n * n).map(|_| rng.random_range(0..=3)).collect();
            let exact = exact_integer_permanent(&ints, n) as f64;
            let a = DMatrix::from_fn(n, n, |i, j| ints[i * n + j] as f64);
            for kernel in kernels() {
                let one = permanent_with(&a, kernel, Threads::One).unwrap();
                let all = permanent_with(&a, kernel, Threads::All).unwrap();
                assert_eq!(one.to_bits(), all.to_bits(), "n={n} {kernel}: threads change the result");
                let err = rel(one, exact);
                assert!(err < 1e-12, "n={n} {kernel}: relative error {err:e}");
            }
        }
    }

    /// Mixed signs (cancellation): the error is relative to per(|A|), the
    /// scale of the terms.
    #[test]
    fn every_kernel_matches_exact_arithmetic_with_mixed_signs() {
        let mut rng = StdRng::seed_from_u64(9);
        for n in [9usize, 12, 15, 18, 21] {
            let ints: Vec<i64> = (0..n * n).map(|_| rng.random_range(-3..=3)).collect();
            let abs: Vec<i64> = ints.iter().map(|v| v.abs()).collect();
            let exact = exact_integer_permanent(&ints, n) as f64;
            let scale = exact_integer_permanent(&abs, n) as f64;
            let a = DMatrix::from_fn(n, n, |i, j| ints[i * n + j] as f64);
            for kernel in kernels() {
                let got = permanent_with(&a, kernel, Threads::All).unwrap();
                let err = (got - exact).abs() / scale;
                assert!(err < 1e-13, "n={n} {kernel}: {got} vs {exact}, error {err:e} of per(|A|)");
            }
        }
    }

    #[test]
    fn unsupported_kernels_are_refused() {
        for kernel in Kernel::ALL.into_iter().filter(|k| !k.supported()) {
            assert_eq!(permanent_with(&DMatrix::identity(3, 3), kernel, Threads::One), None);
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
            for kernel in kernels() {
                let got = permanent_with(&a, kernel, Threads::All).unwrap();
                let one = permanent_with(&a, kernel, Threads::One).unwrap();
                assert_eq!(got.to_bits(), one.to_bits(), "n={n} {kernel}: threads change the result");
                let err = rel(got, expected);
                eprintln!("n={n} {kernel}: relative error {err:e}");
                assert!(err < 1e-12, "n={n} {kernel}: relative error {err:e}");
            }
        }
    }
}
