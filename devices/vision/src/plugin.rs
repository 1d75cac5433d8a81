//! The stereo cameras as a shape-sensor plugin, configured by one JSON file:
//!
//! ```json
//! {"calibration": "calib.json",
//!  "source": {"cameras": [0, 1], "width": 1920, "height": 1080}
//!          | {"videos": ["left.avi", "right.avi"]}
//!          | {"images": ["left/", "right/"], "fps": 30},
//!  "references": ["left-empty.png", "right-empty.png"],
//!  "ports_px": [[x, y], [x, y]],
//!  "model": "pinhole" | "psi"}
//! ```
//! Relative paths are relative to the configuration file. Finite sources
//! (videos, images) loop, like the frames replay.

use super::calibrate::StereoCalibration;
use super::sensor::{StereoModel, StereoShapeSensor};
use super::source::{CapturePair, ImageSequencePair, StereoSource};
use devices::health::DeviceHealth;
use devices::replay::Reading;
use devices::shape_sensor::ShapeSensor;
use opencv::core::Mat;
use opencv::imgcodecs;
use opencv::prelude::*;
use protocol::{DeviceKind, DeviceStatus};
use serde::Deserialize;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::watch;

/// Device id of the stereo shape sensor.
pub const STEREO_ID: &str = "stereo";

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ConfigFile {
    calibration: PathBuf,
    source: SourceConfig,
    references: [PathBuf; 2],
    ports_px: [[f64; 2]; 2],
    #[serde(default = "default_model")]
    model: String,
}

fn default_model() -> String {
    "pinhole".into()
}

#[derive(Debug, Deserialize)]
#[serde(untagged, deny_unknown_fields)]
enum SourceConfig {
    Cameras {
        cameras: [i32; 2],
        width: Option<u32>,
        height: Option<u32>,
    },
    Videos {
        videos: [PathBuf; 2],
    },
    Images {
        images: [PathBuf; 2],
        fps: Option<f64>,
    },
}

/// How to (re)open the source.
#[derive(Debug, Clone)]
enum SourceSpec {
    Cameras([i32; 2], u32, u32),
    Videos([PathBuf; 2]),
    Images([PathBuf; 2], f64),
}

impl SourceSpec {
    fn open(&self) -> Result<Box<dyn StereoSource>, String> {
        match self {
            SourceSpec::Cameras([l, r], w, h) => Ok(Box::new(
                CapturePair::cameras(*l, *r, *w, *h).map_err(|e| e.to_string())?,
            )),
            SourceSpec::Videos([l, r]) => Ok(Box::new(
                CapturePair::videos(l, r).map_err(|e| e.to_string())?,
            )),
            SourceSpec::Images([l, r], fps) => Ok(Box::new(
                ImageSequencePair::new(l, r, 1.0 / fps).map_err(|e| e.to_string())?,
            )),
        }
    }

    fn loops(&self) -> bool {
        !matches!(self, SourceSpec::Cameras(..))
    }
}

/// Stereo cameras (or recordings of them) as a live shape sensor.
pub struct StereoPlugin {
    sensor: StereoShapeSensor,
    spec: SourceSpec,
    health: Arc<DeviceHealth>,
}

fn read_gray(path: &Path) -> Result<Mat, String> {
    let image = imgcodecs::imread(path.to_string_lossy().as_ref(), imgcodecs::IMREAD_GRAYSCALE)
        .map_err(|e| e.to_string())?;
    if image.empty() {
        return Err(format!("{}: cannot read as an image", path.display()));
    }
    Ok(image)
}

impl StereoPlugin {
    /// Loads a stereo configuration (see the module docs); errors name the
    /// file and, for malformed JSON, the line.
    pub fn load(config: &Path) -> Result<StereoPlugin, String> {
        let name = config.display().to_string();
        let text =
            std::fs::read_to_string(config).map_err(|e| format!("{name}: cannot read: {e}"))?;
        let file: ConfigFile =
            serde_json::from_str(&text).map_err(|e| format!("{name}:{}: {e}", e.line()))?;
        let base = config.parent().unwrap_or(Path::new("."));
        let resolve = |p: &PathBuf| {
            if p.is_absolute() {
                p.clone()
            } else {
                base.join(p)
            }
        };
        let calibration =
            StereoCalibration::load(&resolve(&file.calibration)).map_err(|e| e.to_string())?;
        let references = [
            read_gray(&resolve(&file.references[0]))?,
            read_gray(&resolve(&file.references[1]))?,
        ];
        let model = match file.model.as_str() {
            "pinhole" => StereoModel::Pinhole,
            "psi" => StereoModel::Psi,
            other => {
                return Err(format!(
                    "{name}: field `model`: expected \"pinhole\" or \"psi\", got {other:?}"
                ))
            }
        };
        let spec = match &file.source {
            SourceConfig::Cameras {
                cameras,
                width,
                height,
            } => SourceSpec::Cameras(*cameras, width.unwrap_or(1920), height.unwrap_or(1080)),
            SourceConfig::Videos { videos } => {
                SourceSpec::Videos([resolve(&videos[0]), resolve(&videos[1])])
            }
            SourceConfig::Images { images, fps } => {
                let fps = fps.unwrap_or(30.0);
                if !(fps.is_finite() && fps > 0.0) {
                    return Err(format!(
                        "{name}: field `source.fps`: must be a positive rate in Hz, got {fps}"
                    ));
                }
                SourceSpec::Images([resolve(&images[0]), resolve(&images[1])], fps)
            }
        };
        // Open once now so that a bad source fails at start-up, not later.
        let description = spec.open()?.describe();
        let sensor =
            StereoShapeSensor::from_calibration(&calibration, references, file.ports_px, model);
        let health = DeviceHealth::new(
            STEREO_ID,
            DeviceKind::ShapeSensor,
            &description,
            Duration::from_secs(1),
        );
        Ok(StereoPlugin {
            sensor,
            spec,
            health,
        })
    }

    /// Runs on the calling (blocking) thread until every receiver is gone.
    fn run_blocking(mut self, out: watch::Sender<Option<Reading>>) {
        let mut frame_count = 0u64;
        let mut previews_due = crate::preview::PreviewClock::default();
        let mut time_offset_s = 0.0;
        let mut last_t_s = 0.0;
        while !out.is_closed() {
            let mut source = match self.spec.open() {
                Ok(source) => source,
                Err(e) => {
                    self.health.set_status(DeviceStatus::Disconnected, e);
                    std::thread::sleep(Duration::from_secs(1));
                    continue;
                }
            };
            let opened = Instant::now();
            loop {
                match source.next_pair() {
                    Ok(Some(mut pair)) => {
                        // Loops continue the clock; files are paced at their timestamps.
                        pair.t_s += time_offset_s;
                        last_t_s = pair.t_s;
                        if self.spec.loops() {
                            let due = Duration::from_secs_f64((pair.t_s - time_offset_s).max(0.0));
                            if let Some(wait) = due.checked_sub(opened.elapsed()) {
                                std::thread::sleep(wait);
                            }
                        }
                        let captured_at = Instant::now();
                        match self.sensor.frame(&pair) {
                            Ok(frame) => {
                                frame_count += 1;
                                let previews = previews_due
                                    .due(pair.t_s)
                                    .then(|| self.sensor.previews(&pair).ok().map(Arc::new))
                                    .flatten();
                                let delivered_at = Instant::now();
                                out.send_replace(Some(Reading {
                                    source_id: STEREO_ID,
                                    frame: Arc::new(frame),
                                    reference: None,
                                    frame_count,
                                    delivered_at,
                                    captured_at,
                                    previews,
                                }));
                                self.health.record_sample(delivered_at);
                            }
                            Err(e) => self.health.record_error(e.to_string()),
                        }
                        if out.is_closed() {
                            return;
                        }
                    }
                    Ok(None) => break,
                    Err(e) => {
                        self.health.record_error(e.to_string());
                        self.health
                            .set_status(DeviceStatus::Disconnected, e.to_string());
                        break;
                    }
                }
            }
            time_offset_s = last_t_s + 1.0 / 30.0;
        }
    }
}

impl ShapeSensor for StereoPlugin {
    fn health(&self) -> Vec<Arc<DeviceHealth>> {
        vec![self.health.clone()]
    }

    fn calibration(&self) -> Option<serde_json::Value> {
        let s = &self.sensor;
        Some(serde_json::json!({
            "left": s.left, "right": s.right, "psi": s.psi,
            "ports_px": s.ports_px, "model": format!("{:?}", s.model),
        }))
    }

    fn spawn(self: Box<Self>, out: watch::Sender<Option<Reading>>) -> tokio::task::JoinHandle<()> {
        tokio::task::spawn_blocking(move || self.run_blocking(out))
    }
}
