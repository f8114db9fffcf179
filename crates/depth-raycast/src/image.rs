//! Writing depth frames as images a person can look at: binary PGM (P5, 8 or 16 bit) and
//! grayscale PNG (8 bit, stored deflate blocks, so no compression crate is needed).
//!
//! Values are mapped linearly from `[0, max]` to black..white (near is dark), clamped; NaN maps
//! to white.

use std::io::Write;

use crate::error::RaycastError;

fn check(width: usize, height: usize, depth: &[f32], max: f32) -> Result<(), RaycastError> {
    if width == 0 || height == 0 {
        return Err(RaycastError::BadResolution { width, height });
    }
    if depth.len() != width * height {
        return Err(RaycastError::BufferSize {
            expected: width * height,
            got: depth.len(),
        });
    }
    if !(max.is_finite() && max > 0.0) {
        return Err(RaycastError::OutOfRange {
            what: "image max value",
            requirement: "finite and > 0",
            value: f64::from(max),
        });
    }
    Ok(())
}

fn level(v: f32, max: f32, top: f32) -> f32 {
    if v.is_nan() {
        top
    } else {
        ((v / max).clamp(0.0, 1.0) * top).round()
    }
}

/// Converts a frame to 8-bit gray levels (`0` at distance 0, `255` at `max`).
pub fn to_gray8(
    width: usize,
    height: usize,
    depth: &[f32],
    max: f32,
) -> Result<Vec<u8>, RaycastError> {
    check(width, height, depth, max)?;
    Ok(depth.iter().map(|&v| level(v, max, 255.0) as u8).collect())
}

/// Writes an 8-bit binary PGM (P5).
pub fn write_pgm<W: Write>(
    mut w: W,
    width: usize,
    height: usize,
    depth: &[f32],
    max: f32,
) -> Result<(), RaycastError> {
    let px = to_gray8(width, height, depth, max)?;
    write!(w, "P5\n{width} {height}\n255\n")?;
    w.write_all(&px)?;
    Ok(())
}

/// Writes a 16-bit binary PGM (P5, big-endian samples, maxval 65535).
pub fn write_pgm16<W: Write>(
    mut w: W,
    width: usize,
    height: usize,
    depth: &[f32],
    max: f32,
) -> Result<(), RaycastError> {
    check(width, height, depth, max)?;
    write!(w, "P5\n{width} {height}\n65535\n")?;
    let mut buf = Vec::with_capacity(depth.len() * 2);
    for &v in depth {
        buf.extend_from_slice(&(level(v, max, 65535.0) as u16).to_be_bytes());
    }
    w.write_all(&buf)?;
    Ok(())
}

fn crc32(data: &[u8], mut crc: u32) -> u32 {
    crc = !crc;
    for &b in data {
        crc ^= u32::from(b);
        for _ in 0..8 {
            crc = if crc & 1 == 1 {
                (crc >> 1) ^ 0xEDB8_8320
            } else {
                crc >> 1
            };
        }
    }
    !crc
}

fn chunk(out: &mut Vec<u8>, kind: [u8; 4], data: &[u8]) {
    out.extend_from_slice(&(data.len() as u32).to_be_bytes());
    let start = out.len();
    out.extend_from_slice(&kind);
    out.extend_from_slice(data);
    let crc = crc32(&out[start..], 0);
    out.extend_from_slice(&crc.to_be_bytes());
}

/// Encodes an 8-bit grayscale PNG of the frame (see [`to_gray8`] for the mapping).
pub fn encode_png(
    width: usize,
    height: usize,
    depth: &[f32],
    max: f32,
) -> Result<Vec<u8>, RaycastError> {
    let px = to_gray8(width, height, depth, max)?;
    // Raw scanlines, each prefixed by filter type 0.
    let mut raw = Vec::with_capacity(height * (width + 1));
    for row in px.chunks(width) {
        raw.push(0);
        raw.extend_from_slice(row);
    }
    // zlib stream of stored (uncompressed) deflate blocks.
    let mut z = vec![0x78, 0x01];
    let blocks: Vec<&[u8]> = raw.chunks(65535).collect();
    for (i, b) in blocks.iter().enumerate() {
        z.push(u8::from(i + 1 == blocks.len()));
        let n = b.len() as u16;
        z.extend_from_slice(&n.to_le_bytes());
        z.extend_from_slice(&(!n).to_le_bytes());
        z.extend_from_slice(b);
    }
    let (mut a, mut b) = (1u32, 0u32);
    for &x in &raw {
        a = (a + u32::from(x)) % 65521;
        b = (b + a) % 65521;
    }
    z.extend_from_slice(&((b << 16) | a).to_be_bytes());
    let mut out = vec![0x89, b'P', b'N', b'G', b'\r', b'\n', 0x1a, b'\n'];
    let mut ihdr = Vec::with_capacity(13);
    ihdr.extend_from_slice(&(width as u32).to_be_bytes());
    ihdr.extend_from_slice(&(height as u32).to_be_bytes());
    ihdr.extend_from_slice(&[8, 0, 0, 0, 0]);
    chunk(&mut out, *b"IHDR", &ihdr);
    chunk(&mut out, *b"IDAT", &z);
    chunk(&mut out, *b"IEND", &[]);
    Ok(out)
}

/// Writes an 8-bit grayscale PNG.
pub fn write_png<W: Write>(
    mut w: W,
    width: usize,
    height: usize,
    depth: &[f32],
    max: f32,
) -> Result<(), RaycastError> {
    w.write_all(&encode_png(width, height, depth, max)?)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc_matches_known_value() {
        // CRC-32 of "123456789" is 0xCBF43926 (the standard check value).
        assert_eq!(crc32(b"123456789", 0), 0xCBF4_3926);
    }

    #[test]
    fn pgm_header_and_levels() {
        let mut buf = Vec::new();
        write_pgm(&mut buf, 2, 1, &[0.0, 1.0], 1.0).unwrap();
        assert_eq!(&buf[..], b"P5\n2 1\n255\n\x00\xff");
        let mut buf = Vec::new();
        write_pgm16(&mut buf, 1, 1, &[0.5], 1.0).unwrap();
        assert_eq!(&buf[buf.len() - 2..], &32768u16.to_be_bytes());
    }

    #[test]
    fn png_structure() {
        let png = encode_png(3, 2, &[0.0, 0.5, 1.0, f32::NAN, 2.0, -1.0], 1.0).unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
        assert_eq!(&png[12..16], b"IHDR");
        assert_eq!(&png[png.len() - 8..png.len() - 4], b"IEND");
        // The stored block carries the raw scanlines verbatim.
        let raw = [0u8, 0, 128, 255, 0, 255, 255, 0];
        assert!(png.windows(raw.len()).any(|w| w == raw));
    }

    #[test]
    fn bad_sizes_are_errors() {
        assert!(write_pgm(Vec::new(), 2, 2, &[0.0; 3], 1.0).is_err());
        assert!(encode_png(0, 2, &[], 1.0).is_err());
        assert!(to_gray8(1, 1, &[0.0], f32::NAN).is_err());
    }
}
