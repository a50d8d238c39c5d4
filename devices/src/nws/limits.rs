//! References saturated to the device's limits, one way for every path (RPC, `command:i`,
//! the lockstep exchange): torques to the torque range, velocities to the velocity limit,
//! positions to the joint limits.

use crate::device::Device;
use crate::error::DeviceError;
use crate::proto::controlboard::CommandKind;

use super::part::Part;

/// Applies wire-unit values to part axes, saturated to the device's limits as the firmware
/// saturates them; returns how many were saturated. Non-finite values are the caller's to
/// refuse first (a NaN would pass a clamp unchanged).
pub(crate) fn apply_values(
    dev: &mut dyn Device,
    part: &Part,
    kind: CommandKind,
    joints: &[usize],
    values: &[f64],
) -> Result<u64, DeviceError> {
    let mut clamped = 0;
    let mut clamp = |x: f64, (lo, hi): (f64, f64)| {
        let y = x.clamp(lo, hi);
        if y != x {
            clamped += 1;
        }
        y
    };
    for (&j, &x) in joints.iter().zip(values) {
        let a = part.axes[j];
        match kind {
            CommandKind::Torque => {
                let tc = dev.torque_control().ok_or(DeviceError::NotImplemented("torque control"))?;
                let range = tc.torque_range(a)?;
                tc.set_ref_torque(a, clamp(x, range))?;
            }
            CommandKind::Velocity => {
                let m = match dev.control_limits() {
                    Some(l) => l.velocity_limit(a)?,
                    None => f64::INFINITY,
                };
                let v = clamp(x / part.scale[j], (-m, m));
                dev.velocity_control().ok_or(DeviceError::NotImplemented("velocity control"))?.velocity_move(a, v)?;
            }
            CommandKind::PositionDirect | CommandKind::PositionMove => {
                let lim = match dev.control_limits() {
                    Some(l) => l.limits(a)?,
                    None => (f64::NEG_INFINITY, f64::INFINITY),
                };
                let q = clamp(x / part.scale[j], lim);
                if kind == CommandKind::PositionDirect {
                    dev.position_direct().ok_or(DeviceError::NotImplemented("position direct"))?.set_position(a, q)?;
                } else {
                    dev.position_control()
                        .ok_or(DeviceError::NotImplemented("position control"))?
                        .position_move(a, q)?;
                }
            }
        }
    }
    Ok(clamped)
}
