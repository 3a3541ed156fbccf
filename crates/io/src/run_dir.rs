//! Output directories owned by one run. `run.json` says what wrote the directory (the kind of
//! run, the scene and its fingerprint), `.unifusion.lock` which process is writing it now. A
//! second run into a directory another live process is writing is refused; so is a directory
//! that holds another kind of output, the output of another scene, or files of no run at all
//! (unless forced). Temporaries left by killed runs (`atomic`'s `.<name>.<pid>.tmp`) are removed.

use crate::error::{ctx, Error, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

pub const MANIFEST: &str = "run.json";
pub const LOCK: &str = ".unifusion.lock";

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// "align", "train", "render" or "export".
    pub kind: String,
    pub scene: String,
    /// `Scene::fingerprint` of the scene the run reads.
    pub scene_fingerprint: u32,
    /// The unifusion version that wrote it.
    pub version: String,
}

/// A claimed output directory; the lock goes when this is dropped.
#[derive(Debug)]
pub struct RunDir {
    lock: PathBuf,
}

impl Drop for RunDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.lock);
    }
}

/// Whether process `pid` is alive (Linux /proc; elsewhere every recorded process counts as
/// alive, and the message says how to clear a stale lock).
pub fn alive(pid: u32) -> bool {
    if !Path::new("/proc/self").exists() {
        return true;
    }
    Path::new(&format!("/proc/{pid}")).exists()
}

/// The pid in a temporary name `.<name>.<pid>.tmp`.
fn temp_pid(name: &str) -> Option<u32> {
    let stem = name.strip_prefix('.')?.strip_suffix(".tmp")?;
    stem.rsplit_once('.')?.1.parse().ok()
}

/// Removes the temporaries of dead processes under `dir` (three levels: depth/<cam>/ and the like).
fn clean_temporaries(dir: &Path, depth: usize) {
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    for e in entries.flatten() {
        let Ok(ft) = e.file_type() else { continue };
        let name = e.file_name().to_string_lossy().into_owned();
        if ft.is_dir() && depth > 0 {
            clean_temporaries(&e.path(), depth - 1);
        } else if ft.is_file() && temp_pid(&name).is_some_and(|p| !alive(p)) {
            let _ = std::fs::remove_file(e.path());
        }
    }
}

/// The fingerprint of a run's source that is not a scene (a model's model.json, a camera
/// file): CRC-32 of its bytes, read with the usual size bound.
pub fn file_fingerprint(path: &Path) -> Result<u32> {
    Ok(crc32fast::hash(crate::limits::read_text(path)?.as_bytes()))
}

/// Takes the advisory lock of `dir` (`.unifusion.lock`, holding this pid): refused while
/// another live process holds it; a lock whose process is gone is taken over. For commands
/// that write into a directory they do not own as a run (`prepare` into its scene).
pub fn lock(dir: &Path) -> Result<RunDir> {
    let lock = dir.join(LOCK);
    let me = std::process::id();
    match std::fs::OpenOptions::new().write(true).create_new(true).open(&lock) {
        Ok(mut f) => ctx(std::io::Write::write_all(&mut f, me.to_string().as_bytes()), &lock)?,
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
            let held = crate::limits::read_text(&lock).ok().and_then(|t| t.trim().parse::<u32>().ok());
            if let Some(pid) = held.filter(|&p| p != me && alive(p)) {
                return Err(Error::new(
                    dir,
                    format!("another unifusion run (process {pid}) is writing into this directory (remove {LOCK} if that process is gone)"),
                ));
            }
            // A stale lock (its process is gone): take it over.
            ctx(std::fs::write(&lock, me.to_string()), &lock)?;
        }
        Err(e) => return Err(Error::new(&lock, format!("cannot create the lock: {e}"))),
    }
    Ok(RunDir { lock })
}

/// Claims `out` for a run of `kind` on the scene at `scene` (fingerprint `fingerprint`).
/// `force` accepts a directory of another run or of foreign files (ours may replace theirs).
pub fn claim(out: &Path, kind: &str, scene: &Path, fingerprint: u32, force: bool) -> Result<RunDir> {
    if out.exists() && !out.is_dir() {
        return Err(Error::new(out, "exists and is not a directory"));
    }
    ctx(std::fs::create_dir_all(out), out)?;
    let dir = lock(out)?;
    let mp = out.join(MANIFEST);
    let want = Manifest {
        kind: kind.to_string(),
        scene: scene.display().to_string(),
        scene_fingerprint: fingerprint,
        version: env!("CARGO_PKG_VERSION").to_string(),
    };
    if !force {
        if mp.exists() {
            let had: Option<Manifest> = crate::limits::read_text(&mp).ok().and_then(|t| serde_json::from_str(&t).ok());
            match had {
                Some(m) if m.kind != want.kind => {
                    return Err(Error::new(
                        out,
                        format!("holds a {} output, not a {kind} one; choose another --out or pass --force", m.kind),
                    ));
                }
                Some(m) if m.scene_fingerprint != fingerprint => {
                    return Err(Error::new(
                        out,
                        format!("holds the {kind} output of another scene ({}); choose another --out or pass --force", m.scene),
                    ));
                }
                Some(_) => {}
                None => return Err(Error::new(&mp, "is not a run manifest; choose another --out or pass --force")),
            }
        } else {
            let foreign = std::fs::read_dir(out).map(|d| d.flatten().any(|e| e.file_name() != LOCK)).unwrap_or(false);
            if foreign {
                return Err(Error::new(out, "is not empty and holds no run; choose another --out or pass --force"));
            }
        }
    }
    clean_temporaries(out, 3);
    crate::atomic::write_json(&mp, &want)?;
    Ok(dir)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_directory_is_owned_by_one_run_of_one_kind_and_scene() {
        let d = tempfile::tempdir().unwrap();
        let out = d.path().join("run");
        let scene = d.path().join("scene");
        let a = claim(&out, "train", &scene, 7, false).unwrap();
        assert!(out.join(LOCK).exists() && out.join(MANIFEST).exists());
        drop(a);
        assert!(!out.join(LOCK).exists());
        // While a live process (here init, pid 1) holds it, a claim is refused, naming it.
        std::fs::write(out.join(LOCK), "1").unwrap();
        let e = claim(&out, "train", &scene, 7, false).unwrap_err().to_string();
        assert!(e.contains("process 1"), "{e}");
        std::fs::remove_file(out.join(LOCK)).unwrap();
        // The same run again (a resume) is fine; another kind or scene is not, unless forced.
        drop(claim(&out, "train", &scene, 7, false).unwrap());
        assert!(claim(&out, "align", &scene, 7, false).unwrap_err().to_string().contains("train output"));
        assert!(claim(&out, "train", &scene, 8, false).unwrap_err().to_string().contains("another scene"));
        drop(claim(&out, "train", &scene, 8, true).unwrap());
        // Foreign files without a manifest are refused; a stale lock (dead pid) is taken over.
        let other = d.path().join("docs");
        std::fs::create_dir_all(&other).unwrap();
        std::fs::write(other.join("notes.txt"), "mine").unwrap();
        assert!(claim(&other, "align", &scene, 7, false).unwrap_err().to_string().contains("holds no run"));
        std::fs::write(out.join(LOCK), "4294967294").unwrap();
        drop(claim(&out, "train", &scene, 8, false).unwrap());
    }

    #[test]
    fn temporaries_of_dead_runs_are_removed_and_live_ones_kept() {
        let d = tempfile::tempdir().unwrap();
        let out = d.path().join("run");
        std::fs::create_dir_all(out.join("depth/cam0")).unwrap();
        let dead = out.join("depth/cam0/.00000.npy.4294967294.tmp");
        let live = out.join(format!(".metrics.json.{}.tmp", std::process::id()));
        let plain = out.join("depth/cam0/00000.npy");
        for p in [&dead, &live, &plain] {
            std::fs::write(p, "x").unwrap();
        }
        drop(claim(&out, "align", &d.path().join("s"), 1, true).unwrap());
        assert!(!dead.exists() && live.exists() && plain.exists());
        assert_eq!(temp_pid(".a.b.12.tmp"), Some(12));
        assert_eq!(temp_pid("a.12.tmp"), None);
    }
}
