//! The block-based search for alpha (docs/method.md section 1): two adjacent
//! distal blocks must agree on the flow through their common section, and
//! their mean flow must lie in the physiological bounds.

use serde::{Deserialize, Serialize};

use super::field::Sampled;
use super::optimize;
use super::periodic::{BlockSolve, Inadmissible, solve_block};

/// What one alpha gives for the block pair.
#[derive(Debug, Clone)]
pub struct PairEval {
    pub alpha: f64,
    pub upstream: BlockSolve,
    pub downstream: BlockSolve,
    /// qbar(alpha), cm³/s, when both blocks are admissible.
    pub block_mean_flow: Option<f64>,
    /// I(alpha), (cm³/s)² s, when both blocks are admissible.
    pub consistency: Option<f64>,
}

impl PairEval {
    pub fn inadmissible(&self) -> Option<Inadmissible> {
        self.upstream
            .solution
            .as_ref()
            .err()
            .or(self.downstream.solution.as_ref().err())
            .copied()
    }
}

/// The two blocks on one time grid, with reusable work space.
pub struct Pair<'a> {
    pub upstream: &'a Sampled,
    pub downstream: &'a Sampled,
    work: Vec<[f64; 4]>,
    pub evaluations: usize,
}

impl<'a> Pair<'a> {
    pub fn new(upstream: &'a Sampled, downstream: &'a Sampled) -> Self {
        Self {
            upstream,
            downstream,
            work: Vec::new(),
            evaluations: 0,
        }
    }

    pub fn eval(&mut self, alpha: f64) -> PairEval {
        crate::engine::stop::checkpoint();
        self.evaluations += 1;
        let up = solve_block(self.upstream, alpha, &mut self.work);
        let down = solve_block(self.downstream, alpha, &mut self.work);
        let (mut qbar, mut cons) = (None, None);
        if let (Ok(p1), Ok(p2)) = (&up.solution, &down.solution) {
            let steps = self.upstream.grid.steps;
            let h = self.upstream.grid.h;
            let mut i = 0.0;
            let mut out_mean = 0.0;
            for n in 0..steps {
                let q_out = p1.q[n] + self.upstream.points[2 * n].phi_out;
                out_mean += q_out;
                i += (p2.q[n] - q_out).powi(2);
            }
            out_mean /= steps as f64;
            qbar = Some(0.5 * (out_mean + p2.mean));
            cons = Some(i * h);
        }
        PairEval {
            alpha,
            upstream: up,
            downstream: down,
            block_mean_flow: qbar,
            consistency: cons,
        }
    }
}

/// What bounds an edge of a piece of the feasible set.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EdgeBound {
    /// qbar(alpha) = mean_flow_min_cm3_s.
    MeanFlowMin,
    /// qbar(alpha) = mean_flow_max_cm3_s.
    MeanFlowMax,
    /// Beyond it a block has no admissible periodic solution.
    Admissibility,
    /// The end of the alpha search range.
    SearchRange,
}

impl EdgeBound {
    pub fn is_qbar_root(self) -> bool {
        matches!(self, Self::MeanFlowMin | Self::MeanFlowMax)
    }
}

/// One interval of the feasible set.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Piece {
    pub alpha_low: f64,
    pub alpha_high: f64,
    pub low_bound: EdgeBound,
    pub high_bound: EdgeBound,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Class {
    Feasible,
    Below,
    Above,
    Inadmissible,
}

fn classify(e: &PairEval, qmin: f64, qmax: f64) -> Class {
    match e.block_mean_flow {
        None => Class::Inadmissible,
        Some(q) if q < qmin => Class::Below,
        Some(q) if q > qmax => Class::Above,
        Some(_) => Class::Feasible,
    }
}

/// The scan of alpha over the search range.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Scan {
    pub alpha: Vec<f64>,
    pub block_mean_flow_cm3_s: Vec<Option<f64>>,
    pub consistency: Vec<Option<f64>>,
    /// Null where both blocks are admissible; otherwise why not.
    pub inadmissible: Vec<Option<Inadmissible>>,
}

/// The outcome of the search.
#[derive(Debug, Clone)]
pub struct Search {
    pub scan: Scan,
    pub pieces: Vec<Piece>,
    /// Index into `pieces` and the optimum, when the feasible set is not empty.
    pub optimum: Option<(usize, PairEval)>,
}

/// Relative tolerance on alpha for edges and the optimum.
const ALPHA_RTOL: f64 = 1e-8;

/// Refines the optimum's piece edges and the optimum of a search made on a
/// coarse time grid, on the finer grid of `pair`: the scan only classifies
/// alphas, while the reported numbers come from the accurate integration.
pub fn polish(pair: &mut Pair, found: &Search, qmin: f64, qmax: f64) -> Option<(Piece, PairEval)> {
    let (index, coarse) = found.optimum.as_ref()?;
    let mut piece = found.pieces[*index].clone();
    let refine = |pair: &mut Pair, edge: f64, bound: EdgeBound, inward: f64| -> f64 {
        let target = match bound {
            EdgeBound::MeanFlowMin => qmin,
            EdgeBound::MeanFlowMax => qmax,
            _ => return edge,
        };
        let f = |pair: &mut Pair, la: f64| {
            pair.eval(la.exp())
                .block_mean_flow
                .map_or(f64::NAN, |q| q - target)
        };
        let le = edge.ln();
        let mut delta = 1e-4;
        while delta < 0.2 {
            let (li, lo) = (le + inward * delta, le - inward * delta);
            let (fi, fo) = (f(pair, li), f(pair, lo));
            if fi.is_finite() && fo.is_finite() && (fi > 0.0) != (fo > 0.0) {
                let root = optimize::root_bracketed(|x| f(pair, x), li, lo, ALPHA_RTOL);
                let mut e = root.exp();
                if classify(&pair.eval(e), qmin, qmax) != Class::Feasible {
                    e = (root + inward * ALPHA_RTOL).exp();
                }
                return e;
            }
            delta *= 10.0;
        }
        edge
    };
    piece.alpha_low = refine(pair, piece.alpha_low, piece.low_bound, 1.0);
    piece.alpha_high = refine(pair, piece.alpha_high, piece.high_bound, -1.0);
    let (llo, lhi) = (piece.alpha_low.ln(), piece.alpha_high.ln());
    let objective = |x: f64, pair: &mut Pair| {
        let e = pair.eval(x.exp());
        match classify(&e, qmin, qmax) {
            Class::Feasible => e.consistency.unwrap_or(f64::INFINITY),
            _ => f64::INFINITY,
        }
    };
    // Near the coarse optimum first; the whole piece if the minimum is at the bracket's end.
    let lc = coarse.alpha.ln().clamp(llo, lhi);
    let mut best: Option<PairEval> = None;
    for delta in [0.02, f64::INFINITY] {
        let (a, b) = ((lc - delta).max(llo), (lc + delta).min(lhi));
        let (lx, _) = optimize::minimize(|x| objective(x, pair), a, b, ALPHA_RTOL * 10.0);
        let e = pair.eval(lx.exp().clamp(piece.alpha_low, piece.alpha_high));
        let at_end = (lx - a).abs() < 1e-6 && a > llo || (b - lx).abs() < 1e-6 && b < lhi;
        let feasible = classify(&e, qmin, qmax) == Class::Feasible;
        if feasible {
            best = Some(e);
        }
        if feasible && !at_end {
            break;
        }
    }
    Some((piece, best.unwrap_or_else(|| pair.eval(coarse.alpha))))
}

pub fn search(
    pair: &mut Pair,
    lo: f64,
    hi: f64,
    per_decade: usize,
    qmin: f64,
    qmax: f64,
) -> Search {
    let (llo, lhi) = (lo.ln(), hi.ln());
    let decades = (hi / lo).log10();
    let n = ((decades * per_decade as f64).ceil() as usize).max(2) + 1;
    let grid: Vec<f64> = (0..n)
        .map(|k| (llo + (lhi - llo) * k as f64 / (n - 1) as f64).exp())
        .collect();
    let evals: Vec<PairEval> = grid.iter().map(|&a| pair.eval(a)).collect();
    let classes: Vec<Class> = evals.iter().map(|e| classify(e, qmin, qmax)).collect();
    let scan = Scan {
        alpha: grid.clone(),
        block_mean_flow_cm3_s: evals.iter().map(|e| e.block_mean_flow).collect(),
        consistency: evals.iter().map(|e| e.consistency).collect(),
        inadmissible: evals.iter().map(PairEval::inadmissible).collect(),
    };

    // Runs of feasible grid points, each refined to its true edges.
    let mut pieces = Vec::new();
    let mut runs = Vec::new();
    let mut k = 0;
    while k < n {
        if classes[k] != Class::Feasible {
            k += 1;
            continue;
        }
        let start = k;
        while k + 1 < n && classes[k + 1] == Class::Feasible {
            k += 1;
        }
        let (low, low_bound) = if start == 0 {
            (grid[0], EdgeBound::SearchRange)
        } else {
            refine_edge(
                pair,
                grid[start - 1],
                grid[start],
                classes[start - 1],
                qmin,
                qmax,
            )
        };
        let (high, high_bound) = if k == n - 1 {
            (grid[n - 1], EdgeBound::SearchRange)
        } else {
            refine_edge(pair, grid[k + 1], grid[k], classes[k + 1], qmin, qmax)
        };
        pieces.push(Piece {
            alpha_low: low,
            alpha_high: high,
            low_bound,
            high_bound,
        });
        runs.push((start, k));
        k += 1;
    }

    // Minimise I on each piece, starting from the best grid point in it.
    let mut optimum: Option<(usize, PairEval)> = None;
    for (p, (piece, &(start, end))) in pieces.iter().zip(&runs).enumerate() {
        let best_k = (start..=end)
            .min_by(|&a, &b| {
                let ia = evals[a].consistency.unwrap_or(f64::INFINITY);
                let ib = evals[b].consistency.unwrap_or(f64::INFINITY);
                ia.total_cmp(&ib)
            })
            .unwrap_or(start);
        let a = if best_k > start {
            grid[best_k - 1]
        } else {
            piece.alpha_low
        };
        let b = if best_k < end {
            grid[best_k + 1]
        } else {
            piece.alpha_high
        };
        let (la, lb) = (a.ln(), b.ln());
        let objective = |x: f64, pair: &mut Pair| {
            let e = pair.eval(x.exp());
            match classify(&e, qmin, qmax) {
                Class::Feasible => e.consistency.unwrap_or(f64::INFINITY),
                _ => f64::INFINITY,
            }
        };
        let (lx, _) = optimize::minimize(|x| objective(x, pair), la, lb, ALPHA_RTOL * 10.0);
        let alpha = lx.exp().clamp(piece.alpha_low, piece.alpha_high);
        let mut e = pair.eval(alpha);
        if classify(&e, qmin, qmax) != Class::Feasible {
            e = evals[best_k].clone();
        }
        let better = optimum.as_ref().is_none_or(|(_, o)| {
            e.consistency.unwrap_or(f64::INFINITY) < o.consistency.unwrap_or(f64::INFINITY)
        });
        if better {
            optimum = Some((p, e));
        }
    }
    Search {
        scan,
        pieces,
        optimum,
    }
}

/// The edge between an infeasible alpha `out` (of class `why`) and a
/// feasible alpha `inside`; returns the edge on the feasible side.
fn refine_edge(
    pair: &mut Pair,
    out: f64,
    inside: f64,
    why: Class,
    qmin: f64,
    qmax: f64,
) -> (f64, EdgeBound) {
    let (lo_, li) = (out.ln(), inside.ln());
    let tol = ALPHA_RTOL;
    match why {
        Class::Below | Class::Above => {
            let (bound, kind) = if why == Class::Below {
                (qmin, EdgeBound::MeanFlowMin)
            } else {
                (qmax, EdgeBound::MeanFlowMax)
            };
            let root = optimize::root_bracketed(
                |x| {
                    pair.eval(x.exp())
                        .block_mean_flow
                        .map_or(f64::NAN, |q| q - bound)
                },
                li,
                lo_,
                tol,
            );
            // Stay on the feasible side of the root.
            let mut edge = root.exp();
            if classify(&pair.eval(edge), qmin, qmax) != Class::Feasible {
                edge = (root + (li - root).signum() * tol).exp();
            }
            (edge, kind)
        }
        _ => {
            let edge = optimize::boundary(
                |x| pair.eval(x.exp()).block_mean_flow.is_some(),
                li,
                lo_,
                1e-7,
            );
            (edge.exp(), EdgeBound::Admissibility)
        }
    }
}
