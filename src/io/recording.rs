//! Recordings as semloc reads them: an MCAP file's channels given roles, and
//! its messages decoded into the replay's time-stamped inputs
//! (`replay::input`). Writing simulated runs is `sim::write`'s. semloc's
//! JSON messages are `io::json`'s; decoding one message is `io::decode`'s.
//!
//! A message that cannot be used (it does not decode, a field is not
//! finite, its stamp is far from its log time, ...) is skipped and counted
//! with its reason (`io::faults`), and so is one detection in a message
//! that cannot be (outside the image or the field of view, unknown class,
//! no hypothesis): reading goes on. Only a damaged file is an error.

use super::reorder::ByStamp;
use std::cell::RefCell;
use std::collections::BTreeMap;
use std::path::Path;
use std::rc::Rc;

use super::InputError;
use super::channels::{Assigned, Codec, codec_of};
pub use super::channels::{role_of, topics};
use super::decode::{Context, decode, frame_id_of};
pub use super::decode::{decode_message, isometry_of, pose_of};
use super::faults::{DetectionLimits, Skip, SkipLog, SkipReason, StampCheck, Unit};
pub use super::json::{
    JsonDetection, JsonDetections, JsonGroundTruthPose, JsonImu, JsonWheelEncoders, MessageEncoding, json_schema,
};
use super::ros2::MsgType;
use crate::replay::CLOCK_MATCH_NS;
use crate::replay::input::{Camera, Input, Role};

/// Default bound on a stamp's distance from its log time, beyond the
/// topic's usual offset: 10 s.
pub const DEFAULT_MAX_STAMP_OFFSET_NS: i64 = 10_000_000_000;

/// Per-role topic overrides, wheel joint names and the checks of the fault policy.
#[derive(Clone, Debug)]
pub struct ReadOptions {
    pub topics: BTreeMap<Role, String>,
    /// Joint names of the left and right wheels in `JointState` (default `left_wheel_joint`, `right_wheel_joint`).
    pub wheel_joints: Option<(String, String)>,
    /// What a detection must meet to be used (classes, score range, field
    /// of view); `None` checks only that its fields are finite.
    pub limits: Option<DetectionLimits>,
    /// Largest distance of a stamp from its log time beyond the topic's usual offset (ns).
    pub max_stamp_offset_ns: i64,
    /// The usual `stamp - log time` per topic (from [`Recording::probe`]);
    /// a topic not listed starts from 0.
    pub clock_offsets_ns: BTreeMap<String, i64>,
    /// Read the camera images' pixels (`Input::CameraImage::picture`); otherwise only their stamps.
    pub pictures: bool,
}

impl Default for ReadOptions {
    fn default() -> Self {
        Self {
            topics: BTreeMap::new(),
            wheel_joints: None,
            limits: None,
            max_stamp_offset_ns: DEFAULT_MAX_STAMP_OFFSET_NS,
            clock_offsets_ns: BTreeMap::new(),
            pictures: false,
        }
    }
}

/// One input read, or the error that ended the read.
pub type InputResult = Result<Input, InputError>;

/// How [`Recording::inputs_by_stamp`] orders inputs: by their stamp.
pub type StampOf = fn(&Input) -> i64;

/// A recording opened for replay: its channels with their roles.
pub struct Recording {
    file: super::mcap_file::McapFile,
    roles: BTreeMap<u16, Assigned>,
    options: ReadOptions,
    wheel_joints: (String, String),
    skips: Rc<RefCell<SkipLog>>,
    /// `stamp - log time` of the recording as a whole (the median of the
    /// topics' usual offsets): a message with an unset stamp is placed at
    /// its log time plus this, on the clock of the others' stamps (a bag
    /// recorded on wall time with simulated stamps would otherwise put it
    /// decades ahead and push everything else out of the reorder window).
    stamp_clock_offset_ns: i64,
}

/// What the start of a recording tells before it is replayed (see [`Recording::probe`]).
#[derive(Clone, Debug, Default)]
pub struct Probe {
    /// The first camera calibration, with its frame.
    pub camera: Option<(Camera, String)>,
    /// The detections' frame (header `frame_id` of the first detection message).
    pub detections_frame: Option<String>,
    /// Every static transform seen (`/tf_static`), as read.
    pub static_transforms: Vec<Input>,
    /// `(parent, child)` of every transform seen, static or not.
    pub tf_edges: std::collections::BTreeSet<(String, String)>,
    /// Median `stamp - log time` per topic.
    pub clock_offsets_ns: BTreeMap<String, i64>,
    /// Detection messages and camera stamps (CameraInfo or Image) seen, and
    /// how many detection stamps equal a camera stamp (within `CLOCK_MATCH_NS`).
    pub detection_messages: u64,
    /// Detection messages with no detection in them (a detector that publishes
    /// these is not one that skips empty frames).
    pub empty_detection_messages: u64,
    pub camera_stamps: u64,
    pub detections_on_camera_stamps: u64,
    /// Where the camera stamps came from (`CameraInfo` or `Image`).
    pub camera_clock_role: Option<Role>,
}

impl Probe {
    /// Whether the camera's own clock should number the frames: its stamps
    /// outnumber the detection messages, (nearly) every detection message
    /// carries one of them, no detection message is empty (a detector that
    /// publishes empty arrays publishes on every frame it looks at), and at
    /// most half the camera stamps lack one (a detector that looks at every
    /// third image must not have the other two count as "saw nothing"; a
    /// silent detector that misses more than half needs `frame_clock`).
    pub fn camera_clock_usable(&self) -> bool {
        self.camera_stamps > self.detection_messages
            && self.camera_stamps <= 2 * self.detection_messages
            && self.detection_messages > 0
            && self.empty_detection_messages == 0
            && self.detections_on_camera_stamps * 10 >= self.detection_messages * 9
    }
}

impl Recording {
    /// Opens `path` and assigns roles: a topic given for a role must exist
    /// and carry an accepted type; otherwise each role takes the channels
    /// whose type it accepts, and two candidates for one role is an error
    /// (except transforms: `/tf` and `/tf_static` are both read).
    pub fn open(path: &Path, options: &ReadOptions) -> Result<Self, InputError> {
        let file = super::mcap_file::McapFile::open(path)?;
        let channels = file.channels();
        let mut roles = BTreeMap::new();
        for role in Role::ALL {
            let mut chosen: Vec<_> = match options.topics.get(&role) {
                Some(topic) => {
                    let c = channels.iter().find(|c| &c.topic == topic).ok_or_else(|| InputError::Mcap {
                        path: path.into(),
                        message: format!("--{}-topic {topic}: no such topic", role.name()),
                    })?;
                    match codec_of(c) {
                        Ok((_, codec @ Codec::Cdr(ty))) if role.ros2_types().contains(&ty) => vec![(c, codec)],
                        Ok((r, _)) if r == role => vec![(c, Codec::Json)],
                        Ok((r, _)) => {
                            return Err(InputError::Mcap {
                                path: path.into(),
                                message: format!(
                                    "topic {topic} has type {} ({}), not what the {} role accepts ({})",
                                    c.schema_name,
                                    r.name(),
                                    role.name(),
                                    role.ros2_type_list()
                                ),
                            });
                        }
                        Err(why) => {
                            return Err(InputError::Mcap {
                                path: path.into(),
                                message: format!("topic {topic} cannot be the {} role: {why}", role.name()),
                            });
                        }
                    }
                }
                // A topic named for another role is that role's.
                None => channels
                    .iter()
                    .filter(|c| !options.topics.values().any(|t| *t == c.topic))
                    .filter_map(|c| codec_of(c).ok().filter(|(r, _)| *r == role).map(|(_, codec)| (c, codec)))
                    .collect(),
            };
            // image_transport's topics of one camera, `X`, `X/compressed` (and `X/compressedDepth`, ...),
            // are the same frames: `X/compressed` is taken (passed through to the viewer as it is).
            if role == Role::Image
                && chosen.len() > 1
                && let Some(k) = chosen.iter().position(|(c, _)| {
                    c.topic.strip_suffix("/compressed").is_some_and(|base| {
                        chosen.iter().all(|(o, _)| o.topic == base || o.topic.starts_with(&format!("{base}/")))
                    })
                })
            {
                chosen = vec![chosen.swap_remove(k)];
            }
            // Images are a frame clock and a picture: several image topics (RGB and depth, stereo) mean none unless one is named.
            if chosen.len() > 1 && role == Role::Image {
                continue;
            }
            if chosen.len() > 1 && role != Role::Tf {
                let names: Vec<&str> = chosen.iter().map(|(c, _)| c.topic.as_str()).collect();
                return Err(InputError::Mcap {
                    path: path.into(),
                    message: format!(
                        "several topics could be the {} role ({}): choose one with --{}-topic",
                        role.name(),
                        names.join(", "),
                        role.name()
                    ),
                });
            }
            for (c, codec) in chosen {
                roles.insert(c.id, Assigned { role, topic: c.topic.clone(), codec });
            }
        }
        let wheel_joints =
            options.wheel_joints.clone().unwrap_or((topics::LEFT_WHEEL.into(), topics::RIGHT_WHEEL.into()));
        let skips = Rc::new(RefCell::new(SkipLog::new(options.max_stamp_offset_ns, options.clock_offsets_ns.clone())));
        let mut recording =
            Self { file, roles, options: options.clone(), wheel_joints, skips, stamp_clock_offset_ns: 0 };
        recording.stamp_clock_offset_ns = recording_offset(&options.clock_offsets_ns);
        Ok(recording)
    }

    pub fn path(&self) -> &Path {
        self.file.path()
    }

    /// The `semloc` metadata record (written by `semloc simulate`), if any.
    pub fn semloc_metadata(&mut self) -> Result<Option<BTreeMap<String, String>>, InputError> {
        self.file.metadata("semloc")
    }

    /// The skip log: every message (or detection) passed over so far, with
    /// its reason, and the messages read per topic. Shared: hold it while
    /// iterating the inputs to see each skip as it happens.
    pub fn skips(&self) -> Rc<RefCell<SkipLog>> {
        Rc::clone(&self.skips)
    }

    /// Replaces the checks (e.g. once the model is known after [`Self::probe`]);
    /// the skip log starts afresh.
    pub fn set_checks(&mut self, limits: Option<DetectionLimits>, clock_offsets_ns: BTreeMap<String, i64>) {
        self.options.limits = limits;
        self.stamp_clock_offset_ns = recording_offset(&clock_offsets_ns);
        self.options.clock_offsets_ns = clock_offsets_ns;
        *self.skips.borrow_mut() =
            SkipLog::new(self.options.max_stamp_offset_ns, self.options.clock_offsets_ns.clone());
    }

    /// Read the camera images' pixels from here on (`Input::CameraImage::picture`).
    pub fn set_pictures(&mut self, pictures: bool) {
        self.options.pictures = pictures;
    }

    /// `(role, topic)` for every assigned role.
    pub fn roles(&self) -> Vec<(Role, String)> {
        let mut v: Vec<_> = self.roles.values().map(|a| (a.role, a.topic.clone())).collect();
        v.sort_by_key(|(r, t)| (Role::ALL.iter().position(|x| x == r), t.clone()));
        v
    }

    pub fn has(&self, role: Role) -> bool {
        self.roles.values().any(|a| a.role == role)
    }

    /// An error naming the first of `roles` that no topic provides.
    pub fn require(&self, roles: &[Role]) -> Result<(), InputError> {
        for role in roles {
            if !self.has(*role) {
                return Err(InputError::Mcap {
                    path: self.path().into(),
                    message: format!(
                        "no topic for the {} role (type {}); name one with --{}-topic",
                        role.name(),
                        role.ros2_type_list(),
                        role.name()
                    ),
                });
            }
        }
        Ok(())
    }

    /// Reads the start of the recording (up to `max_messages` messages, or
    /// 30 s of log time once 50 detection messages were seen) for what the
    /// replay needs before its first frame: the camera calibration and
    /// mount, the detections' frame, the frame clock and each topic's usual
    /// clock offset. Nothing is skipped or counted.
    pub fn probe(&mut self, max_messages: usize) -> Result<Probe, InputError> {
        let mut probe = Probe::default();
        let mut offsets: BTreeMap<String, Vec<i64>> = BTreeMap::new();
        let (mut detection_stamps, mut camera_stamps) = (Vec::new(), Vec::new());
        let mut first_log = None;
        let Recording { file, roles, wheel_joints, .. } = self;
        let mut camera = None;
        for (n, m) in file.messages()?.enumerate() {
            let m = m?;
            let first = *first_log.get_or_insert(m.log_time_ns);
            if n >= max_messages
                || (probe.detection_messages >= 50 && m.log_time_ns > first.saturating_add(30_000_000_000))
            {
                break;
            }
            let Some(a) = roles.get(&m.channel_id) else { continue };
            let ctx = Context {
                topic: &a.topic,
                log_time_ns: m.log_time_ns as i64,
                wheels: wheel_joints,
                limits: None,
                pictures: false,
            };
            let Ok(decoded) = decode(a, &m.data, &ctx, &mut camera) else { continue };
            if let (Codec::Cdr(MsgType::CameraInfo), Some(c)) = (a.codec, &camera)
                && probe.camera.is_none()
            {
                probe.camera = Some((*c, frame_id_of(&m.data).unwrap_or_default()));
            }
            if a.role == Role::Detections && probe.detections_frame.is_none() && matches!(a.codec, Codec::Cdr(_)) {
                probe.detections_frame = frame_id_of(&m.data);
            }
            // The stamps `inputs` checks: the message's, or each `/tf` transform's.
            let dynamic_transforms = decoded.inputs.iter().filter_map(|i| match i {
                Input::Transform { t_ns, is_static: false, .. } => Some(*t_ns),
                _ => None,
            });
            let v = offsets.entry(a.topic.clone()).or_default();
            for stamp in decoded.stamp_ns.into_iter().chain(dynamic_transforms) {
                if v.len() < 50 {
                    v.push(stamp.saturating_sub(m.log_time_ns as i64));
                }
            }
            for input in &decoded.inputs {
                match input {
                    Input::Transform { parent, child, is_static, .. } => {
                        probe.tf_edges.insert((parent.clone(), child.clone()));
                        if *is_static {
                            probe.static_transforms.push(input.clone());
                        }
                    }
                    Input::Detections { t_ns, detections } => {
                        probe.detection_messages += 1;
                        probe.empty_detection_messages +=
                            u64::from(detections.is_empty() && decoded.detections_read == 0);
                        detection_stamps.push(*t_ns);
                    }
                    Input::CameraInfo { t_ns, .. } | Input::CameraImage { t_ns, .. } => {
                        // One camera clock: CameraInfo's when there is one, else the images'.
                        let role = input.role();
                        if probe.camera_clock_role.is_none()
                            || (probe.camera_clock_role == Some(Role::Image) && role == Role::CameraInfo)
                        {
                            if probe.camera_clock_role != Some(role) {
                                camera_stamps.clear();
                            }
                            probe.camera_clock_role = Some(role);
                        }
                        if probe.camera_clock_role == Some(role) {
                            camera_stamps.push(*t_ns);
                        }
                    }
                    _ => {}
                }
            }
        }
        probe.camera_stamps = camera_stamps.len() as u64;
        camera_stamps.sort_unstable();
        probe.detections_on_camera_stamps = detection_stamps
            .iter()
            .filter(|&&t| {
                let k = camera_stamps.partition_point(|&c| c < t.saturating_sub(CLOCK_MATCH_NS));
                camera_stamps.get(k).is_some_and(|&c| c.abs_diff(t) <= CLOCK_MATCH_NS as u64)
            })
            .count() as u64;
        probe.clock_offsets_ns = offsets
            .into_iter()
            .filter(|(_, v)| !v.is_empty())
            .map(|(topic, mut v)| {
                v.sort_unstable();
                (topic, v[v.len() / 2])
            })
            .collect();
        Ok(probe)
    }

    /// Every input in stamp order through a reorder window of `window_ns`
    /// (see `io::reorder`), read as the caller iterates; `late()` on the
    /// iterator counts the inputs dropped as late.
    pub fn inputs_by_stamp(
        &mut self,
        window_ns: i64,
    ) -> Result<ByStamp<impl Iterator<Item = InputResult> + '_, Input, StampOf>, InputError> {
        let inputs = self.inputs()?.map(|item| item.map(|(_, input)| input));
        Ok(ByStamp::new(inputs, window_ns, Input::t_ns as StampOf))
    }

    /// Channel counts and types, as in the file's summary.
    pub fn channels(&self) -> Vec<super::mcap_file::ChannelInfo> {
        self.file.channels()
    }

    /// Every input with its log time, in `log_time` order (stamps as
    /// recorded); what cannot be used goes to the skip log instead.
    pub fn inputs(&mut self) -> Result<impl Iterator<Item = Result<(u64, Input), InputError>> + '_, InputError> {
        let Recording { file, roles, wheel_joints, options, skips, stamp_clock_offset_ns } = self;
        let mut messages = file.messages()?;
        let mut camera: Option<Camera> = None;
        let mut ready: std::collections::VecDeque<(u64, Input)> = Default::default();
        Ok(std::iter::from_fn(move || {
            loop {
                if let Some(item) = ready.pop_front() {
                    return Some(Ok(item));
                }
                let m = match messages.next()? {
                    Ok(m) => m,
                    Err(e) => return Some(Err(e)),
                };
                let Some(a) = roles.get(&m.channel_id) else { continue };
                // An unset stamp falls back to the log time, moved onto the stamps' clock.
                let fallback = (m.log_time_ns as i64).saturating_add(*stamp_clock_offset_ns);
                let ctx = Context {
                    topic: &a.topic,
                    log_time_ns: fallback,
                    wheels: wheel_joints,
                    limits: options.limits.as_ref(),
                    pictures: options.pictures,
                };
                let mut log = skips.borrow_mut();
                let skip = |unit: Unit, reason: SkipReason| Skip {
                    topic: a.topic.clone(),
                    role: a.role,
                    log_time_ns: m.log_time_ns,
                    unit,
                    reason,
                };
                match decode(a, &m.data, &ctx, &mut camera) {
                    Err(reason) => log.record(skip(Unit::Message, reason), 0),
                    Ok(decoded) => {
                        if let Some(stamp) = decoded.stamp_ns
                            && let StampCheck::Outlier(reason) = log.check_stamp(&a.topic, stamp, m.log_time_ns as i64)
                        {
                            log.record(skip(Unit::Message, reason), decoded.detections_read);
                            continue;
                        }
                        for (k, reason) in decoded.detection_skips {
                            log.record(skip(Unit::Detection(k), reason), 0);
                        }
                        let mut outlier = None;
                        for input in decoded.inputs {
                            match &input {
                                // Static transforms come from the probe of the start (`Probe::static_transforms`):
                                // their stamps and log times say nothing about the stream's clock.
                                Input::Transform { is_static: true, .. } => {}
                                Input::Transform { t_ns, .. } => {
                                    match log.check_stamp(&a.topic, *t_ns, m.log_time_ns as i64) {
                                        StampCheck::Plausible => ready.push_back((m.log_time_ns, input)),
                                        StampCheck::Outlier(reason) => outlier = Some(reason),
                                    }
                                }
                                _ => ready.push_back((m.log_time_ns, input)),
                            }
                        }
                        match outlier {
                            Some(reason) => log.record(skip(Unit::Message, reason), 0),
                            None => log.read(&a.topic, a.role, decoded.detections_read),
                        }
                    }
                }
            }
        }))
    }
}

/// The median of the topics' usual clock offsets (0 without any).
fn recording_offset(offsets: &BTreeMap<String, i64>) -> i64 {
    let mut v: Vec<i64> = offsets.values().copied().collect();
    v.sort_unstable();
    v.get(v.len() / 2).copied().unwrap_or(0)
}
