//! `cathsense tormag`: the TorMag haptic brake's tools.

use crate::cli::{TormagArgs, TormagCommand};
use devices::tormag::curve::TorqueCurve;

pub fn run(args: TormagArgs) -> Result<(), String> {
    match args.command {
        TormagCommand::Plan { force, curve } => {
            if !force.is_finite() || force < 0.0 {
                return Err(format!(
                    "--force must be a force magnitude in N (>= 0), got {force}"
                ));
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
    }
}
