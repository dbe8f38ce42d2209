//! The run key: 32 random bytes a gateway must present in its Hello, kept as 64 hex digits in
//! a file only its owner reads (`RUN_DIR/net.key`, made when the learner is started with
//! `--listen`). Compared in constant time.

use std::io::{Read, Write};
use std::os::unix::fs::OpenOptionsExt;
use std::path::Path;

use crate::frame::KEY_BYTES;

pub type Key = [u8; KEY_BYTES];

#[derive(Debug, thiserror::Error)]
pub enum KeyError {
    #[error("key file {path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("key file {path}: not {} hex digits", KEY_BYTES * 2)]
    Format { path: String },
}

/// 32 bytes from the kernel's random source.
pub fn random_key() -> std::io::Result<Key> {
    let mut k = [0u8; KEY_BYTES];
    std::fs::File::open("/dev/urandom")?.read_exact(&mut k)?;
    Ok(k)
}

/// A random u64 (tokens, nonces).
pub fn random_u64() -> std::io::Result<u64> {
    let mut b = [0u8; 8];
    std::fs::File::open("/dev/urandom")?.read_exact(&mut b)?;
    Ok(u64::from_le_bytes(b))
}

fn hex(k: &Key) -> String {
    k.iter().map(|b| format!("{b:02x}")).collect()
}

/// Writes a new random key to `path` (mode 0600; an existing file is replaced).
pub fn write_new(path: &Path) -> Result<Key, KeyError> {
    let io = |source| KeyError::Io {
        path: path.display().to_string(),
        source,
    };
    let k = random_key().map_err(io)?;
    let _ = std::fs::remove_file(path);
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o600)
        .open(path)
        .map_err(io)?;
    writeln!(f, "{}", hex(&k)).map_err(io)?;
    Ok(k)
}

/// Reads a key file (64 hex digits, surrounding whitespace allowed).
pub fn read(path: &Path) -> Result<Key, KeyError> {
    let text = std::fs::read_to_string(path).map_err(|source| KeyError::Io {
        path: path.display().to_string(),
        source,
    })?;
    parse(text.trim()).ok_or_else(|| KeyError::Format {
        path: path.display().to_string(),
    })
}

fn parse(s: &str) -> Option<Key> {
    if s.len() != KEY_BYTES * 2 || !s.is_ascii() {
        return None;
    }
    let mut k = [0u8; KEY_BYTES];
    for (i, b) in k.iter_mut().enumerate() {
        *b = u8::from_str_radix(&s[2 * i..2 * i + 2], 16).ok()?;
    }
    Some(k)
}

/// Equal keys, in time that does not depend on where they differ.
pub fn same(a: &Key, b: &Key) -> bool {
    let diff = a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y));
    std::hint::black_box(diff) == 0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn written_keys_read_back_and_compare() {
        let dir = std::env::temp_dir().join(format!("uavnes-key-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("net.key");
        let k = write_new(&p).unwrap();
        assert_eq!(read(&p).unwrap(), k);
        use std::os::unix::fs::PermissionsExt;
        assert_eq!(
            std::fs::metadata(&p).unwrap().permissions().mode() & 0o777,
            0o600
        );
        let mut other = k;
        other[31] ^= 1;
        assert!(same(&k, &k) && !same(&k, &other));
        std::fs::write(&p, "abc\n").unwrap();
        assert!(matches!(read(&p), Err(KeyError::Format { .. })));
        std::fs::write(&p, "zz".repeat(32)).unwrap();
        assert!(matches!(read(&p), Err(KeyError::Format { .. })));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
