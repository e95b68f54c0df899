//! Named choices: the settings a user picks by name (the filter's
//! initialisation, association and preset, a technique to switch off, the
//! likelihood method, the encoding a recording is written in). Each has one name per variant, used by `FromStr` /
//! `Display`, by the command line (`semloc replay --association mld`) and by
//! serde (the evaluation's results files), so no layer keeps a mirror enum.
//! The enums themselves live with what they choose (`filter`, `likelihood`);
//! their serde impls live here, so the filter stays free of serde.

use std::fmt;

use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::filter::{Association, Init, Preset, Technique};
use crate::io::recording::MessageEncoding;
use crate::likelihood::LikelihoodMethod;

/// A setting chosen by name.
pub trait Choice: Copy + PartialEq + 'static {
    /// What is chosen, for error messages ("association").
    const KIND: &'static str;
    /// Every variant, in the order help texts list them.
    const ALL: &'static [Self];
    /// The variant's name on the command line and in files.
    fn name(self) -> &'static str;

    /// Every name, comma-separated.
    fn names() -> String {
        Self::ALL.iter().map(|c| c.name()).collect::<Vec<_>>().join(", ")
    }
}

/// A name that is none of a choice's variants.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown {kind} {given:?} (expected one of {expected})")]
pub struct UnknownChoice {
    pub kind: &'static str,
    pub given: String,
    pub expected: String,
}

/// The variant named `s`.
pub fn parse<T: Choice>(s: &str) -> Result<T, UnknownChoice> {
    T::ALL.iter().copied().find(|c| c.name() == s).ok_or_else(|| UnknownChoice {
        kind: T::KIND,
        given: s.into(),
        expected: T::names(),
    })
}

/// `Choice`, `FromStr`, `Display` and serde for an enum, from its names.
macro_rules! named {
    ($t:ty, $kind:literal, [$($v:ident => $n:literal),* $(,)?]) => {
        impl Choice for $t {
            const KIND: &'static str = $kind;
            const ALL: &'static [Self] = &[$(<$t>::$v),*];
            fn name(self) -> &'static str {
                match self {
                    $(<$t>::$v => $n),*
                }
            }
        }
        impl std::str::FromStr for $t {
            type Err = UnknownChoice;
            fn from_str(s: &str) -> Result<Self, UnknownChoice> {
                parse(s)
            }
        }
        impl fmt::Display for $t {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(self.name())
            }
        }
        impl Serialize for $t {
            fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
                s.serialize_str(self.name())
            }
        }
        impl<'de> Deserialize<'de> for $t {
            fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
                let s = String::deserialize(d)?;
                parse(&s).map_err(serde::de::Error::custom)
            }
        }
    };
}

named!(Association, "association", [Rfs => "rfs", Mld => "mld"]);
named!(Init, "initialisation", [Global => "global", Local => "local"]);
named!(Preset, "filter preset", [Adaptive => "adaptive", Plain => "plain", Recovery => "recovery", Reference => "reference"]);
named!(crate::filter::PointEstimate, "point estimate", [Cluster => "cluster", Mean => "mean"]);
named!(crate::io::setup::GroundTruthChoice, "ground-truth source", [Auto => "auto", Pose => "pose", Tf => "tf"]);
named!(crate::sim::write::GroundTruthOut, "ground-truth output", [Pose => "pose", Tf => "tf", Odometry => "odometry"]);
named!(crate::sim::write::Fault, "fault", [
    NanImu => "nan-imu",
    TruncatedImu => "truncated-imu",
    ForeignJointState => "foreign-joint-state",
    NanGroundTruth => "nan-ground-truth",
    BoxOutsideImage => "box-outside-image",
    BearingOutsideFov => "bearing-outside-fov",
    UnknownClass => "unknown-class",
    NoHypothesis => "no-hypothesis",
    FutureStamp => "future-stamp",
]);
named!(MessageEncoding, "message encoding", [Ros2 => "ros2", Json => "json"]);
#[cfg(feature = "rerun")]
named!(crate::viz::camera::Images, "images", [Off => "none", Frames => "frames", All => "all"]);
named!(Technique, "technique", [AreaPrior => "area", Proposal => "proposal", Augmented => "augmented", Kld => "kld", Check => "check", Rival => "rival"]);

impl Choice for LikelihoodMethod {
    const KIND: &'static str = "likelihood method";
    const ALL: &'static [Self] = &LikelihoodMethod::ALL;
    fn name(self) -> &'static str {
        LikelihoodMethod::name(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn round_trips<T: Choice + std::fmt::Debug + std::str::FromStr + Serialize + for<'de> Deserialize<'de>>()
    where
        <T as std::str::FromStr>::Err: std::fmt::Debug,
    {
        for &c in T::ALL {
            assert_eq!(c.name().parse::<T>().unwrap(), c);
            let json = serde_json::to_string(&c).unwrap();
            assert_eq!(json, format!("\"{}\"", c.name()));
            assert_eq!(serde_json::from_str::<T>(&json).unwrap(), c);
        }
    }

    #[test]
    fn names_round_trip_through_from_str_and_serde() {
        round_trips::<Association>();
        round_trips::<Init>();
        round_trips::<Preset>();
        round_trips::<Technique>();
        round_trips::<MessageEncoding>();
    }

    #[test]
    fn faults_are_listed_in_declaration_order() {
        // `sim::write` shifts each fault's messages by its discriminant, which
        // must be its place in the list the CLI names them by.
        use crate::sim::write::Fault;
        round_trips::<Fault>();
        for (k, f) in Fault::ALL.iter().enumerate() {
            assert_eq!(*f as usize, k, "{f}");
        }
    }

    #[test]
    fn unknown_names_say_what_was_expected() {
        let e = "magic".parse::<Association>().unwrap_err();
        assert_eq!(e.to_string(), "unknown association \"magic\" (expected one of rfs, mld)");
        assert!(serde_json::from_str::<Init>("\"everywhere\"").unwrap_err().to_string().contains("global, local"));
        assert_eq!(parse::<LikelihoodMethod>("gated").unwrap(), LikelihoodMethod::Gated);
    }
}
