//! The servo-bus abstraction and its Dynamixel Protocol 2.0 backend over a serial port.
//!
//! The backend frames with the `dynamixel2` crate's `Bus` (buffers allocated once, so the loop
//! allocates nothing), and treats a missing reply, a bad CRC or a status error as a typed
//! [`Fault`]. The register map and units stay in [`super::protocol2`].
//!
//! ## References
//! - ROBOTIS e-manual, "Protocol 2.0": Sync Read / Sync Write parameter layout.

use std::time::{Duration, Instant};

use serial2::SerialPort;

use super::Fault;
use super::protocol2::{self as p2, instruction, reg};

/// One servo's measured state, from one Sync Read of the state block.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ServoState {
    pub id: u8,
    /// Present Position register, ticks.
    pub present_ticks: i32,
    /// Present Load (MX-28: 0.1 % of max torque) or Present Current (MX-64/106: 3.36 mA), raw.
    pub load_raw: i16,
    /// Present Input Voltage, V.
    pub voltage_v: f64,
    /// Present Temperature, °C.
    pub temperature_c: f64,
    /// The status packet's alert bit: Hardware Error Status is non-zero.
    pub alert: bool,
}

/// A bus of position-controlled servos; every call either completes or reports a [`Fault`].
/// `Send`, as the servo loop runs on its own thread.
pub trait ServoBus: Send {
    /// Ping `id` and return its model number.
    fn ping(&mut self, id: u8) -> Result<u16, Fault>;
    /// Put `id` in position mode (torque must be off) and program its profile velocity (raw units).
    fn configure(&mut self, id: u8, profile_velocity_raw: u32) -> Result<(), Fault>;
    /// Torque on or off for all `ids` in one Sync Write (no reply, so it works with a dead servo).
    fn set_torque(&mut self, ids: &[u8], on: bool) -> Result<(), Fault>;
    /// One Sync Write of Goal Position, `(id, ticks)` pairs.
    fn write_goals(&mut self, goals: &[(u8, i32)]) -> Result<(), Fault>;
    /// One Sync Read of the state block for `ids`; `out[k]` receives the state of `ids[k]`.
    fn read_states(&mut self, ids: &[u8], out: &mut [ServoState]) -> Result<(), Fault>;
    /// Read the Hardware Error Status register of `id`.
    fn hardware_error_status(&mut self, id: u8) -> Result<u8, Fault>;
    /// Arm the Bus Watchdog of `id` at `units` × 20 ms (acknowledged write).
    fn arm_watchdog(&mut self, id: u8, units: u8) -> Result<(), Fault>;
    /// Disarm the Bus Watchdog of all `ids` in one Sync Write (a clean end).
    fn disarm_watchdogs(&mut self, ids: &[u8]) -> Result<(), Fault>;
}

/// Dynamixel Protocol 2.0 over a serial port, framed by the `dynamixel2` crate (header, byte
/// stuffing, CRC, status scan) with buffers allocated once; the timeout policy, the id check
/// and the mapping of every failure to a [`Fault`] are ours.
pub struct DynamixelBus {
    bus: dynamixel2::Bus<Vec<u8>, Vec<u8>>,
    timeout: Duration,
}

impl std::fmt::Debug for DynamixelBus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DynamixelBus").field("bus", &self.bus).field("timeout", &self.timeout).finish()
    }
}

/// Room for the longest instruction we send (a Sync Write to 253 servos, stuffed) and for a
/// burst of Sync Read replies.
const WRITE_BUFFER: usize = 2048;
const READ_BUFFER: usize = 4096;

impl DynamixelBus {
    /// Open `path` at `baud` (8N1, raw) with a per-reply `timeout`.
    pub fn open(path: &std::path::Path, baud: u32, timeout: Duration) -> Result<Self, Fault> {
        let port = SerialPort::open(path, baud).map_err(|e| Fault::Io {
            what: format!("open serial port {}", path.display()),
            message: e.to_string(),
        })?;
        Self::from_port(port, timeout)
    }

    /// Use an already-open port (a pseudo-terminal in tests).
    pub fn from_port(port: SerialPort, timeout: Duration) -> Result<Self, Fault> {
        let bus = dynamixel2::Bus::with_buffers(port, vec![0; READ_BUFFER], vec![0; WRITE_BUFFER])
            .map_err(|e| Fault::Io { what: "serial port configuration".into(), message: e.to_string() })?;
        Ok(Self { bus, timeout })
    }

    fn send(
        &mut self,
        id: u8,
        ins: u8,
        parameters: usize,
        encode: impl FnOnce(&mut [u8]),
    ) -> Result<(), Fault> {
        self.bus.write_instruction(id, ins, parameters, encode).map_err(|e| match e {
            dynamixel2::WriteError::BufferTooSmall(b) => {
                Fault::Malformed { id, reason: format!("instruction too long: {b}") }
            }
            other => Fault::Io { what: "serial write".into(), message: other.to_string() },
        })
    }

    /// Wait (at most the timeout) for the status packet of `id` and hand `parse` its alert bit
    /// and parameters. Packets from other ids are skipped.
    fn receive<T>(
        &mut self,
        id: u8,
        ins: u8,
        parse: impl FnOnce(bool, &[u8]) -> Result<T, Fault>,
    ) -> Result<T, Fault> {
        let deadline = Instant::now() + self.timeout;
        loop {
            match self.bus.read_status_response_deadline(deadline) {
                Ok(status) if status.packet_id() != id => {}
                Ok(status) => {
                    // Reads carry on (the caller inspects the alert); anything else stops here.
                    if status.alert() && ins != instruction::READ && ins != instruction::SYNC_READ {
                        return Err(Fault::HardwareAlert { id });
                    }
                    return parse(status.alert(), status.parameters());
                }
                Err(e) => return Err(read_fault(id, ins, e)),
            }
        }
    }

    fn read(&mut self, id: u8, (addr, len): (u16, u16)) -> Result<(), Fault> {
        self.send(id, instruction::READ, 4, |b| {
            b[..2].copy_from_slice(&addr.to_le_bytes());
            b[2..4].copy_from_slice(&len.to_le_bytes());
        })
    }

    fn read_u8(&mut self, id: u8, register: (u16, u16)) -> Result<u8, Fault> {
        self.read(id, register)?;
        self.receive(id, instruction::READ, |_, p| {
            expect_len(id, p, 1)?;
            Ok(p[0])
        })
    }

    fn write(&mut self, id: u8, (addr, _): (u16, u16), data: &[u8]) -> Result<(), Fault> {
        self.send(id, instruction::WRITE, 2 + data.len(), |b| {
            b[..2].copy_from_slice(&addr.to_le_bytes());
            b[2..].copy_from_slice(data);
        })?;
        self.receive(id, instruction::WRITE, |_, _| Ok(()))
    }

    /// One Sync Write of `len` bytes of `value(item)` per item (no reply).
    fn sync_write<T: Copy>(
        &mut self,
        (addr, len): (u16, u16),
        items: &[T],
        value: impl Fn(T) -> (u8, [u8; 4]),
    ) -> Result<(), Fault> {
        let n = usize::from(len);
        self.send(p2::BROADCAST_ID, instruction::SYNC_WRITE, 4 + items.len() * (1 + n), |b| {
            b[..2].copy_from_slice(&addr.to_le_bytes());
            b[2..4].copy_from_slice(&len.to_le_bytes());
            for (k, &item) in items.iter().enumerate() {
                let (id, bytes) = value(item);
                let at = 4 + k * (1 + n);
                b[at] = id;
                b[at + 1..at + 1 + n].copy_from_slice(&bytes[..n]);
            }
        })
    }
}

fn expect_len(id: u8, parameters: &[u8], len: usize) -> Result<(), Fault> {
    if parameters.len() != len {
        return Err(Fault::Malformed {
            id,
            reason: format!("{} data bytes, expected {len}", parameters.len()),
        });
    }
    Ok(())
}

/// A failed status read of `id` as a fault.
fn read_fault(id: u8, ins: u8, e: dynamixel2::ReadError) -> Fault {
    use dynamixel2::{InvalidMessage, ReadError};
    match e {
        ReadError::Io(e)
            if matches!(e.kind(), std::io::ErrorKind::TimedOut | std::io::ErrorKind::WouldBlock) =>
        {
            Fault::Timeout { id, instruction: ins }
        }
        ReadError::Io(e) => Fault::Io { what: "serial read".into(), message: e.to_string() },
        ReadError::InvalidMessage(InvalidMessage::InvalidChecksum(c)) => {
            Fault::BadCrc { id, received: c.message, computed: c.computed }
        }
        ReadError::MotorError(m) => Fault::StatusError { id, instruction: ins, error: m.raw },
        other => Fault::Malformed { id, reason: other.to_string() },
    }
}

impl ServoBus for DynamixelBus {
    fn ping(&mut self, id: u8) -> Result<u16, Fault> {
        self.send(id, instruction::PING, 0, |_| {})?;
        self.receive(id, instruction::PING, |_, p| {
            expect_len(id, p, 3)?;
            Ok(u16::from_le_bytes([p[0], p[1]]))
        })
    }

    fn configure(&mut self, id: u8, profile_velocity_raw: u32) -> Result<(), Fault> {
        if self.read_u8(id, reg::OPERATING_MODE)? != p2::POSITION_MODE {
            self.write(id, reg::OPERATING_MODE, &[p2::POSITION_MODE])?;
        }
        self.write(id, reg::PROFILE_VELOCITY, &profile_velocity_raw.to_le_bytes())
    }

    fn set_torque(&mut self, ids: &[u8], on: bool) -> Result<(), Fault> {
        self.sync_write(reg::TORQUE_ENABLE, ids, |id| (id, [u8::from(on), 0, 0, 0]))
    }

    fn write_goals(&mut self, goals: &[(u8, i32)]) -> Result<(), Fault> {
        self.sync_write(reg::GOAL_POSITION, goals, |(id, ticks)| (id, ticks.to_le_bytes()))
    }

    fn read_states(&mut self, ids: &[u8], out: &mut [ServoState]) -> Result<(), Fault> {
        let (addr, len) = reg::STATE_BLOCK;
        self.send(p2::BROADCAST_ID, instruction::SYNC_READ, 4 + ids.len(), |b| {
            b[..2].copy_from_slice(&addr.to_le_bytes());
            b[2..4].copy_from_slice(&len.to_le_bytes());
            b[4..].copy_from_slice(ids);
        })?;
        for (k, &id) in ids.iter().enumerate() {
            let state = self.receive(id, instruction::SYNC_READ, |alert, d| {
                expect_len(id, d, usize::from(len))?;
                let at = |r: (u16, u16)| usize::from(r.0 - addr);
                let p = at(reg::PRESENT_POSITION);
                let l = at(reg::PRESENT_LOAD);
                let v = at(reg::PRESENT_INPUT_VOLTAGE);
                Ok(ServoState {
                    id,
                    present_ticks: i32::from_le_bytes([d[p], d[p + 1], d[p + 2], d[p + 3]]),
                    load_raw: i16::from_le_bytes([d[l], d[l + 1]]),
                    voltage_v: f64::from(u16::from_le_bytes([d[v], d[v + 1]])) * 0.1,
                    temperature_c: f64::from(d[at(reg::PRESENT_TEMPERATURE)]),
                    alert,
                })
            })?;
            if let Some(slot) = out.get_mut(k) {
                *slot = state;
            }
        }
        Ok(())
    }

    fn hardware_error_status(&mut self, id: u8) -> Result<u8, Fault> {
        self.read_u8(id, reg::HARDWARE_ERROR_STATUS)
    }

    fn arm_watchdog(&mut self, id: u8, units: u8) -> Result<(), Fault> {
        self.write(id, reg::BUS_WATCHDOG, &[units])
    }

    fn disarm_watchdogs(&mut self, ids: &[u8]) -> Result<(), Fault> {
        self.sync_write(reg::BUS_WATCHDOG, ids, |id| (id, [0, 0, 0, 0]))
    }
}
