//! The communication graph (Section 2.3): a_jk > 0 means follower j hears follower k
//! (edge k -> j), b_j > 0 means follower j hears the leader. Indices are 0-based here;
//! users see followers as 1..N and the leader as 0.

use crate::error::FieldError;
use nalgebra::{DMatrix, DVector};

#[derive(Clone, Debug, PartialEq)]
pub struct Graph {
    /// Adjacency A = [a_jk] (row j: who j listens to).
    pub a: DMatrix<f64>,
    /// Leader weights b_j (the diagonal of B).
    pub b: DVector<f64>,
}

impl Graph {
    /// Builds and validates from rows as written in a scenario (`graph.adjacency`, `graph.leader`).
    pub fn from_rows(adjacency: &[Vec<f64>], leader: &[f64]) -> Result<Graph, FieldError> {
        let n = adjacency.len();
        if n == 0 {
            return Err(FieldError::new(
                "graph.adjacency",
                "must have at least one row (one per follower)",
            ));
        }
        for (j, row) in adjacency.iter().enumerate() {
            if row.len() != n {
                return Err(FieldError::new(
                    format!("graph.adjacency[{j}]"),
                    format!(
                        "must have {n} entries (the matrix is N x N with N = {n} rows), got {}",
                        row.len()
                    ),
                ));
            }
        }
        if leader.len() != n {
            return Err(FieldError::new(
                "graph.leader",
                format!(
                    "must have {n} entries (b_j for each of the N = {n} followers), got {}",
                    leader.len()
                ),
            ));
        }
        let g = Graph {
            a: DMatrix::from_fn(n, n, |j, k| adjacency[j][k]),
            b: DVector::from_column_slice(leader),
        };
        g.validate()?;
        Ok(g)
    }

    /// Number of followers N.
    pub fn len(&self) -> usize {
        self.b.len()
    }

    pub fn is_empty(&self) -> bool {
        self.b.is_empty()
    }

    /// Finite, non-negative weights, no self-loops, and a directed path from the leader to
    /// every follower (otherwise z_{j,1} cannot carry the leader's output to j).
    pub fn validate(&self) -> Result<(), FieldError> {
        let n = self.len();
        for j in 0..n {
            for k in 0..n {
                let w = self.a[(j, k)];
                let field = format!("graph.adjacency[{j}][{k}]");
                if !w.is_finite() || w < 0.0 {
                    return Err(FieldError::new(
                        field,
                        format!("weights must be finite and >= 0, got {w}"),
                    ));
                }
                if j == k && w != 0.0 {
                    return Err(FieldError::new(
                        field,
                        format!("self-loop on follower {}: the diagonal must be 0, got {w}", j + 1),
                    ));
                }
            }
            let w = self.b[j];
            if !w.is_finite() || w < 0.0 {
                return Err(FieldError::new(
                    format!("graph.leader[{j}]"),
                    format!("weights must be finite and >= 0, got {w}"),
                ));
            }
        }
        let reached = self.reachable_from_leader();
        if let Some(j) = reached.iter().position(|r| !r) {
            let missing: Vec<String> = reached
                .iter()
                .enumerate()
                .filter(|(_, r)| !**r)
                .map(|(j, _)| (j + 1).to_string())
                .collect();
            return Err(FieldError::new(
                "graph",
                format!(
                    "follower {} has no directed path from the leader (unreached followers: {}); \
                     give some follower b_j > 0 and connect the rest through graph.adjacency",
                    j + 1,
                    missing.join(", ")
                ),
            ));
        }
        Ok(())
    }

    fn reachable_from_leader(&self) -> Vec<bool> {
        let n = self.len();
        let mut seen: Vec<bool> = (0..n).map(|j| self.b[j] > 0.0).collect();
        let mut stack: Vec<usize> = (0..n).filter(|&j| seen[j]).collect();
        while let Some(k) = stack.pop() {
            for (j, s) in seen.iter_mut().enumerate() {
                if !*s && self.a[(j, k)] > 0.0 {
                    *s = true;
                    stack.push(j);
                }
            }
        }
        seen
    }

    /// In-neighbours N_j of follower j with weights: [(k, a_jk)] for a_jk > 0.
    pub fn in_neighbours(&self, j: usize) -> Vec<(usize, f64)> {
        (0..self.len())
            .filter(|&k| self.a[(j, k)] > 0.0)
            .map(|k| (k, self.a[(j, k)]))
            .collect()
    }

    /// In-degree d_j = sum_k a_jk.
    pub fn in_degree(&self, j: usize) -> f64 {
        self.a.row(j).sum()
    }

    /// Laplacian L = D - A.
    pub fn laplacian(&self) -> DMatrix<f64> {
        let d = DMatrix::from_diagonal(&DVector::from_fn(self.len(), |j, _| self.in_degree(j)));
        d - &self.a
    }
}

/// A graph that switches (issue 13): interval i holds from step `starts[i]` on (`starts[0]` =
/// 0); with a period of P steps the sequence repeats, step k taking the graph of k mod P. A
/// fixed graph is one interval. The in-process simulator and the nodes look graphs up here.
#[derive(Clone, Debug, PartialEq)]
pub struct GraphSchedule {
    pub graphs: Vec<Graph>,
    pub starts: Vec<u64>,
    pub period: Option<u64>,
}

impl GraphSchedule {
    /// Whether there is more than one interval.
    pub fn switches(&self) -> bool {
        self.graphs.len() > 1
    }

    /// The interval step k is in.
    pub fn interval(&self, k: u64) -> usize {
        let k = self.period.map_or(k, |p| k % p);
        self.starts.partition_point(|&s| s <= k) - 1
    }

    /// The graph of step k.
    pub fn at(&self, k: u64) -> &Graph {
        &self.graphs[self.interval(k)]
    }

    /// The first step after k whose interval differs from k's (None: k's graph holds for ever).
    pub fn next_switch(&self, k: u64) -> Option<u64> {
        if !self.switches() {
            return None;
        }
        let i = self.interval(k);
        match self.period {
            None => self.starts.get(i + 1).copied(),
            Some(p) => {
                let base = k - k % p;
                Some(self.starts.get(i + 1).map_or(base + p, |s| base + s))
            }
        }
    }

    /// Follower j's in-link sources (agent ids: k + 1 for follower k, 0 for the leader) at some
    /// step of k..=k + ahead, ascending.
    pub fn sources(&self, j: usize, k: u64, ahead: u64) -> Vec<u32> {
        let mut out = std::collections::BTreeSet::new();
        let mut s = k;
        loop {
            let g = self.at(s);
            out.extend(g.in_neighbours(j).iter().map(|(m, _)| *m as u32 + 1));
            if g.b[j] > 0.0 {
                out.insert(0);
            }
            match self.next_switch(s) {
                Some(n) if n <= k + ahead => s = n,
                _ => break,
            }
        }
        out.into_iter().collect()
    }

    /// Every link that exists in some interval, with its largest weight: who may hear whom.
    pub fn union(&self) -> Graph {
        let mut u = self.graphs[0].clone();
        for g in &self.graphs[1..] {
            u.a.zip_apply(&g.a, |x, y| *x = x.max(y));
            u.b.zip_apply(&g.b, |x, y| *x = x.max(y));
        }
        u
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper_rows() -> Vec<Vec<f64>> {
        vec![
            vec![0., 1., 0., 0.],
            vec![0., 0., 0., 0.],
            vec![0., 1., 0., 0.],
            vec![0., 0., 1., 0.],
        ]
    }

    #[test]
    fn paper_graph_neighbours_and_laplacian() {
        let g = Graph::from_rows(&paper_rows(), &[0., 1., 0., 0.]).unwrap();
        assert_eq!(g.in_neighbours(0), vec![(1, 1.0)]);
        assert_eq!(g.in_neighbours(1), vec![]);
        assert_eq!(g.in_neighbours(3), vec![(2, 1.0)]);
        let l = g.laplacian();
        // the paper's L, Section 5
        let expect = DMatrix::from_row_slice(
            4,
            4,
            &[1., -1., 0., 0., 0., 0., 0., 0., 0., -1., 1., 0., 0., 0., -1., 1.],
        );
        assert_eq!(l, expect);
    }

    #[test]
    fn errors_name_field_and_rule() {
        let e = Graph::from_rows(&paper_rows(), &[0., 0., 0., 0.]).unwrap_err();
        assert_eq!(e.field, "graph");
        assert!(e
            .message
            .starts_with("follower 1 has no directed path from the leader (unreached followers: 1, 2, 3, 4)"));
        let mut rows = paper_rows();
        rows[2][2] = 1.0;
        let e = Graph::from_rows(&rows, &[0., 1., 0., 0.]).unwrap_err();
        assert_eq!(
            e.to_string(),
            "graph.adjacency[2][2]: self-loop on follower 3: the diagonal must be 0, got 1"
        );
        let mut rows = paper_rows();
        rows[0][1] = -0.5;
        let e = Graph::from_rows(&rows, &[0., 1., 0., 0.]).unwrap_err();
        assert_eq!(
            e.to_string(),
            "graph.adjacency[0][1]: weights must be finite and >= 0, got -0.5"
        );
        let mut rows = paper_rows();
        rows[1].pop();
        let e = Graph::from_rows(&rows, &[0., 1., 0., 0.]).unwrap_err();
        assert_eq!(
            e.to_string(),
            "graph.adjacency[1]: must have 4 entries (the matrix is N x N with N = 4 rows), got 3"
        );
        let e = Graph::from_rows(&paper_rows(), &[0., 1., 0.]).unwrap_err();
        assert_eq!(e.field, "graph.leader");
        let e = Graph::from_rows(&paper_rows(), &[0., f64::NAN, 0., 0.]).unwrap_err();
        assert_eq!(e.field, "graph.leader[1]");
    }

    #[test]
    fn follower_cut_off_by_direction_is_unreached() {
        // 1 hears the leader, 2 -> 1 only: 2 is unreached (edges are directed)
        let rows = vec![vec![0., 1.], vec![0., 0.]];
        let e = Graph::from_rows(&rows, &[1., 0.]).unwrap_err();
        assert!(
            e.message.starts_with("follower 2 has no directed path"),
            "{}",
            e.message
        );
    }

    #[test]
    fn a_schedule_says_each_steps_graph_the_next_switch_and_the_sources_ahead() {
        // 2 followers: g0 = 1 hears the leader, 2 hears 1; g1 = both hear the leader
        let g0 = Graph::from_rows(&[vec![0., 0.], vec![1., 0.]], &[1., 0.]).unwrap();
        let g1 = Graph::from_rows(&[vec![0., 0.], vec![0., 0.]], &[1., 2.]).unwrap();
        let s = GraphSchedule {
            graphs: vec![g0.clone(), g1.clone()],
            starts: vec![0, 10],
            period: Some(30),
        };
        let at: Vec<usize> = [0, 9, 10, 29, 30, 39, 40, 65].iter().map(|&k| s.interval(k)).collect();
        assert_eq!(at, vec![0, 0, 1, 1, 0, 0, 1, 0]);
        assert_eq!(s.at(45), &g1);
        let next: Vec<Option<u64>> = [0, 9, 10, 29, 30, 41].iter().map(|&k| s.next_switch(k)).collect();
        assert_eq!(next, vec![Some(10), Some(10), Some(30), Some(30), Some(40), Some(60)]);
        // follower 2 (j = 1): follower 1 in g0, the leader in g1; one step ahead of a switch both
        assert_eq!(s.sources(1, 0, 1), vec![1]);
        assert_eq!(s.sources(1, 9, 1), vec![0, 1]);
        assert_eq!(s.sources(1, 10, 1), vec![0]);
        assert_eq!(s.sources(1, 29, 1), vec![0, 1]);
        assert_eq!(s.sources(1, 0, 100), vec![0, 1], "ahead over several periods");
        let u = s.union();
        assert_eq!((u.a[(1, 0)], u.b[0], u.b[1]), (1.0, 1.0, 2.0));
        // without a period the last graph holds for ever
        let once = GraphSchedule {
            period: None,
            ..s.clone()
        };
        assert_eq!((once.interval(1_000_000), once.next_switch(10)), (1, None));
        let fixed = GraphSchedule {
            graphs: vec![g0],
            starts: vec![0],
            period: None,
        };
        assert!(!fixed.switches());
        assert_eq!(
            (fixed.interval(7), fixed.next_switch(7), fixed.sources(1, 0, 5)),
            (0, None, vec![1])
        );
    }
}
