//! Environment identities shared by both sides, so a batch can be checked against the run.

use clap::builder::{PossibleValuesParser, TypedValueParser};
use serde::{Deserialize, Serialize};

/// Which environment a run trains on. The discriminant travels in message headers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[repr(u32)]
pub enum EnvId {
    /// InvertedPendulumSwingupBulletEnv-v0 re-created in rapier3d.
    #[serde(rename = "pendulum-swingup")]
    PendulumSwingup = 1,
    /// AntBulletEnv-v0 re-created in rapier3d.
    #[serde(rename = "ant")]
    Ant = 2,
    /// HopperBulletEnv-v0 re-created in rapier3d.
    #[serde(rename = "hopper")]
    Hopper = 3,
    /// Walker2DBulletEnv-v0 re-created in rapier3d.
    #[serde(rename = "walker2d")]
    Walker2d = 4,
    /// HalfCheetahBulletEnv-v0 re-created in rapier3d.
    #[serde(rename = "half-cheetah")]
    HalfCheetah = 5,
    /// InvertedPendulumBulletEnv-v0 re-created in rapier3d: the swing-up's cart-pole started
    /// upright, ended when the pole leans past 0.2 rad.
    #[serde(rename = "inverted-pendulum")]
    InvertedPendulum = 6,
    /// InvertedDoublePendulumBulletEnv-v0 re-created in rapier3d: a second pole on the first's
    /// tip, balanced upright on the swing-up's cart.
    #[serde(rename = "inverted-double-pendulum")]
    InvertedDoublePendulum = 7,
    /// ReacherBulletEnv-v0 re-created in rapier3d: a two-link arm in a plane brings its
    /// fingertip to a target; 150-step episodes.
    #[serde(rename = "reacher")]
    Reacher = 8,
}

impl EnvId {
    /// Every environment, in the order help texts and reports list them.
    pub const ALL: [EnvId; 8] = [
        EnvId::PendulumSwingup,
        EnvId::InvertedPendulum,
        EnvId::InvertedDoublePendulum,
        EnvId::Ant,
        EnvId::HalfCheetah,
        EnvId::Hopper,
        EnvId::Walker2d,
        EnvId::Reacher,
    ];

    /// The `--env` name.
    pub fn name(self) -> &'static str {
        match self {
            EnvId::PendulumSwingup => "pendulum-swingup",
            EnvId::Ant => "ant",
            EnvId::Hopper => "hopper",
            EnvId::Walker2d => "walker2d",
            EnvId::HalfCheetah => "half-cheetah",
            EnvId::InvertedPendulum => "inverted-pendulum",
            EnvId::InvertedDoublePendulum => "inverted-double-pendulum",
            EnvId::Reacher => "reacher",
        }
    }

    /// The environment of an `--env` name, if it is one.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|id| id.name() == name)
    }

    /// The environment whose discriminant a header carries, if it is one.
    pub fn from_code(code: u32) -> Option<Self> {
        Self::ALL.into_iter().find(|id| *id as u32 == code)
    }

    /// The `--env` parser of every command: it accepts exactly the names, so clap lists them
    /// when given another.
    pub fn value_parser() -> impl TypedValueParser<Value = EnvId> {
        PossibleValuesParser::new(Self::ALL.map(Self::name))
            .map(|name| Self::from_name(&name).expect("the parser admits only EnvId names"))
    }

    /// Length of an observation vector.
    pub fn obs_dim(self) -> usize {
        match self {
            EnvId::PendulumSwingup | EnvId::InvertedPendulum => 5,
            EnvId::InvertedDoublePendulum | EnvId::Reacher => 9,
            EnvId::Ant => 28,
            EnvId::Hopper => 15,
            EnvId::Walker2d => 22,
            EnvId::HalfCheetah => 26,
        }
    }

    /// Length of an action vector.
    pub fn act_dim(self) -> usize {
        match self {
            EnvId::PendulumSwingup | EnvId::InvertedPendulum | EnvId::InvertedDoublePendulum => 1,
            EnvId::Reacher => 2,
            EnvId::Ant => 8,
            EnvId::Hopper => 3,
            EnvId::Walker2d => 6,
            EnvId::HalfCheetah => 6,
        }
    }

    /// Steps after which an episode is truncated (the registered PyBullet time limit).
    pub fn max_episode_steps(self) -> u32 {
        match self {
            EnvId::Reacher => 150,
            _ => 1000,
        }
    }
}

impl std::fmt::Display for EnvId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}
