//! `cathsense tormag`: the TorMag haptic brake's tools.

use clap::{Args, Subcommand};
use devices::tormag::curve::TorqueCurve;
use devices::tormag::magnetoelastic::{self as model, Mre, Parameters};
use std::path::PathBuf;

#[derive(Debug, Args)]
pub struct TormagArgs {
    #[command(subcommand)]
    pub command: TormagCommand,
}

#[derive(Debug, Subcommand)]
pub enum TormagCommand {
    /// Torque and magnet separation for a desired feedback force.
    Plan {
        /// Desired force on the catheter, N.
        #[arg(long, value_name = "N", allow_negative_numbers = true)]
        force: f64,
        /// Calibration curve JSON (fields of Eq. 204: a1_mnm, a2, a3, a4,
        /// exponent, separation_min_mm, separation_max_mm,
        /// roller_diameter_mm); default: the published MRE-40 curve.
        #[arg(long, value_name = "FILE")]
        curve: Option<PathBuf>,
    },
    /// The MRE ring's magnetoelastic model (Sec. 7.2.4-7.2.8, re-derived:
    /// radial equilibrium in plane stress under the field b_R = a(s)/R), a
    /// design tool: field, contact stress, displacements, resistant torque
    /// and rendered force, one JSON line per separation. mu_d and mu_r are
    /// fitted to Table 7.6 unless given.
    Model {
        /// mre10, mre20 or mre40.
        #[arg(long, default_value = "mre40", value_name = "MRE", value_parser = Mre::parse)]
        mre: Mre,
        /// Magnet separation, mm (45-95); default: the six separations of
        /// Table 7.6, each beside its measured torque.
        #[arg(long, value_name = "MM", allow_negative_numbers = true)]
        separation: Option<f64>,
        /// Dynamic friction coefficient MRE-iron (default: fitted).
        #[arg(long, value_name = "MU", allow_negative_numbers = true)]
        mu_d: Option<f64>,
        /// Relative permeability of the MRE (default: 1 + c phi, c fitted).
        #[arg(long, value_name = "MU", allow_negative_numbers = true)]
        mu_r: Option<f64>,
    },
}

pub fn run(args: TormagArgs) -> crate::error::Result<()> {
    match args.command {
        TormagCommand::Plan { force, curve } => {
            if !force.is_finite() || force < 0.0 {
                return Err(
                    format!("--force must be a force magnitude in N (>= 0), got {force}").into(),
                );
            }
            let curve = match curve {
                Some(path) => {
                    let text = std::fs::read_to_string(&path)
                        .map_err(|e| format!("{}: cannot read: {e}", path.display()))?;
                    serde_json::from_str::<TorqueCurve>(&text).map_err(|e| {
                        format!("{}:{}: not a TorMag curve: {e}", path.display(), e.line())
                    })?
                }
                None => TorqueCurve::mre40_published(),
            };
            println!(
                "{}",
                serde_json::to_string(&curve.plan(force)).map_err(|e| e.to_string())?
            );
            Ok(())
        }
        TormagCommand::Model {
            mre,
            separation,
            mu_d,
            mu_r,
        } => run_model(mre, separation, mu_d, mu_r),
    }
}

/// `cathsense tormag model`: the ring at one separation, or beside Table 7.6
/// at its six.
fn run_model(
    mre: Mre,
    separation: Option<f64>,
    mu_d: Option<f64>,
    mu_r: Option<f64>,
) -> crate::error::Result<()> {
    let fit = model::fit_table_7_6();
    let mut params = fit.parameters;
    if let Some(mu) = mu_d {
        if !mu.is_finite() || mu <= 0.0 {
            return Err(format!("--mu-d must be a friction coefficient > 0, got {mu}").into());
        }
        params.mu_d = mu;
    }
    if let Some(mu) = mu_r {
        if !mu.is_finite() || mu <= 1.0 {
            return Err(format!(
                "--mu-r must be a relative permeability > 1 (a magnetisable MRE), got {mu}"
            )
            .into());
        }
        params = Parameters {
            permeability_slope: (mu - 1.0) / mre.cip_fraction(),
            ..params
        };
    }
    eprintln!(
        "model: plane-stress radial equilibrium of the {} ring (re-derived, not Eq. 199/203); \
         mu_d {:.3}{}, mu_r {:.3}{}; fit to Table 7.6: rms {:.1} mNm over 18 torques",
        mre.name(),
        params.mu_d,
        if mu_d.is_some() {
            " (given)"
        } else {
            " (fitted)"
        },
        params.relative_permeability(mre),
        if mu_r.is_some() {
            " (given)"
        } else {
            " (fitted, 1 + c phi)"
        },
        fit.rms_mnm,
    );
    let separations = match separation {
        Some(s) => vec![s],
        None => model::TABLE_SEPARATIONS_MM.to_vec(),
    };
    for s in separations {
        let state = model::ring_state(mre, s, &params)?;
        let mut line = serde_json::to_value(&state).map_err(|e| e.to_string())?;
        if let Some(i) = model::TABLE_SEPARATIONS_MM.iter().position(|t| *t == s) {
            let (mean, sd) = mre.table_7_6_mnm()[i];
            line["measured_torque_mNm"] = serde_json::json!(mean);
            line["measured_torque_sd_mNm"] = serde_json::json!(sd);
        }
        println!("{line}");
    }
    Ok(())
}
