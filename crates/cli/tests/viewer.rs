//! `unifusion view` in headless Chromium (issue 21): the page loads a model written by `train`,
//! renders a training camera's view, and its screenshot matches `unifusion render` of the same
//! camera and frame; the timeline (the `frame` parameter) changes the rendered frame. Chromium
//! (Debian's package, installed by .ci/run) draws WebGL2 on SwiftShader, on the CPU.

mod common;

use common::{psnr, rgb, run_ok, trained_tiny};
use std::io::BufRead;
use std::path::Path;
use std::process::{Command, Stdio};

fn chromium() -> Option<String> {
    let name = std::env::var("UNIFUSION_CHROMIUM").unwrap_or_else(|_| "chromium".into());
    if Command::new(&name).arg("--version").output().map(|o| o.status.success()).unwrap_or(false) {
        return Some(name);
    }
    assert!(std::env::var("UNIFUSION_SKIP_CHROMIUM").is_ok(), "{name} not found (apt install chromium, or set UNIFUSION_SKIP_CHROMIUM=1)");
    None
}

/// Kills the viewer server when the test ends, however it ends.
struct Server(std::process::Child);
impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn screenshot(chrome: &str, url: &str, w: usize, h: usize, out: &Path) {
    let o = Command::new(chrome)
        .args([
            "--headless",
            "--no-sandbox",
            "--use-gl=angle",
            "--use-angle=swiftshader",
            "--enable-unsafe-swiftshader",
            "--hide-scrollbars",
        ])
        .args(["--virtual-time-budget=60000", &format!("--window-size={w},{h}")])
        .arg(format!("--screenshot={}", out.display()))
        .arg(url)
        .output()
        .unwrap();
    assert!(out.is_file(), "no screenshot: {}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn viewer_screenshots_match_the_cpu_renderer_and_follow_the_timeline() {
    let Some(chrome) = chromium() else { return };
    let d = tempfile::tempdir().unwrap();
    let (scene, model) = trained_tiny(d.path(), 3, 300);
    let (s, m) = (scene.to_str().unwrap(), model.to_str().unwrap());
    let sc = uf_io::Scene::open(&scene).unwrap();
    let cam = sc.cameras[sc.train_indices()[1]].clone();
    let renders = d.path().join("renders");
    run_ok(&["render", "--model", m, "--scene", s, "--split", "train", "--frames", "0,2", "--out", renders.to_str().unwrap()]);

    let mut child = common::bin().args(["view", "--model", m, "--scene", s, "--port", "0"]).stdout(Stdio::piped()).spawn().unwrap();
    let mut line = String::new();
    std::io::BufReader::new(child.stdout.take().unwrap()).read_line(&mut line).unwrap();
    let _server = Server(child);
    let url = line.split_whitespace().find(|w| w.starts_with("http://")).unwrap_or_else(|| panic!("no URL in {line:?}")).to_string();
    let mut shots = Vec::new();
    for f in [0, 2] {
        let p = d.path().join(format!("view{f}.png"));
        screenshot(&chrome, &format!("{url}?camera={}&frame={f}&hud=0", cam.name), cam.width, cam.height, &p);
        shots.push(rgb(&p));
    }
    let cpu: Vec<Vec<f64>> = [0, 2].iter().map(|f| rgb(&renders.join(&cam.name).join(format!("{f:05}.png")))).collect();
    let same = [psnr(&shots[0], &cpu[0]), psnr(&shots[1], &cpu[1])];
    let crossed = [psnr(&shots[0], &cpu[1]), psnr(&shots[1], &cpu[0])];
    eprintln!(
        "viewer vs render --model: frame 0 {:.1} dB, frame 2 {:.1} dB; across frames {:.1} / {:.1} dB",
        same[0], same[1], crossed[0], crossed[1]
    );
    for k in 0..2 {
        assert!(same[k] >= 30.0, "viewer screenshot {k}: {:.1} dB against the CPU render", same[k]);
        // The timeline moved the scene: each screenshot matches its own frame better.
        assert!(same[k] > crossed[k] + 1.0, "frame {k}: {:.1} dB own vs {:.1} dB other frame", same[k], crossed[k]);
    }
    // Depth and normal modes draw something other than the colour view.
    let p = d.path().join("depth.png");
    screenshot(&chrome, &format!("{url}?camera={}&frame=0&hud=0&mode=1", cam.name), cam.width, cam.height, &p);
    assert!(psnr(&rgb(&p), &shots[0]) < 20.0, "depth mode looks like the colour view");
}
