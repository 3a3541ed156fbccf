//! A Stage 1 output as a rerun recording (issue 21; `unifusion align --rerun <file.rrd>` runs
//! this package's binary when the run ends). Per time step (timeline `frame`):
//! the training cameras (pose + pinhole, OpenCV axes = rerun's RDF), each view's image, depth
//! before (affine init) and after alignment, confidence, and the aligned point cloud coloured
//! by view; on the timeline `iteration`, the loss curve and its parts. Open the file with the
//! rerun viewer (`rerun file.rrd`).

use anyhow::{Context, Result};
use std::path::Path;

/// A distinct colour per view for the point clouds.
const VIEW_COLOURS: [[u8; 3]; 8] =
    [[230, 25, 75], [60, 180, 75], [0, 130, 200], [245, 130, 48], [145, 30, 180], [70, 240, 240], [240, 50, 230], [210, 245, 60]];

fn depth_image(d: &ndarray::Array2<f32>) -> rerun::DepthImage {
    let (h, w) = d.dim();
    let bytes: Vec<u8> = d.iter().flat_map(|v| v.to_le_bytes()).collect();
    rerun::DepthImage::from_data_type_and_bytes(bytes, [w as u32, h as u32], rerun::datatypes::ChannelDatatype::F32).with_meter(1.0)
}

/// Writes the recording of the alignment output `out` of `scene` to `rrd`.
pub fn write(scene: &uf_io::Scene, out: &Path, rrd: &Path) -> Result<()> {
    let al = uf_io::layout::AlignDir::new(out);
    let rec =
        rerun::RecordingStreamBuilder::new("unifusion_align").save(rrd).with_context(|| format!("{}: cannot write", rrd.display()))?;
    let train = scene.train_indices();
    for (k, &c) in train.iter().enumerate() {
        let cam = &scene.cameras[c];
        let r = cam.rotation();
        let cols = [r.x_axis, r.y_axis, r.z_axis].map(|v| [v.x as f32, v.y as f32, v.z as f32]);
        let t = cam.center();
        let path = format!("world/cameras/{}", cam.name);
        rec.log_static(path.as_str(), &rerun::Transform3D::from_translation_mat3x3([t.x as f32, t.y as f32, t.z as f32], cols))?;
        let pin = rerun::Pinhole::from_focal_length_and_resolution([cam.fx as f32, cam.fy as f32], [cam.width as f32, cam.height as f32])
            .with_principal_point([cam.cx as f32, cam.cy as f32]);
        rec.log_static(format!("{path}/image"), &pin)?;
        for f in 0..scene.frames() {
            rec.set_time_sequence("frame", f as i64);
            let img = scene.image(c, f)?;
            let rgb: Vec<u8> = img.data.iter().map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8).collect();
            rec.log(format!("{path}/image/rgb"), &rerun::Image::from_rgb24(rgb, [cam.width as u32, cam.height as u32]))?;
            let read = |p: std::path::PathBuf| uf_io::arrays::read_f32_2d(&p, Some((cam.height, cam.width)));
            let (init, aligned, conf) = (read(al.init(&cam.name, f))?, read(al.depth(&cam.name, f))?, read(al.confidence(&cam.name, f))?);
            rec.log(format!("{path}/image/depth_init"), &depth_image(&init))?;
            rec.log(format!("{path}/image/depth_aligned"), &depth_image(&aligned))?;
            rec.log(format!("world/confidence/{}", cam.name), &depth_image(&conf))?;
            let pts: Vec<[f32; 3]> = aligned
                .indexed_iter()
                .filter(|(_, z)| **z > 0.0)
                .map(|((y, x), &z)| cam.unproject_pixel(x, y, z as f64).to_array().map(|v| v as f32))
                .collect();
            rec.log(format!("world/points/{}", cam.name), &rerun::Points3D::new(pts).with_colors([VIEW_COLOURS[k % 8]]))?;
        }
    }
    // The loss curve from metrics.json.
    let m: serde_json::Value = serde_json::from_str(&uf_io::limits::read_text(&al.metrics())?)?;
    for row in m["loss_curve"].as_array().into_iter().flatten() {
        let Some(it) = row["iter"].as_i64() else { continue };
        rec.set_time_sequence("iteration", it);
        if let Some(v) = row["total"].as_f64() {
            rec.log("loss/total", &rerun::Scalars::single(v))?;
        }
        for (k, v) in row["parts"].as_object().into_iter().flatten() {
            if let Some(v) = v.as_f64() {
                rec.log(format!("loss/{k}"), &rerun::Scalars::single(v))?;
            }
        }
    }
    rec.flush_blocking().context("flushing the rerun recording")?;
    Ok(())
}
