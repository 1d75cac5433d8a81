//! Segmentation of the catheter in one camera image and ordering of its
//! centerline pixels from the port to the tip (thesis Sec. 4.2.1, made
//! robust): gray, absolute difference against a reference frame without the
//! catheter, Gaussian smoothing, Otsu threshold, morphological opening
//! (speckle) and closing (gaps), the largest connected component, Zhang-Suen
//! thinning, then the longest geodesic path through the skeleton from the
//! pixel nearest the configured port point.

use opencv::core::{self, Mat, Point, Scalar, Size, Vector};
use opencv::imgproc;
use opencv::prelude::*;
use std::cmp::Ordering;
use std::collections::{BinaryHeap, HashMap};

/// Settings of [`segment`].
#[derive(Debug, Clone, PartialEq)]
pub struct SegmentationParams {
    /// Difference threshold in gray levels; None chooses it by Otsu's method.
    pub threshold_gray: Option<f64>,
    /// Radius of the opening that removes speckle, px.
    pub open_radius_px: i32,
    /// Radius of the closing that bridges small gaps, px.
    pub close_radius_px: i32,
    /// A component smaller than this is "no catheter", px.
    pub min_area_px: i32,
}

impl Default for SegmentationParams {
    fn default() -> Self {
        SegmentationParams {
            threshold_gray: None,
            open_radius_px: 1,
            close_radius_px: 2,
            min_area_px: 200,
        }
    }
}

/// Why an image gave no centerline.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SegmentError {
    #[error("image and reference differ in size ({0}x{1} vs {2}x{3} px)")]
    SizeMismatch(i32, i32, i32, i32),
    #[error("no catheter in the image (largest difference region {area_px} px, need {min_px})")]
    NoCatheter { area_px: i32, min_px: i32 },
    #[error("opencv: {0}")]
    OpenCv(String),
}

impl From<opencv::Error> for SegmentError {
    fn from(e: opencv::Error) -> Self {
        SegmentError::OpenCv(e.to_string())
    }
}

/// The catheter in one image.
#[derive(Debug)]
pub struct Segmentation {
    /// 255 on the catheter's component, 0 elsewhere.
    pub mask: Mat,
    /// One-pixel-wide skeleton of `mask`.
    pub skeleton: Mat,
    /// Centerline pixels (x right, y down, px) from the port to the tip.
    pub path_px: Vec<[f64; 2]>,
    /// The difference threshold applied, gray levels.
    pub threshold_gray: f64,
}

/// The automatic threshold is at least this many noise standard deviations.
pub const NOISE_MULTIPLE: f64 = 6.0;

/// Noise of a difference image from its median: most pixels are background,
/// where |difference| is half-normal with median 0.674 sigma. Histogram-based
/// (one pass over the pixels).
fn noise_sigma_gray(diff: &Mat) -> opencv::Result<f64> {
    let mut histogram = [0u64; 256];
    let bytes = diff.data_bytes()?;
    for &b in bytes {
        histogram[b as usize] += 1;
    }
    let half = bytes.len() as u64 / 2;
    let mut seen = 0;
    let median = histogram
        .iter()
        .position(|&count| {
            seen += count;
            seen > half
        })
        .unwrap_or(0);
    Ok((median as f64 + 0.5) / 0.674)
}

fn to_gray(image: &Mat) -> opencv::Result<Mat> {
    if image.channels() == 1 {
        return image.try_clone();
    }
    let mut gray = Mat::default();
    imgproc::cvt_color(image, &mut gray, imgproc::COLOR_BGR2GRAY, 0)?;
    Ok(gray)
}

fn disk(radius: i32) -> opencv::Result<Mat> {
    imgproc::get_structuring_element(
        imgproc::MORPH_ELLIPSE,
        Size::new(2 * radius + 1, 2 * radius + 1),
        Point::new(-1, -1),
    )
}

/// Segments the catheter in `image` against the catheter-free `reference`
/// and orders its centerline from the pixel nearest `port_px`.
pub fn segment(
    image: &Mat,
    reference: &Mat,
    port_px: [f64; 2],
    params: &SegmentationParams,
) -> Result<Segmentation, SegmentError> {
    if image.size()? != reference.size()? {
        let (a, b) = (image.size()?, reference.size()?);
        return Err(SegmentError::SizeMismatch(
            a.width, a.height, b.width, b.height,
        ));
    }
    let (gray, background) = (to_gray(image)?, to_gray(reference)?);
    let mut diff = Mat::default();
    core::absdiff(&gray, &background, &mut diff)?;
    let mut smooth = Mat::default();
    imgproc::gaussian_blur(
        &diff,
        &mut smooth,
        Size::new(5, 5),
        0.0,
        0.0,
        core::BORDER_DEFAULT,
    )?;
    let mut binary = Mat::default();
    let threshold_gray = match params.threshold_gray {
        Some(t) => imgproc::threshold(&smooth, &mut binary, t, 255.0, imgproc::THRESH_BINARY)?,
        None => {
            // Otsu splits any histogram, pure noise included: never go below
            // NOISE_MULTIPLE times the difference image's own noise.
            let floor = NOISE_MULTIPLE * noise_sigma_gray(&smooth)?;
            let otsu = imgproc::threshold(
                &smooth,
                &mut binary,
                0.0,
                255.0,
                imgproc::THRESH_BINARY | imgproc::THRESH_OTSU,
            )?;
            if otsu < floor {
                imgproc::threshold(&smooth, &mut binary, floor, 255.0, imgproc::THRESH_BINARY)?
            } else {
                otsu
            }
        }
    };
    let border = imgproc::morphology_default_border_value()?;
    let mut opened = Mat::default();
    imgproc::morphology_ex(
        &binary,
        &mut opened,
        imgproc::MORPH_OPEN,
        &disk(params.open_radius_px)?,
        Point::new(-1, -1),
        1,
        core::BORDER_CONSTANT,
        border,
    )?;
    let mut closed = Mat::default();
    imgproc::morphology_ex(
        &opened,
        &mut closed,
        imgproc::MORPH_CLOSE,
        &disk(params.close_radius_px)?,
        Point::new(-1, -1),
        1,
        core::BORDER_CONSTANT,
        border,
    )?;

    let (mut labels, mut stats, mut centroids) = (Mat::default(), Mat::default(), Mat::default());
    let count = imgproc::connected_components_with_stats(
        &closed,
        &mut labels,
        &mut stats,
        &mut centroids,
        8,
        core::CV_32S,
    )?;
    let (mut best, mut best_area) = (0, 0);
    for label in 1..count {
        let area = *stats.at_2d::<i32>(label, imgproc::CC_STAT_AREA)?;
        if area > best_area {
            best = label;
            best_area = area;
        }
    }
    if best_area < params.min_area_px {
        return Err(SegmentError::NoCatheter {
            area_px: best_area,
            min_px: params.min_area_px,
        });
    }
    let mut mask = Mat::default();
    core::compare(&labels, &Scalar::all(best as f64), &mut mask, core::CMP_EQ)?;
    let mut skeleton = Mat::default();
    opencv::ximgproc::thinning(&mask, &mut skeleton, opencv::ximgproc::THINNING_ZHANGSUEN)?;
    let mut pixels: Vector<Point> = Vector::new();
    core::find_non_zero(&skeleton, &mut pixels)?;
    let pixels: Vec<(i32, i32)> = pixels.iter().map(|p| (p.x, p.y)).collect();
    let path_px = longest_path_from(&pixels, port_px);
    Ok(Segmentation {
        mask,
        skeleton,
        path_px,
        threshold_gray,
    })
}

#[derive(PartialEq)]
struct Queued(f64, usize);
impl Eq for Queued {}
impl PartialOrd for Queued {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Queued {
    fn cmp(&self, other: &Self) -> Ordering {
        other.0.total_cmp(&self.0).then(other.1.cmp(&self.1))
    }
}

/// The geodesic path through 8-connected skeleton pixels from the pixel
/// nearest `port` to the pixel farthest from it along the skeleton (the
/// tip); side branches from thinning are left out.
pub fn longest_path_from(pixels: &[(i32, i32)], port: [f64; 2]) -> Vec<[f64; 2]> {
    if pixels.is_empty() {
        return Vec::new();
    }
    let index: HashMap<(i32, i32), usize> =
        pixels.iter().enumerate().map(|(i, &p)| (p, i)).collect();
    let start = (0..pixels.len())
        .min_by(|&a, &b| {
            let d = |i: usize| {
                (pixels[i].0 as f64 - port[0]).powi(2) + (pixels[i].1 as f64 - port[1]).powi(2)
            };
            d(a).total_cmp(&d(b))
        })
        .expect("non-empty");
    let mut distance = vec![f64::INFINITY; pixels.len()];
    let mut previous = vec![usize::MAX; pixels.len()];
    let mut heap = BinaryHeap::new();
    distance[start] = 0.0;
    heap.push(Queued(0.0, start));
    while let Some(Queued(d, i)) = heap.pop() {
        if d > distance[i] {
            continue;
        }
        let (x, y) = pixels[i];
        for dx in -1..=1 {
            for dy in -1..=1 {
                if dx == 0 && dy == 0 {
                    continue;
                }
                if let Some(&j) = index.get(&(x + dx, y + dy)) {
                    let step = if dx != 0 && dy != 0 {
                        std::f64::consts::SQRT_2
                    } else {
                        1.0
                    };
                    if d + step < distance[j] {
                        distance[j] = d + step;
                        previous[j] = i;
                        heap.push(Queued(d + step, j));
                    }
                }
            }
        }
    }
    let tip = (0..pixels.len())
        .filter(|&i| distance[i].is_finite())
        .max_by(|&a, &b| distance[a].total_cmp(&distance[b]))
        .expect("start is reachable");
    let mut path = Vec::new();
    let mut at = tip;
    while at != usize::MAX {
        path.push([pixels[at].0 as f64, pixels[at].1 as f64]);
        at = previous[at];
    }
    path.reverse();
    path
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn longest_path_skips_spurs_and_starts_at_the_port() {
        // An L-shaped skeleton with a 3-pixel spur at the corner.
        let mut pixels: Vec<(i32, i32)> = (0..20).map(|x| (x, 10)).collect();
        pixels.extend((11..30).map(|y| (19, y)));
        pixels.extend((1..4).map(|k| (19 + k, 10 - k)));
        let path = longest_path_from(&pixels, [-3.0, 10.0]);
        assert_eq!(path.first(), Some(&[0.0, 10.0]));
        assert_eq!(path.last(), Some(&[19.0, 29.0]));
        // 20 + 19 pixels, less the corner the diagonal step cuts.
        assert_eq!(path.len(), 38);
        assert!(path.iter().all(|p| p[0] <= 19.0));
    }
}
