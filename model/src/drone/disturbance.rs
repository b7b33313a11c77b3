//! A first-order Gauss–Markov (AR(1)) position disturbance per axis, seeded: what a calibration
//! leaves unexplained, with its correlation time, rather than white noise.
//!
//! Per axis d_{k+1} = φ d_k + σ √(1 − φ²) ε_k with φ = exp(−Δt/τ_c) and ε_k standard normal: the
//! exact discretisation of the Ornstein–Uhlenbeck process with stationary standard deviation σ and
//! correlation time τ_c, so the statistics do not depend on the step. The state starts from the
//! stationary distribution. Draws go follower by follower, x, y, z.
//!
//! ## References
//! - A. Gelb (ed.), *Applied Optimal Estimation* (1974), §3.8 (first-order Gauss–Markov process).

use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

use super::DroneError;

/// Disturbance parameters per axis (plain data).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct GaussMarkovParams {
    /// Stationary standard deviation per axis, m (≥ 0).
    pub sigma_m: [f64; 3],
    /// Correlation time per axis, s (> 0).
    pub correlation_time_s: [f64; 3],
}

impl GaussMarkovParams {
    /// Check finiteness and ranges.
    pub fn validate(&self) -> Result<(), DroneError> {
        for (&s, &t) in self.sigma_m.iter().zip(&self.correlation_time_s) {
            if !s.is_finite() {
                return Err(DroneError::NonFinite { name: "disturbance.sigma_m", value: s });
            }
            if s < 0.0 {
                return Err(DroneError::OutOfRange {
                    name: "disturbance.sigma_m",
                    value: s,
                    requirement: ">= 0",
                });
            }
            if !t.is_finite() {
                return Err(DroneError::NonFinite { name: "disturbance.correlation_time_s", value: t });
            }
            if t <= 0.0 {
                return Err(DroneError::OutOfRange {
                    name: "disturbance.correlation_time_s",
                    value: t,
                    requirement: "> 0",
                });
            }
        }
        Ok(())
    }
}

/// The disturbance of a fleet, stepped at a fixed period.
#[derive(Debug, Clone)]
pub struct GaussMarkov {
    phi: [f64; 3],
    /// σ √(1 − φ²) per axis.
    gain: [f64; 3],
    state: Vec<[f64; 3]>,
}

impl GaussMarkov {
    /// `n` drones' disturbances for period `dt`, drawn from the stationary distribution.
    pub fn new<R: Rng + ?Sized>(
        params: &GaussMarkovParams,
        dt: f64,
        n: usize,
        rng: &mut R,
    ) -> Result<Self, DroneError> {
        params.validate()?;
        if !(dt.is_finite() && dt > 0.0) {
            return Err(DroneError::InvalidPeriod { dt });
        }
        let phi = std::array::from_fn(|a| (-dt / params.correlation_time_s[a]).exp());
        let gain = std::array::from_fn(|a: usize| params.sigma_m[a] * (1.0 - phi[a] * phi[a]).sqrt());
        let state = (0..n)
            .map(|_| {
                std::array::from_fn(|a| {
                    let z: f64 = StandardNormal.sample(rng);
                    params.sigma_m[a] * z
                })
            })
            .collect();
        Ok(Self { phi, gain, state })
    }

    /// Advance every drone's disturbance by one period.
    pub fn step<R: Rng + ?Sized>(&mut self, rng: &mut R) {
        for d in &mut self.state {
            for ((v, phi), gain) in d.iter_mut().zip(self.phi).zip(self.gain) {
                let z: f64 = StandardNormal.sample(rng);
                *v = phi * *v + gain * z;
            }
        }
    }

    /// Drone i's current disturbance, m.
    pub fn value(&self, i: usize) -> [f64; 3] {
        self.state[i]
    }

    /// Every drone's current disturbance, m.
    pub fn values(&self) -> &[[f64; 3]] {
        &self.state
    }

    /// Number of drones.
    pub fn len(&self) -> usize {
        self.state.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.state.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn stationary_spread_and_correlation_match_the_parameters() {
        let p = GaussMarkovParams { sigma_m: [0.02, 0.01, 0.005], correlation_time_s: [0.5, 2.0, 0.1] };
        let dt = 0.02;
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut g = GaussMarkov::new(&p, dt, 1, &mut rng).unwrap();
        let n = 400_000;
        let mut xs: Vec<[f64; 3]> = Vec::with_capacity(n);
        for _ in 0..n {
            g.step(&mut rng);
            xs.push(g.value(0));
        }
        for a in 0..3 {
            let var = xs.iter().map(|x| x[a] * x[a]).sum::<f64>() / n as f64;
            let lag = xs.windows(2).map(|w| w[0][a] * w[1][a]).sum::<f64>() / (n - 1) as f64;
            let want_phi = (-dt / p.correlation_time_s[a]).exp();
            // Sampling error of the variance of an AR(1) series: ≈ √(2(1 + φ²)/((1 − φ²)n)).
            assert!((var.sqrt() / p.sigma_m[a] - 1.0).abs() < 0.03, "axis {a}: σ {}", var.sqrt());
            assert!((lag / var - want_phi).abs() < 0.01, "axis {a}: ρ {} vs {want_phi}", lag / var);
        }
    }

    #[test]
    fn seeded_and_validated() {
        let p = GaussMarkovParams { sigma_m: [0.01; 3], correlation_time_s: [1.0; 3] };
        let run = |seed| {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let mut g = GaussMarkov::new(&p, 0.025, 2, &mut rng).unwrap();
            g.step(&mut rng);
            (g.value(0), g.value(1))
        };
        assert_eq!(run(3), run(3));
        assert_ne!(run(3), run(4));
        let bad = GaussMarkovParams { correlation_time_s: [1.0, 0.0, 1.0], ..p };
        assert!(matches!(bad.validate(), Err(DroneError::OutOfRange { .. })));
        let bad = GaussMarkovParams { sigma_m: [f64::NAN, 0.0, 0.0], ..p };
        assert!(matches!(bad.validate(), Err(DroneError::NonFinite { .. })));
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        assert!(matches!(GaussMarkov::new(&p, 0.0, 1, &mut rng), Err(DroneError::InvalidPeriod { .. })));
    }
}
