//! The rig's two virtual cameras: pinhole models looking at the phantom
//! from the front (antero-posterior) and about 30 deg to the side,
//! rendering the catheter as a dark tube of its true diameter over a
//! textured background with sensor noise and flicker. Their calibration is
//! available as pinhole models and as the thesis's 3x5 Psi (fitted on a grid
//! filling the phantom), and the real stereo pipeline
//! ([`vision::sensor::StereoShapeSensor`]) turns the images into
//! frames.

use super::phantom::Phantom;
use crate::render::{self, SceneStyle};
use nalgebra::Vector3;
use opencv::core::Mat;
use opencv::prelude::*;
use vision::camera::PinholeCamera;
use vision::psi::PsiMapping;
use vision::sensor::{StereoModel, StereoShapeSensor};
use vision::source::StereoPair;

/// The camera pair and its scene.
pub struct RigCameras {
    pub left: PinholeCamera,
    pub right: PinholeCamera,
    pub psi: PsiMapping,
    pub style: SceneStyle,
    /// Each camera's image without the catheter.
    pub references: [Mat; 2],
    pub ports_px: [[f64; 2]; 2],
    /// Frame-to-frame global brightness flicker, gray levels (1 sigma).
    pub flicker_gray: f64,
}

impl RigCameras {
    /// Cameras of `width_px` x `height_px` framing the whole phantom, its
    /// long (cranio-caudal) axis along the image rows.
    pub fn new(
        phantom: &Phantom,
        width_px: u32,
        height_px: u32,
        seed: u64,
    ) -> opencv::Result<RigCameras> {
        let (lo, hi) = phantom.bounds_mm();
        let centre = (lo + hi) * 0.5;
        let extent = (hi - lo).max();
        let distance = 1.6 * extent;
        // Horizontal field of view covering the phantom's length with margin.
        let fov = 2.0 * (0.6 * extent / distance).atan().to_degrees();
        let up = -Vector3::x();
        let left = PinholeCamera::look_at(
            centre - Vector3::y() * distance,
            centre,
            up,
            width_px,
            height_px,
            fov,
        );
        let side = 30f64.to_radians();
        let right = PinholeCamera::look_at(
            centre + Vector3::new(side.sin(), -side.cos(), 0.0) * distance,
            centre,
            up,
            width_px,
            height_px,
            fov,
        );
        let style = SceneStyle::default();
        let references = [
            render::background(&left, &style, seed)?,
            render::background(&right, &style, seed.wrapping_add(1))?,
        ];
        let port = phantom.port_mm;
        let project = |c: &PinholeCamera| {
            c.project(&port).map(|(p, _)| [p.x, p.y]).ok_or_else(|| {
                opencv::Error::new(opencv::core::StsError, "the port is behind a camera")
            })
        };
        let ports_px = [project(&left)?, project(&right)?];
        // Psi from a grid filling the phantom's bounds.
        let mut pairs = Vec::new();
        let mut world = Vec::new();
        for i in 0..=6 {
            for j in 0..=4 {
                for k in 0..=10 {
                    let p = Vector3::new(
                        lo.x + (hi.x - lo.x) * i as f64 / 6.0,
                        lo.y + (hi.y - lo.y) * j as f64 / 4.0,
                        lo.z + (hi.z - lo.z) * k as f64 / 10.0,
                    );
                    if let (Some((l, _)), Some((r, _))) = (left.project(&p), right.project(&p)) {
                        pairs.push(([l.x, l.y], [r.x, r.y]));
                        world.push(p);
                    }
                }
            }
        }
        let psi = PsiMapping::fit(&pairs, &world)
            .ok_or_else(|| opencv::Error::new(opencv::core::StsError, "Psi fit failed"))?;
        Ok(RigCameras {
            left,
            right,
            psi,
            style,
            references,
            ports_px,
            flicker_gray: 1.5,
        })
    }

    /// Renders the catheter centerline (port first, mm) in both cameras.
    /// `right_centerline_mm` is what the right camera saw instead, under an
    /// unsynchronised capture (the centerline from slightly earlier).
    pub fn render(
        &self,
        t_s: f64,
        centerline_mm: &[Vector3<f64>],
        right_centerline_mm: Option<&[Vector3<f64>]>,
        diameter_mm: f64,
        seed: u64,
    ) -> opencv::Result<StereoPair> {
        let right = right_centerline_mm.unwrap_or(centerline_mm);
        self.render_exposure(t_s, &[centerline_mm], &[right], diameter_mm, seed)
    }

    /// Renders each camera's exposure: the average of the catheter drawn at
    /// every centerline of `left` / `right` (positions during the shutter
    /// time; one centerline = no motion blur).
    pub fn render_exposure(
        &self,
        t_s: f64,
        left: &[&[Vector3<f64>]],
        right: &[&[Vector3<f64>]],
        diameter_mm: f64,
        seed: u64,
    ) -> opencv::Result<StereoPair> {
        let flicker = |k: u64| {
            // Deterministic, zero-mean brightness change per frame and camera.
            let h = (seed ^ k).wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 11;
            (h as f64 / (1u64 << 53) as f64 - 0.5) * 2.0 * 1.7 * self.flicker_gray
        };
        let expose = |camera: &PinholeCamera,
                      reference: &Mat,
                      samples: &[&[Vector3<f64>]],
                      k: u64| {
            let draw = |j: usize, centerline: &[Vector3<f64>]| {
                render::catheter_image(
                    camera,
                    reference,
                    centerline,
                    diameter_mm,
                    &self.style,
                    seed.wrapping_add(7 * k + 101 * j as u64),
                )
            };
            if let [centerline] = samples {
                // One exposure: no average to take, the flicker in one pass.
                let mut flickered = Mat::default();
                draw(0, centerline)?.convert_to(
                    &mut flickered,
                    opencv::core::CV_8U,
                    1.0,
                    flicker(k),
                )?;
                return Ok(flickered);
            }
            let mut sum = Mat::default();
            for (j, centerline) in samples.iter().enumerate() {
                let image = draw(j, centerline)?;
                let mut as_float = Mat::default();
                image.convert_to(&mut as_float, opencv::core::CV_32F, 1.0, 0.0)?;
                if j == 0 {
                    sum = as_float;
                } else {
                    let mut next = Mat::default();
                    opencv::core::add(&sum, &as_float, &mut next, &opencv::core::no_array(), -1)?;
                    sum = next;
                }
            }
            let mut image = Mat::default();
            let n = samples.len().max(1) as f64;
            sum.convert_to(&mut image, opencv::core::CV_8U, 1.0 / n, flicker(k))?;
            Ok::<Mat, opencv::Error>(image)
        };
        Ok(StereoPair {
            t_s,
            left: expose(&self.left, &self.references[0], left, 1)?,
            right: expose(&self.right, &self.references[1], right, 2)?,
        })
    }

    /// The real stereo pipeline on these cameras (pinhole model).
    pub fn sensor(&self) -> opencv::Result<StereoShapeSensor> {
        Ok(StereoShapeSensor::new(
            self.left.clone(),
            self.right.clone(),
            self.psi.clone(),
            [
                self.references[0].try_clone()?,
                self.references[1].try_clone()?,
            ],
            self.ports_px,
            StereoModel::Pinhole,
        ))
    }
}
