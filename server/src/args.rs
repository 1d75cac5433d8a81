//! Argument parsers and argument groups shared by several subcommands.

use estimators::estimate::port::PortPose;

/// An image size `WIDTHxHEIGHT` in pixels, 160x120 to 7680x4320.
pub fn parse_image_size(text: &str) -> Result<(u32, u32), String> {
    let bad = || format!("expected WIDTHxHEIGHT in pixels (e.g. 1920x1080), got `{text}`");
    let (w, h) = text.trim().split_once('x').ok_or_else(bad)?;
    let (w, h): (u32, u32) = (w.parse().map_err(|_| bad())?, h.parse().map_err(|_| bad())?);
    if !(160..=7680).contains(&w) || !(120..=4320).contains(&h) {
        return Err(bad());
    }
    Ok((w, h))
}

/// A kinetic friction coefficient in [0, 2).
pub fn parse_friction(text: &str) -> Result<f64, String> {
    let mu: f64 = text
        .trim()
        .parse()
        .map_err(|_| format!("`{text}` is not a number"))?;
    if !(mu.is_finite() && (0.0..2.0).contains(&mu)) {
        return Err(format!("a friction coefficient is in [0, 2), got {mu}"));
    }
    Ok(mu)
}

/// A calibrated port pose (`estimate`, `serve`).
#[derive(Debug, Clone, Default, PartialEq, clap::Args)]
pub struct PortArgs {
    /// The port's calibrated pose (balance), "X,Y,Z,TX,TY,TZ": its position
    /// (mm, world frame) and the catheter's tangent there (any length), an
    /// introducer fixed to the table and measured once; a prior on every
    /// frame with the 1-sigma of `--port-sd`. The sample insertion's port:
    /// 0,0,0,1,0,0.
    #[arg(long, value_name = "X,Y,Z,TX,TY,TZ", value_parser = parse_port)]
    pub port: Option<PortPose>,
    /// 1-sigma of the calibrated port pose, "MM,RAD": per position axis and
    /// per tilt of the tangent [default: 0.2,0.02].
    #[arg(long, value_name = "MM,RAD", value_parser = parse_port_sd, requires = "port")]
    pub port_sd: Option<(f64, f64)>,
}

/// `--port-sd`'s default: 1-sigma of a calibrated port pose, (mm per axis,
/// rad per tilt).
pub const DEFAULT_PORT_SD: (f64, f64) = (0.2, 0.02);

impl PortArgs {
    /// The prior balance weighs the port's pose with, if a pose was given,
    /// with this 1-sigma (`--port-sd` or its default).
    pub fn prior(&self) -> Option<estimators::estimate::PortPrior> {
        let (position_sd_mm, tangent_sd_rad) = self.port_sd.unwrap_or(DEFAULT_PORT_SD);
        self.port.map(|pose| estimators::estimate::PortPrior {
            position_mm: pose.position_mm,
            tangent: pose.tangent,
            position_sd_mm,
            tangent_sd_rad,
        })
    }
}

/// Comma-separated finite numbers, exactly `names.len()` of them, each
/// error naming the field.
fn numbers<const N: usize>(text: &str, names: [&str; N]) -> Result<[f64; N], String> {
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    if parts.len() != N {
        return Err(format!(
            "expected {} ({N} numbers), got `{text}`",
            names.join(",")
        ));
    }
    let mut out = [0.0; N];
    for (k, (part, name)) in parts.iter().zip(names).enumerate() {
        out[k] = part
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| format!("{name} `{part}` is not a number"))?;
    }
    Ok(out)
}

pub fn parse_port(text: &str) -> Result<PortPose, String> {
    let [x, y, z, tx, ty, tz] = numbers(text, ["X", "Y", "Z", "TX", "TY", "TZ"])?;
    let tangent = nalgebra::Vector3::new(tx, ty, tz);
    let norm = tangent.norm();
    if norm == 0.0 {
        return Err(
            "the tangent TX,TY,TZ is zero: give the catheter's direction at the port".into(),
        );
    }
    Ok(PortPose {
        position_mm: nalgebra::Vector3::new(x, y, z),
        tangent: tangent / norm,
    })
}

pub fn parse_port_sd(text: &str) -> Result<(f64, f64), String> {
    let [mm, rad] = numbers(text, ["MM", "RAD"])?;
    if !(mm > 0.0 && rad > 0.0) {
        return Err(format!("MM and RAD are 1-sigma, positive; got {mm}, {rad}"));
    }
    Ok((mm, rad))
}

pub fn parse_tip_curve(text: &str) -> Result<estimators::catheter::TipCurve, String> {
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    let [length, angle] = parts.as_slice() else {
        return Err(format!(
            "expected LENGTH_MM,ANGLE_DEG (e.g. 30,60), got `{text}`"
        ));
    };
    let length_mm: f64 = length
        .parse()
        .map_err(|_| format!("LENGTH_MM `{length}` is not a number"))?;
    let angle_deg: f64 = angle
        .parse()
        .map_err(|_| format!("ANGLE_DEG `{angle}` is not a number"))?;
    if !(length_mm > 0.0 && length_mm.is_finite()) {
        return Err(format!("LENGTH_MM must be positive (mm), got {length_mm}"));
    }
    if !(angle_deg.is_finite() && angle_deg.abs() <= 360.0) {
        return Err(format!(
            "ANGLE_DEG must be within +-360 (deg), got {angle_deg}"
        ));
    }
    Ok(estimators::catheter::TipCurve {
        length_mm,
        angle_deg,
    })
}

/// A cannulation target of the simulated rig (the thesis's three).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Scenario {
    /// Left subclavian artery.
    Lsa,
    /// Brachiocephalic trunk.
    Bca,
    /// Ascending aorta.
    Aa,
}

impl Scenario {
    /// The scenario's id in the rig and in run.json.
    pub fn as_str(self) -> &'static str {
        match self {
            Scenario::Lsa => "lsa",
            Scenario::Bca => "bca",
            Scenario::Aa => "aa",
        }
    }
}
