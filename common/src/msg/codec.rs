//! The one place that turns messages into bytes and back.
//!
//! Frame: `b"DV"`, kind (u8), version (u16 LE), then the bincode body (standard config).
//! Decoding checks all three and the type's size bound before bincode runs, and bincode runs
//! with an allocation limit, so a hostile length prefix cannot exhaust memory.
//!
//! bincode is unmaintained (its 3.0.0 release is a deliberate compile error) and pinned at
//! 2.0.1; swapping in a maintained format (postcard, wincode) touches only this file.

use super::Message;

const MAGIC: [u8; 2] = *b"DV";
const HEADER: usize = 5;
/// Upper bound on what bincode may allocate while decoding, whatever the message.
const DECODE_LIMIT: usize = 64 << 20;

/// Why bytes are not a valid message.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum MsgError {
    /// Bigger than the type allows.
    #[error("{name}: {len} bytes exceeds the {max}-byte limit")]
    TooLarge {
        /// Message type.
        name: &'static str,
        /// Payload size.
        len: usize,
        /// Limit.
        max: usize,
    },
    /// Not a diffvas frame, or a different message type.
    #[error("{name}: not a {name} frame ({why})")]
    Frame {
        /// Expected type.
        name: &'static str,
        /// What did not match.
        why: String,
    },
    /// Same type, other schema version.
    #[error("{name}: schema version {found}, this build speaks {expected}")]
    Version {
        /// Message type.
        name: &'static str,
        /// Version in the frame.
        found: u16,
        /// Our version.
        expected: u16,
    },
    /// The body does not decode.
    #[error("{name}: malformed body: {why}")]
    Decode {
        /// Message type.
        name: &'static str,
        /// bincode's complaint.
        why: String,
    },
}

fn config() -> impl bincode::config::Config {
    bincode::config::standard().with_limit::<DECODE_LIMIT>()
}

/// Encodes `msg` into a frame.
pub fn encode<M: Message>(msg: &M) -> Vec<u8> {
    let mut out = Vec::with_capacity(64);
    out.extend_from_slice(&MAGIC);
    out.push(M::KIND);
    out.extend_from_slice(&M::VERSION.to_le_bytes());
    // Encoding plain serde structs into a Vec cannot fail except on allocation failure.
    bincode::serde::encode_into_std_write(msg, &mut out, config()).expect("encoding into a Vec cannot fail");
    out
}

/// Decodes a frame of type `M`, refusing anything oversized, foreign, stale or malformed.
pub fn decode<M: Message>(bytes: &[u8]) -> Result<M, MsgError> {
    let name = M::NAME;
    if bytes.len() > M::MAX_BYTES {
        return Err(MsgError::TooLarge { name, len: bytes.len(), max: M::MAX_BYTES });
    }
    if bytes.len() < HEADER || bytes[..2] != MAGIC {
        return Err(MsgError::Frame { name, why: "missing DV header".into() });
    }
    if bytes[2] != M::KIND {
        return Err(MsgError::Frame { name, why: format!("kind {} where {} was expected", bytes[2], M::KIND) });
    }
    let version = u16::from_le_bytes([bytes[3], bytes[4]]);
    if version != M::VERSION {
        return Err(MsgError::Version { name, found: version, expected: M::VERSION });
    }
    let (msg, used): (M, usize) = bincode::serde::decode_from_slice(&bytes[HEADER..], config())
        .map_err(|e| MsgError::Decode { name, why: e.to_string() })?;
    if used != bytes.len() - HEADER {
        return Err(MsgError::Decode { name, why: format!("{} trailing bytes", bytes.len() - HEADER - used) });
    }
    Ok(msg)
}
