//! MAVLink 2 message signing (<https://mavlink.io/en/guide/message_signing.html>):
//! a 13-byte trailer of link id, 48-bit timestamp (10 µs units since
//! 2015-01-01 00:00 UTC) and the first 6 bytes of
//! SHA-256(key ‖ frame ‖ link id ‖ timestamp).

use std::collections::HashMap;
use std::fmt;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use sha2::{Digest, Sha256};

use super::wire::{IFLAG_SIGNED, SIGNATURE_LEN, STX_V2, V2_HEADER_LEN};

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
    /// Where each incoming stream's last timestamp is persisted (None: in memory
    /// only), loaded with [`StreamStore::load`].
    pub streams: Option<StreamStore>,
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

/// Each incoming stream's last timestamp, persisted in a file so that replay
/// protection survives a restart (the MAVLink signing rules: "the current timestamp
/// must be stored regularly in persistent storage (at least once a minute)", and
/// on start the local timestamp is the larger of the system clock and the stored one).
///
/// The file is text, one stream a line: `LINK SYSID COMPID TIMESTAMP` (timestamp in
/// 10 µs units since 2015-01-01), `#` comments. It is written to a temporary file
/// beside it and renamed over it, so a crash leaves the old or the new file, never
/// half of one.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StreamStore {
    path: PathBuf,
    streams: HashMap<(u8, u8, u8), u64>,
}

/// How often, at most, the stream file is rewritten while frames arrive.
const PERSIST_INTERVAL: Duration = Duration::from_secs(1);

impl StreamStore {
    /// Reads `path` (a missing file is an empty store). A line that does not parse
    /// is an error naming the file and line: replay protection must not silently
    /// start from nothing.
    pub fn load(path: &Path) -> Result<StreamStore, String> {
        let text = match std::fs::read_to_string(path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => String::new(),
            Err(e) => return Err(format!("{}: {e}", path.display())),
        };
        let mut streams = HashMap::new();
        for (i, line) in text.lines().enumerate() {
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let f: Vec<&str> = line.split_whitespace().collect();
            let parsed = (f.len() == 4)
                .then(|| {
                    Some((
                        (f[0].parse().ok()?, f[1].parse().ok()?, f[2].parse().ok()?),
                        f[3].parse::<u64>().ok().filter(|t| *t <= TIMESTAMP_MASK)?,
                    ))
                })
                .flatten();
            match parsed {
                Some((k, ts)) => {
                    streams.insert(k, ts);
                }
                None => {
                    return Err(format!(
                        "{} line {}: `{line}`: expected LINK SYSID COMPID TIMESTAMP (delete the file to start replay protection afresh)",
                        path.display(),
                        i + 1
                    ));
                }
            }
        }
        Ok(StreamStore {
            path: path.to_path_buf(),
            streams,
        })
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The newest timestamp of any stream, 0 if none.
    pub fn newest(&self) -> u64 {
        self.streams.values().copied().max().unwrap_or(0)
    }

    /// Writes the streams atomically (temporary file + rename).
    fn save(&self, streams: &HashMap<(u8, u8, u8), u64>) -> std::io::Result<()> {
        let mut tmp = self.path.clone().into_os_string();
        tmp.push(".tmp");
        let tmp = PathBuf::from(tmp);
        let mut keys: Vec<_> = streams.iter().collect();
        keys.sort();
        let mut text = String::from(
            "# MAVLink signing: each incoming stream's last timestamp (companion replay protection)\n# LINK SYSID COMPID TIMESTAMP(10 us since 2015-01-01)\n",
        );
        for ((l, s, c), ts) in keys {
            text.push_str(&format!("{l} {s} {c} {ts}\n"));
        }
        {
            let mut f = std::fs::File::create(&tmp)?;
            f.write_all(text.as_bytes())?;
            f.sync_all()?;
        }
        std::fs::rename(&tmp, &self.path)
    }
}

/// Checks incoming signatures, with replay protection per stream
/// (link id, system, component).
#[derive(Debug)]
pub struct Verifier {
    key: SigningKey,
    local_timestamp: u64,
    streams: HashMap<(u8, u8, u8), u64>,
    /// A new stream's first timestamp must not be older than this (the newest
    /// persisted at start).
    new_stream_floor: u64,
    store: Option<StreamStore>,
    /// Streams changed since the last write, and when that was.
    dirty: bool,
    saved_at: Option<Instant>,
    save_failed: bool,
}

impl Verifier {
    pub fn new(key: SigningKey) -> Self {
        Verifier {
            key,
            local_timestamp: 0,
            streams: HashMap::new(),
            new_stream_floor: 0,
            store: None,
            dirty: false,
            saved_at: None,
            save_failed: false,
        }
    }

    /// A verifier that starts from the persisted streams and keeps them persisted.
    pub fn with_store(key: SigningKey, store: StreamStore) -> Self {
        let newest = store.newest();
        let mut v = Self::new(key);
        v.local_timestamp = newest;
        v.streams = store.streams.clone();
        v.new_stream_floor = newest;
        v.store = Some(store);
        v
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
            None => ts + NEW_STREAM_MAX_LAG >= self.local_timestamp && ts >= self.new_stream_floor,
        };
        if !fresh {
            return SignatureCheck::Invalid;
        }
        self.streams.insert(stream, ts);
        self.local_timestamp = self.local_timestamp.max(ts);
        self.dirty = true;
        if self
            .saved_at
            .is_none_or(|t| t.elapsed() >= PERSIST_INTERVAL)
        {
            self.persist();
        }
        SignatureCheck::Valid
    }

    /// Writes the streams to the store now, if any changed (also on drop).
    pub fn persist(&mut self) {
        let Some(store) = &self.store else { return };
        if !self.dirty {
            return;
        }
        self.saved_at = Some(Instant::now());
        match store.save(&self.streams) {
            Ok(()) => {
                self.dirty = false;
                self.save_failed = false;
            }
            Err(e) => {
                if !self.save_failed {
                    tracing::warn!(
                        "cannot persist signing timestamps to {}: {e}; replay protection will not survive a restart",
                        store.path.display()
                    );
                }
                self.save_failed = true;
            }
        }
    }
}

impl Drop for Verifier {
    fn drop(&mut self) {
        self.persist();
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
    fn persisted_streams_refuse_a_replay_after_a_restart() {
        let dir = std::env::temp_dir().join(format!("signing-store-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("p.toml.signing");
        let _ = std::fs::remove_file(&path);
        let key = SigningKey::from_passphrase("swarm");
        let now = signing_timestamp_now();
        let captured = signed_at(&key, now);
        {
            let mut v = Verifier::with_store(key.clone(), StreamStore::load(&path).unwrap());
            assert_eq!(v.check(&captured), SignatureCheck::Valid);
            assert_eq!(v.check(&signed_at(&key, now + 5)), SignatureCheck::Valid);
        } // dropped: persisted
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(text.contains(&format!("0 5 1 {}", now + 5)), "{text}");
        assert!(!dir.join("p.toml.signing.tmp").exists());
        // Restarted: the captured frame is a replay.
        let mut v = Verifier::with_store(key.clone(), StreamStore::load(&path).unwrap());
        assert_eq!(v.check(&captured), SignatureCheck::Invalid);
        assert_eq!(v.check(&signed_at(&key, now + 6)), SignatureCheck::Valid);
        // In memory only, the same replay was taken: what the store is for.
        assert_eq!(
            Verifier::new(key.clone()).check(&captured),
            SignatureCheck::Valid
        );
        // A corrupt file is an error naming it and the line.
        std::fs::write(&path, "0 5 1 12\nnot a stream\n").unwrap();
        let e = StreamStore::load(&path).unwrap_err();
        assert!(e.contains("line 2") && e.contains("p.toml.signing"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_new_stream_older_than_the_newest_persisted_timestamp_is_refused() {
        let dir = std::env::temp_dir().join(format!("signing-floor-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("streams");
        let key = SigningKey::from_passphrase("swarm");
        let now = signing_timestamp_now();
        std::fs::write(&path, format!("0 7 1 {now}\n")).unwrap();
        let mut v = Verifier::with_store(key.clone(), StreamStore::load(&path).unwrap());
        // System 5 is a new stream: 10 s older than what system 7 last sent.
        assert_eq!(
            v.check(&signed_at(&key, now - 10 * 100_000)),
            SignatureCheck::Invalid
        );
        assert_eq!(v.check(&signed_at(&key, now + 1)), SignatureCheck::Valid);
        drop(v);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn timestamp_counts_10us_since_2015() {
        let ts = signing_timestamp_now();
        // 2026-01-01 is 11 years (4018 days) after 2015-01-01.
        assert!(ts > 4018 * 86_400 * 100_000, "{ts}");
        assert!(ts < TIMESTAMP_MASK);
    }
}
