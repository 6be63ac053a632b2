//! Reference shortest-path field: Dijkstra with a plain binary heap in f64, on an
//! 8-connected grid of traversal weights (`f64::INFINITY` = blocked).
//!
//! A step from cell a to cell b costs `d(a,b)·(w(a) + w(b))/2`, with `d = res` for a
//! side step and `√2·res` for a diagonal. Without corner cutting a diagonal step needs
//! both orthogonal neighbours passable.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

/// A grid of traversal weights, row-major.
#[derive(Debug, Clone, Copy)]
pub struct Grid<'a> {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Metres per cell.
    pub resolution: f64,
    /// Traversal weight per cell; infinite where blocked.
    pub weights: &'a [f64],
    /// Whether a diagonal step may pass a blocked orthogonal neighbour.
    pub corner_cutting: bool,
}

#[derive(PartialEq)]
struct Item(f64, usize);

impl Eq for Item {}

impl Ord for Item {
    fn cmp(&self, other: &Self) -> Ordering {
        other.0.total_cmp(&self.0).then(other.1.cmp(&self.1))
    }
}

impl PartialOrd for Item {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

impl Grid<'_> {
    fn passable(&self, r: i64, c: i64) -> bool {
        r >= 0
            && c >= 0
            && (r as usize) < self.height
            && (c as usize) < self.width
            && self.weights[r as usize * self.width + c as usize].is_finite()
    }

    /// The neighbours of cell `i` and the cost of the step to each.
    pub fn steps(&self, i: usize) -> Vec<(usize, f64)> {
        let (r, c) = ((i / self.width) as i64, (i % self.width) as i64);
        let mut out = Vec::with_capacity(8);
        for dr in -1i64..=1 {
            for dc in -1i64..=1 {
                if (dr, dc) == (0, 0) || !self.passable(r + dr, c + dc) {
                    continue;
                }
                let diagonal = dr != 0 && dc != 0;
                if diagonal
                    && !self.corner_cutting
                    && !(self.passable(r + dr, c) && self.passable(r, c + dc))
                {
                    continue;
                }
                let j = (r + dr) as usize * self.width + (c + dc) as usize;
                let d = if diagonal {
                    std::f64::consts::SQRT_2
                } else {
                    1.0
                } * self.resolution;
                out.push((j, d * 0.5 * (self.weights[i] + self.weights[j])));
            }
        }
        out
    }

    /// The cost from `start` to every cell (infinite where unreachable) and each cell's
    /// predecessor on a shortest path (`usize::MAX` for the start and unreached cells).
    pub fn dijkstra(&self, start: usize) -> (Vec<f64>, Vec<usize>) {
        self.dijkstra_until(start, None)
    }

    /// The cost from `start` to `goal`: Dijkstra stopped when the goal is settled.
    pub fn cost_to(&self, start: usize, goal: usize) -> f64 {
        self.dijkstra_until(start, Some(goal)).0[goal]
    }

    fn dijkstra_until(&self, start: usize, goal: Option<usize>) -> (Vec<f64>, Vec<usize>) {
        let n = self.width * self.height;
        let mut dist = vec![f64::INFINITY; n];
        let mut parent = vec![usize::MAX; n];
        if !self.weights[start].is_finite() {
            return (dist, parent);
        }
        dist[start] = 0.0;
        let mut heap = BinaryHeap::new();
        heap.push(Item(0.0, start));
        while let Some(Item(d, i)) = heap.pop() {
            if d > dist[i] {
                continue;
            }
            if Some(i) == goal {
                break;
            }
            for (j, step) in self.steps(i) {
                let nd = d + step;
                if nd < dist[j] {
                    dist[j] = nd;
                    parent[j] = i;
                    heap.push(Item(nd, j));
                }
            }
        }
        (dist, parent)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn open_grid_costs_are_octile_distances() {
        let w = vec![1.0; 25];
        let g = Grid {
            width: 5,
            height: 5,
            resolution: 2.0,
            weights: &w,
            corner_cutting: false,
        };
        let (d, _) = g.dijkstra(0);
        assert_eq!(d[4], 8.0);
        assert!((d[24] - 8.0 * std::f64::consts::SQRT_2).abs() < 1e-12);
        assert!((d[7] - 2.0 * (1.0 + std::f64::consts::SQRT_2)).abs() < 1e-12);
    }

    #[test]
    fn corners_are_not_cut_unless_allowed() {
        // . #
        // . .   the diagonal (0,0)->(1,1) passes the blocked (0,1)
        let w = vec![1.0, f64::INFINITY, 1.0, 1.0];
        let g = Grid {
            width: 2,
            height: 2,
            resolution: 1.0,
            weights: &w,
            corner_cutting: false,
        };
        assert_eq!(g.dijkstra(0).0[3], 2.0);
        let g = Grid {
            corner_cutting: true,
            ..g
        };
        assert!((g.dijkstra(0).0[3] - std::f64::consts::SQRT_2).abs() < 1e-15);
    }
}
