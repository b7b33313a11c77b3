//! Scenario fixtures shared by the tests, the criterion bench and `swarmgear bench`: for the
//! safety filter, followers whose nominal setpoints ramp from a start to a goal and a setpoint-only
//! closed loop that times the filter over a whole flight; for slot placement, a jittered grid
//! template of any size.

use std::time::{Duration, Instant};

use swarmgear_model::Vec3;
use swarmgear_model::command_filter::{CommandFilter, FilterContext, FilterError};

use super::SlotSettings;

/// Followers flying straight from `starts` to `goals` in `duration` seconds (then hovering).
#[derive(Debug, Clone, PartialEq)]
pub struct FilterScenario {
    /// Start of each follower, m.
    pub starts: Vec<Vec3>,
    /// Goal of each follower, m.
    pub goals: Vec<Vec3>,
    /// Time to reach the goals, s.
    pub duration: f64,
}

/// What a timed flight measured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Flight {
    /// Control steps flown.
    pub steps: usize,
    /// Time spent inside the filter, summed over the steps.
    pub filter_time: Duration,
    /// Smallest distance between two filtered setpoints over the flight, m.
    pub min_separation: f64,
}

impl FilterScenario {
    /// Follower `i`'s nominal setpoint at time `t`, s.
    pub fn nominal(&self, t: f64, i: usize) -> Vec3 {
        let f = (t / self.duration).clamp(0.0, 1.0);
        self.starts[i] + (self.goals[i] - self.starts[i]) * f
    }

    /// A grid of `n` followers at 1 m pitch flying a 4 m line along x in 8 s (0.5 m/s): the
    /// nominal steps are safe, so this measures what the filter costs when it changes nothing.
    pub fn formation_line(n: usize) -> Self {
        let starts = grid(n, 1.0, 0.0);
        let goals = starts.iter().map(|p| p + Vec3::new(4.0, 0.0, 0.0)).collect();
        Self { starts, goals, duration: 8.0 }
    }

    /// Two columns 3 m apart, rows 1 m apart, flying through each other head-on (the right column
    /// 2 cm off the left one's lines so the pairs can pass each other).
    pub fn crossing(n: usize) -> Self {
        let left = n.div_ceil(2);
        let starts: Vec<Vec3> = (0..n)
            .map(|k| {
                if k < left {
                    Vec3::new(-1.5, k as f64, 1.0)
                } else {
                    Vec3::new(1.5, (k - left) as f64 + 0.02, 1.0)
                }
            })
            .collect();
        let goals = starts.iter().map(|p| Vec3::new(-p.x, p.y, p.z)).collect();
        Self { starts, goals, duration: 4.0 }
    }

    /// A grid of 1.2 m pitch (an even number of columns) whose followers swap places with their
    /// x-neighbour, 2k with 2k + 1, in 3 s; an odd last follower hovers.
    pub fn swap(n: usize) -> Self {
        let cols = 2 * ((n as f64).sqrt() / 2.0).ceil().max(1.0) as usize;
        let starts: Vec<Vec3> = (0..n)
            .map(|k| Vec3::new(1.2 * (k % cols) as f64, 1.2 * (k / cols) as f64 + 0.01 * (k % 2) as f64, 1.0))
            .collect();
        let goals = (0..n).map(|k| if (k ^ 1) < n { starts[k ^ 1] } else { starts[k] }).collect();
        Self { starts, goals, duration: 3.0 }
    }

    /// A grid of 1 m pitch pulled into one point near its centre in 2 s: the speed bound and
    /// every neighbour pair bind, and the followers jam into one cluster.
    pub fn converging(n: usize) -> Self {
        let starts = grid(n, 1.0, 0.0);
        let cols = (n as f64).sqrt().ceil();
        let c = (cols - 1.0) / 2.0;
        let goals = vec![Vec3::new(c + 0.05, c - 0.03, 1.0); n];
        Self { starts, goals, duration: 2.0 }
    }

    /// Fly `steps` control steps of `dt` seconds with the setpoints themselves as the state (each
    /// step's filtered setpoints are the next step's previous ones); the leader hovers 50 m above.
    pub fn fly(&self, filter: &mut dyn CommandFilter, dt: f64, steps: usize) -> Result<Flight, FilterError> {
        let n = self.starts.len();
        let mut prev = self.starts.clone();
        let mut setpoints = prev.clone();
        let mut filter_time = Duration::ZERO;
        let mut min_separation = f64::INFINITY;
        for k in 0..steps {
            let t = k as f64 * dt;
            for (i, s) in setpoints.iter_mut().enumerate() {
                *s = self.nominal(t + dt, i);
            }
            let ctx = FilterContext {
                t,
                dt,
                leader_position: Vec3::new(0.0, 0.0, 50.0),
                positions: &prev,
                velocities: &prev,
                previous_setpoints: &prev,
            };
            let t0 = Instant::now();
            filter.filter(&ctx, &mut setpoints)?;
            filter_time += t0.elapsed();
            if n <= 200 {
                min_separation = min_separation.min(brute_min_distance(&setpoints));
            }
            std::mem::swap(&mut prev, &mut setpoints);
        }
        Ok(Flight { steps, filter_time, min_separation })
    }
}

/// `n` points on a square-ish grid of `pitch` metres at 1 m altitude, `jitter` m of deterministic
/// y-offset on odd points.
fn grid(n: usize, pitch: f64, jitter: f64) -> Vec<Vec3> {
    let cols = (n as f64).sqrt().ceil().max(1.0) as usize;
    (0..n)
        .map(|k| {
            Vec3::new(pitch * (k % cols) as f64, pitch * (k / cols) as f64 + jitter * (k % 2) as f64, 1.0)
        })
        .collect()
}

/// The smallest pairwise distance by brute force (independent of the filter's cell list), m.
pub fn brute_min_distance(points: &[Vec3]) -> f64 {
    let mut best = f64::INFINITY;
    for (i, p) in points.iter().enumerate() {
        for q in &points[i + 1..] {
            best = best.min((p - q).norm());
        }
    }
    best
}

/// A template of `n` followers on a jittered grid of 0.5 m pitch centred on the leader, asked to
/// keep 0.6 m apart (neighbourhood 1.2 m) within a range that grows with the grid (4.5 m up to 100
/// followers, × √(n/100) above) and between 0.5 and 3 m altitude: most neighbour rows and the
/// outer range cones bind. At 100 followers this is the criterion bench's `slots_100`.
pub fn slot_grid(n: usize) -> (Vec<Vec3>, SlotSettings) {
    let cols = (n as f64).sqrt().ceil().max(1.0) as usize;
    let half = (cols as f64 - 1.0) / 2.0;
    let template = (0..n)
        .map(|k| {
            let (i, j) = ((k / cols) as f64, (k % cols) as f64);
            let jitter = ((k * 37 % 11) as f64 - 5.0) * 0.01;
            Vec3::new(0.5 * (i - half) + jitter, 0.5 * (j - half) - jitter, 0.3 * jitter)
        })
        .collect();
    let settings = SlotSettings {
        d_min: 0.6,
        neighbourhood: 1.2,
        max_range: Some(4.5 * (n as f64 / 100.0).sqrt().max(1.0)),
        altitude: Some([0.5, 3.0]),
        ..Default::default()
    };
    (template, settings)
}
