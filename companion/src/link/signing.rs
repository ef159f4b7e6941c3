//! MAVLink 2 message signing (<https://mavlink.io/en/guide/message_signing.html>):
//! a 13-byte trailer of link id, 48-bit timestamp (10 µs units since
//! 2015-01-01 00:00 UTC) and the first 6 bytes of
//! SHA-256(key ‖ frame ‖ link id ‖ timestamp).

use std::collections::HashMap;
use std::fmt;
use std::str::FromStr;
use std::time::{SystemTime, UNIX_EPOCH};

use sha2::{Digest, Sha256};

use super::frame::{IFLAG_SIGNED, SIGNATURE_LEN, STX_V2, V2_HEADER_LEN};

/// Unix time of 2015-01-01 00:00:00 UTC, s: the signing clock's origin.
const SIGNING_EPOCH_UNIX_S: u64 = 1_420_070_400;
/// A new stream's first timestamp may lag the local clock by at most one minute
/// (10 µs units), as the MAVLink specification asks.
const NEW_STREAM_MAX_LAG: u64 = 60 * 100_000;
/// A timestamp more than a minute ahead of the local clock is refused and does not
/// move its stream (10 µs units): one signed frame stamped days ahead would
/// otherwise lock the legitimate sender out until then.
const MAX_AHEAD: u64 = 60 * 100_000;
/// Timestamps are 48 bits on the wire.
const TIMESTAMP_MASK: u64 = (1 << 48) - 1;

/// A 32-byte MAVLink 2 signing key. Debug output does not show it.
#[derive(Clone, PartialEq, Eq)]
pub struct SigningKey(pub [u8; 32]);

/// Why a signing key was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SigningKeyError {
    #[error("signing key has {found} hex digits, expected 64 (32 bytes)")]
    Length { found: usize },
    #[error("signing key: `{found}` at position {position} is not a hex digit")]
    NotHex { found: char, position: usize },
}

impl SigningKey {
    /// From 64 hex digits (the form `mavproxy`'s key files and QGroundControl show).
    pub fn from_hex(s: &str) -> Result<Self, SigningKeyError> {
        let s = s.trim();
        let count = s.chars().count();
        if count != 64 {
            return Err(SigningKeyError::Length { found: count });
        }
        let mut key = [0u8; 32];
        let digits: Vec<char> = s.chars().collect();
        for (i, pair) in digits.chunks(2).enumerate() {
            let mut byte = 0u8;
            for (j, c) in pair.iter().enumerate() {
                let v = c.to_digit(16).ok_or(SigningKeyError::NotHex {
                    found: *c,
                    position: 2 * i + j,
                })?;
                byte = (byte << 4) | v as u8;
            }
            key[i] = byte;
        }
        Ok(SigningKey(key))
    }

    /// SHA-256 of the passphrase's UTF-8 bytes, as MAVProxy's `signing setup PASSPHRASE`.
    pub fn from_passphrase(s: &str) -> Self {
        SigningKey(Sha256::digest(s.as_bytes()).into())
    }

    /// The key as 64 lowercase hex digits (for key files).
    pub fn to_hex(&self) -> String {
        self.0.iter().map(|b| format!("{b:02x}")).collect()
    }

    pub fn as_bytes(&self) -> &[u8; 32] {
        &self.0
    }
}

impl fmt::Debug for SigningKey {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("SigningKey(..)")
    }
}

impl FromStr for SigningKey {
    type Err = SigningKeyError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::from_hex(s)
    }
}

/// Signing on one link.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SigningConfig {
    pub key: SigningKey,
    /// Link id written into outgoing signatures (0..=255; one per link of a system).
    pub link_id: u8,
    /// Sign every frame this link originates (`send`; `send_raw` bytes are unchanged).
    pub sign_outgoing: bool,
    /// Policy for the application: whether unsigned frames are acceptable. The link
    /// reports every frame's [`SignatureCheck`] and refuses nothing itself.
    pub accept_unsigned: bool,
}

impl SigningConfig {
    /// Whether a frame with this check passes the configured policy: a valid
    /// signature always, an unsigned frame only with `accept_unsigned`, a bad one never.
    pub fn accepts(&self, check: SignatureCheck) -> bool {
        match check {
            SignatureCheck::Valid => true,
            SignatureCheck::Unsigned => self.accept_unsigned,
            SignatureCheck::Invalid => false,
        }
    }
}

/// What an incoming frame's signature showed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SignatureCheck {
    /// No signature (MAVLink 1, or MAVLink 2 without the signed flag); also every frame
    /// on a link without a key, where nothing is checked.
    Unsigned,
    /// Signed with the link's key, timestamp newer than the stream's last one.
    Valid,
    /// Signed, but with another key, altered, or replayed (timestamp not newer than
    /// the last valid one of its stream, or a new stream more than a minute old).
    Invalid,
}

/// Now on the signing clock, 10 µs units since 2015-01-01 00:00 UTC.
pub fn signing_timestamp_now() -> u64 {
    let us = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_micros() as u64)
        .unwrap_or(0);
    (us.saturating_sub(SIGNING_EPOCH_UNIX_S * 1_000_000) / 10) & TIMESTAMP_MASK
}

/// The 6-byte signature of a signed frame (`frame` holds at least everything up to
/// and including the timestamp).
pub fn signature_of(key: &SigningKey, frame: &[u8]) -> [u8; 6] {
    let mut h = Sha256::new();
    h.update(key.0);
    h.update(frame);
    let d = h.finalize();
    let mut out = [0u8; 6];
    out.copy_from_slice(&d[..6]);
    out
}

/// Signs outgoing frames of one link with a monotonic timestamp.
#[derive(Debug)]
pub struct Signer {
    key: SigningKey,
    link_id: u8,
    last_timestamp: u64,
}

impl Signer {
    pub fn new(key: SigningKey, link_id: u8) -> Self {
        Signer {
            key,
            link_id,
            last_timestamp: 0,
        }
    }

    /// Fills the signature trailer of an encoded MAVLink 2 frame whose signed flag
    /// is set (its CRC computed with the flag) and whose last 13 bytes are the
    /// trailer. Returns false (frame untouched) if it is not such a frame.
    pub fn sign(&mut self, frame: &mut [u8]) -> bool {
        if frame.len() < 1 + V2_HEADER_LEN + 2 + SIGNATURE_LEN
            || frame[0] != STX_V2
            || frame[2] & IFLAG_SIGNED == 0
            || frame.len() != 1 + V2_HEADER_LEN + frame[1] as usize + 2 + SIGNATURE_LEN
        {
            return false;
        }
        // Monotonic even if the wall clock steps back: at least one tick per frame.
        let ts = signing_timestamp_now().max(self.last_timestamp + 1) & TIMESTAMP_MASK;
        self.last_timestamp = ts;
        let n = frame.len();
        frame[n - 13] = self.link_id;
        frame[n - 12..n - 6].copy_from_slice(&ts.to_le_bytes()[..6]);
        let sig = signature_of(&self.key, &frame[..n - 6]);
        frame[n - 6..].copy_from_slice(&sig);
        true
    }
}

/// Checks incoming signatures, with replay protection per stream
/// (link id, system, component).
#[derive(Debug)]
pub struct Verifier {
    key: SigningKey,
    local_timestamp: u64,
    streams: HashMap<(u8, u8, u8), u64>,
}

impl Verifier {
    pub fn new(key: SigningKey) -> Self {
        Verifier {
            key,
            local_timestamp: 0,
            streams: HashMap::new(),
        }
    }

    /// The check of one complete frame (CRC already verified).
    pub fn check(&mut self, frame: &[u8]) -> SignatureCheck {
        if frame.first() != Some(&STX_V2) || frame.len() < 3 || frame[2] & IFLAG_SIGNED == 0 {
            return SignatureCheck::Unsigned;
        }
        let n = frame.len();
        if n < 1 + V2_HEADER_LEN + 2 + SIGNATURE_LEN {
            return SignatureCheck::Invalid;
        }
        let link_id = frame[n - 13];
        let mut ts_bytes = [0u8; 8];
        ts_bytes[..6].copy_from_slice(&frame[n - 12..n - 6]);
        let ts = u64::from_le_bytes(ts_bytes);
        if signature_of(&self.key, &frame[..n - 6]) != frame[n - 6..] {
            return SignatureCheck::Invalid;
        }
        let wall = signing_timestamp_now();
        self.local_timestamp = self.local_timestamp.max(wall);
        if ts > wall + MAX_AHEAD {
            return SignatureCheck::Invalid;
        }
        let stream = (link_id, frame[5], frame[6]);
        let fresh = match self.streams.get(&stream) {
            Some(&last) => ts > last,
            None => ts + NEW_STREAM_MAX_LAG >= self.local_timestamp,
        };
        if !fresh {
            return SignatureCheck::Invalid;
        }
        self.streams.insert(stream, ts);
        self.local_timestamp = self.local_timestamp.max(ts);
        SignatureCheck::Valid
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hex_keys_parse_and_errors_say_why() {
        let hex = "00112233445566778899aabbccddeeff00112233445566778899AABBCCDDEEFF";
        let k = SigningKey::from_hex(hex).unwrap();
        assert_eq!(k.0[0], 0x00);
        assert_eq!(k.0[1], 0x11);
        assert_eq!(k.0[31], 0xff);
        assert_eq!(k.to_hex(), hex.to_lowercase());
        assert_eq!(
            SigningKey::from_hex("abc").unwrap_err().to_string(),
            "signing key has 3 hex digits, expected 64 (32 bytes)"
        );
        let bad = format!("{}g", &hex[..63]);
        assert_eq!(
            SigningKey::from_hex(&bad).unwrap_err(),
            SigningKeyError::NotHex {
                found: 'g',
                position: 63
            }
        );
        assert_eq!(format!("{k:?}"), "SigningKey(..)");
    }

    #[test]
    fn passphrase_is_sha256_as_mavproxy() {
        // sha256("abc"), FIPS 180-2 test vector.
        assert_eq!(
            SigningKey::from_passphrase("abc").to_hex(),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
    }

    /// A signed HEARTBEAT from 5.1 whose timestamp is `ts`.
    fn signed_at(key: &SigningKey, ts: u64) -> Vec<u8> {
        use mavlink::MavHeader;
        use mavlink::dialects::ardupilotmega::{HEARTBEAT_DATA, MavMessage};
        let mut signer = Signer::new(key.clone(), 0);
        let h = MavHeader {
            system_id: 5,
            component_id: 1,
            sequence: 0,
        };
        let mut f = super::super::encode_v2(
            h,
            &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()),
            Some(&mut signer),
        );
        let n = f.len();
        f[n - 12..n - 6].copy_from_slice(&ts.to_le_bytes()[..6]);
        let sig = signature_of(key, &f[..n - 6]);
        f[n - 6..].copy_from_slice(&sig);
        f
    }

    #[test]
    fn a_timestamp_more_than_a_minute_ahead_is_refused_and_does_not_move_the_stream() {
        let key = SigningKey::from_passphrase("swarm");
        let mut v = Verifier::new(key.clone());
        let now = signing_timestamp_now();
        // 1.2 days ahead: refused.
        let ahead = now + 120 * 864 * 100_000;
        assert_eq!(v.check(&signed_at(&key, ahead)), SignatureCheck::Invalid);
        // The legitimate sender, stamping now, is still taken.
        assert_eq!(v.check(&signed_at(&key, now + 1)), SignatureCheck::Valid);
        // Half a minute ahead is within the bound.
        assert_eq!(
            v.check(&signed_at(&key, now + 30 * 100_000)),
            SignatureCheck::Valid
        );
    }

    #[test]
    fn timestamp_counts_10us_since_2015() {
        let ts = signing_timestamp_now();
        // 2026-01-01 is 11 years (4018 days) after 2015-01-01.
        assert!(ts > 4018 * 86_400 * 100_000, "{ts}");
        assert!(ts < TIMESTAMP_MASK);
    }
}
