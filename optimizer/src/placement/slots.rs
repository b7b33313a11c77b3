//! Formation slot placement (SPEC §5): given a template shape (offsets from the leader), choose the
//! followers' slots closest to the template that keep minimum separation, stay within a maximum
//! range of the leader, outside keep-out regions and within altitude bounds.
//!
//! # Formulation
//!
//! Variables are the slots relative to the leader, `yᵢ = xᵢ − p_L` (m), so the objective
//! `Σ‖yᵢ − oᵢ‖²` (m²) stays well conditioned wherever the leader is. Constraints:
//! - **separation**, linearised about the template directions: for each pair whose template points
//!   are closer than `neighbourhood`, `nᵢⱼᵀ(yᵢ − yⱼ) ≥ d_min` with `nᵢⱼ = (oᵢ − oⱼ)/‖oᵢ − oⱼ‖`. Since
//!   `nᵀv ≤ ‖v‖` this is conservative (it implies `‖yᵢ − yⱼ‖ ≥ d_min`) and keeps the problem convex,
//!   at the price of fixing the pair's side: slots cannot swap. Pairs farther apart in the template
//!   get no row (the problem stays sparse); the result reports the true minimum separation over
//!   all pairs so a too-small neighbourhood shows.
//! - **range**: `‖yᵢ‖ ≤ max_range`, one second-order cone per follower;
//! - **keep-out**: each half-space `aᵀx ≤ c` (the keep-out region is its complement) for every slot;
//! - **altitude**: `z_min ≤ x_z ≤ z_max`.
//!
//! Active-constraint indices: separation by position in [`SlotPlacement::pairs`]; range by
//! follower; keep-out by `follower · n_halfspaces + halfspace`; altitude `2·follower` (lower) and
//! `2·follower + 1` (upper).
//!
//! ## References
//! - Boyd, Vandenberghe, *Convex Optimization*, CUP 2004, §4.4.2 (SOCP) and §8.5 (linear
//!   separation as a convex restriction).
//! - Alonso-Mora, Baker, Rus, "Multi-robot formation control and object transport in dynamic
//!   environments via constrained optimization", IJRR 36(9), 2017.

use serde::{Deserialize, Serialize};
use swarmgear_model::Vec3;

use super::{HalfSpace, PlacementError, PlacementOutcome, SolverSettings, check_positive};

mod working;

/// Settings of slot placement: plain data, validated by [`SlotSettings::validate`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SlotSettings {
    /// Minimum separation between slots, m. Default 0.4 (the safety filter's default `d_min` plus
    /// its tracking margin).
    pub d_min: f64,
    /// Pairs whose template points are closer than this get a separation row, m. Must exceed `d_min`;
    /// pairs farther apart are assumed to stay apart. Default 2.0.
    pub neighbourhood: f64,
    /// Maximum distance of a slot from the leader, m; `None` disables the range cone. Default
    /// `Some(5.0)`.
    pub max_range: Option<f64>,
    /// Altitude bounds `[z_min, z_max]` in the world frame, m; `None` disables them. Default `None`.
    pub altitude: Option<[f64; 2]>,
    /// Half-spaces every slot must satisfy (keep-out regions are their complements). Default none.
    pub keep_out: Vec<HalfSpace>,
    /// Interior-point settings. Default [`SolverSettings::default`].
    pub solver: SolverSettings,
}

/// Solved slot placement.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SlotPlacement {
    /// Slot of each follower in the world frame, m.
    pub slots: Vec<Vec3>,
    /// The pairs that got a separation row, in row order (the `index` of separation constraints).
    pub pairs: Vec<(usize, usize)>,
    /// The smallest distance between any two slots, m (over all pairs, not only `pairs`).
    pub min_separation: f64,
    /// The largest distance of a slot from the leader, m.
    pub max_range: f64,
}

impl Default for SlotSettings {
    fn default() -> Self {
        Self {
            d_min: 0.4,
            neighbourhood: 2.0,
            max_range: Some(5.0),
            altitude: None,
            keep_out: Vec::new(),
            solver: SolverSettings::default(),
        }
    }
}

impl SlotSettings {
    /// Check every field is in range.
    pub fn validate(&self) -> Result<(), PlacementError> {
        check_positive("d_min", self.d_min)?;
        check_positive("neighbourhood", self.neighbourhood)?;
        if self.neighbourhood <= self.d_min {
            return Err(PlacementError::OutOfRange {
                what: "neighbourhood",
                value: self.neighbourhood,
                expected: "> d_min",
            });
        }
        if let Some(r) = self.max_range {
            check_positive("max_range", r)?;
        }
        if let Some([lo, hi]) = self.altitude {
            if !(lo.is_finite() && hi.is_finite()) {
                return Err(PlacementError::NonFinite { what: "altitude bounds".into() });
            }
            if lo > hi {
                return Err(PlacementError::OutOfRange {
                    what: "altitude z_min",
                    value: lo,
                    expected: "≤ z_max",
                });
            }
        }
        for (k, h) in self.keep_out.iter().enumerate() {
            h.normalised("keep-out half-space", k)?;
        }
        self.solver.validate()
    }
}

/// How [`place_slots_with`] solves the placement QP.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum SlotStrategy {
    /// Working sets (the default): the rows the template violates first, then those the result
    /// violates, until none is; the full problem on infeasibility.
    #[default]
    WorkingSet,
    /// Every row in one QP: the reference the working set is measured against.
    Full,
}

/// Place one slot per template offset around the leader.
///
/// `template[i]` is follower i's desired offset from `leader`, m (world frame). Returns the
/// outcome; bad input (NaN, empty template, coincident neighbouring template points, invalid
/// settings) is an error.
pub fn place_slots(
    leader: Vec3,
    template: &[Vec3],
    settings: &SlotSettings,
) -> Result<PlacementOutcome<SlotPlacement>, PlacementError> {
    place_slots_with(leader, template, settings, SlotStrategy::WorkingSet)
}

/// [`place_slots`] with a chosen [`SlotStrategy`] (the same solution either way, to solver
/// tolerance).
pub fn place_slots_with(
    leader: Vec3,
    template: &[Vec3],
    settings: &SlotSettings,
    strategy: SlotStrategy,
) -> Result<PlacementOutcome<SlotPlacement>, PlacementError> {
    settings.validate()?;
    if template.is_empty() {
        return Err(PlacementError::Empty { what: "template" });
    }
    if !leader.iter().all(|v| v.is_finite()) {
        return Err(PlacementError::NonFinite { what: "leader position".into() });
    }
    if let Some(i) = template.iter().position(|o| !o.iter().all(|v| v.is_finite())) {
        return Err(PlacementError::NonFinite { what: format!("template[{i}]") });
    }
    let pairs = neighbour_pairs(template, settings.neighbourhood)?;
    let halfspaces: Vec<([f64; 3], f64)> = settings
        .keep_out
        .iter()
        .enumerate()
        .map(|(k, h)| h.normalised("keep-out half-space", k))
        .collect::<Result<_, _>>()?;
    let rows = working::Rows::new(leader, template, settings, &pairs, &halfspaces);
    let outcome = match strategy {
        SlotStrategy::WorkingSet => rows.solve()?,
        SlotStrategy::Full => rows.solve_full()?,
    };
    Ok(match outcome {
        PlacementOutcome::Solved(s) => {
            let slots: Vec<Vec3> =
                s.solution.chunks_exact(3).map(|c| leader + Vec3::new(c[0], c[1], c[2])).collect();
            let max_range = slots.iter().map(|p| (p - leader).norm()).fold(0.0, f64::max);
            let placement = SlotPlacement { min_separation: min_separation(&slots), max_range, slots, pairs };
            PlacementOutcome::Solved(super::Solved {
                solution: placement,
                objective: s.objective.max(0.0),
                active: s.active,
                iterations: s.iterations,
                reduced_accuracy: s.reduced_accuracy,
            })
        }
        PlacementOutcome::Infeasible { constraint_sets } => PlacementOutcome::Infeasible { constraint_sets },
        PlacementOutcome::NotConverged { iterations, reason } => {
            PlacementOutcome::NotConverged { iterations, reason }
        }
    })
}

/// Separation rows a slot placement builds at most: [`SEPARATION_ROWS_PER_SLOT`] per slot, and
/// never fewer than [`MIN_SEPARATION_ROW_LIMIT`].
pub fn separation_row_limit(slots: usize) -> usize {
    SEPARATION_ROWS_PER_SLOT.saturating_mul(slots).max(MIN_SEPARATION_ROW_LIMIT)
}

/// A spread-out template has a few pairs per slot inside its neighbourhood (a plane grid at a
/// quarter of the neighbourhood about 25, a 3-D grid about 130), while one packed inside its
/// neighbourhood has n/2 per slot, and the QP's cost then grows much faster than its rows
/// (measured, all pairs of a 0.6 m circle: 300 slots, 45 000 rows, 2 s; 1 000 slots, 500 000
/// rows, 157 s and 1.1 GB to be found infeasible; 10 000 slots passed 14 GB before they were
/// stopped).
pub const SEPARATION_ROWS_PER_SLOT: usize = 256;

/// The row limit of small templates, whose packed worst case is still quick (see above).
pub const MIN_SEPARATION_ROW_LIMIT: usize = 100_000;

/// Pairs closer than `radius` in the template, by sort-and-sweep along x (O(n log n + pairs)); an
/// error past [`separation_row_limit`] (found without building more pairs than that).
fn neighbour_pairs(template: &[Vec3], radius: f64) -> Result<Vec<(usize, usize)>, PlacementError> {
    let mut order: Vec<usize> = (0..template.len()).collect();
    order.sort_by(|&a, &b| template[a].x.total_cmp(&template[b].x));
    let limit = separation_row_limit(template.len());
    let mut pairs = Vec::new();
    for (k, &a) in order.iter().enumerate() {
        for &b in &order[k + 1..] {
            if template[b].x - template[a].x >= radius {
                break;
            }
            let d = (template[a] - template[b]).norm();
            if d < radius {
                if d < 1e-9 {
                    return Err(PlacementError::Coincident {
                        what: "template slots",
                        i: a.min(b),
                        j: a.max(b),
                    });
                }
                if pairs.len() == limit {
                    return Err(PlacementError::TooManyPairs { limit, neighbourhood: radius });
                }
                pairs.push((a.min(b), a.max(b)));
            }
        }
    }
    pairs.sort_unstable();
    Ok(pairs)
}

fn min_separation(points: &[Vec3]) -> f64 {
    let mut best = f64::INFINITY;
    for (i, p) in points.iter().enumerate() {
        for q in &points[i + 1..] {
            best = best.min((p - q).norm());
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::placement::ConstraintSet;
    use proptest::prelude::*;

    fn solved(out: PlacementOutcome<SlotPlacement>) -> super::super::Solved<SlotPlacement> {
        match out {
            PlacementOutcome::Solved(s) => s,
            other => panic!("not solved: {other:?}"),
        }
    }

    #[test]
    fn a_template_packed_inside_its_neighbourhood_is_refused_before_the_qp_is_built() {
        // n slots on a 0.6 m circle are all within the default 2 m of each other: n(n − 1)/2 pairs.
        let circle = |n: usize| -> Vec<Vec3> {
            (0..n)
                .map(|i| {
                    let a = std::f64::consts::TAU * i as f64 / n as f64;
                    Vec3::new(0.6 * a.cos(), 0.6 * a.sin(), 0.0)
                })
                .collect()
        };
        // The limit is 256 rows per slot past 390 slots: 513 slots make 131 328 pairs, exactly
        // their limit; 514 make 131 841, past their 131 584.
        assert_eq!(separation_row_limit(513), 131_328);
        assert_eq!(neighbour_pairs(&circle(513), 2.0).map(|p| p.len()), Ok(131_328));
        let err = place_slots(Vec3::zeros(), &circle(514), &SlotSettings::default()).unwrap_err();
        assert_eq!(err, PlacementError::TooManyPairs { limit: 131_584, neighbourhood: 2.0 });
        // Small templates keep 100 000 rows however packed (300 slots: 44 850 pairs).
        assert_eq!(separation_row_limit(300), MIN_SEPARATION_ROW_LIMIT);
        assert_eq!(neighbour_pairs(&circle(300), 2.0).map(|p| p.len()), Ok(44_850));
        // A spread template of 10 000 slots is not refused: a plane grid at 0.5 m, a quarter of
        // the neighbourhood, has about 24 pairs per slot.
        let grid: Vec<Vec3> =
            (0..10_000).map(|i| Vec3::new((i % 100) as f64 * 0.5, (i / 100) as f64 * 0.5, 0.0)).collect();
        let pairs = neighbour_pairs(&grid, 2.0).expect("spread grid").len();
        assert!((200_000..250_000).contains(&pairs), "{pairs}");
        assert!(err.to_string().contains("shrink `neighbourhood`"), "{err}");
        // The same slots with a neighbourhood that only joins near slots are no longer refused.
        assert!(neighbour_pairs(&circle(448), 0.05).is_ok());
    }

    #[test]
    fn two_close_followers_are_pushed_apart_symmetrically() {
        // Template ±0.1 m on x, d_min 0.5: by symmetry the slots are ±0.25 m; the objective is
        // 2·0.15² = 0.045 m²; stationarity 2(0.25 − 0.1) = μ gives the multiplier μ = 0.3.
        let leader = Vec3::new(3.0, -2.0, 1.0);
        let template = [Vec3::new(0.1, 0.0, 0.0), Vec3::new(-0.1, 0.0, 0.0)];
        let settings = SlotSettings { d_min: 0.5, ..Default::default() };
        let s = solved(place_slots(leader, &template, &settings).unwrap());
        assert!((s.solution.slots[0] - (leader + Vec3::new(0.25, 0.0, 0.0))).norm() < 1e-6);
        assert!((s.solution.slots[1] - (leader + Vec3::new(-0.25, 0.0, 0.0))).norm() < 1e-6);
        assert!((s.objective - 0.045).abs() < 1e-7);
        assert!((s.solution.min_separation - 0.5).abs() < 1e-6);
        assert_eq!(s.solution.pairs, vec![(0, 1)]);
        assert_eq!(s.active.len(), 1);
        assert_eq!((s.active[0].set, s.active[0].index), (ConstraintSet::Separation, 0));
        assert!((s.active[0].multiplier - 0.3).abs() < 1e-5);
    }

    #[test]
    fn slot_pulled_inside_range_cone_and_under_ceiling() {
        // Template (2, 0, 2), range 1.5, ceiling 1: both active, so z = 1, x = sqrt(1.5² − 1) =
        // 1.1180. KKT: 2(y − o) + z₀·y/R + μ·e_z = 0 gives z₀ = 1.764·1.5/1.118 = 2.3666 and
        // μ = 2 − z₀/1.5 = 0.4223.
        let template = [Vec3::new(2.0, 0.0, 2.0)];
        let settings =
            SlotSettings { max_range: Some(1.5), altitude: Some([-10.0, 1.0]), ..Default::default() };
        let s = solved(place_slots(Vec3::zeros(), &template, &settings).unwrap());
        let x = 1.25_f64.sqrt();
        assert!((s.solution.slots[0] - Vec3::new(x, 0.0, 1.0)).norm() < 1e-6);
        assert!((s.objective - ((2.0 - x).powi(2) + 1.0)).abs() < 1e-6);
        let mult = |set| s.active.iter().find(|c| c.set == set).map(|c| (c.index, c.multiplier));
        let (ri, rm) = mult(ConstraintSet::Range).unwrap();
        assert_eq!(ri, 0);
        assert!((rm - 2.0 * (2.0 - x) * 1.5 / x).abs() < 1e-4, "{rm}");
        let (ai, am) = mult(ConstraintSet::Altitude).unwrap();
        assert_eq!(ai, 1);
        assert!((am - (2.0 - 2.0 * (2.0 - x) / x)).abs() < 1e-4, "{am}");
    }

    #[test]
    fn keep_out_projects_onto_its_plane() {
        // Keep x ≤ 0.5 relative to the world; leader at x = 0.2, template offset x = 1 → slot x = 0.5.
        let leader = Vec3::new(0.2, 0.0, 1.0);
        let settings =
            SlotSettings { keep_out: vec![HalfSpace::new([2.0, 0.0, 0.0], 1.0)], ..Default::default() };
        let s = solved(place_slots(leader, &[Vec3::new(1.0, 0.3, 0.0)], &settings).unwrap());
        assert!((s.solution.slots[0] - Vec3::new(0.5, 0.3, 1.0)).norm() < 1e-6);
        assert_eq!(s.active[0].set, ConstraintSet::KeepOut);
    }

    #[test]
    fn range_below_floor_is_infeasible_naming_both_sets() {
        let settings = SlotSettings {
            max_range: Some(0.5),
            altitude: Some([1.0, 3.0]),
            keep_out: vec![HalfSpace::new([1.0, 0.0, 0.0], 10.0)],
            ..Default::default()
        };
        let out = place_slots(Vec3::zeros(), &[Vec3::new(0.0, 0.0, 1.0)], &settings).unwrap();
        assert_eq!(
            out,
            PlacementOutcome::Infeasible {
                constraint_sets: vec![ConstraintSet::Range, ConstraintSet::Altitude]
            }
        );
    }

    #[test]
    fn bad_input_is_rejected() {
        let s = SlotSettings::default();
        assert_eq!(place_slots(Vec3::zeros(), &[], &s), Err(PlacementError::Empty { what: "template" }));
        assert!(matches!(
            place_slots(Vec3::zeros(), &[Vec3::new(f64::NAN, 0.0, 0.0)], &s),
            Err(PlacementError::NonFinite { .. })
        ));
        assert!(matches!(
            place_slots(Vec3::zeros(), &[Vec3::x(), Vec3::x()], &s),
            Err(PlacementError::Coincident { i: 0, j: 1, .. })
        ));
        let bad = SlotSettings { altitude: Some([2.0, 1.0]), ..Default::default() };
        assert!(place_slots(Vec3::zeros(), &[Vec3::x()], &bad).is_err());
        let bad = SlotSettings { neighbourhood: 0.1, ..Default::default() };
        assert!(place_slots(Vec3::zeros(), &[Vec3::x()], &bad).is_err());
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(32))]
        #[test]
        fn solutions_satisfy_separation_and_range(
            pts in prop::collection::vec((-1.5f64..1.5, -1.5f64..1.5, -0.3f64..0.3), 2..8)
        ) {
            let template: Vec<Vec3> = pts.iter().map(|&(x, y, z)| Vec3::new(x, y, z)).collect();
            prop_assume!(neighbour_pairs(&template, 0.05).is_ok_and(|p| p.is_empty()));
            // Without the range cone scaling the template up is always feasible.
            let free = SlotSettings { d_min: 0.4, neighbourhood: 10.0, max_range: None, ..Default::default() };
            let s = solved(place_slots(Vec3::zeros(), &template, &free).unwrap());
            prop_assert!(s.solution.min_separation >= 0.4 - 1e-6);
            let capped = SlotSettings { max_range: Some(3.0), ..free };
            match place_slots(Vec3::zeros(), &template, &capped).unwrap() {
                PlacementOutcome::Solved(s) => {
                    prop_assert!(s.solution.min_separation >= 0.4 - 1e-6);
                    prop_assert!(s.solution.max_range <= 3.0 + 1e-6);
                }
                PlacementOutcome::Infeasible { constraint_sets } => {
                    prop_assert_eq!(constraint_sets, vec![ConstraintSet::Separation, ConstraintSet::Range]);
                }
                other => prop_assert!(false, "{:?}", other),
            }
        }
    }
}
