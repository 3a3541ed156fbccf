//! The run report: a self-contained HTML page (images embedded as base64 PNG, plots as inline
//! SVG drawn with plotters) from a run directory (`uf_io::layout::RunDir`: scene/, align/ and
//! the Stage 2 variants' model directories, any of which may be missing). Metrics are read back
//! with the types that wrote them.

use anyhow::{bail, Context, Result};
use base64::Engine;
use plotters::coord::ranged1d::{Ranged, ValueFormatter};
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use std::fmt::Write as _;
use std::path::Path;
use uf_align::outputs::AlignMetrics;
use uf_io::layout::{AlignDir, RunDir, VARIANTS};
use uf_recon::eval::TrainMetrics;

/// A 5-stop viridis-like ramp.
fn colormap(t: f64) -> [u8; 3] {
    const S: [[f64; 3]; 5] = [[68.0, 1.0, 84.0], [59.0, 82.0, 139.0], [33.0, 145.0, 140.0], [94.0, 201.0, 98.0], [253.0, 231.0, 37.0]];
    let t = t.clamp(0.0, 1.0) * 4.0;
    let i = (t.floor() as usize).min(3);
    let f = t - i as f64;
    [0, 1, 2].map(|k| (S[i][k] * (1.0 - f) + S[i + 1][k] * f) as u8)
}

/// An RGB image as a PNG data URI.
fn png_uri(w: usize, h: usize, rgb: Vec<u8>) -> String {
    let img = image::RgbImage::from_raw(w as u32, h as u32, rgb).expect("size");
    let mut bytes = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut bytes), image::ImageFormat::Png).expect("png");
    format!("data:image/png;base64,{}", base64::engine::general_purpose::STANDARD.encode(bytes))
}

/// An <img> of an RGB image shown at `scale` times its size.
fn png_img(w: usize, h: usize, rgb: Vec<u8>, scale: usize) -> String {
    format!("<img src=\"{}\" width=\"{}\">", png_uri(w, h, rgb), w * scale)
}

fn png_b64(w: usize, h: usize, rgb: Vec<u8>) -> String {
    png_img(w, h, rgb, 2)
}

/// A map colour-mapped with a shared [lo, hi] range (values <= 0 drawn black).
fn map_rgb(v: &[f32], lo: f64, hi: f64) -> Vec<u8> {
    v.iter().flat_map(|&x| if x > 0.0 && x.is_finite() { colormap((x as f64 - lo) / (hi - lo).max(1e-9)) } else { [0, 0, 0] }).collect()
}

fn map_img(v: &[f32], w: usize, h: usize, lo: f64, hi: f64) -> String {
    png_b64(w, h, map_rgb(v, lo, hi))
}

/// Before / after depth of every training view over time: per view one image of the initial
/// depth beside the aligned depth (same colour range), and a slider that steps the frame.
fn depth_timeline(al: &AlignDir, s: &uf_io::Scene) -> String {
    let mut h = String::new();
    let frames = s.frames();
    let mut any = false;
    h.push_str("<h3>Depth over time (initial depth | aligned)</h3><p>frame <input id=\"dt\" type=\"range\" min=\"0\" value=\"0\" ");
    let _ = write!(h, "max=\"{}\"> <span id=\"dtl\">0</span></p><div>", frames.saturating_sub(1));
    let mut lists = Vec::new();
    for (k, &c) in s.train_indices().iter().enumerate() {
        let name = &s.cameras[c].name;
        let mut uris = Vec::new();
        for f in 0..frames {
            let (Some((a, w, hh)), Some((b, _, _))) = (npy(&al.init(name, f)), npy(&al.depth(name, f))) else {
                break;
            };
            let (lo, hi) = positive_range(&b);
            let side: Vec<f32> =
                (0..hh).flat_map(|y| a[y * w..(y + 1) * w].iter().chain(&b[y * w..(y + 1) * w]).copied().collect::<Vec<_>>()).collect();
            uris.push(png_uri(2 * w, hh, map_rgb(&side, lo, hi)));
        }
        if uris.len() != frames {
            continue;
        }
        any = true;
        let _ = write!(h, "<figure><img id=\"dt{k}\" src=\"{}\"><figcaption>{name}</figcaption></figure>", uris[0]);
        lists.push((k, uris));
    }
    h.push_str("</div><script>const DT = {");
    for (k, uris) in &lists {
        let _ = write!(h, "{k}: {:?},", uris);
    }
    h.push_str("}; document.getElementById('dt').oninput = e => { const f = +e.target.value; document.getElementById('dtl').textContent = f; for (const k in DT) document.getElementById('dt' + k).src = DT[k][f]; };</script>");
    if any {
        h
    } else {
        String::new()
    }
}

fn npy(p: &Path) -> Option<(Vec<f32>, usize, usize)> {
    let a = uf_io::arrays::read_f32_2d(p, None).ok()?;
    let (h, w) = a.dim();
    Some((a.iter().copied().collect(), w, h))
}

fn rgb_img(p: &Path) -> Option<(Vec<f32>, usize, usize)> {
    let i = uf_io::RgbImage::read(p, None).ok()?;
    Some((i.data, i.width, i.height))
}

/// The Stage 1 loss curves the report draws, in legend order.
const STAGE1_LOSSES: [&str; 7] = ["total", "fit", "structure", "matching", "order", "consist", "ssi"];

/// A line chart of `series`, on a log y axis when every value is positive (losses spanning
/// decades), else on a linear one: a log axis would hide values <= 0 at its floor.
fn svg_curve(title: &str, series: &[(&str, Vec<(f64, f64)>)]) -> String {
    let mut s = String::new();
    {
        let root = SVGBackend::with_string(&mut s, (640, 300)).into_drawing_area();
        let _ = root.fill(&WHITE);
        let xmax = series.iter().flat_map(|(_, v)| v.iter().map(|p| p.0)).fold(1.0, f64::max);
        let ys: Vec<f64> = series.iter().flat_map(|(_, v)| v.iter().map(|p| p.1)).filter(|y| y.is_finite()).collect();
        let (ymin, ymax) = (ys.iter().copied().fold(f64::INFINITY, f64::min), ys.iter().copied().fold(f64::NEG_INFINITY, f64::max));
        if ys.is_empty() {
            return String::new();
        }
        let mut chart = ChartBuilder::on(&root);
        chart.caption(title, ("sans-serif", 16)).margin(8).x_label_area_size(30).y_label_area_size(55);
        if ymin > 0.0 {
            if let Ok(c) = chart.build_cartesian_2d(0f64..xmax, (ymin * 0.9..ymax * 1.1).log_scale()) {
                draw_lines(c, series, |y: &f64| format!("{y:.0e}"));
            }
        } else {
            let pad = 0.05 * (ymax - ymin).max(1e-12);
            if let Ok(c) = chart.build_cartesian_2d(0f64..xmax, ymin - pad..ymax + pad) {
                draw_lines(c, series, |y: &f64| format!("{y:.3}"));
            }
        }
        let _ = root.present();
    }
    s
}

/// `series` as lines with a legend on `chart`, y ticks written by `ylab`.
fn draw_lines<'a, 'b: 'a, Y>(
    mut chart: ChartContext<'a, SVGBackend<'b>, Cartesian2d<RangedCoordf64, Y>>,
    series: &[(&str, Vec<(f64, f64)>)],
    ylab: impl Fn(&f64) -> String,
) where
    Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    let _ = chart.configure_mesh().x_desc("iteration").x_label_formatter(&|x| format!("{x:.0}")).y_label_formatter(&ylab).draw();
    for (k, (name, v)) in series.iter().enumerate() {
        // A Stage 1 loss keeps its colour whichever chart it lands on.
        let c = Palette99::pick(STAGE1_LOSSES.iter().position(|n| n == name).unwrap_or(k)).to_rgba();
        if let Ok(a) = chart.draw_series(LineSeries::new(v.iter().copied().filter(|p| p.1.is_finite()), c.stroke_width(2))) {
            a.label(*name).legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], c));
        }
    }
    let _ = chart.configure_series_labels().border_style(BLACK).background_style(WHITE.mix(0.8)).draw();
}

/// A metric as the tables show it: 4 decimals below 1, else 2; `n/a` for NaN.
fn fmt(x: f64) -> String {
    if x.is_nan() {
        "n/a".into()
    } else if x.abs() < 1.0 {
        format!("{x:.4}")
    } else {
        format!("{x:.2}")
    }
}

fn fmt_opt(x: Option<f64>) -> String {
    fmt(x.unwrap_or(f64::NAN))
}

/// The colour range of a depth map: (its lowest positive value, its highest value).
fn positive_range(v: &[f32]) -> (f64, f64) {
    (v.iter().copied().filter(|&x| x > 0.0).fold(f32::INFINITY, f32::min) as f64, v.iter().copied().fold(0.0f32, f32::max) as f64)
}

/// Stage 1's tables: metrics against ground truth and without it, before and after.
fn stage1_tables(h: &mut String, m: &AlignMetrics) {
    let _ = write!(h, "<p>preset <b>{}</b>, {} iterations in {} s</p>", m.preset, m.iterations, fmt(m.seconds));
    if m.config.init_smooth > 0 {
        let k = m.config.init_smooth;
        let _ = write!(
            h,
            "<p>initial depth: the affine fit, then a smooth {k} x {k} scale field fitted to the reference (<code>init_smooth</code>)</p>"
        );
    }
    if m.init.is_some() {
        h.push_str("<table><tr><th>depth</th><th>AbsRel</th><th>&delta;&lt;1.25</th><th>AbsRel static</th><th>AbsRel dynamic</th><th>order violations</th><th>reprojection (px)</th><th>flow-warped</th><th>flicker</th></tr>");
        for (lab, r) in [("initial depth", &m.init), ("aligned", &m.aligned)] {
            let Some(r) = r else { continue };
            let _ = write!(
                h,
                "<tr><th>{lab}</th><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{:.2}%</td><td>{}</td><td>{}</td><td>{}</td></tr>",
                fmt(r.abs_rel),
                fmt(r.delta1),
                fmt(r.abs_rel_static),
                fmt(r.abs_rel_dynamic),
                100.0 * r.order_violation,
                fmt(r.reprojection_px),
                fmt(r.flow_warped),
                fmt(r.flicker)
            );
        }
        h.push_str("</table>");
    }
    h.push_str("<p>Without ground truth (from the depths, cameras and images alone):</p><table><tr><th>depth</th><th>cross-view disagreement</th><th>agree within 2 %</th><th>reprojection (px)</th><th>temporal (static pixels)</th><th>order violations</th></tr>");
    for (lab, r) in [("initial depth", &m.consistency_init), ("aligned", &m.consistency_aligned)] {
        let _ = write!(
            h,
            "<tr><th>{lab}</th><td>{}</td><td>{:.1}%</td><td>{}</td><td>{}</td><td>{:.2}%</td></tr>",
            fmt(r.cross_view_abs_rel),
            100.0 * r.cross_view_agree,
            fmt(r.reprojection_px),
            fmt(r.temporal_abs_rel),
            100.0 * r.order_violation,
        );
    }
    h.push_str("</table>");
    if !m.coverage.is_empty() {
        // Where nothing across views checks the depth (uf_metrics::coverage).
        h.push_str("<p>Confirmed by no other training camera (no second view sees the aligned depth within 5 %: outside its image, hidden, or disagreeing; where it is not seen at all, nothing across views checks the depth and it rests on the prior and the reference alone):</p><table><tr><th>camera</th><th>confirmed by no other camera</th><th>outside every other camera's image</th></tr>");
        for (cam, c) in &m.coverage {
            let _ =
                write!(h, "<tr><th>{}</th><td>{:.1}%</td><td>{:.1}%</td></tr>", cam, 100.0 * c.single_view_share, 100.0 * c.outside_share);
        }
        h.push_str("</table>");
    }
    let pick = |key: &str| -> Vec<(f64, f64)> {
        m.loss_curve
            .iter()
            .map(|r| {
                let p = &r.parts;
                let v = match key {
                    "fit" => p.fit,
                    "structure" => p.structure,
                    "matching" => p.matching,
                    "order" => p.order,
                    "consist" => p.consist,
                    "ssi" => p.ssi,
                    _ => r.total,
                };
                (r.iter as f64, v)
            })
            .collect()
    };
    let series: Vec<(&str, Vec<(f64, f64)>)> =
        STAGE1_LOSSES.iter().map(|k| (*k, pick(k))).filter(|(_, v)| v.iter().any(|p| p.1 != 0.0)).collect();
    // L_fit carries its confidences' -alpha log c (MAtCha's fitting loss, losses::fit) and
    // goes negative once they grow: such curves get a linear axis of their own.
    let (positive, signed): (Vec<_>, Vec<_>) = series.into_iter().partition(|(_, v)| v.iter().all(|p| p.1 > 0.0));
    h.push_str(&svg_curve("Stage 1 losses", &positive));
    if !signed.is_empty() {
        h.push_str(&svg_curve("Stage 1 losses that go negative (the confidence term of L_fit)", &signed));
    }
}

/// Depth maps of the first two training views at the middle frame: ground truth, prior,
/// initial depth, aligned and the error.
fn stage1_depth_maps(h: &mut String, al: &AlignDir, s: &uf_io::Scene) {
    let f = s.frames() / 2;
    h.push_str("<h3>Depth maps (GT / monocular prior / initial depth / aligned / |aligned - GT|)</h3>");
    for &c in s.train_indices().iter().take(2) {
        let name = &s.cameras[c].name;
        let gt = npy(&s.layout.gt_depth(name, f));
        let init = npy(&al.init(name, f));
        let aligned = npy(&al.depth(name, f));
        let mono = npy(&s.layout.mono(name, f));
        let Some((g, w, hh)) = gt.or(aligned.clone()) else { continue };
        let (lo, hi) = positive_range(&g);
        let _ = write!(h, "<div><b>{name}</b>, frame {f}<br>");
        let _ = write!(h, "<figure>{}<figcaption>ground truth</figcaption></figure>", map_img(&g, w, hh, lo, hi));
        if let Some((m, _, _)) = mono {
            let (a, b) = (m.iter().copied().fold(f32::INFINITY, f32::min) as f64, m.iter().copied().fold(0.0f32, f32::max) as f64);
            let inv: Vec<f32> = m.iter().map(|&v| (hi - (v as f64 - a) / (b - a).max(1e-9) * (hi - lo)) as f32).collect();
            let _ = write!(h, "<figure>{}<figcaption>prior (disparity, inverted)</figcaption></figure>", map_img(&inv, w, hh, lo, hi));
        }
        for (lab, d) in [("initial depth", &init), ("aligned", &aligned)] {
            if let Some((d, _, _)) = d {
                let _ = write!(h, "<figure>{}<figcaption>{lab}</figcaption></figure>", map_img(d, w, hh, lo, hi));
            }
        }
        if let Some((d, _, _)) = &aligned {
            let err: Vec<f32> = d.iter().zip(&g).map(|(&a, &b)| if b > 0.0 { ((a - b).abs() / b).max(1e-6) } else { 0.0 }).collect();
            let _ = write!(h, "<figure>{}<figcaption>AbsRel error (0..0.2)</figcaption></figure>", map_img(&err, w, hh, 0.0, 0.2));
        }
        h.push_str("</div>");
    }
}

/// Top view of the fused point cloud of frame `f`.
fn point_cloud_preview(h: &mut String, al: &AlignDir, f: usize) {
    let Ok(pc) = uf_io::ply::PointCloud::read(&al.points(f)) else { return };
    let (pw, ph) = (320usize, 320usize);
    let mut img = vec![255u8; pw * ph * 3];
    let (mut lo, mut hi) = ([f32::INFINITY; 2], [f32::NEG_INFINITY; 2]);
    for p in &pc.positions {
        for k in 0..2 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    let span = (hi[0] - lo[0]).max(hi[1] - lo[1]).max(1e-6);
    for (p, c) in pc.positions.iter().zip(&pc.colors) {
        let x = (((p[0] - lo[0]) / span) * (pw - 1) as f32) as usize;
        let y = (((hi[1] - p[1]) / span) * (ph - 1) as f32) as usize;
        let i = (y.min(ph - 1) * pw + x.min(pw - 1)) * 3;
        img[i..i + 3].copy_from_slice(c);
    }
    let _ = write!(h, "<h3>Fused point cloud, frame {f} (top view)</h3><figure>{}</figure>", png_img(pw, ph, img, 1));
}

/// Stage 1: tables, loss curves, depth maps, the depth timeline and the fused cloud.
fn stage1(h: &mut String, run: &RunDir, scene: Option<&uf_io::Scene>) {
    let al = run.align();
    if !al.metrics().is_file() {
        return;
    }
    h.push_str("<h2>Stage 1: depth alignment</h2>");
    match crate::align::read_metrics(&al.root) {
        Ok(m) => stage1_tables(h, &m),
        Err(e) => {
            let _ = write!(h, "<p>{e}</p>");
        }
    }
    if let Some(s) = scene {
        stage1_depth_maps(h, &al, s);
        h.push_str(&depth_timeline(&al, s));
        point_cloud_preview(h, &al, s.frames() / 2);
    }
}

/// Ground truth, each variant's render and its error at one held-out camera, middle frame.
fn stage2_renders(h: &mut String, run: &RunDir, variants: &[(&str, &str, TrainMetrics)], s: &uf_io::Scene) {
    let Some(&c) = s.split_indices(uf_geom::Split::Test).first() else { return };
    let name = &s.cameras[c].name;
    let f = s.frames() / 2;
    h.push_str("<h3>Held-out camera: ground truth, renders and mean absolute error</h3>");
    let _ = write!(h, "<div><b>{name}</b>, frame {f}<br>");
    if let Some((g, w, hh)) = &rgb_img(&s.layout.image(name, f)) {
        let bytes = |v: &[f32]| v.iter().map(|v| (v * 255.0) as u8).collect::<Vec<u8>>();
        let _ = write!(h, "<figure>{}<figcaption>ground truth</figcaption></figure>", png_b64(*w, *hh, bytes(g)));
        for (d, _, _) in variants {
            let Some((r, _, _)) = rgb_img(&run.model(d).renders_test().image(name, f)) else { continue };
            let _ = write!(h, "<figure>{}<figcaption>{d}</figcaption></figure>", png_b64(*w, *hh, bytes(&r)));
            let e: Vec<f32> = (0..w * hh).map(|i| (0..3).map(|k| (r[3 * i + k] - g[3 * i + k]).abs()).sum::<f32>() / 3.0 + 1e-6).collect();
            let _ = write!(h, "<figure>{}<figcaption>|error| {d} (0..0.25)</figcaption></figure>", map_img(&e, *w, *hh, 0.0, 0.25));
        }
    }
    h.push_str("</div>");
}

/// Stage 2: the variants side by side, how to view them, loss curves and renders.
fn stage2(h: &mut String, run: &RunDir, scene: Option<&uf_io::Scene>) {
    let variants: Vec<(&str, &str, TrainMetrics)> =
        VARIANTS.iter().filter_map(|&(d, lab)| crate::train::read_metrics(&run.model(d).root).ok().map(|m| (d, lab, m))).collect();
    if variants.is_empty() {
        return;
    }
    h.push_str("<h2>Stage 2: deformable 2DGS</h2><table><tr><th>variant</th><th>held-out cams PSNR</th><th>SSIM</th><th>LPIPS</th><th>depth AbsRel</th><th>dynamic PSNR</th><th>held-out frames PSNR</th><th>train views PSNR</th><th>splats</th><th>ms / iter</th></tr>");
    for (_, lab, m) in &variants {
        let v = &m.novel_view;
        let _ = write!(
            h,
            "<tr><th>{lab}</th><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            fmt(v.psnr),
            fmt(v.ssim),
            fmt_opt(v.lpips),
            fmt_opt(v.depth_abs_rel),
            fmt_opt(v.dynamic_psnr),
            fmt_opt(m.novel_time.as_ref().map(|t| t.psnr)),
            fmt(m.train_views.psnr),
            m.splats,
            fmt(m.ms_per_iter)
        );
    }
    h.push_str("</table>");
    h.push_str("<p>Look at a model in 4D (orbit, timeline, depth / normal modes) with the viewer: run one of these, then open <a href=\"http://127.0.0.1:8765/\">http://127.0.0.1:8765/</a>.</p><pre>");
    for (d, _, _) in &variants {
        let _ = writeln!(h, "unifusion view --model {} --scene {}", run.model(d).root.display(), run.scene().display());
    }
    h.push_str("</pre>");
    let curve = |d: &str| -> Vec<(f64, f64)> {
        uf_recon::model_io::ModelInfo::read(&run.model(d).root)
            .map(|m| m.loss_curve.iter().map(|&(i, l)| (i as f64, l)).collect())
            .unwrap_or_default()
    };
    let curves: Vec<(&str, Vec<(f64, f64)>)> = variants.iter().map(|(d, _, _)| (d.trim_start_matches("train_"), curve(d))).collect();
    h.push_str(&svg_curve("Stage 2 training loss", &curves));
    if let Some(s) = scene {
        stage2_renders(h, run, &variants, s);
    }
}

/// Writes the report of the run directory `run` to `out`.
pub fn write_report(run: &Path, out: &Path) -> Result<()> {
    let dir = RunDir::new(run);
    if !run.is_dir() {
        bail!("{}: run directory does not exist", run.display());
    }
    // A report needs something to show: Stage 1 metrics or a Stage 2 variant's.
    if !dir.has_results() {
        bail!("{}: holds no run results (align/metrics.json or train_*/metrics.json, as `unifusion demo --out` writes)", run.display());
    }
    let mut h = String::new();
    h.push_str("<!doctype html><html><head><meta charset=\"utf-8\"><title>UniFusion report</title><style>body{font-family:sans-serif;max-width:1100px;margin:auto;padding:1em}table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #ccc;padding:4px 10px;text-align:right}th{background:#eee}figure{display:inline-block;margin:4px;text-align:center}figcaption{font-size:12px}</style></head><body>");
    h.push_str("<h1>UniFusion run report</h1>");
    let _ = write!(h, "<p>Run directory: <code>{}</code></p>", run.display());
    let scene = uf_io::Scene::open(&dir.scene()).ok();
    stage1(&mut h, &dir, scene.as_ref());
    stage2(&mut h, &dir, scene.as_ref());
    h.push_str("<p style=\"color:#666;font-size:12px\">Generated by <code>unifusion report</code>. Synthetic scenes come from <code>unifusion synth</code>.</p></body></html>");
    uf_io::atomic::write_bytes(out, h.as_bytes()).with_context(|| format!("{}: cannot write report", out.display()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::svg_curve;

    /// The tick labels of an SVG chart (plotters writes each as one `<text>` element).
    fn labels(svg: &str) -> Vec<String> {
        svg.split("<text").skip(1).filter_map(|t| Some(t.split_once('>')?.1.split_once("</text>")?.0.trim().to_string())).collect()
    }

    #[test]
    fn positive_losses_get_round_log_ticks_and_signed_ones_a_linear_axis() {
        let decades = vec![(0.0, 1e-4), (1.0, 1e-2), (2.0, 1.0)];
        let l = labels(&svg_curve("t", &[("a", decades)]));
        assert!(l.iter().any(|s| s == "1e-2"), "{l:?}");
        assert!(!l.iter().any(|s| s.contains("9999")), "a power of ten written as its f64 rounding: {l:?}");
        // L_fit below zero: on a log axis it would sit at the floor; here its values are on the axis.
        let signed = vec![(0.0, 0.08), (1.0, -0.02), (2.0, -0.01)];
        let l = labels(&svg_curve("t", &[("fit", signed)]));
        let ticks: Vec<f64> = l.iter().filter_map(|s| s.parse().ok()).collect();
        assert!(ticks.iter().any(|&y| y < 0.0) && ticks.iter().any(|&y| y > 0.05), "{l:?}");
        assert!(svg_curve("t", &[("empty", vec![])]).is_empty());
    }
}
