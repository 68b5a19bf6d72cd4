//! Planning with a learned kinodynamics model: rollouts of many command sequences from
//! one state ([`rollout`]), reference courses ([`course`]) and an MPPI controller
//! ([`mppi`]) that uses any rollout model as its dynamics.
pub mod course;
pub mod drive;
pub mod drive_config;
pub mod drive_onset;
pub mod drive_study;
pub mod headroom;
pub mod mppi;
pub mod realtime;
pub mod rollout;
pub mod tune;

pub use rollout::{history_from_poses, PlanState, Rollouts};
