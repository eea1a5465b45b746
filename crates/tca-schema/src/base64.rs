//! Standard base64 (RFC 4648, with padding), the encoding JSON messages use
//! for `bytes` fields.

const ALPHABET: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";

/// Text that is not padded standard base64.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Base64Error {
    /// Length not a multiple of four.
    #[error("base64 text of length {0} is not a multiple of 4")]
    Length(usize),
    /// A byte outside the alphabet, or padding in the wrong place.
    #[error("invalid base64 byte {byte:#04x} at offset {offset}")]
    Byte {
        /// The offending byte.
        byte: u8,
        /// Its offset in the text.
        offset: usize,
    },
}

/// Appends the base64 encoding of `data` to `out`.
pub fn encode_base64(data: &[u8], out: &mut Vec<u8>) {
    out.reserve(data.len().div_ceil(3) * 4);
    let mut chunks = data.chunks_exact(3);
    for c in &mut chunks {
        let n = u32::from(c[0]) << 16 | u32::from(c[1]) << 8 | u32::from(c[2]);
        out.extend_from_slice(&[
            ALPHABET[(n >> 18) as usize & 63],
            ALPHABET[(n >> 12) as usize & 63],
            ALPHABET[(n >> 6) as usize & 63],
            ALPHABET[n as usize & 63],
        ]);
    }
    match *chunks.remainder() {
        [a] => {
            let n = u32::from(a) << 16;
            out.extend_from_slice(&[
                ALPHABET[(n >> 18) as usize & 63],
                ALPHABET[(n >> 12) as usize & 63],
                b'=',
                b'=',
            ]);
        }
        [a, b] => {
            let n = u32::from(a) << 16 | u32::from(b) << 8;
            out.extend_from_slice(&[
                ALPHABET[(n >> 18) as usize & 63],
                ALPHABET[(n >> 12) as usize & 63],
                ALPHABET[(n >> 6) as usize & 63],
                b'=',
            ]);
        }
        _ => {}
    }
}

fn value(byte: u8, offset: usize) -> Result<u32, Base64Error> {
    Ok(match byte {
        b'A'..=b'Z' => byte - b'A',
        b'a'..=b'z' => byte - b'a' + 26,
        b'0'..=b'9' => byte - b'0' + 52,
        b'+' => 62,
        b'/' => 63,
        _ => return Err(Base64Error::Byte { byte, offset }),
    } as u32)
}

/// Decodes padded standard base64 into `out` (cleared first).
pub fn decode_base64(text: &[u8], out: &mut Vec<u8>) -> Result<(), Base64Error> {
    out.clear();
    if !text.len().is_multiple_of(4) {
        return Err(Base64Error::Length(text.len()));
    }
    out.reserve(text.len() / 4 * 3);
    let quads = text.len() / 4;
    for (q, c) in text.chunks_exact(4).enumerate() {
        let at = q * 4;
        let last = q + 1 == quads;
        let pad = if last {
            c.iter().rev().take_while(|&&b| b == b'=').count()
        } else {
            0
        };
        if pad > 2 {
            return Err(Base64Error::Byte {
                byte: b'=',
                offset: at + 1,
            });
        }
        let mut n = 0u32;
        for (j, &b) in c[..4 - pad].iter().enumerate() {
            n |= value(b, at + j)? << (18 - 6 * j);
        }
        let bytes = [(n >> 16) as u8, (n >> 8) as u8, n as u8];
        out.extend_from_slice(&bytes[..3 - pad]);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rfc4648_vectors() {
        let cases: [(&[u8], &str); 7] = [
            (b"", ""),
            (b"f", "Zg=="),
            (b"fo", "Zm8="),
            (b"foo", "Zm9v"),
            (b"foob", "Zm9vYg=="),
            (b"fooba", "Zm9vYmE="),
            (b"foobar", "Zm9vYmFy"),
        ];
        for (raw, text) in cases {
            let mut out = Vec::new();
            encode_base64(raw, &mut out);
            assert_eq!(out, text.as_bytes());
            decode_base64(text.as_bytes(), &mut out).unwrap();
            assert_eq!(out, raw);
        }
    }

    #[test]
    fn all_bytes_round_trip() {
        let raw: Vec<u8> = (0..=255).chain((0..=255).rev()).collect();
        let (mut text, mut back) = (Vec::new(), Vec::new());
        encode_base64(&raw, &mut text);
        decode_base64(&text, &mut back).unwrap();
        assert_eq!(back, raw);
    }

    #[test]
    fn bad_text_is_rejected() {
        let mut out = Vec::new();
        assert_eq!(decode_base64(b"abc", &mut out), Err(Base64Error::Length(3)));
        assert!(matches!(
            decode_base64(b"ab!d", &mut out),
            Err(Base64Error::Byte { offset: 2, .. })
        ));
        assert!(decode_base64(b"Zg==Zm8=", &mut out).is_err());
        assert!(decode_base64(b"Z===", &mut out).is_err());
    }
}
