//! CDR (de)serialization exactly as it goes over the wire.
//!
//! [`to_cdr_bytes`] uses the same serializer adapter ros2-client's
//! `Publisher` uses (RustDDS `CDRSerializerAdapter`, little endian) and
//! prepends the 4-byte encapsulation header RustDDS puts in the RTPS
//! `SerializedPayload` (`00 01` = CDR_LE, then two option bytes `00 00`).
//! The result is what rosbag2 / MCAP store as a ROS 2 message payload.

use ros2_client::dds::rustdds::{
    self,
    no_key::SerializerAdapter,
    serialization::{deserialize_from_cdr_with_rep_id, CDRSerializerAdapter},
    RepresentationIdentifier,
};
use serde::{de::DeserializeOwned, Serialize};

/// Length of the encapsulation header in front of the CDR body.
pub const ENCAPSULATION_HEADER_LEN: usize = 4;

/// Why CDR bytes could not be produced or decoded.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CdrError {
    #[error("CDR serialization failed: {0}")]
    Serialize(String),
    #[error("CDR payload is {0} bytes long, expected at least the 4-byte encapsulation header")]
    TooShort(usize),
    #[error("CDR payload has encapsulation {0:02x?}, expected CDR_BE [00, 00] or CDR_LE [00, 01]")]
    UnsupportedEncapsulation([u8; 2]),
    #[error("CDR deserialization failed: {0}")]
    Deserialize(String),
}

/// Serializes `msg` to the exact bytes of an RTPS serialized payload:
/// encapsulation header (CDR little endian) followed by the CDR body.
pub fn to_cdr_bytes<T: Serialize>(msg: &T) -> Result<Vec<u8>, CdrError> {
    let body = <CDRSerializerAdapter<T> as SerializerAdapter<T>>::to_bytes(msg)
        .map_err(|e| CdrError::Serialize(e.to_string()))?;
    let rep_id = <CDRSerializerAdapter<T> as SerializerAdapter<T>>::output_encoding();
    let mut out = Vec::with_capacity(ENCAPSULATION_HEADER_LEN + body.len());
    out.extend_from_slice(&rep_id.to_bytes());
    out.extend_from_slice(&[0, 0]); // representation options
    out.extend_from_slice(&body);
    Ok(out)
}

/// Decodes bytes produced by [`to_cdr_bytes`] (or by any ROS 2 node, big or
/// little endian plain CDR). Trailing padding bytes after the message are
/// ignored, as DDS implementations may pad the payload to a multiple of 4.
pub fn from_cdr_bytes<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, CdrError> {
    if bytes.len() < ENCAPSULATION_HEADER_LEN {
        return Err(CdrError::TooShort(bytes.len()));
    }
    let id = [bytes[0], bytes[1]];
    let rep_id = RepresentationIdentifier::from_bytes(&id).map_err(|_| CdrError::UnsupportedEncapsulation(id))?;
    if rep_id != RepresentationIdentifier::CDR_LE && rep_id != RepresentationIdentifier::CDR_BE {
        return Err(CdrError::UnsupportedEncapsulation(id));
    }
    deserialize_from_cdr_with_rep_id::<T>(&bytes[ENCAPSULATION_HEADER_LEN..], rep_id)
        .map(|(value, _consumed)| value)
        .map_err(|e: rustdds::serialization::Error| CdrError::Deserialize(e.to_string()))
}
