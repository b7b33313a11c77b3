//! `--dry-run`: print every packet and message a run would send, in order, without opening a
//! port or waiting. Servo packets are printed as the exact Protocol 2.0 bytes; MAVLink messages
//! as their decoded NED fields.

use std::io::Write;

use swarmgear_optimizer::schedule::{DroneSchedule, ServoSchedule};

use super::protocol2::{self as p2, instruction, reg};
use super::run::{drone_setpoint_at, goal_index};
use super::{ExecuteOptions, enu_to_ned};

/// Write the plan of a run to `out`. The schedules must have passed `preflight`.
pub fn print(
    servos: Option<&ServoSchedule>,
    drones: Option<&DroneSchedule>,
    options: &ExecuteOptions,
    out: &mut dyn Write,
) -> std::io::Result<()> {
    let mut pkt = Vec::with_capacity(256);
    let mut params = Vec::with_capacity(256);
    let hex = |p: &[u8]| p.iter().map(|b| format!("{b:02X}")).collect::<Vec<_>>().join(" ");
    writeln!(out, "# dry run: nothing is opened or sent")?;
    if let Some(s) = servos {
        writeln!(out, "# servo bus: {} servos, command period {} s", s.tracks.len(), s.command_period_s)?;
        for t in &s.tracks {
            p2::encode_instruction(&mut pkt, t.id, instruction::PING, &[]);
            writeln!(
                out,
                "servo ping id {} (expect model {:?} = {}): {}",
                t.id,
                t.model,
                p2::model_number(&t.model).unwrap_or(0),
                hex(&pkt)
            )?;
            let pv = p2::profile_velocity_raw(t.profile_velocity_rad_s);
            params.clear();
            params.extend_from_slice(&reg::PROFILE_VELOCITY.0.to_le_bytes());
            params.extend_from_slice(&pv.to_le_bytes());
            p2::encode_instruction(&mut pkt, t.id, instruction::WRITE, &params);
            writeln!(
                out,
                "servo id {} operating mode {} (if not already), profile velocity {pv}: {}",
                t.id,
                p2::POSITION_MODE,
                hex(&pkt)
            )?;
            let units = options.watchdog_units();
            if units > 0 {
                p2::encode_instruction(
                    &mut pkt,
                    t.id,
                    instruction::WRITE,
                    &[reg::BUS_WATCHDOG.0 as u8, 0, units],
                );
                writeln!(
                    out,
                    "servo id {} bus watchdog {} ms ({units} × 20 ms; 0 again on a clean end): {}",
                    t.id,
                    options.watchdog_window_ms(),
                    hex(&pkt)
                )?;
            }
        }
        writeln!(
            out,
            "servo torque on (Sync Write 64) for ids {:?}",
            s.tracks.iter().map(|t| t.id).collect::<Vec<_>>()
        )?;
    }
    let prestream = if drones.is_some() { options.prestream_s } else { 0.0 };
    if let Some(d) = drones {
        writeln!(
            out,
            "# drones: system ids {:?}; heartbeat {} Hz; setpoints {} Hz, streamed {prestream} s before t = 0",
            d.tracks.iter().map(|t| t.system_id).collect::<Vec<_>>(),
            options.heartbeat_rate_hz,
            options.setpoint_rate_hz
        )?;
    }
    if let Some(s) = servos {
        let end = s.tracks.iter().map(|t| t.times[t.times.len() - 1]).fold(0.0, f64::max);
        let n = ((end + prestream) / s.command_period_s).ceil() as u64;
        for k in 0..=n {
            let t = k as f64 * s.command_period_s - prestream;
            params.clear();
            params.extend_from_slice(&reg::GOAL_POSITION.0.to_le_bytes());
            params.extend_from_slice(&reg::GOAL_POSITION.1.to_le_bytes());
            for track in &s.tracks {
                params.push(track.id);
                params.extend_from_slice(&track.goal_ticks[goal_index(&track.times, t)].to_le_bytes());
            }
            p2::encode_instruction(&mut pkt, p2::BROADCAST_ID, instruction::SYNC_WRITE, &params);
            writeln!(out, "t={t:+.3} servo goals: {}", hex(&pkt))?;
        }
    }
    if let Some(d) = drones {
        let times = &d.tracks[0].times;
        let end = times[times.len() - 1];
        let period = 1.0 / options.setpoint_rate_hz;
        let n = ((end + prestream) / period).ceil() as u64;
        for k in 0..=n {
            let t = k as f64 * period - prestream;
            for track in &d.tracks {
                let (p, v) = drone_setpoint_at(track, t);
                let (p, v) = (enu_to_ned(p), enu_to_ned(v));
                writeln!(
                    out,
                    "t={t:+.3} drone {} SET_POSITION_TARGET_LOCAL_NED x={:.3} y={:.3} z={:.3} vx={:.3} vy={:.3} vz={:.3}",
                    track.system_id, p[0], p[1], p[2], v[0], v[1], v[2]
                )?;
            }
        }
        for track in &d.tracks {
            writeln!(
                out,
                "end drone {}: hold setpoint, COMMAND_LONG MAV_CMD_NAV_LAND (re-sent every {} s until \
                 COMMAND_ACK, at most {} times)",
                track.system_id, options.land_retry_s, options.land_attempts
            )?;
        }
    }
    Ok(())
}
