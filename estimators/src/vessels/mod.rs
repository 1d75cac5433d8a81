//! A vessel tree: a network of tubes (centerlines with radii) whose lumen is
//! the union of the tubes, loaded from JSON. The rig's phantom is one; a
//! cath lab's vessel model (segmented from the pre-operative CT angiogram
//! and registered to the imaging, `vessels.json`) is another.
//!
//! A file is `{"name", "description", "frame", "sources": [..],
//! "port": {"position": [mm; 3], "direction": [3]}, "vessels": [{"name",
//! "points": [[x, y, z, radius] (mm), ...]}], "targets": {id: {"vessel",
//! "depth_mm", "label"}}}`. Centerlines pass through their points
//! (centripetal Catmull-Rom) and are resampled into short tapered capsules;
//! a branch starts on its parent's centerline so the lumens join.

use grid::CapsuleGrid;
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Capsules are at most this long, mm.
const SEGMENT_MM: f64 = 2.0;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum VesselError {
    #[error("{file}:{line}: vessel tree JSON is malformed: {message}")]
    Json {
        file: String,
        line: usize,
        message: String,
    },
    #[error("{file}: field `{field}`: {problem}")]
    Field {
        file: String,
        field: String,
        problem: String,
    },
    #[error("unknown vessel tree `{name}` (built-in: {built_in}; or a JSON file)")]
    Unknown { name: String, built_in: String },
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PortSpec {
    pub position: [f64; 3],
    pub direction: [f64; 3],
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VesselSpec {
    pub name: String,
    /// `[x, y, z, radius]`, mm.
    pub points: Vec<[f64; 4]>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TargetSpec {
    pub vessel: String,
    /// How far past the vessel's first centerline point the tip must be, mm.
    pub depth_mm: f64,
    pub label: String,
    /// Vessels from the port to the target, in order.
    pub path: Vec<String>,
}

/// The file as written.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VesselTreeSpec {
    pub name: String,
    #[serde(default)]
    pub description: String,
    #[serde(default)]
    pub frame: String,
    #[serde(default)]
    pub sources: Vec<String>,
    pub port: PortSpec,
    pub vessels: Vec<VesselSpec>,
    #[serde(default)]
    pub targets: BTreeMap<String, TargetSpec>,
    /// For a registered vessel model (`vessels.json`): the registration's
    /// declared 1-sigma, RMS.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub registration: Option<RegistrationSpec>,
}

/// The declared uncertainty of a vessel model's registration to the
/// imaging.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RegistrationSpec {
    /// RMS of the translation's magnitude, mm.
    pub translation_rms_mm: f64,
    /// RMS of the rotation angle about the port, deg.
    pub rotation_rms_deg: f64,
}

/// A tapered capsule: centerline from `a` to `b`, radius from `ra` to `rb`.
#[derive(Debug, Clone, Copy)]
pub struct Capsule {
    pub a: Vector3<f64>,
    pub b: Vector3<f64>,
    pub ra_mm: f64,
    pub rb_mm: f64,
    pub vessel: usize,
}

impl Capsule {
    /// Closest centerline point's parameter in [0, 1].
    fn parameter(&self, x: &Vector3<f64>) -> f64 {
        let ab = self.b - self.a;
        ((x - self.a).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0)
    }
}

/// How far a point is from leaving the lumen.
#[derive(Debug, Clone, Copy)]
pub struct WallQuery {
    /// Distance from the centerline minus the allowed radius, mm: negative
    /// inside, positive = penetration of the wall.
    pub gap_mm: f64,
    /// Gradient of `gap_mm` with respect to the point: the outward wall
    /// normal (from the centerline towards the point), tilted where the
    /// tube tapers; not exactly unit.
    pub normal: Vector3<f64>,
    /// Hessian of `gap_mm` (the curvature of the distance to the
    /// centerline segment), 1/mm.
    pub hessian: Matrix3<f64>,
    pub vessel: usize,
}

/// A tube network ready for contact queries.
#[derive(Debug, Clone)]
pub struct VesselTree {
    pub spec: VesselTreeSpec,
    pub capsules: Vec<Capsule>,
    /// Which capsules are near a point (None: every capsule is scanned).
    grid: Option<CapsuleGrid>,
    /// Resampled centerline of each vessel, mm, with its arc length.
    pub centerlines: Vec<Vec<Vector3<f64>>>,
    pub port_mm: Vector3<f64>,
    /// Unit direction into the phantom at the port.
    pub port_direction: Vector3<f64>,
}

impl VesselTree {
    pub fn from_json(file: &str, text: &str) -> Result<VesselTree, VesselError> {
        let spec: VesselTreeSpec = serde_json::from_str(text).map_err(|e| VesselError::Json {
            file: file.into(),
            line: e.line(),
            message: e.to_string(),
        })?;
        VesselTree::from_spec(file, spec)
    }

    pub fn from_spec(file: &str, spec: VesselTreeSpec) -> Result<VesselTree, VesselError> {
        let field = |field: String, problem: String| VesselError::Field {
            file: file.into(),
            field,
            problem,
        };
        let port = Vector3::from(spec.port.position);
        let dir = Vector3::from(spec.port.direction);
        if !port.iter().chain(dir.iter()).all(|v| v.is_finite()) || dir.norm() < 1e-9 {
            return Err(field(
                "port".into(),
                "position and a non-zero direction must be finite".into(),
            ));
        }
        if spec.vessels.is_empty() {
            return Err(field(
                "vessels".into(),
                "at least one vessel is needed".into(),
            ));
        }
        let mut capsules = Vec::new();
        let mut centerlines = Vec::new();
        for (v, vessel) in spec.vessels.iter().enumerate() {
            let name = format!("vessels[{v}] ({})", vessel.name);
            if vessel.points.len() < 2 {
                return Err(field(
                    format!("{name}.points"),
                    "a vessel needs at least 2 points".into(),
                ));
            }
            for (k, p) in vessel.points.iter().enumerate() {
                if !p.iter().all(|x| x.is_finite()) || p[3] <= 0.0 {
                    return Err(field(
                        format!("{name}.points[{k}]"),
                        format!("expected finite [x, y, z, radius > 0] mm, got {p:?}"),
                    ));
                }
            }
            let samples = resample(&vessel.points);
            for w in samples.windows(2) {
                capsules.push(Capsule {
                    a: w[0].0,
                    b: w[1].0,
                    ra_mm: w[0].1,
                    rb_mm: w[1].1,
                    vessel: v,
                });
            }
            centerlines.push(samples.iter().map(|s| s.0).collect());
        }
        for (id, target) in &spec.targets {
            for (k, name) in std::iter::once(&target.vessel)
                .chain(&target.path)
                .enumerate()
            {
                if !spec.vessels.iter().any(|v| &v.name == name) {
                    let at = if k == 0 {
                        "vessel".to_string()
                    } else {
                        format!("path[{}]", k - 1)
                    };
                    return Err(field(
                        format!("targets.{id}.{at}"),
                        format!("no vessel named `{name}`"),
                    ));
                }
            }
            if target.path.last() != Some(&target.vessel) {
                return Err(field(
                    format!("targets.{id}.path"),
                    "must end at the target's vessel".into(),
                ));
            }
        }
        let phantom = VesselTree {
            grid: CapsuleGrid::new(&capsules),
            capsules,
            centerlines,
            port_mm: port,
            port_direction: dir.normalize(),
            spec,
        };
        if phantom.query(&port, 0.0).gap_mm > 0.0 {
            return Err(field(
                "port.position".into(),
                "the port is outside every vessel".into(),
            ));
        }
        Ok(phantom)
    }

    pub fn vessel_index(&self, name: &str) -> Option<usize> {
        self.spec.vessels.iter().position(|v| v.name == name)
    }

    /// The lumen's clearance at `x` for a catheter of radius `r_mm`, over every
    /// capsule (the lumen is their union: the smallest gap wins).
    /// Exact within [`grid::MARGIN_MM`] outside the lumen (further out, at
    /// least that, or infinite far from every vessel).
    pub fn query(&self, x: &Vector3<f64>, r_mm: f64) -> WallQuery {
        match &self.grid {
            Some(grid) => self.query_among(x, r_mm, grid.near(x).iter().map(|&k| k as usize)),
            None => self.query_among(x, r_mm, 0..self.capsules.len()),
        }
    }

    /// [`VesselTree::query`] over a subset of capsules (a contact candidate list).
    pub fn query_among(
        &self,
        x: &Vector3<f64>,
        r_mm: f64,
        capsules: impl IntoIterator<Item = usize>,
    ) -> WallQuery {
        // The nearest wall of each vessel (a hard minimum along one tube is
        // smooth enough: its capsules share their ends)...
        let mut per_vessel: Vec<WallQuery> = Vec::with_capacity(4);
        for k in capsules {
            let c = &self.capsules[k];
            let t = c.parameter(x);
            let centre = c.a + (c.b - c.a) * t;
            let radius = c.ra_mm + (c.rb_mm - c.ra_mm) * t - r_mm;
            let offset = x - centre;
            let distance = offset.norm();
            let gap = distance - radius;
            let slot = per_vessel.iter().position(|q| q.vessel == c.vessel);
            if slot.is_some_and(|i| per_vessel[i].gap_mm <= gap) {
                continue;
            }
            let unit = if distance > 1e-12 {
                offset / distance
            } else {
                Vector3::zeros()
            };
            let mut normal = unit;
            let mut hessian = Matrix3::identity() - unit * unit.transpose();
            if t > 0.0 && t < 1.0 {
                // The radius tapers with the projection parameter.
                let ab = c.b - c.a;
                normal -= ab * ((c.rb_mm - c.ra_mm) / ab.norm_squared());
                let axis = ab / ab.norm();
                hessian -= axis * axis.transpose();
            }
            let query = WallQuery {
                gap_mm: gap,
                normal,
                hessian: hessian / distance.max(1e-9),
                vessel: c.vessel,
            };
            match slot {
                Some(i) => per_vessel[i] = query,
                None => per_vessel.push(query),
            }
        }
        // ... and the lumen is their union: the nearest wall wins. (A smooth
        // minimum across vessels, rounding ostia and carinas by 0.5 mm, made
        // more Newton solves stall, not fewer.)
        per_vessel
            .into_iter()
            .min_by(|a, b| a.gap_mm.total_cmp(&b.gap_mm))
            .unwrap_or(WallQuery {
                gap_mm: f64::INFINITY,
                normal: Vector3::zeros(),
                hessian: Matrix3::zeros(),
                vessel: 0,
            })
    }

    /// One tube through `points` ([x, y, z, radius] mm) with the port at the
    /// origin looking up z (a straight test lumen).
    pub fn tube(points: Vec<[f64; 4]>) -> VesselTree {
        let spec = VesselTreeSpec {
            name: "tube".into(),
            description: String::new(),
            frame: String::new(),
            sources: vec![],
            port: PortSpec {
                position: [0.0, 0.0, 0.0],
                direction: [0.0, 0.0, 1.0],
            },
            vessels: vec![VesselSpec {
                name: "tube".into(),
                points,
            }],
            targets: BTreeMap::new(),
            registration: None,
        };
        VesselTree::from_spec("tube", spec).expect("a valid test tube")
    }

    /// Capsules whose wall is within `margin_mm` of `x` (contact candidates).
    pub fn candidates(&self, x: &Vector3<f64>, margin_mm: f64, out: &mut Vec<usize>) {
        out.clear();
        for (k, c) in self.capsules.iter().enumerate() {
            let t = c.parameter(x);
            let centre = c.a + (c.b - c.a) * t;
            let radius = c.ra_mm.max(c.rb_mm);
            if (x - centre).norm() - radius < margin_mm {
                out.push(k);
            }
        }
    }

    /// The centerline from the port to a target: each vessel of the path up
    /// to where the next one branches off, mm.
    pub fn path_polyline(&self, target: &TargetSpec) -> Vec<Vector3<f64>> {
        let mut out: Vec<Vector3<f64>> = vec![self.port_mm];
        let indices: Vec<usize> = target
            .path
            .iter()
            .filter_map(|name| self.vessel_index(name))
            .collect();
        for (k, &v) in indices.iter().enumerate() {
            let line = &self.centerlines[v];
            let start = out.last().map(|p| nearest_index(line, p)).unwrap_or(0);
            let end = match indices.get(k + 1) {
                Some(&next) => nearest_index(line, &self.centerlines[next][0]),
                None => line.len() - 1,
            };
            if end > start {
                out.extend_from_slice(&line[start + 1..=end]);
            }
        }
        out
    }

    /// Axis-aligned bounds of every capsule, mm (min, max).
    pub fn bounds_mm(&self) -> (Vector3<f64>, Vector3<f64>) {
        let mut lo = Vector3::repeat(f64::INFINITY);
        let mut hi = Vector3::repeat(f64::NEG_INFINITY);
        for c in &self.capsules {
            for (p, r) in [(c.a, c.ra_mm), (c.b, c.rb_mm)] {
                lo = lo.inf(&(p - Vector3::repeat(r)));
                hi = hi.sup(&(p + Vector3::repeat(r)));
            }
        }
        (lo, hi)
    }

    /// How far the point is along `vessel`'s centerline (mm from its first
    /// point) if it is inside that vessel, else None.
    pub fn depth_in_vessel(&self, vessel: usize, x: &Vector3<f64>) -> Option<f64> {
        let line = &self.centerlines[vessel];
        let mut along = 0.0;
        let mut best: Option<(f64, f64)> = None; // (distance, depth)
        for w in line.windows(2) {
            let ab = w[1] - w[0];
            let len = ab.norm();
            let t = ((x - w[0]).dot(&ab) / (len * len)).clamp(0.0, 1.0);
            let d = (x - (w[0] + ab * t)).norm();
            if best.is_none_or(|(bd, _)| d < bd) {
                best = Some((d, along + t * len));
            }
            along += len;
        }
        let (distance, depth) = best?;
        let inside = self
            .capsules
            .iter()
            .filter(|c| c.vessel == vessel)
            .any(|c| {
                let t = c.parameter(x);
                (x - (c.a + (c.b - c.a) * t)).norm() <= c.ra_mm + (c.rb_mm - c.ra_mm) * t
            });
        (inside && distance.is_finite()).then_some(depth)
    }
}

/// The index of the point of `line` nearest to `p`.
pub fn nearest_index(line: &[Vector3<f64>], p: &Vector3<f64>) -> usize {
    (0..line.len())
        .min_by(|&a, &b| (line[a] - p).norm().total_cmp(&(line[b] - p).norm()))
        .unwrap_or(0)
}

/// Centripetal Catmull-Rom through the points (radius interpolated along),
/// sampled at most [`SEGMENT_MM`] apart.
fn resample(points: &[[f64; 4]]) -> Vec<(Vector3<f64>, f64)> {
    let p: Vec<Vector3<f64>> = points
        .iter()
        .map(|q| Vector3::new(q[0], q[1], q[2]))
        .collect();
    let r: Vec<f64> = points.iter().map(|q| q[3]).collect();
    let n = p.len();
    let get = |i: isize| -> Vector3<f64> {
        if i < 0 {
            p[0] * 2.0 - p[1]
        } else if i as usize >= n {
            p[n - 1] * 2.0 - p[n - 2]
        } else {
            p[i as usize]
        }
    };
    let mut out = vec![(p[0], r[0])];
    for i in 0..n - 1 {
        let (p0, p1, p2, p3) = (get(i as isize - 1), p[i], p[i + 1], get(i as isize + 2));
        let chord = (p2 - p1).norm();
        let steps = (chord / SEGMENT_MM).ceil().max(1.0) as usize;
        let knot = |a: &Vector3<f64>, b: &Vector3<f64>| (b - a).norm().sqrt().max(1e-9);
        let (t0, t1) = (0.0, knot(&p0, &p1));
        let t2 = t1 + knot(&p1, &p2);
        let t3 = t2 + knot(&p2, &p3);
        for k in 1..=steps {
            let t = t1 + (t2 - t1) * k as f64 / steps as f64;
            let a1 = p0 * ((t1 - t) / (t1 - t0)) + p1 * ((t - t0) / (t1 - t0));
            let a2 = p1 * ((t2 - t) / (t2 - t1)) + p2 * ((t - t1) / (t2 - t1));
            let a3 = p2 * ((t3 - t) / (t3 - t2)) + p3 * ((t - t2) / (t3 - t2));
            let b1 = a1 * ((t2 - t) / (t2 - t0)) + a2 * ((t - t0) / (t2 - t0));
            let b2 = a2 * ((t3 - t) / (t3 - t1)) + a3 * ((t - t1) / (t3 - t1));
            let c = b1 * ((t2 - t) / (t2 - t1)) + b2 * ((t - t1) / (t2 - t1));
            let u = k as f64 / steps as f64;
            out.push((c, r[i] + (r[i + 1] - r[i]) * u));
        }
    }
    out
}

pub mod grid;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clearance_is_the_distance_to_the_wall() {
        let tree = VesselTree::tube(vec![[0.0, 0.0, -10.0, 5.0], [0.0, 0.0, 100.0, 5.0]]);
        let q = tree.query(&Vector3::new(3.0, 4.0, 50.0), 1.0);
        assert!((q.gap_mm - 1.0).abs() < 1e-9);
        assert!((q.normal - Vector3::new(0.6, 0.8, 0.0)).norm() < 1e-9);
    }

    #[test]
    fn bad_files_name_the_field_and_line() {
        let err = VesselTree::from_json("p.json", "{\n \"name\": 3\n}").unwrap_err();
        assert!(err.to_string().starts_with("p.json:2:"), "{err}");
        let mut spec = VesselTree::tube(vec![[0.0, 0.0, -10.0, 5.0], [0.0, 0.0, 100.0, 5.0]]).spec;
        spec.vessels[0].points[1][3] = -1.0;
        let err = VesselTree::from_spec("p.json", spec)
            .unwrap_err()
            .to_string();
        assert!(err.contains("vessels[0] (tube).points[1]"), "{err}");
    }
}
