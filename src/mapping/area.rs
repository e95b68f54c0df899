//! Where a built map says the robot can be (the mapped-area prior of
//! `crate::map`): `bounds` from the trajectory padded by a margin (the
//! sensor range: where objects were seen from), and optionally the free
//! space as the ground-truth path swept by a radius.

use crate::map::polygon_contains;

/// The box around `points` grown by `pad` on every side (`[0, 0]` twice for no points).
pub fn bounds_of(points: impl IntoIterator<Item = [f64; 2]>, pad: f64) -> ([f64; 2], [f64; 2]) {
    let mut it = points.into_iter();
    let Some(first) = it.next() else { return ([-pad, -pad], [pad, pad]) };
    let (lo, hi) =
        it.fold((first, first), |(lo, hi), p| ([lo[0].min(p[0]), lo[1].min(p[1])], [hi[0].max(p[0]), hi[1].max(p[1])]));
    ([lo[0] - pad, lo[1] - pad], [hi[0] + pad, hi[1] + pad])
}

/// The path through `points` swept by a disc of `radius` (m), as
/// rectangles: the path is simplified (Douglas-Peucker, tolerance a quarter
/// of the radius, so the rectangles still cover it), each segment becomes a
/// rectangle of half-width `radius` reaching `radius` past both ends (so
/// the turns are covered), and a segment already inside earlier rectangles
/// (a second lap) adds none.
pub fn swept_path(points: &[[f64; 2]], radius: f64) -> Vec<Vec<[f64; 2]>> {
    if points.is_empty() || !(radius > 0.0) {
        return Vec::new();
    }
    let path = simplify(points, 0.25 * radius);
    let mut out: Vec<Vec<[f64; 2]>> = Vec::new();
    let covered = |out: &[Vec<[f64; 2]>], p: [f64; 2]| out.iter().any(|poly| polygon_contains(poly, p));
    let segments: Vec<([f64; 2], [f64; 2])> =
        if path.len() == 1 { vec![(path[0], path[0])] } else { path.windows(2).map(|w| (w[0], w[1])).collect() };
    for (a, b) in segments {
        let mid = [0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1])];
        if covered(&out, a) && covered(&out, b) && covered(&out, mid) {
            continue;
        }
        let len = (b[0] - a[0]).hypot(b[1] - a[1]);
        let (ux, uy) = if len > 1e-9 { ((b[0] - a[0]) / len, (b[1] - a[1]) / len) } else { (1.0, 0.0) };
        let (nx, ny) = (-uy * radius, ux * radius);
        let (s, e) = ([a[0] - ux * radius, a[1] - uy * radius], [b[0] + ux * radius, b[1] + uy * radius]);
        out.push(vec![[s[0] + nx, s[1] + ny], [s[0] - nx, s[1] - ny], [e[0] - nx, e[1] - ny], [e[0] + nx, e[1] + ny]]);
    }
    out
}

/// Douglas-Peucker: the points of `points` that keep the polyline within `tolerance` of itself.
fn simplify(points: &[[f64; 2]], tolerance: f64) -> Vec<[f64; 2]> {
    let mut keep = vec![false; points.len()];
    keep[0] = true;
    keep[points.len() - 1] = true;
    let mut stack = vec![(0, points.len() - 1)];
    while let Some((a, b)) = stack.pop() {
        if b <= a + 1 {
            continue;
        }
        let (pa, pb) = (points[a], points[b]);
        let (dx, dy) = (pb[0] - pa[0], pb[1] - pa[1]);
        let len2 = dx * dx + dy * dy;
        let distance = |p: [f64; 2]| {
            let t = if len2 > 0.0 { (((p[0] - pa[0]) * dx + (p[1] - pa[1]) * dy) / len2).clamp(0.0, 1.0) } else { 0.0 };
            (p[0] - pa[0] - t * dx).hypot(p[1] - pa[1] - t * dy)
        };
        let (far, d) =
            (a + 1..b).map(|k| (k, distance(points[k]))).fold((a, 0.0), |best, c| if c.1 > best.1 { c } else { best });
        if d > tolerance {
            keep[far] = true;
            stack.push((a, far));
            stack.push((far, b));
        }
    }
    points.iter().zip(keep).filter(|(_, k)| *k).map(|(p, _)| *p).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_swept_path_covers_the_path_and_little_more() {
        // An L: 10 m east, then 6 m north, driven twice.
        let mut points: Vec<[f64; 2]> =
            (0..=20).map(|k| [0.5 * k as f64, 0.0]).chain((1..=12).map(|k| [10.0, 0.5 * k as f64])).collect();
        let back: Vec<[f64; 2]> = points.iter().rev().copied().collect();
        points.extend(back);
        let polys = swept_path(&points, 1.0);
        assert_eq!(polys.len(), 2, "{polys:?}");
        let inside = |p: [f64; 2]| polys.iter().any(|poly| polygon_contains(poly, p));
        for p in &points {
            assert!(inside(*p), "{p:?}");
        }
        assert!(inside([5.0, 0.9]) && inside([10.9, 3.0]) && inside([10.9, -0.9]));
        assert!(!inside([5.0, 1.1]) && !inside([5.0, 3.0]) && !inside([12.0, 3.0]));
        assert_eq!(bounds_of(points.iter().copied(), 2.0), ([-2.0, -2.0], [12.0, 8.0]));
        assert_eq!(swept_path(&[[1.0, 1.0]], 0.5).len(), 1);
    }
}
