//! A uniform grid over a vessel tree's capsules: each cell lists the
//! capsules whose wall may be within [`MARGIN_MM`] of a point in it, so a
//! clearance query looks at a few dozen capsules instead of every one (a
//! femoral-to-arch phantom has about 800).

use super::Capsule;
use nalgebra::Vector3;

/// Capsules are listed in every cell within this distance of their wall,
/// mm: a clearance up to this far outside the lumen is exact, one further
/// out is at least this.
pub const MARGIN_MM: f64 = 6.0;

/// Edge of a cell, mm.
const CELL_MM: f64 = 8.0;

/// Most cells along one axis (a degenerate or huge tree falls back to a
/// scan of every capsule).
const MAX_CELLS_PER_AXIS: usize = 400;

#[derive(Debug, Clone)]
pub struct CapsuleGrid {
    origin: Vector3<f64>,
    dims: [usize; 3],
    cells: Vec<Vec<u32>>,
}

impl CapsuleGrid {
    /// The grid over `capsules`; None when it would be too large.
    pub fn new(capsules: &[Capsule]) -> Option<CapsuleGrid> {
        let reach = |c: &Capsule| c.ra_mm.max(c.rb_mm) + MARGIN_MM;
        let mut lo = Vector3::repeat(f64::INFINITY);
        let mut hi = Vector3::repeat(f64::NEG_INFINITY);
        for c in capsules {
            let r = Vector3::repeat(reach(c));
            lo = lo.inf(&(c.a.inf(&c.b) - r));
            hi = hi.sup(&(c.a.sup(&c.b) + r));
        }
        if !lo.iter().chain(hi.iter()).all(|v| v.is_finite()) {
            return None;
        }
        let span = hi - lo;
        let dims = [0, 1, 2].map(|k| (span[k] / CELL_MM).floor() as usize + 1);
        if dims.iter().any(|&d| d > MAX_CELLS_PER_AXIS) {
            return None;
        }
        let mut grid = CapsuleGrid {
            origin: lo,
            dims,
            cells: vec![Vec::new(); dims[0] * dims[1] * dims[2]],
        };
        for (k, c) in capsules.iter().enumerate() {
            let r = Vector3::repeat(reach(c));
            let (from, to) = (
                grid.cell_of(&(c.a.inf(&c.b) - r)),
                grid.cell_of(&(c.a.sup(&c.b) + r)),
            );
            let (Some(from), Some(to)) = (from, to) else {
                continue;
            };
            for i in from[0]..=to[0] {
                for j in from[1]..=to[1] {
                    for l in from[2]..=to[2] {
                        let index = grid.index([i, j, l]);
                        grid.cells[index].push(k as u32);
                    }
                }
            }
        }
        Some(grid)
    }

    fn cell_of(&self, x: &Vector3<f64>) -> Option<[usize; 3]> {
        let mut cell = [0; 3];
        for k in 0..3 {
            let c = ((x[k] - self.origin[k]) / CELL_MM).floor();
            if c.is_nan() || c < 0.0 || c >= self.dims[k] as f64 {
                return None;
            }
            cell[k] = c as usize;
        }
        Some(cell)
    }

    fn index(&self, [i, j, l]: [usize; 3]) -> usize {
        (i * self.dims[1] + j) * self.dims[2] + l
    }

    /// The capsules that may be within [`MARGIN_MM`] of `x` (empty: none).
    pub fn near(&self, x: &Vector3<f64>) -> &[u32] {
        match self.cell_of(x) {
            Some(cell) => &self.cells[self.index(cell)],
            None => &[],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::VesselTree;
    use nalgebra::Vector3;

    /// The grid's query agrees with a scan of every capsule wherever the
    /// wall is within the margin, and never reads a far point as closer
    /// than the margin.
    #[test]
    fn the_grid_agrees_with_a_full_scan() {
        let tree = VesselTree::tube(vec![
            [0.0, 0.0, -10.0, 4.0],
            [5.0, 0.0, 60.0, 4.0],
            [-20.0, 10.0, 150.0, 9.0],
            [0.0, 40.0, 250.0, 12.0],
        ]);
        let mut seed = 7u64;
        let mut next = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        for _ in 0..5000 {
            let x = Vector3::new(
                -60.0 + 120.0 * next(),
                -40.0 + 120.0 * next(),
                -30.0 + 300.0 * next(),
            );
            let fast = tree.query(&x, 1.0);
            let full = tree.query_among(&x, 1.0, 0..tree.capsules.len());
            if full.gap_mm <= super::MARGIN_MM {
                assert_eq!(fast.gap_mm, full.gap_mm, "at {x:?}");
                assert_eq!(fast.normal, full.normal, "at {x:?}");
            } else {
                assert!(fast.gap_mm >= super::MARGIN_MM.min(full.gap_mm), "at {x:?}");
            }
        }
    }
}
