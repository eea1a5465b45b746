//! A small PNG writer for the space-time image: greyscale at 1 or 8 bits a
//! pixel, rows unfiltered, one IDAT chunk of stored (uncompressed) deflate
//! blocks. The recording's chunk compression does the compressing: zstd
//! packs these rows smaller than deflate inside the PNG would, at a
//! fraction of the time (see crates/tca-record/BENCH.md). Every buffer
//! lives as long as the writer, so writing an image allocates nothing once
//! they have grown to size.

/// The PNG signature.
const SIGNATURE: [u8; 8] = [0x89, b'P', b'N', b'G', b'\r', b'\n', 0x1a, b'\n'];
/// The largest stored deflate block.
const STORED_BLOCK: usize = u16::MAX as usize;

/// Writes greyscale PNGs into a caller's buffer.
#[derive(Default)]
pub(crate) struct PngWriter {
    /// Filter bytes and rows, the content of the zlib stream.
    scan: Vec<u8>,
}

impl PngWriter {
    /// Appends to `out` a PNG `width` pixels wide of the 8-bit grey
    /// `pixels`, row after row (a whole number of rows, at least one). At
    /// `depth` 1 a pixel is black if its value is below 128, else white;
    /// at any other depth the image is 8-bit grey.
    pub(crate) fn write(&mut self, out: &mut Vec<u8>, width: u32, depth: u8, pixels: &[u8]) {
        let w = width as usize;
        let height = pixels.len().checked_div(w).unwrap_or(0);
        let depth = if depth == 1 { 1 } else { 8 };
        self.scan.clear();
        for row in pixels.chunks_exact(w.max(1)) {
            // Filter type 0: the row as it is.
            self.scan.push(0);
            if depth == 1 {
                for byte in row.chunks(8) {
                    let bits = byte
                        .iter()
                        .enumerate()
                        .fold(0u8, |b, (i, &p)| b | (u8::from(p >= 128) << (7 - i)));
                    self.scan.push(bits);
                }
            } else {
                self.scan.extend_from_slice(row);
            }
        }

        out.extend_from_slice(&SIGNATURE);
        let mut ihdr = [0u8; 13];
        ihdr[..4].copy_from_slice(&width.to_be_bytes());
        ihdr[4..8].copy_from_slice(&(height as u32).to_be_bytes());
        // Bit depth; colour type 0 (grey), compression, filter method and
        // interlace all 0.
        ihdr[8] = depth;
        chunk(out, b"IHDR", |o| o.extend_from_slice(&ihdr));
        let scan = &self.scan;
        chunk(out, b"IDAT", |o| zlib_stored(scan, o));
        chunk(out, b"IEND", |_| {});
    }
}

/// Appends a PNG chunk whose data `fill` appends: length, type, data, CRC.
fn chunk(out: &mut Vec<u8>, kind: &[u8; 4], fill: impl FnOnce(&mut Vec<u8>)) {
    let at = out.len();
    out.extend_from_slice(&[0; 4]);
    out.extend_from_slice(kind);
    fill(out);
    let len = (out.len() - at - 8) as u32;
    out[at..at + 4].copy_from_slice(&len.to_be_bytes());
    let crc = crc32(&out[at + 4..]);
    out.extend_from_slice(&crc.to_be_bytes());
}

/// A zlib stream of stored (uncompressed) deflate blocks.
fn zlib_stored(data: &[u8], out: &mut Vec<u8>) {
    // CMF: deflate with a 32 KiB window; FLG: no dictionary, check bits.
    out.extend_from_slice(&[0x78, 0x01]);
    let mut blocks = data.chunks(STORED_BLOCK).peekable();
    while let Some(block) = blocks.next() {
        let last = u8::from(blocks.peek().is_none());
        let len = block.len() as u16;
        out.push(last);
        out.extend_from_slice(&len.to_le_bytes());
        out.extend_from_slice(&(!len).to_le_bytes());
        out.extend_from_slice(block);
    }
    out.extend_from_slice(&adler32(data).to_be_bytes());
}

/// CRC-32 (ISO 3309, as PNG uses it).
pub(crate) fn crc32(data: &[u8]) -> u32 {
    const TABLE: [u32; 256] = {
        let mut t = [0u32; 256];
        let mut n = 0;
        while n < 256 {
            let mut c = n as u32;
            let mut k = 0;
            while k < 8 {
                c = if c & 1 != 0 {
                    0xedb8_8320 ^ (c >> 1)
                } else {
                    c >> 1
                };
                k += 1;
            }
            t[n] = c;
            n += 1;
        }
        t
    };
    !data.iter().fold(!0u32, |c, &b| {
        TABLE[((c ^ u32::from(b)) & 0xff) as usize] ^ (c >> 8)
    })
}

/// Adler-32, the checksum of a zlib stream.
fn adler32(data: &[u8]) -> u32 {
    const MOD: u32 = 65521;
    let (mut a, mut b) = (1u32, 0u32);
    // 5552 bytes is the most that cannot overflow b before the modulo.
    for piece in data.chunks(5552) {
        for &x in piece {
            a += u32::from(x);
            b += a;
        }
        a %= MOD;
        b %= MOD;
    }
    (b << 16) | a
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn checksums_match_their_references() {
        // The check values of the CRC-32 and Adler-32 definitions.
        assert_eq!(crc32(b"123456789"), 0xcbf4_3926);
        assert_eq!(adler32(b"Wikipedia"), 0x11e6_0398);
        assert_eq!(adler32(&[]), 1);
    }

    /// Decodes with the `png` crate, expanded to 8-bit grey.
    fn decode(data: &[u8]) -> (u32, u32, Vec<u8>) {
        let mut d = png::Decoder::new(std::io::Cursor::new(data));
        d.set_transformations(png::Transformations::EXPAND);
        let mut r = d.read_info().unwrap();
        let mut px = vec![0; r.output_buffer_size().unwrap()];
        let f = r.next_frame(&mut px).unwrap();
        assert_eq!(
            (f.color_type, f.bit_depth),
            (png::ColorType::Grayscale, png::BitDepth::Eight)
        );
        px.truncate(f.buffer_size());
        (f.width, f.height, px)
    }

    #[test]
    fn images_decode_with_an_independent_decoder() {
        // 301 pixels: the last byte of a 1-bit row is partly padding; 300
        // rows of 301 bytes need two stored blocks.
        let (w, h) = (301u32, 300usize);
        let grey: Vec<u8> = (0..w as usize * h).map(|i| (i * 7 % 251) as u8).collect();
        let binary: Vec<u8> = grey
            .iter()
            .map(|&p| if p < 128 { 0 } else { 255 })
            .collect();
        let mut png = PngWriter::default();
        let mut out = vec![1, 2, 3];
        png.write(&mut out, w, 8, &grey);
        assert_eq!(out[..3], [1, 2, 3], "appended, not replaced");
        assert_eq!(decode(&out[3..]), (w, h as u32, grey.clone()));
        // The same writer again, at 1 bit: nothing left over.
        let mut out = Vec::new();
        png.write(&mut out, w, 1, &grey);
        assert_eq!(decode(&out), (w, h as u32, binary));
        // One row of 8 pixels at 1 bit: one byte a row.
        let mut out = Vec::new();
        png.write(&mut out, 8, 1, &[0, 255, 0, 0, 255, 255, 0, 255]);
        assert_eq!(decode(&out), (8, 1, vec![0, 255, 0, 0, 255, 255, 0, 255]));
    }
}
