//! Image sources and shape sensors on rendered scenes of the synthetic bench.

use nalgebra::Vector3;
use opencv::core::{Mat, Size, Vector};
use opencv::prelude::*;
use opencv::{imgcodecs, imgproc, videoio};
use sim::render::{add_noise, background, catheter_image, SceneStyle};
use sim::stereo_bench;
use vision::psi::PsiMapping;
use vision::sensor::{back_project, MonoplaneShapeSensor, StereoModel, StereoShapeSensor};
use vision::source::{CapturePair, ImageSequencePair, SourceError, StereoSource};

fn distance_rms(points: &[[f64; 3]], curve: &[Vector3<f64>]) -> f64 {
    let d = |p: &[f64; 3]| {
        let p = Vector3::from(*p);
        curve
            .iter()
            .map(|q| (p - q).norm())
            .fold(f64::INFINITY, f64::min)
    };
    (points.iter().map(|p| d(p).powi(2)).sum::<f64>() / points.len() as f64).sqrt()
}

/// A Psi fitted on a volume around the bench (for the Psi model).
fn bench_psi() -> PsiMapping {
    let (left, right) = stereo_bench::cameras();
    let (pairs, world) = stereo_bench::volume_correspondences(&left, &right);
    PsiMapping::fit(&pairs, &world).unwrap()
}

/// Rendered stereo frames, the two references, and each frame's true curve.
struct Insertion {
    images: Vec<[Mat; 2]>,
    references: [Mat; 2],
    curves: Vec<Vec<Vector3<f64>>>,
}

/// Frames of an insertion: the visible catheter grows from 60 % to 100 %.
fn insertion_images(frames: usize) -> Insertion {
    let (left, right) = stereo_bench::cameras();
    let style = SceneStyle::default();
    let full = stereo_bench::catheter_curve(2000);
    let backgrounds = [
        background(&left, &style, 1).unwrap(),
        background(&right, &style, 2).unwrap(),
    ];
    let mut references = [
        backgrounds[0].try_clone().unwrap(),
        backgrounds[1].try_clone().unwrap(),
    ];
    for (k, r) in references.iter_mut().enumerate() {
        add_noise(r, style.noise_gray, 5 + k as u64).unwrap();
    }
    let mut images = Vec::new();
    let mut curves = Vec::new();
    for f in 0..frames {
        let visible = 1200 + 800 * f / (frames - 1).max(1);
        let curve = full[..visible].to_vec();
        let render = |k: usize, camera| {
            catheter_image(
                camera,
                &backgrounds[k],
                &curve,
                2.14,
                &style,
                100 + 2 * f as u64 + k as u64,
            )
            .unwrap()
        };
        images.push([render(0, &left), render(1, &right)]);
        curves.push(curve);
    }
    Insertion {
        images,
        references,
        curves,
    }
}

fn ports() -> [[f64; 2]; 2] {
    let (left, right) = stereo_bench::cameras();
    let origin = Vector3::zeros();
    [left, right].map(|c| {
        let p = c.project(&origin).unwrap().0;
        [p.x, p.y]
    })
}

#[test]
fn image_sequences_feed_the_stereo_sensor_frame_by_frame() {
    let dir = tempfile::tempdir().unwrap();
    let Insertion {
        images,
        references,
        curves,
    } = insertion_images(4);
    for side in ["l", "r"] {
        std::fs::create_dir_all(dir.path().join(side)).unwrap();
    }
    for (f, pair) in images.iter().enumerate() {
        for (k, side) in ["l", "r"].iter().enumerate() {
            let path = dir.path().join(side).join(format!("{f:04}.png"));
            assert!(imgcodecs::imwrite(path.to_str().unwrap(), &pair[k], &Vector::new()).unwrap());
        }
    }
    let described =
        ImageSequencePair::new(&dir.path().join("l"), &dir.path().join("r"), 1.0 / 30.0).unwrap();
    assert!(described.describe().contains("image sequences"));
    let (left, right) = stereo_bench::cameras();
    for model in [StereoModel::Pinhole, StereoModel::Psi] {
        let mut source =
            ImageSequencePair::new(&dir.path().join("l"), &dir.path().join("r"), 1.0 / 30.0)
                .unwrap();
        let refs = [
            references[0].try_clone().unwrap(),
            references[1].try_clone().unwrap(),
        ];
        let mut sensor = StereoShapeSensor::new(
            left.clone(),
            right.clone(),
            bench_psi(),
            refs,
            ports(),
            model,
        );
        let mut count = 0;
        while let Some(pair) = source.next_pair().unwrap() {
            let frame = sensor.frame(&pair).unwrap();
            assert!((frame.t_s - count as f64 / 30.0).abs() < 1e-12);
            let rms = distance_rms(&frame.points_mm, &curves[count]);
            let bound = if model == StereoModel::Pinhole {
                1.0
            } else {
                3.0
            };
            assert!(rms < bound, "{model:?} frame {count}: {rms} mm RMS");
            // Port first: the first point is at the origin of the bench.
            assert!(
                Vector3::from(frame.points_mm[0]).norm() < 3.0,
                "{model:?}: {:?}",
                frame.points_mm[0]
            );
            count += 1;
        }
        assert_eq!(count, 4);
    }
}

#[test]
fn a_pair_of_video_files_replays_with_file_timestamps() {
    let dir = tempfile::tempdir().unwrap();
    let Insertion {
        images,
        references,
        curves,
    } = insertion_images(3);
    let fps = 30.0;
    let fourcc = videoio::VideoWriter::fourcc('M', 'J', 'P', 'G').unwrap();
    for (k, name) in ["left.avi", "right.avi"].iter().enumerate() {
        let path = dir.path().join(name);
        let mut writer = videoio::VideoWriter::new(
            path.to_str().unwrap(),
            fourcc,
            fps,
            Size::new(1920, 1080),
            true,
        )
        .unwrap();
        assert!(
            writer.is_opened().unwrap(),
            "this OpenCV cannot write MJPG video"
        );
        for pair in &images {
            let mut color = Mat::default();
            imgproc::cvt_color(&pair[k], &mut color, imgproc::COLOR_GRAY2BGR, 0).unwrap();
            writer.write(&color).unwrap();
        }
        writer.release().unwrap();
    }
    let mut source =
        CapturePair::videos(&dir.path().join("left.avi"), &dir.path().join("right.avi")).unwrap();
    let (left, right) = stereo_bench::cameras();
    let mut sensor = StereoShapeSensor::new(
        left,
        right,
        bench_psi(),
        references,
        ports(),
        StereoModel::Pinhole,
    );
    let mut times = Vec::new();
    while let Some(pair) = source.next_pair().unwrap() {
        let frame = sensor.frame(&pair).unwrap();
        let rms = distance_rms(&frame.points_mm, &curves[times.len()]);
        // MJPG compression blurs edges a little.
        assert!(rms < 1.0, "video frame {}: {rms} mm RMS", times.len());
        times.push(pair.t_s);
    }
    assert_eq!(times.len(), 3);
    for w in times.windows(2) {
        assert!((w[1] - w[0] - 1.0 / fps).abs() < 1e-3, "{times:?}");
    }
    assert!(matches!(
        CapturePair::videos(&dir.path().join("none.avi"), &dir.path().join("right.avi")),
        Err(SourceError::Open(_))
    ));
}

#[test]
fn a_missing_camera_is_a_clear_error() {
    let err = CapturePair::cameras(90, 91, 1920, 1080)
        .err()
        .expect("no /dev/video90 here");
    assert!(err.to_string().contains("/dev/video90"), "{err}");
}

#[test]
fn monoplane_back_projects_a_planar_catheter_onto_its_plane() {
    let (camera, _) = stereo_bench::cameras();
    let style = SceneStyle::default();
    // A catheter lying in the plane z = 8 mm.
    let curve: Vec<Vector3<f64>> = (0..2000)
        .map(|i| {
            let t = 150.0 * i as f64 / 1999.0;
            Vector3::new(t, 25.0 * (t / 45.0).sin(), 8.0)
        })
        .collect();
    let plane_point = Vector3::new(0.0, 0.0, 8.0);
    let back = background(&camera, &style, 3).unwrap();
    let mut reference = back.try_clone().unwrap();
    add_noise(&mut reference, style.noise_gray, 4).unwrap();
    let image = catheter_image(&camera, &back, &curve, 2.14, &style, 5).unwrap();
    let port = camera.project(&curve[0]).unwrap().0;
    let mut sensor = MonoplaneShapeSensor::new(
        camera.clone(),
        plane_point,
        Vector3::z(),
        reference,
        [port.x, port.y],
    );
    let frame = sensor.frame(0.5, &image).unwrap();
    assert!(
        frame.points_mm.iter().all(|p| (p[2] - 8.0).abs() < 1e-9),
        "points leave the plane"
    );
    let rms = distance_rms(&frame.points_mm, &curve);
    assert!(rms < 1.0, "monoplane {rms} mm RMS");
    // A ray parallel to the plane meets it nowhere.
    let c = camera.centre_mm();
    let along = camera
        .project(&(c + Vector3::new(100.0, 2000.0, 0.0)))
        .map(|(p, _)| [p.x, p.y]);
    if let Some(px) = along {
        assert!(back_project(&camera, px, &c, &Vector3::z()).is_none());
    }
}
