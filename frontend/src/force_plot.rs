//! Scrolling insertion-force plot (SVG): the last
//! [`protocol::FORCE_WINDOW_S`] seconds of every force series, N over s;
//! each with its 1-sigma band where the series states one, the estimate
//! with its moving average over [`MA_SAMPLES`] samples too.

use crate::format::{newtons, tick_step};
use leptos::prelude::*;
use protocol::{ForceSeries, ForceSource, Snapshot, FORCE_WINDOW_S};

const WIDTH: f64 = 640.0;
const HEIGHT: f64 = 220.0;
const LEFT: f64 = 56.0;
const RIGHT: f64 = 12.0;
const TOP: f64 = 12.0;
const BOTTOM: f64 = 30.0;
/// The force axis spans at least this much, N (the thesis's requirement is
/// 0-2 N; quiet phases should not blow noise up to full height).
const MIN_FORCE_SPAN_N: f64 = 0.25;
/// Samples of the estimate's moving average (MA10: the thesis's smoothed
/// force, a third of a second at 30 frames/s).
const MA_SAMPLES: usize = 10;

/// Axis ranges of the current window.
#[derive(Clone, Copy)]
struct Axes {
    t_min_s: f64,
    t_max_s: f64,
    f_min_n: f64,
    f_max_n: f64,
}

impl Axes {
    /// The window's samples and the highest limit line drawn, N.
    fn fit(series: &[ForceSeries], now_s: f64, top_limit_n: f64) -> Axes {
        let (mut lo, mut hi) = (0.0f64, MIN_FORCE_SPAN_N.max(top_limit_n));
        for sample in series.iter().flat_map(|s| &s.samples) {
            let upper = sample.insertion_force_n + sample.sigma_n.unwrap_or(0.0);
            lo = lo.min(sample.insertion_force_n.min(sample.axial_force_n));
            hi = hi.max(upper.max(sample.axial_force_n));
        }
        let pad = 0.08 * (hi - lo);
        // The window scrolls with server time once it has filled; before
        // that it starts at server start.
        let t_min_s = (now_s - FORCE_WINDOW_S).max(0.0);
        Axes {
            t_min_s,
            t_max_s: t_min_s + FORCE_WINDOW_S,
            f_min_n: if lo < 0.0 { lo - pad } else { 0.0 },
            f_max_n: hi + pad,
        }
    }

    fn x(&self, t_s: f64) -> f64 {
        LEFT + (t_s - self.t_min_s) / (self.t_max_s - self.t_min_s) * (WIDTH - LEFT - RIGHT)
    }

    fn y(&self, f_n: f64) -> f64 {
        HEIGHT
            - BOTTOM
            - (f_n - self.f_min_n) / (self.f_max_n - self.f_min_n) * (HEIGHT - TOP - BOTTOM)
    }
}

/// SVG path data of the insertion force's 1-sigma band (closed: the upper
/// edge forward, the lower, never below zero, back), clipped to the
/// window; None when the series states no sigma there.
fn band(series: &ForceSeries, axes: &Axes) -> Option<String> {
    let shown: Vec<(f64, f64, f64)> = series
        .samples
        .iter()
        .filter(|s| s.t_s >= axes.t_min_s)
        .filter_map(|s| s.sigma_n.map(|sigma| (s.t_s, s.insertion_force_n, sigma)))
        .collect();
    if shown.len() < 2 {
        return None;
    }
    let mut d = String::new();
    for (k, (t, f, sigma)) in shown.iter().enumerate() {
        let command = if k == 0 { 'M' } else { 'L' };
        d.push_str(&format!(
            "{command}{:.1},{:.1} ",
            axes.x(*t),
            axes.y(f + sigma)
        ));
    }
    for (t, f, sigma) in shown.iter().rev() {
        d.push_str(&format!(
            "L{:.1},{:.1} ",
            axes.x(*t),
            axes.y((f - sigma).max(0.0))
        ));
    }
    d.push('Z');
    Some(d)
}

/// The series' insertion force averaged over its last [`MA_SAMPLES`]
/// samples (fewer at the start), as a series of its own.
fn moving_average(series: &ForceSeries) -> ForceSeries {
    let forces: Vec<f64> = series.samples.iter().map(|s| s.insertion_force_n).collect();
    let samples = series
        .samples
        .iter()
        .enumerate()
        .map(|(k, s)| {
            let from = (k + 1).saturating_sub(MA_SAMPLES);
            let window = &forces[from..=k];
            protocol::ForceSample {
                insertion_force_n: window.iter().sum::<f64>() / window.len() as f64,
                sigma_n: None,
                ..*s
            }
        })
        .collect();
    ForceSeries {
        samples,
        ..series.clone()
    }
}

/// SVG path data through the samples' `value`, clipped to the window.
fn path(series: &ForceSeries, axes: &Axes, value: fn(&protocol::ForceSample) -> f64) -> String {
    let mut d = String::new();
    for sample in series.samples.iter().filter(|s| s.t_s >= axes.t_min_s) {
        let command = if d.is_empty() { 'M' } else { 'L' };
        d.push_str(&format!(
            "{command}{:.1},{:.1} ",
            axes.x(sample.t_s),
            axes.y(value(sample))
        ));
    }
    d
}

/// The legend's name of a series: "reference", or "estimate (method)"
/// (the full label is the entry's tooltip).
fn short_label(series: &ForceSeries) -> String {
    match series.source {
        ForceSource::Reference => "reference".into(),
        ForceSource::Estimate => format!("estimate ({})", series.id),
        ForceSource::Comparison => format!("compare ({})", method_of(series)),
    }
}

/// A series' colour: the reference's, or its estimator's (one colour per
/// method, so a comparison or a switch of method reads at a glance).
fn color(series: &ForceSeries) -> &'static str {
    match (series.source, method_of(series)) {
        (ForceSource::Reference, _) => "#7fd1ff",
        (_, "icord") => "#d2a8ff",
        (_, "ifem") => "#7ee787",
        (_, _) => "#ffb454",
    }
}

/// The method an estimate or comparison series comes from (`icord`, or
/// `compare:icord`).
fn method_of(series: &ForceSeries) -> &str {
    series.id.strip_prefix("compare:").unwrap_or(&series.id)
}

#[component]
pub fn ForcePlot(
    snapshot: RwSignal<Option<Snapshot>>,
    alarm_limit_n: RwSignal<f64>,
) -> impl IntoView {
    let data = move || {
        snapshot.with(|s| {
            s.as_ref()
                .map(|s| {
                    let limit = s.robot.as_ref().and_then(|r| r.force_limit_n);
                    (s.forces.clone(), s.server_time_s, limit)
                })
                .unwrap_or_else(|| (vec![], FORCE_WINDOW_S, None))
        })
    };
    let sample_count = move || {
        data()
            .0
            .iter()
            .map(|s| s.samples.len())
            .sum::<usize>()
            .to_string()
    };
    view! {
        <svg id="force-plot" class="force-plot" viewBox=format!("0 0 {WIDTH} {HEIGHT}")
             preserveAspectRatio="none" data-samples=sample_count>
            {move || {
                let (series, now_s, limit_n) = data();
                let alarm_n = alarm_limit_n.get();
                let axes = Axes::fit(&series, now_s, limit_n.unwrap_or(0.0).max(alarm_n));
                let f_step = tick_step(axes.f_max_n - axes.f_min_n, 4.0);
                let mut force_ticks = Vec::new();
                let mut f = (axes.f_min_n / f_step).ceil() * f_step;
                while f <= axes.f_max_n + 1e-12 {
                    force_ticks.push(f);
                    f += f_step;
                }
                let time_ticks: Vec<f64> = {
                    let first = (axes.t_min_s / 2.0).ceil() * 2.0;
                    (0..=5).map(|k| first + 2.0 * k as f64).filter(|t| *t <= axes.t_max_s).collect()
                };
                let grid_f = force_ticks.into_iter().map(|f| {
                    let y = axes.y(f);
                    view! {
                        <line class="grid" x1=LEFT x2=WIDTH - RIGHT y1=y y2=y/>
                        <text class="tick" x=LEFT - 6.0 y=y + 4.0 text-anchor="end">{format!("{:.2}", if f.abs() < 1e-9 { 0.0 } else { f })}</text>
                    }
                }).collect_view();
                let grid_t = time_ticks.into_iter().map(|t| {
                    let x = axes.x(t);
                    view! {
                        <line class="grid" x1=x x2=x y1=TOP y2=HEIGHT - BOTTOM/>
                        <text class="tick" x=x y=HEIGHT - BOTTOM + 16.0 text-anchor="middle">{format!("{t:.0}")}</text>
                    }
                }).collect_view();
                let bands = series.iter().filter_map(|s| {
                    let d = band(s, &axes)?;
                    Some(view! {
                        <path class="band" data-series=s.id.clone() d=d fill=color(s) fill-opacity="0.16" stroke="none"/>
                    })
                }).collect_view();
                let averages = series.iter().filter(|s| s.source == ForceSource::Estimate).map(|s| {
                    let average = moving_average(s);
                    view! {
                        <path class="curve ma10" data-series=s.id.clone() d=path(&average, &axes, |x| x.insertion_force_n)
                              stroke=color(s) fill="none" stroke-width="1.4" stroke-dasharray="1 3" stroke-linecap="round"/>
                    }
                }).collect_view();
                // A comparison: its |base force| only, thinner (nothing acts
                // on it).
                let compared = series.iter().filter(|s| s.source == ForceSource::Comparison).map(|s| {
                    view! {
                        <path class="curve comparison" data-series=s.id.clone() d=path(s, &axes, |x| x.insertion_force_n)
                              stroke=color(s) fill="none" stroke-width="1.3" opacity="0.75"/>
                    }
                }).collect_view();
                let curves = series.iter().filter(|s| s.source != ForceSource::Comparison).map(|s| {
                    let stroke = color(s);
                    view! {
                        <path class="curve insertion" data-series=s.id.clone() d=path(s, &axes, |x| x.insertion_force_n)
                              stroke=stroke fill="none" stroke-width="2"/>
                        <path class="curve axial" data-series=s.id.clone() d=path(s, &axes, |x| x.axial_force_n)
                              stroke=stroke fill="none" stroke-width="1.2" stroke-dasharray="5 4" opacity="0.8"/>
                    }
                }).collect_view();
                // One short entry per series (label and newest value), then
                // the key of the line styles: it fits the panel at any width.
                let legend = series.iter().enumerate().map(|(k, s)| {
                    let y = TOP + 14.0 + 16.0 * k as f64;
                    let last = s.samples.last().map(|x| newtons(x.insertion_force_n)).unwrap_or_default();
                    view! {
                        <text class="legend" data-series=s.id.clone() x=LEFT + 10.0 y=y fill=color(s)>
                            <title>{s.label.clone()}</title>
                            {format!("{} {last}", short_label(s))}
                        </text>
                    }
                }).collect_view();
                let key = (!series.is_empty()).then(|| view! {
                    <text class="legend key" x=LEFT + 10.0 y=TOP + 14.0 + 16.0 * series.len() as f64 fill="#8a96a3">
                        "solid |base force| · dashed axial · band 1σ · dotted MA10"
                    </text>
                });
                let threshold = limit_n.map(|limit| {
                    let y = axes.y(limit);
                    view! {
                        <line id="force-limit" class="threshold" x1=LEFT x2=WIDTH - RIGHT y1=y y2=y
                              stroke="#ff5c5c" stroke-width="1.2" stroke-dasharray="2 3"/>
                        <text class="legend threshold-label" x=WIDTH - RIGHT - 6.0 y=y - 4.0 text-anchor="end" fill="#ff5c5c">
                            {format!("interlock limit {}", newtons(limit))}
                        </text>
                    }
                });
                let alarm = {
                    let y = axes.y(alarm_n);
                    view! {
                        <line id="alarm-limit-line" class="threshold" x1=LEFT x2=WIDTH - RIGHT y1=y y2=y
                              stroke="#d29922" stroke-width="1" stroke-dasharray="6 3"/>
                        <text class="legend threshold-label" x=WIDTH / 2.0 y=y - 4.0 text-anchor="middle" fill="#d29922">
                            {format!("alarm {}", newtons(alarm_n))}
                        </text>
                    }
                };
                let empty = series.is_empty().then(|| view! {
                    <text class="legend" x=WIDTH / 2.0 y=HEIGHT / 2.0 text-anchor="middle">"no force source yet"</text>
                });
                view! {
                    {grid_f}
                    {grid_t}
                    <line class="axis" x1=LEFT x2=LEFT y1=TOP y2=HEIGHT - BOTTOM/>
                    <line class="axis" x1=LEFT x2=WIDTH - RIGHT y1=axes.y(0.0) y2=axes.y(0.0)/>
                    <text class="axis-label" x=14.0 y=HEIGHT / 2.0 transform=format!("rotate(-90 14 {})", HEIGHT / 2.0) text-anchor="middle">"force (N)"</text>
                    <text class="axis-label" x=WIDTH - RIGHT y=HEIGHT - 4.0 text-anchor="end">"server time (s)"</text>
                    {threshold}
                    {alarm}
                    {bands}
                    {curves}
                    {compared}
                    {averages}
                    {legend}
                    {key}
                    {empty}
                }
            }}
        </svg>
    }
}
