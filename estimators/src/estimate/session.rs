//! An estimator over a sequence of frames: what it takes from the frames
//! before the current one. The previous shape for kinetic friction against
//! the material velocity (`friction`, every method), and for balance the
//! port's pose pooled over the frames (`port`). The command line, the live
//! pipeline and the bench all estimate through this, so they agree.

use super::anatomy::Anatomy;
use super::balance::{self, BalanceOptions};
use super::friction::{DahlState, Friction};
use super::icord::{self, IcordOptions};
use super::ifem::{self, IfemOptions};
use super::moment_balance::PortPrior;
use super::port::PortPool;
use super::ForceEstimate;
use crate::shape::Shape;
use nalgebra::Vector3;

/// The estimator a session runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SessionMethod {
    Balance,
    Icord,
    Ifem,
}

/// What balance knows of the port's pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PortSource {
    /// Nothing: the fitted segment's position and tangent at s = 0 are free
    /// (the default).
    Free,
    /// A fixed port, its pose pooled over the frames so far
    /// ([`PortPool`]).
    Pooled,
    /// A fixed port whose pose was calibrated (an introducer clamped to the
    /// table, measured once): a prior every frame.
    Calibrated(PortPrior),
}

/// An estimator with the history it needs.
#[derive(Debug, Clone)]
pub struct Session {
    pub method: SessionMethod,
    /// Per-frame settings of each method; `port`, `friction` and
    /// `tip_moment_nmm` are set per frame from the history.
    pub balance: BalanceOptions,
    pub icord: IcordOptions,
    pub ifem: IfemOptions,
    /// Kinetic friction coefficient; None: frictionless contacts.
    pub friction_mu: Option<f64>,
    /// A pre-curved tip (its rest curvature is not a load), for every
    /// method; None: straight at rest.
    pub tip_curve: Option<crate::catheter::TipCurve>,
    /// What balance knows of the port's pose (free by default; pooling is
    /// off by default: a fitted centerline's proximal end is biased by how
    /// the catheter bends, and on the simulated rig's sparse image points
    /// the pooled prior is wrong enough to make forces).
    pub port_source: PortSource,
    /// A registered vessel model (balance): contacts only where a wall is
    /// in reach, along its normal; None: anywhere.
    pub anatomy: Option<Anatomy>,
    /// Balance starts its search from the previous frame's contacts too
    /// (on by default: contacts persist while the catheter slides past).
    pub track_contacts: bool,
    /// Where the previous frame's contacts were (world frame, mm).
    previous_contacts_mm: Vec<Vector3<f64>>,
    port: PortPool,
    /// The previous frame: its time (s), shape and inserted length (mm).
    previous: Option<(f64, Shape, Option<f64>)>,
    /// The friction's direction developed over the encoder's travel.
    dahl: DahlState,
    /// How much the newest frame's friction turned (the Dahl state's change
    /// times the kinetic friction of its contacts), N.
    friction_turn_n: f64,
    /// The newest valid estimate's kinetic friction, mu sum |f_n|, N.
    kinetic_n: f64,
}

impl Session {
    /// `method` with its default settings for a catheter of bending
    /// stiffness `ei_nmm2` (N*mm^2, relative 1-sigma uncertainty
    /// `ei_rel_uncertainty`).
    pub fn new(method: SessionMethod, ei_nmm2: f64, ei_rel_uncertainty: f64) -> Session {
        Session {
            method,
            balance: BalanceOptions::new(ei_nmm2, ei_rel_uncertainty),
            icord: IcordOptions::new(ei_nmm2, ei_rel_uncertainty),
            ifem: IfemOptions::new(ei_nmm2, ei_rel_uncertainty),
            friction_mu: None,
            tip_curve: None,
            port_source: PortSource::Free,
            anatomy: None,
            track_contacts: true,
            previous_contacts_mm: Vec::new(),
            port: PortPool::new(),
            previous: None,
            dahl: DahlState::new(),
            friction_turn_n: 0.0,
            kinetic_n: 0.0,
        }
    }

    /// Another catheter from the next frame on: every method's bending
    /// stiffness (N*mm^2, relative 1-sigma); the history that belonged to
    /// the last one (previous frame, contacts) is dropped.
    pub fn set_catheter(&mut self, ei_nmm2: f64, ei_rel_uncertainty: f64) {
        for (ei, rel) in [
            (
                &mut self.balance.ei_nmm2,
                &mut self.balance.ei_rel_uncertainty,
            ),
            (&mut self.icord.ei_nmm2, &mut self.icord.ei_rel_uncertainty),
            (&mut self.ifem.ei_nmm2, &mut self.ifem.ei_rel_uncertainty),
        ] {
            (*ei, *rel) = (ei_nmm2, ei_rel_uncertainty);
        }
        self.previous = None;
        self.previous_contacts_mm.clear();
        self.dahl = DahlState::new();
        self.kinetic_n = 0.0;
    }

    /// Estimates the frame at `t_s` (s) and adds it to the history.
    /// `tip_moment_nmm`: a steerable catheter's known tip moment, world
    /// frame; `inserted_length_mm`: the frame's inserted length (the
    /// robot's encoder), which gives the insertion rate of the friction's
    /// material velocity (else the fitted lengths do, with their noise).
    /// Why this session's method cannot read its catheter's frames, if it
    /// cannot: ifem's beam is straight at rest, so a pre-curved tip's rest
    /// shape would read as loads (several newtons on the rig's insertions);
    /// such frames are refused, never estimated.
    pub fn refusal(&self) -> Option<String> {
        (self.method == SessionMethod::Ifem && self.tip_curve.is_some()).then(|| {
            "ifem models a catheter straight at rest and this one has a pre-curved tip: \
             balance or icord read it"
                .to_string()
        })
    }

    pub fn estimate(
        &mut self,
        shape: &Shape,
        t_s: f64,
        tip_moment_nmm: Option<Vector3<f64>>,
        inserted_length_mm: Option<f64>,
    ) -> ForceEstimate {
        let mut turned = 0.0;
        let friction = match (self.friction_mu, &self.previous) {
            (Some(mu), Some((t, previous, inserted_before))) if mu > 0.0 => {
                let advance_mm = inserted_length_mm
                    .zip(*inserted_before)
                    .map(|(now, before)| now - before);
                let friction = Friction::from_frames(mu, previous, shape, t_s - t, advance_mm);
                match advance_mm {
                    Some(a) => {
                        turned = self.dahl.advance(a, self.kinetic_n);
                        friction.map(|f| f.with_dahl(&self.dahl, a))
                    }
                    None => friction,
                }
            }
            _ => None,
        };
        let estimate = match self.method {
            SessionMethod::Balance => {
                let mut options = self.balance.clone();
                options.tip_moment_nmm = tip_moment_nmm;
                options.friction = friction;
                options.tip_curve = self.tip_curve;
                if let Some(anatomy) = &mut self.anatomy {
                    anatomy.observe(shape);
                    options.sites = anatomy.sites(shape);
                }
                options.previous_contacts_mm = std::mem::take(&mut self.previous_contacts_mm);
                let estimate = match self.port_source {
                    PortSource::Free => balance::estimate(shape, &options),
                    PortSource::Calibrated(prior) => {
                        options.port = Some(prior);
                        balance::estimate(shape, &options)
                    }
                    PortSource::Pooled => self.pooled_balance(shape, options),
                };
                if self.track_contacts {
                    self.previous_contacts_mm =
                        estimate.contacts.iter().map(|c| c.position_mm).collect();
                }
                estimate
            }
            SessionMethod::Icord => {
                let mut options = self.icord.clone();
                options.tip_moment_nmm = tip_moment_nmm;
                options.friction = friction;
                options.tip_curve = self.tip_curve;
                icord::estimate(shape, &options)
            }
            SessionMethod::Ifem => {
                let mut options = self.ifem.clone();
                options.tip_moment_nmm = tip_moment_nmm;
                options.friction = friction;
                ifem::estimate(shape, &options)
            }
        };
        if self.friction_mu.is_some_and(|mu| mu > 0.0) {
            self.previous = Some((t_s, shape.clone(), inserted_length_mm));
        }
        let contact_n: f64 = estimate.contacts.iter().map(|c| c.force_n.norm()).sum();
        let kinetic_n = self.friction_mu.unwrap_or(0.0) * contact_n;
        self.friction_turn_n = turned * kinetic_n;
        if kinetic_n.is_finite() {
            self.kinetic_n = kinetic_n;
        }
        estimate
    }

    /// How much the newest frame's friction turned after a reversal of the
    /// insertion, N: the change of the developed share ([`DahlState`])
    /// times the kinetic friction of the estimate's contacts. The force may
    /// change this much between the frames without a bad frame's being
    /// the cause. Taken once: a frame not estimated adds nothing.
    pub fn take_friction_turn_n(&mut self) -> f64 {
        std::mem::take(&mut self.friction_turn_n)
    }

    /// Balance with the port pooled: while the pool learns, a free
    /// estimate, whose model's port pose it adds; once settled, balance
    /// under its prior. (A prior from the first few frames is no help: a
    /// prior a sigma off makes the search trade the tilt for a load near
    /// the port.)
    fn pooled_balance(&mut self, shape: &Shape, mut options: BalanceOptions) -> ForceEstimate {
        self.port.check(shape);
        if let Some(prior) = self.port.prior() {
            options.port = Some(prior);
            return balance::estimate(shape, &options);
        }
        let (estimate, model_port) = balance::estimate_with_port(shape, &options);
        if let Some(pose) = model_port {
            self.port.observe(pose);
        }
        estimate
    }

    /// The prior the port pool gives balance now (None: not settled, or
    /// the port is not pooled).
    pub fn port_prior(&self) -> Option<PortPrior> {
        matches!(self.port_source, PortSource::Pooled)
            .then(|| self.port.prior())
            .flatten()
    }

    /// Frames the port's pose is pooled over now.
    pub fn port_frames(&self) -> usize {
        self.port.frames()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shape::{fit, FitOptions};
    use crate::synthetic::{loaded_catheter, STEREO_NOISE_MM};

    const EI: f64 = 715.7;

    /// ifem refuses a pre-curved catheter's frames; the methods that model
    /// the rest curvature, and ifem on a straight catheter, do not.
    #[test]
    fn only_ifem_refuses_a_pre_curved_tip() {
        let curve = crate::catheter::TipCurve {
            length_mm: 30.0,
            angle_deg: 60.0,
        };
        for method in [
            SessionMethod::Balance,
            SessionMethod::Icord,
            SessionMethod::Ifem,
        ] {
            let mut session = Session::new(method, EI, 0.034);
            assert_eq!(session.refusal(), None, "{method:?} straight");
            session.tip_curve = Some(curve);
            let refused = session.refusal();
            assert_eq!(
                refused.is_some(),
                method == SessionMethod::Ifem,
                "{method:?}"
            );
        }
        let mut ifem = Session::new(SessionMethod::Ifem, EI, 0.034);
        ifem.tip_curve = Some(curve);
        assert!(ifem.refusal().unwrap().contains("pre-curved tip"));
    }

    #[test]
    fn a_session_pools_the_port_and_without_it_is_plain_balance() {
        let frames: Vec<Shape> = (0..crate::estimate::port::SETTLED_FRAMES as u64 + 3)
            .map(|k| {
                let spec = [(60.0, 0.1 + 0.05 * (k % 8) as f64, 0.5 * k as f64)];
                let c = loaded_catheter(60.0, EI, &spec, Some(STEREO_NOISE_MM), 400, k).unwrap();
                fit(&c.points_mm, &FitOptions::default()).unwrap()
            })
            .collect();
        let options = BalanceOptions::new(EI, 0.034);
        let mut free = Session::new(SessionMethod::Balance, EI, 0.034);
        let mut pooled = free.clone();
        pooled.port_source = PortSource::Pooled;
        for (k, shape) in frames.iter().enumerate() {
            let t = 0.05 * k as f64;
            let plain = balance::estimate(shape, &options);
            assert_eq!(free.estimate(shape, t, None, None), plain, "frame {k}");
            let with_port = pooled.estimate(shape, t, None, None);
            // Until the pool settles there is no prior: plain balance.
            if k < crate::estimate::port::SETTLED_FRAMES {
                assert_eq!(with_port, plain, "frame {k}");
            } else {
                assert_ne!(with_port, plain, "frame {k}: the prior weighs in");
                assert!(with_port.insertion_force_n.is_finite());
            }
            assert_eq!(
                pooled.port_frames(),
                (k + 1).min(crate::estimate::port::SETTLED_FRAMES)
            );
        }
    }

    /// A catheter pushed 1 mm against kinetic friction mu 0.3 at one
    /// contact: the fitted frames before and after.
    fn pushed_pair() -> (Shape, Shape) {
        let case = crate::synthetic::pushed_catheter(
            60.0,
            EI,
            &[(60.0, 0.3, 0.0)],
            0.3,
            1.0,
            Some(STEREO_NOISE_MM),
            400,
            3,
        )
        .unwrap();
        (
            fit(&case.previous_points_mm, &FitOptions::default()).unwrap(),
            fit(&case.current_points_mm, &FitOptions::default()).unwrap(),
        )
    }

    #[test]
    fn a_session_gives_each_method_its_friction_from_the_frame_before() {
        let (before, now) = pushed_pair();
        let model = Friction::from_frames(0.3, &before, &now, 0.05, Some(1.0)).unwrap();
        for method in [
            SessionMethod::Balance,
            SessionMethod::Icord,
            SessionMethod::Ifem,
        ] {
            let mut session = Session::new(method, EI, 0.034);
            session.friction_mu = Some(0.3);
            let first = session.estimate(&before, 0.0, None, Some(59.0));
            assert_eq!(
                first.friction_n,
                Vector3::zeros(),
                "{method:?}: no frame before"
            );
            let second = session.estimate(&now, 0.05, None, Some(60.0));
            let direct = match method {
                SessionMethod::Balance => balance::estimate(
                    &now,
                    &BalanceOptions {
                        friction: Some(model.clone()),
                        ..BalanceOptions::new(EI, 0.034)
                    },
                ),
                SessionMethod::Icord => icord::estimate(
                    &now,
                    &IcordOptions {
                        friction: Some(model.clone()),
                        ..IcordOptions::new(EI, 0.034)
                    },
                ),
                SessionMethod::Ifem => ifem::estimate(
                    &now,
                    &IfemOptions {
                        friction: Some(model.clone()),
                        ..IfemOptions::new(EI, 0.034)
                    },
                ),
            };
            assert_eq!(second, direct, "{method:?}");
            // Against the insertion (+x at the tip here).
            assert!(
                second.friction_n.x < -0.05,
                "{method:?}: {:?}",
                second.friction_n
            );
        }
    }

    /// Pulled back after a push, the session's friction keeps the push's
    /// direction until the slack is taken up (Dahl's state on the
    /// encoder), then turns; the safe output is told how much it turned.
    #[test]
    fn a_pull_after_a_push_turns_the_friction_over_the_slack() {
        let (before, now) = pushed_pair();
        let mut session = Session::new(SessionMethod::Balance, EI, 0.034);
        session.friction_mu = Some(0.3);
        session.estimate(&before, 0.0, None, Some(59.0));
        let pushed = session.estimate(&now, 0.05, None, Some(60.0));
        assert!(pushed.friction_n.x < -0.05, "{:?}", pushed.friction_n);
        assert_eq!(session.take_friction_turn_n(), 0.0, "no reversal yet");
        // 0.1 mm back: the push's friction still holds, a little less of it.
        let pulled = session.estimate(&now, 0.1, None, Some(59.9));
        assert!(
            pulled.friction_n.x < 0.0 && pulled.friction_n.x > pushed.friction_n.x,
            "{:?} after {:?}",
            pulled.friction_n,
            pushed.friction_n
        );
        let turned = session.take_friction_turn_n();
        assert!(turned > 0.0 && turned < 0.1, "{turned} N");
        assert_eq!(session.take_friction_turn_n(), 0.0, "taken once");
        // Pulled on well past the slack (the kinetic friction, about
        // 0.1 N, over 0.1 N/mm): turned the retraction's way.
        let mut last = pulled;
        for k in 1..=20 {
            last = session.estimate(
                &now,
                0.1 + 0.05 * k as f64,
                None,
                Some(59.9 - 0.5 * k as f64),
            );
        }
        assert!(last.friction_n.x > 0.05, "{:?}", last.friction_n);
    }
}
