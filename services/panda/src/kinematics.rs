//! Forward kinematics and the geometric Jacobian of the Franka Panda carrying the Franka Hand.
//!
//! The parameters are Franka's published modified (Craig) Denavit–Hartenberg table, so the
//! simulated arm and the real one agree on where the gripper is for the same joint angles.
//! Non-finite joint angles give non-finite poses (never a panic); callers that need to reject
//! them check their inputs (see [`crate::ik`] and [`crate::limits`]).

use std::f64::consts::{FRAC_PI_2, FRAC_PI_4};

use nalgebra::{Isometry3, Matrix3, Rotation3, SMatrix, Translation3, UnitQuaternion, Vector3};

/// The seven joint angles of the arm, in rad, joint 1 (base) first.
pub type Joints = [f64; 7];

/// A 6×7 Jacobian (nalgebra has no `Matrix6x7` alias; this is the same static matrix).
pub type Matrix6x7 = SMatrix<f64, 6, 7>;

/// Link lengths `a_{i-1}` of the modified DH table, in m (Franka's documentation).
pub const DH_A: [f64; 7] = [0.0, 0.0, 0.0, 0.0825, -0.0825, 0.0, 0.088];
/// Link offsets `d_i` of the modified DH table, in m.
pub const DH_D: [f64; 7] = [0.333, 0.0, 0.316, 0.0, 0.384, 0.0, 0.0];
/// Link twists `alpha_{i-1}` of the modified DH table, in rad.
pub const DH_ALPHA: [f64; 7] = [
    0.0, -FRAC_PI_2, FRAC_PI_2, FRAC_PI_2, -FRAC_PI_2, FRAC_PI_2, FRAC_PI_2,
];
/// Distance from the joint-7 frame to the flange along its z axis, in m (twist 0).
pub const FLANGE_D: f64 = 0.107;
/// Distance from the flange to the Franka Hand's TCP (between the fingertips) along z, in m.
pub const HAND_TCP_Z: f64 = 0.1034;
/// Rotation of the hand's TCP frame about the flange z axis, in rad (Franka's default `F_T_EE`).
pub const HAND_TCP_YAW: f64 = -FRAC_PI_4;

/// Franka's "ready" posture: elbow up, hand pointing straight down in front of the base.
pub const Q_READY: Joints = [
    0.0,
    -FRAC_PI_4,
    0.0,
    -3.0 * FRAC_PI_4,
    0.0,
    FRAC_PI_2,
    FRAC_PI_4,
];

// The twists are all multiples of π/2; exact cosines and sines keep the hand exactly vertical
// instead of off by the 6e-17 that `cos(π/2)` returns. A test ties them to `DH_ALPHA`.
const COS_ALPHA: [f64; 7] = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
const SIN_ALPHA: [f64; 7] = [0.0, -1.0, 1.0, 1.0, -1.0, 1.0, 1.0];
const COS_TCP_YAW: f64 = std::f64::consts::FRAC_1_SQRT_2;
const SIN_TCP_YAW: f64 = -std::f64::consts::FRAC_1_SQRT_2;

/// A rigid frame as a plain rotation matrix and origin: cheaper to chain than quaternions, and
/// the Jacobian needs the matrix columns anyway.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Frame {
    /// Orientation in the base frame.
    pub(crate) rotation: Matrix3<f64>,
    /// Origin in the base frame, in m.
    pub(crate) origin: Vector3<f64>,
}

impl Frame {
    /// As a nalgebra isometry for the public API.
    pub(crate) fn isometry(&self) -> Isometry3<f64> {
        let rotation = Rotation3::from_matrix_unchecked(self.rotation);
        Isometry3::from_parts(
            Translation3::from(self.origin),
            UnitQuaternion::from_rotation_matrix(&rotation),
        )
    }
}

/// Every frame the Jacobian and the poses need, from one pass down the chain.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Chain {
    /// Joint frames 1..=7: joint `i` turns about the z axis of frame `i`.
    pub(crate) joints: [Frame; 7],
    /// The flange.
    pub(crate) flange: Frame,
    /// The hand's TCP.
    pub(crate) tcp: Frame,
}

/// Runs the forward kinematics once for all frames.
pub(crate) fn chain(q: &Joints) -> Chain {
    let mut frame = Frame {
        rotation: Matrix3::identity(),
        origin: Vector3::zeros(),
    };
    let mut joints = [frame; 7];
    for (i, joint) in joints.iter_mut().enumerate() {
        let (sin_t, cos_t) = q[i].sin_cos();
        let (ca, sa) = (COS_ALPHA[i], SIN_ALPHA[i]);
        // Craig's link transform RotX(alpha)·TransX(a)·RotZ(theta)·TransZ(d), multiplied out.
        #[rustfmt::skip]
        let link = Matrix3::new(
            cos_t,      -sin_t,      0.0,
            sin_t * ca, cos_t * ca,  -sa,
            sin_t * sa, cos_t * sa,  ca,
        );
        let offset = Vector3::new(DH_A[i], -sa * DH_D[i], ca * DH_D[i]);
        frame = Frame {
            origin: frame.origin + frame.rotation * offset,
            rotation: frame.rotation * link,
        };
        *joint = frame;
    }
    let flange = Frame {
        origin: frame.origin + frame.rotation.column(2) * FLANGE_D,
        rotation: frame.rotation,
    };
    #[rustfmt::skip]
    let yaw = Matrix3::new(
        COS_TCP_YAW, -SIN_TCP_YAW, 0.0,
        SIN_TCP_YAW, COS_TCP_YAW,  0.0,
        0.0,         0.0,          1.0,
    );
    let tcp = Frame {
        origin: flange.origin + flange.rotation.column(2) * HAND_TCP_Z,
        rotation: flange.rotation * yaw,
    };
    Chain {
        joints,
        flange,
        tcp,
    }
}

/// The geometric Jacobian of the point `point` (base frame) carried by the chain.
pub(crate) fn jacobian_at(chain: &Chain, point: &Vector3<f64>) -> Matrix6x7 {
    let mut jacobian = Matrix6x7::zeros();
    for (i, joint) in chain.joints.iter().enumerate() {
        let axis: Vector3<f64> = joint.rotation.column(2).into();
        let linear = axis.cross(&(point - joint.origin));
        jacobian.fixed_view_mut::<3, 1>(0, i).copy_from(&linear);
        jacobian.fixed_view_mut::<3, 1>(3, i).copy_from(&axis);
    }
    jacobian
}

/// Pose of the flange in the robot base frame.
pub fn flange(q: &Joints) -> Isometry3<f64> {
    chain(q).flange.isometry()
}

/// Pose of the Franka Hand's TCP (between the fingertips) in the robot base frame.
pub fn tcp(q: &Joints) -> Isometry3<f64> {
    chain(q).tcp.isometry()
}

/// Geometric Jacobian of the TCP in the base frame: rows 0..3 map joint rates to the TCP's
/// linear velocity (m/s), rows 3..6 to its angular velocity (rad/s).
pub fn jacobian(q: &Joints) -> Matrix6x7 {
    let chain = chain(q);
    jacobian_at(&chain, &chain.tcp.origin)
}

/// [`tcp`] and [`jacobian`] from a single pass down the chain.
pub fn tcp_with_jacobian(q: &Joints) -> (Isometry3<f64>, Matrix6x7) {
    let chain = chain(q);
    (chain.tcp.isometry(), jacobian_at(&chain, &chain.tcp.origin))
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use nalgebra::Vector6;

    /// A small deterministic generator: the tests must not depend on a random-number crate.
    pub(crate) struct SplitMix(pub(crate) u64);

    impl SplitMix {
        pub(crate) fn unit(&mut self) -> f64 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^= z >> 31;
            (z >> 11) as f64 / (1u64 << 53) as f64
        }

        pub(crate) fn joints(&mut self) -> Joints {
            let mut q = [0.0; 7];
            for qi in &mut q {
                *qi = (self.unit() * 2.0 - 1.0) * 2.5;
            }
            q
        }
    }

    /// The DH table composed from nalgebra's own elementary transforms, as a reference that
    /// shares no code with `chain`.
    fn reference_tcp(q: &Joints) -> Isometry3<f64> {
        let mut pose = Isometry3::identity();
        for i in 0..7 {
            pose *= Isometry3::rotation(Vector3::x() * DH_ALPHA[i])
                * Isometry3::translation(DH_A[i], 0.0, 0.0)
                * Isometry3::rotation(Vector3::z() * q[i])
                * Isometry3::translation(0.0, 0.0, DH_D[i]);
        }
        pose * Isometry3::translation(0.0, 0.0, FLANGE_D + HAND_TCP_Z)
            * Isometry3::rotation(Vector3::z() * HAND_TCP_YAW)
    }

    #[test]
    fn exact_twists_match_the_table() {
        for i in 0..7 {
            assert!((COS_ALPHA[i] - DH_ALPHA[i].cos()).abs() < 1e-15);
            assert!((SIN_ALPHA[i] - DH_ALPHA[i].sin()).abs() < 1e-15);
        }
        assert!((COS_TCP_YAW - HAND_TCP_YAW.cos()).abs() < 1e-15);
        assert!((SIN_TCP_YAW - HAND_TCP_YAW.sin()).abs() < 1e-15);
    }

    #[test]
    fn ready_pose_matches_franka() {
        let pose = tcp(&Q_READY);
        let p = pose.translation.vector;
        // Franka's ready pose puts the TCP at about (0.307, 0, 0.487) m, hand down.
        assert!((p - Vector3::new(0.307, 0.0, 0.487)).norm() < 1e-3, "{p}");
        let z_axis = pose.rotation * Vector3::z();
        assert!((z_axis + Vector3::z()).norm() < 1e-12, "{z_axis}");
        let flange_p = flange(&Q_READY).translation.vector;
        assert!((flange_p - p - Vector3::z() * HAND_TCP_Z).norm() < 1e-12);
    }

    #[test]
    fn matches_composed_elementary_transforms() {
        let mut rng = SplitMix(7);
        for _ in 0..20 {
            let q = rng.joints();
            let (ours, reference) = (tcp(&q), reference_tcp(&q));
            assert!((ours.translation.vector - reference.translation.vector).norm() < 1e-12);
            assert!(ours.rotation.angle_to(&reference.rotation) < 1e-7);
            let diff = ours.rotation.to_rotation_matrix().matrix()
                - reference.rotation.to_rotation_matrix().matrix();
            assert!(diff.norm() < 1e-12);
        }
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let h = 1e-6;
        let mut rng = SplitMix(42);
        for _ in 0..10 {
            let q = rng.joints();
            let (pose, analytic) = tcp_with_jacobian(&q);
            assert_eq!(analytic, jacobian(&q));
            assert_eq!(pose, tcp(&q));
            for j in 0..7 {
                let (mut plus, mut minus) = (q, q);
                plus[j] += h;
                minus[j] -= h;
                let (tp, tm) = (tcp(&plus), tcp(&minus));
                let linear = (tp.translation.vector - tm.translation.vector) / (2.0 * h);
                // The rotation taking the minus pose to the plus one, in the base frame.
                let angular = (tp.rotation * tm.rotation.inverse()).scaled_axis() / (2.0 * h);
                let numeric = Vector6::new(
                    linear.x, linear.y, linear.z, angular.x, angular.y, angular.z,
                );
                let err = (analytic.column(j) - numeric).amax();
                assert!(err < 1e-6, "joint {j} at {q:?}: error {err}");
            }
        }
    }

    #[test]
    fn non_finite_joints_do_not_panic() {
        let mut q = Q_READY;
        q[3] = f64::NAN;
        assert!(tcp(&q).translation.vector.x.is_nan());
        q[3] = f64::INFINITY;
        assert!(!jacobian(&q).iter().all(|v| v.is_finite()));
    }
}
