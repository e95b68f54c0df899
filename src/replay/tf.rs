//! A transform tree over time, as tf2 keeps one (beyond the paper): each
//! frame's pose in its parent, static (valid at all times, `/tf_static`) or
//! sampled (`/tf`), looked up between any two frames of the tree at a
//! time. A sampled edge is interpolated between the samples either side
//! (translation linearly, rotation by slerp); when only one side lies
//! within the hold tolerance it is held, and beyond it the lookup fails:
//! never a stale transform. The replay takes its ground truth from
//! `map -> base_link`, its motion from `odom -> base_link` and the camera
//! mount from `base_link -> camera` this way.

use std::collections::{BTreeMap, VecDeque};

use nalgebra::{Isometry3, Translation3, Vector3};

use crate::geometry::{Pose2, wrap_angle};

/// One frame's pose in its parent.
#[derive(Clone, Debug)]
struct Edge {
    parent: String,
    fixed: Option<Isometry3<f64>>,
    samples: VecDeque<(i64, Isometry3<f64>)>,
}

/// The tree, keyed by child frame (a frame has one parent).
#[derive(Clone, Debug)]
pub struct TfTree {
    edges: BTreeMap<String, Edge>,
    hold_ns: i64,
}

/// Longest chain walked (a cycle in a broken tree stops there).
const MAX_DEPTH: usize = 64;

impl TfTree {
    /// A tree whose sampled edges are held at most `hold_ns` from a sample.
    pub fn new(hold_ns: i64) -> Self {
        Self { edges: BTreeMap::new(), hold_ns: hold_ns.max(0) }
    }

    /// Adds `parent_from_child` at `t_ns` (or for all times, when static).
    /// A frame given a new parent forgets its old edge.
    pub fn insert(&mut self, parent: &str, child: &str, t_ns: i64, transform: Isometry3<f64>, is_static: bool) {
        if parent == child || parent.is_empty() || child.is_empty() {
            return;
        }
        let edge = self.edges.entry(child.to_string()).or_insert_with(|| Edge {
            parent: parent.to_string(),
            fixed: None,
            samples: VecDeque::new(),
        });
        if edge.parent != parent {
            *edge = Edge { parent: parent.to_string(), fixed: None, samples: VecDeque::new() };
        }
        if is_static {
            edge.fixed = Some(transform);
            return;
        }
        let k = edge.samples.partition_point(|(t, _)| *t <= t_ns);
        if k > 0 && edge.samples[k - 1].0 == t_ns {
            edge.samples[k - 1].1 = transform;
        } else {
            edge.samples.insert(k, (t_ns, transform));
        }
    }

    /// Whether `frame` is `of` or one of its ancestors.
    pub fn is_ancestor_or_self(&self, frame: &str, of: &str) -> bool {
        self.ancestors(of).iter().any(|f| f == frame)
    }

    /// `frame`, its parent, its grandparent, ... up to the root.
    fn ancestors(&self, frame: &str) -> Vec<String> {
        let mut out = vec![frame.to_string()];
        while let Some(e) = self.edges.get(out.last().expect("non-empty")) {
            if out.len() > MAX_DEPTH || out.contains(&e.parent) {
                break;
            }
            out.push(e.parent.clone());
        }
        out
    }

    /// `parent_from_child` of one edge at `t_ns`.
    fn edge_at(&self, child: &str, t_ns: i64) -> Option<Isometry3<f64>> {
        let e = self.edges.get(child)?;
        if let Some(f) = e.fixed {
            return Some(f);
        }
        let k = e.samples.partition_point(|(t, _)| *t <= t_ns);
        let near = |s: Option<&(i64, Isometry3<f64>)>| s.copied().filter(|(t, _)| (t - t_ns).abs() <= self.hold_ns);
        match (near(k.checked_sub(1).and_then(|i| e.samples.get(i))), near(e.samples.get(k))) {
            (Some((tb, b)), Some((ta, a))) if ta > tb => {
                let w = (t_ns - tb) as f64 / (ta - tb) as f64;
                let translation = b.translation.vector.lerp(&a.translation.vector, w);
                let rotation = b.rotation.try_slerp(&a.rotation, w, 1e-12).unwrap_or(if w < 0.5 {
                    b.rotation
                } else {
                    a.rotation
                });
                Some(Isometry3::from_parts(Translation3::from(translation), rotation))
            }
            (Some((_, p)), _) | (None, Some((_, p))) => Some(p),
            (None, None) => None,
        }
    }

    /// `root_from_frame` for the chain from `frame` up to (not including) `up_to`.
    fn chain(&self, frames: &[String], t_ns: i64) -> Option<Isometry3<f64>> {
        let mut acc = Isometry3::identity();
        for f in frames {
            acc = self.edge_at(f, t_ns)? * acc;
        }
        Some(acc)
    }

    /// Inserts the static transforms among `transforms` (`Input::Transform`,
    /// as `/tf_static` at the recording's start gives them: valid at all
    /// times; other inputs are passed over).
    pub fn insert_static(&mut self, transforms: &[crate::replay::input::Input]) {
        for t in transforms {
            if let crate::replay::input::Input::Transform { parent, child, transform, t_ns, .. } = t {
                self.insert(parent, child, *t_ns, *transform, true);
            }
        }
    }

    /// `below`'s planar pose in `above` at `t_ns` ([`planar`] of the
    /// lookup), when `above` is an ancestor of `below` and the transform's
    /// translation and heading are finite: the ground truth (`map -> base`)
    /// and the odometry (`odom -> base`) a replay, `semloc map` and
    /// `semloc calibrate` take from the tree.
    pub fn planar_pose(&self, above: &str, below: &str, t_ns: i64) -> Option<Pose2> {
        if !self.is_ancestor_or_self(above, below) {
            return None;
        }
        self.lookup(above, below, t_ns).map(|t| planar(&t)).filter(Pose2::is_finite)
    }

    /// `target_from_source` at `t_ns`: `source`'s pose in `target`; `None`
    /// when they are not connected or an edge has no sample near `t_ns`.
    pub fn lookup(&self, target: &str, source: &str, t_ns: i64) -> Option<Isometry3<f64>> {
        let up_source = self.ancestors(source);
        let up_target = self.ancestors(target);
        let common = up_source.iter().position(|f| up_target.contains(f))?;
        let k = up_target.iter().position(|f| *f == up_source[common]).expect("common");
        let ancestor_from_source = self.chain(&up_source[..common], t_ns)?;
        let ancestor_from_target = self.chain(&up_target[..k], t_ns)?;
        Some(ancestor_from_target.inverse() * ancestor_from_source)
    }

    /// Forgets samples older than `t_ns` minus the hold tolerance, keeping
    /// each edge's newest one.
    pub fn forget_before(&mut self, t_ns: i64) {
        let horizon = t_ns.saturating_sub(self.hold_ns);
        for e in self.edges.values_mut() {
            while e.samples.len() > 1 && e.samples[1].0 < horizon {
                e.samples.pop_front();
            }
        }
    }
}

/// The planar pose of a 3D transform: its translation's x, y and the yaw
/// of its x axis.
pub fn planar(t: &Isometry3<f64>) -> Pose2 {
    let x_axis = t.rotation * Vector3::x();
    Pose2::new(t.translation.x, t.translation.y, wrap_angle(x_axis.y.atan2(x_axis.x)))
}

/// Whether a camera frame follows the optical convention (REP 103: z
/// forward, x right, y down): its name says so (`*_optical_frame`, as
/// `camera_info_manager` and the drivers name them).
pub fn is_optical(frame_id: &str) -> bool {
    frame_id.contains("optical")
}

/// The bearing (radians, left positive) of a point given in the camera
/// frame `frame_id`: optical (see [`is_optical`]) or a body frame (x
/// forward, y left).
pub fn bearing_in_frame(frame_id: &str, p: [f64; 3]) -> f64 {
    if is_optical(frame_id) { (-p[0]).atan2(p[2]) } else { p[1].atan2(p[0]) }
}

/// The camera's mount in the robot frame from `base_from_camera`:
/// `(x_m, y_m, yaw_rad)`, the yaw being that of its optical axis (`z` of
/// an optical frame, `x` of a body frame).
pub fn camera_mount(base_from_camera: &Isometry3<f64>, optical: bool) -> (f64, f64, f64) {
    let axis = base_from_camera.rotation * if optical { Vector3::z() } else { Vector3::x() };
    (base_from_camera.translation.x, base_from_camera.translation.y, axis.y.atan2(axis.x))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::UnitQuaternion;

    fn planar_iso(x: f64, y: f64, yaw: f64) -> Isometry3<f64> {
        Isometry3::from_parts(Translation3::new(x, y, 0.0), UnitQuaternion::from_euler_angles(0.0, 0.0, yaw))
    }

    #[test]
    fn map_to_base_chains_interpolates_and_holds_within_the_tolerance_only() {
        let mut tf = TfTree::new(100);
        tf.insert("map", "odom", 0, planar_iso(1.0, 0.0, 0.5), false);
        tf.insert("odom", "base_link", 0, planar_iso(0.0, 0.0, 0.0), false);
        tf.insert("odom", "base_link", 100, planar_iso(2.0, 0.0, 0.2), false);
        tf.insert("base_link", "camera", 7, planar_iso(0.3, 0.0, 0.0), true);
        // map -> odom held (one sample), odom -> base halfway.
        let p = planar(&tf.lookup("map", "base_link", 50).unwrap());
        let (s, c) = 0.5f64.sin_cos();
        assert!((p.x - (1.0 + c)).abs() < 1e-12 && (p.y - s).abs() < 1e-12 && (p.theta - 0.6).abs() < 1e-12, "{p:?}");
        // The camera, static, through the chain; the inverse direction too.
        let cam = planar(&tf.lookup("map", "camera", 100).unwrap());
        let back = planar(&tf.lookup("camera", "map", 100).unwrap());
        let id = cam.compose(&back);
        assert!(id.x.abs() < 1e-12 && id.y.abs() < 1e-12 && id.theta.abs() < 1e-12);
        // Beyond the hold of map -> odom's only sample: nothing, not a stale pose.
        assert!(tf.lookup("map", "base_link", 150).is_none());
        assert!(tf.lookup("map", "nowhere", 50).is_none());
        assert!(tf.is_ancestor_or_self("odom", "base_link") && !tf.is_ancestor_or_self("camera", "base_link"));
        // Forgetting keeps each edge's newest sample: odom -> base is then held, not interpolated.
        tf.forget_before(10_000);
        assert_eq!(planar(&tf.lookup("odom", "base_link", 50).unwrap()).x, 2.0);
    }

    #[test]
    fn an_optical_frame_looks_along_its_z_axis() {
        // REP 103: base_link -> camera_optical is roll -90 deg, yaw -90 deg for a camera looking forward.
        let q = UnitQuaternion::from_euler_angles(-std::f64::consts::FRAC_PI_2, 0.0, -std::f64::consts::FRAC_PI_2);
        let t = Isometry3::from_parts(Translation3::new(0.3, -0.05, 0.4), q);
        let (x, y, yaw) = camera_mount(&t, true);
        assert!((x - 0.3).abs() < 1e-12 && (y + 0.05).abs() < 1e-12 && yaw.abs() < 1e-12, "{yaw}");
        let (_, _, body_yaw) = camera_mount(&planar_iso(0.0, 0.0, 0.4), false);
        assert!((body_yaw - 0.4).abs() < 1e-12);
        // A point straight ahead, 2 m, slightly left: optical x is right, so negative.
        let b = bearing_in_frame("camera_optical_frame", [-0.2, 0.0, 2.0]);
        assert!((b - 0.1f64.atan()).abs() < 1e-12);
    }

    #[test]
    fn a_cycle_in_a_broken_tree_does_not_hang() {
        let mut tf = TfTree::new(10);
        tf.insert("a", "b", 0, planar_iso(1.0, 0.0, 0.0), true);
        tf.insert("b", "a", 0, planar_iso(2.0, 0.0, 0.0), true);
        // The lookups run on a thread so that a hang fails the test instead of stalling it.
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let results = (tf.lookup("a", "c", 0), tf.lookup("a", "b", 0), tf.is_ancestor_or_self("a", "b"));
            tx.send(results).ok();
        });
        let (unconnected, within, ancestor) =
            rx.recv_timeout(std::time::Duration::from_secs(10)).expect("lookups in a cyclic tree return");
        assert!(unconnected.is_none(), "a frame outside the tree is not found");
        // b is the first common frame of the two walks up (each stops where the
        // cycle closes), so b's pose in a comes from a's edge: (b_from_a)^-1.
        let p = planar(&within.expect("a and b are connected"));
        assert!((p.x + 2.0).abs() < 1e-12 && p.y.abs() < 1e-12 && p.theta.abs() < 1e-12, "{p:?}");
        assert!(ancestor);
    }
}
