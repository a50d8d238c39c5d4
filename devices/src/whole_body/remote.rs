//! The WBI over a remote iCub, found by its robot-interface's port names.

use wbi::interface::WbiError;
use wbi::Model;

use super::{WholeBody, WholeBodyConfig};
use crate::device::Device;
use crate::error::DeviceError;
use crate::nwc::{Network, RemoteControlBoard, RemoteSensors};

/// The iCub's control-board parts, as its robot-interface serves them (`/ROBOT/PART/...`).
pub const ICUB_PARTS: [&str; 5] = ["torso", "left_arm", "right_arm", "left_leg", "right_leg"];
/// The F/T servers the base estimator needs: the feet's.
pub const ICUB_FOOT_FT: [&str; 2] = ["left_foot", "right_foot"];

/// The Whole-Body Interface over a remote iCub, as any remote controller builds it: the
/// robot's control boards and its feet's F/T servers, under the robot's port prefix `robot`
/// (e.g. `/icubSim`) with ours under `local` (e.g. `/wbc`), found through `net`'s name server.
/// `parts` names the boards; by default (`None`) the `all_joints` board when the robot serves
/// it (one state stream for the whole body), else [`ICUB_PARTS`]. The state streams use the
/// `fast_tcp` carrier.
pub fn remote_icub(
    net: &Network,
    model: Model,
    robot: &str,
    local: &str,
    parts: Option<&[&str]>,
    cfg: WholeBodyConfig,
) -> Result<WholeBody, WbiError> {
    let comm = |what: String| move |e: DeviceError| WbiError::Communication(format!("{what}: {e}"));
    let parts: &[&str] = match parts {
        Some(p) => p,
        None if net.client().and_then(|c| c.query(&format!("{robot}/all_joints/rpc:i")).ok().flatten()).is_some() => {
            &["all_joints"]
        }
        None => &ICUB_PARTS,
    };
    let mut boards: Vec<Box<dyn Device>> = Vec::new();
    for &p in parts {
        let mut params = crate::nwc::RemoteParams::new(&format!("{robot}/{p}"), &format!("{local}/{p}"));
        params.state_carrier = Some("fast_tcp".into());
        let b = RemoteControlBoard::connect(net, params).map_err(comm(format!("connecting to {robot}/{p}")))?;
        // A whole-body controller streams: watched from its first reference where the server
        // offers it (ours); a YARP server refuses the request, and its own rules apply.
        if let Err(e) = b.request_watchdog(true) {
            tracing::debug!("{robot}/{p}: no watchdog on request ({e})");
        }
        boards.push(Box::new(b));
    }
    let mut sensors: Vec<Box<dyn Device>> = Vec::new();
    for s in ICUB_FOOT_FT {
        // In lockstep the server republishes a paused state every 5 ms: allow 50 ms.
        let p = crate::nwc::RemoteSensorParams {
            remote: format!("{robot}/{s}"),
            local: format!("{local}/{s}"),
            timeout: 0.05,
        };
        sensors.push(Box::new(RemoteSensors::connect(net, p).map_err(comm(format!("connecting to {robot}/{s}")))?));
    }
    WholeBody::new(model, boards, sensors, cfg)
}
