//! The force the surgeon's hand and the robot's interlock act on, made from
//! the per-frame estimates: a causal Kalman filter of the insertion and axial
//! force (a random walk) whose innovation tells a real change from a bad
//! frame. A frame outside the innovation gate, or without an estimate, holds
//! the output; a hold longer than `hold_s` decays it to zero, and only
//! agreeing frames start it again. When the robot turns from pushing to
//! pulling the catheter back, the output made from the push, held or
//! tracking, decays at once and faster (`release_decay_tau_s`): a force
//! from a push does not apply to a pull (the friction turns within a
//! fraction of a millimetre), and the estimates lag the turn while the
//! contacts' friction model turns with them. A change seen
//! by `confirm_frames` consecutive frames that agree with one another is real
//! (stick-slip) and is taken; the filter itself is causal, without lag
//! beyond its gain's smoothing.
//!
//! A frame's own 1-sigma (at `frame_sigma_share` of it) is taken only as a
//! floor of its variance: the frame-to-frame scatter of the estimates is learnt from the innovations
//! of the trusted frames (their mean square less the track's own variance,
//! over the last `scatter_memory_frames`: an adaptive measurement noise),
//! so the filter averages as many frames as the estimator's actual scatter
//! asks for, and its 1-sigma says what the output's error is. At the
//! defaults and a scatter of 0.2 N the gain settles near 0.15 a frame: the
//! output lags a ramp by about 7 frames (0.2 s at 30 frames/s).

/// How the output follows the estimates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SafeOutputOptions {
    /// Random-walk intensity of the true force, N/sqrt(s).
    pub process_n_per_sqrt_s: f64,
    /// Floor of a frame's 1-sigma, N: no estimator's own is taken tighter.
    pub measurement_floor_n: f64,
    /// The share of a frame's own 1-sigma (less the model's) taken as its
    /// measurement noise: the estimators' 1-sigma bounds a frame's error
    /// and overstates its scatter, and weighing the frames by all of it
    /// leans the output on the few that report least (a wall's lean they
    /// miss reads them low; docs/validation-diagnoses.md).
    pub frame_sigma_share: f64,
    /// Trusted frames the learnt scatter remembers (the weight of the
    /// newest innovation is its inverse); 0: the frames' own 1-sigma only.
    pub scatter_memory_frames: f64,
    /// Innovation gate, in sigma of the innovation.
    pub gate_sigma: f64,
    /// A trusted frame's innovation beyond this many sigma moves the output
    /// as one at it does (a Huber weight): a frame inside the gate but far
    /// from the output, with a 1-sigma that claims more than it holds,
    /// does not step the force in the hand.
    pub huber_sigma: f64,
    /// Consecutive gated frames, agreeing with one another, that are a real
    /// change (and frames that start the output).
    pub confirm_frames: usize,
    /// How long a held output stays at its value, s.
    pub hold_s: f64,
    /// Time constant of the decay to zero after the hold, s.
    pub decay_tau_s: f64,
    /// Retraction (the robot encoder back from its furthest insertion since
    /// it last turned) that is a pull, and advance that is a push again, mm.
    pub release_retraction_mm: f64,
    /// Time constant of the decay of the push's output once a pull begins,
    /// s, from the frame before it.
    pub release_decay_tau_s: f64,
}

impl Default for SafeOutputOptions {
    fn default() -> SafeOutputOptions {
        SafeOutputOptions {
            process_n_per_sqrt_s: 0.2,
            measurement_floor_n: 0.05,
            frame_sigma_share: 0.5,
            huber_sigma: 2.0,
            scatter_memory_frames: 50.0,
            gate_sigma: 4.0,
            confirm_frames: 3,
            hold_s: 0.25,
            decay_tau_s: 0.5,
            release_retraction_mm: 0.1,
            release_decay_tau_s: 0.1,
        }
    }
}

/// What the output is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OutputState {
    /// Following the estimates.
    Tracking,
    /// At the last trusted value: the newest frame was not trusted.
    Held,
    /// Decaying to zero: no frame trusted for longer than the hold.
    Decaying,
    /// No trusted estimate yet (or since a decay): zero.
    NoEstimate,
}

impl OutputState {
    pub fn as_str(self) -> &'static str {
        match self {
            OutputState::Tracking => "tracking",
            OutputState::Held => "held",
            OutputState::Decaying => "decaying",
            OutputState::NoEstimate => "no_estimate",
        }
    }
}

/// One frame's estimate as the output takes it.
#[derive(Debug, Clone, PartialEq)]
pub enum Measurement {
    /// Forces in N, the estimator's 1-sigma of the insertion force if any,
    /// and the part of it that repeats from frame to frame (the contact
    /// model's, [`super::ForceEstimate::model_sigma_n`]): the filter
    /// averages the rest and carries this into the output's 1-sigma.
    Estimate {
        insertion_force_n: f64,
        axial_force_n: f64,
        sigma_n: Option<f64>,
        model_sigma_n: f64,
        /// How much the force may have changed since the previous frame
        /// for a cause the frames know (1-sigma, N): added to the track's
        /// variance, so a known change is followed at once, not gated.
        expected_change_n: f64,
    },
    /// No estimate, and why.
    Rejected(String),
}

/// The output after one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct SafeForce {
    pub insertion_force_n: f64,
    pub axial_force_n: f64,
    /// 1-sigma of the output's insertion force, N.
    pub sigma_n: f64,
    pub state: OutputState,
    /// Why the output is not tracking (the frame's rejection or the gate).
    pub reason: Option<String>,
}

#[derive(Debug, Clone, Copy)]
struct Track {
    t_s: f64,
    /// Insertion and axial force, N.
    x_n: [f64; 2],
    /// Variance of the insertion force, N^2 (what the frames average).
    p_n2: f64,
    /// The newest trusted frame's model variance, N^2 (what they do not).
    model_n2: f64,
    last_trusted_t_s: f64,
    /// When a pull released the track (the frame before it), s: the track
    /// decays from then and no longer gates frames (they must agree among
    /// themselves).
    released_t_s: Option<f64>,
}

/// Which way the robot's encoder last moved by more than
/// [`SafeOutputOptions::release_retraction_mm`], and how far it has gone
/// since (its furthest insertion while pushing, its least while pulling).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Travel {
    extreme_mm: f64,
    /// Where the current pull began, mm; None while pushing.
    pulled_from_mm: Option<f64>,
}

/// A gated or starting frame: time, forces, variance, model variance.
type Pending = (f64, [f64; 2], f64, f64);

/// The filter with its state.
#[derive(Debug, Clone, Default)]
pub struct SafeOutput {
    pub options: SafeOutputOptions,
    track: Option<Track>,
    pending: Vec<Pending>,
    /// The learnt variance of a frame's insertion force about the track,
    /// N^2 (None: no trusted frame yet).
    scatter_n2: Option<f64>,
    /// The newest frame's insertion (the robot encoder), mm.
    inserted_mm: Option<f64>,
    travel: Option<Travel>,
    /// A pull began since the last frame was taken.
    pull_began: bool,
}

impl SafeOutput {
    pub fn new(options: SafeOutputOptions) -> SafeOutput {
        SafeOutput {
            options,
            track: None,
            pending: Vec::new(),
            scatter_n2: None,
            inserted_mm: None,
            travel: None,
            pull_began: false,
        }
    }

    /// The robot encoder's insertion at the next frame, mm: a pull begins
    /// when the catheter has been pulled back
    /// [`SafeOutputOptions::release_retraction_mm`] from its furthest
    /// insertion since the encoder last turned.
    pub fn observe_insertion(&mut self, inserted_mm: f64) {
        if !inserted_mm.is_finite() {
            return;
        }
        self.inserted_mm = Some(inserted_mm);
        let turn = self.options.release_retraction_mm;
        let pushing = Travel {
            extreme_mm: inserted_mm,
            pulled_from_mm: None,
        };
        let travel = self.travel.get_or_insert(pushing);
        if travel.pulled_from_mm.is_some() {
            if inserted_mm - travel.extreme_mm > turn {
                *travel = pushing;
            } else {
                travel.extreme_mm = travel.extreme_mm.min(inserted_mm);
            }
        } else if travel.extreme_mm - inserted_mm > turn {
            *travel = Travel {
                extreme_mm: inserted_mm,
                pulled_from_mm: Some(travel.extreme_mm),
            };
            self.pull_began = true;
        } else {
            travel.extreme_mm = travel.extreme_mm.max(inserted_mm);
        }
    }

    /// Takes the frame at `t_s` (s; frames in time order) and gives the
    /// output.
    pub fn update(&mut self, t_s: f64, measurement: Measurement) -> SafeForce {
        let o = self.options;
        let q2 = o.process_n_per_sqrt_s * o.process_n_per_sqrt_s;
        let pull_began = std::mem::take(&mut self.pull_began);
        if let Some(track) = &mut self.track {
            if pull_began && track.released_t_s.is_none() {
                // The pull began after the frame before.
                track.released_t_s = Some(track.t_s);
            }
            track.p_n2 += q2 * (t_s - track.t_s).max(0.0);
            track.t_s = t_s;
        }
        let reason = match measurement {
            Measurement::Rejected(reason) => {
                self.pending.clear();
                reason
            }
            Measurement::Estimate {
                insertion_force_n,
                axial_force_n,
                sigma_n,
                model_sigma_n,
                expected_change_n,
            } => {
                if let Some(track) = &mut self.track {
                    if expected_change_n.is_finite() {
                        track.p_n2 += expected_change_n.powi(2);
                    }
                }
                let z = [insertion_force_n, axial_force_n];
                let model_n2 = if model_sigma_n.is_finite() {
                    model_sigma_n.max(0.0).powi(2)
                } else {
                    0.0
                };
                // A frame's own variance less the model's share (common to
                // every frame, it does not average out), taken at
                // `frame_sigma_share` of its 1-sigma.
                let own = (sigma_n.unwrap_or(0.0).powi(2) - model_n2).max(0.0)
                    * o.frame_sigma_share.powi(2);
                let r = own
                    .max(o.measurement_floor_n.powi(2))
                    .max(self.scatter_n2.unwrap_or(0.0));
                match self.track.as_mut().filter(|t| t.released_t_s.is_none()) {
                    Some(track) => {
                        let s = track.p_n2 + r;
                        let worst = (z[0] - track.x_n[0]).abs().max((z[1] - track.x_n[1]).abs());
                        let k_sigma = worst / s.sqrt();
                        if k_sigma <= o.gate_sigma {
                            if o.scatter_memory_frames > 0.0 {
                                let excess = ((z[0] - track.x_n[0]).powi(2) - track.p_n2).max(0.0);
                                let weight = 1.0 / o.scatter_memory_frames.max(1.0);
                                self.scatter_n2 = Some(match self.scatter_n2 {
                                    Some(v) => v + weight * (excess - v),
                                    None => excess,
                                });
                            }
                            // Beyond `huber_sigma` an innovation counts as
                            // one at it: no single frame steps the output.
                            let gain = track.p_n2 / s * (o.huber_sigma / k_sigma).min(1.0);
                            for (x, z) in track.x_n.iter_mut().zip(z) {
                                *x += gain * (z - *x);
                            }
                            track.p_n2 *= 1.0 - gain;
                            track.model_n2 = model_n2;
                            track.last_trusted_t_s = t_s;
                            self.pending.clear();
                            return self.tracking();
                        }
                        if self.confirm(t_s, z, r, model_n2) {
                            return self.tracking();
                        }
                        format!(
                            "a jump of {worst:.2} N from the output ({k_sigma:.1} sigma) not yet \
                             seen by {} frames",
                            o.confirm_frames
                        )
                    }
                    None => {
                        if self.confirm(t_s, z, r, model_n2) {
                            return self.tracking();
                        }
                        format!(
                            "starting: {} of {} agreeing frames",
                            self.pending.len(),
                            o.confirm_frames
                        )
                    }
                }
            }
        };
        self.holding(t_s, reason)
    }

    /// Adds a frame the track does not explain; when the last
    /// `confirm_frames` agree with one another, the track starts again at
    /// the newest (true).
    fn confirm(&mut self, t_s: f64, z: [f64; 2], r: f64, model_n2: f64) -> bool {
        let o = self.options;
        let q2 = o.process_n_per_sqrt_s * o.process_n_per_sqrt_s;
        let agrees = self.pending.last().is_none_or(|&(t, x, p, _)| {
            let s = p + r + q2 * (t_s - t).max(0.0);
            (z[0] - x[0]).abs().max((z[1] - x[1]).abs()) <= o.gate_sigma * s.sqrt()
        });
        if !agrees {
            self.pending.clear();
        }
        self.pending.push((t_s, z, r, model_n2));
        if self.pending.len() < o.confirm_frames.max(1) {
            return false;
        }
        self.track = Some(Track {
            t_s,
            x_n: z,
            p_n2: r,
            model_n2,
            last_trusted_t_s: t_s,
            released_t_s: None,
        });
        self.pending.clear();
        true
    }

    fn tracking(&self) -> SafeForce {
        let track = self.track.expect("tracking has a track");
        SafeForce {
            insertion_force_n: track.x_n[0],
            axial_force_n: track.x_n[1],
            sigma_n: (track.p_n2 + track.model_n2).sqrt(),
            state: OutputState::Tracking,
            reason: None,
        }
    }

    /// The output while the newest frame is not trusted: held, then
    /// decaying (at once and faster if a pull released it); once decayed to
    /// a hundredth the track is dropped, and the output starts again only
    /// from agreeing frames.
    fn holding(&mut self, t_s: f64, reason: String) -> SafeForce {
        let o = self.options;
        let Some(track) = self.track.as_mut() else {
            return SafeForce {
                insertion_force_n: 0.0,
                axial_force_n: 0.0,
                sigma_n: 0.0,
                state: OutputState::NoEstimate,
                reason: Some(reason),
            };
        };
        let track = *track;
        let hold_ends_s = track.last_trusted_t_s + o.hold_s;
        let scale = match track.released_t_s {
            None if t_s <= hold_ends_s => 1.0,
            None => (-(t_s - hold_ends_s) / o.decay_tau_s).exp(),
            // From the pull, and from the hold's end if that came first.
            Some(released) => {
                (-(t_s - released) / o.release_decay_tau_s).exp()
                    * (-(released - hold_ends_s).max(0.0) / o.decay_tau_s).exp()
            }
        };
        if scale < 0.01 {
            self.track = None;
            return self.holding(t_s, reason);
        }
        let state = if scale < 1.0 {
            OutputState::Decaying
        } else {
            OutputState::Held
        };
        let pulled = self
            .travel
            .and_then(|t| t.pulled_from_mm)
            .zip(self.inserted_mm);
        let reason = match (track.released_t_s, pulled) {
            (Some(_), Some((from, now))) => format!(
                "{reason}; the catheter was pulled back {:.2} mm: the force from the push \
                 decays",
                from - now
            ),
            _ => reason,
        };
        SafeForce {
            insertion_force_n: scale * track.x_n[0],
            axial_force_n: scale * track.x_n[1],
            sigma_n: (track.p_n2 + track.model_n2).sqrt(),
            state,
            reason: Some(reason),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 1.0 / 30.0;

    fn estimate(force_n: f64) -> Measurement {
        explained(force_n, 0.0)
    }

    /// A frame's estimate (insertion and axial force alike) claiming
    /// `sigma_n`, none of it the model's.
    fn claiming(force_n: f64, sigma_n: f64) -> Measurement {
        Measurement::Estimate {
            insertion_force_n: force_n,
            axial_force_n: force_n,
            sigma_n: Some(sigma_n),
            model_sigma_n: 0.0,
            expected_change_n: 0.0,
        }
    }

    /// A frame's estimate with a change its motion explains.
    fn explained(force_n: f64, expected_change_n: f64) -> Measurement {
        Measurement::Estimate {
            insertion_force_n: force_n,
            axial_force_n: force_n,
            sigma_n: Some(0.02),
            model_sigma_n: 0.0,
            expected_change_n,
        }
    }

    /// The contact model's share of a frame's 1-sigma repeats from frame to
    /// frame: a second of frames averages the rest down, not it. Frames of
    /// 0.2 N 1-sigma of which 0.15 N is the model's: the output's 1-sigma
    /// settles between 0.15 N and 0.2 N (without the share it would fall
    /// with the square root of the frames averaged, below 0.15 N).
    #[test]
    fn the_contact_models_share_of_sigma_is_not_averaged_away() {
        let sigma_of = |model_sigma_n: f64| {
            let mut out = SafeOutput::default();
            let mut last = None;
            for k in 0..30 {
                let y = out.update(
                    k as f64 * DT,
                    Measurement::Estimate {
                        insertion_force_n: 0.6,
                        axial_force_n: 0.5,
                        sigma_n: Some(0.2),
                        model_sigma_n,
                        expected_change_n: 0.0,
                    },
                );
                if k >= 2 {
                    assert_eq!(y.state, OutputState::Tracking, "frame {k}: {y:?}");
                }
                last = Some(y.sigma_n);
            }
            last.unwrap()
        };
        let with_share = sigma_of(0.15);
        assert!((0.15..0.2).contains(&with_share), "{with_share} N");
        assert!(sigma_of(0.0) < 0.15, "{} N", sigma_of(0.0));
    }

    /// A slow ramp with one frame 5 N off: the output never leaves the
    /// ramp by more than the noise, and says it held.
    #[test]
    fn a_spike_frame_is_held_over_not_rendered() {
        let mut out = SafeOutput::default();
        let mut held = 0;
        for k in 0..90 {
            let t = k as f64 * DT;
            let truth = 0.5 + 0.2 * t;
            let z = if k == 45 { truth + 5.0 } else { truth };
            let y = out.update(t, estimate(z));
            if k >= 3 {
                assert!(
                    (y.insertion_force_n - truth).abs() < 0.05,
                    "frame {k}: {y:?}"
                );
            }
            if y.state == OutputState::Held {
                held += 1;
                assert!(y.reason.as_deref().unwrap().contains("jump of"), "{y:?}");
            }
        }
        assert_eq!(held, 1);
    }

    /// A drop the frames' motion explains (the friction turning after a
    /// reversal) is followed from its first frame; the same drop
    /// unexplained is gated until frames confirm it.
    #[test]
    fn a_change_the_motion_explains_is_followed_at_once() {
        let run = |expected_change_n: f64| {
            let mut out = SafeOutput::default();
            let mut y = None;
            for k in 0..40 {
                let force_n = if k < 30 { 1.2 } else { 0.2 };
                let m = explained(force_n, if k == 30 { expected_change_n } else { 0.0 });
                let frame = out.update(k as f64 * DT, m);
                if k == 30 {
                    y = Some(frame);
                }
            }
            y.unwrap()
        };
        let explained = run(1.0);
        assert_eq!(explained.state, OutputState::Tracking);
        assert!(explained.insertion_force_n < 0.3, "{explained:?}");
        let unexplained = run(0.0);
        assert_eq!(unexplained.state, OutputState::Held);
        assert_eq!(unexplained.insertion_force_n, 1.2);
    }

    /// Stick-slip: a real step is taken after `confirm_frames` frames.
    #[test]
    fn a_step_seen_by_consecutive_frames_is_taken() {
        let mut out = SafeOutput::default();
        let mut taken_at = None;
        for k in 0..30 {
            let z = if k < 10 { 0.4 } else { 1.4 };
            let y = out.update(k as f64 * DT, estimate(z));
            if k >= 10 && taken_at.is_none() && (y.insertion_force_n - 1.4).abs() < 1e-9 {
                taken_at = Some(k);
            }
            if k >= 10 && taken_at.is_none() {
                assert!((y.insertion_force_n - 0.4).abs() < 0.01, "{y:?}");
            }
        }
        assert_eq!(
            taken_at,
            Some(10 + SafeOutputOptions::default().confirm_frames - 1)
        );
    }

    /// Without trusted frames the output holds, then decays smoothly to
    /// zero, and starts again only from agreeing frames.
    #[test]
    fn invalid_frames_hold_then_decay_without_a_jump() {
        let mut out = SafeOutput::default();
        for k in 0..10 {
            out.update(k as f64 * DT, estimate(1.0));
        }
        let mut previous = 1.0;
        let mut states = vec![];
        for k in 10..100 {
            let y = out.update(k as f64 * DT, Measurement::Rejected("shape: kinked".into()));
            assert!(y.insertion_force_n <= previous + 1e-12, "{y:?}");
            assert!(
                previous - y.insertion_force_n < 0.1,
                "a drop of more than 0.1 N a frame"
            );
            assert_eq!(y.reason.as_deref(), Some("shape: kinked"));
            previous = y.insertion_force_n;
            states.push(y.state);
        }
        assert_eq!(states[0], OutputState::Held);
        assert!(states.contains(&OutputState::Decaying));
        assert_eq!(*states.last().unwrap(), OutputState::NoEstimate);
        assert_eq!(previous, 0.0);
        // One frame alone does not restart the output.
        let y = out.update(100.0 * DT, estimate(6.0));
        assert_eq!(y.state, OutputState::NoEstimate);
        assert_eq!(y.insertion_force_n, 0.0);
    }

    /// A push at 4.5 mm/s for ten frames at 1 N.
    fn pushed(out: &mut SafeOutput) {
        for k in 0..10 {
            out.observe_insertion(100.0 + 0.15 * k as f64);
            out.update(k as f64 * DT, estimate(1.0));
        }
    }

    /// A hold ends once the robot pulls the catheter back: the output
    /// decays from the frame before the pull at `release_decay_tau_s`
    /// (never a step: each frame takes off at most that decay's share), a
    /// frame that agrees with the held force does not take it back, and
    /// only agreeing frames restart it. Stopped, or pushing on, the hold
    /// holds.
    #[test]
    fn a_retraction_ends_the_hold() {
        let o = SafeOutputOptions::default();
        let most_a_frame = 1.0 - (-DT / o.release_decay_tau_s).exp() + 1e-12;
        for (step_mm, released) in [(-0.34, true), (0.0, false), (0.15, false)] {
            let mut out = SafeOutput::default();
            pushed(&mut out);
            let mut previous = 1.0;
            for k in 10..14 {
                out.observe_insertion(101.35 + step_mm * (k - 9) as f64);
                let y = out.update(k as f64 * DT, Measurement::Rejected("shape: kinked".into()));
                let expected = if released {
                    OutputState::Decaying
                } else {
                    OutputState::Held
                };
                assert_eq!(y.state, expected, "step {step_mm} mm, frame {k}: {y:?}");
                assert!(y.insertion_force_n <= previous + 1e-12);
                assert!(
                    previous - y.insertion_force_n <= most_a_frame * previous,
                    "{y:?}"
                );
                if released {
                    let expected = (-((k - 9) as f64 * DT) / o.release_decay_tau_s).exp();
                    assert!((y.insertion_force_n - expected).abs() < 1e-9, "{y:?}");
                    assert!(y.reason.unwrap().contains("pulled back"));
                }
                previous = y.insertion_force_n;
            }
            if released {
                // The held force read again does not take it back up.
                out.observe_insertion(99.0);
                let y = out.update(14.0 * DT, estimate(1.0));
                assert_eq!(y.state, OutputState::Decaying, "{y:?}");
                assert!(y.insertion_force_n < previous, "{y:?}");
                // Frames that agree among themselves restart it.
                for k in 15..17 {
                    out.observe_insertion(99.0 - 0.15 * (k - 14) as f64);
                    out.update(k as f64 * DT, estimate(0.2));
                }
                let y = out.update(17.0 * DT, estimate(0.2));
                assert_eq!(y.state, OutputState::Tracking, "{y:?}");
                assert!((y.insertion_force_n - 0.2).abs() < 1e-9, "{y:?}");
                // A hold while the pull goes on holds what the pull's
                // frames said.
                out.observe_insertion(98.5);
                let y = out.update(18.0 * DT, Measurement::Rejected("shape: kinked".into()));
                assert_eq!(y.state, OutputState::Held, "{y:?}");
                assert!((y.insertion_force_n - 0.2).abs() < 1e-9, "{y:?}");
            }
        }
    }

    /// A pull ends the push's output while it is tracking too: estimates
    /// that still read the push's force (the friction model turning with
    /// the travel) decay with the held force instead of being followed,
    /// until three frames agree; a pause, or the robot's jitter under the
    /// turn's threshold, does not.
    #[test]
    fn a_retraction_releases_a_tracking_output() {
        for (step_mm, released) in [(-0.34, true), (-0.05, false), (0.0, false)] {
            let mut out = SafeOutput::default();
            pushed(&mut out);
            out.observe_insertion(101.35 + step_mm);
            let y = out.update(10.0 * DT, estimate(1.0));
            if !released {
                assert_eq!(y.state, OutputState::Tracking, "step {step_mm} mm: {y:?}");
                continue;
            }
            assert_eq!(y.state, OutputState::Decaying, "{y:?}");
            assert!(y.insertion_force_n < 0.75, "{y:?}");
            assert!(y.reason.as_deref().unwrap().starts_with("starting: 1 of 3"));
            out.observe_insertion(101.35 + 2.0 * step_mm);
            let y = out.update(11.0 * DT, estimate(0.9));
            assert_eq!(y.state, OutputState::Decaying, "{y:?}");
            assert!(y.insertion_force_n < 0.55, "{y:?}");
            out.observe_insertion(101.35 + 3.0 * step_mm);
            let y = out.update(12.0 * DT, estimate(0.8));
            assert_eq!(y.state, OutputState::Tracking, "{y:?}");
            assert!((y.insertion_force_n - 0.8).abs() < 1e-9, "{y:?}");
        }
    }

    /// A trusted frame far from the output (inside the gate) moves it as a
    /// frame `huber_sigma` away would: after a steady 1 N, a frame 3 sigma
    /// of the innovation above it steps the output by 2/3 of the Kalman
    /// step, and by all of it with the weight off.
    #[test]
    fn a_far_frame_inside_the_gate_moves_the_output_as_one_at_the_huber_bound() {
        for (huber_sigma, share_of_step) in [(2.0, 2.0 / 3.0), (f64::INFINITY, 1.0)] {
            let o = SafeOutputOptions {
                huber_sigma,
                ..SafeOutputOptions::default()
            };
            let mut out = SafeOutput::new(o);
            let mut y = out.update(0.0, estimate(1.0));
            for k in 1..100 {
                y = out.update(k as f64 * DT, estimate(1.0));
            }
            assert_eq!(y.state, OutputState::Tracking);
            // The frame's own variance is under the floor; the learnt
            // scatter of a constant stream is none.
            let p = y.sigma_n.powi(2) + o.process_n_per_sqrt_s.powi(2) * DT;
            let innovation_sd = (p + o.measurement_floor_n.powi(2)).sqrt();
            let next = out.update(100.0 * DT, estimate(1.0 + 3.0 * innovation_sd));
            assert_eq!(next.state, OutputState::Tracking, "{next:?}");
            let kalman_step = p / innovation_sd.powi(2) * 3.0 * innovation_sd;
            let step = next.insertion_force_n - y.insertion_force_n;
            assert!(
                (step - share_of_step * kalman_step).abs() < 1e-9,
                "huber {huber_sigma}: step {step} N, Kalman's {kalman_step} N"
            );
        }
    }

    /// A frame's own 1-sigma is taken at `frame_sigma_share` of it: frames
    /// that claim 0.05 and 0.1 N, alternating at 1.0 and 1.3 N, are weighed
    /// alike at the 0.05 N floor (the output's mean is their mean); taken
    /// at their word, the second weighs a quarter and the output leans to
    /// the first (the Huber weight off: it weighs frames by their distance,
    /// not their claim).
    #[test]
    fn frames_within_twice_the_floor_are_weighed_alike() {
        let mean_output = |frame_sigma_share: f64| {
            let mut out = SafeOutput::new(SafeOutputOptions {
                frame_sigma_share,
                scatter_memory_frames: 0.0,
                huber_sigma: f64::INFINITY,
                ..SafeOutputOptions::default()
            });
            let mut sum = 0.0;
            for k in 0..400 {
                let (z, sigma) = if k % 2 == 0 { (1.0, 0.05) } else { (1.3, 0.1) };
                let y = out.update(k as f64 * DT, claiming(z, sigma));
                if k >= 200 {
                    assert_eq!(y.state, OutputState::Tracking, "frame {k}: {y:?}");
                    sum += y.insertion_force_n;
                }
            }
            sum / 200.0
        };
        let halved = mean_output(SafeOutputOptions::default().frame_sigma_share);
        let whole = mean_output(1.0);
        assert!((halved - 1.15).abs() < 1e-3, "at half: {halved} N");
        assert!(whole < 1.1, "at their word: {whole} N");
    }

    /// Frames that scatter four times more than their 1-sigma says (a
    /// constant 0.7 N read with 0.2 N of noise, each frame claiming 0.05 N):
    /// the learnt scatter makes the output average them and its 1-sigma
    /// cover its error (a little more than a Gaussian 95 %: the filter
    /// allows for a force that wanders, this one does not); taking the
    /// frames at their word does neither.
    #[test]
    fn the_frames_scatter_is_learnt_and_averaged() {
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        let run = |scatter_memory_frames: f64| {
            let mut out = SafeOutput::new(SafeOutputOptions {
                scatter_memory_frames,
                ..SafeOutputOptions::default()
            });
            let noise = Normal::new(0.0f64, 0.2).unwrap();
            let mut rng = rand::rngs::StdRng::seed_from_u64(3);
            let (mut squared, mut covered, mut counted) = (0.0, 0, 0);
            for k in 0..3000 {
                let z: f64 = (0.7 + noise.sample(&mut rng)).max(0.0);
                let y = out.update(k as f64 * DT, claiming(z, 0.05));
                if k >= 300 && y.state == OutputState::Tracking {
                    let error = y.insertion_force_n - 0.7;
                    squared += error * error;
                    covered += usize::from(error.abs() <= 2.0 * y.sigma_n);
                    counted += 1;
                }
            }
            assert!(counted > 2000, "{counted} frames tracked");
            (
                (squared / counted as f64).sqrt(),
                covered as f64 / counted as f64,
            )
        };
        let (learnt_rms, learnt_cover) = run(50.0);
        let (told_rms, told_cover) = run(0.0);
        assert!(learnt_rms < 0.09, "learnt: {learnt_rms} N RMS");
        assert!(
            told_rms > learnt_rms * 1.15,
            "told {told_rms}, learnt {learnt_rms} N RMS"
        );
        assert!(
            (0.9..=0.995).contains(&learnt_cover),
            "learnt: {learnt_cover} within 2 sigma"
        );
        assert!(told_cover < 0.7, "told: {told_cover} within 2 sigma");
    }

    /// Alternating wild frames never agree: no output starts from them.
    #[test]
    fn disagreeing_frames_never_start_the_output() {
        let mut out = SafeOutput::default();
        for k in 0..30 {
            let z = if k % 2 == 0 { 0.2 } else { 6.0 };
            let y = out.update(k as f64 * DT, estimate(z));
            assert_eq!(y.state, OutputState::NoEstimate, "frame {k}");
        }
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(256))]

        /// Whatever the frames say (forces of 0-10 N, refusals anywhere,
        /// any sigma and model share), the output is finite, never negative and never above
        /// the largest force any frame gave.
        #[test]
        fn the_output_stays_within_what_the_frames_said(
            frames in proptest::collection::vec(
                (proptest::option::of((0.0f64..10.0, proptest::option::of(0.0f64..1.0), 0.0f64..0.5)), 0.001f64..0.2),
                1..120,
            )
        ) {
            let mut out = SafeOutput::default();
            let (mut t, mut largest) = (0.0, 0.0f64);
            for (frame, dt) in frames {
                t += dt;
                let measurement = match frame {
                    Some((force, sigma_n, model_sigma_n)) => {
                        largest = largest.max(force);
                        Measurement::Estimate { insertion_force_n: force, axial_force_n: force, sigma_n, model_sigma_n, expected_change_n: 0.0 }
                    }
                    None => Measurement::Rejected("refused".into()),
                };
                let y = out.update(t, measurement);
                proptest::prop_assert!(y.insertion_force_n.is_finite() && y.sigma_n.is_finite());
                proptest::prop_assert!(y.insertion_force_n >= 0.0);
                proptest::prop_assert!(y.insertion_force_n <= largest + 1e-9, "{y:?} above {largest}");
            }
        }

        /// A smooth force with up to two isolated spikes of 1-8 N: no
        /// spike reaches the output.
        #[test]
        fn isolated_spikes_never_reach_the_output(
            level in 0.1f64..1.5,
            slope in -0.3f64..0.3,
            spikes in proptest::collection::vec((10usize..80, 1.0f64..8.0), 1..3),
        ) {
            let mut out = SafeOutput::default();
            for k in 0..90 {
                let t = k as f64 * DT;
                let truth = (level + slope * t).max(0.0);
                let spike = spikes
                    .iter()
                    .filter(|(at, _)| *at == k)
                    .map(|(_, size)| size)
                    .sum::<f64>();
                let y = out.update(t, estimate(truth + spike));
                proptest::prop_assert!(
                    y.insertion_force_n <= truth + 0.1,
                    "frame {k}: {} N rendered, {truth} N true", y.insertion_force_n
                );
            }
        }
    }
}
