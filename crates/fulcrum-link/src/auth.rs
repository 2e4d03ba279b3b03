//! Authentication of every frame (the attacks of Bonaci et al., 2015, on Raven II's unprotected
//! teleoperation link: injected, modified and replayed commands): XChaCha20-Poly1305 (RustCrypto's
//! `chacha20poly1305`), keyed from a pairing secret both ends hold.
//!
//! A sealed frame is `[0xF2][nonce: 24 bytes][the frame, encrypted][tag: 16 bytes]`; the first byte
//! is authenticated too. The nonce is random (24 bytes: no two frames under one key share one), so
//! a restarted end needs no state to seal safely. Opening refuses anything whose tag does not verify:
//! a forged, modified or truncated frame, or one sealed under another key. Replays verify (they are
//! authentic) and are caught by the receiver's sequence check.
//!
//! The pairing secret is 32 random bytes written as 64 hexadecimal digits in a file that only its
//! owner may read: [`pair`] makes one, [`Key::load`] refuses one that group or others can read.

use chacha20poly1305::aead::{AeadCore, AeadInPlace, KeyInit, OsRng};
use chacha20poly1305::{Tag, XChaCha20Poly1305, XNonce};

use crate::{FRAME_MAX, Frame};

/// The first byte of a sealed frame.
pub const SEALED_MAGIC: u8 = 0xF2;
/// Nonce length.
pub const NONCE_LEN: usize = 24;
/// Tag length.
pub const TAG_LEN: usize = 16;
/// What sealing adds to a frame.
pub const OVERHEAD: usize = 1 + NONCE_LEN + TAG_LEN;

/// A frame that failed authentication.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("the frame is not authentic (a forged, modified or truncated frame, or another key's)")]
pub struct NotAuthentic;

/// The link's key.
#[derive(Clone)]
pub struct Key(XChaCha20Poly1305);

impl std::fmt::Debug for Key {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Key(..)")
    }
}

/// Writes a new pairing secret to `path`, readable by its owner only; refuses to overwrite.
pub fn pair(path: &std::path::Path) -> Result<(), String> {
    use std::io::Write;
    let key = XChaCha20Poly1305::generate_key(&mut OsRng);
    let hex: String = key.iter().map(|b| format!("{b:02x}")).collect();
    let mut options = std::fs::OpenOptions::new();
    options.write(true).create_new(true);
    #[cfg(unix)]
    std::os::unix::fs::OpenOptionsExt::mode(&mut options, 0o600);
    let mut f = options.open(path).map_err(|e| format!("{}: {e}", path.display()))?;
    writeln!(f, "{hex}").map_err(|e| format!("{}: {e}", path.display()))
}

impl Key {
    /// The key of 32 bytes.
    pub fn from_bytes(bytes: &[u8; 32]) -> Self {
        Self(XChaCha20Poly1305::new(bytes.into()))
    }

    /// Reads a pairing secret, refusing a file that group or others may read, or one that is not
    /// 64 hexadecimal digits.
    pub fn load(path: &std::path::Path) -> Result<Self, String> {
        let shown = path.display();
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let mode = std::fs::metadata(path).map_err(|e| format!("{shown}: {e}"))?.permissions().mode();
            if mode & 0o077 != 0 {
                return Err(format!(
                    "{shown}: the pairing secret is readable by group or others (mode {:o}); make it the owner's only (chmod 600 {shown})",
                    mode & 0o777
                ));
            }
        }
        let text = std::fs::read_to_string(path).map_err(|e| format!("{shown}: {e}"))?;
        let hex = text.trim();
        let digits: Option<Vec<u8>> =
            (0..hex.len()).step_by(2).map(|i| hex.get(i..i + 2).and_then(|d| u8::from_str_radix(d, 16).ok())).collect();
        match digits {
            Some(b) if hex.len() == 64 => Ok(Self::from_bytes(&b.try_into().expect("32 bytes"))),
            _ => Err(format!(
                "{shown}: a pairing secret is 64 hexadecimal digits (fulcrum link pair --out FILE makes one)"
            )),
        }
    }

    /// Seals a frame under a nonce of the caller's (unique under this key).
    pub fn seal_with(&self, frame: &Frame, nonce: &[u8; NONCE_LEN]) -> Frame {
        let plain = frame.as_bytes();
        let mut out = [0u8; FRAME_MAX];
        let n = plain.len();
        assert!(n + OVERHEAD <= FRAME_MAX, "a frame of {n} bytes does not fit sealed");
        out[0] = SEALED_MAGIC;
        out[1..1 + NONCE_LEN].copy_from_slice(nonce);
        out[1 + NONCE_LEN..1 + NONCE_LEN + n].copy_from_slice(plain);
        let tag = self
            .0
            .encrypt_in_place_detached(
                XNonce::from_slice(nonce),
                &[SEALED_MAGIC],
                &mut out[1 + NONCE_LEN..1 + NONCE_LEN + n],
            )
            .expect("a frame is far below the cipher's length limit");
        out[1 + NONCE_LEN + n..n + OVERHEAD].copy_from_slice(&tag);
        Frame::new(&out[..n + OVERHEAD]).expect("fits")
    }

    /// Seals a frame under a random nonce.
    pub fn seal(&self, frame: &Frame) -> Frame {
        let nonce = XChaCha20Poly1305::generate_nonce(&mut OsRng);
        self.seal_with(frame, &nonce.into())
    }

    /// Opens a sealed frame; never panics, whatever the bytes.
    pub fn open(&self, sealed: &[u8]) -> Result<Frame, NotAuthentic> {
        if sealed.len() < OVERHEAD || sealed[0] != SEALED_MAGIC {
            return Err(NotAuthentic);
        }
        let n = sealed.len() - OVERHEAD;
        let mut buf = [0u8; FRAME_MAX];
        buf[..n].copy_from_slice(&sealed[1 + NONCE_LEN..1 + NONCE_LEN + n]);
        let tag = Tag::from_slice(&sealed[1 + NONCE_LEN + n..]);
        self.0
            .decrypt_in_place_detached(
                XNonce::from_slice(&sealed[1..1 + NONCE_LEN]),
                &[SEALED_MAGIC],
                &mut buf[..n],
                tag,
            )
            .map_err(|_| NotAuthentic)?;
        Frame::new(&buf[..n]).ok_or(NotAuthentic)
    }
}
