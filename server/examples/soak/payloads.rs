//! The soak benchmark's hostile payloads: the largest image the server accepts (4096 × 2048,
//! 16-bit RGBA, made unique per upload) and an image bomb (a small PNG declaring 8192 × 8192).

/// The largest image the default limits accept, at its most expensive to decode: 16-bit RGBA,
/// 4096 × 2048 px. `salt` goes after the end chunk so each copy is new to the store (and
/// decoded again) while the pixels stay valid.
pub fn largest_png(base: &[u8], salt: u64) -> Vec<u8> {
    let mut bytes = base.to_vec();
    bytes.extend_from_slice(&salt.to_le_bytes());
    bytes
}

pub fn encode_largest() -> Vec<u8> {
    let img = image::ImageBuffer::<image::Rgba<u16>, Vec<u16>>::from_fn(4096, 2048, |x, y| {
        image::Rgba([
            (x * 16) as u16,
            (y * 16) as u16,
            ((x ^ y) * 16) as u16,
            65535,
        ])
    });
    let mut out = Vec::new();
    let encoder = image::codecs::png::PngEncoder::new_with_quality(
        &mut out,
        image::codecs::png::CompressionType::Best,
        image::codecs::png::FilterType::Sub,
    );
    image::ImageEncoder::write_image(
        encoder,
        bytemuck_bytes(img.as_raw()).as_slice(),
        4096,
        2048,
        image::ExtendedColorType::Rgba16,
    )
    .expect("encode");
    out
}

/// 16-bit samples as the encoder takes them: native-endian bytes.
pub fn bytemuck_bytes(samples: &[u16]) -> Vec<u8> {
    samples.iter().flat_map(|v| v.to_ne_bytes()).collect()
}

/// A PNG whose header declares 8192 × 8192 and that holds no pixels.
pub fn bomb() -> Vec<u8> {
    fn crc32(bytes: &[u8]) -> u32 {
        let mut crc = 0xFFFF_FFFFu32;
        for &b in bytes {
            crc ^= u32::from(b);
            for _ in 0..8 {
                crc = if crc & 1 != 0 {
                    (crc >> 1) ^ 0xEDB8_8320
                } else {
                    crc >> 1
                };
            }
        }
        !crc
    }
    let mut ihdr = b"IHDR".to_vec();
    ihdr.extend_from_slice(&8192u32.to_be_bytes());
    ihdr.extend_from_slice(&8192u32.to_be_bytes());
    ihdr.extend_from_slice(&[16, 6, 0, 0, 0]);
    let mut png = b"\x89PNG\r\n\x1a\n".to_vec();
    for chunk in [ihdr, b"IDAT\x78\x9c".to_vec()] {
        png.extend_from_slice(&(chunk.len() as u32 - 4).to_be_bytes());
        png.extend_from_slice(&chunk);
        png.extend_from_slice(&crc32(&chunk).to_be_bytes());
    }
    png
}
