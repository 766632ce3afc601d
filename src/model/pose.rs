//! Rigid transforms and the rotation-vector (axis·angle) convention of UR's `p[x,y,z,rx,ry,rz]`.

use nalgebra::{Matrix3, Matrix4, Rotation3, UnitQuaternion, Vector3};

/// A rigid transform: `p_parent = rotation · p_child + translation`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// Orientation of the child frame's axes in the parent frame (columns = child axes).
    pub rotation: Matrix3<f64>,
    /// Origin of the child frame in the parent frame, m.
    pub translation: Vector3<f64>,
}

impl Pose {
    /// The identity transform.
    pub fn identity() -> Self {
        Self {
            rotation: Matrix3::identity(),
            translation: Vector3::zeros(),
        }
    }

    /// From a position (m) and a rotation vector (axis × angle, rad), as UR writes poses.
    pub fn from_position_rotvec(position: [f64; 3], rotvec: [f64; 3]) -> Self {
        Self {
            rotation: rotvec_to_matrix(&Vector3::from(rotvec)),
            translation: Vector3::from(position),
        }
    }

    /// Composition `self ∘ other` (apply `other`, then `self`).
    #[inline]
    pub fn compose(&self, other: &Pose) -> Pose {
        Pose {
            rotation: self.rotation * other.rotation,
            translation: self.rotation * other.translation + self.translation,
        }
    }

    /// The inverse transform.
    pub fn inverse(&self) -> Pose {
        let rt = self.rotation.transpose();
        Pose {
            rotation: rt,
            translation: -(rt * self.translation),
        }
    }

    /// Position as an array.
    pub fn position(&self) -> [f64; 3] {
        self.translation.into()
    }

    /// Orientation as a rotation vector with angle in [0, π].
    pub fn rotvec(&self) -> [f64; 3] {
        matrix_to_rotvec(&self.rotation).into()
    }

    /// Homogeneous 4×4 matrix.
    pub fn to_matrix4(&self) -> Matrix4<f64> {
        let mut m = Matrix4::identity();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&self.rotation);
        m.fixed_view_mut::<3, 1>(0, 3).copy_from(&self.translation);
        m
    }

    /// Rows of the homogeneous matrix, for JSON output.
    pub fn matrix_rows(&self) -> [[f64; 4]; 4] {
        let m = self.to_matrix4();
        let mut out = [[0.0; 4]; 4];
        for (r, row) in out.iter_mut().enumerate() {
            for (c, v) in row.iter_mut().enumerate() {
                *v = m[(r, c)];
            }
        }
        out
    }

    /// From a 4×4 homogeneous matrix given by rows; the rotation block is re-orthonormalised so
    /// that a matrix printed with limited precision still describes a proper rotation.
    pub fn from_matrix_rows(rows: &[[f64; 4]; 4]) -> Self {
        let r = Matrix3::new(
            rows[0][0], rows[0][1], rows[0][2], rows[1][0], rows[1][1], rows[1][2], rows[2][0],
            rows[2][1], rows[2][2],
        );
        let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
        Self {
            rotation: *q.to_rotation_matrix().matrix(),
            translation: Vector3::new(rows[0][3], rows[1][3], rows[2][3]),
        }
    }

    /// Distance in position (m) and orientation (rad) between two poses.
    pub fn error_to(&self, other: &Pose) -> (f64, f64) {
        (
            (self.translation - other.translation).norm(),
            rotation_angle(&(self.rotation.transpose() * other.rotation)),
        )
    }
}

/// Exponential map: rotation vector → rotation matrix.
pub fn rotvec_to_matrix(v: &Vector3<f64>) -> Matrix3<f64> {
    *Rotation3::new(*v).matrix()
}

/// Logarithm map: rotation matrix → rotation vector (angle in [0, π]), robust near 0 and π
/// (through the quaternion, whose angle comes from an atan2, not an acos).
pub fn matrix_to_rotvec(r: &Matrix3<f64>) -> Vector3<f64> {
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*r));
    q.scaled_axis()
}

/// Angle of a rotation matrix, accurate for tiny angles (atan2 of the skew part against the
/// symmetric part, not acos of the trace).
pub fn rotation_angle(r: &Matrix3<f64>) -> f64 {
    let s = Vector3::new(
        r[(2, 1)] - r[(1, 2)],
        r[(0, 2)] - r[(2, 0)],
        r[(1, 0)] - r[(0, 1)],
    )
    .norm()
        * 0.5;
    let c = (r.trace() - 1.0) * 0.5;
    s.atan2(c)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn rotvec_round_trip(x in -1.0f64..1.0, y in -1.0f64..1.0, z in -1.0f64..1.0, ang in 0.0f64..3.1) {
            let axis = Vector3::new(x, y, z);
            prop_assume!(axis.norm() > 1e-3);
            let v = axis.normalize() * ang;
            let r = rotvec_to_matrix(&v);
            let back = matrix_to_rotvec(&r);
            prop_assert!((rotvec_to_matrix(&back) - r).norm() < 1e-12);
            prop_assert!((back - v).norm() < 1e-9);
        }
    }

    #[test]
    fn small_angles_are_accurate() {
        let r = rotvec_to_matrix(&Vector3::new(1e-12, 0.0, 0.0));
        assert!((rotation_angle(&r) - 1e-12).abs() < 1e-20);
    }

    #[test]
    fn inverse_composes_to_identity() {
        let p = Pose::from_position_rotvec([0.1, -0.2, 0.3], [0.3, 1.0, -2.0]);
        let i = p.compose(&p.inverse());
        assert!((i.rotation - Matrix3::identity()).norm() < 1e-14);
        assert!(i.translation.norm() < 1e-15);
    }
}
