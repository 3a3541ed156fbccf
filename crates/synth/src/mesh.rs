//! Triangle meshes with the per-vertex attributes the renderer interpolates: world position at
//! time t and at t + 1/fps (for exact optical flow), normal and material coordinates.

use glam::{DMat4, DVec2, DVec3};

#[derive(Clone, Copy, Debug)]
pub struct Vertex {
    pub pos: DVec3,
    /// The same surface point one frame later.
    pub next: DVec3,
    pub normal: DVec3,
    pub uv: DVec2,
}

#[derive(Clone, Copy, Debug)]
pub struct Tri {
    pub v: [Vertex; 3],
    pub material: u16,
    pub dynamic: bool,
}

#[derive(Clone, Debug, Default)]
pub struct Mesh {
    pub tris: Vec<Tri>,
}

impl Mesh {
    pub fn extend(&mut self, other: Mesh) {
        self.tris.extend(other.tris);
    }
}

/// A static quad (a, b, c, d counter-clockwise seen from the side the normal points to), with
/// material coordinates given per corner.
pub fn quad(a: DVec3, b: DVec3, c: DVec3, d: DVec3, uvs: [DVec2; 4], material: u16) -> Mesh {
    let n = (b - a).cross(d - a).normalize();
    let vx = |p: DVec3, uv: DVec2| Vertex { pos: p, next: p, normal: n, uv };
    let (va, vb, vc, vd) = (vx(a, uvs[0]), vx(b, uvs[1]), vx(c, uvs[2]), vx(d, uvs[3]));
    Mesh { tris: vec![Tri { v: [va, vb, vc], material, dynamic: false }, Tri { v: [va, vc, vd], material, dynamic: false }] }
}

/// A unit-parameterised shape in its local frame (before placing with a transform).
#[derive(Clone, Debug, Default)]
pub struct LocalShape {
    /// (position, normal, uv) per vertex.
    pub verts: Vec<(DVec3, DVec3, DVec2)>,
    pub indices: Vec<[usize; 3]>,
}

impl LocalShape {
    /// Axis-aligned box of half sizes `h`, centred at the origin, outward normals.
    pub fn cuboid(h: DVec3) -> LocalShape {
        let mut s = LocalShape::default();
        let faces = [
            (DVec3::X, DVec3::Y, DVec3::Z),
            (-DVec3::X, DVec3::Z, DVec3::Y),
            (DVec3::Y, DVec3::Z, DVec3::X),
            (-DVec3::Y, DVec3::X, DVec3::Z),
            (DVec3::Z, DVec3::X, DVec3::Y),
            (-DVec3::Z, DVec3::Y, DVec3::X),
        ];
        for (n, a, b) in faces {
            let base = s.verts.len();
            for (i, j) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
                let p = (n + a * i + b * j) * h;
                let uv = DVec2::new(p.dot(a) + a.dot(h), p.dot(b) + b.dot(h));
                s.verts.push((p, n, uv));
            }
            // Orient so that the winding matches the outward normal.
            let (p0, p1, p2) = (s.verts[base].0, s.verts[base + 1].0, s.verts[base + 2].0);
            if (p1 - p0).cross(p2 - p0).dot(n) > 0.0 {
                s.indices.push([base, base + 1, base + 2]);
                s.indices.push([base, base + 2, base + 3]);
            } else {
                s.indices.push([base, base + 2, base + 1]);
                s.indices.push([base, base + 3, base + 2]);
            }
        }
        s
    }

    /// Capsule along +z from 0 to `len`, radius `r`: a cylinder with hemispherical caps.
    pub fn capsule(r: f64, len: f64, seg: usize, rings: usize) -> LocalShape {
        let mut s = LocalShape::default();
        // Latitude rows from the bottom pole to the top pole; caps are hemispheres.
        let mut rows: Vec<(f64, f64, f64)> = Vec::new(); // (z centre offset, polar angle, v)
        for i in 0..=rings {
            let a = -std::f64::consts::FRAC_PI_2 + std::f64::consts::FRAC_PI_2 * i as f64 / rings as f64;
            rows.push((0.0, a, 0.0));
        }
        for i in 0..=rings {
            let a = std::f64::consts::FRAC_PI_2 * i as f64 / rings as f64;
            rows.push((len, a, 0.0));
        }
        let ncol = seg + 1;
        for &(zc, a, _) in &rows {
            for j in 0..ncol {
                let phi = std::f64::consts::TAU * j as f64 / seg as f64;
                let n = DVec3::new(a.cos() * phi.cos(), a.cos() * phi.sin(), a.sin());
                let p = DVec3::new(0.0, 0.0, zc) + n * r;
                s.verts.push((p, n, DVec2::new(phi * r, p.z)));
            }
        }
        for ri in 0..rows.len() - 1 {
            for j in 0..seg {
                let a = ri * ncol + j;
                let b = a + 1;
                let c = a + ncol;
                let d = c + 1;
                s.indices.push([a, b, d]);
                s.indices.push([a, d, c]);
            }
        }
        s
    }

    /// Places the shape with transforms at t and t+1 into a mesh.
    pub fn place(&self, m: DMat4, m_next: DMat4, material: u16, dynamic: bool) -> Mesh {
        let tris = self
            .indices
            .iter()
            .map(|idx| {
                let v = idx.map(|i| {
                    let (p, n, uv) = self.verts[i];
                    Vertex { pos: m.transform_point3(p), next: m_next.transform_point3(p), normal: m.transform_vector3(n).normalize(), uv }
                });
                Tri { v, material, dynamic }
            })
            .collect();
        Mesh { tris }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check_outward(s: &LocalShape, centre_of: impl Fn(DVec3) -> DVec3) {
        for t in &s.indices {
            let (a, b, c) = (s.verts[t[0]].0, s.verts[t[1]].0, s.verts[t[2]].0);
            let gn = (b - a).cross(c - a);
            if gn.length() < 1e-12 {
                continue; // degenerate pole triangles
            }
            let mid = (a + b + c) / 3.0;
            assert!(gn.dot(mid - centre_of(mid)) > 0.0, "inward triangle");
        }
    }

    #[test]
    fn shapes_wind_outward() {
        check_outward(&LocalShape::cuboid(DVec3::new(1.0, 2.0, 0.5)), |_| DVec3::ZERO);
        check_outward(&LocalShape::capsule(0.2, 1.0, 10, 4), |p| DVec3::new(0.0, 0.0, p.z.clamp(0.0, 1.0)));
    }
}
