//! Nelder–Mead as a simplex that hands out the points it wants evaluated and is told their costs
//! (ask and tell), so that many starts can advance in lock-step and their points be simulated
//! together in lanes ([`super::lockstep`]).
//!
//! argmin's `NelderMead` calls the cost function itself, one point at a time, inside
//! `Solver::next_iter`; a batch across starts cannot be formed from inside that call. This
//! simplex takes the same steps as argmin 0.11's solver run by its `Executor`, operation for
//! operation, so a tuning's result does not depend on which of the two ran it (a test drives both
//! on the same functions and compares every evaluated point and the ending bit for bit):
//!
//! - coefficients α = 1 (reflection), γ = 2 (expansion), ρ = ½ (contraction), σ = ½ (shrink);
//! - the initial vertices evaluated in order, then sorted by cost with a stable sort that treats
//!   incomparable costs (NaN) as equal;
//! - each iteration: the centroid of all but the worst vertex (summed from the best, scaled by
//!   1/n), the reflected point; then expansion, outside or inside contraction, or a shrink of
//!   every vertex but the best toward it, under argmin's comparisons (`<`, `>=`, `<=` exactly as
//!   it writes them); the vertices sorted again;
//! - before each iteration the executor's checks in its order: the standard deviation of the
//!   vertices' costs (1/(n − 1) normalisation) below the tolerance ends it converged, then the
//!   iteration count reaching `max_iters` ends it. (The executor's third check, a target cost, is
//!   −∞ here and never reached.)

/// How a simplex ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Ending {
    /// The standard deviation of the vertices' costs fell below the tolerance.
    Converged,
    /// `max_iters` iterations were taken.
    MaxIters,
}

const ALPHA: f64 = 1.0;
const GAMMA: f64 = 2.0;
const RHO: f64 = 0.5;
const SIGMA: f64 = 0.5;

/// What the simplex is waiting for: the step the pending points belong to.
#[derive(Debug, Clone)]
enum Step {
    /// The costs of the initial vertices.
    Init,
    /// The reflected point's cost; `x0` is the centroid.
    Reflect { x0: Vec<f64> },
    /// The expanded point's cost, the reflected point kept to compare.
    Expand { xr: (Vec<f64>, f64) },
    /// The outside contraction's cost.
    ContractOutside { xr_cost: f64 },
    /// The inside contraction's cost.
    ContractInside,
    /// The costs of every vertex but the best, shrunk toward it.
    Shrink,
    /// Finished.
    Done(Ending),
}

/// A Nelder–Mead simplex over ℝⁿ (n + 1 vertices) that asks for costs instead of computing them.
#[derive(Debug, Clone)]
pub(super) struct Simplex {
    /// Vertices and their costs, sorted best first once the initial costs are in.
    vertices: Vec<(Vec<f64>, f64)>,
    sd_tolerance: f64,
    max_iters: u64,
    /// Iterations completed (argmin's `IterState::iter`).
    iters: u64,
    step: Step,
    /// The points whose costs `tell` takes next, in order.
    pending: Vec<Vec<f64>>,
}

impl Simplex {
    /// A simplex with these initial vertices (n + 1 points of ℝⁿ, n ≥ 1), converged when the
    /// standard deviation of its costs falls below `sd_tolerance`, ending after `max_iters`
    /// iterations otherwise. It first asks for the cost of every vertex.
    pub(super) fn new(vertices: Vec<Vec<f64>>, sd_tolerance: f64, max_iters: u64) -> Self {
        let pending = vertices.clone();
        Self {
            vertices: vertices.into_iter().map(|v| (v, f64::NAN)).collect(),
            sd_tolerance,
            max_iters,
            iters: 0,
            step: Step::Init,
            pending,
        }
    }

    /// The points whose costs are wanted next, in order; empty once the simplex has ended.
    pub(super) fn asks(&self) -> &[Vec<f64>] {
        &self.pending
    }

    /// How the simplex ended, if it has.
    pub(super) fn ending(&self) -> Option<Ending> {
        match self.step {
            Step::Done(e) => Some(e),
            _ => None,
        }
    }

    /// Iterations completed.
    #[cfg(test)]
    pub(super) fn iterations(&self) -> u64 {
        self.iters
    }

    /// The costs of [`Simplex::asks`], in the same order: the simplex takes its step and asks for
    /// the next points (or ends).
    ///
    /// # Panics
    /// If `costs` does not hold one cost per asked point (a caller's bug, not an input's).
    pub(super) fn tell(&mut self, costs: &[f64]) {
        assert_eq!(costs.len(), self.pending.len(), "one cost per asked point");
        let asked = std::mem::take(&mut self.pending);
        let step = std::mem::replace(&mut self.step, Step::Init);
        match step {
            Step::Init => {
                for (v, &c) in self.vertices.iter_mut().zip(costs) {
                    v.1 = c;
                }
                self.sort();
                self.begin_iteration();
            }
            Step::Reflect { x0 } => self.after_reflection(x0, (only(asked), costs[0])),
            Step::Expand { xr } => {
                let xe = (only(asked), costs[0]);
                *self.worst_mut() = if xe.1 < xr.1 { xe } else { xr };
                self.end_iteration();
            }
            Step::ContractOutside { xr_cost } => {
                let xc = (only(asked), costs[0]);
                if xc.1 <= xr_cost {
                    *self.worst_mut() = xc;
                    self.end_iteration();
                } else {
                    self.ask_shrink();
                }
            }
            Step::ContractInside => {
                let xc = (only(asked), costs[0]);
                if xc.1 < self.worst().1 {
                    *self.worst_mut() = xc;
                    self.end_iteration();
                } else {
                    self.ask_shrink();
                }
            }
            Step::Shrink => {
                for (v, (p, &c)) in self.vertices.iter_mut().skip(1).zip(asked.into_iter().zip(costs)) {
                    *v = (p, c);
                }
                self.end_iteration();
            }
            Step::Done(e) => self.step = Step::Done(e),
        }
    }

    /// argmin's `next_iter` from its reflected point on.
    fn after_reflection(&mut self, x0: Vec<f64>, xr: (Vec<f64>, f64)) {
        let n = self.vertices.len();
        let (best, second_worst, worst) =
            (self.vertices[0].1, self.vertices[n - 2].1, self.vertices[n - 1].1);
        let xr_cost = xr.1;
        if xr_cost < second_worst && xr_cost >= best {
            *self.worst_mut() = xr;
            self.end_iteration();
        } else if xr_cost < best {
            // x0 + (xr − x0)·γ
            self.pending = vec![combine(&x0, &xr.0, GAMMA)];
            self.step = Step::Expand { xr };
        } else if xr_cost >= second_worst {
            if xr_cost < worst {
                self.pending = vec![combine(&x0, &xr.0, RHO)];
                self.step = Step::ContractOutside { xr_cost };
            } else {
                self.pending = vec![combine(&x0, &self.vertices[n - 1].0, RHO)];
                self.step = Step::ContractInside;
            }
        } else {
            // argmin returns a "potential bug" error here; with NaN costs the comparisons above
            // can all fail (a NaN reflected cost). Our objective maps NaN to +∞, so this is not
            // reached; end rather than loop.
            self.step = Step::Done(Ending::MaxIters);
        }
    }

    /// Every vertex but the best moved halfway toward it, all asked at once (argmin evaluates
    /// them in this order).
    fn ask_shrink(&mut self) {
        let x0 = &self.vertices[0].0;
        self.pending = self.vertices.iter().skip(1).map(|(p, _)| combine(x0, p, SIGMA)).collect();
        self.step = Step::Shrink;
    }

    /// The iteration's sort, its count, and the checks before the next.
    fn end_iteration(&mut self) {
        self.sort();
        self.iters += 1;
        self.begin_iteration();
    }

    /// The executor's checks (converged, then the iteration cap), then the reflected point.
    fn begin_iteration(&mut self) {
        if self.converged() {
            self.step = Step::Done(Ending::Converged);
            return;
        }
        if self.iters >= self.max_iters {
            self.step = Step::Done(Ending::MaxIters);
            return;
        }
        let x0 = self.centroid();
        // x0 + (x0 − x_worst)·α
        let worst = &self.worst().0;
        let xr: Vec<f64> = x0.iter().zip(worst).map(|(a, w)| a + (a - w) * ALPHA).collect();
        self.pending = vec![xr];
        self.step = Step::Reflect { x0 };
    }

    /// The standard deviation of the costs below the tolerance, computed as argmin does.
    fn converged(&self) -> bool {
        let n = self.vertices.len() as f64;
        let c0: f64 = self.vertices.iter().map(|(_, c)| *c).sum::<f64>() / n;
        let s: f64 =
            (1.0 / (n - 1.0) * self.vertices.iter().map(|(_, c)| (*c - c0).powi(2)).sum::<f64>()).sqrt();
        s < self.sd_tolerance
    }

    /// The best vertex plus every other but the worst, scaled by 1/n.
    fn centroid(&self) -> Vec<f64> {
        let n = self.vertices.len() - 1;
        let mut sum = self.vertices[0].0.clone();
        for (p, _) in self.vertices.iter().take(n).skip(1) {
            for (s, x) in sum.iter_mut().zip(p) {
                *s += x;
            }
        }
        let scale = 1.0 / n as f64;
        sum.iter().map(|s| s * scale).collect()
    }

    fn sort(&mut self) {
        self.vertices.sort_by(|a, b| a.1.partial_cmp(&b.1).unwrap_or(std::cmp::Ordering::Equal));
    }

    fn worst(&self) -> &(Vec<f64>, f64) {
        &self.vertices[self.vertices.len() - 1]
    }

    fn worst_mut(&mut self) -> &mut (Vec<f64>, f64) {
        let last = self.vertices.len() - 1;
        &mut self.vertices[last]
    }
}

/// x0 + (x − x0)·f, elementwise (argmin's expand, contract and shrink).
fn combine(x0: &[f64], x: &[f64], f: f64) -> Vec<f64> {
    x0.iter().zip(x).map(|(a, b)| a + (b - a) * f).collect()
}

/// The single point of a one-point step.
fn only(mut asked: Vec<Vec<f64>>) -> Vec<f64> {
    asked.pop().unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use std::sync::Mutex;

    use argmin::core::{CostFunction, Error as ArgminError, Executor, State, TerminationReason};
    use argmin::solver::neldermead::NelderMead;
    use proptest::prelude::*;

    use super::*;

    /// A cost function that records every point it is asked for, in order.
    struct Recorded<F: Fn(&[f64]) -> f64> {
        f: F,
        asked: Mutex<Vec<Vec<f64>>>,
    }

    impl<F: Fn(&[f64]) -> f64> CostFunction for &Recorded<F> {
        type Param = Vec<f64>;
        type Output = f64;

        fn cost(&self, p: &Vec<f64>) -> Result<f64, ArgminError> {
            self.asked.lock().unwrap().push(p.clone());
            Ok((self.f)(p))
        }
    }

    /// argmin's run: the points it evaluated, its ending, iterations and best point.
    fn argmin_run(
        f: impl Fn(&[f64]) -> f64,
        vertices: &[Vec<f64>],
        tol: f64,
        max_iters: u64,
    ) -> (Vec<Vec<f64>>, Ending, u64) {
        let recorded = Recorded { f, asked: Mutex::new(Vec::new()) };
        let solver = NelderMead::new(vertices.to_vec()).with_sd_tolerance(tol).unwrap();
        let r = Executor::new(&recorded, solver)
            .configure(|s| s.max_iters(max_iters))
            .timer(false)
            .run()
            .unwrap();
        let ending = match r.state().get_termination_reason() {
            Some(TerminationReason::SolverConverged) => Ending::Converged,
            Some(TerminationReason::MaxItersReached) => Ending::MaxIters,
            other => panic!("unexpected ending {other:?}"),
        };
        let iters = r.state().get_iter();
        (recorded.asked.into_inner().unwrap(), ending, iters)
    }

    /// Ours, told the same function's costs batch by batch.
    fn our_run(
        f: impl Fn(&[f64]) -> f64,
        vertices: &[Vec<f64>],
        tol: f64,
        max_iters: u64,
    ) -> (Vec<Vec<f64>>, Ending, u64) {
        let mut s = Simplex::new(vertices.to_vec(), tol, max_iters);
        let mut asked = Vec::new();
        while s.ending().is_none() {
            let points = s.asks().to_vec();
            let costs: Vec<f64> = points.iter().map(|p| f(p)).collect();
            asked.extend(points);
            s.tell(&costs);
        }
        (asked, s.ending().unwrap_or(Ending::MaxIters), s.iterations())
    }

    fn bits(points: &[Vec<f64>]) -> Vec<Vec<u64>> {
        points.iter().map(|p| p.iter().map(|x| x.to_bits()).collect()).collect()
    }

    fn rosenbrock(p: &[f64]) -> f64 {
        (1.0 - p[0]).powi(2) + 100.0 * (p[1] - p[0] * p[0]).powi(2)
    }

    /// Infinite outside a disc (a failed simulation scores +∞), a bowl inside.
    fn walled(p: &[f64]) -> f64 {
        if p[0] * p[0] + p[1] * p[1] > 1.0 {
            f64::INFINITY
        } else {
            (p[0] - 0.3).powi(2) + (p[1] + 0.2).powi(2)
        }
    }

    /// Flat terraces: ties between vertices, which the stable sort must order as argmin's does.
    fn terraced(p: &[f64]) -> f64 {
        (p[0].abs() * 4.0).floor() + (p[1].abs() * 4.0).floor()
    }

    /// Rugged: the contractions often land higher than the worst vertex, which forces shrinks.
    fn rugged(p: &[f64]) -> f64 {
        (37.0 * p[0]).sin() * (23.0 * p[1]).cos() + 0.1 * (p[0] * p[0] + p[1] * p[1])
    }

    fn triangle(x: f64, y: f64, h: f64) -> Vec<Vec<f64>> {
        vec![vec![x, y], vec![x + h, y], vec![x, y + h]]
    }

    fn same(f: fn(&[f64]) -> f64, vertices: &[Vec<f64>], tol: f64, max_iters: u64) {
        let theirs = argmin_run(f, vertices, tol, max_iters);
        let ours = our_run(f, vertices, tol, max_iters);
        assert_eq!(bits(&ours.0), bits(&theirs.0), "evaluated points differ");
        assert_eq!((ours.1, ours.2), (theirs.1, theirs.2), "ending or iteration count differs");
    }

    #[test]
    fn takes_argmins_steps_on_a_valley_a_wall_and_terraces() {
        for (f, name) in [
            (rosenbrock as fn(&[f64]) -> f64, "rosenbrock"),
            (walled, "walled"),
            (terraced, "terraced"),
            (rugged, "rugged"),
        ] {
            for (tol, max_iters) in [(1e-10, 400), (1e-3, 400), (0.0, 25)] {
                let v = triangle(-0.8, 0.6, 0.4);
                let theirs = argmin_run(f, &v, tol, max_iters);
                // Every kind of step was taken somewhere in these runs (checked below), so the
                // comparison covers each branch.
                assert!(theirs.0.len() > 6, "{name}: too short a run to compare");
                same(f, &v, tol, max_iters);
            }
        }
    }

    #[test]
    fn the_compared_runs_take_every_kind_of_step() {
        // The kind of step each `tell` answered, over the runs the comparison above makes.
        let mut seen: Vec<&'static str> = Vec::new();
        for f in [rosenbrock as fn(&[f64]) -> f64, walled, terraced, rugged] {
            for tol in [1e-10, 1e-3] {
                let mut s = Simplex::new(triangle(-0.8, 0.6, 0.4), tol, 400);
                while s.ending().is_none() {
                    let kind = match s.step {
                        Step::Init => "init",
                        Step::Reflect { .. } => "reflect",
                        Step::Expand { .. } => "expand",
                        Step::ContractOutside { .. } => "outside",
                        Step::ContractInside => "inside",
                        Step::Shrink => "shrink",
                        Step::Done(_) => "done",
                    };
                    // A reflection followed by another is a reflected point kept.
                    if kind == "reflect" && seen.last() == Some(&"reflect") {
                        seen.push("kept");
                    }
                    seen.push(kind);
                    let costs: Vec<f64> = s.asks().iter().map(|p| f(p)).collect();
                    s.tell(&costs);
                }
            }
        }
        for kind in ["init", "reflect", "kept", "expand", "outside", "inside", "shrink"] {
            assert!(seen.contains(&kind), "no {kind} step in the compared runs");
        }
    }

    #[test]
    fn a_converged_initial_simplex_ends_before_any_iteration() {
        let v = triangle(5.0, 5.0, 1e-3);
        let flat = |_: &[f64]| 1.0;
        let theirs = argmin_run(flat, &v, 1e-6, 10);
        let ours = our_run(flat, &v, 1e-6, 10);
        assert_eq!((ours.1, ours.2, ours.0.len()), (Ending::Converged, 0, 3));
        assert_eq!((theirs.1, theirs.2, theirs.0.len()), (ours.1, ours.2, ours.0.len()));
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        #[test]
        fn any_start_takes_argmins_steps(x in -2.0f64..2.0, y in -2.0f64..2.0, h in 0.01f64..1.0, max_iters in 0u64..60, which in 0usize..4) {
            let f = [rosenbrock as fn(&[f64]) -> f64, walled, terraced, rugged][which];
            same(f, &triangle(x, y, h), 1e-8, max_iters);
        }
    }
}
