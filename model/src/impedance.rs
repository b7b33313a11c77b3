//! Virtual impedance links (SPEC §3): the mass-spring-damper that displaces each follower's setpoint
//! from its anchor, its exact zero-order-hold discretisation, and the networked (grounded
//! Laplacian) dynamics with their modal analysis.
//!
//! Per axis: M Δẍ + D Δẋ + K Δx = K_v·v_leader(t). The state is (Δx, Δẋ); the input (the force) is
//! held constant over each control period (zero-order hold).
//!
//! ## References
//! - SPEC §3 "Discretisation" (Resolved): A_d = exp(A T), B_d = A⁻¹(A_d − I) B; the paper's closed
//!   form (eqs. 4–6) is that result only at ζ = 1, with a = D/M, b = K/M.
//! - Tsykunov et al., "SwarmTouch", 2019; Hogan, "Impedance control", 1984.

use nalgebra::{DMatrix, Matrix2, Vector2};

use crate::topology::Topology;

/// The impedance of one virtual link. Only K/M, D/M and K_v/M shape the response: M is a gauge.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ImpedanceParams {
    /// Virtual mass M, kg. Default 1.9 (the paper's set).
    pub m: f64,
    /// Damping D, N·s/m. Default 12.6 (the paper's set).
    pub d: f64,
    /// Stiffness K, N/m. Default 20.88 (the paper's set).
    pub k: f64,
    /// Force per unit leader speed K_v, N·s/m. Default −12.0, the SwarmTouch flight code's value
    /// (the paper does not give its K_v); negative makes the followers trail the leader.
    pub kv: f64,
}

/// Invalid impedance input.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ImpedanceError {
    /// A parameter is NaN or infinite.
    #[error("impedance parameter {name} is not finite ({value})")]
    NonFinite { name: &'static str, value: f64 },
    /// M, K must be > 0 and D ≥ 0.
    #[error("impedance parameter {name} = {} is out of range ({requirement})", crate::shown::shown(.value))]
    OutOfRange { name: &'static str, value: f64, requirement: &'static str },
    /// The discretisation period must be finite and > 0.
    #[error("discretisation period {dt} s must be finite and > 0")]
    InvalidPeriod { dt: f64 },
    /// The paper's closed form was asked for a link that is not critically damped.
    #[error("the closed form needs ζ = 1, got ζ = {zeta} (tolerance {tolerance})")]
    NotCriticallyDamped { zeta: f64, tolerance: f64 },
    /// The topology's modes could not be computed.
    #[error(transparent)]
    Topology(#[from] crate::topology::TopologyError),
}

/// A discrete-time 2-state system x_{k+1} = A_d x_k + B_d u_k (u held over the period).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Discretization {
    /// State transition over one period.
    pub ad: Matrix2<f64>,
    /// Input column over one period.
    pub bd: Vector2<f64>,
    /// The period, s.
    pub dt: f64,
}

/// One mode of the networked impedance dynamics: an eigenvalue λ of L_g and the resulting link.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mode {
    /// Eigenvalue λ_k of the grounded Laplacian.
    pub lambda: f64,
    /// Natural frequency ω_k = sqrt(λ_k K/M), rad/s.
    pub omega: f64,
    /// Damping ratio ζ_k = ζ·sqrt(λ_k).
    pub zeta: f64,
    /// Projection (Uᵀb)_k of the leader-link vector onto the mode: how strongly the leader's force
    /// drives it.
    pub input_gain: f64,
}

/// The networked impedance dynamics M Δẍ + D L_g Δẋ + K L_g Δx = K_v v_leader b, decoupled into
/// modes z = Uᵀ Δx, each discretised exactly. Exact for any topology; O(n²) per step.
#[derive(Debug, Clone)]
pub struct NetworkModel {
    params: ImpedanceParams,
    modes: Vec<Mode>,
    /// Eigenvectors of L_g (columns), n × n.
    eigenvectors: DMatrix<f64>,
    /// Per-mode exact discretisation, input = K_v·v_leader.
    discrete: Vec<Discretization>,
}

impl Default for ImpedanceParams {
    fn default() -> Self {
        Self { m: 1.9, d: 12.6, k: 20.88, kv: -12.0 }
    }
}

impl ImpedanceParams {
    /// The paper's chosen set M = 1.9, D = 12.6, K = 20.88 with the given K_v.
    pub fn paper(kv: f64) -> Self {
        Self { kv, ..Self::default() }
    }

    /// The critically damped link: D = 2·sqrt(M K).
    pub fn critically_damped(m: f64, k: f64, kv: f64) -> Result<Self, ImpedanceError> {
        let p = Self { m, d: 0.0, k, kv };
        p.validate()?;
        let p = Self { d: 2.0 * (m * k).sqrt(), ..p };
        p.validate()?;
        Ok(p)
    }

    /// Check finiteness and ranges (M > 0, K > 0, D ≥ 0, K_v finite).
    pub fn validate(&self) -> Result<(), ImpedanceError> {
        for (name, value) in [("m", self.m), ("d", self.d), ("k", self.k), ("kv", self.kv)] {
            if !value.is_finite() {
                return Err(ImpedanceError::NonFinite { name, value });
            }
        }
        if self.m <= 0.0 {
            return Err(ImpedanceError::OutOfRange { name: "m", value: self.m, requirement: "> 0" });
        }
        if self.k <= 0.0 {
            return Err(ImpedanceError::OutOfRange { name: "k", value: self.k, requirement: "> 0" });
        }
        if self.d < 0.0 {
            return Err(ImpedanceError::OutOfRange { name: "d", value: self.d, requirement: ">= 0" });
        }
        Ok(())
    }

    /// Natural frequency ω_n = sqrt(K/M), rad/s.
    pub fn omega_n(&self) -> f64 {
        (self.k / self.m).sqrt()
    }

    /// Damping ratio ζ = D / (2 sqrt(M K)).
    pub fn zeta(&self) -> f64 {
        self.d / (2.0 * (self.m * self.k).sqrt())
    }

    /// Steady displacement under a constant leader speed v: Δx = K_v·v/K, m.
    pub fn steady_displacement(&self, leader_speed: f64) -> f64 {
        self.kv * leader_speed / self.k
    }

    /// The continuous system (A, B) for state (Δx, Δẋ) and input force F.
    pub fn continuous(&self) -> (Matrix2<f64>, Vector2<f64>) {
        let a = Matrix2::new(0.0, 1.0, -self.k / self.m, -self.d / self.m);
        (a, Vector2::new(0.0, 1.0 / self.m))
    }

    /// The exact zero-order-hold discretisation for any ζ, through the 2 × 2 matrix exponential.
    /// The input of the returned system is the force F (multiply by K_v·v for the leader drive).
    pub fn discretize(&self, dt: f64) -> Result<Discretization, ImpedanceError> {
        self.validate()?;
        check_period(dt)?;
        let (a, b) = self.continuous();
        let ad = expm2(&a, dt);
        // A is invertible because det A = K/M > 0.
        let a_inv = Matrix2::new(-self.d / self.k, -self.m / self.k, 1.0, 0.0);
        let bd = a_inv * (ad - Matrix2::identity()) * b;
        Ok(Discretization { ad, bd, dt })
    }

    /// The paper's closed form (eqs. 5–6 with a = D/M, b = K/M, d = b), which equals the exact
    /// discretisation only at ζ = 1: refused when |ζ − 1| > `zeta_tolerance`.
    pub fn discretize_critical(
        &self,
        dt: f64,
        zeta_tolerance: f64,
    ) -> Result<Discretization, ImpedanceError> {
        self.validate()?;
        check_period(dt)?;
        let zeta = self.zeta();
        // Written so that a NaN tolerance also refuses.
        let within = (zeta - 1.0).abs() <= zeta_tolerance;
        if !within {
            return Err(ImpedanceError::NotCriticallyDamped { zeta, tolerance: zeta_tolerance });
        }
        Ok(self.paper_closed_form(dt))
    }

    /// The closed form without the ζ check; wrong off ζ = 1 (kept for the test that shows it).
    pub(crate) fn paper_closed_form(&self, t: f64) -> Discretization {
        let a = self.d / self.m;
        let b = self.k / self.m;
        let c = 1.0 / self.m;
        let lambda = -self.d / (2.0 * self.m);
        let e = (lambda * t).exp();
        let ad = e * Matrix2::new(1.0 - lambda * t, t, -b * t, 1.0 - lambda * t - a * t);
        let bd = -(c / b) * Vector2::new(e * (1.0 - lambda * t) - 1.0, -b * t * e);
        Discretization { ad, bd, dt: t }
    }
}

impl Discretization {
    /// One step: returns A_d x + B_d u.
    pub fn step(&self, x: Vector2<f64>, u: f64) -> Vector2<f64> {
        self.ad * x + self.bd * u
    }
}

impl NetworkModel {
    /// Decompose L_g = U Λ Uᵀ and discretise every mode (M, D λ_k, K λ_k) exactly at period `dt`.
    pub fn new(params: &ImpedanceParams, topology: &Topology, dt: f64) -> Result<Self, ImpedanceError> {
        params.validate()?;
        check_period(dt)?;
        let (lambdas, u) = topology.eigen()?;
        Self::from_eigen(params, &lambdas, u, &topology.leader_links(), dt)
    }

    /// Build from a precomputed eigendecomposition (lets an optimizer change the impedance without
    /// decomposing the Laplacian again).
    pub fn from_eigen(
        params: &ImpedanceParams,
        lambdas: &[f64],
        eigenvectors: DMatrix<f64>,
        leader_links: &[f64],
        dt: f64,
    ) -> Result<Self, ImpedanceError> {
        params.validate()?;
        check_period(dt)?;
        let n = lambdas.len();
        let zeta = params.zeta();
        let mut modes = Vec::with_capacity(n);
        let mut discrete = Vec::with_capacity(n);
        for (k, &lambda) in lambdas.iter().enumerate() {
            let gain: f64 = (0..n).map(|i| eigenvectors[(i, k)] * leader_links[i]).sum();
            let mode_params = ImpedanceParams { d: params.d * lambda, k: params.k * lambda, ..*params };
            discrete.push(mode_params.discretize(dt)?);
            modes.push(Mode {
                lambda,
                omega: (lambda * params.k / params.m).sqrt(),
                zeta: zeta * lambda.sqrt(),
                input_gain: gain,
            });
        }
        Ok(Self { params: *params, modes, eigenvectors, discrete })
    }

    /// The link parameters.
    pub fn params(&self) -> &ImpedanceParams {
        &self.params
    }

    /// The modes, in nondecreasing λ.
    pub fn modes(&self) -> &[Mode] {
        &self.modes
    }

    /// Eigenvectors of L_g (columns).
    pub fn eigenvectors(&self) -> &DMatrix<f64> {
        &self.eigenvectors
    }

    /// Per-mode discretisations (input = force K_v·v_leader, before the modal gain).
    pub fn discretizations(&self) -> &[Discretization] {
        &self.discrete
    }
}

/// Modal analysis of a topology under given link parameters.
pub fn modal_analysis(params: &ImpedanceParams, topology: &Topology) -> Result<Vec<Mode>, ImpedanceError> {
    params.validate()?;
    let (lambdas, u) = topology.eigen()?;
    let b = topology.leader_links();
    let n = lambdas.len();
    Ok(lambdas
        .iter()
        .enumerate()
        .map(|(k, &lambda)| Mode {
            lambda,
            omega: (lambda * params.k / params.m).sqrt(),
            zeta: params.zeta() * lambda.sqrt(),
            input_gain: (0..n).map(|i| u[(i, k)] * b[i]).sum(),
        })
        .collect())
}

/// exp(A t) for a real 2 × 2 matrix, exact through Cayley–Hamilton:
/// exp(At) = e^{st} [c(t) I + g(t) (A − sI)], s = tr A / 2, q² = s² − det A,
/// c = cosh(qt), g = sinh(qt)/q (cos / sin for q² < 0, series near q = 0).
pub fn expm2(a: &Matrix2<f64>, t: f64) -> Matrix2<f64> {
    let s = 0.5 * (a[(0, 0)] + a[(1, 1)]);
    let det = a[(0, 0)] * a[(1, 1)] - a[(0, 1)] * a[(1, 0)];
    let q2 = s * s - det;
    let x2 = q2 * t * t;
    let (c, g) = if x2.abs() < 1e-8 {
        // Series: cosh x = 1 + x²/2 + x⁴/24, sinh(x)/x = 1 + x²/6 + x⁴/120 (x² may be negative).
        (1.0 + x2 / 2.0 + x2 * x2 / 24.0, t * (1.0 + x2 / 6.0 + x2 * x2 / 120.0))
    } else if q2 > 0.0 {
        let q = q2.sqrt();
        ((q * t).cosh(), (q * t).sinh() / q)
    } else {
        let w = (-q2).sqrt();
        ((w * t).cos(), (w * t).sin() / w)
    };
    let shifted = a - Matrix2::identity() * s;
    (Matrix2::identity() * c + shifted * g) * (s * t).exp()
}

fn check_period(dt: f64) -> Result<(), ImpedanceError> {
    if dt.is_finite() && dt > 0.0 { Ok(()) } else { Err(ImpedanceError::InvalidPeriod { dt }) }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Truncated Taylor series of exp(A t) with scaling and squaring: an independent check.
    fn expm_taylor(a: &Matrix2<f64>, t: f64) -> Matrix2<f64> {
        let m = a * (t / 1024.0);
        let mut term = Matrix2::identity();
        let mut sum = Matrix2::identity();
        for k in 1..20 {
            term = term * m / k as f64;
            sum += term;
        }
        for _ in 0..10 {
            sum = sum * sum;
        }
        sum
    }

    #[test]
    fn paper_set_frequency_and_damping() {
        let p = ImpedanceParams::default();
        assert!((p.omega_n() - 3.315).abs() < 5e-4);
        assert!((p.zeta() - 1.0002).abs() < 5e-5);
    }

    #[test]
    fn discretisation_matches_spec_reference() {
        let d = ImpedanceParams::default().discretize(0.025).unwrap();
        let want_a = [[0.99675, 0.023011], [-0.25288, 0.84415]];
        for (i, row) in want_a.iter().enumerate() {
            for (j, want) in row.iter().enumerate() {
                approx::assert_relative_eq!(d.ad[(i, j)], *want, max_relative = 1e-4);
            }
        }
        approx::assert_relative_eq!(d.bd[0], 1.5566e-4, max_relative = 1e-4);
        approx::assert_relative_eq!(d.bd[1], 0.0121112, max_relative = 1e-4);
    }

    #[test]
    fn closed_form_equals_expm_at_critical_damping() {
        let p = ImpedanceParams::critically_damped(1.9, 20.88, -12.0).unwrap();
        assert!((p.zeta() - 1.0).abs() < 1e-15);
        let exact = p.discretize(0.025).unwrap();
        let closed = p.discretize_critical(0.025, 1e-9).unwrap();
        assert!((exact.ad - closed.ad).abs().max() < 1e-12);
        assert!((exact.bd - closed.bd).abs().max() < 1e-12);
    }

    #[test]
    fn closed_form_is_wrong_off_critical_and_refused() {
        let p = ImpedanceParams { d: 8.0, ..ImpedanceParams::default() };
        let exact = p.discretize(0.025).unwrap();
        let closed = p.paper_closed_form(0.025);
        assert!((exact.ad - closed.ad).abs().max() > 1e-4);
        assert!(matches!(
            p.discretize_critical(0.025, 1e-3),
            Err(ImpedanceError::NotCriticallyDamped { .. })
        ));
    }

    #[test]
    fn expm_agrees_with_taylor_for_all_damping_regimes() {
        for d in [0.0, 3.0, 12.6, 12.597, 40.0] {
            let p = ImpedanceParams { d, ..ImpedanceParams::default() };
            let (a, _) = p.continuous();
            let e = expm2(&a, 0.3);
            let t = expm_taylor(&a, 0.3);
            assert!((e - t).abs().max() < 1e-12, "d = {d}: {e} vs {t}");
        }
    }

    #[test]
    fn constant_leader_speed_settles_at_kv_v_over_k() {
        let p = ImpedanceParams::default();
        let dis = p.discretize(0.025).unwrap();
        let v = 0.65;
        let mut x = Vector2::zeros();
        for _ in 0..800 {
            x = dis.step(x, p.kv * v);
        }
        assert!((x[0] - p.steady_displacement(v)).abs() < 1e-9);
        assert!((x[0] - (-12.0 * 0.65 / 20.88)).abs() < 1e-9);
        assert!(x[1].abs() < 1e-9);
    }

    #[test]
    fn discrete_response_matches_analytic_step_response() {
        // Critically damped: x(t) = F/K (1 − e^{−ωt}(1 + ωt)).
        let p = ImpedanceParams::critically_damped(2.0, 20.0, 1.0).unwrap();
        let w = p.omega_n();
        let dis = p.discretize(0.025).unwrap();
        let f = 3.0;
        let mut x = Vector2::zeros();
        for k in 1..=200 {
            x = dis.step(x, f);
            let t = k as f64 * 0.025;
            let want = f / p.k * (1.0 - (-w * t).exp() * (1.0 + w * t));
            let want_v = f / p.k * w * w * t * (-w * t).exp();
            assert!((x[0] - want).abs() < 1e-12, "t = {t}");
            assert!((x[1] - want_v).abs() < 1e-12, "t = {t}");
        }
        // Underdamped: x(t) = F/K (1 − e^{−ζωt}(cos ω_d t + ζ/sqrt(1−ζ²) sin ω_d t)).
        let p = ImpedanceParams { m: 1.0, d: 2.0, k: 25.0, kv: 1.0 };
        let (w, z) = (p.omega_n(), p.zeta());
        let wd = w * (1.0 - z * z).sqrt();
        let dis = p.discretize(0.01).unwrap();
        let mut x = Vector2::zeros();
        for k in 1..=300 {
            x = dis.step(x, f);
            let t = k as f64 * 0.01;
            let env = (-z * w * t).exp();
            let want = f / p.k * (1.0 - env * ((wd * t).cos() + z / (1.0 - z * z).sqrt() * (wd * t).sin()));
            assert!((x[0] - want).abs() < 1e-12, "t = {t}");
        }
    }

    #[test]
    fn modal_analysis_of_presets() {
        let p = ImpedanceParams::critically_damped(1.9, 20.88, -12.0).unwrap();
        let ring = modal_analysis(&p, &Topology::ring(3).unwrap()).unwrap();
        let want = [0.586f64, 2.0, 3.414];
        for (m, l) in ring.iter().zip(want) {
            assert!((m.lambda - l).abs() < 1e-3);
            assert!((m.zeta - l.sqrt()).abs() < 1e-3);
            assert!((m.omega - (l * 20.88 / 1.9).sqrt()).abs() < 1e-2);
        }
        let star = modal_analysis(&p, &Topology::star(3).unwrap()).unwrap();
        assert!(star.iter().all(|m| (m.zeta - 1.0).abs() < 1e-12));
    }

    #[test]
    fn network_model_for_star_reduces_to_single_link() {
        let p = ImpedanceParams::default();
        let net = NetworkModel::new(&p, &Topology::star(3).unwrap(), 0.025).unwrap();
        let single = p.discretize(0.025).unwrap();
        for d in net.discretizations() {
            assert!((d.ad - single.ad).abs().max() < 1e-14);
        }
    }

    #[test]
    fn bad_parameters_are_rejected() {
        let nan = ImpedanceParams { m: f64::NAN, ..ImpedanceParams::default() };
        assert!(matches!(nan.validate(), Err(ImpedanceError::NonFinite { name: "m", .. })));
        let neg = ImpedanceParams { k: -1.0, ..ImpedanceParams::default() };
        assert!(matches!(neg.discretize(0.025), Err(ImpedanceError::OutOfRange { name: "k", .. })));
        assert!(matches!(
            ImpedanceParams::default().discretize(0.0),
            Err(ImpedanceError::InvalidPeriod { .. })
        ));
        assert!(ImpedanceParams::critically_damped(0.0, 1.0, 1.0).is_err());
    }
}
