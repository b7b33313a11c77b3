//! The rehearsal backend (`execute --simulate`): the model crate's own hardware models behind
//! the client's transports, so a rehearsal predicts what the tuner optimised. Servos are
//! `swarmgear_model::servo::ServoTracker`s (the walker's tracking model: tick quantisation,
//! deadband, profile-velocity rate limit, gear play, seeded tracking noise); drones are one
//! `swarmgear_model::drone::DroneFleet` (SPEC §4's follower loop, with the calibrated
//! parameters of a drone model file when given).
//!
//! Time is the commands' own: each Goal Position Sync Write advances the servos by one command
//! period (holding the previous goal over it, as a servo does); each setpoint round advances the
//! drones to the setpoint's tick, `time_boot_ms / period`, holding the previous setpoints over
//! the periods in between (zero-order hold, as SPEC §4 models the radio link). A rehearsal thus
//! does not depend on how the machine's scheduler treats the loop, and a skipped tick is held
//! exactly as a real drone holds its last setpoint. Both record their inputs and states so a
//! test can replay them on the model directly.

use std::time::Instant;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use swarmgear_model::Vec3;
use swarmgear_model::drone::{DroneFleet, DroneParams};
use swarmgear_model::servo::{ServoModel, ServoSpec, ServoTracker, TrackingSettings};
use swarmgear_optimizer::schedule::{DroneSchedule, ServoSchedule};

use super::drone::ned_to_enu;
use super::protocol2 as p2;
use super::{DroneLink, DroneMeasurement, Fault, LandAck, NedSetpoint, ServoBus, ServoState};

/// Simulated servos: one model-crate tracker per schedule track.
#[derive(Debug, Clone)]
pub struct SimServoBus {
    servos: Vec<SimServo>,
    dt: f64,
    rng: ChaCha8Rng,
    writes: u64,
    /// Per Sync Write after the first: the goals held over the period just simulated, rad, and
    /// the joint angles at its end, rad (track order).
    trace: Vec<(Vec<f64>, Vec<f64>)>,
}

#[derive(Debug, Clone)]
struct SimServo {
    id: u8,
    model_number: u16,
    tracker: ServoTracker,
    goal_rad: f64,
    torque: bool,
}

/// Simulated drones: one model-crate fleet, stepped at the setpoint period.
#[derive(Debug, Clone)]
pub struct SimDroneLink {
    fleet: DroneFleet,
    ids: Vec<u8>,
    /// The setpoint each drone holds, ENU (the model's world frame).
    setpoints: Vec<Vec3>,
    landing: Vec<bool>,
    /// Periods simulated so far.
    steps: u64,
    /// Per simulated period: the setpoints held over it and the positions at its end (ENU).
    trace: Vec<DronePeriod>,
}

/// One simulated setpoint period of the fleet: the setpoints held over it and the positions at
/// its end (ENU, m; one entry per drone).
pub type DronePeriod = (Vec<[f64; 3]>, Vec<[f64; 3]>);

/// The model of a schedule track's servo, by its model name.
pub fn servo_model(name: &str) -> Option<ServoModel> {
    [ServoModel::Mx106, ServoModel::Mx64, ServoModel::Mx28, ServoModel::Ax12]
        .into_iter()
        .find(|m| m.name() == name)
}

fn model_fault(what: &str, e: impl std::fmt::Display) -> Fault {
    Fault::Io { what: format!("simulation {what}"), message: e.to_string() }
}

impl SimServoBus {
    /// One tracker per track, of the track's servo model and profile velocity, at rest at the
    /// first goal; the tracking noise is seeded with the schedule's seed.
    pub fn for_schedule(schedule: &ServoSchedule, settings: TrackingSettings) -> Result<Self, Fault> {
        let mut servos = Vec::with_capacity(schedule.tracks.len());
        for t in &schedule.tracks {
            let model = servo_model(&t.model)
                .ok_or_else(|| model_fault("servo", format!("unknown servo model {:?}", t.model)))?;
            let spec = ServoSpec::of(model);
            let start = p2::ticks_to_rad(t.goal_ticks[0]);
            let tracker = ServoTracker::new(spec, settings, start, t.profile_velocity_rad_s)
                .map_err(|e| model_fault(&format!("servo {}", t.id), e))?;
            servos.push(SimServo {
                id: t.id,
                model_number: spec.model_number,
                tracker,
                goal_rad: start,
                torque: false,
            });
        }
        Ok(Self {
            servos,
            dt: schedule.command_period_s,
            rng: ChaCha8Rng::seed_from_u64(schedule.meta.seed),
            writes: 0,
            trace: Vec::new(),
        })
    }

    /// What was simulated: per command period, the goals held and the angles at its end, rad.
    pub fn trace(&self) -> &[(Vec<f64>, Vec<f64>)] {
        &self.trace
    }

    /// One command period with every servo holding its current goal (torque off: no motion).
    fn step(&mut self) -> Result<(), Fault> {
        let goals: Vec<f64> = self.servos.iter().map(|s| s.goal_rad).collect();
        for s in self.servos.iter_mut().filter(|s| s.torque) {
            s.tracker
                .step(s.goal_rad, self.dt, &mut self.rng)
                .map_err(|e| model_fault(&format!("servo {}", s.id), e))?;
        }
        self.trace.push((goals, self.servos.iter().map(|s| s.tracker.position_rad()).collect()));
        Ok(())
    }

    fn servo(&mut self, id: u8) -> Result<&mut SimServo, Fault> {
        self.servos.iter_mut().find(|s| s.id == id).ok_or(Fault::Timeout { id, instruction: 0 })
    }
}

impl ServoBus for SimServoBus {
    fn ping(&mut self, id: u8) -> Result<u16, Fault> {
        Ok(self.servo(id)?.model_number)
    }

    // The tracker's rate limit is the track's profile velocity already.
    fn configure(&mut self, id: u8, _profile_velocity_raw: u32) -> Result<(), Fault> {
        self.servo(id).map(|_| ())
    }

    fn set_torque(&mut self, ids: &[u8], on: bool) -> Result<(), Fault> {
        for s in self.servos.iter_mut().filter(|s| ids.contains(&s.id)) {
            s.torque = on;
        }
        Ok(())
    }

    fn write_goals(&mut self, goals: &[(u8, i32)]) -> Result<(), Fault> {
        // The period since the previous write ends now; this write's goals hold over the next.
        if self.writes > 0 {
            self.step()?;
        }
        self.writes += 1;
        for &(id, ticks) in goals {
            // A Sync Write to an absent id is silently ignored on a real bus too.
            if let Some(s) = self.servos.iter_mut().find(|s| s.id == id) {
                s.goal_rad = p2::ticks_to_rad(ticks);
            }
        }
        Ok(())
    }

    fn read_states(&mut self, ids: &[u8], out: &mut [ServoState]) -> Result<(), Fault> {
        for (k, &id) in ids.iter().enumerate() {
            let angle = self.servo(id)?.tracker.position_rad();
            if let Some(slot) = out.get_mut(k) {
                *slot = ServoState {
                    id,
                    present_ticks: p2::rad_to_ticks(angle),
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
    /// One fleet of `params` drones at rest at their first setpoints, stepped every
    /// `setpoint_period_s` (the client's setpoint period).
    pub fn for_schedule(
        schedule: &DroneSchedule,
        params: &DroneParams,
        setpoint_period_s: f64,
    ) -> Result<Self, Fault> {
        let initial: Vec<Vec3> = schedule.tracks.iter().map(|t| Vec3::from(t.position[0])).collect();
        let fleet =
            DroneFleet::new(params, setpoint_period_s, &initial).map_err(|e| model_fault("drones", e))?;
        Ok(Self {
            fleet,
            ids: schedule.tracks.iter().map(|t| t.system_id).collect(),
            landing: vec![false; initial.len()],
            setpoints: initial,
            steps: 0,
            trace: Vec::new(),
        })
    }

    /// What was simulated: per setpoint period, the setpoints held and the positions at its
    /// end (ENU, m).
    pub fn trace(&self) -> &[DronePeriod] {
        &self.trace
    }

    /// Simulate up to tick `k` (the periods before it hold the current setpoints).
    fn advance_to(&mut self, k: u64) -> Result<(), Fault> {
        while self.steps < k {
            self.fleet.step(&self.setpoints).map_err(|e| model_fault("drones", e))?;
            self.steps += 1;
            let held = self.setpoints.iter().map(|p| [p.x, p.y, p.z]).collect();
            let at = (0..self.ids.len()).map(|i| self.fleet.position(i).into()).collect();
            self.trace.push((held, at));
        }
        Ok(())
    }

    fn index(&self, system_id: u8) -> Result<usize, Fault> {
        self.ids
            .iter()
            .position(|&id| id == system_id)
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
        time_boot_ms: u32,
        setpoint: &NedSetpoint,
    ) -> Result<(), Fault> {
        let i = self.index(system_id)?;
        // The setpoint's tick on the fleet's period grid (stamps are the ticks' deadlines).
        let k = (f64::from(time_boot_ms) * 1e-3 / self.fleet.dt()).round() as u64;
        self.advance_to(k)?;
        if !self.landing[i] {
            self.setpoints[i] = Vec3::from(ned_to_enu(setpoint.position));
        }
        Ok(())
    }

    fn send_land(&mut self, system_id: u8) -> Result<(), Fault> {
        let i = self.index(system_id)?;
        let here = self.fleet.position(i);
        self.setpoints[i] = Vec3::new(here.x, here.y, 0.0);
        self.landing[i] = true;
        Ok(())
    }

    fn poll(&mut self) -> Result<(), Fault> {
        Ok(())
    }

    fn last_heartbeat(&self, system_id: u8) -> Option<Instant> {
        self.ids.contains(&system_id).then(Instant::now)
    }

    fn measurement(&self, system_id: u8) -> Option<DroneMeasurement> {
        let i = self.index(system_id).ok()?;
        let (p, v) = (self.fleet.position(i), self.fleet.velocity(i));
        Some(DroneMeasurement { position_enu: [p.x, p.y, p.z], velocity_enu: [v.x, v.y, v.z] })
    }

    fn land_ack(&self, system_id: u8) -> Option<LandAck> {
        let i = self.index(system_id).ok()?;
        self.landing[i].then_some(LandAck::Accepted)
    }
}
