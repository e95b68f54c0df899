//! # semloc
//!
//! Semantic localization via the matrix permanent (Atanasov, Zhu, Daniilidis,
//! Pappas, RSS 2014). Object detections (class, score, bearing) form a random
//! finite set; the likelihood of the whole set sums over every data
//! association (eq. (8)), which Theorem 1 writes as a matrix permanent.
//!
//! - [`model`]: the observation model, eq. (2)-(4), with the paper's learned constants;
//! - [`likelihood`]: the set likelihood, eq. (5)-(10), by several selectable
//!   methods behind one function, and association marginals;
//! - [`permanent`]: the matrix permanent (Definition 1, Algorithm 2);
//! - [`geometry`], [`map`]: poses, angles, the semantic map;
//! - [`math`]: `exp`, `sin_cos` and `atan2` in IEEE arithmetic only, the same bits on every CPU;
//! - [`motion`], [`filter`]: odometry and the particle filter (Algorithm 1);
//! - [`io`]: maps, configuration, MCAP recordings and their ROS 2 messages;
//! - [`replay`]: a recording's inputs through the filter, frame by frame;
//! - [`viz`], [`report`]: the Rerun entity contract, the summary and plot;
//! - [`sim`]: simulated worlds and recordings;
//! - [`eval`]: the paper's Table I, Fig. 6 and a scaling study on fresh simulations;
//! - [`calibrate`]: the observation model learned by EM from detections at known poses;
//! - [`mapping`]: the semantic map built by EM from detections at known poses.
//!
//! ```
//! use semloc::geometry::Pose2;
//! use semloc::likelihood::{set_log_likelihood, LikelihoodConfig, Scratch};
//! use semloc::map::Landmark;
//! use semloc::model::{ClassId, Detection, SensorModel, SensorModelParams};
//!
//! let model = SensorModel::new(SensorModelParams::default())?; // the paper's constants
//! let landmarks = [
//!     Landmark { id: 0, class: ClassId(0), position: [4.0, 0.5], yaw_rad: 0.0, ..Default::default() },
//!     Landmark { id: 1, class: ClassId(1), position: [3.0, -2.0], yaw_rad: 0.0, ..Default::default() },
//! ];
//! let frame = model.prepare(&[Detection { class: ClassId(0), score: 0.8, bearing_rad: 0.12 }])?;
//! let mut scratch = Scratch::default();
//! let at_truth = set_log_likelihood(&model, &Pose2::new(0.0, 0.0, 0.0), &landmarks, &frame,
//!                                   &LikelihoodConfig::default(), &mut scratch)?;
//! let elsewhere = set_log_likelihood(&model, &Pose2::new(0.0, 0.0, 1.0), &landmarks, &frame,
//!                                    &LikelihoodConfig::default(), &mut scratch)?;
//! assert!(at_truth.log_likelihood > elsewhere.log_likelihood);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod batch;
pub mod calibrate;
pub mod choice;
pub mod eval;
pub mod filter;
pub mod geometry;
pub mod health;
pub mod io;
pub mod likelihood;
pub mod map;
pub mod mapping;
pub mod math;
pub mod model;
pub mod motion;
pub mod palette;
pub mod param;
pub mod permanent;
pub mod replay;
pub mod report;
pub mod rng;
pub mod shard;
pub mod sim;
pub mod stats;
#[cfg(feature = "rerun")]
pub mod viz;
