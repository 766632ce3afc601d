//! What a running cycle is asked to do: a [`Program`] (planned in advance) or a streaming
//! source, delivered to the motion layer through the master's command inbox as a
//! [`MotionCommand`].

use super::trajectory::MoveTiming;
use super::{ReferenceSource, Trajectory};
use crate::model::Joints;

/// A planned motion.
#[derive(Debug, Clone)]
pub enum Program {
    /// Hold the pose the arm is at (or was last commanded to).
    Hold,
    /// Hold for `settle_s`, move to the path's start (if not there), run the path, hold.
    Path {
        /// The path (its start pose is where the move goes).
        path: Trajectory,
        /// Hold before starting, s.
        settle_s: f64,
    },
    /// A joint-space move from the current reference to rest at `target`.
    MoveJoints {
        /// Target link angles, rad.
        target: Joints,
        /// Its timing.
        timing: MoveTiming,
    },
    /// A straight line of the TCP from the current reference to a pose, same IK branch.
    MovePose {
        /// Target TCP position in the base frame, m.
        position: [f64; 3],
        /// Target orientation, rotation vector, rad.
        rotvec: [f64; 3],
        /// Peak TCP speed, m/s.
        speed: f64,
    },
}

/// A command for the motion layer.
pub enum MotionCommand {
    /// Replace what is running by a program (bumpless: it starts from the current reference).
    Program(Program),
    /// Hand the reference to a streaming source until it is idle or replaced.
    Stream(Box<dyn ReferenceSource>),
    /// Jog: the motion layer's own jog engine takes the input (started at the current
    /// reference if it is not running).
    Jog(super::jog::JogInput),
}

impl MotionCommand {
    /// A short name for logs.
    pub fn name(&self) -> &'static str {
        match self {
            MotionCommand::Program(Program::Hold) => "hold",
            MotionCommand::Program(Program::Path { .. }) => "path",
            MotionCommand::Program(Program::MoveJoints { .. }) => "move_joints",
            MotionCommand::Program(Program::MovePose { .. }) => "move_pose",
            MotionCommand::Stream(s) => s.name(),
            MotionCommand::Jog(_) => "jog",
        }
    }
}

impl std::fmt::Debug for MotionCommand {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            MotionCommand::Program(p) => f.debug_tuple("Program").field(p).finish(),
            MotionCommand::Stream(s) => f.debug_tuple("Stream").field(&s.name()).finish(),
            MotionCommand::Jog(j) => f.debug_tuple("Jog").field(j).finish(),
        }
    }
}
