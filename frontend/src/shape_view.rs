//! 3D view of the catheter centerline on a 2D canvas: perspective
//! projection with an orbit camera (drag to orbit, wheel to zoom,
//! double-click to reset). The fitted centerline is drawn as a tube of the
//! catheter's true outer diameter in the view's scale, shaded by depth, over
//! the sensor's points (dots); without a fit, the points themselves.
//! Around it the vessel model the estimator uses (`GET /api/v1/vessels`)
//! as translucent tubes of their lumen radius; on it each estimated contact
//! force as an arrow (scale in the corner) and the fit's uncertainty as a
//! halo of twice its RMS residual; at the port the rendered insertion force
//! with its 1-sigma.

use leptos::html::Canvas;
use leptos::prelude::*;
use protocol::{Snapshot, VesselModel};
use std::sync::Arc;
use wasm_bindgen::JsCast;
use web_sys::{CanvasRenderingContext2d, HtmlCanvasElement, MouseEvent, WheelEvent};

/// Orbit camera around the centre of the catheter's bounding box.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    /// Rotation about world z, rad.
    pub yaw_rad: f64,
    /// Elevation above the x-y plane, rad.
    pub pitch_rad: f64,
    /// 1 fits the bounding box; larger is closer.
    pub zoom: f64,
}

impl Default for Camera {
    fn default() -> Self {
        Camera {
            yaw_rad: -0.5,
            pitch_rad: 0.45,
            zoom: 1.0,
        }
    }
}

const MIN_ZOOM: f64 = 0.2;
const MAX_ZOOM: f64 = 20.0;
/// Radians of orbit per pixel of drag.
const ORBIT_RAD_PER_PX: f64 = 0.008;

/// Axis-aligned bounds that only grow, so the view does not jump as the
/// catheter advances; reset with the camera.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Bounds {
    min: [f64; 3],
    max: [f64; 3],
}

impl Bounds {
    fn of(points: &[[f64; 3]]) -> Option<Bounds> {
        let first = *points.first()?;
        let mut b = Bounds {
            min: first,
            max: first,
        };
        for p in points {
            for (k, &x) in p.iter().enumerate() {
                b.min[k] = b.min[k].min(x);
                b.max[k] = b.max[k].max(x);
            }
        }
        Some(b)
    }

    fn union(self, other: Bounds) -> Bounds {
        let mut b = self;
        for k in 0..3 {
            b.min[k] = b.min[k].min(other.min[k]);
            b.max[k] = b.max[k].max(other.max[k]);
        }
        b
    }

    fn center(&self) -> [f64; 3] {
        [0, 1, 2].map(|k| 0.5 * (self.min[k] + self.max[k]))
    }

    /// Half-diagonal, mm (at least 10 mm so a point does not fill the view).
    fn radius_mm(&self) -> f64 {
        let d: f64 = (0..3).map(|k| (self.max[k] - self.min[k]).powi(2)).sum();
        (0.5 * d.sqrt()).max(10.0)
    }
}

/// Perspective projection of world points (mm) to canvas pixels.
struct Projection {
    center: [f64; 3],
    /// Rows: camera right, camera up, camera forward (into the screen).
    basis: [[f64; 3]; 3],
    distance_mm: f64,
    focal_px: f64,
    origin_px: (f64, f64),
}

impl Projection {
    fn new(camera: &Camera, bounds: &Bounds, width_px: f64, height_px: f64) -> Projection {
        let (sy, cy) = camera.yaw_rad.sin_cos();
        let (sp, cp) = camera.pitch_rad.sin_cos();
        // Forward points from the camera to the centre; world z is up.
        let forward = [cp * cy, cp * sy, -sp];
        let right = [sy, -cy, 0.0];
        // up = right x forward
        let up = [
            right[1] * forward[2] - right[2] * forward[1],
            right[2] * forward[0] - right[0] * forward[2],
            right[0] * forward[1] - right[1] * forward[0],
        ];
        let radius = bounds.radius_mm();
        let distance_mm = 3.0 * radius / camera.zoom;
        // At zoom 1 the bounding sphere spans 85 % of the shorter side.
        let focal_px = 0.85 * 0.5 * width_px.min(height_px) * 3.0;
        Projection {
            center: bounds.center(),
            basis: [right, up, forward],
            distance_mm,
            focal_px,
            origin_px: (0.5 * width_px, 0.5 * height_px),
        }
    }

    /// Pixel position and depth (mm in front of the camera), or None behind it.
    fn project(&self, p: &[f64; 3]) -> Option<(f64, f64, f64)> {
        let d = [
            p[0] - self.center[0],
            p[1] - self.center[1],
            p[2] - self.center[2],
        ];
        let dot = |a: &[f64; 3]| a[0] * d[0] + a[1] * d[1] + a[2] * d[2];
        let depth = self.distance_mm + dot(&self.basis[2]);
        if depth < 1e-3 * self.distance_mm {
            return None;
        }
        let scale = self.focal_px / depth;
        Some((
            self.origin_px.0 + dot(&self.basis[0]) * scale,
            self.origin_px.1 - dot(&self.basis[1]) * scale,
            depth,
        ))
    }

    /// Pixels per mm at a depth.
    fn px_per_mm(&self, depth_mm: f64) -> f64 {
        self.focal_px / depth_mm
    }
}

#[component]
pub fn ShapeView(snapshot: RwSignal<Option<Snapshot>>) -> impl IntoView {
    let canvas_ref = NodeRef::<Canvas>::new();
    let camera = RwSignal::new(Camera::default());
    let bounds = StoredValue::new(None::<Bounds>);
    let drag_from = StoredValue::new(None::<(i32, i32)>);
    // The vessel model, once, when the estimator has one: it does not
    // change while the server runs.
    let vessels = RwSignal::new(None::<Arc<VesselModel>>);
    leptos::task::spawn_local(async move {
        use crate::connection::fetch_json;
        let settings = fetch_json("GET", protocol::ESTIMATOR_PATH, None).await;
        if settings.is_ok_and(|s| !s["vessel_model"].is_null()) {
            let answer = fetch_json("GET", protocol::VESSELS_PATH, None).await;
            if let Some(model) = answer.ok().and_then(|v| serde_json::from_value(v).ok()) {
                vessels.set(Some(Arc::new(model)));
            }
        }
    });

    Effect::new(move |_| {
        let cam = camera.get();
        let model = vessels.get();
        let Some(canvas) = canvas_ref.get() else {
            return;
        };
        snapshot.with(|s| draw(&canvas, s.as_ref(), model.as_deref(), &cam, bounds));
    });

    let on_down = move |ev: MouseEvent| drag_from.set_value(Some((ev.client_x(), ev.client_y())));
    let on_up = move |_: MouseEvent| drag_from.set_value(None);
    let on_move = move |ev: MouseEvent| {
        let Some((x0, y0)) = drag_from.get_value() else {
            return;
        };
        let (x, y) = (ev.client_x(), ev.client_y());
        drag_from.set_value(Some((x, y)));
        camera.update(|c| {
            c.yaw_rad -= f64::from(x - x0) * ORBIT_RAD_PER_PX;
            c.pitch_rad = (c.pitch_rad + f64::from(y - y0) * ORBIT_RAD_PER_PX).clamp(-1.5, 1.5);
        });
    };
    let on_wheel = move |ev: WheelEvent| {
        ev.prevent_default();
        let factor = (-ev.delta_y() * 0.0015).exp();
        camera.update(|c| c.zoom = (c.zoom * factor).clamp(MIN_ZOOM, MAX_ZOOM));
    };
    let on_reset = move |_: MouseEvent| {
        bounds.set_value(None);
        camera.set(Camera::default());
    };

    view! {
        <div class="shape-wrap">
            <canvas id="shape-view" class="shape-view" node_ref=canvas_ref
                on:mousedown=on_down on:mouseup=on_up on:mouseleave=on_up on:mousemove=on_move
                on:wheel=on_wheel on:dblclick=on_reset></canvas>
            <div class="hint">"drag: orbit · wheel: zoom · double-click: reset"</div>
        </div>
    }
}

fn context(canvas: &HtmlCanvasElement) -> Option<CanvasRenderingContext2d> {
    canvas
        .get_context("2d")
        .ok()??
        .dyn_into::<CanvasRenderingContext2d>()
        .ok()
}

/// Renders one snapshot; records the drawn sequence number in `data-seq`,
/// the camera (yaw rad, pitch rad, zoom) in `data-camera`, and what was
/// drawn: vessel tubes in `data-vessels`, contact arrows in `data-contacts`.
fn draw(
    canvas: &HtmlCanvasElement,
    snapshot: Option<&Snapshot>,
    vessels: Option<&VesselModel>,
    camera: &Camera,
    bounds: StoredValue<Option<Bounds>>,
) {
    // Match the backing store to the displayed size (and the pixel ratio).
    let ratio = web_sys::window()
        .map_or(1.0, |w| w.device_pixel_ratio())
        .max(1.0);
    let (css_w, css_h) = (
        canvas.client_width().max(1) as f64,
        canvas.client_height().max(1) as f64,
    );
    let (w, h) = (
        (css_w * ratio).round() as u32,
        (css_h * ratio).round() as u32,
    );
    if canvas.width() != w || canvas.height() != h {
        canvas.set_width(w);
        canvas.set_height(h);
    }
    let Some(ctx) = context(canvas) else { return };
    let _ = ctx.set_transform(ratio, 0.0, 0.0, ratio, 0.0, 0.0);
    ctx.set_fill_style_str("#0b0f14");
    ctx.fill_rect(0.0, 0.0, css_w, css_h);

    let Some(snapshot) = snapshot else {
        label(&ctx, "waiting for the first frame…", 12.0, 22.0, "#8a96a3");
        return;
    };
    let _ = canvas.set_attribute("data-seq", &snapshot.seq.to_string());
    let _ = canvas.set_attribute(
        "data-camera",
        &format!(
            "{:.4} {:.4} {:.4}",
            camera.yaw_rad, camera.pitch_rad, camera.zoom
        ),
    );
    let Some(shape) = snapshot.shape.as_ref() else {
        label(
            &ctx,
            "no shape source has delivered a frame yet",
            12.0,
            22.0,
            "#8a96a3",
        );
        return;
    };
    let points = &shape.centerline_mm;
    let Some(frame_bounds) = Bounds::of(points) else {
        return;
    };
    let view_bounds = bounds
        .get_value()
        .map_or(frame_bounds, |b| b.union(frame_bounds));
    bounds.set_value(Some(view_bounds));
    let projection = Projection::new(camera, &view_bounds, css_w, css_h);

    draw_grid(&ctx, &projection, &view_bounds);
    draw_axes(&ctx, &projection, &points[0], view_bounds.radius_mm());
    let tubes = vessels.map_or(0, |v| draw_vessels(&ctx, &projection, v));
    let _ = canvas.set_attribute("data-vessels", &tubes.to_string());
    match shape.fit.as_ref() {
        Some(fit) => {
            draw_points(&ctx, &projection, points);
            draw_halo(
                &ctx,
                &projection,
                &fit.centerline_mm,
                snapshot.catheter.outer_diameter_mm + 4.0 * fit.residual_rms_mm,
            );
            draw_catheter(
                &ctx,
                &projection,
                &fit.centerline_mm,
                snapshot.catheter.outer_diameter_mm,
            );
        }
        None => draw_catheter(
            &ctx,
            &projection,
            points,
            snapshot.catheter.outer_diameter_mm,
        ),
    }

    let arrows = draw_contacts(&ctx, &projection, snapshot, view_bounds.radius_mm(), css_h);
    let _ = canvas.set_attribute("data-contacts", &arrows.to_string());
    if let Some(status) = &snapshot.estimate_status {
        if let Some(port) = projection.project(&points[0]) {
            label(
                &ctx,
                &format!(
                    "F = {:.2} ± {:.2} N (1σ, {})",
                    status.insertion_force_n, status.uncertainty_n, status.state
                ),
                port.0 + 8.0,
                port.1 + 32.0,
                "#7fd1ae",
            );
        }
    }
    let length = shape
        .inserted_length_mm
        .map_or(String::new(), |l| format!(" · inserted {l:.1} mm"));
    let fit = match (&shape.fit, &shape.fit_error) {
        (Some(fit), _) => format!(" · fit {}", fit_label(fit)),
        (None, Some(error)) => format!(" · fit failed: {error}"),
        (None, None) => String::new(),
    };
    label(
        &ctx,
        &format!(
            "frame t = {:.3} s · {} points{length}{fit}",
            shape.frame_time_s,
            points.len()
        ),
        12.0,
        22.0,
        "#c9d3dd",
    );
    draw_scale_bar(&ctx, &projection, css_w, css_h);
}

/// "Bezier n=3" or "composite".
pub fn fit_label(fit: &protocol::FittedShape) -> String {
    match fit.degree {
        Some(n) => format!("Bezier n={n}"),
        None => fit.model.clone(),
    }
}

fn label(ctx: &CanvasRenderingContext2d, text: &str, x: f64, y: f64, color: &str) {
    ctx.set_font("13px system-ui, sans-serif");
    ctx.set_fill_style_str(color);
    let _ = ctx.fill_text(text, x, y);
}

fn segment(ctx: &CanvasRenderingContext2d, projection: &Projection, a: &[f64; 3], b: &[f64; 3]) {
    if let (Some(pa), Some(pb)) = (projection.project(a), projection.project(b)) {
        ctx.begin_path();
        ctx.move_to(pa.0, pa.1);
        ctx.line_to(pb.0, pb.1);
        ctx.stroke();
    }
}

/// A 10 mm (or coarser) grid in the horizontal plane under the catheter.
fn draw_grid(ctx: &CanvasRenderingContext2d, projection: &Projection, bounds: &Bounds) {
    let step = crate::format::tick_step(2.0 * bounds.radius_mm(), 8.0);
    let z = bounds.min[2] - 0.1 * bounds.radius_mm();
    let lo = [0, 1].map(|k| ((bounds.min[k] - step) / step).floor() * step);
    let hi = [0, 1].map(|k| ((bounds.max[k] + step) / step).ceil() * step);
    ctx.set_stroke_style_str("#1c2733");
    ctx.set_line_width(1.0);
    let mut x = lo[0];
    while x <= hi[0] + 1e-9 {
        segment(ctx, projection, &[x, lo[1], z], &[x, hi[1], z]);
        x += step;
    }
    let mut y = lo[1];
    while y <= hi[1] + 1e-9 {
        segment(ctx, projection, &[lo[0], y, z], &[hi[0], y, z]);
        y += step;
    }
}

/// World axes at the port: x red, y green, z blue.
fn draw_axes(
    ctx: &CanvasRenderingContext2d,
    projection: &Projection,
    port: &[f64; 3],
    radius_mm: f64,
) {
    let length = crate::format::tick_step(radius_mm, 3.0);
    let axes = [
        ("x", [1.0, 0.0, 0.0], "#e5484d"),
        ("y", [0.0, 1.0, 0.0], "#46a758"),
        ("z", [0.0, 0.0, 1.0], "#3e8ef7"),
    ];
    ctx.set_line_width(1.5);
    for (name, dir, color) in axes {
        let end = [
            port[0] + dir[0] * length,
            port[1] + dir[1] * length,
            port[2] + dir[2] * length,
        ];
        ctx.set_stroke_style_str(color);
        segment(ctx, projection, port, &end);
        if let Some(p) = projection.project(&end) {
            label(ctx, name, p.0 + 4.0, p.1 - 4.0, color);
        }
    }
}

/// The sensor's points as small dots (the fitted tube is drawn over them).
fn draw_points(ctx: &CanvasRenderingContext2d, projection: &Projection, points: &[[f64; 3]]) {
    ctx.set_fill_style_str("#5d7a99");
    for p in points.iter().filter_map(|p| projection.project(p)) {
        ctx.fill_rect(p.0 - 1.0, p.1 - 1.0, 2.0, 2.0);
    }
}

/// The centerline as a tube of the catheter's outer diameter, nearer parts
/// brighter; port and tip marked.
fn draw_catheter(
    ctx: &CanvasRenderingContext2d,
    projection: &Projection,
    points: &[[f64; 3]],
    diameter_mm: f64,
) {
    let projected: Vec<Option<(f64, f64, f64)>> =
        points.iter().map(|p| projection.project(p)).collect();
    let depths: Vec<f64> = projected.iter().flatten().map(|p| p.2).collect();
    let (near, far) = depths
        .iter()
        .fold((f64::MAX, f64::MIN), |(lo, hi), &d| (lo.min(d), hi.max(d)));
    ctx.set_line_cap("round");
    for pair in projected.windows(2) {
        let (Some(a), Some(b)) = (pair[0], pair[1]) else {
            continue;
        };
        let depth = 0.5 * (a.2 + b.2);
        let nearness = if far > near {
            (far - depth) / (far - near)
        } else {
            1.0
        };
        let lightness = 45.0 + 30.0 * nearness;
        ctx.set_stroke_style_str(&format!("hsl(38, 95%, {lightness:.0}%)"));
        stroke_segment(
            ctx,
            a,
            b,
            (diameter_mm * projection.px_per_mm(depth)).max(2.0),
        );
    }
    if let Some(Some(port)) = projected.first() {
        ctx.set_fill_style_str("#c9d3dd");
        ctx.fill_rect(port.0 - 5.0, port.1 - 5.0, 10.0, 10.0);
        label(ctx, "port", port.0 + 8.0, port.1 + 16.0, "#c9d3dd");
    }
    if let Some(Some(tip)) = projected.last() {
        ctx.set_fill_style_str("#ff6b6b");
        ctx.begin_path();
        let _ = ctx.arc(tip.0, tip.1, 5.0, 0.0, std::f64::consts::TAU);
        ctx.fill();
        label(ctx, "tip", tip.0 + 8.0, tip.1 - 8.0, "#ff6b6b");
    }
}

/// The vessel model's tubes, translucent, at their lumen radius in the
/// view's scale; returns how many were drawn.
fn draw_vessels(
    ctx: &CanvasRenderingContext2d,
    projection: &Projection,
    model: &VesselModel,
) -> usize {
    ctx.set_line_cap("round");
    ctx.set_line_join("round");
    ctx.set_stroke_style_str("rgba(120, 160, 210, 0.16)");
    let mut drawn = 0;
    for tube in &model.vessels {
        let mut any = false;
        for pair in tube.points_mm.windows(2) {
            let (a, b) = (&pair[0], &pair[1]);
            let (Some(pa), Some(pb)) = (
                projection.project(&[a[0], a[1], a[2]]),
                projection.project(&[b[0], b[1], b[2]]),
            ) else {
                continue;
            };
            let depth = 0.5 * (pa.2 + pb.2);
            let radius_mm = 0.5 * (a[3] + b[3]);
            stroke_segment(
                ctx,
                pa,
                pb,
                (2.0 * radius_mm * projection.px_per_mm(depth)).max(1.0),
            );
            any = true;
        }
        drawn += usize::from(any);
    }
    drawn
}

/// The fit's uncertainty: a faint band `width_mm` wide along the centerline.
fn draw_halo(
    ctx: &CanvasRenderingContext2d,
    projection: &Projection,
    points: &[[f64; 3]],
    width_mm: f64,
) {
    ctx.set_line_cap("round");
    ctx.set_stroke_style_str("rgba(255, 200, 90, 0.22)");
    for pair in points.windows(2) {
        let (Some(a), Some(b)) = (projection.project(&pair[0]), projection.project(&pair[1]))
        else {
            continue;
        };
        let width_px = (width_mm * projection.px_per_mm(0.5 * (a.2 + b.2))).max(4.0);
        stroke_segment(ctx, a, b, width_px);
    }
}

/// One projected segment (pixels, depth ignored) stroked `width_px` wide in
/// the current stroke style.
fn stroke_segment(
    ctx: &CanvasRenderingContext2d,
    a: (f64, f64, f64),
    b: (f64, f64, f64),
    width_px: f64,
) {
    ctx.set_line_width(width_px);
    ctx.begin_path();
    ctx.move_to(a.0, a.1);
    ctx.line_to(b.0, b.1);
    ctx.stroke();
}

/// Each estimated contact's force on the catheter as an arrow ending at
/// the contact, a quarter of the view's radius per newton (the scale is
/// drawn bottom left); returns how many were drawn.
fn draw_contacts(
    ctx: &CanvasRenderingContext2d,
    projection: &Projection,
    snapshot: &Snapshot,
    radius_mm: f64,
    height: f64,
) -> usize {
    let mm_per_n = crate::format::tick_step(0.25 * radius_mm, 1.0);
    let mut drawn = 0;
    ctx.set_line_width(2.0);
    for contact in &snapshot.contacts {
        let [x, y, z] = contact.position_mm;
        let [fx, fy, fz] = contact.force_n;
        let tail = [x - fx * mm_per_n, y - fy * mm_per_n, z - fz * mm_per_n];
        let (Some(head), Some(from)) = (
            projection.project(&contact.position_mm),
            projection.project(&tail),
        ) else {
            continue;
        };
        ctx.set_stroke_style_str("#4cc9f0");
        ctx.set_fill_style_str("#4cc9f0");
        arrow(ctx, (from.0, from.1), (head.0, head.1));
        drawn += 1;
    }
    if drawn > 0 {
        let px = mm_per_n * projection.px_per_mm(projection.distance_mm);
        let (x0, y0) = (24.0, height - 20.0);
        ctx.set_stroke_style_str("#4cc9f0");
        ctx.set_fill_style_str("#4cc9f0");
        arrow(ctx, (x0, y0), (x0 + px, y0));
        label(ctx, "contact force: 1 N", x0, y0 - 8.0, "#4cc9f0");
    }
    drawn
}

/// A line from `from` to `to` with a head at `to`, pixels.
fn arrow(ctx: &CanvasRenderingContext2d, from: (f64, f64), to: (f64, f64)) {
    let (dx, dy) = (to.0 - from.0, to.1 - from.1);
    let length = dx.hypot(dy);
    ctx.begin_path();
    ctx.move_to(from.0, from.1);
    ctx.line_to(to.0, to.1);
    ctx.stroke();
    if length < 1.0 {
        return;
    }
    let (ux, uy) = (dx / length, dy / length);
    let head = 8.0_f64.min(0.5 * length);
    ctx.begin_path();
    ctx.move_to(to.0, to.1);
    ctx.line_to(
        to.0 - head * ux - 0.5 * head * uy,
        to.1 - head * uy + 0.5 * head * ux,
    );
    ctx.line_to(
        to.0 - head * ux + 0.5 * head * uy,
        to.1 - head * uy - 0.5 * head * ux,
    );
    ctx.close_path();
    ctx.fill();
}

/// A scale bar valid at the depth of the view centre.
fn draw_scale_bar(
    ctx: &CanvasRenderingContext2d,
    projection: &Projection,
    width: f64,
    height: f64,
) {
    let px_per_mm = projection.px_per_mm(projection.distance_mm);
    let bar_mm = crate::format::tick_step(0.2 * width / px_per_mm, 1.0);
    let bar_px = bar_mm * px_per_mm;
    let (x0, y0) = (width - 24.0 - bar_px, height - 20.0);
    ctx.set_stroke_style_str("#c9d3dd");
    ctx.set_line_width(2.0);
    ctx.begin_path();
    ctx.move_to(x0, y0);
    ctx.line_to(x0 + bar_px, y0);
    ctx.stroke();
    label(ctx, &format!("{bar_mm} mm"), x0, y0 - 6.0, "#c9d3dd");
}
