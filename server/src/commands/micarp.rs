//! `cathsense micarp`: the MiCarp wrist sensor's tools.

use clap::{Args, Subcommand};
use devices::input::{parse_imu, read_file};
use devices::micarp::calibration::{calibrate, MicarpCalibration};
use devices::micarp::published::PublishedTracker;
use devices::micarp::rotation::RotationTracker;
use std::io::Write;
use std::path::Path;
use std::path::PathBuf;

/// How `micarp angles` turns the boards' readings into a rotation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum AnglesMethod {
    /// The signed, unwrapped rotation about the catheter axis from gravity
    /// and gyros.
    Default,
    /// The thesis's pipeline as printed, a labelled reproduction.
    Published,
}

#[derive(Debug, Args)]
pub struct MicarpArgs {
    #[command(subcommand)]
    pub command: MicarpCommand,
}

#[derive(Debug, Subcommand)]
pub enum MicarpCommand {
    /// Calibrate from a recording (move the wristband through its range,
    /// include a few seconds at rest and some catheter rolls).
    Calibrate {
        #[arg(long, value_name = "FILE")]
        input: PathBuf,
        #[arg(long, value_name = "FILE")]
        out: PathBuf,
    },
    /// Rotation angles and robot increments of a recording.
    Angles {
        #[arg(long, value_name = "FILE")]
        calibration: PathBuf,
        #[arg(long, value_name = "FILE")]
        input: PathBuf,
        /// default (signed, unwrapped rotation about the catheter axis from
        /// gravity and gyros) or published (the thesis's roll/pitch, offline
        /// yaw targets and 4-10-2 network, unsigned spatial angle: a labelled
        /// reproduction; needs --training).
        #[arg(long, value_enum, default_value_t = AnglesMethod::Default, value_name = "METHOD")]
        method: AnglesMethod,
        /// The calibration recording the published network is trained on.
        #[arg(long, value_name = "FILE")]
        training: Option<PathBuf>,
    },
}

fn samples(path: &Path) -> Result<Vec<devices::input::ImuSample>, String> {
    parse_imu(
        &path.display().to_string(),
        &read_file(path).map_err(|e| e.to_string())?,
    )
    .map_err(|e| e.to_string())
}

pub fn run(args: MicarpArgs) -> crate::error::Result<()> {
    match args.command {
        MicarpCommand::Calibrate { input, out } => {
            let calibration =
                calibrate(&samples(&input)?).map_err(|e| format!("{}: {e}", input.display()))?;
            let text = serde_json::to_string_pretty(&calibration).map_err(|e| e.to_string())?;
            std::fs::write(&out, text)
                .map_err(|e| format!("{}: cannot write: {e}", out.display()))?;
            eprintln!(
                "cathsense: {} quasi-static samples, boards aligned to {:.2} deg RMS, grasp below {:.2} V; saved {}",
                calibration.samples_used,
                calibration.alignment_rms_deg,
                calibration.grasp_threshold_v,
                out.display()
            );
            println!(
                "{}",
                serde_json::to_string(&calibration).map_err(|e| e.to_string())?
            );
            Ok(())
        }
        MicarpCommand::Angles {
            calibration,
            input,
            method,
            training,
        } => {
            let text = std::fs::read_to_string(&calibration)
                .map_err(|e| format!("{}: cannot read: {e}", calibration.display()))?;
            let calibration =
                MicarpCalibration::from_json(&calibration.display().to_string(), &text)?;
            let mut out = std::io::BufWriter::new(std::io::stdout().lock());
            let mut tracker = RotationTracker::new(&calibration);
            let mut published = match method {
                AnglesMethod::Default => None,
                AnglesMethod::Published => {
                    let training = training.ok_or(
                        "--method published needs --training FILE (the calibration recording its network learns from)",
                    )?;
                    let tracker = PublishedTracker::train(&calibration, &samples(&training)?, 1);
                    eprintln!(
                        "cathsense: published MiCarp reproduction trained; network vs its yaw targets {:.2} deg MAE",
                        tracker.training_mae_deg
                    );
                    Some(tracker)
                }
            };
            for sample in samples(&input)? {
                let line = match &mut published {
                    None => serde_json::to_string(&tracker.update(&sample))
                        .map_err(|e| e.to_string())?,
                    Some(p) => {
                        let angle = p.update(&sample);
                        serde_json::json!({
                            "t": sample.t_s,
                            "method": "published (reproduction)",
                            "angle_deg": angle,
                            "valid": angle.is_some(),
                        })
                        .to_string()
                    }
                };
                match writeln!(out, "{line}") {
                    Ok(()) => {}
                    Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => return Ok(()),
                    Err(e) => return Err(crate::error::Error::file("<stdout>", "write", e)),
                }
            }
            out.flush()
                .map_err(|e| crate::error::Error::file("<stdout>", "write", e))
        }
    }
}
