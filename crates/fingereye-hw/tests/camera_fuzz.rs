//! Fuzz: the MJPEG splitter and the JPEG decode path never panic, on arbitrary bytes and on
//! valid JPEGs with bytes flipped, inserted or cut off.

use fingereye_hw::camera::{encode_jpeg, split_mjpeg, MjpegDecoder};
use image::{Rgb, RgbImage};
use proptest::prelude::*;
use std::sync::OnceLock;

fn valid_jpeg() -> &'static [u8] {
    static JPEG: OnceLock<Vec<u8>> = OnceLock::new();
    JPEG.get_or_init(|| {
        let image = RgbImage::from_fn(24, 16, |x, y| Rgb([(x * 10) as u8, (y * 15) as u8, 99]));
        encode_jpeg(&image, 85).expect("encoding the fixture")
    })
}

/// Splits and decodes everything in `bytes`; the decoder is limited to small frames so that a
/// header claiming a huge image is rejected before anything is allocated.
fn exercise(bytes: &[u8]) {
    let decoder = MjpegDecoder::with_limits(256, 256);
    let mut image = RgbImage::new(0, 0);
    for frame in split_mjpeg(bytes) {
        assert!(frame.starts_with(&[0xFF, 0xD8]) && frame.ends_with(&[0xFF, 0xD9]));
        let _ = decoder.decode_into(frame, &mut image);
    }
    let _ = decoder.decode_into(bytes, &mut image);
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..2048)) {
        exercise(&bytes);
    }

    #[test]
    fn marker_soup_never_panics(parts in proptest::collection::vec(
        prop_oneof![
            Just(vec![0xFF, 0xD8]), Just(vec![0xFF, 0xD9]), Just(vec![0xFF, 0xDA, 0x00, 0x02]),
            Just(vec![0xFF, 0xC0, 0x00, 0x11]), Just(vec![0xFF, 0x00]), Just(vec![0xFF, 0xFF]),
            Just(vec![0xFF, 0xD0]), proptest::collection::vec(any::<u8>(), 0..16),
        ],
        0..64,
    )) {
        exercise(&parts.concat());
    }

    #[test]
    fn damaged_jpegs_never_panic(
        flips in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 0..12),
        cut in any::<prop::sample::Index>(),
        repeat in 1usize..3,
    ) {
        let mut bytes = valid_jpeg().repeat(repeat);
        for (at, value) in flips {
            let i = at.index(bytes.len());
            bytes[i] = value;
        }
        let keep = cut.index(bytes.len() + 1).max(bytes.len() / 2);
        bytes.truncate(keep);
        exercise(&bytes);
    }
}

#[test]
fn the_valid_fixture_decodes_and_splits() {
    let jpeg = valid_jpeg();
    let two = jpeg.repeat(2);
    assert_eq!(split_mjpeg(&two).count(), 2);
    let mut image = RgbImage::new(0, 0);
    MjpegDecoder::default()
        .decode_into(jpeg, &mut image)
        .unwrap();
    assert_eq!(image.dimensions(), (24, 16));
}
