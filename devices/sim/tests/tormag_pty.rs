//! The TorMag plugin against the simulated TorMag over a real pseudo-terminal.

use devices::serial::PseudoTerminal;
use devices::tormag::control::design;
use devices::tormag::curve::TorqueCurve;
use devices::tormag::plugin::{spawn, HapticSettings};
use protocol::DeviceStatus;
use sim::tormag::{serve_on, TorMagDevice};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

#[test]
fn renders_the_estimate_ramps_and_falls_back_to_the_floor_when_estimates_stop() {
    let pty = PseudoTerminal::open().unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let device = TorMagDevice::new(TorqueCurve::mre40_published(), design(), 3);
    let port = pty.master.try_clone().unwrap();
    let device_stop = stop.clone();
    let sim = std::thread::spawn(move || serve_on(port, device, device_stop));
    let tormag = spawn(pty.path.clone(), HapticSettings::default());
    // 2 N, refreshed like a 30 Hz estimator, for 2 s.
    let start = Instant::now();
    let mut measured = Vec::new();
    while start.elapsed() < Duration::from_secs(2) {
        tormag.render(2.0, true);
        std::thread::sleep(Duration::from_millis(33));
        if let Some(s) = *tormag.state.borrow() {
            measured.push((
                start.elapsed().as_secs_f64(),
                s.measured_force_n,
                s.rendering_force_n,
            ));
        }
    }
    let state = tormag.health.state(Instant::now());
    assert_eq!(state.status, DeviceStatus::Connected, "{state:?}");
    let rate = state.sample_rate_hz.unwrap();
    assert!((140.0..200.0).contains(&rate), "{rate} Hz");
    let last = measured.last().unwrap();
    assert!((last.1 - 2.0).abs() < 0.05, "renders {} N for 2 N", last.1);
    // The start ramps from the floor: no step to 2 N.
    let early = measured.iter().find(|m| m.0 > 0.1).unwrap();
    assert!(early.2 < 1.2, "rendering {} N after 0.1 s", early.2);
    // Estimates stop: within the staleness window plus the ramp the brake
    // is back at the lowest renderable force.
    std::thread::sleep(Duration::from_millis(1500));
    let s = tormag.state.borrow().unwrap();
    assert!((s.rendering_force_n - 0.51).abs() < 0.02, "{s:?}");
    assert!((s.measured_force_n - 0.51).abs() < 0.05, "{s:?}");
    stop.store(true, Ordering::Relaxed);
    sim.join().unwrap();
}

/// The closed loop (ramps, plan, firmware PID, drive, torque sensor) renders
/// the insertion force of a cannulation on the simulated rig; thesis Sec.
/// 7.4: MAE 0.05-0.06 N on its recorded traces.
#[test]
fn renders_a_cannulation_force_trace_closely() {
    use devices::tormag::control::PERIOD_S;
    use devices::tormag::plugin::{ForceSetpoint, Renderer};
    use devices::tormag::wire::Command;
    use estimators::catheter::Catheter;
    use sim::rig::phantom;
    use sim::rig::plugin::RigSettings;
    let settings = RigSettings::new("aa", Catheter::builtin("runway-6fr").unwrap()).unwrap();
    let phantom = Arc::new(phantom::thesis());
    let mut run = settings.scenario_run(&phantom, 1).unwrap();
    let mut trace = Vec::new();
    while !run.operator.arrived() && run.t_s < 120.0 {
        let f = run.next_frame().unwrap();
        trace.push((f.t_s, f.state.axial_force_n.max(0.0)));
    }
    let curve = TorqueCurve::mre40_published();
    let mut device = TorMagDevice::new(curve.clone(), design(), 5);
    let mut renderer = Renderer::new(HapticSettings::default());
    let (t0, t_end) = (Instant::now(), trace.last().unwrap().0);
    let (floor, ceiling) = (renderer.floor_n, curve.plan(100.0).rendered_force_n);
    let mut errors = Vec::new();
    let mut k = 0usize;
    let mut frame = 0usize;
    while (k as f64) * PERIOD_S < t_end {
        let t = k as f64 * PERIOD_S;
        while frame + 1 < trace.len() && trace[frame + 1].0 <= t {
            frame += 1;
        }
        let desired = trace[frame].1;
        let at = t0 + Duration::from_secs_f64(trace[frame].0);
        let now = t0 + Duration::from_secs_f64(t);
        let force = renderer.update(
            now,
            Some(ForceSetpoint {
                force_n: desired,
                valid: true,
                at,
            }),
            PERIOD_S,
        );
        device.handle(Command::Separation {
            seq: 0,
            separation_mm: curve.plan(force).separation_mm,
        });
        device.step();
        let measured = 2.0 * device.torque_mnm() / curve.roller_diameter_mm;
        errors.push((measured - desired.clamp(floor, ceiling)).abs());
        k += 1;
    }
    let mae = errors.iter().sum::<f64>() / errors.len() as f64;
    eprintln!("TorMag renders the aa trace ({:.0} s) with MAE {mae:.3} N (feasible range {floor:.2}-{ceiling:.2} N)", t_end);
    // The drive model is the plant here (no unmodelled friction or backlash),
    // so this is the controller and safety logic alone.
    assert!(mae < 0.02, "MAE {mae} N");
}
