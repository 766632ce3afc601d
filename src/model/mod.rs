//! Pure robot math: DH kinematics, analytic and numeric inverse kinematics, the geometric
//! Jacobian, rigid-body dynamics and the motor law. Fixed-size and allocation-free on the paths
//! the control loop uses.

pub mod motor;
