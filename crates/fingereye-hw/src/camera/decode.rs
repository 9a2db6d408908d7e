//! MJPEG: decoding frames with zune-jpeg into reused buffers, splitting concatenated-JPEG files
//! at their markers, and writing such files from images (for the fake camera).

use super::CameraError;
use image::RgbImage;
use std::path::Path;
use zune_core::bytestream::ZCursor;
use zune_core::colorspace::ColorSpace;
use zune_core::options::DecoderOptions;
use zune_jpeg::JpegDecoder;

/// Headers claiming more than this many pixels per side are refused by the decoder itself.
const MAX_DIMENSION: usize = 16_384;

/// Why one JPEG frame was not decoded.
#[derive(Debug, thiserror::Error)]
pub enum DecodeError {
    /// zune-jpeg refused the bytes.
    #[error("JPEG: {0}")]
    Jpeg(#[source] zune_jpeg::errors::DecodeErrors),
    /// The frame's size is not the one the device was configured for.
    #[error("frame is {width}×{height}, the camera is configured for {expected_width}×{expected_height}")]
    WrongSize {
        /// The frame's width, px.
        width: u32,
        /// The frame's height, px.
        height: u32,
        /// The configured width, px.
        expected_width: u32,
        /// The configured height, px.
        expected_height: u32,
    },
    /// The frame is empty or larger than the decoder's limit.
    #[error("frame is {width}×{height}, beyond the {max_width}×{max_height} limit")]
    OutOfLimits {
        /// The frame's width, px.
        width: u32,
        /// The frame's height, px.
        height: u32,
        /// The largest accepted width, px.
        max_width: u32,
        /// The largest accepted height, px.
        max_height: u32,
    },
    /// The headers parsed but describe no decodable RGB frame.
    #[error("{0}")]
    Malformed(&'static str),
    /// The driver flagged the buffer as corrupt (or delivered none) before any decoding.
    #[error("driver flagged the buffer as corrupt ({bytes} bytes)")]
    CorruptBuffer {
        /// Bytes the driver said it used.
        bytes: usize,
    },
    /// The decoder panicked on these bytes (caught; the stream goes on).
    #[error("decoder panicked: {0}")]
    Panicked(String),
}

/// Decodes MJPEG frames to RGB, reusing the output image's buffer.
///
/// UVC MJPEG frames often omit their Huffman tables; zune-jpeg supplies the standard ones.
#[derive(Clone, Debug)]
pub struct MjpegDecoder {
    /// Largest accepted width in pixels (larger headers are rejected before allocating).
    max_width: u32,
    /// Largest accepted height in pixels.
    max_height: u32,
    /// When set, a frame of any other size is an error.
    expected: Option<(u32, u32)>,
}

impl Default for MjpegDecoder {
    fn default() -> Self {
        MjpegDecoder {
            max_width: 4096,
            max_height: 4096,
            expected: None,
        }
    }
}

impl MjpegDecoder {
    /// A decoder accepting frames up to `max_width`×`max_height` pixels of any size within.
    pub fn with_limits(max_width: u32, max_height: u32) -> Self {
        MjpegDecoder {
            max_width: max_width.max(1),
            max_height: max_height.max(1),
            expected: None,
        }
    }

    /// A decoder accepting only `width`×`height` frames (what the device was configured for).
    pub fn expecting(width: u32, height: u32) -> Self {
        MjpegDecoder {
            max_width: width.max(1),
            max_height: height.max(1),
            expected: Some((width, height)),
        }
    }

    /// Decodes one JPEG into `image`, resizing it only when the frame size changes.
    ///
    /// A decoder panic on the bytes is caught and reported as [`DecodeError::Panicked`]; `image` is
    /// left at the frame's size with unspecified content on error.
    pub fn decode_into(&self, jpeg: &[u8], image: &mut RgbImage) -> Result<(), DecodeError> {
        // Implementation note: zune-jpeg is fuzzed upstream, but camera bytes come from a USB
        // device, so a decoder panic is caught and reported as a bad frame rather than trusted.
        let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            self.decode_inner(jpeg, image)
        }));
        match result {
            Ok(result) => result,
            Err(panic) => {
                let message = panic
                    .downcast_ref::<&str>()
                    .map(|s| (*s).to_owned())
                    .or_else(|| panic.downcast_ref::<String>().cloned())
                    .unwrap_or_else(|| "unknown panic".to_owned());
                *image = RgbImage::new(0, 0);
                Err(DecodeError::Panicked(message))
            }
        }
    }

    fn decode_inner(&self, jpeg: &[u8], image: &mut RgbImage) -> Result<(), DecodeError> {
        // zune-jpeg's own limit only guards against absurd headers; ours (checked after the
        // headers, before the output is allocated) gives the precise message.
        let options = DecoderOptions::default()
            .jpeg_set_out_colorspace(ColorSpace::RGB)
            .set_max_width(MAX_DIMENSION)
            .set_max_height(MAX_DIMENSION);
        let mut decoder = JpegDecoder::new_with_options(ZCursor::new(jpeg), options);
        decoder.decode_headers().map_err(DecodeError::Jpeg)?;
        let (w, h) = decoder
            .dimensions()
            .ok_or(DecodeError::Malformed("no frame header"))?;
        let (w, h) = (
            u32::try_from(w).map_err(|_| DecodeError::Malformed("width overflows u32"))?,
            u32::try_from(h).map_err(|_| DecodeError::Malformed("height overflows u32"))?,
        );
        if let Some((ew, eh)) = self.expected {
            if (w, h) != (ew, eh) {
                return Err(DecodeError::WrongSize {
                    width: w,
                    height: h,
                    expected_width: ew,
                    expected_height: eh,
                });
            }
        }
        if w > self.max_width || h > self.max_height || w == 0 || h == 0 {
            return Err(DecodeError::OutOfLimits {
                width: w,
                height: h,
                max_width: self.max_width,
                max_height: self.max_height,
            });
        }
        let needed = decoder
            .output_buffer_size()
            .ok_or(DecodeError::Malformed("no output size"))?;
        if needed != (w as usize) * (h as usize) * 3 {
            return Err(DecodeError::Malformed(
                "the decoder's output size is not that of an RGB frame of the header's size",
            ));
        }
        let mut raw = std::mem::take(image).into_raw();
        raw.resize(needed, 0);
        let decoded = decoder.decode_into(&mut raw).map_err(DecodeError::Jpeg);
        *image = RgbImage::from_raw(w, h, raw)
            .ok_or(DecodeError::Malformed("decoded buffer has the wrong size"))?;
        decoded
    }
}

/// Iterator over the complete JPEGs (SOI … EOI) in concatenated-JPEG bytes; skips garbage and a
/// truncated tail.
#[derive(Clone, Debug)]
pub struct MjpegFrames<'a> {
    bytes: &'a [u8],
    pos: usize,
}

/// The complete JPEGs in `bytes` (an `.mjpeg` file: JPEGs back to back), in order.
///
/// Markers are parsed (segment lengths skipped, entropy-coded data scanned for the next marker),
/// so an EOI inside an embedded EXIF thumbnail does not end a frame early; anything that does not
/// parse is skipped up to the next SOI.
pub fn split_mjpeg(bytes: &[u8]) -> MjpegFrames<'_> {
    MjpegFrames { bytes, pos: 0 }
}

impl<'a> Iterator for MjpegFrames<'a> {
    type Item = &'a [u8];

    fn next(&mut self) -> Option<&'a [u8]> {
        loop {
            let start = find_soi(self.bytes, self.pos)?;
            match jpeg_end(self.bytes, start) {
                Some(end) => {
                    self.pos = end;
                    return Some(&self.bytes[start..end]);
                }
                // Not a well-formed JPEG from here: resynchronise on the next SOI.
                None => self.pos = start + 2,
            }
        }
    }
}

fn find_soi(bytes: &[u8], from: usize) -> Option<usize> {
    let tail = bytes.get(from..)?;
    tail.windows(2)
        .position(|w| w == [0xFF, 0xD8])
        .map(|i| from + i)
}

/// The end (one past EOI) of the JPEG whose SOI is at `start`, or `None` if it is malformed or
/// truncated.
fn jpeg_end(bytes: &[u8], start: usize) -> Option<usize> {
    let mut i = start + 2;
    loop {
        // Expect a marker: 0xFF, optional 0xFF fill bytes, then the code.
        if *bytes.get(i)? != 0xFF {
            return None;
        }
        while *bytes.get(i + 1)? == 0xFF {
            i += 1;
        }
        let code = *bytes.get(i + 1)?;
        i += 2;
        match code {
            0xD9 => return Some(i),
            // A second SOI before EOI: this frame is broken.
            0xD8 | 0x00 => return None,
            // Standalone markers: RSTn and TEM.
            0xD0..=0xD7 | 0x01 => continue,
            _ => {
                let hi = *bytes.get(i)? as usize;
                let lo = *bytes.get(i + 1)? as usize;
                let len = (hi << 8) | lo;
                if len < 2 {
                    return None;
                }
                i = i.checked_add(len)?;
                if i > bytes.len() {
                    return None;
                }
                if code == 0xDA {
                    // Entropy-coded data: runs to the next marker that is not a stuffed 0xFF00
                    // or a restart marker.
                    loop {
                        let rel = bytes.get(i..)?.iter().position(|&b| b == 0xFF)?;
                        i += rel;
                        let mut j = i + 1;
                        while *bytes.get(j)? == 0xFF {
                            j += 1;
                        }
                        match bytes[j] {
                            0x00 | 0xD0..=0xD7 => i = j + 1,
                            _ => {
                                i = j - 1;
                                break;
                            }
                        }
                    }
                }
            }
        }
    }
}

/// Reads an `.mjpeg` file (concatenated JPEGs) into its frames' bytes.
pub fn read_mjpeg_file(path: &Path) -> Result<Vec<Vec<u8>>, CameraError> {
    let bytes = std::fs::read(path).map_err(|e| CameraError::io(format!("reading {path:?}"), e))?;
    Ok(split_mjpeg(&bytes).map(<[u8]>::to_vec).collect())
}

/// Encodes one image as a baseline JPEG at `quality` (1–100).
pub fn encode_jpeg(image: &RgbImage, quality: u8) -> Result<Vec<u8>, CameraError> {
    let mut out = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, quality.clamp(1, 100))
        .encode_image(image)
        .map_err(|e| CameraError::io("encoding a JPEG", std::io::Error::other(e)))?;
    Ok(out)
}

/// Writes `images` as an `.mjpeg` file (JPEGs back to back) at `quality` (1–100).
pub fn write_mjpeg_file(path: &Path, images: &[RgbImage], quality: u8) -> Result<(), CameraError> {
    let mut bytes = Vec::new();
    for image in images {
        bytes.extend_from_slice(&encode_jpeg(image, quality)?);
    }
    std::fs::write(path, bytes).map_err(|e| CameraError::io(format!("writing {path:?}"), e))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn test_image(w: u32, h: u32, shade: u8) -> RgbImage {
        RgbImage::from_fn(w, h, |x, y| {
            image::Rgb([
                shade,
                (x * 255 / w.max(1)) as u8,
                (y * 255 / h.max(1)) as u8,
            ])
        })
    }

    #[test]
    fn decode_round_trip_reuses_the_buffer() {
        let jpeg = encode_jpeg(&test_image(64, 48, 200), 95).unwrap();
        let decoder = MjpegDecoder::default();
        let mut out = RgbImage::new(0, 0);
        decoder.decode_into(&jpeg, &mut out).unwrap();
        assert_eq!(out.dimensions(), (64, 48));
        let ptr = out.as_raw().as_ptr();
        decoder.decode_into(&jpeg, &mut out).unwrap();
        assert_eq!(
            out.as_raw().as_ptr(),
            ptr,
            "same-size frames must reuse the buffer"
        );
        let px = out.get_pixel(10, 10)[0];
        assert!(px.abs_diff(200) <= 6, "red channel {px}, want ≈200");
    }

    #[test]
    fn expected_size_is_enforced() {
        let jpeg = encode_jpeg(&test_image(32, 16, 10), 90).unwrap();
        let err = MjpegDecoder::expecting(64, 16)
            .decode_into(&jpeg, &mut RgbImage::new(0, 0))
            .map_err(|e| e.to_string());
        assert_eq!(
            err,
            Err("frame is 32×16, the camera is configured for 64×16".to_owned())
        );
    }

    #[test]
    fn splitter_skips_garbage_and_truncated_tail() {
        let a = encode_jpeg(&test_image(16, 16, 1), 90).unwrap();
        let b = encode_jpeg(&test_image(24, 8, 2), 90).unwrap();
        let mut bytes = b"garbage\xFF\xD8\xFF\x00junk".to_vec();
        bytes.extend_from_slice(&a);
        bytes.extend_from_slice(b"\x00\x01\xFF");
        bytes.extend_from_slice(&b);
        bytes.extend_from_slice(&a[..a.len() / 2]);
        let frames: Vec<&[u8]> = split_mjpeg(&bytes).collect();
        assert_eq!(frames, vec![&a[..], &b[..]]);
    }
}
