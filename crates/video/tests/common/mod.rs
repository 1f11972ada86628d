//! What the video crate's test files share: the moving test scene, encoded as 3D frames.
#![allow(dead_code)] // (each test file uses its part)

use fringecast_codec::{EncodedImage, Encoder, EncoderConfig, FrameLayout, Texture};
use fringecast_core::FringeAxis;
use fringecast_testkit::{phase_map, rig_scaled, sphere_on_plane, texture, T1, T2};

/// `n` frames of a sphere moving across a tilted plane (camera 160×120), encoded with `cfg`;
/// returns the encoder and the images.
pub fn sequence_with(cfg: &EncoderConfig, n: usize) -> (Encoder, Vec<EncodedImage>) {
    let calib = rig_scaled(4);
    let enc = Encoder::new(&calib, cfg).unwrap();
    let (w, h) = (calib.camera.width, calib.camera.height);
    let tex = texture(w, h);
    let images = (0..n)
        .map(|i| {
            let scene =
                sphere_on_plane([-30.0 + 6.0 * i as f64, 5.0, 700.0], 60.0, 780.0, 0.1, 0.05);
            let (phase, _) = phase_map(&calib, &scene);
            let mut img = EncodedImage::default();
            enc.encode(&phase, Texture::Plane(&tex), &mut img).unwrap();
            img
        })
        .collect();
    (enc, images)
}

/// [`sequence_with`] for `layout`, 8-bit samples, periods T1 and T2 along x.
pub fn sequence(layout: FrameLayout, n: usize) -> (Encoder, Vec<EncodedImage>) {
    sequence_with(&EncoderConfig::new(layout, FringeAxis::X, T1, T2), n)
}
