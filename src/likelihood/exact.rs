//! Exact sum of eq. (8) over all partial matchings, by dynamic programming
//! over subsets of the smaller side (beyond the paper; see
//! `docs/model.md`, "Beyond the paper").
//!
//! For an `R x C` block with `C <= R` (swap the roles otherwise), walk the
//! rows ("outer") one at a time and keep `f[S]`, the weight of all ways to
//! explain the rows so far with exactly the columns in `S` matched:
//!
//! `f'[S] = f[S] u_o + sum_{c in S} f[S \ {c}] w_oc`,   `sum = sum_S f[S] prod_{c not in S} v_c`.
//!
//! That is `R * C * 2^(C-1)` multiply-adds, with no padding and no division by
//! `1 - p_d` or `lambda`, so `p_d = 1` and `lambda = 0` are handled. Inputs are
//! the scaled factors (entries in [0, 1]); `f` is rescaled whenever its
//! maximum leaves [1e-100, 1e100] (checked after every outer element).

use super::scaled::LogAccumulator;
use crate::permanent::Kernel;

/// One block of the association problem: miss weights `u` (rows = objects),
/// clutter weights `v` (columns = detections), match weights `w` row-major.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Block<'a> {
    pub u: &'a [f64],
    pub v: &'a [f64],
    pub w: &'a [f64],
}

impl Block<'_> {
    pub(crate) fn rows(&self) -> usize {
        self.u.len()
    }
    pub(crate) fn cols(&self) -> usize {
        self.v.len()
    }
    /// `min(R, C)`: the exponent of the exact method's cost.
    pub(crate) fn min_side(&self) -> usize {
        self.rows().min(self.cols())
    }
}

/// Largest smaller side the exact method accepts (2^24 states: three buffers of 128 MiB).
pub(crate) const MAX_MIN_SIDE: usize = 24;

/// Reusable buffers for the dynamic programme.
#[derive(Clone, Debug, Default)]
pub(crate) struct DpBuffers {
    f: Vec<f64>,
    g: Vec<f64>,
    clutter_products: Vec<f64>,
    outer_weights: Vec<f64>,
}

/// The block seen from its outer (iterated) side.
struct Oriented<'a> {
    block: Block<'a>,
    transposed: bool,
}

impl Oriented<'_> {
    fn new(block: Block<'_>) -> Oriented<'_> {
        Oriented { transposed: block.cols() > block.rows(), block }
    }
    fn outer(&self) -> usize {
        if self.transposed { self.block.cols() } else { self.block.rows() }
    }
    fn inner(&self) -> usize {
        if self.transposed { self.block.rows() } else { self.block.cols() }
    }
    fn outer_alone(&self, o: usize) -> f64 {
        if self.transposed { self.block.v[o] } else { self.block.u[o] }
    }
    fn inner_alone(&self, k: usize) -> f64 {
        if self.transposed { self.block.u[k] } else { self.block.v[k] }
    }
    fn weight(&self, o: usize, k: usize) -> f64 {
        let c = self.block.cols();
        if self.transposed { self.block.w[k * c + o] } else { self.block.w[o * c + k] }
    }
}

/// Runs the forward recursion over every outer element except `skip`,
/// leaving `f` in `buf.f`; returns the log of the factor taken out by
/// rescaling (`-inf` when every state is zero). Compiled for AVX-512 and
/// AVX2 as well, on the instruction set of the permanent's kernel
/// ([`Kernel::best`]: timed, or named by `SEMLOC_KERNEL`); the same bits on
/// each (nothing is fused or reordered).
fn forward(b: &Oriented, skip: Option<usize>, buf: &mut DpBuffers) -> f64 {
    match Kernel::best() {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `Kernel::best` is a kernel this CPU supports (AVX-512F).
        Kernel::Avx512 => unsafe { forward_avx512(b, skip, buf) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above (AVX2 and FMA).
        Kernel::Avx2 => unsafe { forward_avx2(b, skip, buf) },
        _ => forward_impl(b, skip, buf),
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn forward_avx512(b: &Oriented, skip: Option<usize>, buf: &mut DpBuffers) -> f64 {
    forward_impl(b, skip, buf)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn forward_avx2(b: &Oriented, skip: Option<usize>, buf: &mut DpBuffers) -> f64 {
    forward_impl(b, skip, buf)
}

/// The recursion written so that every inner loop runs over contiguous
/// slices (and vectorises): `g = u_o f`, then for each inner element `k` the
/// states containing `k` (upper halves of blocks of `2^(k+1)`) gain
/// `w_ok` times the matching states without it.
#[inline(always)]
fn forward_impl(b: &Oriented, skip: Option<usize>, buf: &mut DpBuffers) -> f64 {
    let inner = b.inner();
    let size = 1usize << inner;
    let DpBuffers { f, g, outer_weights: w, .. } = buf;
    f.clear();
    f.resize(size, 0.0);
    f[0] = 1.0;
    g.resize(size, 0.0);
    w.resize(inner, 0.0);
    let mut log_extra = 0.0;
    for o in (0..b.outer()).filter(|&o| Some(o) != skip) {
        let uo = b.outer_alone(o);
        for (k, wk) in w.iter_mut().enumerate() {
            *wk = b.weight(o, k);
        }
        let first_k = if inner >= 3 {
            // The three lowest elements as one unrolled map per aligned block
            // of 8 states (their halves are too short to vectorise).
            let (w0, w1, w2) = (w[0], w[1], w[2]);
            for (fb, gb) in f.chunks_exact(8).zip(g.chunks_exact_mut(8)) {
                let f: &[f64; 8] = fb.try_into().expect("chunks of 8");
                gb[0] = f[0] * uo;
                gb[1] = f[1] * uo + f[0] * w0;
                gb[2] = f[2] * uo + f[0] * w1;
                gb[3] = f[3] * uo + f[2] * w0 + f[1] * w1;
                gb[4] = f[4] * uo + f[0] * w2;
                gb[5] = f[5] * uo + f[4] * w0 + f[1] * w2;
                gb[6] = f[6] * uo + f[4] * w1 + f[2] * w2;
                gb[7] = f[7] * uo + f[6] * w0 + f[5] * w1 + f[3] * w2;
            }
            3
        } else {
            for (gs, fs) in g.iter_mut().zip(f.iter()) {
                *gs = fs * uo;
            }
            0
        };
        for (k, &wk) in w.iter().enumerate().skip(first_k) {
            if wk == 0.0 {
                continue;
            }
            let half = 1usize << k;
            for (fb, gb) in f.chunks_exact(2 * half).zip(g.chunks_exact_mut(2 * half)) {
                for (gs, fs) in gb[half..].iter_mut().zip(&fb[..half]) {
                    *gs += fs * wk;
                }
            }
        }
        std::mem::swap(f, g);
        {
            let max = lane_max(f);
            if max == 0.0 {
                return f64::NEG_INFINITY;
            }
            if !(1e-100..=1e100).contains(&max) {
                let inv = 1.0 / max;
                f.iter_mut().for_each(|x| *x *= inv);
                log_extra += max.ln();
            }
        }
    }
    log_extra
}

/// Maximum of non-negative values, in a form that vectorises.
#[inline(always)]
fn lane_max(xs: &[f64]) -> f64 {
    let mut m = [0.0f64; 8];
    let mut chunks = xs.chunks_exact(8);
    for c in &mut chunks {
        for l in 0..8 {
            m[l] = if c[l] > m[l] { c[l] } else { m[l] };
        }
    }
    chunks.remainder().iter().chain(&m).fold(0.0, |a, &b| if b > a { b } else { a })
}

/// `P[T] = prod_{k in T} v_k` over subsets of the inner side.
fn fill_clutter_products(b: &Oriented, buf: &mut DpBuffers) {
    let size = 1usize << b.inner();
    let p = &mut buf.clutter_products;
    p.clear();
    p.resize(size, 1.0);
    for t in 1..size {
        let k = t.trailing_zeros() as usize;
        p[t] = p[t & (t - 1)] * b.inner_alone(k);
    }
}

/// Multiplies the sum over partial matchings of the block into `acc`.
pub(crate) fn matching_sum(block: Block, buf: &mut DpBuffers, acc: &mut LogAccumulator) {
    let b = Oriented::new(block);
    if b.inner() <= SMALL_INNER {
        return small_matching_sum(&b, acc);
    }
    let log_extra = forward(&b, None, buf);
    if log_extra == f64::NEG_INFINITY {
        return acc.mul(0.0);
    }
    fill_clutter_products(&b, buf);
    let full = (1usize << b.inner()) - 1;
    let total: f64 = buf.f.iter().enumerate().map(|(s, &fs)| fs * buf.clutter_products[full ^ s]).sum();
    combine(&b, &buf.f, total, log_extra, acc);
}

/// `acc *= total * exp(log_extra)`; when `total` underflowed although some
/// state is non-zero (tiny clutter weights times small states), recomputes
/// `sum_S f[S] prod_{k not in S} v_k` with logarithms.
fn combine(b: &Oriented, f: &[f64], total: f64, log_extra: f64, acc: &mut LogAccumulator) {
    if total == 0.0 && f.iter().any(|&x| x > 0.0) {
        let full = f.len() - 1;
        let log_v: Vec<f64> = (0..b.inner()).map(|k| b.inner_alone(k).ln()).collect();
        let logs: Vec<f64> = f
            .iter()
            .enumerate()
            .map(|(s, &fs)| {
                let free = full ^ s;
                fs.ln() + (0..b.inner()).filter(|k| free & (1 << k) != 0).map(|k| log_v[k]).sum::<f64>()
            })
            .collect();
        acc.add_log(super::reference::log_sum_exp(&logs) + log_extra);
        return;
    }
    acc.mul(total);
    acc.add_log(log_extra);
}

/// Largest inner side handled on the stack by `small_matching_sum`.
const SMALL_INNER: usize = 4;

/// The same recursion for at most 16 states, in place on the stack (states
/// updated in decreasing order so `f[S \ {k}]` is still the previous row's).
fn small_matching_sum(b: &Oriented, acc: &mut LogAccumulator) {
    let inner = b.inner();
    let size = 1usize << inner;
    let mut f = [0.0f64; 1 << SMALL_INNER];
    let mut w = [0.0f64; SMALL_INNER];
    f[0] = 1.0;
    let mut log_extra = 0.0;
    for o in 0..b.outer() {
        let uo = b.outer_alone(o);
        for (k, wk) in w.iter_mut().enumerate().take(inner) {
            *wk = b.weight(o, k);
        }
        let mut max = 0.0f64;
        for s in (0..size).rev() {
            let mut acc = f[s] * uo;
            let mut bits = s;
            while bits != 0 {
                let k = bits.trailing_zeros() as usize;
                acc += f[s ^ (1 << k)] * w[k];
                bits &= bits - 1;
            }
            f[s] = acc;
            max = if acc > max { acc } else { max };
        }
        if !(1e-100..=1e100).contains(&max) {
            if max == 0.0 {
                return acc.mul(0.0);
            }
            let inv = 1.0 / max;
            f[..size].iter_mut().for_each(|x| *x *= inv);
            log_extra += max.ln();
        }
    }
    // sum_S f[S] prod_{k not in S} v_k, building the products on the way.
    let mut products = [1.0f64; 1 << SMALL_INNER];
    for t in 1..size {
        products[t] = products[t & (t - 1)] * b.inner_alone(t.trailing_zeros() as usize);
    }
    let full = size - 1;
    let total: f64 = (0..size).map(|s| f[s] * products[full ^ s]).sum();
    combine(b, &f[..size], total, log_extra, acc);
}

/// Exact association marginals of one block: `assoc[i * C + j]` = P(object i
/// produced detection j), `missed[i]`, `clutter[j]` (all written, in block order).
/// One forward pass per outer element with that element left out.
/// Returns false when the block's sum is zero (no feasible matching).
pub(crate) fn marginals(
    block: Block,
    buf: &mut DpBuffers,
    assoc: &mut [f64],
    missed: &mut [f64],
    clutter: &mut [f64],
) -> bool {
    let b = Oriented::new(block);
    let (outer, inner) = (b.outer(), b.inner());
    let full = (1usize << inner) - 1;
    let cols = block.cols();
    let mut inner_taken = vec![0.0; inner];
    let mut options = vec![0.0; inner + 1];
    fill_clutter_products(&b, buf);
    let products = std::mem::take(&mut buf.clutter_products);
    for o in 0..outer {
        let log_extra = forward(&b, Some(o), buf);
        options.iter_mut().for_each(|x| *x = 0.0);
        if log_extra != f64::NEG_INFINITY {
            let f = &buf.f;
            let mut alone = 0.0;
            for (s, &fs) in f.iter().enumerate() {
                if fs == 0.0 {
                    continue;
                }
                alone += fs * products[full ^ s];
                let mut free = full ^ s;
                while free != 0 {
                    let k = free.trailing_zeros() as usize;
                    options[k] += fs * products[full ^ s ^ (1 << k)];
                    free &= free - 1;
                }
            }
            options[inner] = alone * b.outer_alone(o);
            for (k, option) in options[..inner].iter_mut().enumerate() {
                *option *= b.weight(o, k);
            }
        }
        let total: f64 = options.iter().sum();
        if !(total > 0.0) {
            buf.clutter_products = products;
            return false;
        }
        let norm = 1.0 / total;
        for k in 0..inner {
            let p = options[k] * norm;
            inner_taken[k] += p;
            if b.transposed {
                assoc[k * cols + o] = p;
            } else {
                assoc[o * cols + k] = p;
            }
        }
        let alone = options[inner] * norm;
        if b.transposed { clutter[o] = alone } else { missed[o] = alone }
    }
    for (k, taken) in inner_taken.iter().enumerate() {
        let alone = (1.0 - taken).max(0.0);
        if b.transposed { missed[k] = alone } else { clutter[k] = alone }
    }
    buf.clutter_products = products;
    true
}
