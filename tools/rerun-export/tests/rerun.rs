//! The recording opens with the rerun SDK's own reader (pip `rerun-sdk` 0.36.3, installed by
//! .ci/run) and holds the logged entities, for an alignment output made of a tiny synth scene's
//! ground-truth depth.

use std::process::Command;

const READER: &str = r#"
import sys
from rerun.experimental import RrdReader
store = RrdReader(sys.argv[1]).stream().collect()
print("\n".join(sorted({c.entity_path for c in store.schema() if hasattr(c, "entity_path")})))
"#;

#[test]
fn the_recording_opens_with_the_rerun_sdk_and_holds_the_entities() {
    if Command::new("python3").args(["-c", "import rerun"]).status().map(|s| !s.success()).unwrap_or(true) {
        assert!(std::env::var("UNIFUSION_SKIP_RERUN").is_ok(), "python3 with rerun-sdk not found (pip install rerun-sdk==0.36.3)");
        return;
    }
    let d = tempfile::tempdir().unwrap();
    let sd = d.path().join("scene");
    let mut cfg = uf_synth::SynthConfig::preset("tiny").unwrap();
    cfg.frames = 2;
    uf_synth::generate(&cfg, &sd, &|| {}).unwrap();
    let scene = uf_io::Scene::open(&sd).unwrap();
    // An alignment output: GT depth as the result, 10 % farther as the init, confidence 1.
    let al = d.path().join("align");
    for c in scene.train_indices() {
        let name = &scene.cameras[c].name;
        for f in 0..scene.frames() {
            let g = scene.gt_depth(c, f).unwrap().unwrap();
            let file = format!("{f:05}.npy");
            uf_io::arrays::write_f32_2d(&al.join("depth").join(name).join(&file), &g).unwrap();
            uf_io::arrays::write_f32_2d(&al.join("init").join(name).join(&file), &g.mapv(|v| v * 1.1)).unwrap();
            uf_io::arrays::write_f32_2d(&al.join("confidence").join(name).join(&file), &g.mapv(|_| 1.0)).unwrap();
        }
    }
    let curve = serde_json::json!({"loss_curve": [{"iter": 0, "total": 1.0, "parts": {"fit": 0.5}}, {"iter": 10, "total": 0.5, "parts": {"fit": 0.2}}]});
    std::fs::write(al.join("metrics.json"), curve.to_string()).unwrap();
    let rrd = d.path().join("align.rrd");
    unifusion_rerun::write(&scene, &al, &rrd).unwrap();
    let o = Command::new("python3").args(["-c", READER]).arg(&rrd).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let listed = String::from_utf8_lossy(&o.stdout);
    eprintln!("{listed}");
    for c in scene.train_indices() {
        let n = &scene.cameras[c].name;
        for e in [
            format!("/world/cameras/{n}"),
            format!("/world/cameras/{n}/image"),
            format!("/world/cameras/{n}/image/rgb"),
            format!("/world/cameras/{n}/image/depth_init"),
            format!("/world/cameras/{n}/image/depth_aligned"),
            format!("/world/confidence/{n}"),
            format!("/world/points/{n}"),
        ] {
            assert!(listed.lines().any(|l| l.trim() == e), "{e} missing from the recording:\n{listed}");
        }
    }
    assert!(
        listed.lines().any(|l| l.trim() == "/loss/total") && listed.lines().any(|l| l.trim() == "/loss/fit"),
        "no loss curve:\n{listed}"
    );
}
