//! Six-axis force/torque sensor metadata from a URDF's top-level
//! `<sensor type="force_torque">` elements (which urdf-rs does not read).

use quick_xml::events::Event;
use quick_xml::Reader;

use crate::spatial::Se3;

/// In which frame a sensor expresses its wrench.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FtFrame {
    /// The sensor frame (the sensor joint's frame composed with the sensor's `<origin>`).
    Sensor,
    /// The child link's frame.
    Child,
    /// The parent link's frame.
    Parent,
}

/// Which wrench a sensor measures.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MeasureDirection {
    /// The wrench the child side exerts on the parent side.
    ChildToParent,
    /// The wrench the parent side exerts on the child side.
    ParentToChild,
}

/// A six-axis F/T sensor as the URDF declares it.
#[derive(Clone, Debug, PartialEq)]
pub struct FtSensorSpec {
    /// Sensor name (e.g. `l_leg_ft`).
    pub name: String,
    /// The (fixed) joint it sits in (e.g. `l_leg_ft_sensor`).
    pub joint: String,
    /// Frame of the measurement.
    pub frame: FtFrame,
    /// Direction of the measured wrench.
    pub direction: MeasureDirection,
    /// The `<origin>` of the sensor in the joint frame.
    pub origin: Se3,
}

/// Errors reading sensor elements.
#[derive(Debug, thiserror::Error)]
pub enum SensorError {
    /// The XML is malformed.
    #[error("URDF XML: {0}")]
    Xml(String),
    /// A sensor element lacks something.
    #[error("sensor {sensor:?}: {problem}")]
    Bad {
        /// The sensor.
        sensor: String,
        /// What is wrong.
        problem: String,
    },
}

fn numbers(s: &str) -> Option<[f64; 3]> {
    let v: Vec<f64> = s.split_whitespace().map(|x| x.parse().ok()).collect::<Option<_>>()?;
    (v.len() == 3).then(|| [v[0], v[1], v[2]])
}

/// A sensor element being read: name, parent joint, frame, direction, origin.
type Partial = (String, Option<String>, Option<FtFrame>, Option<MeasureDirection>, Se3);

/// Reads the force/torque sensors declared directly under `<robot>` (those inside
/// `<gazebo>` are simulator plug-in configuration and are skipped).
pub fn force_torque_sensors(urdf: &str) -> Result<Vec<FtSensorSpec>, SensorError> {
    let mut r = Reader::from_str(urdf);
    let mut out = Vec::new();
    // Element path from the root, to know where we are.
    let mut path: Vec<String> = Vec::new();
    let mut cur: Option<Partial> = None;
    let mut text_target: Option<String> = None;
    loop {
        let ev = r.read_event().map_err(|e| SensorError::Xml(e.to_string()))?;
        match ev {
            Event::Start(ref e) | Event::Empty(ref e) => {
                let name = String::from_utf8_lossy(e.name().as_ref()).into_owned();
                let attr = |k: &str| -> Option<String> {
                    e.attributes()
                        .flatten()
                        .find(|a| a.key.as_ref() == k.as_bytes())
                        .map(|a| String::from_utf8_lossy(&a.value).into_owned())
                };
                let top_level_sensor = name == "sensor" && path.len() == 1 && path[0] == "robot";
                if top_level_sensor && attr("type").as_deref() == Some("force_torque") {
                    let sname = attr("name").unwrap_or_default();
                    cur = Some((sname, None, None, None, Se3::IDENTITY));
                } else if let Some(c) = cur.as_mut() {
                    match name.as_str() {
                        "parent" => c.1 = attr("joint"),
                        "origin" => {
                            let xyz = attr("xyz").and_then(|s| numbers(&s)).unwrap_or([0.0; 3]);
                            let rpy = attr("rpy").and_then(|s| numbers(&s)).unwrap_or([0.0; 3]);
                            c.4 = Se3::from_xyz_rpy(xyz, rpy);
                        }
                        "frame" | "measure_direction" => text_target = Some(name.clone()),
                        _ => {}
                    }
                }
                if matches!(ev, Event::Start(_)) {
                    path.push(name);
                }
            }
            Event::Text(t) => {
                if let (Some(target), Some(c)) = (text_target.as_deref(), cur.as_mut()) {
                    let v = String::from_utf8_lossy(t.as_ref()).trim().to_string();
                    if target == "frame" {
                        c.2 = Some(match v.as_str() {
                            "sensor" => FtFrame::Sensor,
                            "child" => FtFrame::Child,
                            "parent" => FtFrame::Parent,
                            other => {
                                return Err(SensorError::Bad {
                                    sensor: c.0.clone(),
                                    problem: format!("unknown frame {other:?}"),
                                })
                            }
                        });
                    } else {
                        c.3 = Some(match v.as_str() {
                            "child_to_parent" => MeasureDirection::ChildToParent,
                            "parent_to_child" => MeasureDirection::ParentToChild,
                            other => {
                                return Err(SensorError::Bad {
                                    sensor: c.0.clone(),
                                    problem: format!("unknown measure_direction {other:?}"),
                                })
                            }
                        });
                    }
                }
            }
            Event::End(_) => {
                text_target = None;
                let name = path.pop().unwrap_or_default();
                if name == "sensor" && path.len() == 1 {
                    if let Some((sname, joint, frame, dir, origin)) = cur.take() {
                        let joint = joint.ok_or_else(|| SensorError::Bad {
                            sensor: sname.clone(),
                            problem: "no <parent joint=...>".into(),
                        })?;
                        out.push(FtSensorSpec {
                            name: sname,
                            joint,
                            frame: frame.unwrap_or(FtFrame::Child),
                            direction: dir.unwrap_or(MeasureDirection::ChildToParent),
                            origin,
                        });
                    }
                }
            }
            Event::Eof => break,
            _ => {}
        }
    }
    Ok(out)
}
