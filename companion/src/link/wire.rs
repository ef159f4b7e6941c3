//! MAVLink's wire constants, shared by the framer ([`super::frame`]) and signing
//! ([`super::signing`]) so that neither depends on the other for them.

/// MAVLink 2 start byte.
pub const STX_V2: u8 = 0xFD;
/// MAVLink 1 start byte.
pub const STX_V1: u8 = 0xFE;
/// MAVLink 2 header after the start byte: len, incompat, compat, seq, sys, comp, msgid×3.
pub const V2_HEADER_LEN: usize = 9;
/// MAVLink 1 header after the start byte: len, seq, sys, comp, msgid.
pub const V1_HEADER_LEN: usize = 5;
/// Incompatibility flag: the frame carries a signature.
pub const IFLAG_SIGNED: u8 = 0x01;
/// Signature trailer: link id, 6-byte timestamp, 6-byte signature.
pub const SIGNATURE_LEN: usize = 13;
/// Largest MAVLink frame, bytes.
pub const MAX_FRAME_LEN: usize = 1 + V2_HEADER_LEN + 255 + 2 + SIGNATURE_LEN;
