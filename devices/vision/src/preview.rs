//! Camera previews for the console (`#cameras`): an image downscaled to
//! [`PREVIEW_WIDTH_PX`], the segmented centerline drawn over it and the port
//! marked, JPEG-encoded (base64, for the JSON stream).

use base64::Engine;
use opencv::core::{Mat, Point, Scalar, Size, Vector};
use opencv::prelude::*;
use opencv::{imgcodecs, imgproc};

/// Width of a preview, px: a sixth of the rig's 1920 px images is enough
/// to see the segmentation follow the catheter, at a few kB per image.
pub const PREVIEW_WIDTH_PX: i32 = 320;

/// A camera sensor makes previews every this much frame time, s.
pub const PREVIEW_EVERY_S: f64 = 2.0;

/// When the next previews are due (every [`PREVIEW_EVERY_S`] of frame time;
/// a clock that goes back, a looped file, starts again).
#[derive(Debug, Default, Clone, Copy)]
pub struct PreviewClock {
    last_t_s: Option<f64>,
}

impl PreviewClock {
    /// Whether the frame at `t_s` gets previews (and if so, counts it).
    pub fn due(&mut self, t_s: f64) -> bool {
        let due = self
            .last_t_s
            .is_none_or(|last| t_s - last >= PREVIEW_EVERY_S || t_s < last);
        if due {
            self.last_t_s = Some(t_s);
        }
        due
    }
}

/// JPEG quality of a preview (0-100).
const JPEG_QUALITY: i32 = 60;

/// `image` (gray or BGR) downscaled, with `path_px` (full-image pixels, port
/// first) drawn in green and `port_px` circled in orange.
pub fn preview(
    camera: &str,
    t_s: f64,
    image: &Mat,
    path_px: &[[f64; 2]],
    port_px: [f64; 2],
) -> opencv::Result<protocol::CameraPreview> {
    let scale = f64::from(PREVIEW_WIDTH_PX) / f64::from(image.cols().max(1));
    let size = Size::new(
        PREVIEW_WIDTH_PX,
        ((f64::from(image.rows()) * scale).round() as i32).max(1),
    );
    let mut small = Mat::default();
    imgproc::resize(image, &mut small, size, 0.0, 0.0, imgproc::INTER_AREA)?;
    let mut color = Mat::default();
    if small.channels() == 1 {
        imgproc::cvt_color(&small, &mut color, imgproc::COLOR_GRAY2BGR, 0)?;
    } else {
        color = small;
    }
    let to_px =
        |p: &[f64; 2]| Point::new((p[0] * scale).round() as i32, (p[1] * scale).round() as i32);
    let mut lines = Vector::<Vector<Point>>::new();
    lines.push(path_px.iter().map(to_px).collect());
    imgproc::polylines(
        &mut color,
        &lines,
        false,
        Scalar::new(60.0, 220.0, 60.0, 0.0),
        2,
        imgproc::LINE_AA,
        0,
    )?;
    imgproc::circle(
        &mut color,
        to_px(&port_px),
        4,
        Scalar::new(0.0, 160.0, 255.0, 0.0),
        1,
        imgproc::LINE_AA,
        0,
    )?;
    let mut jpeg = Vector::<u8>::new();
    let params = Vector::<i32>::from_slice(&[imgcodecs::IMWRITE_JPEG_QUALITY, JPEG_QUALITY]);
    imgcodecs::imencode(".jpg", &color, &mut jpeg, &params)?;
    Ok(protocol::CameraPreview {
        camera: camera.to_string(),
        t_s,
        width_px: size.width as u32,
        height_px: size.height as u32,
        segmented_px: path_px.len(),
        jpeg_base64: base64::engine::general_purpose::STANDARD.encode(jpeg.as_slice()),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use base64::Engine;

    #[test]
    fn previews_are_due_every_two_seconds_of_frame_time() {
        let mut clock = PreviewClock::default();
        let due: Vec<bool> = [0.0, 0.5, 1.99, 2.0, 3.7, 4.0, 0.1]
            .iter()
            .map(|&t| clock.due(t))
            .collect();
        assert_eq!(due, [true, false, false, true, false, true, true]);
    }

    /// A preview is a decodable JPEG of the preview's width and the
    /// image's aspect, with the segmentation drawn where the path is.
    #[test]
    fn a_preview_is_a_jpeg_with_the_segmentation_drawn() {
        let image =
            Mat::new_rows_cols_with_default(540, 960, opencv::core::CV_8UC1, Scalar::all(40.0))
                .unwrap();
        let path: Vec<[f64; 2]> = (0..100).map(|k| [100.0 + 6.0 * k as f64, 270.0]).collect();
        let p = preview("left", 1.5, &image, &path, [100.0, 270.0]).unwrap();
        assert_eq!((p.width_px, p.height_px, p.segmented_px), (320, 180, 100));
        let bytes = base64::engine::general_purpose::STANDARD
            .decode(&p.jpeg_base64)
            .unwrap();
        let decoded =
            imgcodecs::imdecode(&Vector::<u8>::from_slice(&bytes), imgcodecs::IMREAD_COLOR)
                .unwrap();
        assert_eq!((decoded.cols(), decoded.rows()), (320, 180));
        // On the path (row 90, between its ends) green; off it the background.
        let on = decoded.at_2d::<opencv::core::Vec3b>(90, 150).unwrap();
        let off = decoded.at_2d::<opencv::core::Vec3b>(40, 150).unwrap();
        assert!(on[1] > 120 && on[1] > on[2] + 40, "on the path: {on:?}");
        assert!((off[1] as i32 - 40).abs() < 12, "off the path: {off:?}");
        assert!(bytes.len() < 20_000, "{} bytes", bytes.len());
    }
}
