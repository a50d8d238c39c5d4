//! Streamed commands through the safety layer: decoding, leases, limits, refusals, the
//! watchdogs and the safe modes.

use crate::device::Device;
use crate::error::DeviceError;
use crate::interfaces::*;
use crate::proto::controlboard::CommandKind;
use crate::proto::safety::SafetyEvent;

use crate::nws::limits::apply_values;
use crate::nws::safety::{SafeMode, Via};

use super::shared::*;

/// Applies one streamed command (its encoded Bottle `data`, from `client`, `via` a part's
/// `command:i` or the exchange) to part `i`, through the safety layer.
pub(super) fn apply_stream(shared: &Shared, slot: &mut Slot, i: usize, data: &[u8], client: &str, now: f64, via: Via) {
    let cfg = &shared.cfg.safety;
    let rt = &mut slot.parts[i];
    let refuse = |rt: &mut PartRt, why: String| {
        rt.safety.counters.refused += 1;
        // Logged at the first refusal and then every 1000th, so a bad stream cannot flood the log.
        if rt.safety.counters.refused % 1000 == 1 {
            tracing::warn!(part = %rt.part.name, %client, "command refused: {why} ({} so far)", rt.safety.counters.refused);
            let event = SafetyEvent::Refused { part: rt.part.name.clone(), client: client.to_string(), reason: why };
            report(shared, event.to_bottle());
        }
    };
    if let Err(e) = rt.cmd.decode_from(data) {
        return refuse(rt, e.to_string());
    }
    if let Err(why) = slot.lease_check(cfg, i, client, now) {
        return refuse(&mut slot.parts[i], why);
    }
    let rt = &mut slot.parts[i];
    let n = rt.part.len();
    let cmd = &rt.cmd;
    if cmd.all && cmd.values.len() != n {
        let why = format!("{} values for a part of {n} axes", cmd.values.len());
        return refuse(rt, why);
    }
    if let Some(j) = cmd.joints.iter().find(|&&j| j >= n) {
        let why = format!("joint {j} is out of range (the part has {n})");
        return refuse(rt, why);
    }
    if cmd.values.iter().any(|x| !x.is_finite()) {
        return refuse(rt, "a value is not finite".into());
    }
    let kind = cmd.kind.expect("decoded");
    if rt.cmd.all {
        // The all-joint form names every axis (no allocation: the list keeps its capacity).
        rt.cmd.joints.clear();
        rt.cmd.joints.extend(0..n);
    }
    let cmd = std::mem::take(&mut rt.cmd);
    let r = apply_values(&mut *slot.dev, &slot.parts[i].part, kind, &cmd.joints, &cmd.values);
    match r {
        Ok(clamped) => {
            let rt = &mut slot.parts[i];
            rt.safety.counters.commands += 1;
            rt.safety.counters.clamped += clamped;
            slot.arm(cfg, i, client, cmd.joints.iter().copied(), now, via);
            let rt = &mut slot.parts[i];
            if let Some(count) = rt.safety.note_saturated(client, clamped) {
                let event = SafetyEvent::Saturated { part: rt.part.name.clone(), client: client.to_string(), count };
                report(shared, event.to_bottle());
            }
            if kind == CommandKind::Velocity {
                slot.velocity_referenced(i, &cmd.joints, now);
            }
        }
        Err(e) => refuse(&mut slot.parts[i], e.to_string()),
    }
    slot.parts[i].cmd = cmd;
}

pub(super) fn streaming(m: ControlMode) -> bool {
    matches!(m, ControlMode::Torque | ControlMode::Velocity | ControlMode::PositionDirect)
}

/// Puts the joints of clients whose watchdog expired in the safe mode.
pub(super) fn watchdogs(shared: &Shared, slot: &mut Slot, now: f64) -> Result<(), DeviceError> {
    let cfg = &shared.cfg.safety;
    for i in 0..slot.parts.len() {
        let expired = slot.parts[i].safety.expired(cfg, now);
        for (client, axes, last) in expired {
            let mut safe = Vec::new();
            for j in axes {
                let a = slot.parts[i].part.axes[j];
                let cm = slot.dev.control_modes().ok_or(DeviceError::NotImplemented("control modes"))?;
                if !cm.control_mode(a).is_ok_and(streaming) {
                    continue;
                }
                go_safe(&mut *slot.dev, cfg.safe_mode, a)?;
                slot.tripped[a] = true;
                safe.push(j);
            }
            let rt = &mut slot.parts[i];
            if rt.safety.lease.as_ref().is_some_and(|(h, _)| *h == client) {
                rt.safety.lease = None;
            }
            if safe.is_empty() {
                continue;
            }
            rt.safety.counters.trips += 1;
            tracing::warn!(
                part = %rt.part.name, %client, t = now,
                "watchdog: no reference for over {} s; axes {safe:?} to {:?}", cfg.watchdog_timeout, cfg.safe_mode
            );
            let event = SafetyEvent::Watchdog {
                part: rt.part.name.clone(),
                client: client.clone(),
                time: now,
                axes: safe,
                last,
            };
            report(shared, event.to_bottle());
        }
    }
    Ok(())
}

pub(super) fn go_safe(dev: &mut dyn Device, mode: SafeMode, a: usize) -> Result<(), DeviceError> {
    let cm = dev.control_modes().ok_or(DeviceError::NotImplemented("control modes"))?;
    match mode {
        SafeMode::PositionHold => {
            cm.set_control_mode(a, ControlMode::Position)?;
            let enc = dev.encoders().ok_or(DeviceError::NotImplemented("encoders"))?;
            let mut q = vec![0.0; enc.axes()];
            enc.encoders(&mut q)?;
            let (lo, hi) = match dev.control_limits() {
                Some(l) => l.limits(a)?,
                None => (f64::NEG_INFINITY, f64::INFINITY),
            };
            dev.position_control()
                .ok_or(DeviceError::NotImplemented("position control"))?
                .position_move(a, q[a].clamp(lo, hi))?;
        }
        SafeMode::Damping { .. } => {
            cm.set_control_mode(a, ControlMode::Torque)?;
        }
    }
    Ok(())
}

/// Velocity references not renewed within `velocity_timeout` become zero velocity; the axis
/// stays in velocity mode, as iCub's firmware stops a joint whose velocity stream ends.
pub(super) fn velocity_expiry(shared: &Shared, slot: &mut Slot, now: f64) -> Result<(), DeviceError> {
    let timeout = shared.cfg.safety.velocity_timeout;
    for a in 0..slot.velocity_since.len() {
        let t = slot.velocity_since[a];
        // A nanosecond of slack: robot times are sums of float steps.
        if t.is_nan() || now - t <= timeout + 1e-9 {
            continue;
        }
        slot.velocity_since[a] = f64::NAN;
        let in_velocity =
            slot.dev.control_modes().is_some_and(|c| c.control_mode(a).ok() == Some(ControlMode::Velocity));
        if in_velocity {
            if let Some(vc) = slot.dev.velocity_control() {
                vc.velocity_move(a, 0.0)?;
            }
        }
    }
    Ok(())
}

/// Damping safe mode: `τ = −d q̇` on every tripped axis still in torque mode.
pub(super) fn damping(shared: &Shared, slot: &mut Slot) -> Result<(), DeviceError> {
    let SafeMode::Damping { damping } = shared.cfg.safety.safe_mode else { return Ok(()) };
    if !slot.tripped.iter().any(|&t| t) {
        return Ok(());
    }
    let Slot { dev, tripped, qd, .. } = slot;
    dev.encoders().ok_or(DeviceError::NotImplemented("encoders"))?.encoder_speeds(qd)?;
    for a in (0..tripped.len()).filter(|&a| tripped[a]) {
        let torque = dev.control_modes().map(|c| c.control_mode(a).ok() == Some(ControlMode::Torque));
        if torque == Some(true) {
            if let Some(tc) = dev.torque_control() {
                let (lo, hi) = tc.torque_range(a)?;
                tc.set_ref_torque(a, (-damping * qd[a]).clamp(lo, hi))?;
            }
        }
    }
    Ok(())
}
