//! The benchmark world (docs/METHOD.md §4): a textured room with props, moving actors, and a ring
//! of training cameras ~360/n degrees apart with held-out cameras between them. World Z is up.

use crate::figure::{CirclePath, Figure, LinePath, SpinningBox};
use crate::gltf_actor::GltfActor;
use crate::mesh::{quad, LocalShape, Mesh};
use crate::texture::Material;
use glam::{DMat4, DVec2, DVec3};
use rand::Rng;
use uf_geom::{Camera, Split};

pub struct World {
    pub materials: Vec<Material>,
    statics: Mesh,
    figure: Option<Figure>,
    spinner: SpinningBox,
    gltf: Option<GltfActor>,
}

pub const ROOM_HALF: f64 = 4.5;
pub const ROOM_HEIGHT: f64 = 3.0;

fn c(r: f64, g: f64, b: f64) -> DVec3 {
    DVec3::new(r, g, b)
}

impl World {
    pub fn build(rng: &mut impl Rng, gltf_path: Option<&std::path::Path>, with_figure: bool) -> Result<World, String> {
        let mut mats = Vec::new();
        let mut add = |m: Material| {
            mats.push(m);
            (mats.len() - 1) as u16
        };
        let seed = rng.gen::<u64>();
        let floor = add(Material::Checker { a: c(0.55, 0.5, 0.42), b: c(0.25, 0.22, 0.2), scale: 0.5, seed });
        let walls: Vec<u16> = (0..4)
            .map(|i| {
                let hue = [c(0.7, 0.45, 0.35), c(0.35, 0.55, 0.7), c(0.5, 0.65, 0.4), c(0.7, 0.65, 0.45)][i];
                add(Material::Noise { a: hue * 0.35, b: hue, scale: 0.35 + 0.1 * i as f64, seed: seed + 1 + i as u64 })
            })
            .collect();
        let ceiling = add(Material::Noise { a: c(0.6, 0.6, 0.6), b: c(0.85, 0.85, 0.8), scale: 0.8, seed: seed + 9 });
        let prop_mats: Vec<u16> = (0..3)
            .map(|i| {
                add(Material::Checker {
                    a: c(0.8, 0.2 + 0.2 * i as f64, 0.2),
                    b: c(0.15, 0.2, 0.6 - 0.15 * i as f64),
                    scale: 0.15,
                    seed: seed + 20 + i,
                })
            })
            .collect();
        let skin = add(Material::Noise { a: c(0.55, 0.38, 0.3), b: c(0.8, 0.6, 0.5), scale: 0.05, seed: seed + 30 });
        let shirt = add(Material::Stripes { a: c(0.75, 0.1, 0.1), b: c(0.95, 0.85, 0.3), period: 0.12 });
        let trousers = add(Material::Checker { a: c(0.1, 0.15, 0.45), b: c(0.3, 0.4, 0.7), scale: 0.06, seed: seed + 31 });
        let spin_mat = add(Material::Checker { a: c(0.1, 0.6, 0.2), b: c(0.9, 0.9, 0.9), scale: 0.1, seed: seed + 32 });

        // Room: floor, four walls (normals inward), ceiling; material coordinates in metres.
        let (h, z) = (ROOM_HALF, ROOM_HEIGHT);
        let mut statics = Mesh::default();
        let p = |x: f64, y: f64, zz: f64| DVec3::new(x, y, zz);
        let uv4 = |a: DVec2, b: DVec2| [DVec2::new(a.x, a.y), DVec2::new(b.x, a.y), DVec2::new(b.x, b.y), DVec2::new(a.x, b.y)];
        statics.extend(quad(p(-h, -h, 0.0), p(h, -h, 0.0), p(h, h, 0.0), p(-h, h, 0.0), uv4(DVec2::new(-h, -h), DVec2::new(h, h)), floor));
        statics.extend(quad(p(-h, h, z), p(h, h, z), p(h, -h, z), p(-h, -h, z), uv4(DVec2::new(-h, h), DVec2::new(h, -h)), ceiling));
        let span = uv4(DVec2::new(0.0, 0.0), DVec2::new(2.0 * h, z));
        statics.extend(quad(p(-h, h, 0.0), p(h, h, 0.0), p(h, h, z), p(-h, h, z), span, walls[0]));
        statics.extend(quad(p(h, -h, 0.0), p(-h, -h, 0.0), p(-h, -h, z), p(h, -h, z), span, walls[1]));
        statics.extend(quad(p(h, h, 0.0), p(h, -h, 0.0), p(h, -h, z), p(h, h, z), span, walls[2]));
        statics.extend(quad(p(-h, -h, 0.0), p(-h, h, 0.0), p(-h, h, z), p(-h, -h, z), span, walls[3]));
        // Props: boxes and a pillar at random spots away from the camera ring (r in 3.6..4.1)
        // and inside it (r ~ 2), so views see static structure in front of the walls.
        for i in 0..5 {
            let a = rng.gen_range(0.0..std::f64::consts::TAU);
            let r = if i < 3 { rng.gen_range(3.6..4.0) } else { rng.gen_range(1.8..2.2) };
            let half = DVec3::new(rng.gen_range(0.15..0.35), rng.gen_range(0.15..0.35), rng.gen_range(0.2..0.5));
            let m = DMat4::from_translation(DVec3::new(r * a.cos(), r * a.sin(), half.z)) * DMat4::from_rotation_z(rng.gen_range(0.0..3.0));
            statics.extend(LocalShape::cuboid(half).place(m, m, prop_mats[i % 3], false));
        }
        let pillar_a = rng.gen_range(0.0..std::f64::consts::TAU);
        let m = DMat4::from_translation(DVec3::new(3.8 * pillar_a.cos(), 3.8 * pillar_a.sin(), 0.0));
        statics.extend(LocalShape::capsule(0.2, 2.6, 16, 2).place(m, m, prop_mats[1], false));

        let phase = rng.gen_range(0.0..std::f64::consts::TAU);
        let figure = with_figure.then(|| Figure {
            path: Box::new(CirclePath { centre: DVec3::ZERO, radius: 1.0, speed: 0.8, phase }),
            cadence: 1.8,
            materials: [skin, shirt, trousers],
        });
        let sa = phase + std::f64::consts::PI;
        let spinner = SpinningBox {
            centre: DVec3::new(0.9 * sa.cos(), 0.9 * sa.sin(), 0.9),
            half: DVec3::new(0.18, 0.12, 0.12),
            spin: 1.5,
            material: spin_mat,
        };
        let gltf = match gltf_path {
            Some(gp) => {
                let a = rng.gen_range(0.0..std::f64::consts::TAU);
                let from = DVec3::new(1.6 * a.cos(), 1.6 * a.sin(), 0.0);
                let path = Box::new(LinePath { a: from, b: -from, period: 6.0 });
                // Texture goes in as the next material.
                let mut actor = GltfActor::load(gp, None, 1.0, path, mats.len() as u16)?;
                let tex = actor.texture.take();
                mats.push(match tex {
                    Some(t) => Material::Image(std::sync::Arc::new(t)),
                    None => Material::Solid(c(0.8, 0.45, 0.2)),
                });
                Some(actor)
            }
            None => None,
        };
        Ok(World { materials: mats, statics, figure, spinner, gltf })
    }

    /// All triangles at time t, with positions at t + dt.
    pub fn mesh(&self, t: f64, dt: f64) -> Mesh {
        let mut m = self.statics.clone();
        if let Some(f) = &self.figure {
            m.extend(f.mesh(t, dt));
        }
        m.extend(self.spinner.mesh(t, dt));
        if let Some(g) = &self.gltf {
            m.extend(g.mesh(t, dt));
        }
        m
    }

    pub fn gltf_animation(&self) -> Option<&str> {
        self.gltf.as_ref().map(|g| g.animation_name.as_str())
    }
}

/// Training cameras on a ring 360/n degrees apart, test cameras half-way between them.
pub fn camera_ring(n_train: usize, n_test: usize, width: usize, height: usize, rng: &mut impl Rng) -> Vec<Camera> {
    let base = rng.gen_range(0.0..std::f64::consts::TAU);
    let mut cams = Vec::new();
    let target = DVec3::new(0.0, 0.0, 0.8);
    let mut put = |name: String, split, a: f64, r: f64, zz: f64| {
        let eye = DVec3::new(r * a.cos(), r * a.sin(), zz);
        cams.push(Camera::look_at(&name, split, width, height, 62.0, eye, target, DVec3::Z));
    };
    let step = std::f64::consts::TAU / n_train as f64;
    for i in 0..n_train {
        let jitter = rng.gen_range(-0.05..0.05);
        put(format!("cam{i:02}"), Split::Train, base + step * i as f64 + jitter, rng.gen_range(3.1..3.4), rng.gen_range(1.4..1.7));
    }
    for i in 0..n_test {
        // Spread test cameras over the gaps; with n_test == n_train each gap gets one at its middle.
        let a = base + step * (i as f64 * n_train as f64 / n_test.max(1) as f64 + 0.5);
        put(format!("test{i:02}"), Split::Test, a, rng.gen_range(3.0..3.3), rng.gen_range(1.3..1.8));
    }
    cams
}
