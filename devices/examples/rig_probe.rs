use devices::rig::catheter_sim::{CatheterInPhantom, SimConfig, TipCurve};
use devices::rig::phantom::Phantom;
use devices::rig::scenario::{OperatorConfig, ScenarioRun};
use estimators::catheter::Catheter;
use std::sync::Arc;
use std::time::Instant;

fn main() {
    let id = std::env::args().nth(1).unwrap_or("lsa".into());
    let phantom = Arc::new(Phantom::thesis());
    let cat = Catheter::builtin("runway-6fr").unwrap();
    let config = SimConfig {
        tip_curve: Some(TipCurve {
            length_mm: 30.0,
            angle_deg: 60.0,
        }),
        ..SimConfig::default()
    };
    let mut config = config;
    if let Ok(h) = std::env::var("SPACING") {
        config.node_spacing_mm = h.parse().unwrap();
    }
    if std::env::var_os("NOFRICTION").is_some() {
        config.friction = devices::rig::catheter_sim::Friction::NONE;
    }
    if std::env::var_os("NOCURVE").is_some() {
        config.tip_curve = None;
    }
    let sim = CatheterInPhantom::new(phantom, &cat, config, 40.0).unwrap();
    let mut run = ScenarioRun::new(sim, &id, OperatorConfig::default(), 30.0, 1).unwrap();
    let start = Instant::now();
    let mut max_f: f64 = 0.0;
    let mut sum = 0.0;
    let mut n = 0;
    for k in 0..6000 {
        let f = match run.next_frame() {
            Ok(f) => f,
            Err(e) => {
                println!("error {e}");
                break;
            }
        };
        let mag = f.state.base_force_n.norm();
        max_f = max_f.max(mag);
        sum += mag;
        n += 1;
        if k % 30 == 0 || std::env::var_os("EVERY").is_some() {
            println!("t {:.1} ins {:.1} rot {:.0} |F| {:.3} axial {:.3} ref {:.2} contacts {} it {} res {:.1e} tip {:?} phase {:?}",
                f.t_s, f.state.inserted_mm, f.state.rotation_deg, mag, f.state.axial_force_n, f.reference_n.norm(),
                f.state.contacts.len(), f.state.newton_iterations, f.state.residual_n, run.sim.tip_mm().map(|v| v.round()).as_slice(), run.operator.phase);
        }
        if run.operator.arrived() {
            println!("arrived at t {:.1}", f.t_s);
            break;
        }
    }
    let el = start.elapsed().as_secs_f64();
    println!(
        "frames {n} mean |F| {:.3} max {:.3} elapsed {:.1}s = {:.1} ms/frame retries {}",
        sum / n as f64,
        max_f,
        el,
        1e3 * el / n as f64,
        run.operator.retries
    );
}
