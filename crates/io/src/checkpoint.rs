//! Checkpoints that know what they belong to. A checkpoint file is a fixed 32-byte header
//! (magic, kind, format version, scene fingerprint, payload length and CRC-32) followed by the
//! bincode payload; `load` refuses, with the reason, a file of another kind (an alignment
//! checkpoint given to train), of another scene, of another format version, truncated or
//! corrupted (the CRC), before anything is deserialised.

use crate::error::{Error, Result};
use serde::{de::DeserializeOwned, Serialize};
use std::path::Path;

const MAGIC: &[u8; 8] = b"UFCKPT\r\n";
/// Bumped whenever a checkpointed state changes shape.
const FORMAT: u32 = 2;
const HEADER: usize = 32;

/// What a checkpoint holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    Align,
    Train,
}

impl Kind {
    fn tag(self) -> [u8; 8] {
        match self {
            Kind::Align => *b"align\0\0\0",
            Kind::Train => *b"train\0\0\0",
        }
    }

    fn name(tag: &[u8]) -> &'static str {
        match tag {
            b"align\0\0\0" => "an alignment",
            b"train\0\0\0" => "a Stage 2 training",
            _ => "an unknown",
        }
    }
}

/// Writes `payload` atomically as a `kind` checkpoint of the scene with fingerprint `scene`.
pub fn save<T: Serialize>(path: &Path, kind: Kind, scene: u32, payload: &T) -> Result<()> {
    let body = bincode::serialize(payload).map_err(|e| Error::new(path, format!("cannot encode checkpoint: {e}")))?;
    let mut bytes = Vec::with_capacity(HEADER + body.len());
    bytes.extend_from_slice(MAGIC);
    bytes.extend_from_slice(&kind.tag());
    bytes.extend_from_slice(&FORMAT.to_le_bytes());
    bytes.extend_from_slice(&scene.to_le_bytes());
    bytes.extend_from_slice(&(body.len() as u32).to_le_bytes());
    bytes.extend_from_slice(&crc32fast::hash(&body).to_le_bytes());
    bytes.extend_from_slice(&body);
    crate::atomic::write_bytes(path, &bytes)
}

/// Reads a `kind` checkpoint of the scene with fingerprint `scene`.
pub fn load<T: DeserializeOwned>(path: &Path, kind: Kind, scene: u32) -> Result<T> {
    let bytes = crate::limits::read_regular(path)?;
    let err = |m: String| Err(Error::new(path, m));
    if bytes.len() < HEADER || &bytes[..8] != MAGIC {
        return err("not a unifusion checkpoint (or one written before checkpoints carried a header)".into());
    }
    let word = |at: usize| u32::from_le_bytes(bytes[at..at + 4].try_into().unwrap());
    if bytes[8..16] != kind.tag() {
        return err(format!("is {} checkpoint, not {} one", Kind::name(&bytes[8..16]), Kind::name(&kind.tag())));
    }
    if word(16) != FORMAT {
        return err(format!("checkpoint format {} is not this version's {FORMAT}", word(16)));
    }
    if word(20) != scene {
        return err("checkpoint belongs to another scene (its scene.json differs)".into());
    }
    let body = &bytes[HEADER..];
    if body.len() != word(24) as usize || crc32fast::hash(body) != word(28) {
        return err("checkpoint is truncated or corrupted (length or CRC-32 mismatch)".into());
    }
    bincode::deserialize(body).map_err(|e| Error::new(path, format!("corrupt checkpoint: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refuses_other_kinds_scenes_and_damage() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("c.bin");
        let v: Vec<f64> = (0..100).map(|i| i as f64 * 0.5).collect();
        save(&p, Kind::Train, 7, &v).unwrap();
        assert_eq!(load::<Vec<f64>>(&p, Kind::Train, 7).unwrap(), v);
        let msg = |k, s| load::<Vec<f64>>(&p, k, s).unwrap_err().to_string();
        assert!(msg(Kind::Align, 7).contains("not an alignment"));
        assert!(msg(Kind::Train, 8).contains("another scene"));
        let mut bytes = std::fs::read(&p).unwrap();
        let last = bytes.len() - 1;
        bytes[last] ^= 1;
        std::fs::write(&p, &bytes).unwrap();
        assert!(msg(Kind::Train, 7).contains("corrupted"));
        std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
        assert!(msg(Kind::Train, 7).contains("corrupted"));
        std::fs::write(&p, b"garbage").unwrap();
        assert!(msg(Kind::Train, 7).contains("not a unifusion checkpoint"));
    }
}
