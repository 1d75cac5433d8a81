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

/// Adds zero-mean Gaussian sensor noise of `sigma` gray levels (saturating).
pub fn add_noise(image: &mut Mat, sigma: f64, seed: u64) -> opencv::Result<()> {
    if sigma <= 0.0 {
        return Ok(());
    }
    core::set_rng_seed(seed as i32)?;
    let mut noise = Mat::new_rows_cols_with_default(
        image.rows(),
        image.cols(),
        core::CV_16SC1,
        Scalar::all(0.0),
    )?;
    core::randn(&mut noise, &Scalar::all(0.0), &Scalar::all(sigma))?;
    let mut widened = Mat::default();
    image.convert_to(&mut widened, core::CV_16SC1, 1.0, 0.0)?;
    let mut sum = Mat::default();
    core::add(
        &widened,
        &noise,
        &mut sum,
        &core::no_array(),
        core::CV_16SC1,
    )?;
    sum.convert_to(image, CV_8UC1, 1.0, 0.0)?;
    Ok(())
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
