//! The built-in actor: an articulated figure of capsules (pelvis, torso, head, two-segment arms
//! and legs) with a walking cycle, moving along a path. Forward kinematics gives each part's
//! transform at any time, so positions one frame later are exact.

use crate::mesh::{LocalShape, Mesh};
use glam::{DMat4, DVec3};

/// Where an actor is and which way it faces at time t (world Z up, heading = yaw of local +x).
pub trait Path: Sync {
    fn at(&self, t: f64) -> (DVec3, f64);
}

/// Walks a circle of `radius` about `centre` at `speed` m/s, starting at angle `phase`.
pub struct CirclePath {
    pub centre: DVec3,
    pub radius: f64,
    pub speed: f64,
    pub phase: f64,
}

impl Path for CirclePath {
    fn at(&self, t: f64) -> (DVec3, f64) {
        let a = self.phase + self.speed * t / self.radius;
        let p = self.centre + DVec3::new(a.cos(), a.sin(), 0.0) * self.radius;
        (p, a + std::f64::consts::FRAC_PI_2)
    }
}

/// Walks back and forth between two points (smooth turn-around by a cosine profile).
pub struct LinePath {
    pub a: DVec3,
    pub b: DVec3,
    /// Seconds for one way.
    pub period: f64,
}

impl Path for LinePath {
    fn at(&self, t: f64) -> (DVec3, f64) {
        let s = 0.5 - 0.5 * (std::f64::consts::PI * t / self.period).cos();
        let d = self.b - self.a;
        let dir = (std::f64::consts::PI * t / self.period).sin().signum();
        let dir = if dir == 0.0 { 1.0 } else { dir };
        (self.a + d * s, (d.y * dir).atan2(d.x * dir))
    }
}

pub struct Figure {
    pub path: Box<dyn Path>,
    /// Steps per second of the walking cycle.
    pub cadence: f64,
    /// Materials: skin, shirt, trousers.
    pub materials: [u16; 3],
}

struct Part {
    shape: usize,
    mat: usize,
}

impl Figure {
    fn shapes() -> Vec<LocalShape> {
        vec![
            LocalShape::capsule(0.15, 0.45, 12, 4),  // torso
            LocalShape::capsule(0.11, 0.06, 12, 4),  // head
            LocalShape::capsule(0.075, 0.38, 10, 3), // thigh
            LocalShape::capsule(0.06, 0.38, 10, 3),  // shin
            LocalShape::capsule(0.05, 0.26, 8, 3),   // upper arm
            LocalShape::capsule(0.045, 0.24, 8, 3),  // forearm
        ]
    }

    /// Part-to-world transforms at time t (capsules extend along their local +z).
    fn transforms(&self, t: f64) -> Vec<(Part, DMat4)> {
        let (p, yaw) = self.path.at(t);
        let ph = std::f64::consts::TAU * self.cadence * 0.5 * t;
        let bob = 0.02 * (2.0 * ph).cos();
        let root = DMat4::from_translation(p + DVec3::new(0.0, 0.0, 0.92 + bob)) * DMat4::from_rotation_z(yaw);
        let down = DMat4::from_rotation_x(std::f64::consts::PI);
        // Pitch about the local y axis; positive swings the limb forward (+x).
        let pitch = |a: f64| DMat4::from_rotation_y(-a);
        let mut out = Vec::new();
        out.push((Part { shape: 0, mat: 1 }, root * DMat4::from_translation(DVec3::new(0.0, 0.0, 0.05))));
        out.push((Part { shape: 1, mat: 0 }, root * DMat4::from_translation(DVec3::new(0.0, 0.0, 0.78))));
        for (side, s) in [(1.0, 0.0), (-1.0, std::f64::consts::PI)] {
            let swing = 0.45 * (ph + s).sin();
            let knee = 0.6 * (0.5 + 0.5 * (ph + s + 1.2).sin()).powi(2);
            let hip = root * DMat4::from_translation(DVec3::new(0.0, 0.1 * side, 0.0)) * pitch(swing) * down;
            out.push((Part { shape: 2, mat: 2 }, hip));
            let shin = hip * DMat4::from_translation(DVec3::new(0.0, 0.0, 0.42)) * DMat4::from_rotation_y(knee);
            out.push((Part { shape: 3, mat: 2 }, shin));
            let arm_swing = -0.35 * (ph + s).sin();
            let shoulder = root
                * DMat4::from_translation(DVec3::new(0.0, 0.22 * side, 0.58))
                * DMat4::from_rotation_x(0.12 * side)
                * pitch(arm_swing)
                * down;
            out.push((Part { shape: 4, mat: 1 }, shoulder));
            let elbow = shoulder
                * DMat4::from_translation(DVec3::new(0.0, 0.0, 0.29))
                * DMat4::from_rotation_y(-0.3 - 0.25 * (0.5 + 0.5 * (ph + s).sin()));
            out.push((Part { shape: 5, mat: 0 }, elbow));
        }
        out
    }

    /// Mesh at time t with next-frame positions at t + dt.
    pub fn mesh(&self, t: f64, dt: f64) -> Mesh {
        let shapes = Self::shapes();
        let now = self.transforms(t);
        let next = self.transforms(t + dt);
        let mut m = Mesh::default();
        for ((part, a), (_, b)) in now.into_iter().zip(next) {
            m.extend(shapes[part.shape].place(a, b, self.materials[part.mat], true));
        }
        m
    }
}

/// A rigid box spinning about a vertical axis and bobbing over a fixed point.
pub struct SpinningBox {
    pub centre: DVec3,
    pub half: DVec3,
    pub spin: f64,
    pub material: u16,
}

impl SpinningBox {
    fn transform(&self, t: f64) -> DMat4 {
        DMat4::from_translation(self.centre + DVec3::new(0.0, 0.0, 0.08 * (2.0 * t).sin()))
            * DMat4::from_rotation_z(self.spin * t)
            * DMat4::from_rotation_x(0.3)
    }

    pub fn mesh(&self, t: f64, dt: f64) -> Mesh {
        LocalShape::cuboid(self.half).place(self.transform(t), self.transform(t + dt), self.material, true)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn figure_stands_on_the_floor_and_moves() {
        let f = Figure {
            path: Box::new(CirclePath { centre: DVec3::ZERO, radius: 1.0, speed: 0.8, phase: 0.0 }),
            cadence: 1.8,
            materials: [0, 1, 2],
        };
        for k in 0..10 {
            let m = f.mesh(k as f64 * 0.1, 0.1);
            let zmin = m.tris.iter().flat_map(|t| t.v.iter().map(|v| v.pos.z)).fold(f64::INFINITY, f64::min);
            let zmax = m.tris.iter().flat_map(|t| t.v.iter().map(|v| v.pos.z)).fold(f64::NEG_INFINITY, f64::max);
            assert!(zmin > -0.05 && zmin < 0.15, "feet at {zmin}");
            assert!(zmax > 1.5 && zmax < 1.9, "head at {zmax}");
            // next positions equal the mesh one step later
            let m2 = f.mesh(k as f64 * 0.1 + 0.1, 0.1);
            assert!((m.tris[7].v[1].next - m2.tris[7].v[1].pos).length() < 1e-12);
        }
    }
}
