//! One control-board part (`/icubSim/left_leg`): a name and an ordered subset of one
//! device's axes, with the unit conversion between our traits (radians) and YARP's wire
//! (degrees for revolute joints).

use crate::device::Device;
use crate::error::{DeviceError, Result};
use crate::interfaces::JointType;

/// What a configuration names: the part and its device axes, by name, in part order.
#[derive(Clone, Debug, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct PartSpec {
    /// The part's name (the port prefix is `/<robot>/<name>`).
    pub name: String,
    /// The device's axis names, in the part's axis order.
    pub axes: Vec<String>,
}

/// A part resolved against its device.
#[derive(Clone, Debug)]
pub struct Part {
    /// The part's name.
    pub name: String,
    /// Device axis of each part axis.
    pub axes: Vec<usize>,
    /// Axis names.
    pub names: Vec<String>,
    /// Joint kinds.
    pub types: Vec<JointType>,
    /// Wire units per SI unit, per axis.
    pub scale: Vec<f64>,
}

impl Part {
    /// Finds every named axis on the device; an unknown or repeated name is an error.
    pub fn resolve(spec: &PartSpec, dev: &dyn Device) -> Result<Part> {
        let info = dev.axis_info().ok_or(DeviceError::NotImplemented("axis info"))?;
        if spec.axes.is_empty() {
            return Err(DeviceError::Config(format!("part {:?} has no axes", spec.name)));
        }
        let mut axes = Vec::with_capacity(spec.axes.len());
        let mut types = Vec::with_capacity(spec.axes.len());
        for name in &spec.axes {
            let a = info
                .axis_index(name)
                .map_err(|_| DeviceError::Config(format!("part {:?}: the device has no axis {name:?}", spec.name)))?;
            if axes.contains(&a) {
                return Err(DeviceError::Config(format!("part {:?}: axis {name:?} is listed twice", spec.name)));
            }
            axes.push(a);
            types.push(info.joint_type(a)?);
        }
        Ok(Part {
            name: spec.name.clone(),
            axes,
            names: spec.axes.clone(),
            scale: types.iter().map(|t| t.wire_scale()).collect(),
            types,
        })
    }

    /// Number of axes.
    pub fn len(&self) -> usize {
        self.axes.len()
    }

    /// Never true (a part has at least one axis).
    pub fn is_empty(&self) -> bool {
        self.axes.is_empty()
    }

    /// The device axis of part axis `j`, or an out-of-range error.
    pub fn device_axis(&self, j: usize) -> Result<usize> {
        self.axes.get(j).copied().ok_or(DeviceError::OutOfRange { what: "axis", index: j, count: self.axes.len() })
    }

    /// A part axis from a wire integer.
    pub fn axis_from_wire(&self, j: i64) -> Result<usize> {
        usize::try_from(j).ok().filter(|&j| j < self.axes.len()).ok_or(DeviceError::OutOfRange {
            what: "axis",
            index: j.max(0) as usize,
            count: self.axes.len(),
        })
    }
}
