//! Colour to grey, one rule for every path into the sensor: ITU-R BT.601 luma (what a UVC camera's Y
//! channel carries), Y = 0.299 R + 0.587 G + 0.114 B rounded to the nearest integer, computed exactly in
//! integers. The rig's MJPEG frames, the twin's rendered views, the CLI's image files and the Python
//! bindings' arrays all pass through here, so the same picture gives the same grey values, and so the same
//! reading, wherever it comes from.

use std::path::{Path, PathBuf};

use image::{DynamicImage, GrayImage, RgbImage};

/// Why an image file could not be read as grey.
#[derive(Debug, thiserror::Error)]
pub enum ImageFileError {
    /// Opening or reading the file failed.
    #[error("opening {}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// The file is not an image the decoder reads.
    #[error("decoding {}", path.display())]
    Decode {
        /// The file.
        path: PathBuf,
        /// The decoder's error.
        #[source]
        source: image::ImageError,
    },
}

/// Reads an image file (any format the `image` crate decodes, guessed from its content) as 8-bit grey by
/// [`gray_from_dynamic`]: the one loader of the CLI and the Python bindings.
pub fn load_gray(path: &Path) -> Result<GrayImage, ImageFileError> {
    let io = |source| ImageFileError::Io {
        path: path.to_path_buf(),
        source,
    };
    let img = image::ImageReader::open(path)
        .map_err(io)?
        .with_guessed_format()
        .map_err(io)?
        .decode()
        .map_err(|source| ImageFileError::Decode {
            path: path.to_path_buf(),
            source,
        })?;
    Ok(gray_from_dynamic(&img))
}

/// The BT.601 luma of one RGB pixel, rounded half up.
pub fn luma(r: u8, g: u8, b: u8) -> u8 {
    // 299 + 587 + 114 = 1000, so white stays 255 and the sum stays below 2^18.
    let y = 299 * u32::from(r) + 587 * u32::from(g) + 114 * u32::from(b);
    ((y + 500) / 1000) as u8
}

/// `rgb` as grey into a reused buffer (resized when its size differs).
pub fn rgb_to_gray_into(rgb: &RgbImage, gray: &mut GrayImage) {
    if gray.dimensions() != rgb.dimensions() {
        *gray = GrayImage::new(rgb.width(), rgb.height());
    }
    for (g, p) in gray.iter_mut().zip(rgb.as_raw().chunks_exact(3)) {
        *g = luma(p[0], p[1], p[2]);
    }
}

/// `rgb` as a new grey image.
pub fn rgb_to_gray(rgb: &RgbImage) -> GrayImage {
    let mut gray = GrayImage::new(rgb.width(), rgb.height());
    rgb_to_gray_into(rgb, &mut gray);
    gray
}

/// A decoded image as 8-bit grey: 8-bit grey as it is, anything with colour through [`luma`] (alpha is
/// dropped), 16-bit grey scaled to 8 bits.
pub fn gray_from_dynamic(img: &DynamicImage) -> GrayImage {
    match img {
        DynamicImage::ImageLuma8(g) => g.clone(),
        DynamicImage::ImageLuma16(_)
        | DynamicImage::ImageLumaA8(_)
        | DynamicImage::ImageLumaA16(_) => img.to_luma8(),
        _ => rgb_to_gray(&img.to_rgb8()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn luma_is_bt601_rounded_to_nearest() {
        assert_eq!(luma(0, 0, 0), 0);
        assert_eq!(luma(255, 255, 255), 255);
        // 0.299·255 = 76.245, 0.587·255 = 149.685, 0.114·255 = 29.07.
        assert_eq!(
            (luma(255, 0, 0), luma(0, 255, 0), luma(0, 0, 255)),
            (76, 150, 29)
        );
        // Every grey level maps to itself.
        assert!((0..=255u8).all(|v| luma(v, v, v) == v));
        // Against the real-valued formula on a sweep, ties included (0.299·10 + 0.587·... exact halves
        // round up): never more than half a level off, and exact halves go up.
        for r in (0..=255u8).step_by(5) {
            for g in (0..=255u8).step_by(7) {
                for b in (0..=255u8).step_by(11) {
                    let exact = (299 * r as u32 + 587 * g as u32 + 114 * b as u32) as f64 / 1000.0;
                    let y = luma(r, g, b) as f64;
                    assert!(
                        y - exact <= 0.5 && exact - y < 0.5,
                        "{r} {g} {b}: {y} vs {exact}"
                    );
                }
            }
        }
    }

    #[test]
    fn images_convert_pixel_by_pixel_and_grey_stays_grey() {
        let rgb = RgbImage::from_fn(4, 3, |x, y| {
            image::Rgb([(x * 60) as u8, (y * 100) as u8, 200])
        });
        let g = rgb_to_gray(&rgb);
        for (x, y, p) in g.enumerate_pixels() {
            let c = rgb.get_pixel(x, y).0;
            assert_eq!(p.0[0], luma(c[0], c[1], c[2]));
        }
        let mut reused = GrayImage::new(1, 1);
        rgb_to_gray_into(&rgb, &mut reused);
        assert_eq!(reused, g);
        let grey = GrayImage::from_fn(5, 2, |x, y| image::Luma([(x * 50 + y) as u8]));
        assert_eq!(
            gray_from_dynamic(&DynamicImage::ImageLuma8(grey.clone())),
            grey
        );
        assert_eq!(gray_from_dynamic(&DynamicImage::ImageRgb8(rgb)), g);
    }

    #[test]
    fn files_load_as_the_sensor_greys_them_and_errors_name_the_file() {
        let dir = std::env::temp_dir().join(format!("fe-gray-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        // A colour PNG under a misleading extension: the format comes from the content.
        let rgb = RgbImage::from_fn(5, 3, |x, y| {
            image::Rgb([(40 * x) as u8, (70 * y) as u8, 200])
        });
        let png = dir.join("colour.dat");
        rgb.save_with_format(&png, image::ImageFormat::Png).unwrap();
        assert_eq!(load_gray(&png).unwrap(), rgb_to_gray(&rgb));

        let missing = dir.join("missing.png");
        let err = load_gray(&missing).unwrap_err();
        assert!(matches!(err, ImageFileError::Io { .. }), "{err}");
        assert!(err.to_string().contains("missing.png"), "{err}");

        let garbage = dir.join("garbage.png");
        std::fs::write(&garbage, b"not an image").unwrap();
        let err = load_gray(&garbage).unwrap_err();
        assert!(matches!(err, ImageFileError::Decode { .. }), "{err}");
        assert!(err.to_string().contains("garbage.png"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
