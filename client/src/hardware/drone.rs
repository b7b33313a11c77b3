//! The drone-link abstraction and the MAVLink messages and framing of its UDP backend
//! ([`udp`]), plus the one ENU→NED conversion every setpoint goes through.
//!
//! A Crazyflie (CRTP) backend can implement [`DroneLink`] without touching the run loop.
//!
//! ## References
//! - MAVLink developer guide: "Serialization" (v2 frame, CRC_EXTRA), "Offboard control"
//!   (setpoints streamed > 2 Hz before switching, PX4 requires them ≥ 1 s before offboard).
//! - MAVLink common message set: HEARTBEAT, SET_POSITION_TARGET_LOCAL_NED, COMMAND_LONG.

use std::time::Instant;

use mavlink::dialects::common as mav;
use mavlink::error::MessageReadError;
use mavlink::{MAVLinkMessageRaw, MavHeader, MavlinkReader, MavlinkVersion, Message};

use super::Fault;

mod udp;
pub use udp::MavlinkUdpLink;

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

/// A link to a set of drones addressed by MAVLink system id. `Send`, as the drone loop runs on
/// its own thread.
pub trait DroneLink: Send {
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
    /// What `system_id` answered to our land command, if it answered (COMMAND_ACK).
    fn land_ack(&self, system_id: u8) -> Option<LandAck>;
}

/// A drone's answer to the land command.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub enum LandAck {
    /// MAV_RESULT_ACCEPTED or MAV_RESULT_IN_PROGRESS: it is landing.
    Accepted,
    /// Any other result (denied, failed, unsupported, ...), named as MAVLink names it.
    Refused { result: String },
}

impl LandAck {
    /// The meaning of a COMMAND_ACK result.
    pub fn from_result(result: mav::MavResult) -> Self {
        match result {
            mav::MavResult::MAV_RESULT_ACCEPTED | mav::MavResult::MAV_RESULT_IN_PROGRESS => Self::Accepted,
            other => Self::Refused { result: format!("{other:?}") },
        }
    }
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

/// Encode a MAVLink 2 frame into `buf`, returning its length (every message we send is v2).
pub fn encode_frame(buf: &mut [u8; 280], header: MavHeader, msg: &mav::MavMessage) -> Result<usize, Fault> {
    encode_versioned(buf, MavlinkVersion::V2, header, msg)
}

/// Encode a frame of either version (the emulator announces itself in v1 to test the client).
pub fn encode_versioned(
    buf: &mut [u8; 280],
    version: MavlinkVersion,
    header: MavHeader,
    msg: &mav::MavMessage,
) -> Result<usize, Fault> {
    let mut w: &mut [u8] = &mut buf[..];
    mavlink::write_versioned_msg(&mut w, version, header, msg)
        .map_err(|e| Fault::Mavlink { reason: format!("encode {}: {e}", msg.message_name()) })
}

/// One decoded datagram: the frame's version, its header and its message.
pub type Decoded = (MavlinkVersion, MavHeader, mav::MavMessage);

/// Decode a datagram that must hold exactly one MAVLink 1 or 2 frame, with the crate's own
/// reader (STX, length and CRC checked by `mavlink`); leading or trailing bytes are an error.
pub fn decode_datagram(datagram: &[u8]) -> Result<Decoded, String> {
    let mut reader = MavlinkReader::new(datagram);
    let raw = reader.read_any_raw_message::<mav::MavMessage>().map_err(|e| match e {
        MessageReadError::Io(_) => format!("no valid MAVLink frame in {} bytes", datagram.len()),
        MessageReadError::Parse(p) => format!("unparsable frame: {p}"),
    })?;
    let frame_len = match &raw {
        MAVLinkMessageRaw::V1(m) => m.raw_bytes().len(),
        MAVLinkMessageRaw::V2(m) => m.raw_bytes().len(),
    };
    if frame_len != datagram.len() {
        return Err(format!("datagram of {} bytes holds a {frame_len}-byte frame", datagram.len()));
    }
    let header =
        MavHeader { system_id: raw.system_id(), component_id: raw.component_id(), sequence: raw.sequence() };
    let msg = mav::MavMessage::parse(raw.version(), raw.message_id(), raw.payload())
        .map_err(|e| format!("message {}: {e}", raw.message_id()))?;
    Ok((raw.version(), header, msg))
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
        let (v, h, msg) = decode_datagram(&buf[..n]).unwrap();
        assert_eq!((v, h), (MavlinkVersion::V2, header));
        let mav::MavMessage::SET_POSITION_TARGET_LOCAL_NED(d) = msg else { panic!("wrong message") };
        assert_eq!((d.target_system, d.time_boot_ms, d.x, d.z, d.vz), (3, 1234, 2.0, -3.0, -0.3));
        assert_eq!(d.coordinate_frame, mav::MavFrame::MAV_FRAME_LOCAL_NED);
        // One flipped payload bit: the crate's CRC check rejects the frame.
        buf[12] ^= 0x40;
        assert!(decode_datagram(&buf[..n]).is_err());
        buf[12] ^= 0x40;
        // A trailing byte is not one frame per datagram.
        assert!(decode_datagram(&buf[..=n]).unwrap_err().contains("holds a"));
    }

    #[test]
    fn mavlink1_frames_decode() {
        let mut buf = [0u8; 280];
        let header = MavHeader { system_id: 2, component_id: 1, sequence: 9 };
        let beat = heartbeat_message(mav::MavType::MAV_TYPE_QUADROTOR, mav::MavState::MAV_STATE_ACTIVE);
        let n = encode_versioned(&mut buf, MavlinkVersion::V1, header, &beat).unwrap();
        // A v1 heartbeat: STX 0xFE, 9-byte payload, 6 + 9 + 2 bytes in all (MAVLink serialization).
        assert_eq!((buf[0], buf[1], n), (0xFE, 9, 17));
        let (v, h, msg) = decode_datagram(&buf[..n]).unwrap();
        assert_eq!((v, h), (MavlinkVersion::V1, header));
        assert!(matches!(msg, mav::MavMessage::HEARTBEAT(_)));
    }
}
