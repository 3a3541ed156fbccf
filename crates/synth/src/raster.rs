//! A z-buffer triangle rasteriser for ground truth: near-plane clipping in camera space,
//! perspective-correct interpolation, exact z-depth, next-frame positions (for flow), normals,
//! and supersampled shaded colour. Samples sit at pixel centres (+0.5) in the 1x pass.

use crate::mesh::{Tri, Vertex};
use crate::texture::{linear_to_srgb, Material};
use glam::{DVec2, DVec3};
use uf_geom::Camera;

const NEAR: f64 = 0.05;

/// Per-sample geometry at pixel centres.
pub struct GBuffer {
    pub width: usize,
    pub height: usize,
    /// z-depth, 0 where nothing was hit.
    pub depth: Vec<f32>,
    /// World position of the visible point one frame later.
    pub next: Vec<DVec3>,
    /// World-space unit normal facing the camera.
    pub normal: Vec<DVec3>,
    pub dynamic: Vec<bool>,
    /// Linear shaded colour at the sample.
    pub color: Vec<DVec3>,
}

#[derive(Clone, Copy)]
struct CV {
    cam: DVec3,
    v: Vertex,
}

fn lerp_cv(a: &CV, b: &CV, t: f64) -> CV {
    CV {
        cam: a.cam.lerp(b.cam, t),
        v: Vertex {
            pos: a.v.pos.lerp(b.v.pos, t),
            next: a.v.next.lerp(b.v.next, t),
            normal: a.v.normal.lerp(b.v.normal, t),
            uv: a.v.uv.lerp(b.v.uv, t),
        },
    }
}

/// Clips a triangle against z >= NEAR (Sutherland-Hodgman on one plane): 0, 3 or 4 vertices.
fn clip_near(tri: [CV; 3]) -> Vec<CV> {
    let mut out = Vec::with_capacity(4);
    for i in 0..3 {
        let a = &tri[i];
        let b = &tri[(i + 1) % 3];
        let (ina, inb) = (a.cam.z >= NEAR, b.cam.z >= NEAR);
        if ina {
            out.push(*a);
        }
        if ina != inb {
            let t = (NEAR - a.cam.z) / (b.cam.z - a.cam.z);
            out.push(lerp_cv(a, b, t));
        }
    }
    out
}

/// Directional light used for Lambertian shading (fixed: the scene is view-independent).
pub fn shade(albedo: DVec3, n: DVec3) -> DVec3 {
    let l = DVec3::new(0.35, -0.45, 0.82).normalize();
    albedo * (0.45 + 0.55 * n.dot(l).abs())
}

/// Renders with `ss` x `ss` samples per pixel. Geometry buffers hold the samples at sub-pixel
/// centres; with ss = 1 those are the pixel centres.
pub fn render(cam: &Camera, tris: &[Tri], materials: &[Material], ss: usize) -> GBuffer {
    let (w, h) = (cam.width * ss, cam.height * ss);
    let s = ss as f64;
    let n = w * h;
    let mut g = GBuffer {
        width: w,
        height: h,
        depth: vec![0.0; n],
        next: vec![DVec3::ZERO; n],
        normal: vec![DVec3::ZERO; n],
        dynamic: vec![false; n],
        color: vec![DVec3::ZERO; n],
    };
    let mut zbuf = vec![f64::INFINITY; n];
    let eye = cam.center();
    for tri in tris {
        let cvs = tri.v.map(|v| CV { cam: cam.to_camera(v.pos), v });
        if cvs.iter().all(|c| c.cam.z < NEAR) {
            continue;
        }
        let poly = clip_near(cvs);
        for k in 1..poly.len().saturating_sub(1) {
            let t = [poly[0], poly[k], poly[k + 1]];
            // Screen positions in supersampled pixels.
            let sp: [DVec2; 3] = t.map(|c| cam.project_cam(c.cam) * s);
            let area = (sp[1] - sp[0]).perp_dot(sp[2] - sp[0]);
            if area.abs() < 1e-12 {
                continue;
            }
            let minx = sp.iter().map(|p| p.x).fold(f64::INFINITY, f64::min).floor().max(0.0) as usize;
            let maxx = sp.iter().map(|p| p.x).fold(f64::NEG_INFINITY, f64::max).ceil().min(w as f64) as usize;
            let miny = sp.iter().map(|p| p.y).fold(f64::INFINITY, f64::min).floor().max(0.0) as usize;
            let maxy = sp.iter().map(|p| p.y).fold(f64::NEG_INFINITY, f64::max).ceil().min(h as f64) as usize;
            let inv_z = t.map(|c| 1.0 / c.cam.z);
            for y in miny..maxy {
                for x in minx..maxx {
                    let p = DVec2::new(x as f64 + 0.5, y as f64 + 0.5);
                    let l0 = (sp[2] - sp[1]).perp_dot(p - sp[1]) / area;
                    let l1 = (sp[0] - sp[2]).perp_dot(p - sp[2]) / area;
                    let l2 = 1.0 - l0 - l1;
                    // Half-open coverage test so that shared edges are drawn once.
                    if l0 < 0.0 || l1 < 0.0 || l2 < 0.0 {
                        continue;
                    }
                    let iz = l0 * inv_z[0] + l1 * inv_z[1] + l2 * inv_z[2];
                    let z = 1.0 / iz;
                    let i = y * w + x;
                    if z >= zbuf[i] {
                        continue;
                    }
                    zbuf[i] = z;
                    let b = [l0 * inv_z[0] / iz, l1 * inv_z[1] / iz, l2 * inv_z[2] / iz];
                    let mix3 = |f: &dyn Fn(&Vertex) -> DVec3| f(&t[0].v) * b[0] + f(&t[1].v) * b[1] + f(&t[2].v) * b[2];
                    let pos = mix3(&|v| v.pos);
                    let mut nrm = mix3(&|v| v.normal).normalize_or_zero();
                    if nrm.dot(eye - pos) < 0.0 {
                        nrm = -nrm;
                    }
                    let uv = t[0].v.uv * b[0] + t[1].v.uv * b[1] + t[2].v.uv * b[2];
                    g.depth[i] = z as f32;
                    g.next[i] = mix3(&|v| v.next);
                    g.normal[i] = nrm;
                    g.dynamic[i] = tri.dynamic;
                    g.color[i] = shade(materials[tri.material as usize].albedo(uv), nrm);
                }
            }
        }
    }
    g
}

/// Box-filters a supersampled colour buffer down and encodes sRGB in [0, 1].
pub fn resolve_srgb(g: &GBuffer, ss: usize) -> Vec<f32> {
    let (w, h) = (g.width / ss, g.height / ss);
    let mut out = vec![0.0f32; w * h * 3];
    for y in 0..h {
        for x in 0..w {
            let mut c = DVec3::ZERO;
            for j in 0..ss {
                for i in 0..ss {
                    c += g.color[(y * ss + j) * g.width + x * ss + i];
                }
            }
            c /= (ss * ss) as f64;
            let o = (y * w + x) * 3;
            out[o] = linear_to_srgb(c.x) as f32;
            out[o + 1] = linear_to_srgb(c.y) as f32;
            out[o + 2] = linear_to_srgb(c.z) as f32;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::quad;
    use uf_geom::Split;

    #[test]
    fn plane_depth_is_exact_and_clipping_keeps_it() {
        // A large floor passing under and behind the camera: clipping must keep the visible
        // part and its z-depth must equal the analytic ray-plane intersection.
        let cam = Camera::look_at("c", Split::Train, 40, 30, 70.0, DVec3::new(0.0, -2.0, 1.0), DVec3::new(0.0, 0.0, 0.0), DVec3::Z);
        let e = 20.0;
        let uvs = [DVec2::ZERO; 4];
        let m = quad(DVec3::new(-e, -e, 0.0), DVec3::new(e, -e, 0.0), DVec3::new(e, e, 0.0), DVec3::new(-e, e, 0.0), uvs, 0);
        let g = render(&cam, &m.tris, &[Material::Solid(DVec3::ONE)], 1);
        let mut hits = 0;
        for y in 0..30 {
            for x in 0..40 {
                let (o, d) = cam.ray(DVec2::new(x as f64 + 0.5, y as f64 + 0.5));
                let zt = if d.z < 0.0 { -o.z / d.z } else { 0.0 };
                let z = g.depth[y * 40 + x] as f64;
                if zt > 0.0 && zt < 30.0 {
                    assert!((z - zt).abs() < 1e-4 * zt, "({x},{y}) {z} vs {zt}");
                    hits += 1;
                } else if zt == 0.0 {
                    assert_eq!(z, 0.0);
                }
            }
        }
        assert!(hits > 500);
    }
}
