//! MAVLink over one UDP socket: every follower is addressed by its system id. Setpoints,
//! heartbeats and commands go out as MAVLink 2; what comes in is read with `mavlink`'s own
//! incremental reader accepting MAVLink 1 and 2 (a MAVLink 2 system must understand a peer that
//! announces itself in v1, per the MAVLink "MAVLink Versions" guide).

use std::io::Read;
use std::net::{SocketAddr, UdpSocket};
use std::time::Instant;

use mavlink::dialects::common as mav;
use mavlink::error::MessageReadError;
use mavlink::{MavHeader, MavlinkReader, MavlinkVersion};
use swarmgear_optimizer::schedule::DroneSchedule;

use super::{
    DroneLink, DroneMeasurement, LandAck, NedSetpoint, encode_frame, heartbeat_message, land_message,
    ned_to_enu, setpoint_message,
};
use crate::hardware::{ExecuteOptions, Fault};

/// The socket as a byte stream for the reader: one `read` is one datagram.
#[derive(Debug)]
struct Datagrams(UdpSocket);

impl Read for Datagrams {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        self.0.recv(buf)
    }
}

/// MAVLink over UDP to the drones of one schedule.
pub struct MavlinkUdpLink {
    socket: UdpSocket,
    reader: MavlinkReader<Datagrams>,
    remote: SocketAddr,
    header: MavHeader,
    drones: Vec<DroneSlot>,
    buf: [u8; 280],
    /// Frames received per MAVLink version, `[v1, v2]` (the tests check v1 is understood).
    received: [u64; 2],
}

impl std::fmt::Debug for MavlinkUdpLink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MavlinkUdpLink")
            .field("remote", &self.remote)
            .field("drones", &self.drones)
            .field("received", &self.received)
            .finish_non_exhaustive()
    }
}

#[derive(Debug, Clone)]
struct DroneSlot {
    system_id: u8,
    heartbeat: Option<Instant>,
    measurement: Option<DroneMeasurement>,
    land_ack: Option<LandAck>,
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
        let reader = MavlinkReader::new(Datagrams(socket.try_clone().map_err(io("clone UDP socket"))?));
        Ok(Self {
            socket,
            reader,
            remote,
            header: MavHeader {
                system_id: u32::from(gcs_system_id),
                component_id: gcs_component_id,
                sequence: 0,
            },
            drones: system_ids
                .iter()
                .map(|&system_id| DroneSlot { system_id, heartbeat: None, measurement: None, land_ack: None })
                .collect(),
            buf: [0; 280],
            received: [0; 2],
        })
    }

    /// The address the socket is bound to.
    pub fn local_addr(&self) -> Result<SocketAddr, Fault> {
        self.socket
            .local_addr()
            .map_err(|e| Fault::Io { what: "UDP local address".into(), message: e.to_string() })
    }

    /// Frames received so far, `[MAVLink 1, MAVLink 2]`.
    pub fn frames_received(&self) -> [u64; 2] {
        self.received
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

    fn take(&mut self, version: MavlinkVersion, header: MavHeader, msg: mav::MavMessage) {
        self.received[usize::from(version == MavlinkVersion::V2)] += 1;
        // Foreign systems are not ours to act on.
        let Some(slot) = self.drones.iter_mut().find(|d| u32::from(d.system_id) == header.system_id) else {
            return;
        };
        match msg {
            mav::MavMessage::HEARTBEAT(_) => slot.heartbeat = Some(Instant::now()),
            mav::MavMessage::LOCAL_POSITION_NED(p) => {
                slot.measurement = Some(DroneMeasurement {
                    position_enu: ned_to_enu([f64::from(p.x), f64::from(p.y), f64::from(p.z)]),
                    velocity_enu: ned_to_enu([f64::from(p.vx), f64::from(p.vy), f64::from(p.vz)]),
                });
            }
            // A later "accepted" wins over an earlier refusal, never the other way round.
            mav::MavMessage::COMMAND_ACK(a)
                if a.command == mav::MavCmd::MAV_CMD_NAV_LAND && slot.land_ack != Some(LandAck::Accepted) =>
            {
                slot.land_ack = Some(LandAck::from_result(a.result));
            }
            _ => {}
        }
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
        loop {
            let result = self.reader.read_any_raw_message::<mav::MavMessage>();
            match result {
                Ok(raw) => {
                    let header = MavHeader {
                        system_id: raw.system_id(),
                        component_id: raw.component_id(),
                        sequence: raw.sequence(),
                    };
                    // A CRC-valid frame of a message we cannot parse is skipped, not fatal.
                    if let Ok(msg) = <mav::MavMessage as mavlink::Message>::parse(
                        raw.version(),
                        raw.message_id(),
                        raw.payload(),
                    ) {
                        self.take(raw.version(), header, msg);
                    }
                }
                Err(MessageReadError::Io(e)) if e.kind() == std::io::ErrorKind::WouldBlock => return Ok(()),
                // ICMP "port unreachable" surfaces here on Linux when no autopilot listens yet;
                // an empty datagram reads as end of stream. Neither ends the link.
                Err(MessageReadError::Io(e))
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::ConnectionRefused | std::io::ErrorKind::UnexpectedEof
                    ) => {}
                Err(MessageReadError::Io(e)) => {
                    return Err(Fault::Io { what: "UDP receive".into(), message: e.to_string() });
                }
                Err(MessageReadError::Parse(_)) => {}
            }
        }
    }

    fn last_heartbeat(&self, system_id: u8) -> Option<Instant> {
        self.slot(system_id).and_then(|d| d.heartbeat)
    }

    fn measurement(&self, system_id: u8) -> Option<DroneMeasurement> {
        self.slot(system_id).and_then(|d| d.measurement)
    }

    fn land_ack(&self, system_id: u8) -> Option<LandAck> {
        self.slot(system_id).and_then(|d| d.land_ack.clone())
    }
}
