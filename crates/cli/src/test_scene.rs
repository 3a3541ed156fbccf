//! Test support: a scene folder whose scene.json alone is written (the camera count is all
//! that the preset and schedule rules read).

use std::path::{Path, PathBuf};

/// `dir/scene` with a scene.json of `n` training cameras (8 x 8, identity poses) and no files.
pub fn with_train_cameras(dir: &Path, n: usize) -> PathBuf {
    let scene = dir.join("scene");
    let cam = |i: usize| uf_io::scene::CameraJson {
        name: format!("c{i}"),
        split: uf_geom::Split::Train,
        width: 8,
        height: 8,
        fx: 8.0,
        fy: 8.0,
        cx: 4.0,
        cy: 4.0,
        camera_to_world: [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]],
    };
    let cameras = (0..n).map(cam).collect();
    let json = uf_io::SceneJson { version: 1, frames: 1, fps: 30.0, mono_kind: uf_io::MonoKind::Depth, cameras, extra: Default::default() };
    std::fs::create_dir_all(&scene).unwrap();
    uf_io::scene::write_scene_json(&scene, &json).unwrap();
    assert_eq!(uf_io::Scene::train_cameras(&scene).unwrap(), n);
    scene
}
