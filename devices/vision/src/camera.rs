//! Pinhole camera (no distortion in projection; OpenCV's calibration may
//! estimate distortion, which `triangulate` then removes from pixels first).
//!
//! Frames: world (the rig, mm) -> camera by X_c = R X_w + t (mm); pixel
//! (u right, v down) = (fx x / z + cx, fy y / z + cy).

use nalgebra::{Matrix3, Matrix3x4, Rotation3, Vector2, Vector3};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PinholeCamera {
    pub width_px: u32,
    pub height_px: u32,
    pub fx_px: f64,
    pub fy_px: f64,
    pub cx_px: f64,
    pub cy_px: f64,
    /// OpenCV distortion (k1, k2, p1, p2, k3); zeros for an ideal camera.
    pub distortion: [f64; 5],
    /// Rotation world -> camera, row-major.
    pub rotation_world_to_camera: [[f64; 3]; 3],
    /// Translation t of X_c = R X_w + t, mm.
    pub translation_mm: [f64; 3],
}

impl PinholeCamera {
    /// A camera at `position_mm` looking at `target_mm`, with image "up"
    /// towards `up` (z_c forward, x_c right, y_c down); focal length from the
    /// horizontal field of view.
    pub fn look_at(
        position_mm: Vector3<f64>,
        target_mm: Vector3<f64>,
        up: Vector3<f64>,
        width_px: u32,
        height_px: u32,
        horizontal_fov_deg: f64,
    ) -> PinholeCamera {
        let z = (target_mm - position_mm).normalize();
        let x = z.cross(&up).normalize();
        let y = z.cross(&x);
        let r = Matrix3::from_rows(&[x.transpose(), y.transpose(), z.transpose()]);
        let t = -(r * position_mm);
        let f = 0.5 * width_px as f64 / (0.5 * horizontal_fov_deg.to_radians()).tan();
        PinholeCamera {
            width_px,
            height_px,
            fx_px: f,
            fy_px: f,
            cx_px: 0.5 * width_px as f64,
            cy_px: 0.5 * height_px as f64,
            distortion: [0.0; 5],
            rotation_world_to_camera: [0, 1, 2].map(|i| [r[(i, 0)], r[(i, 1)], r[(i, 2)]]),
            translation_mm: [t.x, t.y, t.z],
        }
    }

    pub fn rotation(&self) -> Rotation3<f64> {
        let m = Matrix3::from_fn(|i, j| self.rotation_world_to_camera[i][j]);
        Rotation3::from_matrix_unchecked(m)
    }

    pub fn translation(&self) -> Vector3<f64> {
        Vector3::from(self.translation_mm)
    }

    pub fn intrinsics(&self) -> Matrix3<f64> {
        Matrix3::new(
            self.fx_px, 0.0, self.cx_px, 0.0, self.fy_px, self.cy_px, 0.0, 0.0, 1.0,
        )
    }

    /// P = K [R | t], 3 x 4.
    pub fn projection_matrix(&self) -> Matrix3x4<f64> {
        let rt = Matrix3x4::from_fn(|i, j| {
            if j < 3 {
                self.rotation_world_to_camera[i][j]
            } else {
                self.translation_mm[i]
            }
        });
        self.intrinsics() * rt
    }

    /// World point in camera coordinates, mm.
    pub fn to_camera(&self, world_mm: &Vector3<f64>) -> Vector3<f64> {
        self.rotation() * world_mm + self.translation()
    }

    /// Pixel of a world point (ideal pinhole), and its depth z_c in mm;
    /// None behind the camera.
    pub fn project(&self, world_mm: &Vector3<f64>) -> Option<(Vector2<f64>, f64)> {
        let c = self.to_camera(world_mm);
        (c.z > 1e-9).then(|| {
            (
                Vector2::new(
                    self.fx_px * c.x / c.z + self.cx_px,
                    self.fy_px * c.y / c.z + self.cy_px,
                ),
                c.z,
            )
        })
    }

    /// Camera centre in world coordinates, mm.
    pub fn centre_mm(&self) -> Vector3<f64> {
        -(self.rotation().inverse() * self.translation())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn look_at_puts_the_target_at_the_principal_point() {
        let cam = PinholeCamera::look_at(
            Vector3::new(0.0, -400.0, 300.0),
            Vector3::new(50.0, 0.0, 0.0),
            Vector3::z(),
            1920,
            1080,
            60.0,
        );
        let (px, depth) = cam.project(&Vector3::new(50.0, 0.0, 0.0)).unwrap();
        assert!((px - Vector2::new(960.0, 540.0)).norm() < 1e-9);
        assert!((depth - (50f64.powi(2) + 400f64.powi(2) + 300f64.powi(2)).sqrt()).abs() < 1e-9);
        // Up in the world is up (smaller v) in the image.
        let (above, _) = cam.project(&Vector3::new(50.0, 0.0, 10.0)).unwrap();
        assert!(above.y < 540.0);
        assert!((cam.centre_mm() - Vector3::new(0.0, -400.0, 300.0)).norm() < 1e-9);
        // P X agrees with project().
        let x = Vector3::new(12.0, 30.0, -5.0);
        let h = cam.projection_matrix() * x.push(1.0);
        let (p, _) = cam.project(&x).unwrap();
        assert!((Vector2::new(h.x / h.z, h.y / h.z) - p).norm() < 1e-9);
    }
}
