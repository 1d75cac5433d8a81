//! Stereo and monoplane shape sensors: images to a [`Frame`] of ordered 3D
//! points (port first), the file contract every later stage reads.

use super::calibrate::StereoCalibration;
use super::camera::PinholeCamera;
use super::psi::PsiMapping;
use super::segment::{SegmentError, SegmentationParams, Tracker};
use super::source::StereoPair;
use super::triangulate::{correspond, triangulate_pinhole, triangulate_psi, Correspondence};
use devices::input::Frame;
use nalgebra::Vector3;
use opencv::core::Mat;

/// Which stereo model turns pixel pairs into points.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StereoModel {
    /// Calibrated pinhole pair with epipolar correspondence (default).
    Pinhole,
    /// The thesis's linear Psi with equal-arc-length correspondence.
    Psi,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SensorError {
    #[error("{camera} camera: {error}")]
    Segment {
        camera: &'static str,
        error: SegmentError,
    },
    #[error("only {0} points matched between the two views")]
    TooFewMatches(usize),
    #[error("opencv: {0}")]
    OpenCv(String),
}

/// Images of a calibrated stereo pair to catheter points.
pub struct StereoShapeSensor {
    pub left: PinholeCamera,
    pub right: PinholeCamera,
    /// The thesis's linear mapping, for [`StereoModel::Psi`].
    pub psi: PsiMapping,
    /// Each camera's image of the scene without the catheter.
    pub references: [Mat; 2],
    /// Each camera's port (catheter entry) pixel.
    pub ports_px: [[f64; 2]; 2],
    pub model: StereoModel,
    pub params: SegmentationParams,
    /// Points per frame, at most.
    pub max_points: usize,
    trackers: [Tracker; 2],
    /// Each camera's segmented centerline of the last frame, pixels (for
    /// [`StereoShapeSensor::previews`]).
    last_paths_px: [Vec<[f64; 2]>; 2],
}

impl StereoShapeSensor {
    /// A sensor on a saved calibration.
    pub fn from_calibration(
        calibration: &StereoCalibration,
        references: [Mat; 2],
        ports_px: [[f64; 2]; 2],
        model: StereoModel,
    ) -> Self {
        StereoShapeSensor::new(
            calibration.left.clone(),
            calibration.right.clone(),
            calibration.psi.clone(),
            references,
            ports_px,
            model,
        )
    }

    pub fn new(
        left: PinholeCamera,
        right: PinholeCamera,
        psi: PsiMapping,
        references: [Mat; 2],
        ports_px: [[f64; 2]; 2],
        model: StereoModel,
    ) -> Self {
        StereoShapeSensor {
            left,
            right,
            psi,
            references,
            ports_px,
            model,
            params: SegmentationParams::default(),
            max_points: 400,
            trackers: [Tracker::new(), Tracker::new()],
            last_paths_px: [Vec::new(), Vec::new()],
        }
    }

    /// Previews of `pair` (the pair [`StereoShapeSensor::frame`] read last)
    /// with its segmentation drawn over them, for the console.
    pub fn previews(&self, pair: &StereoPair) -> opencv::Result<Vec<protocol::CameraPreview>> {
        [(&pair.left, "left"), (&pair.right, "right")]
            .into_iter()
            .enumerate()
            .map(|(k, (image, camera))| {
                crate::preview::preview(
                    camera,
                    pair.t_s,
                    image,
                    &self.last_paths_px[k],
                    self.ports_px[k],
                )
            })
            .collect()
    }

    /// The frame of one stereo pair.
    pub fn frame(&mut self, pair: &StereoPair) -> Result<Frame, SensorError> {
        for (k, (image, camera)) in [(&pair.left, "left"), (&pair.right, "right")]
            .into_iter()
            .enumerate()
        {
            let seg = self.trackers[k]
                .segment(image, &self.references[k], self.ports_px[k], &self.params)
                .map_err(|error| SensorError::Segment { camera, error })?;
            self.last_paths_px[k] = seg.path_px;
        }
        let paths = &self.last_paths_px;
        let points = match self.model {
            StereoModel::Pinhole => {
                let cams = (&self.left, &self.right);
                let pairs = correspond(
                    &paths[0],
                    &paths[1],
                    Correspondence::Epipolar,
                    Some(cams),
                    self.max_points,
                );
                triangulate_pinhole(cams.0, cams.1, &pairs)
                    .map_err(|e| SensorError::OpenCv(e.to_string()))?
            }
            StereoModel::Psi => {
                let pairs = correspond(
                    &paths[0],
                    &paths[1],
                    Correspondence::EqualArcLength,
                    None,
                    self.max_points,
                );
                triangulate_psi(&self.psi, &pairs)
            }
        };
        if points.len() < 2 {
            return Err(SensorError::TooFewMatches(points.len()));
        }
        Ok(Frame {
            t_s: pair.t_s,
            points_mm: points.iter().map(|p| [p.x, p.y, p.z]).collect(),
            inserted_length_mm: None,
            tip_moment_nmm: None,
        })
    }
}

/// The world point where a pixel's ray meets a plane (pinhole back-projection;
/// for fluoroscopy the camera centre is the X-ray source and the plane the
/// one through the isocentre), or None if the ray is parallel to the plane or
/// meets it behind the camera.
pub fn back_project(
    camera: &PinholeCamera,
    pixel: [f64; 2],
    plane_point_mm: &Vector3<f64>,
    plane_normal: &Vector3<f64>,
) -> Option<Vector3<f64>> {
    let direction_camera = Vector3::new(
        (pixel[0] - camera.cx_px) / camera.fx_px,
        (pixel[1] - camera.cy_px) / camera.fy_px,
        1.0,
    );
    let direction = camera.rotation().inverse() * direction_camera;
    let origin = camera.centre_mm();
    let denominator = plane_normal.dot(&direction);
    if denominator.abs() < 1e-12 {
        return None;
    }
    let t = plane_normal.dot(&(plane_point_mm - origin)) / denominator;
    (t > 0.0).then(|| origin + direction * t)
}

/// One camera (or fluoroscope) and a known plane the catheter lies in:
/// a planar shape.
pub struct MonoplaneShapeSensor {
    pub camera: PinholeCamera,
    pub plane_point_mm: Vector3<f64>,
    pub plane_normal: Vector3<f64>,
    pub reference: Mat,
    pub port_px: [f64; 2],
    pub params: SegmentationParams,
    tracker: Tracker,
}

impl MonoplaneShapeSensor {
    pub fn new(
        camera: PinholeCamera,
        plane_point_mm: Vector3<f64>,
        plane_normal: Vector3<f64>,
        reference: Mat,
        port_px: [f64; 2],
    ) -> Self {
        MonoplaneShapeSensor {
            camera,
            plane_point_mm,
            plane_normal: plane_normal.normalize(),
            reference,
            port_px,
            params: SegmentationParams::default(),
            tracker: Tracker::new(),
        }
    }

    pub fn frame(&mut self, t_s: f64, image: &Mat) -> Result<Frame, SensorError> {
        let seg = self
            .tracker
            .segment(image, &self.reference, self.port_px, &self.params)
            .map_err(|error| SensorError::Segment {
                camera: "monoplane",
                error,
            })?;
        let points: Vec<[f64; 3]> = seg
            .path_px
            .iter()
            .filter_map(|px| {
                back_project(&self.camera, *px, &self.plane_point_mm, &self.plane_normal)
            })
            .map(|p| [p.x, p.y, p.z])
            .collect();
        if points.len() < 2 {
            return Err(SensorError::TooFewMatches(points.len()));
        }
        Ok(Frame {
            t_s,
            points_mm: points,
            inserted_length_mm: None,
            tip_moment_nmm: None,
        })
    }
}
