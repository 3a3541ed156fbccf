//! A skinned, textured glTF actor (e.g. shared/data/gltf/Fox.glb): node hierarchy with TRS,
//! keyframe animation (step, linear with slerp, cubic spline), linear blend skinning with
//! inverse bind matrices, base-colour texture. The model is scaled to a target length, turned
//! from glTF's Y-up to our Z-up and walked along a path.

use crate::figure::Path;
use crate::mesh::{Mesh, Tri, Vertex};
use crate::texture::{srgb_to_linear, ImageTexture};
use glam::{DMat4, DVec2, DVec3, Mat4, Quat, Vec3};
use std::path::Path as FsPath;

#[derive(Clone, Copy, PartialEq)]
enum Interp {
    Step,
    Linear,
    Cubic,
}

#[derive(Clone, Copy, PartialEq)]
enum Prop {
    T,
    R,
    S,
}

struct Channel {
    node: usize,
    prop: Prop,
    interp: Interp,
    times: Vec<f32>,
    /// 3 or 4 floats per key (x3 for cubic: in-tangent, value, out-tangent).
    values: Vec<f32>,
}

struct Node {
    t: Vec3,
    r: Quat,
    s: Vec3,
    children: Vec<usize>,
}

pub struct GltfActor {
    nodes: Vec<Node>,
    roots: Vec<usize>,
    channels: Vec<Channel>,
    duration: f32,
    /// Rest positions, normals, uvs, joints, weights.
    pos: Vec<Vec3>,
    nrm: Vec<Vec3>,
    uv: Vec<DVec2>,
    joints: Vec<[u16; 4]>,
    weights: Vec<[f32; 4]>,
    indices: Vec<[u32; 3]>,
    skin_joints: Vec<usize>,
    ibm: Vec<Mat4>,
    pub texture: Option<ImageTexture>,
    /// glTF units to metres, and the Y-up to Z-up turn.
    place: DMat4,
    pub path: Box<dyn Path>,
    pub material: u16,
    pub animation_name: String,
}

fn err(path: &FsPath, m: impl std::fmt::Display) -> String {
    format!("{}: {m}", path.display())
}

impl GltfActor {
    /// Loads the first skinned primitive and the named animation (or the one whose name
    /// contains "walk", else the first). `length` is the target size in metres.
    pub fn load(
        path: &FsPath,
        animation: Option<&str>,
        length: f64,
        actor_path: Box<dyn Path>,
        material: u16,
    ) -> Result<GltfActor, String> {
        let (doc, buffers, images) = gltf::import(path).map_err(|e| err(path, format!("cannot load glTF: {e}")))?;
        let nodes: Vec<Node> = doc
            .nodes()
            .map(|n| {
                let (t, r, s) = n.transform().decomposed();
                Node { t: Vec3::from(t), r: Quat::from_array(r), s: Vec3::from(s), children: n.children().map(|c| c.index()).collect() }
            })
            .collect();
        let scene = doc.default_scene().or_else(|| doc.scenes().next()).ok_or_else(|| err(path, "glTF has no scene"))?;
        let roots = scene.nodes().map(|n| n.index()).collect();
        let mesh_node =
            doc.nodes().find(|n| n.mesh().is_some() && n.skin().is_some()).ok_or_else(|| err(path, "glTF has no skinned mesh"))?;
        let skin = mesh_node.skin().unwrap();
        let prim = mesh_node.mesh().unwrap().primitives().next().ok_or_else(|| err(path, "mesh has no primitive"))?;
        let rd = prim.reader(|b| Some(&buffers[b.index()]));
        let pos: Vec<Vec3> = rd.read_positions().ok_or_else(|| err(path, "mesh has no POSITION"))?.map(Vec3::from).collect();
        let n = pos.len();
        let nrm: Vec<Vec3> = rd.read_normals().map(|it| it.map(Vec3::from).collect()).unwrap_or_else(|| vec![Vec3::Z; n]);
        let uv: Vec<DVec2> = rd
            .read_tex_coords(0)
            .map(|t| t.into_f32().map(|c| DVec2::new(c[0] as f64, c[1] as f64)).collect())
            .unwrap_or_else(|| vec![DVec2::ZERO; n]);
        let joints: Vec<[u16; 4]> = rd.read_joints(0).ok_or_else(|| err(path, "skinned mesh has no JOINTS_0"))?.into_u16().collect();
        let weights: Vec<[f32; 4]> = rd.read_weights(0).ok_or_else(|| err(path, "skinned mesh has no WEIGHTS_0"))?.into_f32().collect();
        let flat: Vec<u32> = rd.read_indices().map(|i| i.into_u32().collect()).unwrap_or_else(|| (0..n as u32).collect());
        let indices: Vec<[u32; 3]> = flat.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
        if [nrm.len(), uv.len(), joints.len(), weights.len()].iter().any(|&l| l != n) || flat.iter().any(|&i| i as usize >= n) {
            return Err(err(path, "inconsistent vertex attribute counts or indices"));
        }
        let skin_joints: Vec<usize> = skin.joints().map(|j| j.index()).collect();
        let ibm: Vec<Mat4> = match skin.reader(|b| Some(&buffers[b.index()])).read_inverse_bind_matrices() {
            Some(it) => it.map(|m| Mat4::from_cols_array_2d(&m)).collect(),
            None => vec![Mat4::IDENTITY; skin_joints.len()],
        };
        let texture = prim.material().pbr_metallic_roughness().base_color_texture().and_then(|info| {
            let img = &images[info.texture().source().index()];
            let ch = match img.format {
                gltf::image::Format::R8G8B8A8 => 4,
                gltf::image::Format::R8G8B8 => 3,
                _ => return None,
            };
            let lin = img.pixels.chunks_exact(ch).map(|p| [0, 1, 2].map(|k| srgb_to_linear(p[k] as f64 / 255.0) as f32)).collect();
            Some(ImageTexture { width: img.width as usize, height: img.height as usize, linear: lin })
        });
        let anims: Vec<_> = doc.animations().collect();
        let anim = match animation {
            Some(name) => anims.iter().find(|a| a.name() == Some(name)).ok_or_else(|| err(path, format!("no animation named '{name}'")))?,
            None => anims
                .iter()
                .find(|a| a.name().map(|s| s.to_lowercase().contains("walk")).unwrap_or(false))
                .or(anims.first())
                .ok_or_else(|| err(path, "glTF has no animation"))?,
        };
        let mut channels = Vec::new();
        let mut duration = 0.0f32;
        for ch in anim.channels() {
            let r = ch.reader(|b| Some(&buffers[b.index()]));
            let times: Vec<f32> = r.read_inputs().ok_or_else(|| err(path, "animation channel without inputs"))?.collect();
            let (prop, values): (Prop, Vec<f32>) = match r.read_outputs().ok_or_else(|| err(path, "animation channel without outputs"))? {
                gltf::animation::util::ReadOutputs::Translations(it) => (Prop::T, it.flatten().collect()),
                gltf::animation::util::ReadOutputs::Rotations(it) => (Prop::R, it.into_f32().flatten().collect()),
                gltf::animation::util::ReadOutputs::Scales(it) => (Prop::S, it.flatten().collect()),
                _ => continue, // morph weights do not move geometry we skin
            };
            let interp = match ch.sampler().interpolation() {
                gltf::animation::Interpolation::Step => Interp::Step,
                gltf::animation::Interpolation::Linear => Interp::Linear,
                gltf::animation::Interpolation::CubicSpline => Interp::Cubic,
            };
            duration = duration.max(times.last().copied().unwrap_or(0.0));
            channels.push(Channel { node: ch.target().node().index(), prop, interp, times, values });
        }
        let mut actor = GltfActor {
            nodes,
            roots,
            channels,
            duration,
            pos,
            nrm,
            uv,
            joints,
            weights,
            indices,
            skin_joints,
            ibm,
            texture,
            place: DMat4::from_rotation_x(std::f64::consts::FRAC_PI_2),
            path: actor_path,
            material,
            animation_name: anim.name().unwrap_or("").to_string(),
        };
        // Scale from the animated pose at t = 0: largest horizontal extent = `length`, feet on z = 0.
        let (p0, _) = actor.skinned(0.0);
        let w: Vec<DVec3> = p0.iter().map(|p| actor.place.transform_point3(p.as_dvec3())).collect();
        let lo = w.iter().fold(DVec3::splat(f64::INFINITY), |a, b| a.min(*b));
        let hi = w.iter().fold(DVec3::splat(f64::NEG_INFINITY), |a, b| a.max(*b));
        let ext = (hi - lo).x.max((hi - lo).y);
        if !(ext.is_finite() && ext > 0.0) {
            return Err(err(path, "degenerate skinned mesh"));
        }
        let s = length / ext;
        let c = (lo + hi) * 0.5;
        actor.place = DMat4::from_scale(DVec3::splat(s)) * DMat4::from_translation(DVec3::new(-c.x, -c.y, -lo.z)) * actor.place;
        Ok(actor)
    }

    fn sample(&self, ch: &Channel, t: f32) -> [f32; 4] {
        let k = if ch.prop == Prop::R { 4 } else { 3 };
        let stride = if ch.interp == Interp::Cubic { 3 * k } else { k };
        let val = |i: usize| -> [f32; 4] {
            let o = i * stride + if ch.interp == Interp::Cubic { k } else { 0 };
            let mut v = [0.0; 4];
            v[..k].copy_from_slice(&ch.values[o..o + k]);
            v
        };
        let n = ch.times.len();
        if n == 1 || t <= ch.times[0] {
            return val(0);
        }
        if t >= ch.times[n - 1] {
            return val(n - 1);
        }
        let i = ch.times.partition_point(|&x| x <= t) - 1;
        let (t0, t1) = (ch.times[i], ch.times[i + 1]);
        let dt = t1 - t0;
        let u = (t - t0) / dt;
        match ch.interp {
            Interp::Step => val(i),
            Interp::Linear => {
                let (a, b) = (val(i), val(i + 1));
                if ch.prop == Prop::R {
                    Quat::from_array(a).slerp(Quat::from_array(b), u).to_array()
                } else {
                    [0, 1, 2, 3].map(|j| a[j] + (b[j] - a[j]) * u)
                }
            }
            Interp::Cubic => {
                // Hermite spline with tangents scaled by the key interval (glTF spec appendix C).
                let (p0, p1) = (val(i), val(i + 1));
                let m0 = &ch.values[i * stride + 2 * k..i * stride + 3 * k];
                let m1 = &ch.values[(i + 1) * stride..(i + 1) * stride + k];
                let (u2, u3) = (u * u, u * u * u);
                let mut out = [0.0; 4];
                for j in 0..k {
                    out[j] = (2.0 * u3 - 3.0 * u2 + 1.0) * p0[j]
                        + (u3 - 2.0 * u2 + u) * dt * m0[j]
                        + (-2.0 * u3 + 3.0 * u2) * p1[j]
                        + (u3 - u2) * dt * m1[j];
                }
                if ch.prop == Prop::R {
                    out = Quat::from_array(out).normalize().to_array();
                }
                out
            }
        }
    }

    /// Skinned positions and normals in glTF space at animation time t (looping).
    fn skinned(&self, t: f64) -> (Vec<Vec3>, Vec<Vec3>) {
        let ta = if self.duration > 0.0 { (t as f32).rem_euclid(self.duration) } else { 0.0 };
        let mut trs: Vec<(Vec3, Quat, Vec3)> = self.nodes.iter().map(|n| (n.t, n.r, n.s)).collect();
        for ch in &self.channels {
            let v = self.sample(ch, ta);
            match ch.prop {
                Prop::T => trs[ch.node].0 = Vec3::new(v[0], v[1], v[2]),
                Prop::R => trs[ch.node].1 = Quat::from_array(v).normalize(),
                Prop::S => trs[ch.node].2 = Vec3::new(v[0], v[1], v[2]),
            }
        }
        let mut global = vec![Mat4::IDENTITY; self.nodes.len()];
        let mut stack: Vec<(usize, Mat4)> = self.roots.iter().map(|&r| (r, Mat4::IDENTITY)).collect();
        while let Some((i, parent)) = stack.pop() {
            let (t, r, s) = trs[i];
            let g = parent * Mat4::from_scale_rotation_translation(s, r, t);
            global[i] = g;
            stack.extend(self.nodes[i].children.iter().map(|&c| (c, g)));
        }
        let jm: Vec<Mat4> = self.skin_joints.iter().zip(&self.ibm).map(|(&j, ibm)| global[j] * *ibm).collect();
        let mut pos = Vec::with_capacity(self.pos.len());
        let mut nrm = Vec::with_capacity(self.pos.len());
        for v in 0..self.pos.len() {
            let mut m = Mat4::ZERO;
            for k in 0..4 {
                let w = self.weights[v][k];
                if w != 0.0 {
                    m += jm[self.joints[v][k] as usize] * w;
                }
            }
            pos.push(m.transform_point3(self.pos[v]));
            nrm.push(m.transform_vector3(self.nrm[v]).normalize_or_zero());
        }
        (pos, nrm)
    }

    fn world(&self, t: f64) -> DMat4 {
        let (p, yaw) = self.path.at(t);
        // glTF assets face +Z, which `place` turns to -Y; yaw so that it faces the heading.
        DMat4::from_translation(p) * DMat4::from_rotation_z(yaw + std::f64::consts::FRAC_PI_2) * self.place
    }

    pub fn mesh(&self, t: f64, dt: f64) -> Mesh {
        let (p0, n0) = self.skinned(t);
        let (p1, _) = self.skinned(t + dt);
        let (w0, w1) = (self.world(t), self.world(t + dt));
        let verts: Vec<Vertex> = (0..p0.len())
            .map(|i| Vertex {
                pos: w0.transform_point3(p0[i].as_dvec3()),
                next: w1.transform_point3(p1[i].as_dvec3()),
                normal: w0.transform_vector3(n0[i].as_dvec3()).normalize_or_zero(),
                uv: self.uv[i],
            })
            .collect();
        Mesh {
            tris: self.indices.iter().map(|ix| Tri { v: ix.map(|i| verts[i as usize]), material: self.material, dynamic: true }).collect(),
        }
    }
}
