//! The contact search of one pass about a reference: greedy additions,
//! exchanges, backward elimination and the significance test, each a phase
//! of [`Search`], then the set's friction and port pose.

use super::load_basis::{Load, LoadBasis};
use super::*;

/// Golden-section steps of a locus's refinement: its bracket of two
/// candidate spacings shrinks to 0.618^8 = 2 % of one (0.03 mm on 60 mm
/// with 40 candidates); 16 read the acceptance frames no better.
pub(super) const GOLDEN_STEPS: usize = 8;

/// Refines each locus in turn (two passes of golden-section search within
/// one candidate `spacing`, at least `min_gap` from the others), keeping a
/// move only when it lowers the penalised RSS against `rhs` under `ridge`
/// (see [`solve`]).
#[allow(clippy::too_many_arguments)]
pub(super) fn refine_loci(
    loci: &mut [f64],
    loci_blocks: &mut [Load],
    column: &dyn Fn(f64) -> Load,
    basis: &LoadBasis,
    ridge: f64,
    spacing: f64,
    s_min: f64,
    min_gap: f64,
) {
    let mut equations = NormalEquations::new(basis, loci_blocks.to_vec(), ridge);
    for _pass in 0..2 {
        for i in 0..loci.len() {
            let mut lo = (loci[i] - spacing).max(s_min + 1e-6);
            let mut hi = (loci[i] + spacing).min(1.0);
            for (k, &o) in loci.iter().enumerate() {
                if k == i {
                    continue;
                }
                if o < loci[i] {
                    lo = lo.max(o + min_gap);
                } else {
                    hi = hi.min(o - min_gap);
                }
            }
            if hi <= lo {
                continue;
            }
            let best = {
                let varied = VariedLoad::new(&equations, i);
                let rss_at = |trial: &Load| varied.rss(trial).unwrap_or(f64::INFINITY);
                let current = rss_at(&loci_blocks[i]);
                let (mut a, mut b) = (lo + 0.382 * (hi - lo), lo + 0.618 * (hi - lo));
                let (mut fa, mut fb) = (rss_at(&column(a)), rss_at(&column(b)));
                for _ in 0..GOLDEN_STEPS {
                    if fa < fb {
                        hi = b;
                        (b, fb) = (a, fa);
                        a = lo + 0.382 * (hi - lo);
                        fa = rss_at(&column(a));
                    } else {
                        lo = a;
                        (a, fa) = (b, fb);
                        b = lo + 0.618 * (hi - lo);
                        fb = rss_at(&column(b));
                    }
                }
                // The bracket's ends too: the tip (s = 1) is a common locus.
                let mut best = if fa < fb { (a, fa) } else { (b, fb) };
                for end in [lo, hi] {
                    if end == 1.0 {
                        let f = rss_at(&column(end));
                        if f < best.1 {
                            best = (end, f);
                        }
                    }
                }
                (best.1 < current).then_some(best.0)
            };
            if let Some(s) = best {
                loci[i] = s;
                loci_blocks[i] = column(s);
                equations.set(i, loci_blocks[i].clone());
            }
        }
    }
}

/// Where a pass of the search starts.
#[derive(Clone, Copy)]
pub(super) enum Start<'a> {
    /// From no contacts.
    Unloaded,
    /// From these loci, refined, then removing contacts (about a loaded
    /// rod: adding there never paid).
    From(&'a [f64]),
    /// From these loci (the previous frame's contacts), refined, then
    /// adding and removing contacts as from none.
    Warm(&'a [f64]),
    /// These loci, refined, only: their RSS about this reference.
    Validate(&'a [f64]),
}

/// The BIC price of a contact in chi-square units: ln(observations) per
/// parameter, two normal components (three coordinates per point).
pub(super) fn bic_price(shape: &Shape) -> f64 {
    2.0 * (3.0 * shape.report.points_used.max(2) as f64).ln()
}

/// One pass of the contact search about a reference: what every phase
/// shares (the misfit's metric, the candidates, the prices) and the set
/// the phases change.
pub(super) struct Search<'p, 'a> {
    pub(super) shape: &'p Shape,
    pub(super) options: &'p BalanceOptions,
    pub(super) reference: &'p Reference<'a>,
    pub(super) metric: &'p PositionMetric,
    /// The measured moments in the metric (the misfit of no contacts), and
    /// the tables every load's block is combined from.
    pub(super) basis: LoadBasis,
    /// The force prior's ridge (see [`solve`]).
    pub(super) ridge: f64,
    /// The points' variance per row, mm^2.
    pub(super) variance: f64,
    /// The misfit's degrees of freedom before any contact.
    pub(super) n_eff: f64,
    /// A contact's BIC price, chi-square units.
    pub(super) price: f64,
    /// Distance between two candidates, in s.
    pub(super) spacing: f64,
    /// Candidate loci and their blocks (after [`Search::start`]).
    pub(super) candidates: Vec<Station>,
    pub(super) blocks: Vec<Load>,
    /// The current set: loci, their blocks, its RSS.
    pub(super) loci: Vec<f64>,
    pub(super) loci_blocks: Vec<Load>,
    pub(super) best_rss: f64,
    pub(super) unloaded_rss: f64,
    /// The RSS of the start loci (see [`Selection::start_rss`]).
    pub(super) start_rss: Option<f64>,
}

impl<'p, 'a> Search<'p, 'a> {
    pub(super) fn new(
        shape: &'p Shape,
        options: &'p BalanceOptions,
        reference: &'p Reference<'a>,
        metric: &'p PositionMetric,
        points: Option<&PointOffsets>,
        variance: f64,
    ) -> Self {
        let rhs = metric.positions_of(&reference.balance.rhs);
        // Measured against the points the residual has a degree of freedom
        // per row less the free motions; against the fit alone, three per
        // effective parameter of the fit.
        let n_eff = if points.is_some_and(|p| p.from_points) {
            metric.observed_rows() as f64 - 5.0
        } else {
            position_samples(shape)
        };
        let basis = LoadBasis::new(&reference.balance, metric, &rhs);
        let unloaded_rss = basis.rhs_norm2;
        Search {
            shape,
            options,
            reference,
            metric,
            ridge: variance / (CONTACT_FORCE_PRIOR_N * CONTACT_FORCE_PRIOR_N),
            variance,
            n_eff,
            price: bic_price(shape),
            spacing: (1.0 - options.s_min) / options.candidates as f64,
            candidates: Vec::new(),
            blocks: Vec::new(),
            loci: Vec::new(),
            loci_blocks: Vec::new(),
            best_rss: unloaded_rss,
            unloaded_rss,
            start_rss: None,
            basis,
        }
    }

    /// The reference's station at `sigma`, its normal-plane axes the
    /// directions (and prior scales) a contact's two force components act
    /// along: turned to the wall's normal where a vessel model says which
    /// wall is in reach ([`ContactSites::force_axes`]).
    pub(super) fn locus_at(&self, sigma: f64) -> Station {
        let mut station = (self.reference.station)(sigma);
        if let Some(sites) = &self.options.sites {
            (station.d2, station.d3) = sites.force_axes(sigma, &station.d2, &station.d3);
        }
        station
    }

    /// The normal force of contact `k` with coefficients `x` (2 per
    /// contact), N.
    fn normal_force_n(&self, k: usize, x: &DVector<f64>) -> f64 {
        let st = self.locus_at(self.loci[k]);
        (st.d2 * x[2 * k] + st.d3 * x[2 * k + 1]).norm()
    }

    /// A load's position-misfit block at `sigma`.
    pub(super) fn weighed(&self, sigma: f64) -> Load {
        self.basis
            .load(&self.reference.balance, &self.locus_at(sigma))
    }

    /// The blocks of `loads` themselves (misfit rows x 2 each).
    fn explicit(&self, loads: &[Load]) -> Vec<DMatrix<f64>> {
        loads.iter().map(|load| self.basis.block(load)).collect()
    }

    /// The variance a model's residual implies, when larger than the
    /// noise's (noise correlated along the curve, or a shape no load
    /// pattern explains): then a contact has to explain more than that
    /// residual to be kept.
    pub(super) fn variance_given(&self, rss: f64, k: usize) -> f64 {
        self.variance
            .max(rss / (self.n_eff - (2 * k) as f64).max(1.0))
    }

    /// Refines `loci` and their blocks (see [`refine_loci`]).
    pub(super) fn refine(&self, loci: &mut [f64], loci_blocks: &mut [Load]) {
        refine_loci(
            loci,
            loci_blocks,
            &|sigma| self.weighed(sigma),
            &self.basis,
            self.ridge,
            self.spacing,
            self.options.s_min,
            self.options.min_separation,
        )
    }

    /// The forces and RSS of a set of blocks.
    pub(super) fn solve_set(&self, blocks: &[Load]) -> Option<(DVector<f64>, f64)> {
        NormalEquations::new(&self.basis, blocks.to_vec(), self.ridge).solved()
    }

    /// Takes the start's loci as the current set (refined unless only
    /// validated), and places the candidates when the search goes on.
    /// About a loaded rod the search goes on from its loads (the
    /// linearisation is good near them, not about the unloaded rod).
    pub(super) fn start(&mut self, start: Start) -> bool {
        self.start_rss = (!matches!(start, Start::Unloaded)).then_some(self.unloaded_rss);
        let (start_loci, search) = match start {
            Start::Unloaded => (&[][..], true),
            Start::From(l) | Start::Warm(l) => (l, true),
            Start::Validate(l) => (l, false),
        };
        if !start_loci.is_empty() {
            let mut l = start_loci.to_vec();
            let mut b: Vec<Load> = l.iter().map(|&s| self.weighed(s)).collect();
            if search {
                self.refine(&mut l, &mut b);
            }
            if let Some((_, rss)) = self.solve_set(&b) {
                (self.loci, self.loci_blocks, self.best_rss) = (l, b, rss);
                self.start_rss = Some(rss);
            }
        }
        if search {
            let options = self.options;
            self.candidates = (1..=options.candidates)
                .map(|k| {
                    options.s_min + (1.0 - options.s_min) * k as f64 / options.candidates as f64
                })
                .map(|sigma| self.locus_at(sigma))
                .collect();
            self.blocks = self
                .candidates
                .iter()
                .map(|c| self.basis.load(&self.reference.balance, c))
                .collect();
        }
        search
    }

    /// The set as it stands, without forces solved (a validated start).
    pub(super) fn validated(self) -> Selection {
        Selection {
            blocks: self.explicit(&self.loci_blocks),
            loci: self.loci,
            x: DVector::zeros(0),
            rss: self.best_rss,
            friction: Vec::new(),
            stations: Vec::new(),
            pose: [0.0; 5],
            rest_nmm: None,
            start_rss: self.start_rss,
            unloaded_rss: self.unloaded_rss,
            locus_columns: Vec::new(),
        }
    }

    /// Greedy additions under BIC: the candidate that lowers the RSS most,
    /// every locus refined after each, kept while it pays its price.
    pub(super) fn add_greedily(&mut self) {
        let min_gap = self.options.min_separation;
        while self.loci.len() < self.options.max_contacts {
            let mut step: Option<(usize, f64)> = None;
            let equations = NormalEquations::new(&self.basis, self.loci_blocks.clone(), self.ridge);
            for c in 0..self.candidates.len() {
                if self
                    .loci
                    .iter()
                    .any(|&s| (s - self.candidates[c].s).abs() < min_gap)
                {
                    continue;
                }
                if let Some((_, rss)) = equations.added(&self.blocks[c]) {
                    if step.is_none_or(|(_, r)| rss < r) {
                        step = Some((c, rss));
                    }
                }
            }
            let Some((c, _)) = step else { break };
            let mut trial = self.loci.clone();
            let mut trial_blocks = self.loci_blocks.clone();
            trial.push(self.candidates[c].s);
            trial_blocks.push(self.blocks[c].clone());
            self.refine(&mut trial, &mut trial_blocks);
            let Some((_, rss)) = self.solve_set(&trial_blocks) else {
                break;
            };
            // BIC with the variance known: chi-square plus ln(observations)
            // per parameter.
            let sigma2 = self.variance_given(rss, trial.len());
            if (self.best_rss - rss) / sigma2 <= self.price {
                break;
            }
            (self.loci, self.loci_blocks, self.best_rss) = (trial, trial_blocks, rss);
        }
    }

    /// Exchanges: the greedy additions can settle in a local optimum (a
    /// load near the tip taken first, the second placed to make up for
    /// it); the move of one locus to any candidate that lowers the RSS
    /// most is taken, the set refined, while that pays.
    pub(super) fn exchange(&mut self) {
        let min_gap = self.options.min_separation;
        for _ in 0..MAX_EXCHANGES {
            let equations = NormalEquations::new(&self.basis, self.loci_blocks.clone(), self.ridge);
            let mut step: Option<(usize, usize, f64)> = None;
            for k in 0..self.loci.len() {
                for c in 0..self.candidates.len() {
                    let s = self.candidates[c].s;
                    if (s - self.loci[k]).abs() <= self.spacing
                        || self
                            .loci
                            .iter()
                            .enumerate()
                            .any(|(i, &o)| i != k && (o - s).abs() < min_gap)
                    {
                        continue;
                    }
                    if let Some((_, rss)) = equations.replaced(k, &self.blocks[c]) {
                        if step.is_none_or(|(_, _, r)| rss < r) {
                            step = Some((k, c, rss));
                        }
                    }
                }
            }
            let Some((k, c, rss)) = step else { break };
            if rss >= self.best_rss {
                break;
            }
            let (mut trial, mut trial_blocks) = (self.loci.clone(), self.loci_blocks.clone());
            trial[k] = self.candidates[c].s;
            trial_blocks[k] = self.blocks[c].clone();
            self.refine(&mut trial, &mut trial_blocks);
            let Some((_, rss)) = self.solve_set(&trial_blocks) else {
                break;
            };
            if rss >= self.best_rss {
                break;
            }
            (self.loci, self.loci_blocks, self.best_rss) = (trial, trial_blocks, rss);
        }
    }

    /// Backward elimination: a contact whose removal (the rest refined)
    /// costs less than its BIC price goes (a greedy addition can become
    /// redundant once later loci settle). The removals are ranked by their
    /// RSS with the rest where they are, and only the best
    /// [`REFINED_REMOVALS`] are refined.
    pub(super) fn eliminate_backward(&mut self) {
        while self.loci.len() > 1 {
            let sigma2 = self.variance_given(self.best_rss, self.loci.len());
            let equations = NormalEquations::new(&self.basis, self.loci_blocks.clone(), self.ridge);
            let mut ranked: Vec<(usize, f64)> = (0..self.loci.len())
                .filter_map(|k| equations.removed(k).map(|(_, r)| (k, r)))
                .collect();
            ranked.sort_by(|a, b| a.1.total_cmp(&b.1));
            let mut removal: Option<(Vec<f64>, Vec<Load>, f64)> = None;
            for &(k, _) in ranked.iter().take(REFINED_REMOVALS) {
                let (mut l, mut b) = (self.loci.clone(), self.loci_blocks.clone());
                l.remove(k);
                b.remove(k);
                self.refine(&mut l, &mut b);
                let Some((_, r)) = self.solve_set(&b) else {
                    continue;
                };
                if (r - self.best_rss) / sigma2 <= self.price
                    && removal.as_ref().is_none_or(|(_, _, rr)| r < *rr)
                {
                    removal = Some((l, b, r));
                }
            }
            let Some((l, b, r)) = removal else { break };
            self.loci = l;
            self.loci_blocks = b;
            self.best_rss = r;
        }
    }

    /// Drops contacts below the resolution or not significant (a pair of
    /// large opposite forces that only fits noise), least significant
    /// first, refining the rest: tested on the whole set, not as they are
    /// added (the first load of two leaves a misfit that would make it
    /// insignificant). Returns the kept set's forces and RSS.
    pub(super) fn drop_insignificant(&mut self) -> (DVector<f64>, f64) {
        loop {
            let (x, rss) = self
                .solve_set(&self.loci_blocks)
                .unwrap_or((DVector::zeros(2 * self.loci.len()), self.best_rss));
            let sigma2 = self.variance_given(rss, self.loci.len());
            let blocks = self.explicit(&self.loci_blocks);
            let set: Vec<&DMatrix<f64>> = blocks.iter().collect();
            let z = contact_significance(&stacked(&set), &x, sigma2, ForceSpread::AlongForce)
                .unwrap_or_else(|| vec![0.0; self.loci.len()]);
            let weakest = (0..self.loci.len())
                .map(|k| (k, self.normal_force_n(k, &x), z[k]))
                .filter(|(_, f, z)| *f < MIN_CONTACT_FORCE_N || *z < SIGNIFICANCE)
                .min_by(|a, b| a.2.total_cmp(&b.2))
                .map(|(k, f, _)| (k, f));
            match weakest {
                Some((k, _)) => {
                    self.loci.remove(k);
                    self.loci_blocks.remove(k);
                    let (mut loci, mut blocks) = (
                        std::mem::take(&mut self.loci),
                        std::mem::take(&mut self.loci_blocks),
                    );
                    self.refine(&mut loci, &mut blocks);
                    (self.loci, self.loci_blocks) = (loci, blocks);
                }
                None => return (x, rss),
            }
        }
    }

    /// The kept set with its friction (from the material velocity: it
    /// depends on the normal forces, and its moments enter the balance, so
    /// a fixed point is iterated), the model's port pose and rest moment,
    /// and the loci's derivative columns for the uncertainty.
    pub(super) fn finish(self, x: DVector<f64>, rss: f64, has_rest: bool) -> Selection {
        let balance = &self.reference.balance;
        let shape = self.shape;
        let stations: Vec<Station> = self.loci.iter().map(|&s| self.locus_at(s)).collect();
        let blocks = self.explicit(&self.loci_blocks);
        let (x, rss, friction, friction_moments) = match &self.options.friction {
            None => (x, rss, vec![Vector3::zeros(); self.loci.len()], None),
            Some(model) => {
                let friction_points: Vec<FrictionPoint> = self
                    .loci
                    .iter()
                    .zip(&stations)
                    // On the reference (friction along its tangent, normal
                    // to the forces), sliding the way the fit's material
                    // velocity says.
                    .map(|(&s, st)| FrictionPoint {
                        position: st.position,
                        tangent: st.d2.cross(&st.d3).normalize(),
                        normal_axes: [st.d2, st.d3],
                        ..FrictionPoint::at(shape, s, Some(model))
                    })
                    .collect();
                let friction_of = friction::point_contacts(balance, &friction_points);
                let ((x, rss), friction) =
                    friction::iterate(&balance.rhs, (x, rss), &friction_of, |moments| {
                        let set: Vec<&DMatrix<f64>> = blocks.iter().collect();
                        solve(&set, &self.metric.positions_of(moments), self.ridge)
                    });
                let moments = friction_of(&x).1;
                (x, rss, friction, Some(moments))
            }
        };
        // The model's moments less the measured: its port pose.
        let mut misfit = -balance.rhs.clone();
        for (k, block) in stations.iter().map(|st| columns(balance, st)).enumerate() {
            misfit += block.column(0) * x[2 * k] + block.column(1) * x[2 * k + 1];
        }
        if let Some(moments) = friction_moments {
            misfit += moments;
        }
        let free = self.metric.pose_correction(&misfit);
        let pose = std::array::from_fn(|k| free.get(k).copied().unwrap_or(0.0));
        // The rest moment is the nuisance's coefficient (the reference's
        // moment includes its own rest, the model's is all in the nuisance).
        let rest_nmm = has_rest.then(|| [5, 6].map(|k| free.get(k).copied().unwrap_or(0.0)));
        let s_from = balance.stations[0].s;
        let locus_columns = self
            .loci
            .iter()
            .enumerate()
            .filter(|(_, &sigma)| sigma < 1.0 - 1e-9)
            .map(|(k, &sigma)| {
                let h = LOCUS_STEP.min(1.0 - sigma);
                let (lo, hi) = ((sigma - h).max(s_from), sigma + h);
                let block = |sigma| self.basis.block(&self.weighed(sigma));
                let derivative = (block(hi) - block(lo)) / (hi - lo);
                derivative.column(0) * x[2 * k] + derivative.column(1) * x[2 * k + 1]
            })
            .collect();
        Selection {
            loci: self.loci,
            blocks,
            x,
            rss,
            friction,
            stations,
            pose,
            rest_nmm,
            start_rss: self.start_rss,
            unloaded_rss: self.unloaded_rss,
            locus_columns,
        }
    }
}

/// One pass of the search about `reference` from `start`: the set of
/// contacts the misfit against the points (or the fit) supports.
pub(super) fn select(
    shape: &Shape,
    options: &BalanceOptions,
    reference: &Reference,
    points: Option<&PointOffsets>,
    start: Start,
) -> Selection {
    let balance = &reference.balance;
    let j = balance.stations.len();
    let s_from = balance.stations[0].s;
    let s_max = balance.stations[j - 1].s;
    let variance = row_variance_mm2(shape, j);
    let rest = balance.rest_columns(shape, options.tip_curve);
    let metric = PositionMetric::new(
        balance,
        shape.length_mm() * (s_max - s_from),
        options.ei_nmm2,
        &MisfitNoise {
            row_variance_mm2: variance,
            covariance_mm2: noise_covariance_mm2(shape),
        },
        options.port.as_ref(),
        rest.as_ref(),
        points,
    );
    let mut search = Search::new(shape, options, reference, &metric, points, variance);
    if !search.start(start) {
        return search.validated();
    }
    // From a set the search only refines and removes (adding about a
    // loaded rod never paid on the forward-rod frames).
    if matches!(start, Start::Unloaded | Start::From(&[]) | Start::Warm(_)) {
        search.add_greedily();
    }
    search.exchange();
    search.eliminate_backward();
    let (x, rss) = search.drop_insignificant();
    search.finish(x, rss, rest.is_some())
}
