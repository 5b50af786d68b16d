//! The run secret: 32 random bytes every process of a run holds (from a file, never from the
//! command line or a log), with which each publication's [`Stamp`] carries an HMAC-SHA256 tag
//! over its key, its stamp and its payload. A receiver that holds the secret refuses what does
//! not verify before it touches anything else (sequence state included), so in a peer mesh
//! where anyone can publish, only holders of the secret can speak for the run.
//!
//! What it does not do: hide anything (payloads travel in the clear; TLS does that), tell one
//! holder from another (every role holds the same secret: a compromised actor can forge weights;
//! access control by certificate at a router is what separates identities), or stop replays of
//! genuine messages beyond what the sequence stamps and the receivers' version checks do.

use std::{io::Write, path::Path};

use hmac::{Hmac, Mac};
use rand::RngCore;
use sha2::Sha256;

use crate::msg::{Stamp, TAG_BYTES};

/// Length of a secret (that of a tag).
pub const BYTES: usize = TAG_BYTES;

/// The secret of one run.
pub struct RunSecret([u8; BYTES]);

impl std::fmt::Debug for RunSecret {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("RunSecret(…)")
    }
}

/// Why a secret could not be had.
#[derive(Debug, thiserror::Error)]
pub enum SecretError {
    /// The file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// What failed.
        source: std::io::Error,
    },
    /// The file does not hold a secret.
    #[error("{path}: not a run secret (expected {} hex digits on one line)", 2 * BYTES)]
    Malformed {
        /// The file.
        path: String,
    },
}

impl RunSecret {
    /// A new secret from the operating system's random source (through `rand`'s CSPRNG).
    pub fn generate() -> Self {
        let mut bytes = [0u8; BYTES];
        rand::rng().fill_bytes(&mut bytes);
        RunSecret(bytes)
    }

    /// Reads the secret in `path` (hex, as [`RunSecret::create`] writes it).
    pub fn read(path: &Path) -> Result<Self, SecretError> {
        let text = std::fs::read_to_string(path)
            .map_err(|source| SecretError::Io { path: path.display().to_string(), source })?;
        let malformed = || SecretError::Malformed { path: path.display().to_string() };
        let hex = text.trim();
        if hex.len() != 2 * BYTES {
            return Err(malformed());
        }
        let mut bytes = [0u8; BYTES];
        for (i, b) in bytes.iter_mut().enumerate() {
            *b = u8::from_str_radix(hex.get(2 * i..2 * i + 2).ok_or_else(malformed)?, 16).map_err(|_| malformed())?;
        }
        Ok(RunSecret(bytes))
    }

    /// A new secret, written to `path` readable by its owner only; an existing file is read
    /// instead (a resumed run keeps its secret).
    pub fn create(path: &Path) -> Result<Self, SecretError> {
        if path.exists() {
            return Self::read(path);
        }
        let io = |source| SecretError::Io { path: path.display().to_string(), source };
        let secret = Self::generate();
        let hex: String = secret.0.iter().map(|b| format!("{b:02x}")).collect();
        let mut options = std::fs::OpenOptions::new();
        options.write(true).create_new(true);
        #[cfg(unix)]
        std::os::unix::fs::OpenOptionsExt::mode(&mut options, 0o600);
        let mut file = options.open(path).map_err(io)?;
        file.write_all(format!("{hex}\n").as_bytes()).map_err(io)?;
        file.sync_all().map_err(io)?;
        Ok(secret)
    }

    fn mac(&self, key: &str, stamp: &Stamp, payload: &[u8]) -> Hmac<Sha256> {
        let mut mac = Hmac::<Sha256>::new_from_slice(&self.0).expect("HMAC takes any key length");
        // Lengths first, so that no two (key, payload) splits give the same bytes.
        mac.update(&(key.len() as u64).to_le_bytes());
        mac.update(key.as_bytes());
        mac.update(&stamp.incarnation.to_le_bytes());
        mac.update(&stamp.seq.to_le_bytes());
        mac.update(payload);
        mac
    }

    /// The tag of a publication of `payload` on `key` stamped `stamp`.
    pub fn tag(&self, key: &str, stamp: &Stamp, payload: &[u8]) -> [u8; BYTES] {
        self.mac(key, stamp, payload).finalize().into_bytes().into()
    }

    /// Whether `stamp` carries this secret's tag of `payload` on `key` (compared in constant time).
    pub fn verify(&self, key: &str, stamp: &Stamp, payload: &[u8]) -> bool {
        stamp.tag.is_some_and(|t| self.mac(key, stamp, payload).verify_slice(&t).is_ok())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_tag_verifies_for_its_key_stamp_and_payload_only() {
        let (secret, other) = (RunSecret::generate(), RunSecret::generate());
        let stamp = Stamp { incarnation: 7, seq: 3, tag: None };
        let signed = Stamp { tag: Some(secret.tag("diffvas/r/weights", &stamp, b"w")), ..stamp };
        assert!(secret.verify("diffvas/r/weights", &signed, b"w"));
        assert!(!other.verify("diffvas/r/weights", &signed, b"w"), "another run's secret");
        assert!(!secret.verify("diffvas/r/weights", &signed, b"x"), "another payload");
        assert!(!secret.verify("diffvas/r/traj/actor-0", &signed, b"w"), "another key");
        assert!(!secret.verify("diffvas/r/weights", &Stamp { seq: 4, ..signed }, b"w"), "another sequence number");
        assert!(!secret.verify("diffvas/r/weights", &stamp, b"w"), "no tag");
        assert_eq!(format!("{secret:?}"), "RunSecret(…)", "never printed");
    }

    #[test]
    fn the_file_is_the_owners_alone_and_a_bad_one_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("run.secret");
        let made = RunSecret::create(&path).unwrap();
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            assert_eq!(std::fs::metadata(&path).unwrap().permissions().mode() & 0o777, 0o600);
        }
        let read = RunSecret::read(&path).unwrap();
        let again = RunSecret::create(&path).unwrap();
        let stamp = Stamp { incarnation: 1, seq: 1, tag: None };
        assert_eq!(made.tag("k", &stamp, b"p"), read.tag("k", &stamp, b"p"));
        assert_eq!(made.tag("k", &stamp, b"p"), again.tag("k", &stamp, b"p"), "an existing secret is kept");
        std::fs::write(&path, "not hex").unwrap();
        let err = RunSecret::read(&path).unwrap_err().to_string();
        assert!(err.contains("run.secret") && err.contains("64 hex digits"), "{err}");
    }
}
