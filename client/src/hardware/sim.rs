//! In-memory simulation backend for rehearsal: servos with a first-order position lag capped
//! by their profile velocity, drones with a second-order (mass–spring–damper) response to
//! position+velocity setpoints. Time advances with the wall clock between calls, or explicitly
//! with `step`.
//!
//! ## References
//! - First-order lag `ẋ = (u − x)/τ`, integrated exactly: `x += (u − x)(1 − e^{−Δt/τ})`.
//! - Second-order tracking `ẍ = ω²(p* − x) + 2ζω(v* − ẋ)`, semi-implicit Euler sub-steps.

use std::time::Instant;

use swarmgear_optimizer::schedule::{DroneSchedule, ServoSchedule};

use super::drone::{enu_to_ned, ned_to_enu};
use super::protocol2::{self as p2, PROFILE_VELOCITY_UNIT_RPM, TICKS_PER_REV};
use super::{DroneLink, DroneMeasurement, Fault, LandAck, NedSetpoint, ServoBus, ServoState};

/// Simulated servos.
#[derive(Debug, Clone)]
pub struct SimServoBus {
    /// Position lag time constant, s (default 0.05).
    pub tau_s: f64,
    servos: Vec<SimServo>,
    last: Instant,
}

/// Simulated drones.
#[derive(Debug, Clone)]
pub struct SimDroneLink {
    /// Natural frequency of the position loop, rad/s (default 4).
    pub omega_rad_s: f64,
    /// Damping ratio (default 0.8).
    pub zeta: f64,
    drones: Vec<SimDrone>,
    last: Instant,
}

#[derive(Debug, Clone, Copy)]
struct SimServo {
    id: u8,
    model_number: u16,
    present: f64,
    goal: f64,
    torque: bool,
    profile_raw: u32,
}

#[derive(Debug, Clone, Copy)]
struct SimDrone {
    system_id: u8,
    /// NED, m and m/s.
    position: [f64; 3],
    velocity: [f64; 3],
    target: NedSetpoint,
    /// Told to land (and so acknowledging it).
    landing: bool,
}

impl SimServoBus {
    /// One simulated servo per track, of the track's model, standing at the first goal.
    pub fn for_schedule(schedule: &ServoSchedule) -> Self {
        let servos = schedule
            .tracks
            .iter()
            .map(|t| {
                let start = f64::from(t.goal_ticks.first().copied().unwrap_or(2048));
                SimServo {
                    id: t.id,
                    model_number: p2::model_number(&t.model).unwrap_or(0),
                    present: start,
                    goal: start,
                    torque: false,
                    profile_raw: 0,
                }
            })
            .collect();
        Self { tau_s: 0.05, servos, last: Instant::now() }
    }

    /// Advance the servos by `dt` s.
    pub fn step(&mut self, dt: f64) {
        let alpha = 1.0 - (-dt / self.tau_s).exp();
        for s in self.servos.iter_mut().filter(|s| s.torque) {
            let mut delta = (s.goal - s.present) * alpha;
            if s.profile_raw > 0 {
                let cap = f64::from(s.profile_raw) * PROFILE_VELOCITY_UNIT_RPM / 60.0 * TICKS_PER_REV * dt;
                delta = delta.clamp(-cap, cap);
            }
            s.present += delta;
        }
    }

    fn advance(&mut self) {
        let now = Instant::now();
        let dt = (now - self.last).as_secs_f64();
        self.last = now;
        self.step(dt);
    }

    fn servo(&mut self, id: u8) -> Result<&mut SimServo, Fault> {
        self.servos.iter_mut().find(|s| s.id == id).ok_or(Fault::Timeout { id, instruction: 0 })
    }
}

impl ServoBus for SimServoBus {
    fn ping(&mut self, id: u8) -> Result<u16, Fault> {
        Ok(self.servo(id)?.model_number)
    }

    fn configure(&mut self, id: u8, profile_velocity_raw: u32) -> Result<(), Fault> {
        self.servo(id)?.profile_raw = profile_velocity_raw;
        Ok(())
    }

    fn set_torque(&mut self, ids: &[u8], on: bool) -> Result<(), Fault> {
        self.advance();
        for s in self.servos.iter_mut().filter(|s| ids.contains(&s.id)) {
            s.torque = on;
        }
        Ok(())
    }

    fn write_goals(&mut self, goals: &[(u8, i32)]) -> Result<(), Fault> {
        self.advance();
        for &(id, ticks) in goals {
            // A Sync Write to an absent id is silently ignored on a real bus too.
            if let Some(s) = self.servos.iter_mut().find(|s| s.id == id) {
                s.goal = f64::from(ticks);
            }
        }
        Ok(())
    }

    fn read_states(&mut self, ids: &[u8], out: &mut [ServoState]) -> Result<(), Fault> {
        self.advance();
        for (k, &id) in ids.iter().enumerate() {
            let s = *self.servo(id)?;
            if let Some(slot) = out.get_mut(k) {
                *slot = ServoState {
                    id,
                    present_ticks: s.present.round() as i32,
                    load_raw: 0,
                    voltage_v: 12.0,
                    temperature_c: 35.0,
                    alert: false,
                };
            }
        }
        Ok(())
    }

    fn hardware_error_status(&mut self, id: u8) -> Result<u8, Fault> {
        self.servo(id).map(|_| 0)
    }

    // The rehearsal's servos never lose the client; the watchdog has nothing to do here.
    fn arm_watchdog(&mut self, id: u8, _units: u8) -> Result<(), Fault> {
        self.servo(id).map(|_| ())
    }

    fn disarm_watchdogs(&mut self, _ids: &[u8]) -> Result<(), Fault> {
        Ok(())
    }
}

impl SimDroneLink {
    /// One simulated drone per track, hovering at its first setpoint.
    pub fn for_schedule(schedule: &DroneSchedule) -> Self {
        let drones = schedule
            .tracks
            .iter()
            .map(|t| {
                let p = enu_to_ned(t.position.first().copied().unwrap_or_default());
                SimDrone {
                    system_id: t.system_id,
                    position: p,
                    velocity: [0.0; 3],
                    target: NedSetpoint { position: p, velocity: [0.0; 3] },
                    landing: false,
                }
            })
            .collect();
        Self { omega_rad_s: 4.0, zeta: 0.8, drones, last: Instant::now() }
    }

    /// Advance the drones by `dt` s.
    pub fn step(&mut self, dt: f64) {
        let n = (dt / 0.002).ceil().max(1.0) as usize;
        let h = dt / n as f64;
        let (w2, c) = (self.omega_rad_s * self.omega_rad_s, 2.0 * self.zeta * self.omega_rad_s);
        for d in &mut self.drones {
            for _ in 0..n {
                for i in 0..3 {
                    let a = w2 * (d.target.position[i] - d.position[i])
                        + c * (d.target.velocity[i] - d.velocity[i]);
                    d.velocity[i] += a * h;
                    d.position[i] += d.velocity[i] * h;
                }
            }
        }
    }

    fn advance(&mut self) {
        let now = Instant::now();
        let dt = (now - self.last).as_secs_f64();
        self.last = now;
        self.step(dt);
    }

    fn drone(&mut self, system_id: u8) -> Result<&mut SimDrone, Fault> {
        self.drones
            .iter_mut()
            .find(|d| d.system_id == system_id)
            .ok_or(Fault::Mavlink { reason: format!("no simulated drone with system id {system_id}") })
    }
}

impl DroneLink for SimDroneLink {
    fn send_heartbeat(&mut self) -> Result<(), Fault> {
        Ok(())
    }

    fn send_setpoint(
        &mut self,
        system_id: u8,
        _time_boot_ms: u32,
        setpoint: &NedSetpoint,
    ) -> Result<(), Fault> {
        self.advance();
        self.drone(system_id)?.target = *setpoint;
        Ok(())
    }

    fn send_land(&mut self, system_id: u8) -> Result<(), Fault> {
        self.advance();
        let d = self.drone(system_id)?;
        d.target = NedSetpoint { position: [d.position[0], d.position[1], 0.0], velocity: [0.0; 3] };
        d.landing = true;
        Ok(())
    }

    fn poll(&mut self) -> Result<(), Fault> {
        self.advance();
        Ok(())
    }

    fn last_heartbeat(&self, system_id: u8) -> Option<Instant> {
        self.drones.iter().any(|d| d.system_id == system_id).then(Instant::now)
    }

    fn land_ack(&self, system_id: u8) -> Option<LandAck> {
        self.drones.iter().find(|d| d.system_id == system_id && d.landing).map(|_| LandAck::Accepted)
    }

    fn measurement(&self, system_id: u8) -> Option<DroneMeasurement> {
        self.drones.iter().find(|d| d.system_id == system_id).map(|d| DroneMeasurement {
            position_enu: ned_to_enu(d.position),
            velocity_enu: ned_to_enu(d.velocity),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use swarmgear_optimizer::schedule::{DroneTrack, ScheduleMeta, ServoTrack};

    #[test]
    fn servo_lag_is_first_order() {
        let track = ServoTrack {
            id: 1,
            joint: "j".into(),
            model: "MX-64".into(),
            times: vec![0.0],
            goal_rad: vec![0.0],
            goal_ticks: vec![2048],
            profile_velocity_rad_s: 5.0,
            min_rad: -1.0,
            max_rad: 1.0,
            max_speed_rad_s: 6.0,
            predicted_torque_nm: vec![0.0],
            stall_torque_nm: 6.0,
        };
        let mut bus = SimServoBus::for_schedule(&ServoSchedule {
            command_period_s: 0.02,
            tracks: vec![track],
            meta: ScheduleMeta::default(),
        });
        assert_eq!(bus.ping(1).unwrap(), 311);
        bus.servos[0].torque = true;
        bus.servos[0].goal = 2148.0;
        bus.step(bus.tau_s);
        // After one time constant, 1 − 1/e of a 100-tick step.
        assert!((bus.servos[0].present - (2048.0 + 100.0 * (1.0 - (-1.0f64).exp()))).abs() < 1e-9);
    }

    #[test]
    fn drone_settles_on_setpoint() {
        let track = DroneTrack {
            follower: 1,
            system_id: 2,
            times: vec![0.0],
            position: vec![[0.0, 0.0, 1.0]],
            velocity: vec![[0.0; 3]],
        };
        let mut link = SimDroneLink::for_schedule(&DroneSchedule {
            period_s: 0.05,
            tracks: vec![track],
            meta: ScheduleMeta::default(),
        });
        link.drones[0].target = NedSetpoint { position: enu_to_ned([1.0, 0.0, 1.0]), velocity: [0.0; 3] };
        link.step(5.0);
        let m = link.measurement(2).unwrap();
        assert!((m.position_enu[0] - 1.0).abs() < 1e-3 && (m.position_enu[2] - 1.0).abs() < 1e-6, "{m:?}");
    }
}
