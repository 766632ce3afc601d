//! Pure robot math: DH kinematics, analytic and numeric inverse kinematics, the geometric
//! Jacobian, rigid-body dynamics and the motor law. Fixed-size and allocation-free on the paths
//! the control loop uses.
//!
//! - [`kinematics`]: [`Arm`] (DH forward kinematics, Jacobian) and [`Joints`].
//! - [`ik`]: closed-form inverse kinematics (every branch) and damped least squares.
//! - [`dynamics`]: [`Dynamics`], RNEA, mass matrix, gravity.
//! - [`motor`]: the motor law τm = 1.5·np·Ψf·isq.
//! - [`pose`]: [`Pose`], position and rotation vector.
//! - [`trig`]: fast sin/cos/atan2.

pub mod dynamics;
pub mod ik;
pub mod kinematics;
pub mod motor;
pub mod pose;
pub mod trig;

pub use dynamics::Dynamics;
pub use kinematics::{Arm, Joints};
pub use pose::Pose;
