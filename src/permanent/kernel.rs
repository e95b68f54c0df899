//! The vector kernel of Glynn's formula (paper Algorithm 2, `docs/model.md`),
//! and the choice of instruction set at run time.
//!
//! `per(A) = 2 * sum over delta in {+-1}^n, delta_n = +1, of
//!  (prod_k delta_k) * prod_i x_i(delta)`, `x_i = (1/2) sum_k delta_k a_ik`.
//!
//! The `n - 1` free signs are split in two. The low `b` columns are tabulated
//! once: `T[i][g] = (1/2) sum_{k < b} delta_k(g) a_ik` for all `2^b` patterns
//! `g` (bit 0 means `delta = +1`), at most 24 KiB, so it stays in L1. The other
//! columns make up `H_i`, which changes only between blocks of `2^b` terms
//! and follows a Gray code there (one column added or subtracted). A term is
//! then `(-1)^popcount(g) * s_H * prod_i (H_i + T[i][g])`: rows are the outer
//! loop, and a pass over `W` patterns `g` of a group is the inner one, so
//! each row costs one broadcast of `H_i`, and per vector of patterns one
//! load, one add and one multiply. The `W / lanes` products of a pass are
//! independent chains that stay in registers, which hides the multiply's latency, and
//! nothing is stored in the inner loop. Per term and row that is 2 flops, the
//! `2^(n-1) * 2n` of the arithmetic limit.
//!
//! One kernel source, compiled per instruction set (`#[target_feature]`):
//! AVX-512F (`W` = 64, eight zmm chains), AVX2 + FMA (32, eight ymm), NEON
//! on aarch64 (32, sixteen q registers) and portable code (16) that any
//! target's compiler vectorises. Blocks are grouped into chunks of at most
//! `2^CHUNK_BITS`; each chunk recomputes `H` from scratch (so a Gray-code walk
//! never drifts far) and keeps Kahan-compensated per-pattern-lane sums.
//! Chunks are the unit of parallel work, and their sums are added in chunk
//! order, so the result does not depend on the number of threads.
//!
//! Nor on the kernel: the table is laid out in groups of `GROUP` = 64
//! patterns for every kernel, a narrower one walks a group in `64 / W`
//! passes, and pattern `g` always lands in lane `g % 64` of the sums. The
//! products are taken in row order and nothing is fused (Rust contracts no
//! multiply-add), so AVX-512, AVX2, NEON and portable code add the same
//! numbers in the same order: the same bits on every CPU. Which kernel runs
//! is therefore a matter of speed only, and [`Pick`] times them.

use rayon::prelude::*;

/// An implementation of the permanent's inner loop for one instruction set.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kernel {
    /// Plain Rust the compiler vectorises for the target's baseline.
    Portable,
    /// x86-64 AVX2 and FMA: four f64 lanes.
    Avx2,
    /// x86-64 AVX-512F: eight f64 lanes.
    Avx512,
    /// aarch64 Advanced SIMD: two f64 lanes.
    Neon,
}

/// Whether the work of one permanent may be spread over the rayon threads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Threads {
    /// On the calling thread only.
    One,
    /// On all of rayon's threads, from the order where that pays.
    All,
}

impl Kernel {
    /// Every kernel, the widest first.
    pub const ALL: [Kernel; 4] = [Kernel::Avx512, Kernel::Avx2, Kernel::Neon, Kernel::Portable];

    pub fn name(self) -> &'static str {
        match self {
            Kernel::Portable => "portable",
            Kernel::Avx2 => "avx2+fma",
            Kernel::Avx512 => "avx512f",
            Kernel::Neon => "neon",
        }
    }

    /// f64 lanes of one vector register.
    pub fn lanes(self) -> usize {
        match self {
            Kernel::Portable | Kernel::Neon => 2,
            Kernel::Avx2 => 4,
            Kernel::Avx512 => 8,
        }
    }

    /// Whether this CPU can run the kernel.
    pub fn supported(self) -> bool {
        match self {
            Kernel::Portable => true,
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx2 => std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma"),
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx512 => std::arch::is_x86_feature_detected!("avx512f"),
            #[cfg(target_arch = "aarch64")]
            Kernel::Neon => std::arch::is_aarch64_feature_detected!("neon"),
            // the other instruction sets' kernels on this target
            _ => false,
        }
    }

    /// The kernel a name given by the user means: [`Kernel::name`], or
    /// `avx2` / `avx512` for short.
    pub fn from_name(name: &str) -> Option<Kernel> {
        match name.trim().to_ascii_lowercase().as_str() {
            "portable" => Some(Kernel::Portable),
            "avx2+fma" | "avx2" => Some(Kernel::Avx2),
            "avx512f" | "avx512" => Some(Kernel::Avx512),
            "neon" => Some(Kernel::Neon),
            _ => None,
        }
    }

    /// The kernel [`KERNEL_ENV`] names, if it is set: an error when it
    /// names no kernel, or one this CPU cannot run.
    pub fn from_env() -> Result<Option<Kernel>, KernelChoiceError> {
        let Some(value) = std::env::var_os(KERNEL_ENV) else {
            return Ok(None);
        };
        let value = value.to_string_lossy().into_owned();
        match Kernel::from_name(&value) {
            Some(kernel) if kernel.supported() => Ok(Some(kernel)),
            Some(kernel) => Err(KernelChoiceError::Unsupported { kernel }),
            None => Err(KernelChoiceError::Unknown { value }),
        }
    }

    /// The kernel every permanent and set likelihood uses, chosen once per
    /// process (see [`Pick`]).
    pub fn best() -> Kernel {
        Pick::get().kernel
    }
}

/// The environment variable naming the kernel to use in place of the timed
/// pick (`portable`, `avx2+fma`, `avx512f`, `neon`): for comparing kernels
/// and for the determinism tests. Every kernel gives the same bits.
pub const KERNEL_ENV: &str = "SEMLOC_KERNEL";

/// A [`KERNEL_ENV`] value that cannot be used.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum KernelChoiceError {
    #[error("{KERNEL_ENV}={value:?} names no kernel (portable, avx2+fma, avx512f, neon)")]
    Unknown { value: String },
    #[error("{KERNEL_ENV} names {kernel}, which this CPU cannot run")]
    Unsupported { kernel: Kernel },
}

/// How [`Kernel::best`] chose: the only kernel this CPU runs, the one
/// [`KERNEL_ENV`] names, or the fastest of all it runs, timed at first use.
///
/// The timing runs every supported kernel on one thread at
/// [`Pick::TIMED_N`], interleaved, [`Pick::ROUNDS`] times after a warm-up
/// round, and keeps the least time of each (about 6 ms for three kernels on
/// an AVX-512 CPU).
/// A rule by CPU model would have to know every one (on Zen 4 AVX-512 is
/// split into two 256-bit halves; on Zen 5 it is not); the clock cannot be
/// wrong about this CPU. Since every kernel gives the same bits, a close call
/// either way changes the speed only, never a result.
#[derive(Clone, Debug, PartialEq)]
pub struct Pick {
    pub kernel: Kernel,
    /// The least time of each supported kernel, when they were timed.
    pub timings: Vec<(Kernel, std::time::Duration)>,
    /// Named by [`KERNEL_ENV`].
    pub from_env: bool,
}

impl Pick {
    /// The order timed: 2^17 terms, long enough to be measured and short
    /// enough for the inner loop that matters from n = 16 to 24.
    pub const TIMED_N: usize = 18;
    pub const ROUNDS: usize = 5;

    /// The process's pick, made at first use.
    pub fn get() -> &'static Pick {
        static PICK: std::sync::OnceLock<Pick> = std::sync::OnceLock::new();
        PICK.get_or_init(|| match Kernel::from_env() {
            Ok(Some(kernel)) => Pick { kernel, timings: Vec::new(), from_env: true },
            // An unusable value is the binary's to report (it checks first);
            // a library caller gets the timed pick.
            Ok(None) | Err(_) => Pick::timed(),
        })
    }

    /// Times every kernel this CPU supports and picks the fastest.
    pub fn timed() -> Pick {
        let kernels: Vec<Kernel> = Kernel::ALL.into_iter().filter(|k| k.supported()).collect();
        if kernels.len() < 2 {
            return Pick {
                kernel: kernels.first().copied().unwrap_or(Kernel::Portable),
                timings: Vec::new(),
                from_env: false,
            };
        }
        let n = Pick::TIMED_N;
        let a: Vec<f64> = (0..n * n).map(|k| 0.25 + (k * 37 % 101) as f64 / 101.0).collect();
        let plan = Plan::new(&a, n).expect("TIMED_N is large enough for the kernel");
        let mut best = vec![std::time::Duration::MAX; kernels.len()];
        for round in 0..=Pick::ROUNDS {
            for (kernel, best) in kernels.iter().zip(&mut best) {
                let start = std::time::Instant::now();
                std::hint::black_box(plan.half_permanent(*kernel, Threads::One));
                if round > 0 {
                    *best = (*best).min(start.elapsed());
                }
            }
        }
        let fastest = (0..kernels.len()).min_by_key(|&k| best[k]).expect("two kernels or more");
        Pick { kernel: kernels[fastest], timings: kernels.into_iter().zip(best).collect(), from_env: false }
    }
}

impl std::fmt::Display for Kernel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Largest table of low-column sums, in bytes: three quarters of a 32 KiB
/// L1 (16 KiB was about 4 % slower at n = 24).
const TABLE_BYTES: usize = 24 * 1024;
/// Smallest order for the kernel: below it the table and set-up cost more
/// than Algorithm 2's plain loop (at n = 8, 1.06 us against 0.86 us on AVX2).
const KERNEL_MIN_N: usize = 9;
/// Patterns per group, one lane each, whatever the kernel's registers (see
/// `chunk_kernel`): 64, the AVX-512 kernel's eight chains of eight lanes.
const GROUP: usize = 64;
/// Blocks per chunk (at most `2^CHUNK_BITS`).
const CHUNK_BITS: usize = 8;
/// Smallest order whose chunks are spread over threads (see
/// `docs/performance.md`: below it one thread is as fast).
pub(super) const PARALLEL_MIN_N: usize = 19;

/// The work of one `n x n` permanent: the table and the block layout.
pub(super) struct Plan<'a> {
    n: usize,
    /// The matrix, column-major.
    a: &'a [f64],
    /// Tabulated low columns `b`, in groups of [`GROUP`] patterns:
    /// `T[i][g]` at `table[((g / GROUP) * n + i) * GROUP + g % GROUP]`, so
    /// one group's rows are contiguous.
    low_bits: usize,
    table: Aligned,
    /// `(-1)^popcount(g)`, and its negation.
    sign_even: Vec<f64>,
    sign_odd: Vec<f64>,
    /// Free columns above the table, and how many of them a chunk walks.
    high_bits: usize,
    chunk_bits: usize,
}

impl<'a> Plan<'a> {
    /// `None` when the order is too small for the kernel (a group of
    /// [`GROUP`] patterns and more).
    pub(super) fn new(a: &'a [f64], n: usize) -> Option<Plan<'a>> {
        let free = n.checked_sub(1)?;
        let min_bits = GROUP.trailing_zeros() as usize;
        if n < KERNEL_MIN_N || free < min_bits {
            return None;
        }
        // As many columns as fit the table, but at most a 32nd of the terms
        // (building the table costs one add per entry).
        let fit = ((TABLE_BYTES / (8 * n)).max(1).ilog2() as usize).min(free.saturating_sub(5));
        let low_bits = fit.clamp(min_bits, free);
        let patterns = 1usize << low_bits;
        let mut table = Aligned::zeros(n << low_bits);
        let mut row = vec![0.0; patterns];
        for i in 0..n {
            row[0] = 0.5 * (0..low_bits).map(|k| a[k * n + i]).sum::<f64>();
            for g in 1..patterns {
                // Setting bit k (delta_k from +1 to -1) subtracts a_ik.
                let k = g.trailing_zeros() as usize;
                row[g] = row[g & (g - 1)] - a[k * n + i];
            }
            for (q, group) in row.chunks_exact(GROUP).enumerate() {
                table.as_mut()[(q * n + i) * GROUP..(q * n + i + 1) * GROUP].copy_from_slice(group);
            }
        }
        let sign_even: Vec<f64> =
            (0..patterns).map(|g: usize| if g.count_ones().is_multiple_of(2) { 1.0 } else { -1.0 }).collect();
        let sign_odd = sign_even.iter().map(|s| -s).collect();
        let high_bits = free - low_bits;
        // At least 8 chunks where threads may share them; below that as few
        // as `CHUNK_BITS` allows (one set-up each).
        let chunk_bits = if n >= PARALLEL_MIN_N { high_bits.saturating_sub(3) } else { high_bits }.min(CHUNK_BITS);
        Some(Plan { n, a, low_bits, table, sign_even, sign_odd, high_bits, chunk_bits })
    }

    fn chunks(&self) -> usize {
        1 << (self.high_bits - self.chunk_bits)
    }

    /// `sum over delta of (prod delta) prod x`, i.e. half the permanent.
    pub(super) fn half_permanent(&self, kernel: Kernel, threads: Threads) -> f64 {
        let chunks = self.chunks();
        let parts: Vec<f64> = if threads == Threads::All && self.n >= PARALLEL_MIN_N && chunks > 1 {
            (0..chunks).into_par_iter().map(|c| self.chunk(kernel, c)).collect()
        } else {
            (0..chunks).map(|c| self.chunk(kernel, c)).collect()
        };
        neumaier_sum(&parts)
    }

    fn chunk(&self, kernel: Kernel, chunk: usize) -> f64 {
        match kernel {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: callers pass a supported kernel: `permanent_with` checks
            // `Kernel::supported`, and `Kernel::best` (`Pick`) returns only those.
            Kernel::Avx512 => unsafe { chunk_avx512(self, chunk) },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: as above.
            Kernel::Avx2 => unsafe { chunk_avx2(self, chunk) },
            #[cfg(target_arch = "aarch64")]
            // SAFETY: as above.
            Kernel::Neon => unsafe { chunk_neon(self, chunk) },
            _ => chunk_kernel::<2, 8, 4, false>(self, chunk),
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn chunk_avx512(plan: &Plan, chunk: usize) -> f64 {
    // The Kahan step over the flattened lanes: written per chain, LLVM
    // vectorised it across the chains with gathers and scatters, and the
    // kernel ran at 17 % of peak, 1.7x slower than AVX2 (Zen 5, n = 24); the
    // flat form made the AVX2 kernel's inner loop 1.7x slower instead.
    chunk_kernel::<8, 8, 1, true>(plan, chunk)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn chunk_avx2(plan: &Plan, chunk: usize) -> f64 {
    chunk_kernel::<4, 8, 2, false>(plan, chunk)
}

#[cfg(target_arch = "aarch64")]
#[target_feature(enable = "neon")]
unsafe fn chunk_neon(plan: &Plan, chunk: usize) -> f64 {
    chunk_kernel::<4, 8, 2, false>(plan, chunk)
}

/// Sum of the terms of one chunk: `2^chunk_bits` blocks of `2^b` patterns,
/// in groups of [`GROUP`] patterns, each group in `P` passes of `C` chains of
/// `L` lanes (`L * C * P = GROUP`); `FLAT`: the block's Kahan step over the
/// flattened lanes (the same arithmetic). Every pattern has its own lane of
/// `GROUP`, whatever `L`, `C` and `P`: each product is taken in row order
/// and each lane sums its patterns in group order, so every layout gives the
/// same bits.
#[inline(always)]
fn chunk_kernel<const L: usize, const C: usize, const P: usize, const FLAT: bool>(plan: &Plan, chunk: usize) -> f64 {
    debug_assert_eq!(L * C * P, GROUP);
    let (n, a, b) = (plan.n, plan.a, plan.low_bits);
    let (table, patterns) = (plan.table.as_ref(), 1usize << b);
    let col = |k: usize| &a[k * n..(k + 1) * n];
    // H at the chunk's first block: the fixed last column (delta = +1) and
    // the high columns as the chunk index sets them.
    let first = chunk << plan.chunk_bits;
    let mut h: Vec<f64> = col(n - 1).iter().map(|v| 0.5 * v).collect();
    for t in 0..plan.high_bits {
        let half = if (first >> t) & 1 == 0 { 0.5 } else { -0.5 };
        h.iter_mut().zip(col(b + t)).for_each(|(h, v)| *h += half * v);
    }
    let mut odd = first.count_ones() % 2 == 1;
    let (mut sum, mut comp) = ([[[0.0f64; L]; C]; P], [[[0.0f64; L]; C]; P]);
    let mut gray = 0usize;
    for k in 0..1usize << plan.chunk_bits {
        if k > 0 {
            let t = k.trailing_zeros() as usize;
            gray ^= 1 << t;
            let c = col(b + t);
            if gray & (1 << t) != 0 {
                h.iter_mut().zip(c).for_each(|(h, v)| *h -= v);
            } else {
                h.iter_mut().zip(c).for_each(|(h, v)| *h += v);
            }
            odd = !odd;
        }
        let signs = if odd { &plan.sign_odd } else { &plan.sign_even };
        let mut block = [[[0.0f64; L]; C]; P];
        for q in 0..patterns / GROUP {
            let group = &table[q * n * GROUP..(q + 1) * n * GROUP];
            let signs = &signs[q * GROUP..(q + 1) * GROUP];
            for (pass, block) in block.iter_mut().enumerate() {
                let (lo, signs) = (pass * L * C, &signs[pass * L * C..(pass + 1) * L * C]);
                let mut p: [[f64; L]; C] = std::array::from_fn(|c| std::array::from_fn(|l| signs[c * L + l]));
                for (row, &hi) in group.chunks_exact(GROUP).zip(&h) {
                    for (pc, rc) in p.iter_mut().zip(row[lo..lo + L * C].chunks_exact(L)) {
                        for l in 0..L {
                            pc[l] *= hi + rc[l];
                        }
                    }
                }
                for c in 0..C {
                    for l in 0..L {
                        block[c][l] += p[c][l];
                    }
                }
            }
        }
        // Kahan: the block sums alternate in sign and cancel. The same sums
        // lane by lane either way; `FLAT` only changes how the compiler
        // vectorises them (see `chunk_avx512`).
        if FLAT {
            let lanes =
                sum.as_flattened_mut().as_flattened_mut().iter_mut().zip(comp.as_flattened_mut().as_flattened_mut());
            for ((sum, comp), &b) in lanes.zip(block.as_flattened().as_flattened()) {
                kahan_add(sum, comp, b);
            }
        } else {
            for p in 0..P {
                for c in 0..C {
                    for l in 0..L {
                        kahan_add(&mut sum[p][c][l], &mut comp[p][c][l], block[p][c][l]);
                    }
                }
            }
        }
    }
    let corrected: Vec<f64> =
        sum.as_flattened().as_flattened().iter().zip(comp.as_flattened().as_flattened()).map(|(s, c)| s - c).collect();
    neumaier_sum(&corrected)
}

/// One step of Kahan's compensated sum: `x` added to `sum`, whose lost
/// low-order part `comp` carries.
#[inline(always)]
fn kahan_add(sum: &mut f64, comp: &mut f64, x: f64) {
    let y = x - *comp;
    let s = *sum + y;
    *comp = (s - *sum) - y;
    *sum = s;
}

/// f64s starting on a 64-byte boundary: a vector load then never straddles
/// two cache lines (on AVX2, 25 % slower at n = 24 when it does).
struct Aligned {
    data: Vec<f64>,
    start: usize,
    len: usize,
}

impl Aligned {
    fn zeros(len: usize) -> Aligned {
        let data = vec![0.0; len + 8];
        let start = data.as_ptr().align_offset(64).min(8);
        Aligned { data, start, len }
    }
}

impl AsRef<[f64]> for Aligned {
    fn as_ref(&self) -> &[f64] {
        &self.data[self.start..self.start + self.len]
    }
}

impl AsMut<[f64]> for Aligned {
    fn as_mut(&mut self) -> &mut [f64] {
        &mut self.data[self.start..self.start + self.len]
    }
}

/// Compensated sum in slice order (Neumaier's variant of Kahan's).
pub(super) fn neumaier_sum(xs: &[f64]) -> f64 {
    let (mut s, mut c) = (0.0f64, 0.0f64);
    for &x in xs {
        let t = s + x;
        c += if s.abs() >= x.abs() { (s - t) + x } else { (x - t) + s };
        s = t;
    }
    s + c
}

#[cfg(test)]
mod tests {
    use super::*;

    type ChunkFn = fn(&Plan, usize) -> f64;

    /// Every kernel's layout, compiled for this CPU's baseline (so the
    /// AVX-512 and NEON layouts run here too), with either form of the
    /// Kahan step: the same bits, and Algorithm 2's value.
    #[test]
    fn every_layout_gives_the_same_bits() {
        for n in [9usize, 12, 14, 17] {
            let a: Vec<f64> = (0..n * n).map(|k| ((k * 37 % 11) as f64 - 4.0) / 3.0 + 0.01 * k as f64).collect();
            let plan = Plan::new(&a, n).expect("n is large enough");
            let run = |f: ChunkFn| -> Vec<u64> { (0..plan.chunks()).map(|k| f(&plan, k).to_bits()).collect() };
            let layouts: [(&str, ChunkFn); 6] = [
                ("2 lanes x 8 chains x 4 passes", chunk_kernel::<2, 8, 4, false>),
                ("2 x 8 x 4, flat", chunk_kernel::<2, 8, 4, true>),
                ("4 lanes x 8 chains x 2 passes", chunk_kernel::<4, 8, 2, false>),
                ("4 x 8 x 2, flat", chunk_kernel::<4, 8, 2, true>),
                ("8 lanes x 8 chains x 1 pass", chunk_kernel::<8, 8, 1, false>),
                ("8 x 8 x 1, flat", chunk_kernel::<8, 8, 1, true>),
            ];
            let reference = run(layouts[0].1);
            for (name, f) in &layouts[1..] {
                assert_eq!(run(*f), reference, "n = {n}: {name}");
            }
            let parts: Vec<f64> = reference.iter().map(|&b| f64::from_bits(b)).collect();
            let (kernel, scalar) = (2.0 * neumaier_sum(&parts), super::super::glynn_scalar(&a, n));
            assert!((kernel - scalar).abs() <= 1e-9 * scalar.abs().max(1.0), "n = {n}: {kernel} vs {scalar}");
        }
    }

    /// The kernels this CPU runs, on one thread and on all: the same bits.
    #[test]
    fn every_supported_kernel_and_thread_count_gives_the_same_bits() {
        for n in [9usize, 16, 20] {
            let a: Vec<f64> = (0..n * n).map(|k| 0.1 + (k * 53 % 97) as f64 / 97.0).collect();
            let plan = Plan::new(&a, n).expect("n is large enough");
            let bits: Vec<(Kernel, Threads, u64)> = Kernel::ALL
                .into_iter()
                .filter(|k| k.supported())
                .flat_map(|k| [Threads::One, Threads::All].map(|t| (k, t, plan.half_permanent(k, t).to_bits())))
                .collect();
            for &(kernel, threads, b) in &bits {
                assert_eq!(b, bits[0].2, "n = {n}: {kernel} on {threads:?} against {} on {:?}", bits[0].0, bits[0].1);
            }
        }
    }

    #[test]
    fn the_pick_is_a_supported_kernel_and_names_parse() {
        let pick = Pick::timed();
        assert!(pick.kernel.supported());
        let timed: Vec<Kernel> = pick.timings.iter().map(|(k, _)| *k).collect();
        let supported: Vec<Kernel> = Kernel::ALL.into_iter().filter(|k| k.supported()).collect();
        if supported.len() > 1 {
            assert_eq!(timed, supported, "every supported kernel is timed");
            assert!(pick.timings.iter().all(|(_, t)| *t > std::time::Duration::ZERO && *t < std::time::Duration::MAX));
        } else {
            assert!(timed.is_empty(), "one kernel: nothing to time");
        }
        for kernel in Kernel::ALL {
            assert_eq!(Kernel::from_name(kernel.name()), Some(kernel));
        }
        assert_eq!(Kernel::from_name(" AVX2 "), Some(Kernel::Avx2));
        assert_eq!(Kernel::from_name("sse"), None);
    }
}
