//! The servo-bus abstraction and its Dynamixel Protocol 2.0 backend over a serial port.
//!
//! The backend owns its framing (see [`super::protocol2`]), reuses its buffers across calls and
//! treats a missing reply, a bad CRC or a status error as a typed [`Fault`].
//!
//! ## References
//! - ROBOTIS e-manual, "Protocol 2.0": Sync Read / Sync Write parameter layout.

use std::time::{Duration, Instant};

use serial2::SerialPort;

use super::Fault;
use super::protocol2::{self as p2, FrameError, Scan, instruction, reg};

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

/// Dynamixel Protocol 2.0 over a serial port.
#[derive(Debug)]
pub struct DynamixelBus {
    port: SerialPort,
    timeout: Duration,
    tx: Vec<u8>,
    params: Vec<u8>,
    rx: Vec<u8>,
    rx_len: usize,
    body: Vec<u8>,
}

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
    pub fn from_port(mut port: SerialPort, timeout: Duration) -> Result<Self, Fault> {
        port.set_read_timeout(Duration::from_millis(2))
            .map_err(|e| Fault::Io { what: "set serial read timeout".into(), message: e.to_string() })?;
        Ok(Self {
            port,
            timeout,
            tx: Vec::with_capacity(512),
            params: Vec::with_capacity(512),
            rx: vec![0; 4096],
            rx_len: 0,
            body: Vec::with_capacity(256),
        })
    }

    fn send(&mut self, id: u8, ins: u8) -> Result<(), Fault> {
        p2::encode_instruction(&mut self.tx, id, ins, &self.params);
        // Replies to an earlier, timed-out request must not be taken for this one's.
        self.rx_len = 0;
        let _ = self.port.discard_input_buffer();
        self.port
            .write_all(&self.tx)
            .map_err(|e| Fault::Io { what: "serial write".into(), message: e.to_string() })
    }

    /// Wait for the status packet of `id`; its parameters are left in `self.body[1..]`.
    fn receive(&mut self, id: u8, ins: u8) -> Result<(), Fault> {
        let deadline = Instant::now() + self.timeout;
        loop {
            match p2::decode(&self.rx[..self.rx_len], &mut self.body) {
                Ok(Scan::Packet(d)) => {
                    self.consume(d.consumed);
                    if d.instruction != p2::STATUS || d.id != id {
                        continue;
                    }
                    let error = self.body.first().copied().unwrap_or(0);
                    if error & 0x7F != 0 {
                        return Err(Fault::StatusError { id, instruction: ins, error });
                    }
                    // Reads carry on (the caller inspects the alert); anything else stops here.
                    if error & p2::ALERT_BIT != 0 && ins != instruction::READ && ins != instruction::SYNC_READ
                    {
                        return Err(Fault::HardwareAlert { id });
                    }
                    return Ok(());
                }
                Ok(Scan::Incomplete { discard }) => self.consume(discard),
                Err((FrameError::BadCrc { id: from, received, computed }, skip)) => {
                    self.consume(skip);
                    return Err(Fault::BadCrc { id: from, received, computed });
                }
                Err((e, skip)) => {
                    self.consume(skip);
                    return Err(Fault::Malformed { id, reason: e.to_string() });
                }
            }
            let now = Instant::now();
            if now >= deadline {
                return Err(Fault::Timeout { id, instruction: ins });
            }
            if self.rx_len == self.rx.len() {
                return Err(Fault::Malformed {
                    id,
                    reason: FrameError::TooLong { capacity: self.rx.len() }.to_string(),
                });
            }
            match self.port.read(&mut self.rx[self.rx_len..]) {
                Ok(n) => self.rx_len += n,
                Err(e)
                    if matches!(e.kind(), std::io::ErrorKind::TimedOut | std::io::ErrorKind::WouldBlock) => {}
                Err(e) => return Err(Fault::Io { what: "serial read".into(), message: e.to_string() }),
            }
        }
    }

    fn consume(&mut self, n: usize) {
        let n = n.min(self.rx_len);
        self.rx.copy_within(n..self.rx_len, 0);
        self.rx_len -= n;
    }

    fn read(&mut self, id: u8, (addr, len): (u16, u16)) -> Result<(), Fault> {
        self.params.clear();
        self.params.extend_from_slice(&addr.to_le_bytes());
        self.params.extend_from_slice(&len.to_le_bytes());
        self.send(id, instruction::READ)?;
        self.receive(id, instruction::READ)?;
        self.expect_len(id, usize::from(len))
    }

    fn write(&mut self, id: u8, (addr, _): (u16, u16), data: &[u8]) -> Result<(), Fault> {
        self.params.clear();
        self.params.extend_from_slice(&addr.to_le_bytes());
        self.params.extend_from_slice(data);
        self.send(id, instruction::WRITE)?;
        self.receive(id, instruction::WRITE)
    }

    fn expect_len(&self, id: u8, len: usize) -> Result<(), Fault> {
        // body = error byte + data.
        if self.body.len() != len + 1 {
            return Err(Fault::Malformed {
                id,
                reason: format!("{} data bytes, expected {len}", self.body.len().saturating_sub(1)),
            });
        }
        Ok(())
    }

    fn sync_write(
        &mut self,
        (addr, len): (u16, u16),
        items: impl Iterator<Item = (u8, [u8; 4])>,
    ) -> Result<(), Fault> {
        self.params.clear();
        self.params.extend_from_slice(&addr.to_le_bytes());
        self.params.extend_from_slice(&len.to_le_bytes());
        for (id, bytes) in items {
            self.params.push(id);
            self.params.extend_from_slice(&bytes[..usize::from(len)]);
        }
        self.send(p2::BROADCAST_ID, instruction::SYNC_WRITE)
    }
}

impl ServoBus for DynamixelBus {
    fn ping(&mut self, id: u8) -> Result<u16, Fault> {
        self.params.clear();
        self.send(id, instruction::PING)?;
        self.receive(id, instruction::PING)?;
        self.expect_len(id, 3)?;
        Ok(u16::from_le_bytes([self.body[1], self.body[2]]))
    }

    fn configure(&mut self, id: u8, profile_velocity_raw: u32) -> Result<(), Fault> {
        self.read(id, reg::OPERATING_MODE)?;
        if self.body[1] != p2::POSITION_MODE {
            self.write(id, reg::OPERATING_MODE, &[p2::POSITION_MODE])?;
        }
        self.write(id, reg::PROFILE_VELOCITY, &profile_velocity_raw.to_le_bytes())
    }

    fn set_torque(&mut self, ids: &[u8], on: bool) -> Result<(), Fault> {
        self.sync_write(reg::TORQUE_ENABLE, ids.iter().map(|&id| (id, [u8::from(on), 0, 0, 0])))
    }

    fn write_goals(&mut self, goals: &[(u8, i32)]) -> Result<(), Fault> {
        self.sync_write(reg::GOAL_POSITION, goals.iter().map(|&(id, ticks)| (id, ticks.to_le_bytes())))
    }

    fn read_states(&mut self, ids: &[u8], out: &mut [ServoState]) -> Result<(), Fault> {
        let (addr, len) = reg::STATE_BLOCK;
        self.params.clear();
        self.params.extend_from_slice(&addr.to_le_bytes());
        self.params.extend_from_slice(&len.to_le_bytes());
        self.params.extend_from_slice(ids);
        self.send(p2::BROADCAST_ID, instruction::SYNC_READ)?;
        for (k, &id) in ids.iter().enumerate() {
            self.receive(id, instruction::SYNC_READ)?;
            self.expect_len(id, usize::from(len))?;
            let d = &self.body[1..];
            let at = |r: (u16, u16)| usize::from(r.0 - addr);
            let p = at(reg::PRESENT_POSITION);
            let l = at(reg::PRESENT_LOAD);
            let v = at(reg::PRESENT_INPUT_VOLTAGE);
            if let Some(slot) = out.get_mut(k) {
                *slot = ServoState {
                    id,
                    present_ticks: i32::from_le_bytes([d[p], d[p + 1], d[p + 2], d[p + 3]]),
                    load_raw: i16::from_le_bytes([d[l], d[l + 1]]),
                    voltage_v: f64::from(u16::from_le_bytes([d[v], d[v + 1]])) * 0.1,
                    temperature_c: f64::from(d[at(reg::PRESENT_TEMPERATURE)]),
                    alert: self.body[0] & p2::ALERT_BIT != 0,
                };
            }
        }
        Ok(())
    }

    fn hardware_error_status(&mut self, id: u8) -> Result<u8, Fault> {
        self.read(id, reg::HARDWARE_ERROR_STATUS)?;
        Ok(self.body[1])
    }

    fn arm_watchdog(&mut self, id: u8, units: u8) -> Result<(), Fault> {
        self.write(id, reg::BUS_WATCHDOG, &[units])
    }

    fn disarm_watchdogs(&mut self, ids: &[u8]) -> Result<(), Fault> {
        self.sync_write(reg::BUS_WATCHDOG, ids.iter().map(|&id| (id, [0, 0, 0, 0])))
    }
}
