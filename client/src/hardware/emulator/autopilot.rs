//! A MAVLink autopilot emulator on 127.0.0.1 (ephemeral port): decodes and records every
//! datagram (with `mavlink`'s reader, CRC-checked, version noted), answers with heartbeats (in
//! MAVLink 2, or in MAVLink 1 as an older autopilot does) and LOCAL_POSITION_NED from a
//! second-order response to the received setpoints, lands and answers COMMAND_ACK on
//! MAV_CMD_NAV_LAND; faults: falling silent, dropping the first land commands, never acking.

use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use mavlink::dialects::common as mav;
use mavlink::{MavHeader, MavlinkVersion};

use crate::hardware::drone::{Decoded, decode_datagram, encode_versioned, heartbeat_message};

/// One datagram the emulator received.
#[derive(Debug, Clone, PartialEq)]
pub struct ReceivedFrame {
    pub at: Instant,
    /// The decoded frame with its version, or why it did not decode (bad STX, length or CRC).
    pub frame: Result<Decoded, String>,
}

/// How the emulated autopilot behaves.
#[derive(Debug, Clone, PartialEq)]
pub struct AutopilotConfig {
    /// Period of each drone's heartbeat.
    pub heartbeat_period: Duration,
    /// `(system id, t)`: that drone stops its heartbeats `t` after the emulator starts.
    pub silent_after: Vec<(u8, Duration)>,
    /// Version of everything the emulator sends (default V2; V1 as an older autopilot).
    pub version: MavlinkVersion,
    /// The first `k` land commands each drone receives are lost (not obeyed, not acked).
    pub drop_first_lands: u32,
    /// Whether an obeyed land command is answered with COMMAND_ACK (default true).
    pub ack_land: bool,
}

impl Default for AutopilotConfig {
    fn default() -> Self {
        Self {
            heartbeat_period: Duration::from_millis(100),
            silent_after: Vec::new(),
            version: MavlinkVersion::V2,
            drop_first_lands: 0,
            ack_land: true,
        }
    }
}

/// The emulator; stops its thread on drop.
#[derive(Debug)]
pub struct AutopilotEmulator {
    addr: SocketAddr,
    shared: Arc<Mutex<State>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

#[derive(Debug)]
struct Drone {
    system_id: u8,
    position: [f64; 3],
    velocity: [f64; 3],
    target: [f64; 3],
    target_velocity: [f64; 3],
    /// Heartbeats stop this long after the emulator starts.
    silent_after: Option<Duration>,
    /// Land commands received so far.
    lands: u32,
}

#[derive(Debug)]
struct State {
    drones: Vec<Drone>,
    log: Vec<ReceivedFrame>,
    client: Option<SocketAddr>,
    /// COMMAND_ACKs waiting to be sent, by system id.
    acks: Vec<u8>,
}

impl AutopilotEmulator {
    /// Emulate drones `(system_id, initial NED position)`, sending heartbeats every
    /// `heartbeat_period`; `silent_after` makes a drone stop its heartbeats after that time.
    pub fn spawn(
        drones: &[(u8, [f64; 3])],
        heartbeat_period: Duration,
        silent_after: &[(u8, Duration)],
    ) -> std::io::Result<Self> {
        Self::spawn_with(
            drones,
            AutopilotConfig { heartbeat_period, silent_after: silent_after.to_vec(), ..Default::default() },
        )
    }

    /// Emulate drones `(system_id, initial NED position)` behaving as `config` says.
    pub fn spawn_with(drones: &[(u8, [f64; 3])], config: AutopilotConfig) -> std::io::Result<Self> {
        let socket = UdpSocket::bind("127.0.0.1:0")?;
        socket.set_read_timeout(Some(Duration::from_millis(2)))?;
        let addr = socket.local_addr()?;
        let drones = drones
            .iter()
            .map(|&(system_id, p)| Drone {
                system_id,
                position: p,
                velocity: [0.0; 3],
                target: p,
                target_velocity: [0.0; 3],
                silent_after: config.silent_after.iter().find(|s| s.0 == system_id).map(|s| s.1),
                lands: 0,
            })
            .collect();
        let shared = Arc::new(Mutex::new(State { drones, log: Vec::new(), client: None, acks: Vec::new() }));
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let (shared, stop) = (Arc::clone(&shared), Arc::clone(&stop));
            std::thread::spawn(move || serve(&socket, &shared, &stop, &config))
        };
        Ok(Self { addr, shared, stop, thread: Some(thread) })
    }

    /// Where the client must send.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// Every datagram received so far.
    pub fn log(&self) -> Vec<ReceivedFrame> {
        lock(&self.shared).log.clone()
    }
}

impl Drop for AutopilotEmulator {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn lock(m: &Mutex<State>) -> MutexGuard<'_, State> {
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

fn serve(socket: &UdpSocket, shared: &Mutex<State>, stop: &AtomicBool, config: &AutopilotConfig) {
    let start = Instant::now();
    let mut last = start;
    let mut next_beat = start;
    let mut next_position = start;
    let mut rx = [0u8; 512];
    let mut tx = [0u8; 280];
    let mut seq = 0u8;
    while !stop.load(Ordering::Relaxed) {
        if let Ok((n, from)) = socket.recv_from(&mut rx) {
            let now = Instant::now();
            let frame = decode_datagram(&rx[..n]);
            let mut s = lock(shared);
            s.client = Some(from);
            if let Ok((_, _, msg)) = &frame {
                apply(&mut s, msg, config);
            }
            s.log.push(ReceivedFrame { at: now, frame });
        }
        let now = Instant::now();
        let mut s = lock(shared);
        step(&mut s.drones, (now - last).as_secs_f64());
        last = now;
        let Some(client) = s.client else { continue };
        let mut out: Vec<(MavHeader, mav::MavMessage)> = Vec::new();
        for system_id in std::mem::take(&mut s.acks) {
            let ack = mav::MavMessage::COMMAND_ACK(mav::COMMAND_ACK_DATA {
                command: mav::MavCmd::MAV_CMD_NAV_LAND,
                result: mav::MavResult::MAV_RESULT_ACCEPTED,
            });
            out.push((header(system_id, &mut seq), ack));
        }
        if now >= next_beat {
            next_beat += config.heartbeat_period;
            for d in s.drones.iter().filter(|d| d.silent_after.is_none_or(|t| now - start < t)) {
                out.push((
                    header(d.system_id, &mut seq),
                    heartbeat_message(mav::MavType::MAV_TYPE_QUADROTOR, mav::MavState::MAV_STATE_ACTIVE),
                ));
            }
        }
        if now >= next_position {
            next_position += Duration::from_millis(50);
            for d in &s.drones {
                let msg = mav::MavMessage::LOCAL_POSITION_NED(mav::LOCAL_POSITION_NED_DATA {
                    time_boot_ms: u32::try_from((now - start).as_millis()).unwrap_or(u32::MAX),
                    x: d.position[0] as f32,
                    y: d.position[1] as f32,
                    z: d.position[2] as f32,
                    vx: d.velocity[0] as f32,
                    vy: d.velocity[1] as f32,
                    vz: d.velocity[2] as f32,
                });
                out.push((header(d.system_id, &mut seq), msg));
            }
        }
        drop(s);
        for (h, msg) in &out {
            if let Ok(n) = encode_versioned(&mut tx, config.version, *h, msg) {
                let _ = socket.send_to(&tx[..n], client);
            }
        }
    }
}

fn header(system_id: u8, seq: &mut u8) -> MavHeader {
    *seq = seq.wrapping_add(1);
    MavHeader { system_id: u32::from(system_id), component_id: 1, sequence: *seq }
}

fn apply(s: &mut State, msg: &mav::MavMessage, config: &AutopilotConfig) {
    match msg {
        mav::MavMessage::SET_POSITION_TARGET_LOCAL_NED(sp) => {
            if let Some(d) = s.drones.iter_mut().find(|d| d.system_id == sp.target_system) {
                d.target = [f64::from(sp.x), f64::from(sp.y), f64::from(sp.z)];
                d.target_velocity = [f64::from(sp.vx), f64::from(sp.vy), f64::from(sp.vz)];
            }
        }
        mav::MavMessage::COMMAND_LONG(c) if c.command == mav::MavCmd::MAV_CMD_NAV_LAND => {
            if let Some(d) = s.drones.iter_mut().find(|d| d.system_id == c.target_system) {
                d.lands += 1;
                if d.lands <= config.drop_first_lands {
                    return;
                }
                d.target = [d.position[0], d.position[1], 0.0];
                d.target_velocity = [0.0; 3];
                if config.ack_land {
                    s.acks.push(d.system_id);
                }
            }
        }
        _ => {}
    }
}

fn step(drones: &mut [Drone], dt: f64) {
    let (w2, c) = (16.0, 2.0 * 0.8 * 4.0);
    for d in drones {
        for i in 0..3 {
            let a = w2 * (d.target[i] - d.position[i]) + c * (d.target_velocity[i] - d.velocity[i]);
            d.velocity[i] += a * dt;
            d.position[i] += d.velocity[i] * dt;
        }
    }
}
