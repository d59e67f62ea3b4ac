//! Rigid 3D transforms (translation + unit quaternion) in f64.

/// Rigid transform child → parent: translation (m) and unit quaternion `[w, x, y, z]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// Translation `[x, y, z]` (m).
    pub translation: [f64; 3],
    /// Unit quaternion `[w, x, y, z]`.
    pub rotation: [f64; 4],
}

/// How far a quaternion's norm may be from 1 before a pose is rejected.
pub const UNIT_TOLERANCE: f64 = 1e-3;

impl Pose {
    /// The identity transform.
    pub const IDENTITY: Pose = Pose { translation: [0.0; 3], rotation: [1.0, 0.0, 0.0, 0.0] };

    /// True when every value is finite and the quaternion's norm is within 1e-3 of 1.
    pub fn is_valid(&self) -> bool {
        let finite = self.translation.iter().chain(self.rotation.iter()).all(|v| v.is_finite());
        let [w, x, y, z] = self.rotation;
        let n = libm::sqrt(w * w + x * x + y * y + z * z);
        finite && libm::fabs(n - 1.0) <= UNIT_TOLERANCE
    }

    /// The transform as a 3×4 matrix `[R | t]` (rotation normalised).
    pub fn matrix(&self) -> Mat34 {
        let [w, x, y, z] = self.rotation;
        let n = libm::sqrt(w * w + x * x + y * y + z * z);
        let (w, x, y, z) = if n > 0.0 { (w / n, x / n, y / n, z / n) } else { (1.0, 0.0, 0.0, 0.0) };
        let t = self.translation;
        Mat34 {
            m: [
                [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y), t[0]],
                [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x), t[1]],
                [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y), t[2]],
            ],
        }
    }
}

/// A rigid transform as a 3×4 matrix (rows of `[R | t]`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Mat34 {
    /// Rows of `[R | t]`.
    pub m: [[f64; 4]; 3],
}

impl Mat34 {
    /// `self ∘ other`: first `other`, then `self`.
    pub fn compose(&self, other: &Mat34) -> Mat34 {
        let a = &self.m;
        let b = &other.m;
        let mut m = [[0.0; 4]; 3];
        for (i, row) in m.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                let mut s = a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j];
                if j == 3 {
                    s += a[i][3];
                }
                *v = s;
            }
        }
        Mat34 { m }
    }

    /// The inverse of a rigid transform: `[Rᵀ | −Rᵀ t]`.
    pub fn inverse(&self) -> Mat34 {
        let a = &self.m;
        let mut m = [[0.0; 4]; 3];
        for i in 0..3 {
            for j in 0..3 {
                m[i][j] = a[j][i];
            }
            m[i][3] = -(a[0][i] * a[0][3] + a[1][i] * a[1][3] + a[2][i] * a[2][3]);
        }
        Mat34 { m }
    }

    /// Applies the transform to `(x, y, z)`.
    pub fn apply(&self, p: [f64; 3]) -> [f64; 3] {
        let a = &self.m;
        [
            a[0][0] * p[0] + a[0][1] * p[1] + a[0][2] * p[2] + a[0][3],
            a[1][0] * p[0] + a[1][1] * p[1] + a[1][2] * p[2] + a[1][3],
            a[2][0] * p[0] + a[2][1] * p[1] + a[2][2] * p[2] + a[2][3],
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn yaw(t: [f64; 3], a: f64) -> Pose {
        Pose { translation: t, rotation: [libm::cos(a / 2.0), 0.0, 0.0, libm::sin(a / 2.0)] }
    }

    #[test]
    fn compose_and_inverse() {
        let a = yaw([1.0, 2.0, 0.5], 0.7).matrix();
        let b = yaw([-3.0, 0.25, 0.0], -1.9).matrix();
        let p = [0.3, -4.0, 1.0];
        let ab = a.compose(&b).apply(p);
        let seq = a.apply(b.apply(p));
        let back = a.inverse().apply(a.apply(p));
        for i in 0..3 {
            assert!(libm::fabs(ab[i] - seq[i]) < 1e-12);
            assert!(libm::fabs(back[i] - p[i]) < 1e-12);
        }
    }

    #[test]
    fn rotation_about_z_turns_x_into_y() {
        let q = yaw([0.0; 3], core::f64::consts::FRAC_PI_2).matrix().apply([1.0, 0.0, 0.0]);
        assert!(libm::fabs(q[0]) < 1e-12 && libm::fabs(q[1] - 1.0) < 1e-12);
    }

    #[test]
    fn validity() {
        assert!(Pose::IDENTITY.is_valid());
        assert!(!Pose { rotation: [f64::NAN, 0.0, 0.0, 0.0], ..Pose::IDENTITY }.is_valid());
        assert!(!Pose { rotation: [0.9, 0.0, 0.0, 0.0], ..Pose::IDENTITY }.is_valid());
        assert!(!Pose { translation: [f64::INFINITY, 0.0, 0.0], ..Pose::IDENTITY }.is_valid());
        assert!(Pose { rotation: [1.0005, 0.0, 0.0, 0.0], ..Pose::IDENTITY }.is_valid());
    }
}
