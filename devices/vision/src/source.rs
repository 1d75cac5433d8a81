//! Where stereo images come from, behind one trait: two V4L2 cameras or a
//! pair of video files (OpenCV `VideoCapture`), or two image sequences.

use opencv::core::Mat;
use opencv::prelude::*;
use opencv::{imgcodecs, imgproc, videoio};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// One stereo exposure: gray images and the time they were taken, s.
#[derive(Debug)]
pub struct StereoPair {
    pub t_s: f64,
    pub left: Mat,
    pub right: Mat,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SourceError {
    #[error("cannot open {0}")]
    Open(String),
    #[error("{0}: {1}")]
    Read(String, String),
    #[error("{0}")]
    Input(String),
}

/// A source of stereo pairs.
pub trait StereoSource: Send {
    /// The next pair; None when a finite source (files) is exhausted.
    fn next_pair(&mut self) -> Result<Option<StereoPair>, SourceError>;
    /// What it reads from, for the devices panel.
    fn describe(&self) -> String;
}

fn gray(image: Mat, what: &str) -> Result<Mat, SourceError> {
    if image.channels() == 1 {
        return Ok(image);
    }
    let mut out = Mat::default();
    imgproc::cvt_color(&image, &mut out, imgproc::COLOR_BGR2GRAY, 0)
        .map_err(|e| SourceError::Read(what.into(), e.to_string()))?;
    Ok(out)
}

/// Two cameras or two video files. Both are grabbed before either is
/// decoded, so the exposures are as close in time as the devices allow
/// (unsynchronised USB cameras still skew by up to a frame).
pub struct CapturePair {
    left: videoio::VideoCapture,
    right: videoio::VideoCapture,
    label: String,
    /// Timestamps from the file (videos) or the wall clock (cameras).
    file_time: bool,
    started: Instant,
}

impl CapturePair {
    /// V4L2 devices /dev/video{left} and /dev/video{right}.
    pub fn cameras(
        left: i32,
        right: i32,
        width: u32,
        height: u32,
    ) -> Result<CapturePair, SourceError> {
        let open = |index: i32| -> Result<videoio::VideoCapture, SourceError> {
            let name = format!("camera /dev/video{index}");
            let mut capture = videoio::VideoCapture::new(index, videoio::CAP_V4L2)
                .map_err(|e| SourceError::Open(format!("{name}: {e}")))?;
            if !capture.is_opened().unwrap_or(false) {
                return Err(SourceError::Open(name));
            }
            let _ = capture.set(videoio::CAP_PROP_FRAME_WIDTH, width as f64);
            let _ = capture.set(videoio::CAP_PROP_FRAME_HEIGHT, height as f64);
            Ok(capture)
        };
        Ok(CapturePair {
            left: open(left)?,
            right: open(right)?,
            label: format!("stereo cameras /dev/video{left} + /dev/video{right}"),
            file_time: false,
            started: Instant::now(),
        })
    }

    /// Two video files, timestamped by the left file's position.
    pub fn videos(left: &Path, right: &Path) -> Result<CapturePair, SourceError> {
        let open = |path: &Path| -> Result<videoio::VideoCapture, SourceError> {
            let name = path.display().to_string();
            if !path.is_file() {
                return Err(SourceError::Open(format!("{name}: no such file")));
            }
            let capture =
                videoio::VideoCapture::from_file(path.to_string_lossy().as_ref(), videoio::CAP_ANY)
                    .map_err(|e| SourceError::Open(format!("{name}: {e}")))?;
            if !capture.is_opened().unwrap_or(false) {
                return Err(SourceError::Open(format!(
                    "{name} (missing, or a format OpenCV cannot decode)"
                )));
            }
            Ok(capture)
        };
        Ok(CapturePair {
            left: open(left)?,
            right: open(right)?,
            label: format!("stereo videos {} + {}", left.display(), right.display()),
            file_time: true,
            started: Instant::now(),
        })
    }
}

impl StereoSource for CapturePair {
    fn next_pair(&mut self) -> Result<Option<StereoPair>, SourceError> {
        let err = |e: opencv::Error| SourceError::Read(self.label.clone(), e.to_string());
        let grabbed_left = self.left.grab().map_err(err)?;
        let grabbed_right = self.right.grab().map_err(err)?;
        let t_s = if self.file_time {
            self.left.get(videoio::CAP_PROP_POS_MSEC).map_err(err)? / 1e3
        } else {
            self.started.elapsed().as_secs_f64()
        };
        if !(grabbed_left && grabbed_right) {
            return if self.file_time {
                Ok(None)
            } else {
                Err(SourceError::Read(
                    self.label.clone(),
                    "a camera stopped delivering frames".into(),
                ))
            };
        }
        let (mut left, mut right) = (Mat::default(), Mat::default());
        self.left.retrieve(&mut left, 0).map_err(err)?;
        self.right.retrieve(&mut right, 0).map_err(err)?;
        Ok(Some(StereoPair {
            t_s,
            left: gray(left, &self.label)?,
            right: gray(right, &self.label)?,
        }))
    }

    fn describe(&self) -> String {
        self.label.clone()
    }
}

/// Whether a file name has an image extension OpenCV reads.
pub fn is_image(path: &Path) -> bool {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase();
    matches!(
        ext.as_str(),
        "png" | "jpg" | "jpeg" | "bmp" | "tif" | "tiff"
    )
}

/// The images in `dir` (whose names contain `name_filter`, if given, case
/// insensitive), sorted by name.
pub fn sorted_images(dir: &Path, name_filter: Option<&str>) -> Result<Vec<PathBuf>, String> {
    let entries =
        std::fs::read_dir(dir).map_err(|e| format!("{}: cannot list: {e}", dir.display()))?;
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| is_image(p))
        .filter(|p| {
            name_filter.is_none_or(|f| {
                p.file_name()
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| n.to_ascii_lowercase().contains(f))
            })
        })
        .collect();
    files.sort();
    Ok(files)
}

/// Two folders of images paired in name order, at a fixed frame interval.
pub struct ImageSequencePair {
    pairs: Vec<(PathBuf, PathBuf)>,
    next: usize,
    interval_s: f64,
    label: String,
}

impl ImageSequencePair {
    /// Every image (png, jpg, bmp, tif) in each folder, sorted by name.
    pub fn new(
        left_dir: &Path,
        right_dir: &Path,
        interval_s: f64,
    ) -> Result<ImageSequencePair, SourceError> {
        let list = |dir: &Path| sorted_images(dir, None).map_err(SourceError::Open);
        let (left, right) = (list(left_dir)?, list(right_dir)?);
        if left.is_empty() || left.len() != right.len() {
            return Err(SourceError::Input(format!(
                "{} has {} images and {} has {}: need the same number, at least one",
                left_dir.display(),
                left.len(),
                right_dir.display(),
                right.len()
            )));
        }
        Ok(ImageSequencePair {
            pairs: left.into_iter().zip(right).collect(),
            next: 0,
            interval_s,
            label: format!(
                "image sequences {} + {}",
                left_dir.display(),
                right_dir.display()
            ),
        })
    }
}

impl StereoSource for ImageSequencePair {
    fn next_pair(&mut self) -> Result<Option<StereoPair>, SourceError> {
        let Some((l, r)) = self.pairs.get(self.next) else {
            return Ok(None);
        };
        let read = |path: &PathBuf| -> Result<Mat, SourceError> {
            let image =
                imgcodecs::imread(path.to_string_lossy().as_ref(), imgcodecs::IMREAD_GRAYSCALE)
                    .map_err(|e| SourceError::Read(path.display().to_string(), e.to_string()))?;
            if image.empty() {
                return Err(SourceError::Read(
                    path.display().to_string(),
                    "not an image".into(),
                ));
            }
            Ok(image)
        };
        let pair = StereoPair {
            t_s: self.next as f64 * self.interval_s,
            left: read(l)?,
            right: read(r)?,
        };
        self.next += 1;
        Ok(Some(pair))
    }

    fn describe(&self) -> String {
        self.label.clone()
    }
}
