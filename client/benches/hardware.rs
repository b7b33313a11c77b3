//! Hardware-client hot paths: Protocol 2.0 framing of one 12-servo command tick, decoding one
//! state reply, a 12-servo Sync Read round trip (the client's dynamixel2 bus) through a
//! pseudo-terminal to the emulator, and MAVLink setpoint encoding and datagram decoding.

use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use serial2::SerialPort;
use swarmgear_client::hardware::drone::{decode_datagram, encode_frame, setpoint_message};
use swarmgear_client::hardware::emulator::{EmulatedServo, ServoEmulator};
use swarmgear_client::hardware::protocol2::{self as p2, Scan, instruction};
use swarmgear_client::hardware::{DynamixelBus, NedSetpoint, ServoBus, ServoState};

fn framing(c: &mut Criterion) {
    let mut params = vec![116u8, 0, 4, 0];
    for id in 1..=12u8 {
        params.push(id);
        params.extend_from_slice(&(2048 + i32::from(id) * 10).to_le_bytes());
    }
    let mut out = Vec::with_capacity(256);
    c.bench_function("encode 12-servo goal Sync Write", |b| {
        b.iter(|| {
            p2::encode_instruction(&mut out, p2::BROADCAST_ID, instruction::SYNC_WRITE, black_box(&params))
        })
    });
    let mut status = Vec::new();
    p2::encode_status(&mut status, 5, 0, &[0xFF; 21]);
    let mut body = Vec::with_capacity(64);
    c.bench_function("decode 21-byte status (with stuffing)", |b| {
        b.iter(|| matches!(p2::decode(black_box(&status), &mut body), Ok(Scan::Packet(_))))
    });
    let mut buf = [0u8; 280];
    let sp = NedSetpoint { position: [1.0, 2.0, -1.5], velocity: [0.1, 0.2, 0.0] };
    let header = mavlink::MavHeader { system_id: 255, component_id: 190, sequence: 0 };
    c.bench_function("encode SET_POSITION_TARGET_LOCAL_NED frame", |b| {
        b.iter(|| encode_frame(&mut buf, header, &setpoint_message(2, 1000, black_box(&sp))))
    });
    let n = encode_frame(&mut buf, header, &setpoint_message(2, 1000, &sp)).unwrap_or(0);
    let frame = buf[..n].to_vec();
    c.bench_function("decode SET_POSITION_TARGET_LOCAL_NED datagram (mavlink reader)", |b| {
        b.iter(|| decode_datagram(black_box(&frame)).is_ok())
    });
}

fn pty_round_trip(c: &mut Criterion) {
    let Ok((client, far)) = SerialPort::pair() else { return };
    let servos: Vec<EmulatedServo> =
        (1..=12u8).map(|id| EmulatedServo { id, model_number: 311, position_ticks: 2048 }).collect();
    let Ok(_emulator) = ServoEmulator::spawn(far, &servos, &[]) else { return };
    let Ok(mut bus) = DynamixelBus::from_port(client, Duration::from_millis(100)) else { return };
    let ids: Vec<u8> = (1..=12).collect();
    let mut states = vec![ServoState::default(); 12];
    c.bench_function("12-servo Sync Read over a pty to the emulator", |b| {
        b.iter(|| bus.read_states(&ids, &mut states).map(|()| states[11].present_ticks))
    });
}

criterion_group!(benches, framing, pty_round_trip);
criterion_main!(benches);
