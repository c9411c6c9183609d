//! The attachment rmw_zenoh puts on every sample (`attachment_helpers.cpp`,
//! serialized by zenoh-cpp's `zenoh::ext::Serializer`): the publisher's
//! sequence number, the source timestamp and the publisher's GID.

/// Bytes in an attachment: two `int64` and a 16-byte array with its length.
pub const ATTACHMENT_LEN: usize = 8 + 8 + 1 + 16;

/// What a sample's attachment says.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Attachment {
    /// Per publisher, from 1.
    pub sequence_number: i64,
    /// Wall clock at publication, ns since the Unix epoch.
    pub source_timestamp: i64,
    /// The publisher's GID ([`crate::gid`]).
    pub source_gid: [u8; 16],
}

impl Attachment {
    /// Zenoh's serialization format: each `int64` little endian, the GID
    /// (a `std::array`, a sequence to the serializer) as its length in LEB128
    /// (one byte, 16) and then its bytes.
    pub fn to_bytes(&self) -> [u8; ATTACHMENT_LEN] {
        let mut out = [0u8; ATTACHMENT_LEN];
        out[..8].copy_from_slice(&self.sequence_number.to_le_bytes());
        out[8..16].copy_from_slice(&self.source_timestamp.to_le_bytes());
        out[16] = 16;
        out[17..].copy_from_slice(&self.source_gid);
        out
    }

    /// Reads [`to_bytes`](Self::to_bytes)'s format back; `None` for any
    /// other length or GID length.
    pub fn from_bytes(b: &[u8]) -> Option<Attachment> {
        if b.len() != ATTACHMENT_LEN || b[16] != 16 {
            return None;
        }
        let i64_at = |i: usize| {
            let mut a = [0u8; 8];
            a.copy_from_slice(&b[i..i + 8]);
            i64::from_le_bytes(a)
        };
        let mut source_gid = [0u8; 16];
        source_gid.copy_from_slice(&b[17..]);
        Some(Attachment {
            sequence_number: i64_at(0),
            source_timestamp: i64_at(8),
            source_gid,
        })
    }
}
