//! The drone-link abstraction and its MAVLink 2 over UDP backend, plus the one ENU→NED
//! conversion every setpoint goes through.
//!
//! A Crazyflie (CRTP) backend can implement [`DroneLink`] without touching the run loop.
//!
//! ## References
//! - MAVLink developer guide: "Serialization" (v2 frame, CRC_EXTRA), "Offboard control"
//!   (setpoints streamed > 2 Hz before switching, PX4 requires them ≥ 1 s before offboard).
//! - MAVLink common message set: HEARTBEAT, SET_POSITION_TARGET_LOCAL_NED, COMMAND_LONG.

use std::net::{SocketAddr, UdpSocket};
use std::time::Instant;

use mavlink::dialects::common as mav;
use mavlink::{MavHeader, Message};
use swarmgear_optimizer::schedule::DroneSchedule;

use super::{ExecuteOptions, Fault};

/// A setpoint in MAVLink's local NED frame, m and m/s.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct NedSetpoint {
    pub position: [f64; 3],
    pub velocity: [f64; 3],
}

/// What a drone reports about itself, in the service's ENU world frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DroneMeasurement {
    pub position_enu: [f64; 3],
    pub velocity_enu: [f64; 3],
}

/// A link to a set of drones addressed by MAVLink system id.
pub trait DroneLink {
    /// Send our heartbeat (to every drone).
    fn send_heartbeat(&mut self) -> Result<(), Fault>;
    /// Send one position+velocity setpoint to `system_id`.
    fn send_setpoint(
        &mut self,
        system_id: u8,
        time_boot_ms: u32,
        setpoint: &NedSetpoint,
    ) -> Result<(), Fault>;
    /// Command `system_id` to land where it is.
    fn send_land(&mut self, system_id: u8) -> Result<(), Fault>;
    /// Take in whatever the drones sent since the last call (heartbeats, positions).
    fn poll(&mut self) -> Result<(), Fault>;
    /// When the last heartbeat of `system_id` arrived.
    fn last_heartbeat(&self, system_id: u8) -> Option<Instant>;
    /// The latest measured state of `system_id`.
    fn measurement(&self, system_id: u8) -> Option<DroneMeasurement>;
}

/// ENU world frame → NED local frame: (x_N, y_E, z_D) = (y, x, −z). Its own inverse.
pub fn enu_to_ned(v: [f64; 3]) -> [f64; 3] {
    [v[1], v[0], -v[2]]
}

/// NED → ENU (the same swap; named for the direction of use).
pub fn ned_to_enu(v: [f64; 3]) -> [f64; 3] {
    enu_to_ned(v)
}

/// The type mask of every setpoint we send: position and velocity used, acceleration and yaw
/// ignored (so the autopilot keeps its heading).
pub fn setpoint_type_mask() -> mav::PositionTargetTypemask {
    use mav::PositionTargetTypemask as M;
    M::POSITION_TARGET_TYPEMASK_AX_IGNORE
        | M::POSITION_TARGET_TYPEMASK_AY_IGNORE
        | M::POSITION_TARGET_TYPEMASK_AZ_IGNORE
        | M::POSITION_TARGET_TYPEMASK_YAW_IGNORE
        | M::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
}

/// The SET_POSITION_TARGET_LOCAL_NED message for one setpoint.
pub fn setpoint_message(system_id: u8, time_boot_ms: u32, sp: &NedSetpoint) -> mav::MavMessage {
    mav::MavMessage::SET_POSITION_TARGET_LOCAL_NED(mav::SET_POSITION_TARGET_LOCAL_NED_DATA {
        time_boot_ms,
        x: sp.position[0] as f32,
        y: sp.position[1] as f32,
        z: sp.position[2] as f32,
        vx: sp.velocity[0] as f32,
        vy: sp.velocity[1] as f32,
        vz: sp.velocity[2] as f32,
        afx: 0.0,
        afy: 0.0,
        afz: 0.0,
        yaw: 0.0,
        yaw_rate: 0.0,
        type_mask: setpoint_type_mask(),
        target_system: system_id,
        target_component: 1,
        coordinate_frame: mav::MavFrame::MAV_FRAME_LOCAL_NED,
    })
}

/// The COMMAND_LONG(MAV_CMD_NAV_LAND) message; NaN yaw and 0 lat/lon mean "here, current yaw".
pub fn land_message(system_id: u8) -> mav::MavMessage {
    mav::MavMessage::COMMAND_LONG(mav::COMMAND_LONG_DATA {
        param1: 0.0,
        param2: 0.0,
        param3: 0.0,
        param4: f32::NAN,
        param5: 0.0,
        param6: 0.0,
        param7: 0.0,
        command: mav::MavCmd::MAV_CMD_NAV_LAND,
        target_system: system_id,
        target_component: 1,
        confirmation: 0,
    })
}

/// A ground-station heartbeat.
pub fn heartbeat_message(mavtype: mav::MavType, state: mav::MavState) -> mav::MavMessage {
    mav::MavMessage::HEARTBEAT(mav::HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype,
        autopilot: mav::MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: mav::MavModeFlag::empty(),
        system_status: state,
        mavlink_version: 3,
    })
}

/// Encode a MAVLink 2 frame into `buf`, returning its length.
pub fn encode_frame(buf: &mut [u8; 280], header: MavHeader, msg: &mav::MavMessage) -> Result<usize, Fault> {
    let mut w: &mut [u8] = &mut buf[..];
    mavlink::write_v2_msg(&mut w, header, msg)
        .map_err(|e| Fault::Mavlink { reason: format!("encode {}: {e}", msg.message_name()) })
}

/// Decode one MAVLink 2 frame (a whole UDP datagram), checking STX, length and CRC.
pub fn decode_frame(frame: &[u8]) -> Result<(MavHeader, mav::MavMessage), String> {
    if frame.len() < 12 || frame[0] != mavlink::MAV_STX_V2 {
        return Err(format!("not a MAVLink 2 frame ({} bytes)", frame.len()));
    }
    let len = usize::from(frame[1]);
    let signed = frame[2] & 0x01 != 0;
    let expected = 12 + len + if signed { 13 } else { 0 };
    if frame.len() != expected {
        return Err(format!("frame of {} bytes, header says {expected}", frame.len()));
    }
    let msgid = u32::from_le_bytes([frame[7], frame[8], frame[9], 0]);
    let crc = mavlink::calculate_crc(&frame[1..10 + len], mav::MavMessage::extra_crc(msgid));
    let got = u16::from_le_bytes([frame[10 + len], frame[11 + len]]);
    if crc != got {
        return Err(format!("bad CRC on message {msgid}: {got:#06x}, computed {crc:#06x}"));
    }
    let header = MavHeader { system_id: u32::from(frame[5]), component_id: frame[6], sequence: frame[4] };
    let msg = mav::MavMessage::parse(mavlink::MavlinkVersion::V2, msgid, &frame[10..10 + len])
        .map_err(|e| format!("message {msgid}: {e}"))?;
    Ok((header, msg))
}

/// MAVLink 2 over one UDP socket; every follower is addressed by its system id.
#[derive(Debug)]
pub struct MavlinkUdpLink {
    socket: UdpSocket,
    remote: SocketAddr,
    header: MavHeader,
    drones: Vec<DroneSlot>,
    buf: [u8; 280],
}

#[derive(Debug, Clone, Copy)]
struct DroneSlot {
    system_id: u8,
    heartbeat: Option<Instant>,
    measurement: Option<DroneMeasurement>,
}

impl MavlinkUdpLink {
    /// Bind `local`, send to `remote`, for the followers of `schedule`.
    pub fn bind(
        local: SocketAddr,
        remote: SocketAddr,
        schedule: &DroneSchedule,
        options: &ExecuteOptions,
    ) -> Result<Self, Fault> {
        let ids: Vec<u8> = schedule.tracks.iter().map(|t| t.system_id).collect();
        Self::bind_ids(local, remote, &ids, options.gcs_system_id, options.gcs_component_id)
    }

    /// Bind `local`, send to `remote`, for the drones `system_ids`.
    pub fn bind_ids(
        local: SocketAddr,
        remote: SocketAddr,
        system_ids: &[u8],
        gcs_system_id: u8,
        gcs_component_id: u8,
    ) -> Result<Self, Fault> {
        let io = |what: &str| {
            let what = what.to_owned();
            move |e: std::io::Error| Fault::Io { what: what.clone(), message: e.to_string() }
        };
        let socket = UdpSocket::bind(local).map_err(io(&format!("bind UDP {local}")))?;
        socket.set_nonblocking(true).map_err(io("set UDP non-blocking"))?;
        Ok(Self {
            socket,
            remote,
            header: MavHeader {
                system_id: u32::from(gcs_system_id),
                component_id: gcs_component_id,
                sequence: 0,
            },
            drones: system_ids
                .iter()
                .map(|&system_id| DroneSlot { system_id, heartbeat: None, measurement: None })
                .collect(),
            buf: [0; 280],
        })
    }

    /// The address the socket is bound to.
    pub fn local_addr(&self) -> Result<SocketAddr, Fault> {
        self.socket
            .local_addr()
            .map_err(|e| Fault::Io { what: "UDP local address".into(), message: e.to_string() })
    }

    fn send(&mut self, msg: &mav::MavMessage) -> Result<(), Fault> {
        let n = encode_frame(&mut self.buf, self.header, msg)?;
        self.header.sequence = self.header.sequence.wrapping_add(1);
        self.socket
            .send_to(&self.buf[..n], self.remote)
            .map(|_| ())
            .map_err(|e| Fault::Io { what: format!("UDP send to {}", self.remote), message: e.to_string() })
    }

    fn slot(&self, system_id: u8) -> Option<&DroneSlot> {
        self.drones.iter().find(|d| d.system_id == system_id)
    }
}

impl DroneLink for MavlinkUdpLink {
    fn send_heartbeat(&mut self) -> Result<(), Fault> {
        self.send(&heartbeat_message(mav::MavType::MAV_TYPE_GCS, mav::MavState::MAV_STATE_ACTIVE))
    }

    fn send_setpoint(
        &mut self,
        system_id: u8,
        time_boot_ms: u32,
        setpoint: &NedSetpoint,
    ) -> Result<(), Fault> {
        self.send(&setpoint_message(system_id, time_boot_ms, setpoint))
    }

    fn send_land(&mut self, system_id: u8) -> Result<(), Fault> {
        self.send(&land_message(system_id))
    }

    fn poll(&mut self) -> Result<(), Fault> {
        let mut rx = [0u8; 300];
        loop {
            match self.socket.recv_from(&mut rx) {
                Ok((n, _)) => {
                    // Foreign or damaged datagrams are not ours to act on; skip them.
                    let Ok((header, msg)) = decode_frame(&rx[..n]) else { continue };
                    let Some(slot) =
                        self.drones.iter_mut().find(|d| u32::from(d.system_id) == header.system_id)
                    else {
                        continue;
                    };
                    match msg {
                        mav::MavMessage::HEARTBEAT(_) => slot.heartbeat = Some(Instant::now()),
                        mav::MavMessage::LOCAL_POSITION_NED(p) => {
                            slot.measurement = Some(DroneMeasurement {
                                position_enu: ned_to_enu([f64::from(p.x), f64::from(p.y), f64::from(p.z)]),
                                velocity_enu: ned_to_enu([f64::from(p.vx), f64::from(p.vy), f64::from(p.vz)]),
                            });
                        }
                        _ => {}
                    }
                }
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => return Ok(()),
                // ICMP "port unreachable" surfaces here on Linux when no autopilot listens yet.
                Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => continue,
                Err(e) => return Err(Fault::Io { what: "UDP receive".into(), message: e.to_string() }),
            }
        }
    }

    fn last_heartbeat(&self, system_id: u8) -> Option<Instant> {
        self.slot(system_id).and_then(|d| d.heartbeat)
    }

    fn measurement(&self, system_id: u8) -> Option<DroneMeasurement> {
        self.slot(system_id).and_then(|d| d.measurement)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn enu_to_ned_swaps_and_flips() {
        assert_eq!(enu_to_ned([1.0, 2.0, 3.0]), [2.0, 1.0, -3.0]);
        // Velocities go through the same function: 0.5 m/s east, 0.2 m/s up.
        assert_eq!(enu_to_ned([0.5, 0.0, 0.2]), [0.0, 0.5, -0.2]);
        assert_eq!(ned_to_enu(enu_to_ned([-1.5, 0.25, 7.0])), [-1.5, 0.25, 7.0]);
    }

    #[test]
    fn frames_roundtrip_and_bad_crc_is_caught() {
        let mut buf = [0u8; 280];
        let sp = NedSetpoint { position: [2.0, 1.0, -3.0], velocity: [0.1, 0.2, -0.3] };
        let header = MavHeader { system_id: 255, component_id: 190, sequence: 7 };
        let n = encode_frame(&mut buf, header, &setpoint_message(3, 1234, &sp)).unwrap();
        let (h, msg) = decode_frame(&buf[..n]).unwrap();
        assert_eq!(h, header);
        let mav::MavMessage::SET_POSITION_TARGET_LOCAL_NED(d) = msg else { panic!("wrong message") };
        assert_eq!((d.target_system, d.time_boot_ms, d.x, d.z, d.vz), (3, 1234, 2.0, -3.0, -0.3));
        assert_eq!(d.coordinate_frame, mav::MavFrame::MAV_FRAME_LOCAL_NED);
        buf[12] ^= 0x40;
        assert!(decode_frame(&buf[..n]).unwrap_err().contains("bad CRC"));
    }
}
