//! Stage 2's image losses on the device: (1 - lambda) L1 + lambda D-SSIM
//! (`loss::photometric_into`: 11-tap Gaussian, sigma 1.5, reflect padding, its adjoint for
//! the gradient), the confidence-weighted depth L1 (`loss::depth_l1_into`), 2DGS's depth
//! distortion and the normal terms (`normals::normal_terms_into`: 2DGS consistency and the
//! two aligned-depth normal priors), each writing its part of the maps' gradient and adding
//! its value into a loss slot.

use uf_gpu::{bits, groups, word, workgroup_sum, Gpu, Kernel};
use uf_splat::fast::gpu::resident::MAP_WORDS;

struct Kernels {
    ssim_prep: Kernel,
    filter: Kernel,
    ssim_terms: Kernel,
    photo_grad: Kernel,
    normal_terms: Kernel,
    normal_back: Kernel,
    depth_count: Kernel,
    depth_l1: Kernel,
    distortion: Kernel,
}

impl Kernels {
    fn new(gpu: &Gpu) -> Result<Kernels, String> {
        Ok(Kernels {
            ssim_prep: gpu.kernel("ssim inputs", include_str!("ssim_prep.wgsl"), "main")?,
            filter: gpu.kernel("gaussian filter", include_str!("filter.wgsl"), "main")?,
            ssim_terms: gpu.kernel("ssim terms", &format!("{}\n{}", workgroup_sum("slots", 3), include_str!("ssim_terms.wgsl")), "main")?,
            photo_grad: gpu.kernel(
                "photometric gradient",
                &format!("{}\n{}", workgroup_sum("slots", 5), include_str!("photo_grad.wgsl")),
                "main",
            )?,
            normal_terms: gpu.kernel(
                "normal consistency",
                &format!("{}\n{}", workgroup_sum("slots", 5), include_str!("normal_terms.wgsl")),
                "main",
            )?,
            normal_back: gpu.kernel("normal consistency backward", include_str!("normal_back.wgsl"), "main")?,
            depth_count: gpu.kernel("depth pixels", include_str!("depth_count.wgsl"), "main")?,
            depth_l1: gpu.kernel("depth l1", &format!("{}\n{}", workgroup_sum("slots", 6), include_str!("depth_l1.wgsl")), "main")?,
            distortion: gpu.kernel(
                "depth distortion",
                &format!("{}\n{}", workgroup_sum("slots", 3), include_str!("distortion.wgsl")),
                "main",
            )?,
        })
    }
}

/// A target's prior normals as `normal_terms.wgsl` reads them: 4 words per pixel (the
/// normal, 1 where it has one, else zeros).
pub(crate) fn prior_words(normals: &[Option<uf_geom::DVec3>]) -> Vec<f32> {
    normals.iter().flat_map(|n| n.map_or([0.0; 4], |v| [v.x as f32, v.y as f32, v.z as f32, 1.0])).collect()
}

/// The loss kernels and the filter's taps.
pub(crate) struct Losses {
    k: Kernels,
    taps: [u32; 11],
}

impl Losses {
    pub fn new(gpu: &Gpu) -> Result<Losses, String> {
        Ok(Losses { k: Kernels::new(gpu)?, taps: uf_metrics::image::gaussian_kernel().map(bits) })
    }

    /// (1 - lambda) L1 + lambda D-SSIM of a render's colour (`maps`, the resident render's
    /// layout) against `target` (rgb): the maps' gradient (the colour part; the rest zero),
    /// the sums into loss slot `slot` of `slots`.
    pub fn photometric(
        &self,
        g: &Gpu,
        (w, h): (usize, usize),
        maps: &wgpu::Buffer,
        target: &wgpu::Buffer,
        lambda: f64,
        (slots, slot): (&wgpu::Buffer, u32),
    ) -> Result<wgpu::Buffer, String> {
        let np = w * h;
        let p = g.upload("photometric params", &[word(w)?, word(h)?, slot, bits(lambda)])?;
        let raw = g.zeros("ssim inputs", 15 * np)?;
        g.dispatch(&self.k.ssim_prep, &[&p, maps, target, &raw], groups(np)?);
        let filtered = self.filter(g, &raw, w, h, 15, false)?;
        let terms = g.zeros("ssim terms", 9 * np)?;
        g.dispatch(&self.k.ssim_terms, &[&p, &filtered, &terms, slots], groups(np)?);
        let adj = self.filter(g, &terms, w, h, 9, true)?;
        let dmaps = g.zeros("map grads", MAP_WORDS * np)?;
        g.dispatch(&self.k.photo_grad, &[&p, maps, target, &adj, &dmaps, slots], groups(np)?);
        Ok(dmaps)
    }

    /// The normal terms (`normals::normal_terms_into`) of a render on a camera with pixel
    /// rays `rays` (camera space, z = 1, vec3 per pixel) and camera-to-world rotation `rot`,
    /// with weights `wt`; `prior`: the target's prior normals (4 words per pixel: the normal,
    /// 1 where it has one) and their confidence. Gradient added into `dmaps`, value into loss
    /// slot `slot`.
    #[allow(clippy::too_many_arguments)]
    pub fn normal_terms(
        &self,
        g: &Gpu,
        (w, h): (usize, usize),
        maps: &wgpu::Buffer,
        dmaps: &wgpu::Buffer,
        rays: &wgpu::Buffer,
        rot: uf_geom::DMat3,
        wt: crate::normals::NormalWeights,
        prior: Option<(&wgpu::Buffer, &wgpu::Buffer)>,
        (slots, slot): (&wgpu::Buffer, u32),
    ) -> Result<(), String> {
        let np = w * h;
        let cols = [rot.x_axis, rot.y_axis, rot.z_axis];
        // Row-major R: row r holds (x_axis[r], y_axis[r], z_axis[r]).
        let mut words = vec![word(w)?, word(h)?, slot, bits(wt.consistency)];
        words.extend((0..3).flat_map(|r| cols.iter().map(move |c| bits(c[r]))));
        let (wr, wd) = if prior.is_some() { (wt.rendered_prior, wt.depth_prior) } else { (0.0, 0.0) };
        words.extend([bits(wr), bits(wd)]);
        let p = g.upload("normal params", &words)?;
        let tangents = g.zeros("normal tangents", 6 * np)?;
        // Without a prior the kernel reads neither binding (its weights are 0): one word each.
        let none;
        let (pn, pc) = match prior {
            Some(p) => p,
            None => {
                none = g.zeros("no prior", 1)?;
                (&none, &none)
            }
        };
        g.dispatch(&self.k.normal_terms, &[&p, maps, rays, dmaps, &tangents, slots, pn, pc], groups(np)?);
        g.dispatch(&self.k.normal_back, &[&p, maps, rays, &tangents, dmaps], groups(np)?);
        Ok(())
    }

    /// The confidence-weighted depth L1 with weight `weight` (already over the scene extent)
    /// of a render against `depth` (z per pixel, 0 = none) with confidence `conf`: gradient
    /// added into `dmaps`, value into word 3 of loss slot `slot`.
    #[allow(clippy::too_many_arguments)]
    pub fn depth_l1(
        &self,
        g: &Gpu,
        (w, h): (usize, usize),
        maps: &wgpu::Buffer,
        dmaps: &wgpu::Buffer,
        (depth, conf): (&wgpu::Buffer, &wgpu::Buffer),
        weight: f64,
        (slots, slot): (&wgpu::Buffer, u32),
    ) -> Result<(), String> {
        let np = w * h;
        let p = g.upload("depth params", &[word(w)?, word(h)?, slot, bits(weight)])?;
        let count = g.zeros("depth pixels", 1)?;
        g.dispatch(&self.k.depth_count, &[&p, maps, depth, &count], groups(np)?);
        g.dispatch(&self.k.depth_l1, &[&p, maps, depth, conf, &count, dmaps, slots], groups(np)?);
        Ok(())
    }

    /// 2DGS's depth distortion with weight `weight`: its gradient written into `dmaps`, its
    /// value added into word 3 of loss slot `slot`.
    pub fn distortion(
        &self,
        g: &Gpu,
        (w, h): (usize, usize),
        maps: &wgpu::Buffer,
        dmaps: &wgpu::Buffer,
        weight: f64,
        (slots, slot): (&wgpu::Buffer, u32),
    ) -> Result<(), String> {
        let p = g.upload("distortion params", &[word(w)?, word(h)?, slot, bits(weight)])?;
        g.dispatch(&self.k.distortion, &[&p, maps, dmaps, slots], groups(w * h)?);
        Ok(())
    }

    /// The separable Gaussian filter (or its adjoint) over `k` stacked maps.
    fn filter(&self, g: &Gpu, src: &wgpu::Buffer, w: usize, h: usize, k: usize, adjoint: bool) -> Result<wgpu::Buffer, String> {
        let mid = g.zeros("filter pass", k * w * h)?;
        let out = g.zeros("filtered", k * w * h)?;
        // Forward: along x, then y; adjoint: y's adjoint, then x's.
        let axes = if adjoint { [1u32, 0] } else { [0, 1] };
        for (axis, (from, to)) in axes.into_iter().zip([(src, &mid), (&mid, &out)]) {
            let words: Vec<u32> = [word(w)?, word(h)?, word(k)?, axis, adjoint as u32].into_iter().chain(self.taps).collect();
            let p = g.upload("filter params", &words)?;
            g.dispatch(&self.k.filter, &[&p, from, to], groups(k * w * h)?);
        }
        Ok(out)
    }
}
