//! The vector types used throughout: glam's, as rapier re-exports them (one glam for physics
//! and rendering).

pub use rapier3d::glamx::glam;
pub use rapier3d::glamx::{DMat3, DMat4, DQuat, DVec3, Mat3, Quat, Vec2, Vec3};

/// A rigid transform `world_from_local` in single precision (rendering).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose32 {
    pub rotation: Mat3,
    pub translation: Vec3,
}

impl Pose32 {
    pub const IDENTITY: Pose32 = Pose32 {
        rotation: Mat3::IDENTITY,
        translation: Vec3::ZERO,
    };

    pub fn new(rotation: Quat, translation: Vec3) -> Pose32 {
        Pose32 {
            rotation: Mat3::from_quat(rotation),
            translation,
        }
    }

    pub fn transform_point(&self, p: Vec3) -> Vec3 {
        self.rotation * p + self.translation
    }
}
