//! The immutable model: bodies, joints and frames, built from a URDF with urdf-rs.
//!
//! Fixed joints (and joints not kept in a reduced model, locked at given values) are merged
//! into their parent body; every URDF link stays addressable as a frame. Body frames are the
//! frames of the URDF child links of the kept joints.

use std::collections::HashMap;
use std::path::Path;

use crate::spatial::{axis_angle, Inertia, Se3, V3};

/// Errors building a model.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// The URDF could not be read or parsed.
    #[error("cannot read URDF {path}: {message}")]
    Urdf {
        /// The file.
        path: String,
        /// The parser's message.
        message: String,
    },
    /// A requested joint is not in the URDF.
    #[error("joint {0:?} is not in the URDF")]
    UnknownJoint(String),
    /// A requested joint cannot move (fixed) or is of an unsupported type.
    #[error("joint {name:?} is {kind}, not a revolute, continuous or prismatic joint")]
    UnsupportedJoint {
        /// Its name.
        name: String,
        /// Its type.
        kind: String,
    },
    /// The base link is missing.
    #[error("base link {0:?} is not in the URDF")]
    UnknownLink(String),
    /// A joint was listed twice.
    #[error("joint {0:?} is listed twice")]
    DuplicateJoint(String),
    /// A value is not finite or not physical.
    #[error("{0}")]
    Invalid(String),
}

/// Kind of a kept joint.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum JointKind {
    /// Rotation about the axis.
    Revolute,
    /// Translation along the axis.
    Prismatic,
}

/// A kept (moving) joint.
#[derive(Clone, Debug, PartialEq)]
pub struct Joint {
    /// URDF name.
    pub name: String,
    /// Revolute or prismatic.
    pub kind: JointKind,
    /// Unit axis in the body (child link) frame.
    pub axis: V3,
    /// Position limits (lower, upper); infinite for continuous joints.
    pub limits: (f64, f64),
    /// Velocity limit.
    pub velocity_limit: f64,
    /// Effort limit.
    pub effort_limit: f64,
    /// URDF `<dynamics damping>`: viscous friction (N m s/rad or N s/m), 0 if not given.
    /// The dynamics algorithms leave it out; a simulator or a regressor adds `−damping · q̇`.
    pub damping: f64,
    /// The body this joint moves.
    pub body: usize,
}

/// A rigid body of the reduced tree (a kept joint's child link, with every link fixed to it).
#[derive(Clone, Debug, PartialEq)]
pub struct Body {
    /// Name of its URDF link.
    pub name: String,
    /// Parent body (`None` for the base).
    pub parent: Option<usize>,
    /// The joint moving it (`None` for the base).
    pub joint: Option<usize>,
    /// Placement of the joint frame in the parent body frame, at zero joint position.
    pub placement: Se3,
    /// Inertia of the body and everything merged into it, in its frame.
    pub inertia: Inertia,
    /// Velocity index of its joint (`None` for the base).
    pub v_index: Option<usize>,
}

/// An addressable frame: a URDF link, attached to a body.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// Name (the URDF link name).
    pub name: String,
    /// The body it moves with.
    pub body: usize,
    /// Its placement in the body frame.
    pub placement: Se3,
}

/// A six-axis F/T sensor of the model.
#[derive(Clone, Debug, PartialEq)]
pub struct FtSensor {
    /// Sensor name (also the name of its frame).
    pub name: String,
    /// The fixed joint it sits in.
    pub joint: String,
    /// Parent link of that joint.
    pub parent_link: String,
    /// Child link of that joint.
    pub child_link: String,
    /// Every link on the child side (the child link's subtree).
    pub child_side: Vec<String>,
    /// Frame (index into [`Model::frames`]) in which the wrench is expressed.
    pub frame: usize,
    /// Which wrench is measured.
    pub direction: crate::sensors::MeasureDirection,
    /// How the sensor splits the tree: what lies beyond it, seen from the model's base.
    pub split: FtSplit,
}

/// Where an F/T sensor cuts the reduced tree. The sensor's fixed joint is merged into one
/// body; the links of that body on the far side of the sensor (seen from the base), with the
/// bodies hanging from them, form the *downstream* part. With the URDF root as base this is
/// the sensor's child side; in a model re-rooted beyond the sensor it is the parent side.
#[derive(Clone, Debug, PartialEq)]
pub struct FtSplit {
    /// The body that contains the sensor's joint.
    pub body: usize,
    /// Whether the downstream part is the URDF child side of the sensor.
    pub downstream_is_child: bool,
    /// Inertia of the downstream links merged into `body`, in `body`'s frame.
    pub downstream_inertia: Inertia,
    /// Bodies whose parent is `body` and that hang from the downstream part.
    pub downstream_bodies: Vec<usize>,
    /// Frames attached to `body` on the downstream part (wrenches applied there pass through
    /// the sensor).
    pub downstream_frames: Vec<usize>,
}

/// A box-shaped collision element of a URDF link (iCub's soles are such boxes: the contact
/// patches of the balancing controllers lie on their bottom faces).
#[derive(Clone, Debug, PartialEq)]
pub struct CollisionBox {
    /// The frame of its link ([`Model::frames`]).
    pub frame: usize,
    /// The box's centre and axes in that frame.
    pub placement: Se3,
    /// Its edge lengths along its own axes (m).
    pub size: V3,
}

/// An immutable floating-base (or fixed-base) kinematic tree.
#[derive(Clone, Debug)]
pub struct Model {
    /// Robot name from the URDF.
    pub name: String,
    /// Bodies, parents before children; body 0 is the base.
    pub bodies: Vec<Body>,
    /// Kept joints, in the order they were requested: joint `k` has velocity index
    /// `base_dofs() + k`.
    pub joints: Vec<Joint>,
    /// Every URDF link as a frame, then every joint (named after it: its URDF child link's
    /// frame) and every F/T sensor.
    pub frames: Vec<Frame>,
    /// Six-axis F/T sensors declared by the URDF (`<sensor type="force_torque">`).
    pub ft_sensors: Vec<FtSensor>,
    /// Gravity in the world frame (m/s², default (0, 0, −9.81)).
    pub gravity: V3,
    /// Whether the base floats (6 velocity DoFs) or is fixed to the world.
    pub floating: bool,
    /// The URDF's box collision elements, by link frame (other shapes are not kept).
    pub collision_boxes: Vec<CollisionBox>,
    frame_index: HashMap<String, usize>,
    joint_index: HashMap<String, usize>,
}

/// How to build a model from a URDF.
#[derive(Clone, Debug, Default)]
pub struct ModelOptions<'a> {
    /// The base link (default: the URDF root).
    pub base: Option<&'a str>,
    /// The joints to keep, in this order; `None` keeps every revolute, continuous and
    /// prismatic joint in URDF order.
    pub joints: Option<&'a [&'a str]>,
    /// Positions at which joints that are not kept are locked (default 0).
    pub locked: &'a [(&'a str, f64)],
    /// A base fixed to the world instead of floating.
    pub fixed_base: bool,
}

impl Model {
    /// Loads a URDF file.
    pub fn from_urdf_file(path: impl AsRef<Path>, opts: &ModelOptions<'_>) -> Result<Model, ModelError> {
        let p = path.as_ref();
        let text = std::fs::read_to_string(p)
            .map_err(|e| ModelError::Urdf { path: p.display().to_string(), message: e.to_string() })?;
        Model::from_urdf_text(&text, &p.display().to_string(), opts)
    }

    /// Loads a URDF given as text.
    pub fn from_urdf_str(text: &str, opts: &ModelOptions<'_>) -> Result<Model, ModelError> {
        Model::from_urdf_text(text, "<string>", opts)
    }

    fn from_urdf_text(text: &str, path: &str, opts: &ModelOptions<'_>) -> Result<Model, ModelError> {
        let robot = urdf_rs::read_from_string(text)
            .map_err(|e| ModelError::Urdf { path: path.into(), message: e.to_string() })?;
        let sensors = crate::sensors::force_torque_sensors(text)
            .map_err(|e| ModelError::Urdf { path: path.into(), message: e.to_string() })?;
        Model::build(&robot, &sensors, opts)
    }

    /// Builds the model from a parsed URDF (without F/T sensors: urdf-rs does not read them;
    /// use [`Model::from_urdf_file`] or [`Model::from_urdf_str`] to get them).
    pub fn from_urdf(robot: &urdf_rs::Robot, opts: &ModelOptions<'_>) -> Result<Model, ModelError> {
        Model::build(robot, &[], opts)
    }

    fn build(
        robot: &urdf_rs::Robot,
        sensors: &[crate::sensors::FtSensorSpec],
        opts: &ModelOptions<'_>,
    ) -> Result<Model, ModelError> {
        let links: HashMap<&str, &urdf_rs::Link> = robot.links.iter().map(|l| (l.name.as_str(), l)).collect();
        let mut children: HashMap<&str, Vec<&urdf_rs::Joint>> = HashMap::new();
        let mut has_parent: HashMap<&str, bool> = HashMap::new();
        for j in &robot.joints {
            children.entry(j.parent.link.as_str()).or_default().push(j);
            has_parent.insert(j.child.link.as_str(), true);
        }
        let root = robot
            .links
            .iter()
            .find(|l| !has_parent.contains_key(l.name.as_str()))
            .map(|l| l.name.clone())
            .ok_or_else(|| ModelError::Invalid("the URDF has no root link".into()))?;
        let base = opts.base.unwrap_or(&root);
        if !links.contains_key(base) {
            return Err(ModelError::UnknownLink(base.to_string()));
        }
        let movable = |j: &urdf_rs::Joint| {
            matches!(
                j.joint_type,
                urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous | urdf_rs::JointType::Prismatic
            )
        };
        let keep: Vec<String> = match opts.joints {
            Some(list) => {
                let mut seen = std::collections::HashSet::new();
                for name in list {
                    let j = robot
                        .joints
                        .iter()
                        .find(|j| j.name == *name)
                        .ok_or_else(|| ModelError::UnknownJoint(name.to_string()))?;
                    if !movable(j) {
                        return Err(ModelError::UnsupportedJoint {
                            name: name.to_string(),
                            kind: format!("{:?}", j.joint_type).to_lowercase(),
                        });
                    }
                    if !seen.insert(*name) {
                        return Err(ModelError::DuplicateJoint(name.to_string()));
                    }
                }
                list.iter().map(|s| s.to_string()).collect()
            }
            None => robot.joints.iter().filter(|j| movable(j)).map(|j| j.name.clone()).collect(),
        };
        for (name, v) in opts.locked {
            if !robot.joints.iter().any(|j| j.name == *name) {
                return Err(ModelError::UnknownJoint(name.to_string()));
            }
            if !v.is_finite() {
                return Err(ModelError::Invalid(format!("locked position of {name} is not finite")));
            }
            if keep.iter().any(|k| k == name) {
                return Err(ModelError::Invalid(format!("joint {name} is both kept and locked")));
            }
        }
        let keep_index: HashMap<&str, usize> = keep.iter().enumerate().map(|(i, n)| (n.as_str(), i)).collect();

        let base_dofs = if opts.fixed_base { 0 } else { 6 };
        let mut bodies = vec![Body {
            name: base.to_string(),
            parent: None,
            joint: None,
            placement: Se3::IDENTITY,
            inertia: link_inertia(links[base])?,
            v_index: None,
        }];
        let mut frames = vec![Frame { name: base.to_string(), body: 0, placement: Se3::IDENTITY }];
        // Every joint's frame (at zero motion for kept joints), by joint name.
        let mut joint_frames: Vec<Frame> = Vec::new();
        let mut joints: Vec<Option<Joint>> = vec![None; keep.len()];
        // Every joint seen from both of its links: from the parent it is walked forward, from the
        // child (when the base is not the URDF root) backward.
        let mut adjacent: HashMap<&str, Vec<(&urdf_rs::Joint, bool)>> = HashMap::new();
        for j in &robot.joints {
            adjacent.entry(j.parent.link.as_str()).or_default().push((j, true));
            adjacent.entry(j.child.link.as_str()).or_default().push((j, false));
        }
        let mut walked: std::collections::HashSet<&str> = std::collections::HashSet::new();
        // Depth-first walk: (link, body it belongs to, placement of the link in that body).
        let mut stack: Vec<(&str, usize, Se3)> = vec![(base, 0, Se3::IDENTITY)];
        while let Some((link, body, x)) = stack.pop() {
            let Some(js) = adjacent.get(link) else {
                continue;
            };
            for &(j, forward) in js.iter().rev() {
                if !walked.insert(j.name.as_str()) {
                    continue;
                }
                let origin = Se3::from_xyz_rpy(j.origin.xyz.0, j.origin.rpy.0);
                let next = if forward { j.child.link.as_str() } else { j.parent.link.as_str() };
                let next_link = links.get(next).ok_or_else(|| ModelError::UnknownLink(next.to_string()))?;
                let axis = {
                    let a = V3::new(j.axis.xyz.0[0], j.axis.xyz.0[1], j.axis.xyz.0[2]);
                    if movable(j) && (a.norm() <= 1e-12 || !a.norm().is_finite()) {
                        return Err(ModelError::Invalid(format!("joint {} has a zero axis", j.name)));
                    }
                    if a.norm() > 0.0 {
                        a / a.norm()
                    } else {
                        a
                    }
                };
                match keep_index.get(j.name.as_str()) {
                    Some(&k) => {
                        // Forward: the body frame is the child link's, placed at the joint origin.
                        // Backward: the URDF child is the current link, child = Jp·motion(q), so the
                        // new body frame Jp sits at the current link's frame and moves by
                        // motion(q)⁻¹ (the axis reversed); the URDF parent is at origin⁻¹ in it.
                        let (placement, body_axis, next_in_body) = if forward {
                            (x.compose(&origin), axis, Se3::IDENTITY)
                        } else {
                            (x, -axis, origin.inverse())
                        };
                        let nb = bodies.len();
                        bodies.push(Body {
                            name: next.to_string(),
                            parent: Some(body),
                            joint: Some(k),
                            placement,
                            inertia: link_inertia(next_link)?.transformed(&next_in_body),
                            v_index: Some(base_dofs + k),
                        });
                        let kind = if j.joint_type == urdf_rs::JointType::Prismatic {
                            JointKind::Prismatic
                        } else {
                            JointKind::Revolute
                        };
                        let limits = if j.joint_type == urdf_rs::JointType::Continuous {
                            (f64::NEG_INFINITY, f64::INFINITY)
                        } else {
                            (j.limit.lower, j.limit.upper)
                        };
                        joints[k] = Some(Joint {
                            name: j.name.clone(),
                            kind,
                            axis: body_axis,
                            limits,
                            velocity_limit: j.limit.velocity,
                            effort_limit: j.limit.effort,
                            damping: j.dynamics.as_ref().map_or(0.0, |d| d.damping),
                            body: nb,
                        });
                        frames.push(Frame { name: next.to_string(), body: nb, placement: next_in_body });
                        // The joint's frame is its URDF child link's: the new body's for forward joints, the
                        // current link for backward ones.
                        let jf = if forward {
                            Frame { name: j.name.clone(), body: nb, placement: Se3::IDENTITY }
                        } else {
                            Frame { name: j.name.clone(), body, placement: x }
                        };
                        joint_frames.push(jf);
                        stack.push((next, nb, next_in_body));
                    }
                    None => {
                        // Fixed, or locked at its given position: merged into this body.
                        let q = opts.locked.iter().find(|(n, _)| *n == j.name).map(|(_, v)| *v).unwrap_or(0.0);
                        let motion = match j.joint_type {
                            urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous => {
                                Se3::new(axis_angle(&axis, q), V3::zeros())
                            }
                            urdf_rs::JointType::Prismatic => Se3::new(nalgebra::Matrix3::identity(), axis * q),
                            urdf_rs::JointType::Fixed => Se3::IDENTITY,
                            ref t => {
                                return Err(ModelError::UnsupportedJoint {
                                    name: j.name.clone(),
                                    kind: format!("{t:?}").to_lowercase(),
                                })
                            }
                        };
                        // The joint's frame is its URDF child link's (the current link when walking backward).
                        let (xc, joint_frame) = if forward {
                            let xc = x.compose(&origin).compose(&motion);
                            (xc, xc)
                        } else {
                            (x.compose(&motion.inverse()).compose(&origin.inverse()), x)
                        };
                        let inertia = link_inertia(next_link)?;
                        bodies[body].inertia = bodies[body].inertia.add(&inertia.transformed(&xc));
                        frames.push(Frame { name: next.to_string(), body, placement: xc });
                        joint_frames.push(Frame { name: j.name.clone(), body, placement: joint_frame });
                        stack.push((next, body, xc));
                    }
                }
            }
        }
        // Parents must precede children in `bodies` (the algorithms sweep in that order): the
        // depth-first construction guarantees it.
        let joints: Vec<Joint> = joints.into_iter().map(|j| j.expect("every kept joint was reached")).collect();
        // Joint frames, unless a link already has the name.
        for jf in joint_frames.iter() {
            if !frames.iter().any(|f| f.name == jf.name) {
                frames.push(jf.clone());
            }
        }
        let mut ft_sensors = Vec::new();
        for s in sensors {
            let j = robot
                .joints
                .iter()
                .find(|j| j.name == s.joint)
                .ok_or_else(|| ModelError::UnknownJoint(format!("{} (parent of sensor {})", s.joint, s.name)))?;
            let jf = joint_frames.iter().find(|f| f.name == s.joint).expect("every joint has a frame");
            let link_frame = |l: &str| {
                frames.iter().find(|f| f.name == l).map(|f| (f.body, f.placement)).unwrap_or((jf.body, jf.placement))
            };
            let (body, placement) = match s.frame {
                crate::sensors::FtFrame::Sensor => (jf.body, jf.placement.compose(&s.origin)),
                crate::sensors::FtFrame::Child => link_frame(&j.child.link),
                crate::sensors::FtFrame::Parent => link_frame(&j.parent.link),
            };
            let frame = match frames.iter().position(|f| f.name == s.name) {
                Some(i) => i,
                None => {
                    frames.push(Frame { name: s.name.clone(), body, placement });
                    frames.len() - 1
                }
            };
            let mut child_side = Vec::new();
            let mut todo = vec![j.child.link.as_str()];
            while let Some(l) = todo.pop() {
                child_side.push(l.to_string());
                if let Some(cs) = children.get(l) {
                    todo.extend(cs.iter().map(|c| c.child.link.as_str()));
                }
            }
            let split = ft_split(&bodies, &frames, robot, &links, jf.body, &child_side)?;
            ft_sensors.push(FtSensor {
                name: s.name.clone(),
                joint: s.joint.clone(),
                parent_link: j.parent.link.clone(),
                child_link: j.child.link.clone(),
                child_side,
                frame,
                direction: s.direction,
                split,
            });
        }
        let frame_index: HashMap<String, usize> = frames.iter().enumerate().map(|(i, f)| (f.name.clone(), i)).collect();
        let joint_index = joints.iter().enumerate().map(|(i, j)| (j.name.clone(), i)).collect();
        let mut collision_boxes = Vec::new();
        for l in &robot.links {
            let Some(&frame) = frame_index.get(l.name.as_str()) else { continue };
            for c in &l.collision {
                if let urdf_rs::Geometry::Box { size } = &c.geometry {
                    let size = V3::new(size.0[0], size.0[1], size.0[2]);
                    if size.iter().any(|v| !(v.is_finite() && *v >= 0.0)) {
                        return Err(ModelError::Invalid(format!("link {} has a box of size {size:?}", l.name)));
                    }
                    collision_boxes.push(CollisionBox {
                        frame,
                        placement: Se3::from_xyz_rpy(c.origin.xyz.0, c.origin.rpy.0),
                        size,
                    });
                }
            }
        }
        Ok(Model {
            name: robot.name.clone(),
            bodies,
            joints,
            frames,
            ft_sensors,
            gravity: V3::new(0.0, 0.0, -9.81),
            floating: !opts.fixed_base,
            collision_boxes,
            frame_index,
            joint_index,
        })
    }

    /// Velocity DoFs of the base: 6 when floating, 0 when fixed.
    pub fn base_dofs(&self) -> usize {
        if self.floating {
            6
        } else {
            0
        }
    }

    /// Number of kept joints.
    pub fn n_joints(&self) -> usize {
        self.joints.len()
    }

    /// Total velocity DoFs (`base_dofs() + n_joints()`).
    pub fn nv(&self) -> usize {
        self.base_dofs() + self.joints.len()
    }

    /// Index of a frame by name.
    pub fn frame(&self, name: &str) -> Option<usize> {
        self.frame_index.get(name).copied()
    }

    /// Index of a kept joint by name.
    pub fn joint(&self, name: &str) -> Option<usize> {
        self.joint_index.get(name).copied()
    }

    /// Total mass.
    pub fn total_mass(&self) -> f64 {
        self.bodies.iter().map(|b| b.inertia.mass).sum()
    }
}

/// The downstream part of the body `body` that holds a sensor whose URDF child side is
/// `child_side` (see [`FtSplit`]).
fn ft_split(
    bodies: &[Body],
    frames: &[Frame],
    robot: &urdf_rs::Robot,
    links: &HashMap<&str, &urdf_rs::Link>,
    body: usize,
    child_side: &[String],
) -> Result<FtSplit, ModelError> {
    let on_child = |link: &str| child_side.iter().any(|l| l == link);
    // The body frame is the link through which the body hangs from its parent (or the base):
    // the side holding it is upstream.
    let downstream_is_child = !on_child(&bodies[body].name);
    let downstream = |link: &str| on_child(link) == downstream_is_child;
    // A frame's link: itself for link frames, the URDF child link for joint frames.
    let frame_link = |name: &str| -> Option<String> {
        if links.contains_key(name) {
            return Some(name.to_string());
        }
        robot.joints.iter().find(|j| j.name == name).map(|j| j.child.link.clone())
    };
    let mut downstream_inertia = Inertia::ZERO;
    let mut downstream_frames = Vec::new();
    for (i, f) in frames.iter().enumerate() {
        if f.body != body {
            continue;
        }
        let Some(link) = frame_link(&f.name) else { continue };
        if !downstream(&link) {
            continue;
        }
        downstream_frames.push(i);
        if f.name == link {
            let inertia = link_inertia(links[link.as_str()])?;
            downstream_inertia = downstream_inertia.add(&inertia.transformed(&f.placement));
        }
    }
    let downstream_bodies =
        (0..bodies.len()).filter(|&c| bodies[c].parent == Some(body) && downstream(&bodies[c].name)).collect();
    Ok(FtSplit { body, downstream_is_child, downstream_inertia, downstream_bodies, downstream_frames })
}

fn link_inertia(l: &urdf_rs::Link) -> Result<Inertia, ModelError> {
    let i = &l.inertial;
    let m = i.mass.value;
    if m.is_nan() || m < 0.0 || !m.is_finite() {
        return Err(ModelError::Invalid(format!("link {} has mass {m}", l.name)));
    }
    let t = &i.inertia;
    let local = nalgebra::Matrix3::new(t.ixx, t.ixy, t.ixz, t.ixy, t.iyy, t.iyz, t.ixz, t.iyz, t.izz);
    if local.iter().any(|x| !x.is_finite()) {
        return Err(ModelError::Invalid(format!("link {} has a non-finite inertia", l.name)));
    }
    let o = Se3::from_xyz_rpy(i.origin.xyz.0, i.origin.rpy.0);
    Ok(Inertia { mass: m, com: o.pos, rot: o.rot * local * o.rot.transpose() })
}
