//! Synthetic camera images of a catheter: a dark tube of the catheter's
//! projected outer diameter over a textured background, with sensor noise.
//! Used by the tests here and by the simulated rig.

use nalgebra::Vector3;
use opencv::core::{self, Mat, Point, Scalar, Size, CV_8UC1};
use opencv::imgproc;
use opencv::prelude::*;
use rand::{Rng, SeedableRng};
use vision::calibrate::BoardSpec;
use vision::camera::PinholeCamera;

/// Look of a rendered scene (gray levels 0-255).
#[derive(Debug, Clone, PartialEq)]
pub struct SceneStyle {
    /// Mean background gray level.
    pub background_gray: f64,
    /// Amplitude of the smooth background texture.
    pub texture_gray: f64,
    /// Gray level of the catheter.
    pub catheter_gray: f64,
    /// Per-pixel sensor noise, standard deviation in gray levels.
    pub noise_gray: f64,
}

impl Default for SceneStyle {
    fn default() -> Self {
        SceneStyle {
            background_gray: 185.0,
            texture_gray: 25.0,
            catheter_gray: 45.0,
            noise_gray: 3.0,
        }
    }
}

/// Smooth random texture: uniform noise on a coarse grid, resized with
/// cubic interpolation, plus the style's mean.
pub fn background(camera: &PinholeCamera, style: &SceneStyle, seed: u64) -> opencv::Result<Mat> {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let (w, h) = (camera.width_px as i32, camera.height_px as i32);
    let (cw, ch) = ((w / 40).max(2), (h / 40).max(2));
    let mut coarse = Mat::new_rows_cols_with_default(ch, cw, core::CV_32FC1, Scalar::all(0.0))?;
    for r in 0..ch {
        for c in 0..cw {
            *coarse.at_2d_mut::<f32>(r, c)? =
                (style.background_gray + style.texture_gray * rng.random_range(-1.0..1.0)) as f32;
        }
    }
    let mut fine = Mat::default();
    imgproc::resize(
        &coarse,
        &mut fine,
        Size::new(w, h),
        0.0,
        0.0,
        imgproc::INTER_CUBIC,
    )?;
    let mut out = Mat::default();
    fine.convert_to(&mut out, CV_8UC1, 1.0, 0.0)?;
    Ok(out)
}

/// Draws the catheter (centerline samples, mm, world frame) of outer
/// diameter `diameter_mm` onto a copy of `background`, then adds noise.
pub fn catheter_image(
    camera: &PinholeCamera,
    background: &Mat,
    centerline_mm: &[Vector3<f64>],
    diameter_mm: f64,
    style: &SceneStyle,
    seed: u64,
) -> opencv::Result<Mat> {
    let mut image = background.try_clone()?;
    const SHIFT: i32 = 4; // sub-pixel coordinates, 1/16 px
    let scale = (1 << SHIFT) as f64;
    let projected: Vec<Option<(Point, f64)>> = centerline_mm
        .iter()
        .map(|p| {
            camera.project(p).map(|(px, depth)| {
                (
                    Point::new((px.x * scale).round() as i32, (px.y * scale).round() as i32),
                    camera.fx_px * diameter_mm / depth,
                )
            })
        })
        .collect();
    let color = Scalar::all(style.catheter_gray);
    for pair in projected.windows(2) {
        if let (Some((a, wa)), Some((b, wb))) = (pair[0], pair[1]) {
            let thickness = (0.5 * (wa + wb)).round().max(1.0) as i32;
            imgproc::line(&mut image, a, b, color, thickness, imgproc::LINE_AA, SHIFT)?;
        }
    }
    add_noise(&mut image, style.noise_gray, seed)?;
    Ok(image)
}

/// Adds zero-mean Gaussian sensor noise of `sigma` gray levels (rounded to
/// whole levels, saturating), independent per pixel. Each pixel draws a
/// 16-bit uniform index into the standard normal's quantiles (the table's
/// tails end at 4.3 sigma), so a 1080p frame costs a few milliseconds.
pub fn add_noise(image: &mut Mat, sigma: f64, seed: u64) -> opencv::Result<()> {
    if sigma <= 0.0 {
        return Ok(());
    }
    if image.typ() != CV_8UC1 || !image.is_continuous() {
        return Err(opencv::Error::new(
            core::StsUnsupportedFormat,
            "add_noise: expected a continuous 8-bit gray image",
        ));
    }
    let pixels = image.data_bytes_mut()?;
    SCALED_QUANTILES.with(|cache| {
        let mut cache = cache.borrow_mut();
        if cache.as_ref().is_none_or(|(cached, _)| *cached != sigma) {
            let mut scaled = Box::new([0i16; 1 << 16]);
            for (level, q) in scaled.iter_mut().zip(standard_normal_quantiles()) {
                *level = (sigma * q).round().clamp(-255.0, 255.0) as i16;
            }
            *cache = Some((sigma, scaled));
        }
        let scaled = &cache.as_ref().expect("just filled").1;
        let mut rng = rand::rngs::SmallRng::seed_from_u64(seed);
        let noisy = |pixel: &mut u8, index: u64| {
            let level = i16::from(*pixel) + scaled[usize::from(index as u16)];
            *pixel = level.clamp(0, 255) as u8;
        };
        let mut pixels = pixels.chunks_exact_mut(4);
        for four in pixels.by_ref() {
            let bits: u64 = rng.random();
            for (k, pixel) in four.iter_mut().enumerate() {
                noisy(pixel, bits >> (16 * k));
            }
        }
        let bits: u64 = rng.random();
        for (k, pixel) in pixels.into_remainder().iter_mut().enumerate() {
            noisy(pixel, bits >> (16 * k));
        }
    });
    Ok(())
}

/// The Gaussian's levels per 16-bit index at the last sigma this thread's
/// [`add_noise`] was called with: a camera calls it with its one sigma
/// every frame.
type ScaledQuantiles = Option<(f64, Box<[i16; 1 << 16]>)>;

thread_local! {
    static SCALED_QUANTILES: std::cell::RefCell<ScaledQuantiles> =
        const { std::cell::RefCell::new(None) };
}

/// The standard normal's quantiles at the midpoints of 2^16 equal
/// probability bins, rescaled to unit variance (what the bins' coarseness
/// and the cut tails took off).
fn standard_normal_quantiles() -> &'static [f64] {
    static TABLE: std::sync::OnceLock<Vec<f64>> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| {
        use statrs::distribution::{ContinuousCDF, Normal};
        let normal = Normal::standard();
        let n = 1usize << 16;
        let q: Vec<f64> = (0..n)
            .map(|k| normal.inverse_cdf((k as f64 + 0.5) / n as f64))
            .collect();
        let variance = q.iter().map(|x| x * x).sum::<f64>() / n as f64;
        q.iter().map(|x| x / variance.sqrt()).collect()
    })
}

/// The board seen by `camera`, lying at `origin_mm` (its first inner
/// corner) with its x and y axes along the first two columns of
/// `orientation` (world frame), over `background`.
pub fn checkerboard_image(
    camera: &PinholeCamera,
    background: &Mat,
    board: &BoardSpec,
    orientation: &nalgebra::Rotation3<f64>,
    origin_mm: &Vector3<f64>,
    style: &SceneStyle,
    seed: u64,
) -> opencv::Result<Mat> {
    // Texture: (cols + 1) x (rows + 1) squares with a one-square white margin.
    const PX_PER_MM: f64 = 6.0;
    let [cols, rows] = board.inner_corners;
    let sq_px = (board.square_mm * PX_PER_MM).round() as i32;
    let (tw, th) = ((cols as i32 + 3) * sq_px, (rows as i32 + 3) * sq_px);
    let mut texture = Mat::new_rows_cols_with_default(th, tw, CV_8UC1, Scalar::all(235.0))?;
    for q in 0..=rows as i32 {
        for p in 0..=cols as i32 {
            if (p + q) % 2 == 0 {
                let rect = core::Rect::new((p + 1) * sq_px, (q + 1) * sq_px, sq_px, sq_px);
                imgproc::rectangle(
                    &mut texture,
                    rect,
                    Scalar::all(25.0),
                    -1,
                    imgproc::LINE_8,
                    0,
                )?;
            }
        }
    }
    // Texture px -> board mm (first inner corner at 2 squares in) -> camera px.
    let offset = 2.0 * board.square_mm;
    let mm_per_px = board.square_mm / sq_px as f64;
    let s = nalgebra::Matrix3::new(
        mm_per_px, 0.0, -offset, 0.0, mm_per_px, -offset, 0.0, 0.0, 1.0,
    );
    let r = camera.rotation().matrix() * orientation.matrix();
    let t = camera.rotation() * origin_mm + camera.translation();
    let h_board =
        nalgebra::Matrix3::from_columns(&[r.column(0).into_owned(), r.column(1).into_owned(), t]);
    let h = camera.intrinsics() * h_board * s;
    let h_mat = Mat::from_slice_2d(&[0, 1, 2].map(|i| [h[(i, 0)], h[(i, 1)], h[(i, 2)]]))?;
    let mut image = background.try_clone()?;
    imgproc::warp_perspective(
        &texture,
        &mut image,
        &h_mat,
        background.size()?,
        imgproc::INTER_LINEAR,
        core::BORDER_TRANSPARENT,
        Scalar::all(0.0),
    )?;
    let mut blurred = Mat::default();
    imgproc::gaussian_blur(
        &image,
        &mut blurred,
        Size::new(3, 3),
        0.8,
        0.0,
        core::BORDER_DEFAULT,
    )?;
    add_noise(&mut blurred, style.noise_gray, seed)?;
    Ok(blurred)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Noise statistics on a flat gray 1080p frame: its mean, spread,
    /// tails, the correlation between neighbours and between two seeds.
    #[test]
    fn sensor_noise_is_zero_mean_gaussian_of_its_sigma_and_independent() {
        let flat = |seed: u64| {
            let mut image =
                Mat::new_rows_cols_with_default(1080, 1920, CV_8UC1, Scalar::all(128.0)).unwrap();
            add_noise(&mut image, 3.0, seed).unwrap();
            image
                .data_bytes()
                .unwrap()
                .iter()
                .map(|&p| f64::from(p) - 128.0)
                .collect::<Vec<_>>()
        };
        let a = flat(1);
        let b = flat(2);
        let n = a.len() as f64;
        let mean = a.iter().sum::<f64>() / n;
        let variance = a.iter().map(|x| x * x).sum::<f64>() / n - mean * mean;
        assert!(mean.abs() < 0.01, "mean {mean}");
        // Rounding to whole levels adds 1/12 level^2.
        let expected = 9.0 + 1.0 / 12.0;
        assert!(
            (variance / expected - 1.0).abs() < 0.01,
            "variance {variance}"
        );
        let beyond_2_sigma = a.iter().filter(|x| x.abs() > 6.5).count() as f64 / n;
        assert!((0.025..0.045).contains(&beyond_2_sigma), "{beyond_2_sigma}");
        let correlation = |x: &[f64], y: &[f64]| {
            x.iter().zip(y).map(|(p, q)| p * q).sum::<f64>() / (x.len() as f64 * variance)
        };
        assert!(correlation(&a[1..], &a[..a.len() - 1]).abs() < 0.005);
        assert!(correlation(&a[1920..], &a[..a.len() - 1920]).abs() < 0.005);
        assert!(correlation(&a, &b).abs() < 0.005);
        assert_eq!(a, flat(1), "a seed repeats its noise");
    }

    #[test]
    fn noise_saturates_at_black_and_white() {
        for level in [0.0, 255.0] {
            let mut image =
                Mat::new_rows_cols_with_default(101, 101, CV_8UC1, Scalar::all(level)).unwrap();
            add_noise(&mut image, 20.0, 3).unwrap();
            let pixels = image.data_bytes().unwrap();
            let moved = pixels.iter().filter(|&&p| f64::from(p) != level).count();
            assert!(
                (4100..6100).contains(&moved),
                "{moved} of 10201 moved off {level}"
            );
        }
    }
}
