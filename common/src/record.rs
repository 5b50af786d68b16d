//! Files and records every role writes or reads: atomic writes, size-bounded reads, checksummed
//! checkpoint files, burn modules ↔ burnpack bytes, and JSON metadata with a format check. The CGM checkpoints
//! (diffusion worker) and the policy checkpoints (learner) are both built from these.

use std::{
    collections::BTreeMap,
    io::{Read, Write},
    path::{Path, PathBuf},
};

use burn::{module::Module, prelude::*, store::ModuleRecord, tensor::Bytes};

/// Largest file a checkpoint reader accepts: far above any model here, far below memory.
pub const MAX_FILE_BYTES: u64 = 1 << 30;

/// Why a record file could not be used.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CheckpointError {
    /// A file is missing or unreadable.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// A file is corrupt, truncated, or does not match the configuration.
    #[error("{path}: {msg}")]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        msg: String,
    },
}

impl CheckpointError {
    /// A `Corrupt` error for `path`.
    pub fn corrupt(path: &Path, msg: impl Into<String>) -> Self {
        CheckpointError::Corrupt { path: path.to_path_buf(), msg: msg.into() }
    }
}

/// Writes `bytes` to `path` atomically: a temporary file in the same directory, flushed to
/// disk, then renamed over `path`. A crash mid-write leaves the old file intact.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let dir = path.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .ok_or_else(|| std::io::Error::new(std::io::ErrorKind::InvalidInput, "path has no file name"))?;
    let tmp = dir.join(format!(".{}.{}.tmp", name.to_string_lossy(), std::process::id()));
    let mut f = std::fs::File::create(&tmp)?;
    f.write_all(bytes)?;
    f.sync_all()?;
    drop(f);
    std::fs::rename(&tmp, path).inspect_err(|_| {
        let _ = std::fs::remove_file(&tmp);
    })
}

/// Reads a whole file, refusing one larger than [`MAX_FILE_BYTES`].
pub fn read(path: &Path) -> Result<Vec<u8>, CheckpointError> {
    let io = |source| CheckpointError::Io { path: path.to_path_buf(), source };
    let file = std::fs::File::open(path).map_err(io)?;
    let mut bytes = Vec::new();
    file.take(MAX_FILE_BYTES + 1).read_to_end(&mut bytes).map_err(io)?;
    if bytes.len() as u64 > MAX_FILE_BYTES {
        return Err(CheckpointError::corrupt(path, format!("larger than the {MAX_FILE_BYTES}-byte limit")));
    }
    Ok(bytes)
}

/// [`write_atomic`] with the path in the error.
pub fn write(path: &Path, bytes: &[u8]) -> Result<(), CheckpointError> {
    write_atomic(path, bytes).map_err(|source| CheckpointError::Io { path: path.to_path_buf(), source })
}

/// CRC-32 of each data file of a checkpoint, by file name, kept in its JSON metadata (written
/// last): a flipped bit or a partial copy is a clear error, not silently different weights.
pub type Checksums = BTreeMap<String, u32>;

/// Writes `dir/name` atomically and records its checksum in `sums`.
pub fn write_summed(dir: &Path, name: &str, bytes: &[u8], sums: &mut Checksums) -> Result<(), CheckpointError> {
    write(&dir.join(name), bytes)?;
    sums.insert(name.to_string(), crc32fast::hash(bytes));
    Ok(())
}

/// Reads `dir/name` and checks it against its checksum in `sums` (a checkpoint written before
/// checksums existed has none, and its files are read as they are).
pub fn read_summed(dir: &Path, name: &str, sums: &Checksums) -> Result<Vec<u8>, CheckpointError> {
    let path = dir.join(name);
    let bytes = read(&path)?;
    match sums.get(name) {
        Some(&want) if crc32fast::hash(&bytes) != want => Err(CheckpointError::corrupt(
            &path,
            format!(
                "checksum mismatch ({} bytes, CRC-32 {:08x}, the metadata says {want:08x}): the file changed after \
                 it was written (a flipped bit, a partial copy, or another checkpoint's file)",
                bytes.len(),
                crc32fast::hash(&bytes)
            ),
        )),
        _ => Ok(bytes),
    }
}

/// Serialises a module to burnpack bytes.
pub fn module_bytes<M: Module>(m: &M) -> Vec<u8> {
    m.clone().into_record().into_bytes().expect("a live module serialises").to_vec()
}

/// Why bytes are not a record of a module.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum RecordError {
    /// Not burnpack bytes at all.
    #[error("not a burnpack record: {0}")]
    NotARecord(String),
    /// A record of another network.
    #[error("does not fit the configured model: {0}")]
    Misfit(String),
}

/// Loads burnpack `bytes` into `m`, checking every tensor matches; the error says what did not.
pub fn load_module_bytes<M: Module>(m: M, bytes: Vec<u8>) -> Result<M, RecordError> {
    let record =
        ModuleRecord::from_bytes(Bytes::from_bytes_vec(bytes)).map_err(|e| RecordError::NotARecord(e.to_string()))?;
    m.try_load_record(record).map_err(|e| RecordError::Misfit(e.to_string()))
}

/// Loads burnpack `bytes` (read from `path`) into `m`, refusing records that do not fit or
/// hold non-finite weights.
pub fn load_module<M: Module>(m: M, bytes: Vec<u8>, path: &Path) -> Result<M, CheckpointError> {
    let m = load_module_bytes(m, bytes).map_err(|e| CheckpointError::corrupt(path, e.to_string()))?;
    match first_non_finite(&m) {
        None => Ok(m),
        Some(at) => Err(CheckpointError::corrupt(path, format!("non-finite weights in {at}"))),
    }
}

/// The id of the first float parameter of `m` holding a NaN or an infinity, if any.
pub fn first_non_finite<M: Module>(m: &M) -> Option<String> {
    struct Finite(Option<String>);
    impl burn::module::ModuleVisitor for Finite {
        fn visit_float<const D: usize>(&mut self, param: &burn::module::Param<Tensor<D>>) {
            if self.0.is_none() && !to_vec(param.val()).iter().all(|v| v.is_finite()) {
                self.0 = Some(format!("parameter {}", param.id));
            }
        }
    }
    let mut v = Finite(None);
    m.visit(&mut v);
    v.0
}

/// Reads JSON metadata at `path` (a `what` checkpoint), refusing any format other than
/// `expected`.
pub fn read_json_meta<T: serde::de::DeserializeOwned>(
    path: &Path,
    what: &str,
    format_of: impl Fn(&T) -> u32,
    expected: u32,
) -> Result<T, CheckpointError> {
    let meta: T = serde_json::from_slice(&read(path)?)
        .map_err(|e| CheckpointError::corrupt(path, format!("not a {what} checkpoint: {e}")))?;
    match format_of(&meta) {
        f if f == expected => Ok(meta),
        f => Err(CheckpointError::corrupt(path, format!("format {f} (this build reads {expected})"))),
    }
}

/// A tensor's values as `f32`s.
pub fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_into_vec_as::<f32>().expect("float tensor data converts to f32")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replaces_the_file_and_leaves_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("out.json");
        write_atomic(&p, b"one").unwrap();
        write_atomic(&p, b"two").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"two");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
        assert!(write_atomic(&dir.path().join("missing/x"), b"z").is_err());
    }

    #[test]
    fn a_flipped_bit_is_a_checksum_error_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let mut sums = Checksums::new();
        write_summed(dir.path(), "w.bpk", &[7u8; 64], &mut sums).unwrap();
        assert_eq!(read_summed(dir.path(), "w.bpk", &sums).unwrap(), [7u8; 64]);
        let mut flipped = [7u8; 64];
        flipped[40] ^= 0x10;
        std::fs::write(dir.path().join("w.bpk"), flipped).unwrap();
        let err = read_summed(dir.path(), "w.bpk", &sums).unwrap_err().to_string();
        assert!(err.contains("w.bpk") && err.contains("checksum mismatch"), "{err}");
        // A file the metadata has no checksum for (an older checkpoint) is read as it is.
        assert_eq!(read_summed(dir.path(), "w.bpk", &Checksums::new()).unwrap(), flipped);
    }

    #[test]
    fn non_finite_weights_and_foreign_bytes_are_refused_by_name() {
        let dev = crate::nn::device::cpu();
        let cfg = burn::nn::LinearConfig::new(3, 2);
        let good = module_bytes(&cfg.init(&dev));
        let path = Path::new("w.bpk");
        assert!(load_module(cfg.init(&dev), good, path).is_ok());
        let bad = cfg.init(&dev).map(&mut NanWeights);
        let err = load_module(cfg.init(&dev), module_bytes(&bad), path).unwrap_err().to_string();
        assert!(err.contains("w.bpk") && err.contains("non-finite"), "{err}");
        let err = load_module(cfg.init(&dev), vec![1, 2, 3], path).unwrap_err().to_string();
        assert!(err.contains("not a burnpack record"), "{err}");
    }

    struct NanWeights;
    impl burn::module::ModuleMapper for NanWeights {
        fn map_float<const D: usize>(
            &mut self,
            param: burn::module::Param<Tensor<D>>,
        ) -> burn::module::Param<Tensor<D>> {
            param.map(|t| t.mul_scalar(f32::NAN))
        }
    }
}
