//! `unifusion view`: the interactive 4D viewer (issue 21). A small HTTP server on 127.0.0.1
//! (`tiny_http`) serves one self-contained WebGL2 page (`viewer.html`, compiled into the
//! binary: it works offline), the scene's cameras (`info.json`) and, per request, one frame's
//! splats as the model renders them there (deformed, lifespan-faded: `Model::at`).

use anyhow::{Context, Result};
use std::io::Write;
use std::path::PathBuf;
use uf_recon::model_io::Model;

const PAGE: &str = include_str!("viewer.html");
/// f32 values per splat in a frame: mean 3, scaled tangent axes tu 3 and tv 3, opacity
/// (activated) 1, SH coefficients 16 x 3 (coefficient-major, as the PLY's f_dc / f_rest).
pub const FLOATS: usize = 58;

#[derive(clap::Args)]
pub struct Args {
    /// A trained model directory.
    #[arg(long)]
    model: PathBuf,
    /// The scene it was trained on: its cameras become the views to snap to.
    #[arg(long)]
    scene: Option<PathBuf>,
    /// Port on 127.0.0.1 (0 picks a free one; the URL is printed).
    #[arg(long, default_value_t = 8765)]
    port: u16,
}

/// One frame's splats in the layout the page reads (`FLOATS` per splat, little-endian f32).
pub fn frame_bytes(model: &Model, frame: usize) -> Vec<u8> {
    let g = model.at(frame);
    let mut out = Vec::with_capacity(g.len() * FLOATS * 4);
    for i in 0..g.len() {
        let (q, _) = uf_splat::project::normalize_quat(g.quat[i]);
        let r = uf_splat::project::rotation(q);
        let s = [g.log_scale[i][0].clamp(-30.0, 30.0).exp(), g.log_scale[i][1].clamp(-30.0, 30.0).exp()];
        let alpha = 1.0 / (1.0 + (-g.opacity[i].clamp(-60.0, 60.0)).exp());
        let mut v = Vec::with_capacity(FLOATS);
        v.extend_from_slice(&g.mean[i]);
        v.extend((0..3).map(|k| r[k][0] * s[0]));
        v.extend((0..3).map(|k| r[k][1] * s[1]));
        v.push(alpha);
        v.extend(g.sh[i].iter().flatten());
        out.extend(v.iter().flat_map(|&x| (x as f32).to_le_bytes()));
    }
    out
}

/// info.json: frames, SH degree, background, the scene's cameras, the splats' centroid.
fn info(model: &Model, scene: Option<&uf_io::Scene>) -> serde_json::Value {
    let g = &model.gauss;
    let n = g.len().max(1) as f64;
    let c = g.mean.iter().fold([0.0; 3], |a, m| [a[0] + m[0] / n, a[1] + m[1] / n, a[2] + m[2] / n]);
    let cams: Vec<uf_io::scene::CameraJson> =
        scene.map_or(Vec::new(), |s| s.cameras.iter().map(uf_io::scene::CameraJson::from_camera).collect());
    // Without a scene: a view from 3 extents away along -z, looking at the centroid.
    let default_view = serde_json::json!({"fx": 500.0, "fy": 500.0, "cx": 320.0, "cy": 240.0, "w": 640, "h": 480,
        "R": [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], "t": [-c[0], -c[1], -c[2] + 3.0]});
    serde_json::json!({
        "frames": model.frames,
        "sh_degree": g.sh_degree,
        "background": model.background,
        "splats": g.len(),
        "fps": scene.map_or(10.0, |s| s.json.fps),
        "cameras": cams,
        "centre": c,
        "default_view": default_view,
    })
}

pub fn run(a: Args) -> Result<()> {
    let model = Model::load(&a.model)?;
    let scene = a.scene.as_ref().map(|p| uf_io::Scene::open(p)).transpose()?;
    let info = serde_json::to_vec(&info(&model, scene.as_ref()))?;
    let server =
        tiny_http::Server::http(("127.0.0.1", a.port)).map_err(|e| anyhow::anyhow!("cannot listen on 127.0.0.1:{}: {e}", a.port))?;
    let addr = server.server_addr().to_ip().context("the server has no IP address")?;
    println!("viewer: http://{addr}/ ({} splats, {} frames; Ctrl-C stops it)", model.gauss.len(), model.frames);
    std::io::stdout().flush()?;
    let header = |v: &str| tiny_http::Header::from_bytes(&b"Content-Type"[..], v.as_bytes()).expect("a valid header");
    for req in server.incoming_requests() {
        let url = req.url().split('?').next().unwrap_or("").to_string();
        let resp = if url == "/" || url == "/index.html" {
            tiny_http::Response::from_data(PAGE.as_bytes().to_vec()).with_header(header("text/html; charset=utf-8"))
        } else if url == "/info.json" {
            tiny_http::Response::from_data(info.clone()).with_header(header("application/json"))
        } else if let Some(f) = url.strip_prefix("/frame/").and_then(|f| f.parse::<usize>().ok()).filter(|&f| f < model.frames) {
            tiny_http::Response::from_data(frame_bytes(&model, f)).with_header(header("application/octet-stream"))
        } else {
            tiny_http::Response::from_data(b"not found".to_vec()).with_status_code(404)
        };
        let _ = req.respond(resp);
    }
    Ok(())
}
