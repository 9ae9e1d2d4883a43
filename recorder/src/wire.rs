//! The bytes of one recorded message: the 4-byte CDR encapsulation header (`00 01 00 00`,
//! plain CDR, little-endian) followed by the message struct's own bytes.
//!
//! Every message of `shm-schema` is `#[repr(C)]`, built only from 8-byte fields and free of
//! padding (its `FIELD_BYTES` equals its size), so its in-memory bytes on a little-endian
//! machine are exactly its CDR body (NOTES.md, "mcap"). [`encode`] and [`decode`] convert
//! between a message and those bytes without any per-field work.

use cbrc_shm_schema::{
    Command, CommandRecord, CommandReply, EstimatorState, HalStatus, HalSteps, HalTension, Knot, Message, ParamRecord,
    PlannerStatus, SimTruth, Trajectory,
};

/// The CDR encapsulation header of every record: representation `CDR_LE` (`00 01`), options 0.
pub const CDR_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

// The byte-for-byte encoding is only valid on little-endian machines.
#[cfg(not(target_endian = "little"))]
compile_error!("cbrc-recorder writes the in-memory bytes as little-endian CDR: big-endian targets are unsupported");

mod sealed {
    /// Implemented only inside this crate, for the message types whose safety argument holds.
    pub trait Sealed {}
}

/// A message whose bytes may be read and written as plain data: every field is an integer, a
/// float, or an array of those or of other `Recordable` messages, and the struct has no padding.
///
/// Sealed: implemented for the message types of `shm-schema` only, because the soundness of
/// [`encode`] and [`decode`] rests on those two properties, which the trait `Message` alone does
/// not promise for an arbitrary type.
pub trait Recordable: Message + sealed::Sealed {
    /// `size_of::<Self>()`, checked at compile time to equal `FIELD_BYTES` (no padding).
    const SIZE: usize;
}

macro_rules! recordable {
    ($($t:ty),*) => {$(
        impl sealed::Sealed for $t {}
        impl Recordable for $t {
            const SIZE: usize = {
                assert!(core::mem::size_of::<$t>() == <$t as Message>::FIELD_BYTES, "message has padding");
                assert!(core::mem::align_of::<$t>() <= 8);
                core::mem::size_of::<$t>()
            };
        }
    )*};
}

recordable!(
    HalSteps,
    HalTension,
    HalStatus,
    Knot,
    Trajectory,
    PlannerStatus,
    EstimatorState,
    SimTruth,
    Command,
    CommandReply,
    CommandRecord,
    ParamRecord
);

/// Why bytes could not be decoded into a message.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// The record is not `4 + size_of::<T>()` bytes long.
    #[error("a {schema} record must be {expected} bytes (4-byte CDR header + {body}), got {got}")]
    Length {
        /// Schema name of the requested type.
        schema: &'static str,
        /// Expected length in bytes.
        expected: usize,
        /// Size of the struct.
        body: usize,
        /// Actual length.
        got: usize,
    },
    /// The first 4 bytes are not the little-endian plain-CDR encapsulation header.
    #[error("record does not start with the CDR_LE encapsulation header 00 01 00 00 (got {got:02x?})")]
    Header {
        /// The first bytes found.
        got: Vec<u8>,
    },
}

/// The struct's bytes (without the CDR header).
pub fn as_bytes<T: Recordable>(value: &T) -> &[u8] {
    // SAFETY: `T` is one of the padding-free plain-data messages (`Recordable` is sealed and its
    // `SIZE` asserts size == sum of field sizes), so all `SIZE` bytes are initialized.
    unsafe { core::slice::from_raw_parts((value as *const T).cast::<u8>(), T::SIZE) }
}

/// The record of one message: [`CDR_HEADER`] followed by the struct's bytes.
pub fn encode<T: Recordable>(value: &T) -> Vec<u8> {
    let mut out = Vec::with_capacity(CDR_HEADER.len() + T::SIZE);
    out.extend_from_slice(&CDR_HEADER);
    out.extend_from_slice(as_bytes(value));
    out
}

/// Decodes a record written by the recorder (or by [`encode`]) back into the message struct,
/// checking the CDR header and the exact length.
pub fn decode<T: Recordable>(bytes: &[u8]) -> Result<T, DecodeError> {
    let expected = CDR_HEADER.len() + T::SIZE;
    if bytes.len() < CDR_HEADER.len() || bytes[..CDR_HEADER.len()] != CDR_HEADER {
        return Err(DecodeError::Header { got: bytes[..bytes.len().min(4)].to_vec() });
    }
    if bytes.len() != expected {
        return Err(DecodeError::Length { schema: T::SCHEMA_NAME, expected, body: T::SIZE, got: bytes.len() });
    }
    let body = &bytes[CDR_HEADER.len()..];
    // SAFETY: `body` holds exactly `size_of::<T>()` bytes; every bit pattern is a valid `T`
    // because all of its fields are integers or floats (the `Recordable` contract); the read is
    // unaligned because the slice has no alignment guarantee.
    Ok(unsafe { core::ptr::read_unaligned(body.as_ptr().cast::<T>()) })
}

/// `t_ns` and `seq` of a recorded topic's message: its first two `u64` fields.
///
/// Every published message of `shm-schema` starts with `t_ns: u64, seq: u64`
/// ([`crate::topics`] checks it when it builds the topic table); `None` when `body` is shorter.
pub fn time_and_seq(body: &[u8]) -> Option<(u64, u64)> {
    let t = u64::from_le_bytes(body.get(0..8)?.try_into().ok()?);
    let s = u64::from_le_bytes(body.get(8..16)?.try_into().ok()?);
    Some((t, s))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_errors() {
        let m = HalSteps {
            t_ns: 5,
            seq: 7,
            steps: [-3, 4],
            commanded_alpha_rad: [0.5, -1.25],
            hal_state: 2,
            plan_id: 9,
            ..Default::default()
        };
        let bytes = encode(&m);
        assert_eq!(&bytes[..4], &CDR_HEADER);
        assert_eq!(bytes.len(), 4 + core::mem::size_of::<HalSteps>());
        assert_eq!(time_and_seq(&bytes[4..]), Some((5, 7)));
        assert_eq!(decode::<HalSteps>(&bytes).unwrap(), m);
        assert!(matches!(decode::<HalSteps>(&bytes[..20]), Err(DecodeError::Length { got: 20, .. })));
        assert!(matches!(decode::<HalTension>(&bytes), Err(DecodeError::Length { .. })));
        let mut bad = bytes.clone();
        bad[1] = 0;
        assert!(matches!(decode::<HalSteps>(&bad), Err(DecodeError::Header { .. })));
        assert!(matches!(decode::<HalSteps>(&[]), Err(DecodeError::Header { .. })));
        let t = Trajectory { n_knots: 1, ..Default::default() };
        assert_eq!(decode::<Trajectory>(&encode(&t)).unwrap(), t);
    }
}
