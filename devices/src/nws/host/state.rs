//! Reading the device's state into every part's and sensor server's message, encoding them
//! and writing them with one stamp; resolving and opening the sensor servers.

use yarp_lite::{Bottle, Network, Port, RpcServer, Stamp, Value};

use crate::device::Device;
use crate::error::DeviceError;
use crate::interfaces::*;
use crate::proto::clock::{self as clockproto};
use crate::proto::controlboard::field;
use crate::proto::sensors::{self as sensorproto, Category, Measurement, Metadata, SensorData, CATEGORIES};

use super::config::*;
use super::shared::*;

/// Reads every part's state into its `jointData` (wire units) and position vector, and
/// every sensor server's measurements.
pub(super) fn read_state(slot: &mut Slot) -> Result<(), DeviceError> {
    read_sensors(slot)?;
    let dev = &mut *slot.dev;
    for rt in &mut slot.parts {
        let n = rt.part.len();
        let (enc, ok) = match dev.encoders() {
            Some(e) => (Some(e), true),
            None => (None, false),
        };
        for (f, read) in [(field::POSITION, 0), (field::VELOCITY, 1), (field::ACCELERATION, 2)] {
            let valid = match enc {
                Some(e) => match read {
                    0 => e.encoders(&mut rt.all).is_ok(),
                    1 => e.encoder_speeds(&mut rt.all).is_ok(),
                    _ => e.encoder_accelerations(&mut rt.all).is_ok(),
                },
                None => false,
            };
            let (v, flag) = &mut rt.jd.floats[f];
            for ((x, &a), s) in v.iter_mut().zip(&rt.part.axes).zip(&rt.part.scale) {
                *x = if valid { rt.all[a] * s } else { 0.0 };
            }
            *flag = valid && ok;
        }
        for j in 0..n {
            rt.positions[j] = rt.jd.floats[field::POSITION].0[j];
        }
        // Motor-side quantities: the simulated motors are rigidly geared to their joints.
        let (joint, motor) = rt.jd.floats.split_at_mut(field::MOTOR_POSITION);
        for (m, j) in motor.iter_mut().zip(joint.iter()).take(3) {
            m.0.copy_from_slice(&j.0);
            m.1 = j.1;
        }
        let torque_ok = match dev.torque_control() {
            Some(t) => t.torques(&mut rt.all).is_ok(),
            None => false,
        };
        for j in 0..n {
            rt.jd.floats[field::TORQUE].0[j] = if torque_ok { rt.all[rt.part.axes[j]] } else { 0.0 };
        }
        rt.jd.floats[field::TORQUE].1 = torque_ok;
        // No PWM or current sensing: n zeros, flagged invalid (every vector must be n long).
        for f in [field::PWM, field::CURRENT] {
            rt.jd.floats[f].0.iter_mut().for_each(|x| *x = 0.0);
            rt.jd.floats[f].1 = false;
        }
        let modes_ok = match dev.control_modes() {
            Some(c) => c.board_modes(&mut rt.modes).is_ok(),
            None => false,
        };
        for j in 0..n {
            rt.jd.control_modes.0[j] = if modes_ok { rt.modes[rt.part.axes[j]].vocab().0 as i32 } else { 0 };
        }
        rt.jd.control_modes.1 = modes_ok;
        let mut im_ok = true;
        for j in 0..n {
            let m = match dev.interaction_modes() {
                Some(im) => im.interaction_mode(rt.part.axes[j]).ok(),
                None => Some(InteractionMode::Stiff),
            };
            im_ok &= m.is_some();
            rt.jd.interaction_modes.0[j] = m.unwrap_or_default().vocab().0 as i32;
        }
        rt.jd.interaction_modes.1 = im_ok;
    }
    // A hardware fault (an axis reporting `hwfa`) is logged as it starts and ends, once per
    // device axis, whichever parts serve it.
    for rt in &slot.parts {
        for (j, &a) in rt.part.axes.iter().enumerate() {
            let fault = rt.modes[a] == BoardMode::HardwareFault;
            if fault != slot.faulted[a] {
                slot.faulted[a] = fault;
                if fault {
                    tracing::error!(part = %rt.part.name, axis = j, name = %rt.part.names[j], "hardware fault [hwfa]: motor off; set [idl] or [fidl], then a mode");
                } else {
                    tracing::info!(part = %rt.part.name, axis = j, name = %rt.part.names[j], "hardware fault cleared");
                }
                let time = match slot.dev.simulation() {
                    Some(s) => s.time(),
                    None => f64::NAN,
                };
                slot.fault_events.push(crate::proto::safety::SafetyEvent::Fault {
                    part: rt.part.name.clone(),
                    axis: rt.part.names[j].clone(),
                    on: fault,
                    time,
                });
            }
        }
    }
    Ok(())
}

/// Encodes every part's state (under the device lock: a copy, no I/O).
pub(super) fn encode_all(slot: &Slot, out: &mut Outputs) {
    for (rt, o) in slot.parts.iter().zip(&mut out.parts) {
        rt.jd.encode(&mut o.ext_buf);
        crate::proto::controlboard::encode_state_vector(&rt.positions, &mut o.state_buf);
    }
    for (rt, o) in slot.sensors.iter().zip(&mut out.sensors) {
        match rt.spec.kind {
            SensorServerKind::MultipleAnalog => rt.data.encode(&mut o.buf),
            SensorServerKind::Analog => crate::proto::controlboard::encode_state_vector(
                &rt.data.categories[Category::ForceTorque as usize][0].values,
                &mut o.buf,
            ),
            SensorServerKind::Inertial => {
                let c = &rt.data.categories;
                let mut v = [0.0; 12];
                v[..3].copy_from_slice(&c[Category::Orientation as usize][0].values);
                v[3..6].copy_from_slice(&c[Category::Accelerometers as usize][0].values);
                v[6..9].copy_from_slice(&c[Category::Gyroscopes as usize][0].values);
                crate::proto::controlboard::encode_state_vector(&v, &mut o.buf);
            }
            SensorServerKind::BaseState => crate::proto::controlboard::encode_state_vector(&rt.base, &mut o.buf),
        }
    }
}

/// Writes every part's encoded state and the clock, all with `stamp`, and the safety events
/// of the tick (no device lock held).
pub(super) fn write_all(shared: &Shared, out: &Outputs, stamp: Stamp) {
    if let Some(status) = &shared.status {
        let events = std::mem::take(&mut *lock(&shared.events));
        for e in &events {
            let _ = status.write(e);
        }
    }
    // One envelope for the tick (formatting it per port costs more than the writes).
    let env = stamp.to_envelope();
    let env = Some(env.as_str());
    // The monitor twins: the same messages, at most every MONITOR_PERIOD of wall time.
    let now = std::time::Instant::now();
    let monitor = out.monitor_at.get().is_none_or(|t| now.duration_since(t) >= crate::proto::status::MONITOR_PERIOD);
    if monitor {
        out.monitor_at.set(Some(now));
    }
    for o in &out.parts {
        let _ = o.state_ext.write_encoded(&o.ext_buf, env);
        let _ = o.state.write_encoded(&o.state_buf, env);
        if monitor {
            let _ = o.monitor.write_encoded(&o.ext_buf, env);
        }
    }
    for o in &out.sensors {
        let _ = o.port.write_encoded(&o.buf, env);
        if let Some(m) = o.monitor.as_ref().filter(|_| monitor) {
            let _ = m.write_encoded(&o.buf, env);
        }
    }
    if let Some(c) = &out.clock {
        let _ = c.write(&clockproto::time_message(stamp.time));
    }
}

/// Finds a sensor server's sensors on the device, and its metadata.
pub(super) fn resolve_sensors(
    spec: &SensorServerSpec,
    dev: &mut dyn Device,
) -> Result<(SensorRt, [Vec<Metadata>; CATEGORIES]), HostError> {
    let bad = |m: String| HostError::Config(format!("sensor server {}: {m}", spec.name));
    let mut meta: [Vec<Metadata>; CATEGORIES] = Default::default();
    let mut ft = Vec::new();
    if !spec.ft.is_empty() {
        let s = dev.ft_sensors().ok_or_else(|| bad("the device has no F/T sensors".into()))?;
        for name in &spec.ft {
            let i = (0..s.ft_sensor_count())
                .find(|&i| s.ft_sensor_name(i).ok() == Some(name.as_str()))
                .ok_or_else(|| bad(format!("no F/T sensor {name:?} on the device")))?;
            ft.push(i);
            let frame = s.ft_sensor_frame(i)?.to_string();
            meta[Category::ForceTorque as usize].push(Metadata { name: name.clone(), frame, extra: String::new() });
        }
    }
    let mut imu = Vec::new();
    if !spec.imu.is_empty() {
        let s = dev.inertial_sensors().ok_or_else(|| bad("the device has no IMU".into()))?;
        for name in &spec.imu {
            let i = (0..s.imu_count())
                .find(|&i| s.imu_name(i).ok() == Some(name.as_str()))
                .ok_or_else(|| bad(format!("no IMU {name:?} on the device")))?;
            imu.push(i);
            let frame = s.imu_frame(i)?.to_string();
            for c in [Category::Gyroscopes, Category::Accelerometers, Category::Orientation] {
                meta[c as usize].push(Metadata { name: name.clone(), frame: frame.clone(), extra: String::new() });
            }
        }
    }
    match spec.kind {
        SensorServerKind::Analog if !(ft.len() == 1 && imu.is_empty()) => {
            return Err(bad("an analog server publishes exactly one F/T sensor".into()))
        }
        SensorServerKind::Inertial if !(imu.len() == 1 && ft.is_empty()) => {
            return Err(bad("an inertial server publishes exactly one IMU".into()))
        }
        SensorServerKind::MultipleAnalog if ft.is_empty() && imu.is_empty() => {
            return Err(bad("it publishes no sensor".into()))
        }
        SensorServerKind::BaseState if !(ft.is_empty() && imu.is_empty()) => {
            return Err(bad("a base-state server publishes the base, no F/T sensor or IMU".into()))
        }
        SensorServerKind::BaseState => {
            let link = spec.base_link.as_deref().ok_or_else(|| bad("base_link names the link it publishes".into()))?;
            let root = dev.simulation().and_then(|s| s.base_link().map(str::to_string));
            if root.as_deref() != Some(link) {
                return Err(bad(format!(
                    "the device's floating base is {}, not {link:?}: only it is published",
                    root.map_or("none (a fixed base or not a simulation)".to_string(), |r| format!("{r:?}"))
                )));
            }
        }
        _ => {}
    }
    let mut data = SensorData::default();
    for (c, m) in data.categories.iter_mut().zip(&meta) {
        let width = |_: &Metadata| Measurement { values: Vec::with_capacity(6), time: 0.0 };
        *c = m.iter().map(width).collect();
    }
    Ok((SensorRt { spec: spec.clone(), ft, imu, data, base: [f64::NAN; 18] }, meta))
}

pub(super) fn open_sensor_ports(
    net: &Network,
    spec: &SensorServerSpec,
    meta: [Vec<Metadata>; CATEGORIES],
) -> Result<SensorPorts, HostError> {
    match spec.kind {
        SensorServerKind::MultipleAnalog => {
            let base = spec.name.trim_end_matches('/');
            let stream = open(net, &format!("{base}/measures:o"), None)?;
            let rpc = rpc_server(net, &format!("{base}/rpc:o"))?;
            let reply = sensorproto::metadata_reply(&meta);
            rpc.serve(move |req| {
                if sensorproto::is_get_metadata(req) {
                    reply.clone()
                } else if req.get(0).and_then(Value::as_word).as_deref() == Some("help") {
                    Bottle::from_values(vec![
                        Value::from("many"),
                        Value::List(Bottle::from_values(vec![Value::from("getMetadata")])),
                    ])
                } else {
                    fail(format!("{}: this server answers getMetadata", req.to_text()))
                }
            });
            Ok(SensorPorts { stream, rpc: Some(rpc), monitor: None })
        }
        SensorServerKind::Analog | SensorServerKind::Inertial | SensorServerKind::BaseState => {
            Ok(SensorPorts { stream: open(net, &spec.name, None)?, rpc: None, monitor: None })
        }
    }
}

/// Reads every sensor server's measurements (wire units: degrees for angles and rates).
pub(super) fn read_sensors(slot: &mut Slot) -> Result<(), DeviceError> {
    let dev = &mut *slot.dev;
    for rt in &mut slot.sensors {
        if rt.spec.kind == SensorServerKind::BaseState {
            rt.base = dev.simulation().and_then(|s| s.base_state()).map_or([f64::NAN; 18], |b| b.values);
            continue;
        }
        if !rt.ft.is_empty() {
            let s = dev.ft_sensors().ok_or(DeviceError::NotImplemented("F/T sensors"))?;
            for (k, &i) in rt.ft.iter().enumerate() {
                let mut w = [0.0; 6];
                let stamp = s.ft_measure(i, &mut w)?;
                let m = &mut rt.data.categories[Category::ForceTorque as usize][k];
                m.values.clear();
                m.values.extend_from_slice(&w);
                m.time = stamp.time;
            }
        }
        if !rt.imu.is_empty() {
            let s = dev.inertial_sensors().ok_or(DeviceError::NotImplemented("IMUs"))?;
            for (k, &i) in rt.imu.iter().enumerate() {
                let (m, stamp) = s.imu_measure(i)?;
                for (c, v, scale) in [
                    (Category::Gyroscopes, m.gyro, 180.0 / std::f64::consts::PI),
                    (Category::Accelerometers, m.accel, 1.0),
                    (Category::Orientation, m.rpy, 180.0 / std::f64::consts::PI),
                ] {
                    let x = &mut rt.data.categories[c as usize][k];
                    x.values.clear();
                    x.values.extend(v.iter().map(|a| a * scale));
                    x.time = stamp.time;
                }
            }
        }
    }
    Ok(())
}

pub(super) struct SensorPorts {
    pub(super) stream: Port,
    pub(super) rpc: Option<RpcServer>,
    /// The stream's monitor twin (opened by the host).
    pub(super) monitor: Option<Port>,
}
