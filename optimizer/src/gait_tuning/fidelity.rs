//! Multi-fidelity gait tuning (issue 14): the kinematic walker drives the search, the rigid-body
//! walker of `swarmgear_physics` re-ranks the search's `rerank_top_k` best distinct feasible
//! candidates, and the result reports both fidelities' metrics for the physics winner and the
//! Spearman rank correlation between the two rankings. [`WalkerFidelity::Physics`] instead makes
//! the physics walker the inner loop (then nothing is re-ranked).
//!
//! The physics walker adds the walker's seeded servo tracking noise to its goals, so it walks
//! `trials` seeded walks per candidate like the kinematic walker ([`super::physics_trials`]; one
//! when the servos are ideal). Candidates are walked in parallel (rayon) and reduced in rank
//! order, so the result does not depend on the thread count.
//!
//! ## References
//!
//! * C. Spearman, "The proof and measurement of association between two things", *American
//!   Journal of Psychology* 15 (1904); ties get their average rank.
//! * M. C. Kennedy, A. O'Hagan, "Predicting the output from a complex computer code when fast
//!   approximations are available", *Biometrika* 87 (2000) (cheap model screens, costly one decides).

use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use swarmgear_physics::PhysicsParams;

use super::problem::evaluate_with;
use super::{GaitEvaluation, GaitTuningError, GaitTuningRequest};

/// Which walker scores a candidate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum WalkerFidelity {
    /// `swarmgear_model::walker`: least-squares stance, static torques, servo noise (fast).
    #[default]
    Kinematic,
    /// `swarmgear_physics`: rigid bodies, foot friction, Dynamixel position loops (slow).
    Physics,
}

/// Fidelity of the inner loop and the physics re-ranking.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FidelitySettings {
    /// The walker of the search's inner loop. Default kinematic.
    pub inner: WalkerFidelity,
    /// How many of the best distinct feasible candidates the physics walker re-ranks after a
    /// kinematic search (0 = none, at most 64). Default 0.
    pub rerank_top_k: usize,
    /// Physical parameters of the physics walker.
    pub physics: PhysicsParams,
}

impl Default for FidelitySettings {
    fn default() -> Self {
        Self { inner: WalkerFidelity::Kinematic, rerank_top_k: 0, physics: PhysicsParams::default() }
    }
}

impl FidelitySettings {
    /// Whether the physics walker takes part (as the inner loop or to re-rank).
    pub fn uses_physics(&self) -> bool {
        self.inner == WalkerFidelity::Physics || self.rerank_top_k > 0
    }

    /// Check the re-ranking size and the physics parameters.
    pub fn validate(&self) -> Result<(), GaitTuningError> {
        if self.rerank_top_k > 64 {
            return Err(GaitTuningError::InvalidSetting {
                field: "fidelity.rerank_top_k",
                value: self.rerank_top_k as f64,
                requirement: "0..=64",
            });
        }
        self.physics.validate().map_err(|e| match e {
            swarmgear_physics::PhysicsError::Config { field, value } => {
                GaitTuningError::InvalidSetting { field, value, requirement: "a valid physics parameter" }
            }
            _ => GaitTuningError::InvalidSetting {
                field: "fidelity.physics",
                value: f64::NAN,
                requirement: "valid physics parameters",
            },
        })
    }
}

/// One re-ranked candidate with both fidelities' evaluations.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RerankedCandidate {
    /// 1-based rank by the kinematic objective among the re-ranked.
    pub kinematic_rank: usize,
    /// 1-based rank by the physics objective (infeasible in physics: after every feasible one).
    pub physics_rank: usize,
    /// The kinematic evaluation (from the search).
    pub kinematic: GaitEvaluation,
    /// The physics evaluation of the same parameters.
    pub physics: GaitEvaluation,
}

/// The physics re-ranking of the kinematic search's top candidates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MultiFidelityResult {
    /// The candidates in kinematic order.
    pub candidates: Vec<RerankedCandidate>,
    /// Index into `candidates` of the physics winner (lowest physics objective among those
    /// feasible in physics); `None` if none is.
    pub winner: Option<usize>,
    /// Spearman's ρ between the kinematic and the physics objective over the candidates feasible
    /// in both (`None` below 3 of them or when one ranking is constant).
    pub spearman_rho: Option<f64>,
    /// Candidates feasible in physics.
    pub physics_feasible: usize,
}

impl MultiFidelityResult {
    /// The winner's evaluations (kinematic, physics).
    pub fn winner_evaluations(&self) -> Option<(&GaitEvaluation, &GaitEvaluation)> {
        let c = self.candidates.get(self.winner?)?;
        Some((&c.kinematic, &c.physics))
    }
}

/// Re-rank the `k` best distinct feasible evaluations of `pool` with the physics walker.
pub(super) fn rerank(request: &GaitTuningRequest, pool: &[GaitEvaluation], k: usize) -> MultiFidelityResult {
    let mut sorted: Vec<&GaitEvaluation> = pool.iter().filter(|e| e.infeasible.is_none()).collect();
    // Stable sort: equal costs keep the search's (deterministic) order.
    sorted.sort_by(|a, b| a.cost.total_cmp(&b.cost));
    let mut top: Vec<&GaitEvaluation> = Vec::with_capacity(k);
    for e in sorted {
        if top.len() == k {
            break;
        }
        if !top.iter().any(|t| t.params == e.params) {
            top.push(e);
        }
    }
    let physics: Vec<GaitEvaluation> =
        top.par_iter().map(|e| evaluate_with(request, &e.params, WalkerFidelity::Physics)).collect();
    let phys_cost: Vec<f64> =
        physics.iter().map(|p| if p.infeasible.is_none() { p.cost } else { f64::INFINITY }).collect();
    let mut order: Vec<usize> = (0..top.len()).collect();
    order.sort_by(|&a, &b| phys_cost[a].total_cmp(&phys_cost[b]).then(a.cmp(&b)));
    let mut physics_rank = vec![0; top.len()];
    for (r, &i) in order.iter().enumerate() {
        physics_rank[i] = r + 1;
    }
    let winner = order.first().copied().filter(|&i| phys_cost[i].is_finite());
    let both: Vec<(f64, f64)> =
        top.iter().zip(&phys_cost).filter(|(_, p)| p.is_finite()).map(|(k, p)| (k.cost, *p)).collect();
    let spearman_rho = if both.len() >= 3 {
        let (a, b): (Vec<f64>, Vec<f64>) = both.into_iter().unzip();
        spearman(&a, &b)
    } else {
        None
    };
    let physics_feasible = phys_cost.iter().filter(|c| c.is_finite()).count();
    let candidates = top
        .into_iter()
        .zip(physics)
        .enumerate()
        .map(|(i, (k, p))| RerankedCandidate {
            kinematic_rank: i + 1,
            physics_rank: physics_rank[i],
            kinematic: k.clone(),
            physics: p,
        })
        .collect();
    MultiFidelityResult { candidates, winner, spearman_rho, physics_feasible }
}

/// Average ranks (1-based; ties share the mean of their positions).
fn ranks(x: &[f64]) -> Vec<f64> {
    let mut idx: Vec<usize> = (0..x.len()).collect();
    idx.sort_by(|&a, &b| x[a].total_cmp(&x[b]));
    let mut r = vec![0.0; x.len()];
    let mut i = 0;
    while i < idx.len() {
        let mut j = i;
        while j + 1 < idx.len() && x[idx[j + 1]] == x[idx[i]] {
            j += 1;
        }
        let mean = (i + j) as f64 / 2.0 + 1.0;
        for &k in &idx[i..=j] {
            r[k] = mean;
        }
        i = j + 1;
    }
    r
}

/// Spearman's rank correlation of two equally long samples: Pearson's correlation of their
/// average ranks. `None` if the lengths differ, fewer than 2 values, any is NaN, or a ranking is
/// constant.
pub fn spearman(a: &[f64], b: &[f64]) -> Option<f64> {
    if a.len() != b.len() || a.len() < 2 || a.iter().chain(b).any(|v| v.is_nan()) {
        return None;
    }
    let (ra, rb) = (ranks(a), ranks(b));
    let n = ra.len() as f64;
    let (ma, mb) = (ra.iter().sum::<f64>() / n, rb.iter().sum::<f64>() / n);
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in ra.iter().zip(&rb) {
        sab += (x - ma) * (y - mb);
        saa += (x - ma) * (x - ma);
        sbb += (y - mb) * (y - mb);
    }
    if saa == 0.0 || sbb == 0.0 {
        return None;
    }
    Some(sab / (saa * sbb).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spearman_of_textbook_samples() {
        // Without ties ρ = 1 − 6 Σd² / (n(n² − 1)): ranks (1..5) against (2,1,4,3,5) give
        // Σd² = 4, ρ = 1 − 24/120 = 0.8.
        let a = [1.0, 2.0, 3.0, 4.0, 5.0];
        let b = [20.0, 10.0, 40.0, 30.0, 50.0];
        assert!((spearman(&a, &b).unwrap() - 0.8).abs() < 1e-12);
        // Monotone transforms do not change it.
        let c: Vec<f64> = b.iter().map(|v: &f64| v.ln() * 3.0 + 1.0).collect();
        assert!((spearman(&a, &c).unwrap() - 0.8).abs() < 1e-12);
        let rev: Vec<f64> = a.iter().rev().copied().collect();
        assert!((spearman(&a, &rev).unwrap() + 1.0).abs() < 1e-12);
    }

    #[test]
    fn spearman_with_ties_uses_average_ranks() {
        // b's ranks are (1.5, 1.5, 3, 4): Pearson of (1,2,3,4) and those is 0.9486833 (by hand:
        // Σ(x−2.5)(y−2.5) = 4.5, Σ(x−2.5)² = 5, Σ(y−2.5)² = 4.5).
        let r = spearman(&[1.0, 2.0, 3.0, 4.0], &[7.0, 7.0, 8.0, 9.0]).unwrap();
        assert!((r - 4.5 / (5.0f64 * 4.5).sqrt()).abs() < 1e-12, "{r}");
        assert_eq!(spearman(&[1.0, 2.0], &[3.0, 3.0]), None);
        assert_eq!(spearman(&[1.0, 2.0], &[3.0]), None);
        assert_eq!(spearman(&[1.0, f64::NAN], &[3.0, 4.0]), None);
    }
}
