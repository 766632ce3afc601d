//! Pure robot math: DH kinematics, analytic and numeric inverse kinematics, the geometric
//! Jacobian, rigid-body dynamics and the motor law. Fixed-size and allocation-free on the paths
//! the control loop uses.

pub mod dynamics;
pub mod ik;
pub mod kinematics;
pub mod motor;
pub mod pose;
pub mod trig;

pub use dynamics::Dynamics;
pub use kinematics::{Arm, Joints};
pub use pose::Pose;
