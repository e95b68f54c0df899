#!/usr/bin/env python3
"""semloc against its peers, for scripts/bench-peers.

Usage: peers.py DIR, after `cargo bench --bench peers -- DIR` has written
into DIR: semloc.json (semloc's timings), matrices.json (the random
matrices, n = 16, 20, 24, with semloc's permanent of each) and office.json
(the office scenario, read by reference.py).

- The permanent (Definition 1 / Algorithm 2 of Atanasov et al., RSS 2014):
  thewalrus's `perm` on each matrix, on one core (NUMBA_NUM_THREADS,
  OMP_NUM_THREADS, MKL_NUM_THREADS and OPENBLAS_NUM_THREADS set to 1 in a
  subprocess before numpy and numba are imported), after one warm-up call
  that JIT-compiles it, best of 3. Its method is "bbfg", the Balasubramanian-
  Bax-Franklin-Glynn formula in Gray-code order (2^(n-1) terms), the fastest
  of thewalrus 0.22's two: `perm` knows only "bbfg" and "ryser" (2^n terms),
  and any other name, "glynn" included, silently selects Ryser. Its value
  must agree with semloc's to 1e-9 relative, or this script fails.
- The filter step (Algorithm 1 with eq. (8) exact): reference.py's
  vectorised numpy filter, in a subprocess with numpy's default threading,
  against semloc's `plain` and default presets on 1 and on all threads.

Prints one table (the CPU first) and writes DIR/peers.json with every number.
"""

import json
import os
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
THEWALRUS_METHOD = "bbfg"
PERMANENT_RTOL = 1e-9
RUNS = 3
ONE_THREAD_ENV = ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")


def load(path):
    with open(path) as fh:
        return json.load(fh)


def fail(msg):
    sys.exit(f"peers.py: {msg}")


def thewalrus_worker(directory):
    """In the one-thread subprocess: times thewalrus on each matrix, prints JSON."""
    import numpy as np
    import thewalrus
    from thewalrus import perm

    out = {"thewalrus": thewalrus.__version__, "numpy": np.__version__, "method": THEWALRUS_METHOD, "matrices": []}
    for entry in load(os.path.join(directory, "matrices.json")):
        a = np.ascontiguousarray(np.array(entry["rows"], dtype=np.float64))
        assert a.shape == (entry["n"], entry["n"]), f"matrix n={entry['n']} has shape {a.shape}"
        value = perm(a, method=THEWALRUS_METHOD)  # warm-up (numba JIT on the first call)
        best = float("inf")
        for _ in range(RUNS):
            t = time.perf_counter()
            value = perm(a, method=THEWALRUS_METHOD)
            best = min(best, time.perf_counter() - t)
        out["matrices"].append({"n": entry["n"], "ms": 1e3 * best, "permanent": float(value)})
    import numba

    out["numba"] = numba.__version__
    out["numba_threads"] = numba.config.NUMBA_NUM_THREADS
    print(json.dumps(out))


def run_json(cmd, env):
    """Runs a child that prints one JSON object on its last stdout line."""
    proc = subprocess.run(cmd, env=env, stdout=subprocess.PIPE, text=True)
    if proc.returncode != 0:
        fail(f"{' '.join(cmd)} failed (exit {proc.returncode})")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def cpu_flags():
    """Which of avx2 / avx512f / fma / neon /proc/cpuinfo lists (asimd is aarch64's neon)."""
    try:
        with open("/proc/cpuinfo") as fh:
            text = fh.read()
    except OSError:
        return None
    flags = set()
    for line in text.splitlines():
        key, _, value = line.partition(":")
        if key.strip() in ("flags", "Features"):
            flags.update(value.split())
            break
    found = [f for f in ("avx2", "avx512f", "fma", "neon") if f in flags]
    if "asimd" in flags and "neon" not in found:
        found.append("neon")
    return found


def ratio(a, b):
    return a / b if b > 0 else float("nan")


def main():
    if len(sys.argv) == 3 and sys.argv[1] == "--thewalrus-worker":
        thewalrus_worker(sys.argv[2])
        return
    if len(sys.argv) != 2:
        sys.exit("usage: peers.py DIR")
    directory = sys.argv[1]
    semloc = load(os.path.join(directory, "semloc.json"))
    matrices = load(os.path.join(directory, "matrices.json"))
    flags = cpu_flags()
    print(f"CPU: {semloc['cpu']} ({semloc['arch']}, {semloc['threads']} threads for semloc, os.cpu_count() {os.cpu_count()}); "
          f"flags: {' '.join(flags) if flags else 'none of avx2/avx512f/fma/neon' if flags is not None else 'unknown'}; "
          f"semloc permanent kernel: {semloc['kernel']}")

    # The permanent: thewalrus on one core.
    env = dict(os.environ, **{k: "1" for k in ONE_THREAD_ENV})
    walrus = run_json([sys.executable, os.path.abspath(__file__), "--thewalrus-worker", directory], env)
    permanent = {}
    if [e["n"] for e in matrices] != [e["n"] for e in walrus["matrices"]]:
        fail("thewalrus's worker did not time every matrix")
    for entry, tw in zip(matrices, walrus["matrices"]):
        n = entry["n"]
        rel = abs(tw["permanent"] - entry["permanent"]) / abs(entry["permanent"])
        if not rel <= PERMANENT_RTOL:
            fail(f"thewalrus's permanent at n={n} is {tw['permanent']!r}, semloc's {entry['permanent']!r}: "
                 f"relative difference {rel:.3e} > {PERMANENT_RTOL}")
        s_ms = semloc["permanent_one_thread_ms"][str(n)]
        permanent[str(n)] = {
            "semloc_one_thread_ms": s_ms,
            "thewalrus_one_core_ms": tw["ms"],
            "thewalrus_over_semloc": ratio(tw["ms"], s_ms),
            "semloc_permanent": entry["permanent"],
            "thewalrus_permanent": tw["permanent"],
            "relative_difference": rel,
        }

    # The filter step: the numpy reference with default threading.
    ref = run_json([sys.executable, os.path.join(HERE, "reference.py"), directory, "--json"], dict(os.environ))
    sf = semloc["filter"]
    if ref["particles"] != sf["particles"] or ref["frames"] != sf["frames"]:
        fail(f"reference ran {ref['particles']} particles x {ref['frames']} frames, semloc {sf['particles']} x {sf['frames']}")
    numpy_ms = ref["step_ms"]
    semloc_rows = {}
    for preset in ("plain", "default"):
        p = sf["presets"][preset]
        semloc_rows[preset] = {"bit_identical_across_threads": p["bit_identical_across_threads"]}
        for which in ("1_thread", "all_threads"):
            ms = p["step_ms_1_thread" if which == "1_thread" else "step_ms_all_thread"]
            semloc_rows[preset][f"step_ms_{which}"] = ms
            semloc_rows[preset][f"numpy_over_semloc_{which}"] = ratio(numpy_ms, ms)

    # The table.
    print()
    print(f"{'permanent, one thread':<44}{'semloc ms':>12}{'thewalrus ms':>14}{'thewalrus/semloc':>18}")
    for n, e in permanent.items():
        print(f"{'  n = ' + n:<44}{e['semloc_one_thread_ms']:>12.3f}{e['thewalrus_one_core_ms']:>14.3f}{e['thewalrus_over_semloc']:>17.1f}x")
    print(f"  (thewalrus {walrus['thewalrus']} perm(method=\"{walrus['method']}\"), numba {walrus['numba']}, "
          f"{walrus['numba_threads']} numba thread; best of {RUNS} after a warm-up; values agree to "
          f"{max(e['relative_difference'] for e in permanent.values()):.1e} relative)")
    print()
    head = f"filter step, {sf['particles']} particles, {sf['frames']} frames"
    print(f"{head:<44}{'ms/step':>12}{'numpy/semloc':>14}{'bit-identical 1 vs all threads':>32}")
    print(f"{'  numpy Algorithm 1 (reference.py)':<44}{numpy_ms:>12.3f}")
    for preset, e in semloc_rows.items():
        for which, label in (("1_thread", "1 thread"), ("all_threads", f"{semloc['threads']} threads")):
            identical = ("yes" if e["bit_identical_across_threads"] else "NO") if which == "all_threads" else ""
            print(f"{'  semloc ' + preset + ', ' + label:<44}{e['step_ms_' + which]:>12.3f}"
                  f"{e['numpy_over_semloc_' + which]:>13.2f}x{identical:>32}")
    print(f"  (numpy {ref['numpy']}, default threading, os.cpu_count() {ref['cpu_count']}; mean over the frames, "
          f"best of {ref['runs']} runs; eq. (8) matched semloc's at {ref['check_poses']} poses to "
          f"{ref['check_max_abs_diff']:.1e})")

    out = {
        "cpu": semloc["cpu"],
        "arch": semloc["arch"],
        "cpu_flags": flags,
        "cpu_count": os.cpu_count(),
        "semloc_threads": semloc["threads"],
        "semloc_kernel": semloc["kernel"],
        "permanent": {
            "thewalrus": walrus["thewalrus"],
            "thewalrus_method": walrus["method"],
            "numba": walrus["numba"],
            "numba_threads": walrus["numba_threads"],
            "runs": RUNS,
            "sizes": permanent,
        },
        "filter": {
            "particles": sf["particles"],
            "frames": sf["frames"],
            "numpy": ref["numpy"],
            "numpy_step_ms": numpy_ms,
            "numpy_step_ms_per_run": ref["step_ms_mean_per_run"],
            "numpy_cpu_count": ref["cpu_count"],
            "check_poses": ref["check_poses"],
            "check_max_abs_diff": ref["check_max_abs_diff"],
            "semloc": semloc_rows,
        },
    }
    path = os.path.join(directory, "peers.json")
    with open(path, "w") as fh:
        json.dump(out, fh, indent=2)
    print(f"\nwrote {path}")


if __name__ == "__main__":
    main()
