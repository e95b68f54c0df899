//! What the camera saw, under `camera/image`: the image at a frame (raw
//! `sensor_msgs/Image` pixels in Rerun's own formats, a `CompressedImage`
//! passed through as the JPEG or PNG it is), the pinhole of `CameraInfo`'s K,
//! the detections' boxes with class and score, and the map's landmarks
//! projected from the estimate and from the ground truth, labelled by id and
//! coloured by their association at the estimate as in the 2D view.
//!
//! The projection: a landmark at `p` (map frame, on the camera's plane: the
//! map is 2D) seen from a camera at `c` with yaw `psi` has forward
//! `f = (p - c) . (cos psi, sin psi)` and left `l = (p - c) . (-sin psi, cos psi)`;
//! its column is `u = cx - fx l / f` (the inverse of the decoder's bearing,
//! `atan2(cx - u, fx)`), its row the horizon `cy`. Landmarks behind the
//! camera, beyond the sensor's range or outside the image are left out.

use rerun::{
    Boxes2D, ChannelDatatype, ColorModel, DepthImage, EncodedImage, Image, Points2D, RecordingStream,
    RecordingStreamResult,
};

use super::{CLUTTER_COLOR, GROUND_TRUTH_COLOR, MISSED_COLOR, class_color, color};
use crate::geometry::Pose2;
use crate::map::SemanticMap;
use crate::model::SensorModel;
use crate::replay::FrameRecord;
use crate::replay::input::{Camera, Input, Picture};

/// Which camera images a replay logs (`--images`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Images {
    /// None.
    Off,
    /// The image of each detection frame (at its stamp, within [`FRAME_IMAGE_TOLERANCE_NS`]).
    Frames,
    /// Every image, at its own time.
    All,
}

/// An image belongs to a detection frame within this of its stamp (50 ms: detectors stamp their output
/// with the image's stamp; this allows a republished image's own stamp).
pub const FRAME_IMAGE_TOLERANCE_NS: i64 = 50_000_000;

pub mod paths {
    pub const IMAGE: &str = "camera/image";
    pub const BOXES: &str = "camera/image/detections";
    pub const LANDMARKS_ESTIMATE: &str = "camera/image/landmarks/estimate";
    pub const LANDMARKS_GROUND_TRUTH: &str = "camera/image/landmarks/ground_truth";
}

/// An image in one of Rerun's archetypes.
pub enum Logged {
    Color(Box<Image>),
    Depth(Box<DepthImage>),
    Encoded(Box<EncodedImage>),
}

/// The rows of `data` without the padding past `row` bytes (ROS `step`); `None` when `data` does not hold them.
fn pack_rows(data: &[u8], height: usize, step: usize, row: usize) -> Option<Vec<u8>> {
    if step < row || data.len() < step.checked_mul(height)? {
        return None;
    }
    if step == row {
        return Some(data[..row * height].to_vec());
    }
    Some((0..height).flat_map(|r| &data[r * step..r * step + row]).copied().collect())
}

/// Words of `word` bytes from big-endian to the little-endian order Rerun reads.
fn to_little_endian(buf: &mut [u8], word: usize) {
    if word > 1 {
        buf.chunks_exact_mut(word).for_each(|c| c.reverse());
    }
}

/// `picture` as Rerun shows it; `None` for an encoding Rerun has no format for (the decoder lets through
/// only the encodings of `io::decode::bytes_per_pixel`).
pub fn to_rerun(picture: &Picture) -> Option<Logged> {
    match picture {
        Picture::Unshown(_) => None,
        Picture::Encoded { format, data } => {
            let f = format.to_ascii_lowercase();
            let media = if f.contains("png") { rerun::MediaType::PNG } else { rerun::MediaType::JPEG };
            Some(Logged::Encoded(Box::new(EncodedImage::new(data.clone()).with_media_type(media))))
        }
        Picture::Raw { width, height, encoding, big_endian, step, data } => {
            enum K {
                C(ColorModel, ChannelDatatype),
                D(ChannelDatatype, f32),
            }
            let (k, bpp, word) = match encoding.as_str() {
                "rgb8" => (K::C(ColorModel::RGB, ChannelDatatype::U8), 3, 1),
                "bgr8" | "8UC3" => (K::C(ColorModel::BGR, ChannelDatatype::U8), 3, 1),
                "rgba8" => (K::C(ColorModel::RGBA, ChannelDatatype::U8), 4, 1),
                "bgra8" | "8UC4" => (K::C(ColorModel::BGRA, ChannelDatatype::U8), 4, 1),
                "mono8" | "8UC1" => (K::C(ColorModel::L, ChannelDatatype::U8), 1, 1),
                "mono16" => (K::C(ColorModel::L, ChannelDatatype::U16), 2, 2),
                // Depth: millimetres as 16-bit, metres as float (the ROS conventions).
                "16UC1" => (K::D(ChannelDatatype::U16, 1000.0), 2, 2),
                "32FC1" => (K::D(ChannelDatatype::F32, 1.0), 4, 4),
                _ => return None,
            };
            let (w, h) = (*width as usize, *height as usize);
            let mut buf = pack_rows(data, h, *step as usize, w.checked_mul(bpp)?)?;
            if *big_endian {
                to_little_endian(&mut buf, word);
            }
            Some(match k {
                K::C(model, dt) => {
                    Logged::Color(Box::new(Image::from_color_model_and_bytes(buf, [*width, *height], model, dt)))
                }
                K::D(dt, meter) => Logged::Depth(Box::new(
                    DepthImage::from_data_type_and_bytes(buf, [*width, *height], dt).with_meter(meter),
                )),
            })
        }
    }
}

/// The column of map point `p` in the image of a camera at `camera_pose` (map frame), if in front, in range and in the image.
pub fn project(camera: &Camera, camera_pose: &Pose2, p: [f64; 2], max_range_m: f64) -> Option<f64> {
    let (u, forward, range) = camera.column_of_point(camera_pose, p)?;
    (forward > 1e-6 && range <= max_range_m && (0.0..=f64::from(camera.width)).contains(&u)).then_some(u)
}

/// The camera's pose in the map frame when the robot is at `pose`.
fn camera_pose(model: &SensorModel, pose: &Pose2) -> Pose2 {
    let [x, y] = model.camera_position(pose);
    Pose2::new(x, y, pose.theta + model.params().detection.camera_yaw_rad)
}

/// The pinhole of `camera` (CameraInfo's K and size), static at [`paths::IMAGE`].
pub fn log_pinhole(rec: &RecordingStream, camera: &Camera) -> RecordingStreamResult<()> {
    let projection = rerun::components::PinholeProjection::from_focal_length_and_principal_point(
        [camera.fx as f32, camera.fy as f32],
        [camera.cx as f32, camera.cy as f32],
    );
    rec.log_static(
        paths::IMAGE,
        &rerun::Pinhole::new(projection).with_resolution([camera.width as f32, camera.height as f32]),
    )
}

/// Over the image: the detections' boxes and the landmarks projected from the estimate and the ground truth.
pub fn log_overlays(
    rec: &RecordingStream,
    f: &FrameRecord,
    camera: &Camera,
    model: &SensorModel,
    map: &SemanticMap,
) -> RecordingStreamResult<()> {
    let classes = model.classes();
    let m = &f.marginals;
    // Boxes: the detector's, coloured by the class, grey when clutter is the likeliest source.
    let (mut centers, mut sizes, mut colors, mut labels) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for (j, (d, b)) in f.detections.iter().zip(&f.boxes).enumerate() {
        let Some([u, v, w, h]) = *b else { continue };
        centers.push([u as f32, v as f32]);
        sizes.push([w as f32, h as f32]);
        let clutter = j < m.clutter.len() && m.best_for_detection(j).0.is_none();
        colors.push(color(if clutter { CLUTTER_COLOR } else { class_color(d.class.0) }));
        labels.push(format!("{} {:.2}", classes[d.class.0], d.score));
    }
    rec.log(
        paths::BOXES,
        &Boxes2D::from_centers_and_sizes(centers, sizes).with_colors(colors).with_labels(labels).with_radii([2.0f32]),
    )?;
    let max_range = model.params().detection.max_range_m;
    let horizon = camera.cy as f32;
    let landmarks = map.landmarks();
    // From the estimate: associated (class colour), missed (red), else faint.
    let est = camera_pose(model, &f.report.estimate.pose);
    let (mut pts, mut cols, mut ids) = (Vec::new(), Vec::new(), Vec::new());
    for (k, l) in landmarks.iter().enumerate() {
        let Some(u) = project(camera, &est, l.position, max_range) else { continue };
        let row = m.objects.iter().position(|&o| o == k);
        let c = match row {
            Some(i) if m.missed[i] > 0.5 => MISSED_COLOR,
            Some(i) if (0..m.detections).any(|j| m.p(i, j) > 0.2) => class_color(l.class.0),
            _ => {
                let [r, g, b, _] = class_color(l.class.0);
                [r, g, b, 90]
            }
        };
        pts.push([u as f32, horizon]);
        cols.push(color(c));
        ids.push(format!("#{}", l.id));
    }
    rec.log(paths::LANDMARKS_ESTIMATE, &Points2D::new(pts).with_colors(cols).with_labels(ids).with_radii([7.0f32]))?;
    // From the ground truth, a row below, in the ground truth's colour.
    match f.ground_truth {
        Some(gt) => {
            let cam = camera_pose(model, &gt);
            let (pts, ids): (Vec<[f32; 2]>, Vec<String>) = landmarks
                .iter()
                .filter_map(|l| {
                    project(camera, &cam, l.position, max_range)
                        .map(|u| ([u as f32, horizon + 24.0], format!("#{}", l.id)))
                })
                .unzip();
            rec.log(
                paths::LANDMARKS_GROUND_TRUTH,
                &Points2D::new(pts)
                    .with_colors([color(GROUND_TRUTH_COLOR)])
                    .with_labels(ids)
                    .with_show_labels(false)
                    .with_radii([5.0f32]),
            )
        }
        None => rec.log(paths::LANDMARKS_GROUND_TRUTH, &rerun::Clear::flat()),
    }
}

/// The camera's part of a replay's logging: holds the images until their
/// frame comes out of the replay (frames are released once their ground
/// truth is settled), logs the pinhole once `CameraInfo` is known.
pub struct CameraLog {
    mode: Images,
    camera: Option<Camera>,
    pinhole_logged: bool,
    pending: std::collections::BTreeMap<i64, Picture>,
    /// Why images were not shown, each said once in the log.
    unshown: std::collections::BTreeSet<String>,
}

impl CameraLog {
    /// `camera`: the first `CameraInfo` (the probe's), if any.
    pub fn new(mode: Images, camera: Option<Camera>) -> Self {
        Self { mode, camera, pinhole_logged: false, pending: Default::default(), unshown: Default::default() }
    }

    /// Passes `input` on with its picture taken out (kept for its frame, or logged at once with
    /// [`Images::All`] at `frame`, the frame being stepped); notes a `CameraInfo`.
    pub fn take(&mut self, rec: Option<&RecordingStream>, input: Input, frame: u64) -> RecordingStreamResult<Input> {
        match input {
            Input::CameraImage { t_ns, picture: Some(p) } => {
                match (self.mode, rec) {
                    (Images::All, Some(rec)) => {
                        super::set_time(rec, frame, t_ns);
                        self.log_image(rec, &p)?;
                    }
                    (Images::Frames, Some(_)) => {
                        self.pending.insert(t_ns, *p);
                    }
                    _ => {}
                }
                Ok(Input::CameraImage { t_ns, picture: None })
            }
            Input::CameraInfo { camera, .. } => {
                if self.camera != Some(camera) {
                    self.pinhole_logged = false;
                }
                self.camera = Some(camera);
                Ok(input)
            }
            other => Ok(other),
        }
    }

    fn log_image(&mut self, rec: &RecordingStream, p: &Picture) -> RecordingStreamResult<()> {
        if let Picture::Unshown(why) = p {
            if self.unshown.insert(why.clone()) {
                let text = format!("camera images not shown: {why}");
                rec.log(super::paths::LOG, &rerun::TextLog::new(text).with_level(rerun::TextLogLevel::WARN))?;
            }
            return Ok(());
        }
        if let (false, Some(c)) = (self.pinhole_logged, &self.camera) {
            log_pinhole(rec, c)?;
            self.pinhole_logged = true;
        }
        match to_rerun(p) {
            Some(Logged::Color(i)) => rec.log(paths::IMAGE, &*i),
            Some(Logged::Depth(i)) => rec.log(paths::IMAGE, &*i),
            Some(Logged::Encoded(i)) => rec.log(paths::IMAGE, &*i),
            None => Ok(()),
        }
    }

    /// A frame out of the replay: its image (the nearest within [`FRAME_IMAGE_TOLERANCE_NS`]),
    /// the boxes and the projections; images older than the frame are dropped.
    pub fn log_frame(
        &mut self,
        rec: &RecordingStream,
        f: &FrameRecord,
        model: &SensorModel,
        map: &SemanticMap,
    ) -> RecordingStreamResult<()> {
        if self.mode == Images::Off {
            return Ok(());
        }
        if self.mode == Images::Frames {
            let near = self
                .pending
                .range(f.t_ns - FRAME_IMAGE_TOLERANCE_NS..=f.t_ns + FRAME_IMAGE_TOLERANCE_NS)
                .min_by_key(|(t, _)| t.abs_diff(f.t_ns))
                .map(|(t, _)| *t);
            if let Some(p) = near.and_then(|t| self.pending.remove(&t)) {
                self.log_image(rec, &p)?;
            }
            self.pending = self.pending.split_off(&(f.t_ns - FRAME_IMAGE_TOLERANCE_NS));
        }
        // Without CameraInfo the image is shown, with nothing drawn over it (no K to project with).
        let Some(camera) = self.camera else { return Ok(()) };
        if !self.pinhole_logged {
            log_pinhole(rec, &camera)?;
            self.pinhole_logged = true;
        }
        log_overlays(rec, f, &camera, model, map)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_projected_landmark_is_where_its_bearing_puts_it() {
        let camera = Camera::with_fov(94f64.to_radians());
        let pose = Pose2::new(1.0, 2.0, 0.3);
        for bearing in [-0.6, -0.1, 0.0, 0.4] {
            let r = 4.0;
            let p = [pose.x + r * (pose.theta + bearing).cos(), pose.y + r * (pose.theta + bearing).sin()];
            let u = project(&camera, &pose, p, 10.0).unwrap();
            assert!((camera.bearing_of_column(u) - bearing).abs() < 1e-12, "{bearing}");
        }
        assert_eq!(
            project(&camera, &pose, [pose.x - 3.0 * pose.theta.cos(), pose.y - 3.0 * pose.theta.sin()], 10.0),
            None
        );
        assert_eq!(
            project(&camera, &pose, [pose.x + 20.0 * pose.theta.cos(), pose.y + 20.0 * pose.theta.sin()], 10.0),
            None
        );
    }

    #[test]
    fn padded_rows_are_packed_and_big_endian_words_swapped() {
        // 2 x 2 mono16, big-endian, rows padded to 6 bytes.
        let data = vec![0, 1, 0, 2, 9, 9, 0, 3, 0, 4, 9, 9];
        let mut packed = pack_rows(&data, 2, 6, 4).unwrap();
        assert_eq!(packed, [0, 1, 0, 2, 0, 3, 0, 4]);
        to_little_endian(&mut packed, 2);
        assert_eq!(packed, [1, 0, 2, 0, 3, 0, 4, 0]);
        let p = Picture::Raw { width: 2, height: 2, encoding: "mono16".into(), big_endian: true, step: 6, data };
        assert!(matches!(to_rerun(&p), Some(Logged::Color(_))));
        // Fewer bytes than the size needs, or a step shorter than a row: not shown, no panic.
        let raw = |width, encoding: &str, step, data| Picture::Raw {
            width,
            height: 2,
            encoding: encoding.into(),
            big_endian: false,
            step,
            data,
        };
        assert!(to_rerun(&raw(2, "mono16", 6, vec![0; 7])).is_none());
        assert!(to_rerun(&raw(4, "mono8", 2, vec![0; 8])).is_none());
        assert!(to_rerun(&raw(1, "yuv422", 2, vec![0; 4])).is_none());
    }
}
