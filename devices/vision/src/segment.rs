//! Segmentation of the catheter in one camera image and ordering of its
//! centerline pixels from the port to the tip (thesis Sec. 4.2.1, made
//! robust): gray, absolute difference against a reference frame without the
//! catheter, Gaussian smoothing, Otsu threshold (never below six times the
//! difference image's own noise), morphological opening (speckle) and
//! closing (gaps); then the catheter's connected region, flooded
//! breadth-first from the foreground pixel nearest the configured port (the
//! largest connected component when nothing lies near the port), whose last
//! pixel reached is the tip; the path back from the tip, re-centred to
//! sub-pixel precision on intensity-weighted profiles across the catheter.
//!
//! The flood touches only the catheter's pixels, where thinning and
//! full-image labelling cost 200+ ms per 1080p image on one core.

use opencv::core::{self, Mat, Point, Size};
use opencv::imgproc;
use opencv::prelude::*;

/// Settings of [`segment`].
#[derive(Debug, Clone, PartialEq)]
pub struct SegmentationParams {
    /// Difference threshold in gray levels; None chooses it by Otsu's method.
    pub threshold_gray: Option<f64>,
    /// Radius of the opening that removes speckle, px; 0 skips it (the
    /// flood from the port ignores speckle that does not touch the catheter).
    pub open_radius_px: i32,
    /// Radius of the closing that bridges small gaps, px.
    pub close_radius_px: i32,
    /// A component smaller than this is "no catheter", px.
    pub min_area_px: i32,
    /// Refine each centre on a window symmetric about it (no thresholded
    /// edge ends its sums): it removes the pull to the pixel grid that
    /// makes the stereo depth's error repeat where the catheter lies. Off by
    /// default: the balance estimator is tuned on the locked points, and on
    /// the simulated rig's runs the force reads more scattered without it
    /// (docs/validation-diagnoses.md).
    pub symmetric_recentring: bool,
}

impl Default for SegmentationParams {
    fn default() -> Self {
        SegmentationParams {
            threshold_gray: None,
            open_radius_px: 0,
            close_radius_px: 2,
            min_area_px: 200,
            symmetric_recentring: false,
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
    /// 255 where the image differs from the reference (after morphology).
    pub mask: Mat,
    /// Centerline (x right, y down, px, sub-pixel) from the port to the tip.
    pub path_px: Vec<[f64; 2]>,
    /// Pixels of the catheter's connected region.
    pub component_area_px: usize,
    /// The difference threshold applied, gray levels.
    pub threshold_gray: f64,
}

/// The automatic threshold is at least this many noise standard deviations.
pub const NOISE_MULTIPLE: f64 = 6.0;

/// Gray-level histogram of every other row (half the pixels are plenty
/// for a threshold and a noise level).
fn histogram_every_other_row(image: &Mat) -> opencv::Result<[u64; 256]> {
    let mut histogram = [0u64; 256];
    let width = image.cols() as usize;
    let bytes = image.data_bytes()?;
    for row in bytes.chunks_exact(width).step_by(2) {
        for &b in row {
            histogram[b as usize] += 1;
        }
    }
    Ok(histogram)
}

/// Otsu's threshold: the level that maximises the between-class variance.
fn otsu_threshold(histogram: &[u64; 256]) -> f64 {
    let total: u64 = histogram.iter().sum();
    let sum_all: f64 = histogram
        .iter()
        .enumerate()
        .map(|(i, &c)| i as f64 * c as f64)
        .sum();
    let (mut weight_low, mut sum_low, mut best, mut best_level) = (0u64, 0.0, -1.0, 0usize);
    for (level, &count) in histogram.iter().enumerate() {
        weight_low += count;
        if weight_low == 0 || weight_low == total {
            continue;
        }
        sum_low += level as f64 * count as f64;
        let (w0, w1) = (weight_low as f64, (total - weight_low) as f64);
        let (m0, m1) = (sum_low / w0, (sum_all - sum_low) / w1);
        let between = w0 * w1 * (m0 - m1).powi(2);
        if between > best {
            best = between;
            best_level = level;
        }
    }
    best_level as f64
}

/// Noise of a difference image from its median: most pixels are background,
/// where |difference| is half-normal with median 0.674 sigma.
fn noise_sigma_gray(histogram: &[u64; 256]) -> f64 {
    let half = histogram.iter().sum::<u64>() / 2;
    let mut seen = 0;
    let median = histogram
        .iter()
        .position(|&count| {
            seen += count;
            seen > half
        })
        .unwrap_or(0);
    (median as f64 + 0.5) / 0.674
}

/// The image itself when it is gray already, else its gray conversion.
fn to_gray(image: &Mat) -> opencv::Result<std::borrow::Cow<'_, Mat>> {
    if image.channels() == 1 {
        return Ok(std::borrow::Cow::Borrowed(image));
    }
    let mut gray = Mat::default();
    imgproc::cvt_color(image, &mut gray, imgproc::COLOR_BGR2GRAY, 0)?;
    Ok(std::borrow::Cow::Owned(gray))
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
    core::absdiff(&*gray, &*background, &mut diff)?;
    let mut smooth = Mat::default();
    imgproc::blur(
        &diff,
        &mut smooth,
        Size::new(3, 3),
        Point::new(-1, -1),
        core::BORDER_DEFAULT,
    )?;
    let threshold_gray = match params.threshold_gray {
        Some(t) => t,
        None => {
            // Otsu splits any histogram, pure noise included: never go below
            // NOISE_MULTIPLE times the difference image's own noise.
            let histogram = histogram_every_other_row(&smooth)?;
            otsu_threshold(&histogram).max(NOISE_MULTIPLE * noise_sigma_gray(&histogram))
        }
    };
    let mut binary = Mat::default();
    imgproc::threshold(
        &smooth,
        &mut binary,
        threshold_gray,
        255.0,
        imgproc::THRESH_BINARY,
    )?;
    let border = imgproc::morphology_default_border_value()?;
    let mut closed = binary;
    for (op, radius) in [
        (imgproc::MORPH_OPEN, params.open_radius_px),
        (imgproc::MORPH_CLOSE, params.close_radius_px),
    ] {
        if radius > 0 {
            let mut out = Mat::default();
            imgproc::morphology_ex(
                &closed,
                &mut out,
                op,
                &disk(radius)?,
                Point::new(-1, -1),
                1,
                core::BORDER_CONSTANT,
                border,
            )?;
            closed = out;
        }
    }
    let (width, height) = (closed.cols(), closed.rows());
    let foreground = closed.data_bytes()?;
    let seed = match nearest_foreground(foreground, width, height, port_px, SEED_SEARCH_RADIUS_PX) {
        Some(seed) => seed,
        None => largest_component_seed(&closed, params)?,
    };
    let (queue, tip) = flood_from(foreground, width, height, seed);
    if (queue.len() as i32) < params.min_area_px {
        return Err(SegmentError::NoCatheter {
            area_px: queue.len() as i32,
            min_px: params.min_area_px,
        });
    }
    let rough = path_to(&queue, tip, width);
    let path_px = recentre(
        &rough,
        smooth.data_bytes()?,
        foreground,
        width,
        height,
        params.symmetric_recentring,
    );
    Ok(Segmentation {
        mask: closed,
        path_px,
        component_area_px: queue.len(),
        threshold_gray,
    })
}

/// How far from the configured port a foreground pixel may be to seed the
/// catheter, px.
pub const SEED_SEARCH_RADIUS_PX: i32 = 60;

/// The foreground pixel nearest `port` within `radius`, as a pixel index.
fn nearest_foreground(
    foreground: &[u8],
    width: i32,
    height: i32,
    port: [f64; 2],
    radius: i32,
) -> Option<u32> {
    let (px, py) = (port[0].round() as i32, port[1].round() as i32);
    let mut best: Option<(i64, u32)> = None;
    for y in (py - radius).max(0)..=(py + radius).min(height - 1) {
        for x in (px - radius).max(0)..=(px + radius).min(width - 1) {
            let index = (y * width + x) as usize;
            if foreground[index] != 0 {
                let d = ((x - px) as i64).pow(2) + ((y - py) as i64).pow(2);
                if best.is_none_or(|(bd, _)| d < bd) {
                    best = Some((d, index as u32));
                }
            }
        }
    }
    best.map(|(_, index)| index)
}

/// Fallback seed when nothing lies near the port: a pixel of the largest
/// connected component (full-image labelling, the slow path).
fn largest_component_seed(binary: &Mat, params: &SegmentationParams) -> Result<u32, SegmentError> {
    let (mut labels, mut stats, mut centroids) = (Mat::default(), Mat::default(), Mat::default());
    let count = imgproc::connected_components_with_stats(
        binary,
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
    let left = *stats.at_2d::<i32>(best, imgproc::CC_STAT_LEFT)?;
    let top = *stats.at_2d::<i32>(best, imgproc::CC_STAT_TOP)?;
    let w = *stats.at_2d::<i32>(best, imgproc::CC_STAT_WIDTH)?;
    let h = *stats.at_2d::<i32>(best, imgproc::CC_STAT_HEIGHT)?;
    for y in top..top + h {
        for x in left..left + w {
            if *labels.at_2d::<i32>(y, x)? == best {
                return Ok((y * binary.cols() + x) as u32);
            }
        }
    }
    Err(SegmentError::NoCatheter {
        area_px: 0,
        min_px: params.min_area_px,
    })
}

/// Breadth-first flood of the 8-connected foreground from `seed`: the queue
/// of (pixel, index of its parent in the queue) and the index of the last
/// pixel reached, the farthest from the seed (the tip).
fn flood_from(foreground: &[u8], width: i32, height: i32, seed: u32) -> (Vec<(u32, u32)>, u32) {
    let mut visited = vec![0u64; (width as usize * height as usize).div_ceil(64)];
    let mark = |visited: &mut Vec<u64>, i: u32| {
        let (word, bit) = (i as usize / 64, i % 64);
        let fresh = visited[word] & (1 << bit) == 0;
        visited[word] |= 1 << bit;
        fresh
    };
    let mut queue: Vec<(u32, u32)> = Vec::with_capacity(1 << 16);
    mark(&mut visited, seed);
    queue.push((seed, u32::MAX));
    let mut head = 0;
    while head < queue.len() {
        let pixel = queue[head].0 as i32;
        let (x, y) = (pixel % width, pixel / width);
        for (dx, dy) in [
            (1, 0),
            (-1, 0),
            (0, 1),
            (0, -1),
            (1, 1),
            (1, -1),
            (-1, 1),
            (-1, -1),
        ] {
            let (nx, ny) = (x + dx, y + dy);
            if nx < 0 || ny < 0 || nx >= width || ny >= height {
                continue;
            }
            let index = (ny * width + nx) as u32;
            if foreground[index as usize] != 0 && mark(&mut visited, index) {
                queue.push((index, head as u32));
            }
        }
        head += 1;
    }
    let tip = queue.len() as u32 - 1;
    (queue, tip)
}

/// The pixels from the flood's seed to queue entry `end`, following parents
/// (x, y px).
fn path_to(queue: &[(u32, u32)], end: u32, width: i32) -> Vec<(f64, f64)> {
    let mut path = Vec::new();
    let mut at = end;
    while at != u32::MAX {
        let (pixel, parent) = queue[at as usize];
        path.push(((pixel % width as u32) as f64, (pixel / width as u32) as f64));
        at = parent;
    }
    path.reverse();
    path
}

/// How far across the catheter a profile may reach, px.
const MAX_REACH_PX: f64 = 40.0;

/// Moves every second point of the rough path (which hugs the inside of
/// bends) to the intensity-weighted centre of the catheter across it: the
/// difference image sampled every 0.5 px along the local normal, as far as
/// the foreground reaches on either side; with `symmetric`, then refined
/// on a window symmetric about that centre ([`symmetric_centre`]).
fn recentre(
    rough: &[(f64, f64)],
    diff: &[u8],
    foreground: &[u8],
    width: i32,
    height: i32,
    symmetric: bool,
) -> Vec<[f64; 2]> {
    const HALF_WINDOW: usize = 4;
    let inside = |x: f64, y: f64| {
        let (xi, yi) = (x.round() as i32, y.round() as i32);
        xi >= 0
            && yi >= 0
            && xi < width
            && yi < height
            && foreground[(yi * width + xi) as usize] != 0
    };
    let sample = |x: f64, y: f64| {
        // Bilinear interpolation of the difference image.
        let (x0, y0) = (
            x.floor().clamp(0.0, (width - 2) as f64),
            y.floor().clamp(0.0, (height - 2) as f64),
        );
        let (fx, fy) = (x - x0, y - y0);
        let at = |xx: f64, yy: f64| diff[(yy as i32 * width + xx as i32) as usize] as f64;
        (1.0 - fy) * ((1.0 - fx) * at(x0, y0) + fx * at(x0 + 1.0, y0))
            + fy * ((1.0 - fx) * at(x0, y0 + 1.0) + fx * at(x0 + 1.0, y0 + 1.0))
    };
    let n = rough.len();
    let mut out = Vec::with_capacity(n / 2 + 1);
    let mut profile = Vec::new();
    for i in (0..n)
        .step_by(2)
        .chain((n.is_multiple_of(2) && n > 0).then_some(n - 1))
    {
        let (a, b) = (
            rough[i.saturating_sub(HALF_WINDOW)],
            rough[(i + HALF_WINDOW).min(n - 1)],
        );
        let (tx, ty) = (b.0 - a.0, b.1 - a.1);
        let norm = tx.hypot(ty);
        let (x, y) = rough[i];
        if norm == 0.0 {
            out.push([x, y]);
            continue;
        }
        let (nx, ny) = (-ty / norm, tx / norm);
        let (mut weight, mut moment) = (0.0, 0.0);
        // The foreground's last samples on either side, px along the normal.
        let mut ends = [0.0; 2];
        for (end, direction) in ends.iter_mut().zip([1.0, -1.0]) {
            let mut t: f64 = if direction > 0.0 { 0.0 } else { -0.5 };
            while t.abs() <= MAX_REACH_PX && inside(x + nx * t, y + ny * t) {
                let w = sample(x + nx * t, y + ny * t);
                weight += w;
                moment += w * t;
                *end = t;
                t += 0.5 * direction;
            }
        }
        let offset = if weight > 0.0 { moment / weight } else { 0.0 };
        let offset = if symmetric {
            let half = (ends[0] - offset).max(offset - ends[1]).max(0.0) + 1.0;
            symmetric_centre(offset, half, &mut profile, &|t| {
                sample(x + nx * t, y + ny * t)
            })
        } else {
            offset
        };
        out.push([x + nx * offset, y + ny * offset]);
    }
    out
}

/// The profile's centre (px along the normal from the rough point) refined
/// on a window symmetric about the first estimate `start`: the foreground's
/// edges are whole pixels, so the first pass's sums end unevenly and pull
/// the centre towards the pixel grid (pixel locking), an error that repeats
/// wherever the catheter lies and so reads as shape. Weights are the
/// intensity above a fifth of the profile's peak (no edge cuts them off),
/// sampled every quarter pixel over `half` px either side (the half-width
/// the foreground spans about `start`, plus a pixel); three passes, each
/// about the last centre. `profile` is scratch space, kept between calls.
fn symmetric_centre(
    start: f64,
    half: f64,
    profile: &mut Vec<(f64, f64)>,
    sample: &dyn Fn(f64) -> f64,
) -> f64 {
    let steps = (half / 0.25).ceil() as i32;
    let mut centre = start;
    for _ in 0..3 {
        profile.clear();
        profile.extend((-steps..=steps).map(|k| {
            let t = k as f64 * 0.25;
            (t, sample(centre + t))
        }));
        let peak = profile.iter().map(|v| v.1).fold(0.0, f64::max);
        let floor = 0.2 * peak;
        let (mut weight, mut moment) = (0.0, 0.0);
        for &(t, v) in profile.iter() {
            let w = (v - floor).max(0.0);
            weight += w;
            moment += w * t;
        }
        if weight <= 0.0 {
            break;
        }
        centre += moment / weight;
    }
    centre
}

/// Segments without a configured port: the catheter's two ends are found
/// by flooding twice (from the largest region, then from the end reached),
/// and the end nearer the image border, where the catheter enters the view,
/// is taken as the port.
pub fn segment_auto_port(
    image: &Mat,
    reference: &Mat,
    params: &SegmentationParams,
) -> Result<Segmentation, SegmentError> {
    let far = [-1e9, -1e9];
    let first = segment(image, reference, far, params)?;
    let end_a = *first.path_px.last().unwrap_or(&far);
    let second = segment(image, reference, end_a, params)?;
    let end_b = *second.path_px.last().unwrap_or(&end_a);
    let size = image.size()?;
    let border_distance = |p: [f64; 2]| {
        p[0].min(p[1])
            .min(size.width as f64 - 1.0 - p[0])
            .min(size.height as f64 - 1.0 - p[1])
    };
    if border_distance(end_a) <= border_distance(end_b) {
        Ok(second)
    } else {
        segment(image, reference, end_b, params)
    }
}

/// Segmentation of a live image sequence that tracks a region of interest:
/// each frame is processed only inside the previous frame's catheter
/// bounding box grown by [`Tracker::MARGIN_PX`]. The whole image is used for
/// the first frame, after a failure, and whenever the catheter reaches the
/// region's edge (it grows as the robot inserts it).
#[derive(Debug, Default)]
pub struct Tracker {
    roi: Option<core::Rect>,
}

impl Tracker {
    /// Growth of the bounding box on every side, px.
    pub const MARGIN_PX: i32 = 48;

    pub fn new() -> Tracker {
        Tracker::default()
    }

    /// The region the next frame will be processed in (None: whole image).
    pub fn roi(&self) -> Option<core::Rect> {
        self.roi
    }

    /// [`segment`] inside the tracked region; coordinates are full-image.
    pub fn segment(
        &mut self,
        image: &Mat,
        reference: &Mat,
        port_px: [f64; 2],
        params: &SegmentationParams,
    ) -> Result<Segmentation, SegmentError> {
        let size = image.size()?;
        let result = match self.roi {
            Some(roi) => {
                let inside = segment_in(image, reference, port_px, params, roi)?;
                if touches_edge(&inside.path_px, roi, size) {
                    segment(image, reference, port_px, params)
                } else {
                    Ok(inside)
                }
            }
            None => segment(image, reference, port_px, params),
        };
        self.roi = match &result {
            Ok(seg) => bounding_roi(&seg.path_px, size),
            Err(_) => None,
        };
        result
    }
}

/// [`segment`] restricted to `roi`, with the path in full-image pixels.
fn segment_in(
    image: &Mat,
    reference: &Mat,
    port_px: [f64; 2],
    params: &SegmentationParams,
    roi: core::Rect,
) -> Result<Segmentation, SegmentError> {
    let (a, b) = (Mat::roi(image, roi)?, Mat::roi(reference, roi)?);
    let local_port = [port_px[0] - roi.x as f64, port_px[1] - roi.y as f64];
    let mut seg = segment(&a.try_clone()?, &b.try_clone()?, local_port, params)?;
    for p in seg.path_px.iter_mut() {
        p[0] += roi.x as f64;
        p[1] += roi.y as f64;
    }
    Ok(seg)
}

/// Whether the path comes within a few pixels of the region's edge (where
/// the image continues).
fn touches_edge(path: &[[f64; 2]], roi: core::Rect, size: Size) -> bool {
    const NEAR_PX: f64 = 4.0;
    path.iter().any(|p| {
        (roi.x > 0 && p[0] < (roi.x as f64) + NEAR_PX)
            || (roi.y > 0 && p[1] < (roi.y as f64) + NEAR_PX)
            || (roi.x + roi.width < size.width && p[0] > (roi.x + roi.width) as f64 - NEAR_PX)
            || (roi.y + roi.height < size.height && p[1] > (roi.y + roi.height) as f64 - NEAR_PX)
    })
}

/// The path's bounding box grown by the margin, clipped to the image.
fn bounding_roi(path: &[[f64; 2]], size: Size) -> Option<core::Rect> {
    let first = path.first()?;
    let (mut x0, mut y0, mut x1, mut y1) = (first[0], first[1], first[0], first[1]);
    for p in path {
        x0 = x0.min(p[0]);
        y0 = y0.min(p[1]);
        x1 = x1.max(p[0]);
        y1 = y1.max(p[1]);
    }
    let m = Tracker::MARGIN_PX as f64;
    let left = (x0 - m).floor().max(0.0) as i32;
    let top = (y0 - m).floor().max(0.0) as i32;
    let right = ((x1 + m).ceil() as i32).min(size.width);
    let bottom = ((y1 + m).ceil() as i32).min(size.height);
    (right > left && bottom > top).then(|| core::Rect::new(left, top, right - left, bottom - top))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flood_finds_the_far_end_and_recentring_finds_the_band_centre() {
        // An L-shaped band 9 px wide: along y = 20 (rows 16..=24) from x = 0
        // to 100, then down x = 100 (columns 96..=104) to y = 80.
        let (w, h) = (120, 100);
        let mut fg = vec![0u8; w * h];
        let mut diff = vec![0u8; w * h];
        for y in 0..h {
            for x in 0..w {
                let horizontal = (16..=24).contains(&y) && x <= 104;
                let vertical = (96..=104).contains(&x) && (16..=80).contains(&y);
                if horizontal || vertical {
                    fg[y * w + x] = 255;
                    diff[y * w + x] = 140;
                }
            }
        }
        let seed = nearest_foreground(&fg, w as i32, h as i32, [-5.0, 20.0], 20).unwrap();
        assert_eq!(seed, (20 * w) as u32);
        let (queue, tip) = flood_from(&fg, w as i32, h as i32, seed);
        assert_eq!(queue.len(), fg.iter().filter(|&&v| v != 0).count());
        let tip_pixel = queue[tip as usize].0 as usize;
        assert!(tip_pixel / w == 80, "tip at row {}", tip_pixel / w);
        let rough = path_to(&queue, tip, w as i32);
        let path = recentre(&rough, &diff, &fg, w as i32, h as i32, false);
        // Away from the corner and the ends, points sit on the band's axis.
        for p in &path {
            if p[0] > 5.0 && p[0] < 85.0 {
                assert!((p[1] - 20.0).abs() < 0.3, "{p:?}");
            }
            if p[1] > 35.0 && p[1] < 75.0 {
                assert!((p[0] - 100.0).abs() < 0.3, "{p:?}");
            }
        }
        assert!(nearest_foreground(&fg, w as i32, h as i32, [60.0, 60.0], 10).is_none());
    }

    /// A band 9 px wide, drawn with its edges antialiased (each row's share
    /// of the band) and smoothed as the difference image is, at every tenth
    /// of a pixel between rows: its centre is found within 0.02 px at every
    /// phase. Summed only over the thresholded foreground (the default) it
    /// is pulled towards the pixel grid by more than 0.05 px (pixel
    /// locking).
    #[test]
    fn recentring_does_not_lock_to_the_pixel_grid() {
        let (w, h) = (60usize, 40usize);
        let mut worst_locked: f64 = 0.0;
        for tenth in 0..10 {
            let centre = 20.0 + tenth as f64 / 10.0;
            let coverage = |y: f64| {
                let (lo, hi) = ((y - 0.5).max(centre - 4.5), (y + 0.5).min(centre + 4.5));
                (hi - lo).max(0.0)
            };
            let row = |y: usize| {
                let y = y as f64;
                140.0 * (coverage(y - 1.0) + 2.0 * coverage(y) + coverage(y + 1.0)) / 4.0
            };
            let mut diff = vec![0u8; w * h];
            let mut fg = vec![0u8; w * h];
            for y in 0..h {
                let v = row(y).round() as u8;
                for x in 0..w {
                    diff[y * w + x] = v;
                    fg[y * w + x] = if v > 70 { 255 } else { 0 };
                }
            }
            let rough: Vec<(f64, f64)> = (0..w).map(|x| (x as f64, centre.round())).collect();
            let found = |symmetric| {
                let path = recentre(&rough, &diff, &fg, w as i32, h as i32, symmetric);
                path[4..path.len() - 4]
                    .iter()
                    .map(|p| (p[1] - centre).abs())
                    .fold(0.0, f64::max)
            };
            let refined = found(true);
            assert!(refined < 0.02, "centre {centre} px: off by {refined} px");
            worst_locked = worst_locked.max(found(false));
        }
        assert!(
            worst_locked > 0.05,
            "the foreground's sums: {worst_locked} px"
        );
    }
}
