//! MAVLink 2 message signing (<https://mavlink.io/en/guide/message_signing.html>): a 13-byte
//! signature after the CRC (link id, 48-bit timestamp in 10 us units since 2015-01-01, the first 48
//! bits of SHA-256(secret key, frame up to and including the timestamp)), checked on every frame the
//! vehicle receives and added to every frame it sends once a key is set.

use std::collections::HashMap;

use sha2::{Digest, Sha256};

/// Unix time of 2015-01-01 00:00:00 UTC, s: the signing timestamp's epoch.
const EPOCH_2015_S: u64 = 1_420_070_400;
/// A new stream's first timestamp may lag the newest one seen by at most this, in 10 us units (1 min).
const NEW_STREAM_WINDOW: u64 = 60 * 100_000;
/// Messages PX4 accepts unsigned while signing is required: RADIO_STATUS, ADSB_VEHICLE, COLLISION.
pub const ALLOWED_UNSIGNED: [u32; 3] = [109, 246, 247];
const SIGNED_FLAG: u8 = 0x01;

/// Signing errors.
#[derive(Debug, thiserror::Error)]
pub enum SigningError {
    /// The key file could not be read.
    #[error("reading the signing key {path}: {source}")]
    Read {
        /// The file.
        path: String,
        /// The error.
        #[source]
        source: std::io::Error,
    },
    /// The key file holds neither 32 bytes nor 64 hex digits.
    #[error("signing key {0}: expected 32 bytes or 64 hex digits")]
    BadKey(String),
}

/// Reads a 32-byte secret key: a file of exactly 32 bytes, or of 64 hex digits (whitespace around
/// them ignored).
pub fn read_key(path: &std::path::Path) -> Result<[u8; 32], SigningError> {
    let name = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|source| SigningError::Read {
        path: name.clone(),
        source,
    })?;
    if bytes.len() == 32 {
        let mut k = [0u8; 32];
        k.copy_from_slice(&bytes);
        return Ok(k);
    }
    let text = std::str::from_utf8(&bytes).map_err(|_| SigningError::BadKey(name.clone()))?;
    key_from_hex(text.trim()).ok_or(SigningError::BadKey(name))
}

/// A key of 64 hex digits, if `hex` is one.
fn key_from_hex(hex: &str) -> Option<[u8; 32]> {
    if hex.len() != 64 || !hex.is_ascii() {
        return None;
    }
    let mut k = [0u8; 32];
    for (i, b) in k.iter_mut().enumerate() {
        *b = u8::from_str_radix(&hex[2 * i..2 * i + 2], 16).ok()?;
    }
    Some(k)
}

/// The signing key named on a command line: 64 hex digits (the key itself), or else the path of a
/// key file ([`read_key`]); a file of that name wins over the digits.
///
/// # Errors
/// As [`read_key`].
pub fn parse_key(arg: &str) -> Result<[u8; 32], SigningError> {
    let path = std::path::Path::new(arg);
    match key_from_hex(arg.trim()) {
        Some(k) if !path.exists() => Ok(k),
        _ => read_key(path),
    }
}

/// The signing timestamp for a Unix time in microseconds.
pub fn timestamp_for_unix_us(unix_us: u64) -> u64 {
    unix_us.saturating_sub(EPOCH_2015_S * 1_000_000) / 10
}

fn now_timestamp() -> u64 {
    let us = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_micros() as u64);
    timestamp_for_unix_us(us)
}

/// What a received frame is, as far as signing goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Signed with the key, timestamp in order: act on it.
    Signed,
    /// Unsigned, and unsigned frames are accepted (signing not required, or an allowed message).
    Unsigned,
    /// Refused: unsigned while signing is required, a bad signature, or a replayed / stale timestamp.
    Rejected,
}

/// The signing state of the vehicle: the key, the policy, the timestamps.
#[derive(Debug, Clone)]
pub struct Signing {
    key: Option<[u8; 32]>,
    require: bool,
    link_id: u8,
    /// The newest timestamp seen or sent, 10 us units since 2015.
    timestamp: u64,
    streams: HashMap<(u8, u8, u8), u64>,
    /// Frames refused.
    pub rejected: u64,
}

impl Signing {
    /// `key`: the secret key (None: none yet, e.g. until SETUP_SIGNING); `require`: refuse what is
    /// not signed with it (except [`ALLOWED_UNSIGNED`]).
    pub fn new(key: Option<[u8; 32]>, require: bool) -> Self {
        Self {
            key: key.filter(|k| k.iter().any(|b| *b != 0)),
            require,
            link_id: 0,
            timestamp: 0,
            streams: HashMap::new(),
            rejected: 0,
        }
    }

    /// Whether a key is set (outgoing frames are then signed).
    pub fn active(&self) -> bool {
        self.key.is_some()
    }

    /// Whether unsigned frames are refused.
    pub fn required(&self) -> bool {
        self.require
    }

    /// SETUP_SIGNING: a new key and initial timestamp (an all-zero key turns signing off).
    pub fn set_key(&mut self, key: [u8; 32], initial_timestamp: u64) {
        self.key = key.iter().any(|b| *b != 0).then_some(key);
        self.timestamp = self.timestamp.max(initial_timestamp);
        self.streams.clear();
    }

    fn signature(key: &[u8; 32], signed_part: &[u8]) -> [u8; 6] {
        let mut h = Sha256::new();
        h.update(key);
        h.update(signed_part);
        let d = h.finalize();
        let mut s = [0u8; 6];
        s.copy_from_slice(&d[..6]);
        s
    }

    /// Checks one complete frame (`frame`: STX to the end, as received) with message id `msgid`.
    pub fn verify(&mut self, frame: &[u8], msgid: u32) -> Verdict {
        let signed = frame.len() > 10 && frame[0] == 0xFD && frame[2] & SIGNED_FLAG != 0;
        let verdict = if !signed {
            if !self.require || ALLOWED_UNSIGNED.contains(&msgid) {
                Verdict::Unsigned
            } else {
                Verdict::Rejected
            }
        } else {
            self.verify_signed(frame)
        };
        if verdict == Verdict::Rejected {
            self.rejected += 1;
        }
        verdict
    }

    fn verify_signed(&mut self, frame: &[u8]) -> Verdict {
        let Some(key) = self.key else {
            // Signed, but we have no key: acceptable only where unsigned frames are.
            return if self.require {
                Verdict::Rejected
            } else {
                Verdict::Unsigned
            };
        };
        if frame.len() < 10 + 2 + 13 {
            return Verdict::Rejected;
        }
        let n = frame.len();
        let (signed_part, sig) = frame.split_at(n - 6);
        if Self::signature(&key, signed_part) != sig {
            return Verdict::Rejected;
        }
        let link_id = frame[n - 13];
        let mut ts = [0u8; 8];
        ts[..6].copy_from_slice(&frame[n - 12..n - 6]);
        let ts = u64::from_le_bytes(ts);
        let stream = (link_id, frame[5], frame[6]);
        self.timestamp = self.timestamp.max(now_timestamp());
        match self.streams.get(&stream) {
            Some(last) if ts <= *last => return Verdict::Rejected, // a replay
            None if ts + NEW_STREAM_WINDOW < self.timestamp => return Verdict::Rejected, // stale
            _ => {}
        }
        self.streams.insert(stream, ts);
        self.timestamp = self.timestamp.max(ts);
        Verdict::Signed
    }

    /// Signs an encoded MAVLink 2 frame in place (sets the signed flag, recomputes the CRC with
    /// `extra_crc`, appends link id, timestamp and signature). Does nothing without a key or for a
    /// frame that is not MAVLink 2.
    pub fn sign(&mut self, frame: &mut Vec<u8>, extra_crc: u8) {
        let Some(key) = self.key else { return };
        if frame.len() < 12 || frame[0] != 0xFD || frame[2] & SIGNED_FLAG != 0 {
            return;
        }
        let len = 10 + frame[1] as usize;
        if frame.len() != len + 2 {
            return;
        }
        frame[2] |= SIGNED_FLAG;
        let crc = mavlink::calculate_crc(&frame[1..len], extra_crc);
        frame[len..len + 2].copy_from_slice(&crc.to_le_bytes());
        self.timestamp = (self.timestamp + 1).max(now_timestamp());
        frame.push(self.link_id);
        frame.extend_from_slice(&self.timestamp.to_le_bytes()[..6]);
        let sig = Self::signature(&key, frame);
        frame.extend_from_slice(&sig);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::codec;
    use mavlink::MavHeader;
    use mavlink::Message;
    use mavlink::dialects::common::*;

    fn frame() -> (Vec<u8>, u8) {
        let msg = MavMessage::PING(PING_DATA {
            time_usec: 1,
            seq: 2,
            target_system: 0,
            target_component: 0,
        });
        let mut b = Vec::new();
        codec::encode(MavHeader::default(), &msg, &mut b);
        (b, MavMessage::extra_crc(4))
    }

    #[test]
    fn signed_frames_verify_and_replays_bad_keys_and_unsigned_are_refused() {
        let key = [7u8; 32];
        let mut tx = Signing::new(Some(key), true);
        let mut rx = Signing::new(Some(key), true);
        let (mut f, crc) = frame();
        let unsigned = f.clone();
        tx.sign(&mut f, crc);
        assert_eq!(f.len(), unsigned.len() + 13);
        // It still parses as a frame (the CRC covers the new flag).
        let mut out = Vec::new();
        assert_eq!(codec::parse_datagram(&f, &mut out).ok, 1);
        assert_eq!(rx.verify(&f, 4), Verdict::Signed);
        assert_eq!(rx.verify(&f, 4), Verdict::Rejected, "a replay");
        assert_eq!(rx.verify(&unsigned, 4), Verdict::Rejected);
        assert_eq!(rx.verify(&unsigned, 109), Verdict::Unsigned, "RADIO_STATUS");
        let mut other = Signing::new(Some([9u8; 32]), true);
        let (mut g, _) = frame();
        other.sign(&mut g, crc);
        assert_eq!(rx.verify(&g, 4), Verdict::Rejected, "wrong key");
        let (mut z, _) = frame();
        tx.sign(&mut z, crc);
        let n = z.len();
        z[n - 6..].fill(0);
        assert_eq!(rx.verify(&z, 4), Verdict::Rejected, "zeroed signature");
        assert_eq!(rx.rejected, 4);
        // Not required: unsigned is fine, and a good signature still is.
        let mut lax = Signing::new(Some(key), false);
        assert_eq!(lax.verify(&unsigned, 4), Verdict::Unsigned);
    }

    #[test]
    fn a_stale_new_stream_is_refused() {
        let key = [3u8; 32];
        let mut tx = Signing::new(Some(key), true);
        let (mut f, crc) = frame();
        tx.sign(&mut f, crc);
        // Rewrite the timestamp to two minutes ago and re-sign by hand.
        let n = f.len();
        let old = now_timestamp() - 2 * NEW_STREAM_WINDOW;
        f[n - 12..n - 6].copy_from_slice(&old.to_le_bytes()[..6]);
        let sig = Signing::signature(&key, &f[..n - 6]);
        f[n - 6..].copy_from_slice(&sig);
        let mut rx = Signing::new(Some(key), true);
        assert_eq!(rx.verify(&f, 4), Verdict::Rejected);
    }

    #[test]
    fn key_files_hold_32_bytes_or_64_hex_digits() {
        let dir = std::env::temp_dir().join(format!("gustpilot-key-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let raw = dir.join("raw");
        std::fs::write(&raw, [5u8; 32]).unwrap();
        assert_eq!(read_key(&raw).unwrap(), [5u8; 32]);
        let hex = dir.join("hex");
        std::fs::write(&hex, format!("{}\n", "0a".repeat(32))).unwrap();
        assert_eq!(read_key(&hex).unwrap(), [10u8; 32]);
        let bad = dir.join("bad");
        std::fs::write(&bad, "nope").unwrap();
        assert!(matches!(read_key(&bad), Err(SigningError::BadKey(_))));
        // On the command line: the hex key itself, or a file's path.
        assert_eq!(parse_key(&"0b".repeat(32)).unwrap(), [11u8; 32]);
        assert_eq!(parse_key(&hex.display().to_string()).unwrap(), [10u8; 32]);
        assert!(matches!(
            parse_key(&"zz".repeat(32)),
            Err(SigningError::Read { .. })
        ));
        assert!(matches!(
            parse_key(&bad.display().to_string()),
            Err(SigningError::BadKey(_))
        ));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
