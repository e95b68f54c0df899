#!/usr/bin/env python3
"""Vectorised numpy peer of semloc's plain filter, for scripts/bench-peers.

This is Algorithm 1 of Atanasov, Zhu, Daniilidis and Pappas, "Semantic
Localization Via the Matrix Permanent" (RSS 2014), the set-based particle
filter, with the set likelihood of eq. (8) computed exactly, as restated in
docs/model.md:

- eq. (2)  p_d(y|x) = p_d0 exp(-r^2 / sigma_d^2) inside the field of view
           (r <= r_max and |beta| <= alpha, beta = wrap(atan2 - theta -
           camera yaw), wrap into [-pi, pi) as semloc's `wrap_angle`), else 0;
- eq. (3)  p_z(z|y,x) = class_score[y.class] * N(wrap(b - beta); 0, sigma_b),
           `class_score` (p_c p_s) being exported per detection by semloc;
- eq. (4)  the clutter term lambda kappa, exported per detection (`clutter`);
- eq. (8)  in the division-free form semloc computes:
           p(Z|x) = e^-lambda sum_pi prod_{i claims j} p_d p_z
                    prod_{i missed} (1 - p_d) prod_{j unclaimed} lambda kappa.

Eq. (8) is evaluated for all particles at once by a dynamic programme over
the subsets of detections: S[s, k] is the sum, over the associations of the
objects processed so far that claim exactly the detections in s, of their
weight for particle k, each claimed detection's factor divided by its
clutter term (so S[{}, k] starts at 1 and the constant prod_j lambda kappa_j
comes out in front). Objects are processed one at a time:

    S'[s] = S[s] (1 - p_d) + sum_{j in s} S[s \\ {j}] p_d p_z(z_j) / (lambda kappa_j)

and p(Z|x) = e^-lambda prod_j (lambda kappa_j) sum_s S[s]. The sum holds the
all-missed term prod (1 - p_d) >= (1 - p_d0)^n (0.08^n here), so it cannot
underflow, and terms that do are negligible against it: no rescaling is
needed. Only objects within r_max of the particles' bounding box are
considered, and each object updates only the particles that see it (an
object out of view has p_d = 0 and contributes the factor 1). The work is
O(sum over particles of (objects in view) m 2^(m-1)); there is no Python
loop over particles, only over objects and detections.

The filter (Algorithm 1, semloc's `FilterParams::plain`): N particles uniform
in a disc of radius `max_position_error_m` around `start`, heading uniform
within +-`max_heading_error_rad`; per frame predict with the odometry
increment (rot1, trans, rot2) plus Gaussian noise with semloc's standard
deviations for it (exported per frame as `motion_sigmas`: Prob. Robotics
Table 5.6 with floors), so both filters spread their clouds alike,
multiply the weights by eq. (8) (in logs, normalised by logsumexp), estimate
(weighted mean, circular mean of the heading), and resample systematically
when the effective sample size drops below N / 2.

At start-up eq. (8) is checked against semloc's values at the exported
`check` poses (1e-9 absolute in the log), one pose at a time and inside a
batch of 2,000 spread-out poses (the batched path the filter takes, also
checked against the one-pose path at 50 of them); the script exits
non-zero if any differs. Then the whole recording is filtered `--runs` times (default 2),
each step (predict + update + resample + estimate) timed with
time.perf_counter, and the best of the runs' mean ms per step is reported.

Usage: reference.py DIR [--particles N] [--runs R] [--seed S] [--json]
reads DIR/office.json (and DIR/semloc.json for the particle count when
--particles is not given); --json prints one JSON object on the last line.
"""

import argparse
import json
import math
import os
import sys
import time

import numpy as np

PI = math.pi
TAU = 2.0 * math.pi
CHECK_TOLERANCE = 1e-9


def wrap(a):
    """Wraps angles (rad) into [-pi, pi), as semloc's `wrap_angle`."""
    return np.where((a >= -PI) & (a < PI), a, a - TAU * np.floor((a + PI) / TAU))


class Scenario:
    """The exported office scenario as numpy arrays."""

    def __init__(self, doc):
        s = doc["sensor"]
        self.p_d0 = float(s["p_d0"])
        self.inv_sigma_d_sq = 1.0 / float(s["sigma_d_m"]) ** 2
        self.half_fov = float(s["half_fov_rad"])
        # With alpha < pi/2 bearings in view lie in (-pi/2, pi/2) and the
        # difference of two of them in (-pi, pi): no atan2, no wrap needed.
        self.narrow = self.half_fov + 1e-6 < PI / 2
        self.max_range = float(s["max_range_m"])
        self.max_range_sq = self.max_range**2
        self.camera_yaw = float(s["camera_yaw_rad"])
        sigma_b = float(s["sigma_bearing_rad"])
        self.inv_two_sigma_b_sq = 1.0 / (2.0 * sigma_b * sigma_b)
        self.bearing_norm = 1.0 / (math.sqrt(2.0 * PI) * sigma_b)
        self.clutter_rate = float(s["clutter_rate"])
        lms = doc["landmarks"]
        self.lx = np.array([l["x"] for l in lms], dtype=np.float64)
        self.ly = np.array([l["y"] for l in lms], dtype=np.float64)
        self.lc = np.array([l["class"] for l in lms], dtype=np.intp)
        self.start = np.array(doc["start"], dtype=np.float64)
        self.max_position_error = float(doc["initial_spread"]["max_position_error_m"])
        self.max_heading_error = float(doc["initial_spread"]["max_heading_error_rad"])
        self.frames = [Frame(f, len(doc["classes"])) for f in doc["frames"]]
        self.check = doc["check"]


class Frame:
    """One camera frame: the odometry increment and the detections' terms."""

    def __init__(self, f, classes):
        self.motion = tuple(float(v) for v in f["motion"])
        # semloc's motion noise for this increment (standard deviations of
        # rot1, trans, rot2: Prob. Robotics Table 5.6 with floors).
        self.sigmas = tuple(float(v) for v in f["motion_sigmas"])
        dets = f["detections"]
        self.m = len(dets)
        self.bearing = np.array([d["bearing"] for d in dets], dtype=np.float64)
        clutter = np.array([d["clutter"] for d in dets], dtype=np.float64)
        # class_over_clutter[t, j] = p_c p_s(z_j | true class t) / (lambda kappa_j).
        cs = np.array([d["class_score"] for d in dets], dtype=np.float64).reshape(self.m, classes)
        self.class_over_clutter = np.ascontiguousarray(cs.T / clutter[None, :])
        self.log_clutter = float(np.log(clutter).sum())


def log_likelihood(sc, frame, x, y, theta):
    """log p(Z | x), eq. (8), for every particle (x, y, theta: arrays (N,))."""
    n = x.shape[0]
    const = -sc.clutter_rate + frame.log_clutter
    # Cheap bound: only objects within r_max of the particles' bounding box.
    gx = np.maximum(np.maximum(x.min() - sc.lx, sc.lx - x.max()), 0.0)
    gy = np.maximum(np.maximum(y.min() - sc.ly, sc.ly - y.max()), 0.0)
    cand = np.flatnonzero(gx * gx + gy * gy <= sc.max_range_sq)
    if cand.size == 0:
        return np.full(n, const)

    # The (object, particle) pairs in view, sorted by object, with p_d of eq. (2).
    obj, rows, beta, r2 = in_view(sc, cand, x, y, theta)
    pd = sc.p_d0 * np.exp(-r2 * sc.inv_sigma_d_sq)
    miss = 1.0 - pd
    if frame.m == 0:
        # e^-lambda prod_i (1 - p_d(y_i)).
        return const + np.bincount(rows, weights=np.log(miss), minlength=n)

    # q[j, p] = p_d p_z(z_j | y, x) / (lambda kappa_j) for pair p, eq. (2) times eq. (3).
    m = frame.m
    q = frame.bearing[:, None] - beta[None, :]
    if not sc.narrow:
        q = wrap(q)
    np.square(q, out=q)
    q *= -sc.inv_two_sigma_b_sq
    np.exp(q, out=q)
    q *= sc.bearing_norm * frame.class_over_clutter[sc.lc[cand][obj]].T
    q *= pd

    # The subset DP: S[s, k] for the subset s of the detections, particle k.
    states = 1 << m
    S = np.zeros((states, n))
    S[0] = 1.0
    S_next = np.empty_like(S)
    buf_old, buf_new, buf_tmp = np.empty(states * n), np.empty(states * n), np.empty(states // 2 * n)
    # Update only the particles that see the object (gather, update, scatter)
    # unless most do: then all of them, the others with p_d = 0 (factor 1).
    # Gather and scatter cost about 2 passes over S, an update m/2 + 1.
    dense_above = n * (m + 2) / (m + 6)
    bounds = np.searchsorted(obj, np.arange(cand.size + 1))
    for k in range(cand.size):
        lo, hi = bounds[k], bounds[k + 1]
        if lo == hi:
            continue
        r = rows[lo:hi]
        if r.size > dense_above:
            miss_k = np.ones(n)
            miss_k[r] = miss[lo:hi]
            q_k = np.zeros((m, n))
            q_k[:, r] = q[:, lo:hi]
            old, new, width = S, S_next, n
        else:
            miss_k, q_k, width = miss[lo:hi], q[:, lo:hi], r.size
            old = buf_old[: states * width].reshape(states, width)
            np.take(S, r, axis=1, out=old)
            new = buf_new[: states * width].reshape(states, width)
        # S'[s] = S[s] (1 - p_d) + sum_{j in s} S[s without j] q[j].
        np.multiply(old, miss_k, out=new)
        tmp = buf_tmp[: states // 2 * width]
        for j in range(m):
            old4 = old.reshape(-1, 2, 1 << j, width)
            new4 = new.reshape(old4.shape)
            tmp4 = tmp.reshape(old4[:, 0].shape)
            np.multiply(old4[:, 0], q_k[j], out=tmp4)
            np.add(new4[:, 1], tmp4, out=new4[:, 1])
        if width == n:
            S, S_next = new, old
        else:
            S[:, r] = new
    return const + np.log(S.sum(axis=0))


def in_view(sc, cand, x, y, theta):
    """The (candidate object, particle) pairs in the field of view, sorted by
    object: object and particle indices, bearing beta (sensor frame) and
    squared range."""
    n = x.shape[0]
    dx = sc.lx[cand][:, None] - x[None, :]
    dy = sc.ly[cand][:, None] - y[None, :]
    r2 = dx * dx + dy * dy
    coarse = r2 <= sc.max_range_sq
    heading = theta + sc.camera_yaw
    if sc.narrow:
        # alpha < pi/2 (semloc's office: 47 deg): an object in view is ahead,
        # and its bearing is atan(across / along), in (-pi/2, pi/2) with no
        # wrap (atan2 and a wrap agree with it up to rounding). A cone test
        # with a margin first, as semloc's, spares most of the arctans.
        c, s = np.cos(heading), np.sin(heading)
        along = dx * c + dy * s
        ca = math.cos(sc.half_fov + 1e-6)
        coarse &= (along > 0.0) & (along * along >= r2 * (ca * ca))
        idx = np.flatnonzero(coarse)
        obj, rows = np.divmod(idx, n)
        across = dy.ravel()[idx] * c[rows] - dx.ravel()[idx] * s[rows]
        beta = np.arctan(across / along.ravel()[idx])
    else:
        idx = np.flatnonzero(coarse)
        obj, rows = np.divmod(idx, n)
        beta = wrap(np.arctan2(dy.ravel()[idx], dx.ravel()[idx]) - heading[rows])
    keep = np.abs(beta) <= sc.half_fov
    return obj[keep], rows[keep], beta[keep], r2.ravel()[idx[keep]]


def check_against_semloc(sc):
    """Eq. (8) at the exported poses must match semloc's to CHECK_TOLERANCE."""
    worst = 0.0
    for c in sc.check:
        pose = np.array(c["pose"], dtype=np.float64)
        got = float(log_likelihood(sc, sc.frames[c["frame"]], pose[0:1], pose[1:2], pose[2:3])[0])
        err = abs(got - c["log_likelihood"])
        if not err <= CHECK_TOLERANCE:
            sys.exit(
                f"reference.py: eq. (8) disagrees with semloc at frame {c['frame']} pose {c['pose']}: "
                f"{got!r} vs {c['log_likelihood']!r} (|diff| = {err:.3e} > {CHECK_TOLERANCE})"
            )
        worst = max(worst, err)
    if not sc.check:
        sys.exit("reference.py: office.json has no `check` poses")
    # The same poses inside a batch of spread-out poses, so the batched
    # (sparse) path the timed filter takes is checked too: against semloc at
    # the check poses, and against the one-pose path at the others.
    rng = np.random.default_rng(7)
    for k in sorted({c["frame"] for c in sc.check}):
        poses = np.array([c["pose"] for c in sc.check if c["frame"] == k], dtype=np.float64)
        extra = poses[0] + rng.uniform([-6.0, -6.0, -PI], [6.0, 6.0, PI], (2000, 3))
        batch = np.vstack([poses, extra])
        got = log_likelihood(sc, sc.frames[k], batch[:, 0].copy(), batch[:, 1].copy(), batch[:, 2].copy())
        want = [c["log_likelihood"] for c in sc.check if c["frame"] == k]
        for i in range(len(poses), len(poses) + 50):
            p1 = batch[i : i + 1]
            want.append(float(log_likelihood(sc, sc.frames[k], p1[:, 0].copy(), p1[:, 1].copy(), p1[:, 2].copy())[0]))
        for i, w in enumerate(want):
            err = abs(float(got[i]) - w)
            if not err <= CHECK_TOLERANCE:
                sys.exit(f"reference.py: the batched eq. (8) disagrees at frame {k}, pose {batch[i].tolist()}: {got[i]!r} vs {w!r}")
            worst = max(worst, err)
    return worst


class Filter:
    """Algorithm 1 on N particles held as arrays."""

    def __init__(self, sc, n, rng):
        self.sc = sc
        self.n = n
        self.rng = rng
        # Local initialisation: uniform in the disc and the heading interval.
        r = sc.max_position_error * np.sqrt(rng.random(n))
        phi = rng.uniform(-PI, PI, n)
        self.x = sc.start[0] + r * np.cos(phi)
        self.y = sc.start[1] + r * np.sin(phi)
        self.theta = wrap(sc.start[2] + rng.uniform(-sc.max_heading_error, sc.max_heading_error, n))
        self.log_w = np.full(n, -math.log(n))

    def predict(self, frame):
        (rot1, trans, rot2), (s1, st, s2) = frame.motion, frame.sigmas
        rng, n = self.rng, self.n
        r1 = rot1 + rng.normal(0.0, s1, n)
        tr = trans + rng.normal(0.0, st, n)
        r2 = rot2 + rng.normal(0.0, s2, n)
        heading = self.theta + r1
        self.x += tr * np.cos(heading)
        self.y += tr * np.sin(heading)
        self.theta = wrap(heading + r2)

    def update(self, frame):
        self.log_w += log_likelihood(self.sc, frame, self.x, self.y, self.theta)
        top = self.log_w.max()
        self.log_w -= top + math.log(np.exp(self.log_w - top).sum())

    def resample_if_needed(self):
        w = np.exp(self.log_w)
        if 1.0 / np.dot(w, w) >= 0.5 * self.n:
            return w
        cdf = np.cumsum(w)
        cdf /= cdf[-1]
        u = (self.rng.random() + np.arange(self.n)) / self.n
        idx = np.minimum(np.searchsorted(cdf, u), self.n - 1)
        self.x, self.y, self.theta = self.x[idx], self.y[idx], self.theta[idx]
        self.log_w = np.full(self.n, -math.log(self.n))
        return np.full(self.n, 1.0 / self.n)

    def estimate(self, w):
        return (
            float(np.dot(w, self.x)),
            float(np.dot(w, self.y)),
            math.atan2(float(np.dot(w, np.sin(self.theta))), float(np.dot(w, np.cos(self.theta)))),
        )

    def step(self, frame):
        self.predict(frame)
        self.update(frame)
        w = self.resample_if_needed()
        return self.estimate(w)


def run(sc, n, seed):
    """One pass over the recording; the per-step times (s) and the last estimate."""
    f = Filter(sc, n, np.random.default_rng(seed))
    times = []
    est = None
    for frame in sc.frames:
        t = time.perf_counter()
        est = f.step(frame)
        times.append(time.perf_counter() - t)
    return times, est


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dir")
    ap.add_argument("--particles", type=int, help="default: semloc.json's filter.particles, else 10000")
    ap.add_argument("--runs", type=int, default=2)
    ap.add_argument("--seed", type=int, default=2014)
    ap.add_argument("--json", action="store_true", help="print the result as one JSON line")
    args = ap.parse_args()
    if args.runs < 1:
        ap.error("--runs must be at least 1")

    with open(os.path.join(args.dir, "office.json")) as fh:
        sc = Scenario(json.load(fh))
    n = args.particles
    if n is None:
        try:
            with open(os.path.join(args.dir, "semloc.json")) as fh:
                n = int(json.load(fh)["filter"]["particles"])
        except (OSError, KeyError):
            n = 10_000
    worst = check_against_semloc(sc)
    print(f"reference.py: eq. (8) matches semloc at {len(sc.check)} poses (max |diff| {worst:.2e})", file=sys.stderr)

    means = []
    for _ in range(args.runs):
        times, est = run(sc, n, args.seed)
        means.append(1e3 * sum(times) / len(times))
    out = {
        "particles": n,
        "frames": len(sc.frames),
        "runs": args.runs,
        "step_ms_mean_per_run": means,
        "step_ms": min(means),
        "final_estimate": est,
        "check_poses": len(sc.check),
        "check_max_abs_diff": worst,
        "cpu_count": os.cpu_count(),
        "numpy": np.__version__,
    }
    if args.json:
        print(json.dumps(out))
    else:
        print(f"numpy Algorithm 1, {n} particles, {len(sc.frames)} frames: {min(means):.2f} ms/step "
              f"(best of {args.runs} runs: {', '.join(f'{v:.2f}' for v in means)}); cpu_count {os.cpu_count()}")


if __name__ == "__main__":
    main()
