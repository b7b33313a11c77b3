//! Dynamixel Protocol 2.0 framing: CRC-16, byte stuffing, instruction and status packets, the
//! control-table addresses of the MX (2.0) / X-series servos and radian↔tick conversion.
//!
//! Encoding writes into caller-owned buffers so the command loop never allocates.
//!
//! ## References
//! - ROBOTIS e-manual, "Protocol 2.0" (packet layout, byte stuffing, CRC-16 with polynomial 0x8005).
//! - ROBOTIS e-manual, "MX-106(2.0)", "MX-64(2.0)", "MX-28(2.0)" (control table, model numbers).

use std::f64::consts::TAU;

/// Packet header shared by instructions and status packets.
pub const HEADER: [u8; 4] = [0xFF, 0xFF, 0xFD, 0x00];
/// The broadcast id (Sync Read/Write, broadcast ping).
pub const BROADCAST_ID: u8 = 0xFE;
/// Instruction byte of a status packet.
pub const STATUS: u8 = 0x55;

/// Instruction codes used by the client.
pub mod instruction {
    pub const PING: u8 = 0x01;
    pub const READ: u8 = 0x02;
    pub const WRITE: u8 = 0x03;
    pub const SYNC_READ: u8 = 0x82;
    pub const SYNC_WRITE: u8 = 0x83;
}

/// The e-manual name of an instruction code.
pub fn instruction_name(code: u8) -> &'static str {
    match code {
        instruction::PING => "Ping",
        instruction::READ => "Read",
        instruction::WRITE => "Write",
        instruction::SYNC_READ => "Sync Read",
        instruction::SYNC_WRITE => "Sync Write",
        _ => "an instruction",
    }
}

/// Control-table addresses (SPEC §7); `(address, size in bytes)`.
pub mod reg {
    pub const MODEL_NUMBER: (u16, u16) = (0, 2);
    pub const FIRMWARE_VERSION: (u16, u16) = (6, 1);
    pub const OPERATING_MODE: (u16, u16) = (11, 1);
    pub const TORQUE_ENABLE: (u16, u16) = (64, 1);
    pub const HARDWARE_ERROR_STATUS: (u16, u16) = (70, 1);
    pub const BUS_WATCHDOG: (u16, u16) = (98, 1);
    pub const PROFILE_ACCELERATION: (u16, u16) = (108, 4);
    pub const PROFILE_VELOCITY: (u16, u16) = (112, 4);
    pub const GOAL_POSITION: (u16, u16) = (116, 4);
    pub const MOVING: (u16, u16) = (122, 1);
    pub const PRESENT_LOAD: (u16, u16) = (126, 2);
    pub const PRESENT_VELOCITY: (u16, u16) = (128, 4);
    pub const PRESENT_POSITION: (u16, u16) = (132, 4);
    pub const PRESENT_INPUT_VOLTAGE: (u16, u16) = (144, 2);
    pub const PRESENT_TEMPERATURE: (u16, u16) = (146, 1);
    /// The block one Sync Read fetches: Present Load (126) … Present Temperature (146).
    pub const STATE_BLOCK: (u16, u16) = (126, 21);
}

/// Unit of the Bus Watchdog register (98), ms. 0 disables it; 0xFF reads back after it fired
/// (Bus Watchdog Error: the servo stopped, Goal writes are refused until it is cleared with 0).
pub const WATCHDOG_UNIT_MS: u64 = 20;
/// The Bus Watchdog value of a servo whose watchdog fired.
pub const WATCHDOG_FIRED: u8 = 0xFF;
/// Operating Mode value for position control.
pub const POSITION_MODE: u8 = 3;
/// Bit 7 of a status packet's error byte: the servo has a Hardware Error Status set.
pub const ALERT_BIT: u8 = 0x80;
/// Position ticks per revolution of the MX (2.0) encoders.
pub const TICKS_PER_REV: f64 = 4096.0;
/// The tick that the joint frame calls 0 rad.
pub const ZERO_TICK: f64 = 2048.0;
/// Largest valid goal in position mode (Operating Mode 3 range is 0 … 4095).
pub const MAX_POSITION_TICK: i32 = 4095;
/// Profile Velocity unit, rev/min (MX 2.0 and X series).
pub const PROFILE_VELOCITY_UNIT_RPM: f64 = 0.229;

/// Model number a servo model name must report on Ping, or `None` for an unknown model.
pub fn model_number(model: &str) -> Option<u16> {
    match model.trim().trim_end_matches("(2.0)").trim() {
        "MX-106" => Some(321),
        "MX-64" => Some(311),
        "MX-28" => Some(30),
        _ => None,
    }
}

/// Joint angle (rad, 0 = tick 2048) to the raw position register value, rounded.
pub fn rad_to_ticks(rad: f64) -> i32 {
    // Saturating float→int cast: out-of-range values are caught by the tick-range check.
    (ZERO_TICK + rad * TICKS_PER_REV / TAU).round() as i32
}

/// Raw position register value to the joint angle, rad.
pub fn ticks_to_rad(ticks: i32) -> f64 {
    (f64::from(ticks) - ZERO_TICK) * TAU / TICKS_PER_REV
}

/// Profile velocity in rad/s to the register value (0.229 rev/min units), at least 1 because
/// 0 means "unlimited" to the servo.
pub fn profile_velocity_raw(rad_s: f64) -> u32 {
    let rpm = rad_s * 60.0 / TAU;
    ((rpm / PROFILE_VELOCITY_UNIT_RPM).round() as u32).max(1)
}

/// CRC-16 (polynomial 0x8005, no reflection, initial value 0) over `data`, continuing from `crc`.
pub fn crc16(mut crc: u16, data: &[u8]) -> u16 {
    for &byte in data {
        crc = (crc << 8) ^ CRC_TABLE[usize::from(((crc >> 8) as u8) ^ byte)];
    }
    crc
}

/// A framing problem in a received packet.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    #[error("bad CRC from id {id}: packet says {received:#06x}, computed {computed:#06x}")]
    BadCrc { id: u8, received: u16, computed: u16 },
    #[error("length field {length} too short for a packet")]
    BadLength { length: u16 },
    #[error("packet larger than the {capacity}-byte buffer")]
    TooLong { capacity: usize },
}

/// A decoded packet found at the start of a byte buffer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Decoded {
    /// Bytes of the buffer the packet (and any garbage before it) occupied.
    pub consumed: usize,
    pub id: u8,
    /// The instruction byte (0x55 for a status packet).
    pub instruction: u8,
    /// Length of the unstuffed body written to the output buffer (instruction excluded).
    pub body_len: usize,
}

/// Outcome of scanning a buffer for one packet.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scan {
    /// No complete packet yet; `discard` leading bytes are garbage and may be dropped.
    Incomplete {
        discard: usize,
    },
    Packet(Decoded),
}

/// Encode an instruction packet into `out` (cleared first), stuffing the parameters.
pub fn encode_instruction(out: &mut Vec<u8>, id: u8, instruction: u8, params: &[u8]) {
    encode(out, id, &[instruction], params);
}

/// Encode a status packet (used by the emulator) into `out`.
pub fn encode_status(out: &mut Vec<u8>, id: u8, error: u8, params: &[u8]) {
    encode(out, id, &[STATUS, error], params);
}

fn encode(out: &mut Vec<u8>, id: u8, lead: &[u8], params: &[u8]) {
    out.clear();
    out.extend_from_slice(&HEADER);
    out.push(id);
    out.extend_from_slice(&[0, 0]);
    let body_start = out.len();
    for &b in lead.iter().chain(params) {
        out.push(b);
        let n = out.len();
        // The pattern FF FF FD inside the body would look like a header: add an FD after it.
        if n - body_start >= 3 && out[n - 3..] == [0xFF, 0xFF, 0xFD] {
            out.push(0xFD);
        }
    }
    let length = (out.len() - body_start + 2) as u16;
    out[5..7].copy_from_slice(&length.to_le_bytes());
    let crc = crc16(0, out);
    out.extend_from_slice(&crc.to_le_bytes());
}

/// Find and decode the first packet in `buf`; the unstuffed body after the instruction byte
/// goes to `body` (cleared first). A packet with a bad CRC is reported and must be skipped
/// by the caller using [`packet_len`].
pub fn decode(buf: &[u8], body: &mut Vec<u8>) -> Result<Scan, (FrameError, usize)> {
    let Some(start) = find_header(buf) else {
        // Keep up to 3 trailing bytes: they may be the start of a header.
        return Ok(Scan::Incomplete { discard: buf.len().saturating_sub(3) });
    };
    let rest = &buf[start..];
    if rest.len() < 7 {
        return Ok(Scan::Incomplete { discard: start });
    }
    let id = rest[4];
    let length = u16::from_le_bytes([rest[5], rest[6]]);
    if length < 3 {
        return Err((FrameError::BadLength { length }, start + 7));
    }
    let total = 7 + usize::from(length);
    if rest.len() < total {
        return Ok(Scan::Incomplete { discard: start });
    }
    let computed = crc16(0, &rest[..total - 2]);
    let received = u16::from_le_bytes([rest[total - 2], rest[total - 1]]);
    if computed != received {
        return Err((FrameError::BadCrc { id, received, computed }, start + total));
    }
    let stuffed = &rest[7..total - 2];
    body.clear();
    let mut instruction = None;
    let mut k = 0;
    while k < stuffed.len() {
        let b = stuffed[k];
        if instruction.is_none() {
            instruction = Some(b);
        } else {
            body.push(b);
        }
        k += 1;
        if k >= 3 && stuffed[k - 3..k] == [0xFF, 0xFF, 0xFD] && stuffed.get(k) == Some(&0xFD) {
            k += 1;
        }
    }
    let instruction = instruction.unwrap_or_default();
    Ok(Scan::Packet(Decoded { consumed: start + total, id, instruction, body_len: body.len() }))
}

fn find_header(buf: &[u8]) -> Option<usize> {
    buf.windows(4).position(|w| w == HEADER)
}

#[rustfmt::skip]
const CRC_TABLE: [u16; 256] = build_crc_table();

const fn build_crc_table() -> [u16; 256] {
    let mut table = [0u16; 256];
    let mut i = 0;
    while i < 256 {
        let mut crc = (i as u16) << 8;
        let mut bit = 0;
        while bit < 8 {
            crc = if crc & 0x8000 != 0 { (crc << 1) ^ 0x8005 } else { crc << 1 };
            bit += 1;
        }
        table[i] = crc;
        i += 1;
    }
    table
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn inst(id: u8, ins: u8, params: &[u8]) -> Vec<u8> {
        let mut out = Vec::new();
        encode_instruction(&mut out, id, ins, params);
        out
    }

    // Packets printed in the ROBOTIS Protocol 2.0 e-manual.
    #[test]
    fn e_manual_examples() {
        assert_eq!(
            inst(1, instruction::PING, &[]),
            [0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x03, 0x00, 0x01, 0x19, 0x4E]
        );
        assert_eq!(
            inst(1, instruction::READ, &[0x84, 0x00, 0x04, 0x00]),
            [0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x07, 0x00, 0x02, 0x84, 0x00, 0x04, 0x00, 0x1D, 0x15]
        );
        assert_eq!(
            inst(1, instruction::WRITE, &[0x74, 0x00, 0x00, 0x02, 0x00, 0x00]),
            [0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x09, 0x00, 0x03, 0x74, 0x00, 0x00, 0x02, 0x00, 0x00, 0xCA, 0x89]
        );
        let mut status = Vec::new();
        encode_status(&mut status, 1, 0, &[0x06, 0x04, 0x26]);
        assert_eq!(
            status,
            [0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x07, 0x00, 0x55, 0x00, 0x06, 0x04, 0x26, 0x65, 0x5D]
        );
    }

    #[test]
    fn crc_matches_dynamixel2_crate() {
        let data: Vec<u8> = (0..=255u8).cycle().take(700).collect();
        assert_eq!(crc16(0, &data), dynamixel2::checksum::calculate_checksum(0, &data));
    }

    #[test]
    fn stuffing_is_applied_and_removed() {
        let params = [0x74, 0x00, 0xFF, 0xFF, 0xFD, 0x01];
        let packet = inst(3, instruction::WRITE, &params);
        // One FD inserted: length = 1 instruction + 6 params + 1 stuffing + 2 CRC.
        assert_eq!(u16::from_le_bytes([packet[5], packet[6]]), 10);
        assert_eq!(&packet[10..14], &[0xFF, 0xFF, 0xFD, 0xFD]);
        let mut body = Vec::new();
        let Ok(Scan::Packet(d)) = decode(&packet, &mut body) else { panic!("not decoded") };
        assert_eq!((d.id, d.instruction, d.consumed), (3, instruction::WRITE, packet.len()));
        assert_eq!(body, params);
    }

    #[test]
    fn bad_crc_is_reported_with_skip_length() {
        let mut packet = inst(7, instruction::PING, &[]);
        let n = packet.len();
        packet[n - 1] ^= 0x01;
        let mut body = Vec::new();
        match decode(&packet, &mut body) {
            Err((FrameError::BadCrc { id: 7, .. }, skip)) => assert_eq!(skip, n),
            other => panic!("expected a CRC error, got {other:?}"),
        }
    }

    #[test]
    fn ticks_and_models() {
        assert_eq!(rad_to_ticks(0.0), 2048);
        assert_eq!(rad_to_ticks(std::f64::consts::PI), 4096);
        assert_eq!(rad_to_ticks(-std::f64::consts::FRAC_PI_2), 1024);
        assert!((ticks_to_rad(3072) - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert_eq!(model_number("MX-106"), Some(321));
        assert_eq!(model_number("MX-64(2.0)"), Some(311));
        assert_eq!(model_number("MX-28"), Some(30));
        assert_eq!(model_number("AX-12"), None);
        // 1 rad/s = 9.549 rev/min = 41.7 units of 0.229 rev/min.
        assert_eq!(profile_velocity_raw(1.0), 42);
        assert_eq!(profile_velocity_raw(0.0), 1);
    }

    proptest! {
        #[test]
        fn encode_decode_roundtrip(id in 0u8..=0xFD, ins in any::<u8>(), params in proptest::collection::vec(prop_oneof![Just(0xFFu8), Just(0xFD), any::<u8>()], 0..64), junk in proptest::collection::vec(0u8..0xFF, 0..8)) {
            let packet = inst(id, ins, &params);
            let mut buf = junk.clone();
            buf.extend_from_slice(&packet);
            let mut body = Vec::new();
            let scan = decode(&buf, &mut body);
            prop_assert!(matches!(scan, Ok(Scan::Packet(Decoded { id: i, instruction: n, .. })) if i == id && n == ins), "{scan:?}");
            prop_assert_eq!(body, params);
        }

        #[test]
        fn rad_tick_roundtrip(ticks in 0i32..=4095) {
            prop_assert_eq!(rad_to_ticks(ticks_to_rad(ticks)), ticks);
        }
    }
}
