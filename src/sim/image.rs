//! Synthetic camera images for simulated recordings (beyond the paper, for
//! the viewer): what a pinhole camera at the true pose would see of the
//! world's objects, drawn as flat boxes on a wall-and-floor background, and
//! the 2D box of each object for the detections that came from it.
//!
//! Geometry: an object at range `r` (along the optical axis, `forward`) and
//! column `u` (the pinhole's, `u = cx - fx left / forward`) stands on the
//! floor `CAMERA_HEIGHT_M` below the camera; it is `OBJECT_SIZE_M` of its
//! class wide and tall, so `fx w / r` by `fy h / r` pixels, its bottom at
//! `cy + fy CAMERA_HEIGHT_M / r`. Nearer objects are drawn over farther ones.
//! Images are PNG (`sensor_msgs/CompressedImage`, format `png`): flat
//! colours compress to a few kB a frame.

use crate::geometry::Pose2;
use crate::map::SemanticMap;
use crate::palette::class_color;
use crate::replay::input::Camera;

/// Height of the camera above the floor, m.
pub const CAMERA_HEIGHT_M: f64 = 0.5;
/// Width and height of class 0 (a door) and of the others (a chair), m.
pub const OBJECT_SIZE_M: [[f64; 2]; 2] = [[0.9, 2.0], [0.5, 0.9]];

fn size_of(class: usize) -> [f64; 2] {
    OBJECT_SIZE_M[class.min(1)]
}

/// How the synthetic images are drawn: from the camera's mount `(x_m, y_m, yaw_rad)` on the robot, up to a range.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SyntheticImages {
    pub camera_mount: (f64, f64, f64),
    pub max_range_m: f64,
}

/// A box in the image: `[centre u, centre v, width, height]` (pixels).
pub type PixelBox = [f64; 4];

/// The box of a map point of class `class` seen from `camera_pose`, if in front of the camera within `max_range_m`.
pub fn object_box(
    camera: &Camera,
    camera_pose: &Pose2,
    p: [f64; 2],
    class: usize,
    max_range_m: f64,
) -> Option<PixelBox> {
    let (u, forward, range) = camera.column_of_point(camera_pose, p)?;
    if forward <= 0.2 || range > max_range_m {
        return None;
    }
    let [w, h] = size_of(class);
    let bottom = camera.cy + camera.fy * CAMERA_HEIGHT_M / forward;
    let (bw, bh) = (camera.fx * w / forward, camera.fy * h / forward);
    Some([u, bottom - 0.5 * bh, bw, bh])
}

/// The image seen from `camera_pose` (the camera's pose in the map frame), as PNG bytes.
pub fn render_png(camera: &Camera, camera_pose: &Pose2, map: &SemanticMap, max_range_m: f64) -> Vec<u8> {
    let (w, h) = (camera.width as usize, camera.height as usize);
    let horizon = camera.cy.clamp(0.0, h as f64) as usize;
    let mut px = vec![0u8; w * h * 3];
    for (row, line) in px.chunks_exact_mut(w * 3).enumerate() {
        let c: [u8; 3] = if row < horizon { [214, 214, 218] } else { [128, 118, 104] };
        line.chunks_exact_mut(3).for_each(|p| p.copy_from_slice(&c));
    }
    let mut boxes: Vec<(f64, PixelBox, [u8; 4])> = map
        .landmarks()
        .iter()
        .filter_map(|l| {
            let b = object_box(camera, camera_pose, l.position, l.class.0, max_range_m)?;
            let range = (l.position[0] - camera_pose.x).hypot(l.position[1] - camera_pose.y);
            Some((range, b, class_color(l.class.0)))
        })
        .collect();
    boxes.sort_by(|a, b| b.0.total_cmp(&a.0));
    for (_, [u, v, bw, bh], [r, g, b, _]) in boxes {
        let clamp = |x: f64, hi: usize| x.round().clamp(0.0, hi as f64) as usize;
        let (x0, x1) = (clamp(u - 0.5 * bw, w), clamp(u + 0.5 * bw, w));
        let (y0, y1) = (clamp(v - 0.5 * bh, h), clamp(v + 0.5 * bh, h));
        for y in y0..y1 {
            for x in x0..x1 {
                // A darker rim so neighbouring objects of a class stay apart.
                let edge = x <= x0 + 1 || x + 2 >= x1 || y <= y0 + 1 || y + 2 >= y1;
                let k = if edge { 0.6 } else { 1.0 };
                let o = (y * w + x) * 3;
                px[o..o + 3].copy_from_slice(&[
                    (f64::from(r) * k) as u8,
                    (f64::from(g) * k) as u8,
                    (f64::from(b) * k) as u8,
                ]);
            }
        }
    }
    let mut out = Vec::new();
    let mut e = png::Encoder::new(&mut out, camera.width, camera.height);
    e.set_color(png::ColorType::Rgb);
    e.set_depth(png::BitDepth::Eight);
    e.set_compression(png::Compression::High);
    let mut writer = e.write_header().expect("writing a PNG to memory cannot fail");
    writer.write_image_data(&px).expect("the buffer is width x height x 3");
    writer.finish().expect("writing a PNG to memory cannot fail");
    out
}

/// Frame `k` (0-based) of `run` as `images` draws it: the PNG, and the box of each detection's object
/// (`None` for a false alarm); `None` past the run.
pub fn frame(
    run: &super::SimRun,
    k: usize,
    camera: &Camera,
    images: SyntheticImages,
) -> Option<(Vec<u8>, Vec<Option<PixelBox>>)> {
    let (_, truth) = run.truth_at_frames.get(k)?;
    let (x, y, yaw) = images.camera_mount;
    let [cx, cy] = truth.point_at([x, y]);
    let cam = Pose2::new(cx, cy, truth.theta + yaw);
    let png = render_png(camera, &cam, &run.map, images.max_range_m);
    let boxes = run.sources_at_frames.get(k).map_or_else(Vec::new, |sources| {
        sources
            .iter()
            .map(|id| {
                let l = run.map.landmarks().iter().find(|l| Some(l.id) == *id)?;
                object_box(camera, &cam, l.position, l.class.0, f64::INFINITY)
            })
            .collect()
    });
    Some((png, boxes))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{ClassId, Landmark};

    #[test]
    fn an_object_ahead_is_centred_and_shrinks_with_range() {
        let camera = Camera::with_fov(94f64.to_radians());
        let pose = Pose2::new(0.0, 0.0, 0.0);
        let near = object_box(&camera, &pose, [2.0, 0.0], 0, 10.0).unwrap();
        let far = object_box(&camera, &pose, [4.0, 0.0], 0, 10.0).unwrap();
        assert!((near[0] - camera.cx).abs() < 1e-9 && (near[2] - 2.0 * far[2]).abs() < 1e-9);
        assert!(object_box(&camera, &pose, [-2.0, 0.0], 0, 10.0).is_none());
        let map = SemanticMap::new(
            vec!["door".into(), "chair".into()],
            vec![Landmark { id: 0, class: ClassId(0), position: [3.0, 0.5], yaw_rad: 0.0, ..Default::default() }],
        )
        .unwrap();
        let png = render_png(&camera, &pose, &map, 10.0);
        assert!(png.starts_with(b"\x89PNG") && png.len() < 20_000, "{} bytes", png.len());
    }
}
