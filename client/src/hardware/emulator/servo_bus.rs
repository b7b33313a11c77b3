//! A Protocol 2.0 servo-bus emulator: one control table per servo, Ping / Read / Write /
//! Sync Read / Sync Write, first-order position response, the Bus Watchdog, a log of every
//! received instruction, and fault injection (silence, slow replies, bad CRC, hardware error,
//! overheating).
//!
//! Bus Watchdog (address 98, ROBOTIS e-manual, MX 2.0 / X series): with torque on and a value
//! of 1..=127, a servo that receives no instruction packet (its own id or broadcast) for
//! value × 20 ms stops (Goal Position := Present Position) and the register reads 0xFF (Bus
//! Watchdog Error); Goal Position writes are then refused (Data Range Error 0x04 on a Write,
//! ignored in a Sync Write) until 0 is written to 98.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use serial2::SerialPort;

use crate::hardware::protocol2::{self as p2, Scan, instruction, reg};

/// One emulated servo at start-up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EmulatedServo {
    pub id: u8,
    pub model_number: u16,
    /// Initial Present Position, ticks.
    pub position_ticks: i32,
}

/// A fault that starts once the emulator has answered `after_sync_reads` Sync Reads.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ServoFault {
    /// The servo stops answering anything.
    Silent { id: u8, after_sync_reads: u32 },
    /// The servo's replies carry a wrong CRC.
    CorruptCrc { id: u8, after_sync_reads: u32 },
    /// The servo sets Hardware Error Status (and so the alert bit of every reply).
    HardwareError { id: u8, status: u8, after_sync_reads: u32 },
    /// The servo reports `temperature_c`.
    Overheat { id: u8, temperature_c: u8, after_sync_reads: u32 },
    /// The servo answers, but only `delay_ms` after each instruction (a bus that hangs).
    Slow { id: u8, delay_ms: u64, after_sync_reads: u32 },
}

/// One `(id, data)` entry of a Sync Write.
pub type SyncItem = (u8, Vec<u8>);

/// An instruction packet the emulator received (CRC-valid).
#[derive(Debug, Clone, PartialEq)]
pub struct LoggedPacket {
    pub at: Instant,
    pub id: u8,
    pub instruction: u8,
    /// Unstuffed parameters.
    pub params: Vec<u8>,
}

impl LoggedPacket {
    /// For a Sync Write: `(start address, [(id, data)])`.
    pub fn sync_write_items(&self) -> Option<(u16, Vec<SyncItem>)> {
        if self.instruction != instruction::SYNC_WRITE || self.params.len() < 4 {
            return None;
        }
        let addr = u16::from_le_bytes([self.params[0], self.params[1]]);
        let len = usize::from(u16::from_le_bytes([self.params[2], self.params[3]]));
        let items = self.params[4..]
            .chunks(len + 1)
            .filter(|c| c.len() == len + 1)
            .map(|c| (c[0], c[1..].to_vec()))
            .collect();
        Some((addr, items))
    }
}

/// The emulator; stops its thread on drop.
#[derive(Debug)]
pub struct ServoEmulator {
    shared: Arc<Mutex<State>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

#[derive(Debug)]
struct Servo {
    id: u8,
    table: [u8; 256],
    position: f64,
    /// When the last instruction packet this servo receives (own id or broadcast) arrived.
    last_instruction: Instant,
}

#[derive(Debug)]
struct State {
    servos: Vec<Servo>,
    faults: Vec<ServoFault>,
    log: Vec<LoggedPacket>,
    sync_reads: u32,
    tau_s: f64,
    last: Instant,
    /// How long the replies to the instruction being handled are held back (the Slow fault).
    reply_delay: Duration,
}

impl ServoEmulator {
    /// Serve `servos` on `port` (the far end of the client's port) in a background thread.
    pub fn spawn(
        mut port: SerialPort,
        servos: &[EmulatedServo],
        faults: &[ServoFault],
    ) -> std::io::Result<Self> {
        port.set_read_timeout(Duration::from_millis(1))?;
        let servos = servos
            .iter()
            .map(|s| {
                let mut table = [0u8; 256];
                put(&mut table, reg::MODEL_NUMBER, u32::from(s.model_number));
                put(&mut table, reg::FIRMWARE_VERSION, 45);
                table[7] = s.id;
                put(&mut table, reg::OPERATING_MODE, 3);
                put(&mut table, reg::GOAL_POSITION, s.position_ticks as u32);
                put(&mut table, reg::PRESENT_POSITION, s.position_ticks as u32);
                put(&mut table, reg::PRESENT_INPUT_VOLTAGE, 120);
                put(&mut table, reg::PRESENT_TEMPERATURE, 35);
                Servo {
                    id: s.id,
                    table,
                    position: f64::from(s.position_ticks),
                    last_instruction: Instant::now(),
                }
            })
            .collect();
        let shared = Arc::new(Mutex::new(State {
            servos,
            faults: faults.to_vec(),
            log: Vec::new(),
            sync_reads: 0,
            tau_s: 0.03,
            last: Instant::now(),
            reply_delay: Duration::ZERO,
        }));
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let (shared, stop) = (Arc::clone(&shared), Arc::clone(&stop));
            std::thread::spawn(move || serve(&port, &shared, &stop))
        };
        Ok(Self { shared, stop, thread: Some(thread) })
    }

    /// Every instruction received so far.
    pub fn log(&self) -> Vec<LoggedPacket> {
        lock(&self.shared).log.clone()
    }

    /// A register of servo `id` (little-endian, `size` bytes), or `None` for an unknown id.
    pub fn register(&self, id: u8, (addr, size): (u16, u16)) -> Option<u32> {
        let s = lock(&self.shared);
        let servo = s.servos.iter().find(|x| x.id == id)?;
        let a = usize::from(addr);
        Some(
            servo.table[a..a + usize::from(size)]
                .iter()
                .rev()
                .fold(0u32, |acc, &b| (acc << 8) | u32::from(b)),
        )
    }
}

impl Drop for ServoEmulator {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn lock(m: &Mutex<State>) -> MutexGuard<'_, State> {
    // A panic in the emulator thread must not hide the test's own report.
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

fn put(table: &mut [u8; 256], (addr, size): (u16, u16), value: u32) {
    let a = usize::from(addr);
    table[a..a + usize::from(size)].copy_from_slice(&value.to_le_bytes()[..usize::from(size)]);
}

fn serve(port: &SerialPort, shared: &Mutex<State>, stop: &AtomicBool) {
    let mut buf = vec![0u8; 8192];
    let mut len = 0;
    let mut body = Vec::with_capacity(512);
    let mut replies: Vec<Vec<u8>> = Vec::new();
    while !stop.load(Ordering::Relaxed) {
        match port.read(&mut buf[len..]) {
            Ok(n) => len += n,
            Err(e) if matches!(e.kind(), std::io::ErrorKind::TimedOut | std::io::ErrorKind::WouldBlock) => {}
            Err(_) => return,
        }
        // Time passes for the servos whether or not the client speaks.
        advance(&mut lock(shared));
        loop {
            match p2::decode(&buf[..len], &mut body) {
                Ok(Scan::Packet(d)) => {
                    buf.copy_within(d.consumed..len, 0);
                    len -= d.consumed;
                    if d.instruction == p2::STATUS {
                        continue;
                    }
                    replies.clear();
                    let delay = {
                        let mut s = lock(shared);
                        handle(&mut s, d.id, d.instruction, &body, &mut replies);
                        std::mem::take(&mut s.reply_delay)
                    };
                    if !replies.is_empty() && !delay.is_zero() {
                        std::thread::sleep(delay);
                    }
                    for r in &replies {
                        if port.write_all(r).is_err() {
                            return;
                        }
                    }
                }
                Ok(Scan::Incomplete { discard }) => {
                    buf.copy_within(discard..len, 0);
                    len -= discard;
                    break;
                }
                Err((_, skip)) => {
                    buf.copy_within(skip..len, 0);
                    len -= skip;
                }
            }
        }
        if len == buf.len() {
            len = 0;
        }
    }
}

/// Move every servo with torque on towards its goal, and fire the watchdogs that are due.
fn advance(s: &mut State) {
    let now = Instant::now();
    let dt = (now - s.last).as_secs_f64();
    s.last = now;
    let alpha = 1.0 - (-dt / s.tau_s).exp();
    let watchdog = usize::from(reg::BUS_WATCHDOG.0);
    for servo in &mut s.servos {
        if servo.table[usize::from(reg::TORQUE_ENABLE.0)] != 1 {
            continue;
        }
        let units = servo.table[watchdog];
        let window = Duration::from_millis(u64::from(units) * p2::WATCHDOG_UNIT_MS);
        if (1..=127).contains(&units) && now - servo.last_instruction > window {
            servo.table[watchdog] = p2::WATCHDOG_FIRED;
            // The servo stops where it is.
            let here = servo.position.round() as i32 as u32;
            put(&mut servo.table, reg::GOAL_POSITION, here);
        }
        let goal = f64::from(i32::from_le_bytes(slice4(&servo.table, reg::GOAL_POSITION.0)));
        servo.position += (goal - servo.position) * alpha;
        put(&mut servo.table, reg::PRESENT_POSITION, servo.position.round() as i32 as u32);
    }
}

/// Whether a Goal Position write must be refused: the watchdog fired and was not cleared.
fn goal_locked(servo: &Servo, addr: usize, len: usize) -> bool {
    let goal = usize::from(reg::GOAL_POSITION.0);
    servo.table[usize::from(reg::BUS_WATCHDOG.0)] == p2::WATCHDOG_FIRED
        && addr < goal + 4
        && goal < addr + len
}

fn handle(s: &mut State, id: u8, ins: u8, params: &[u8], replies: &mut Vec<Vec<u8>>) {
    advance(s);
    let now = Instant::now();
    for servo in s.servos.iter_mut().filter(|x| x.id == id || id == p2::BROADCAST_ID) {
        servo.last_instruction = now;
    }
    s.log.push(LoggedPacket { at: now, id, instruction: ins, params: params.to_vec() });
    if ins == instruction::SYNC_READ {
        s.sync_reads += 1;
    }
    let count = s.sync_reads;
    let mut silent = [false; 256];
    let mut corrupt = [false; 256];
    let mut slow = [Duration::ZERO; 256];
    for f in s.faults.clone() {
        match f {
            ServoFault::Silent { id, after_sync_reads } if count > after_sync_reads => {
                silent[usize::from(id)] = true
            }
            ServoFault::CorruptCrc { id, after_sync_reads } if count > after_sync_reads => {
                corrupt[usize::from(id)] = true
            }
            ServoFault::HardwareError { id, status, after_sync_reads } if count > after_sync_reads => {
                if let Some(x) = s.servos.iter_mut().find(|x| x.id == id) {
                    x.table[usize::from(reg::HARDWARE_ERROR_STATUS.0)] = status;
                }
            }
            ServoFault::Slow { id, delay_ms, after_sync_reads } if count > after_sync_reads => {
                slow[usize::from(id)] = Duration::from_millis(delay_ms)
            }
            ServoFault::Overheat { id, temperature_c, after_sync_reads } if count > after_sync_reads => {
                if let Some(x) = s.servos.iter_mut().find(|x| x.id == id) {
                    x.table[usize::from(reg::PRESENT_TEMPERATURE.0)] = temperature_c;
                }
            }
            _ => {}
        }
    }
    let mut delay = Duration::ZERO;
    let mut reply = |servo: &Servo, error: u8, data: &[u8]| {
        if silent[usize::from(servo.id)] {
            return;
        }
        delay = delay.max(slow[usize::from(servo.id)]);
        let alert =
            if servo.table[usize::from(reg::HARDWARE_ERROR_STATUS.0)] != 0 { p2::ALERT_BIT } else { 0 };
        let mut out = Vec::new();
        p2::encode_status(&mut out, servo.id, error | alert, data);
        if corrupt[usize::from(servo.id)] {
            let n = out.len();
            out[n - 1] ^= 0x5A;
        }
        replies.push(out);
    };
    let addr_len = |p: &[u8]| {
        (p.len() >= 4).then(|| {
            (usize::from(u16::from_le_bytes([p[0], p[1]])), usize::from(u16::from_le_bytes([p[2], p[3]])))
        })
    };
    match ins {
        instruction::PING => {
            if let Some(servo) = s.servos.iter().find(|x| x.id == id) {
                reply(servo, 0, &[servo.table[0], servo.table[1], servo.table[6]]);
            }
        }
        instruction::READ => {
            if let (Some(servo), Some((a, n))) = (s.servos.iter().find(|x| x.id == id), addr_len(params)) {
                match servo.table.get(a..a + n) {
                    Some(data) => reply(servo, 0, data),
                    None => reply(servo, 0x04, &[]),
                }
            }
        }
        instruction::WRITE => {
            if params.len() < 2 {
                return;
            }
            let a = usize::from(u16::from_le_bytes([params[0], params[1]]));
            let data = &params[2..];
            if let Some(servo) = s.servos.iter_mut().find(|x| x.id == id) {
                let torque_on = servo.table[usize::from(reg::TORQUE_ENABLE.0)] == 1;
                let error = if a + data.len() > 256 || goal_locked(servo, a, data.len()) {
                    0x04
                } else if torque_on && a < usize::from(reg::TORQUE_ENABLE.0) {
                    // EEPROM area is locked while torque is on: Data Access Error.
                    0x07
                } else {
                    servo.table[a..a + data.len()].copy_from_slice(data);
                    0
                };
                reply(servo, error, &[]);
            }
        }
        instruction::SYNC_WRITE => {
            let Some((a, n)) = addr_len(params) else { return };
            for item in params[4..].chunks(n + 1).filter(|c| c.len() == n + 1) {
                if let Some(servo) = s.servos.iter_mut().find(|x| x.id == item[0])
                    && a + n <= 256
                    && !silent[usize::from(item[0])]
                    && !goal_locked(servo, a, n)
                {
                    servo.table[a..a + n].copy_from_slice(&item[1..]);
                }
            }
        }
        instruction::SYNC_READ => {
            let Some((a, n)) = addr_len(params) else { return };
            for &target in &params[4..] {
                if let Some(servo) = s.servos.iter().find(|x| x.id == target) {
                    match servo.table.get(a..a + n) {
                        Some(data) => reply(servo, 0, data),
                        None => reply(servo, 0x04, &[]),
                    }
                }
            }
        }
        _ => {
            if let Some(servo) = s.servos.iter().find(|x| x.id == id) {
                reply(servo, 0x02, &[]);
            }
        }
    }
    s.reply_delay = delay;
}

fn slice4(table: &[u8; 256], addr: u16) -> [u8; 4] {
    let a = usize::from(addr);
    [table[a], table[a + 1], table[a + 2], table[a + 3]]
}
