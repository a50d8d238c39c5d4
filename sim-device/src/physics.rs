//! The rapier3d world: the robot as one reduced-coordinate multibody built from a
//! [`wbi::Model`] (so the simulator and the controllers' model are the same tree), a floor,
//! and floor-only contacts.
//!
//! Facts this rests on (`shared/design/sim-notes.md`, checked again by the tests): joint
//! torques are exact when applied as a pair of opposite body torques about the joint axis;
//! rapier's default per-DoF damping must be zeroed; a multibody root's generalized linear
//! velocity is the velocity of its rigid body's centre of mass, so the root rigid body is
//! placed with its frame at the base's centre of mass.

use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Vector3};
use rapier3d_f64::glamx::{DMat3, DQuat, DVec3};
use rapier3d_f64::prelude::*;
use wbi::dynamics::{self, Data, State};
use wbi::ft::FrameWrench;
use wbi::model::JointKind;
use wbi::spatial::{Force, Se3};
use wbi::Model;

use crate::SimError;

fn v3(v: &Vector3<f64>) -> DVec3 {
    DVec3::new(v.x, v.y, v.z)
}

fn nv3(v: DVec3) -> Vector3<f64> {
    Vector3::new(v.x, v.y, v.z)
}

fn dmat3(r: &Matrix3<f64>) -> DMat3 {
    DMat3::from_cols(
        DVec3::new(r[(0, 0)], r[(1, 0)], r[(2, 0)]),
        DVec3::new(r[(0, 1)], r[(1, 1)], r[(2, 1)]),
        DVec3::new(r[(0, 2)], r[(1, 2)], r[(2, 2)]),
    )
}

fn quat(r: &Matrix3<f64>) -> DQuat {
    DQuat::from_mat3(&dmat3(r)).normalize()
}

fn mat(q: DQuat) -> Matrix3<f64> {
    let m = DMat3::from_quat(q);
    Matrix3::from_columns(&[nv3(m.x_axis), nv3(m.y_axis), nv3(m.z_axis)])
}

fn pose(x: &Se3) -> Pose {
    Pose::from_parts(v3(&x.pos), quat(&x.rot))
}

fn se3(p: &Pose) -> Se3 {
    Se3::new(mat(p.rotation), nv3(p.translation))
}

/// A collider on the robot and where it sits.
#[derive(Clone, Debug)]
pub struct RobotCollider {
    /// Rapier handle.
    pub handle: ColliderHandle,
    /// Model body it is attached to.
    pub body: usize,
    /// Model frame of the URDF link whose collision it is.
    pub frame: usize,
    /// URDF link name.
    pub link: String,
}

/// Which collision shapes the robot gets.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Collisions {
    /// Only the URDF's primitive shapes (on iCub: the two sole boxes).
    Primitives,
    /// Primitives, and the convex hull of every link's collision mesh (so a falling robot
    /// lands on the floor). Links never collide with each other either way.
    PrimitivesAndMeshHulls,
}

/// How to build the world.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WorldOptions {
    /// Time step (s).
    pub dt: f64,
    /// Constraint-solver iterations.
    pub solver_iterations: usize,
    /// Gap (m) below which colliders get contact constraints.
    pub prediction_distance: f64,
    /// Friction coefficient of every collider.
    pub friction: f64,
    /// Root fixed to the world.
    pub fixed_base: bool,
    /// Which shapes collide with the floor.
    pub collisions: Collisions,
}

/// The simulated world.
pub struct World {
    /// rapier's state.
    pub world: PhysicsWorld,
    /// Rigid body of each model body.
    pub bodies: Vec<RigidBodyHandle>,
    /// Offset of each rigid body's frame in its model body's frame (the base's centre of mass
    /// for the root, identity otherwise).
    offsets: Vec<Se3>,
    /// Multibody link id of each model body.
    links: Vec<usize>,
    /// A handle of the robot's multibody.
    mb_handle: Option<MultibodyJointHandle>,
    /// Robot colliders.
    pub colliders: Vec<RobotCollider>,
    /// The floor collider.
    pub floor: ColliderHandle,
    fixed_base: bool,
    /// Scratch: joint axis of each body in world coordinates, from the last state read.
    axes_world: Vec<Vector3<f64>>,
}

/// Collision memberships: robot links touch the floor, never each other.
const ROBOT: Group = Group::GROUP_1;
const FLOOR: Group = Group::GROUP_2;

impl World {
    /// Builds the world with the robot in configuration `st` (velocities ignored).
    /// `urdf` is the parsed `urdf_path` (its collision shapes; meshes are found next to it).
    pub fn new(
        model: &Model,
        urdf: &urdf_rs::Robot,
        urdf_path: &Path,
        st: &State,
        opts: &WorldOptions,
    ) -> Result<World, SimError> {
        let WorldOptions { dt, solver_iterations, prediction_distance, friction, fixed_base, collisions } = *opts;
        let mut world = PhysicsWorld::new();
        world.gravity = v3(&model.gravity);
        world.integration_parameters.dt = dt;
        world.integration_parameters.num_solver_iterations = solver_iterations;
        world.integration_parameters.normalized_prediction_distance =
            prediction_distance / world.integration_parameters.length_unit;
        // rapier reuses a pair's contact points while the pair moves less than 5 cm; a rocking
        // foot's centre of pressure would then be computed from stale points. Fresh contacts
        // cost about 2 % of a step.
        world.integration_parameters.contact_recycling = false;
        let mut data = Data::new(model);
        dynamics::forward_kinematics(model, &mut data, st).map_err(|e| SimError::Model(e.to_string()))?;

        let nb = model.bodies.len();
        let mut bodies = Vec::with_capacity(nb);
        let mut offsets = Vec::with_capacity(nb);
        for (i, b) in model.bodies.iter().enumerate() {
            let inertia = &b.inertia;
            if inertia.mass.is_nan() || inertia.mass <= 0.0 {
                return Err(SimError::Model(format!("body {} has no mass: a simulated body needs one", b.name)));
            }
            let offset = if i == 0 { Se3::new(Matrix3::identity(), inertia.com) } else { Se3::IDENTITY };
            let local_com = offset.inverse().apply(&inertia.com);
            let props = MassProperties::with_inertia_matrix(v3(&local_com), inertia.mass, dmat3(&inertia.rot));
            let builder = if i == 0 && fixed_base { RigidBodyBuilder::fixed() } else { RigidBodyBuilder::dynamic() };
            let rb = builder
                .pose(pose(&data.omi[i].compose(&offset)))
                .can_sleep(false)
                .additional_mass_properties(props)
                .build();
            bodies.push(world.insert_body(rb));
            offsets.push(offset);
        }

        // Joints: frame 1 in the parent's rigid-body frame, frame 2 in the child's, each
        // rotated so that its X axis is the joint axis (rapier's revolute DoF is about X).
        let mut mb_handle = None;
        for (i, b) in model.bodies.iter().enumerate().skip(1) {
            let p = b.parent.expect("non-base bodies have parents");
            let j = &model.joints[b.joint.expect("non-base bodies have joints")];
            let align = Se3::new(mat(DQuat::from_rotation_arc(DVec3::X, v3(&j.axis))), Vector3::zeros());
            let frame1 = offsets[p].inverse().compose(&b.placement).compose(&align);
            let frame2 = offsets[i].inverse().compose(&align);
            let (mask, axis) = match j.kind {
                JointKind::Revolute => (JointAxesMask::LOCKED_REVOLUTE_AXES, JointAxis::AngX),
                JointKind::Prismatic => (JointAxesMask::LOCKED_PRISMATIC_AXES, JointAxis::LinX),
            };
            let mut builder = GenericJointBuilder::new(mask)
                .local_frame1(pose(&frame1))
                .local_frame2(pose(&frame2))
                .contacts_enabled(false);
            if j.limits.0.is_finite() && j.limits.1.is_finite() {
                builder = builder.limits(axis, [j.limits.0, j.limits.1]);
            }
            let h = world
                .multibody_joints
                .insert(bodies[p], bodies[i], builder.build(), true)
                .ok_or_else(|| SimError::Model(format!("rapier refused the joint {}", j.name)))?;
            mb_handle.get_or_insert(h);
        }

        let mut links = vec![0; nb];
        let mut joint_dof = vec![0; model.n_joints()];
        if let Some(h) = mb_handle {
            let (mb, _) = world.multibody_joints.get_mut(h).expect("the robot's multibody exists");
            // No artificial damping: rapier's default (0.1 on every angular DoF, the base's
            // included) would falsify every torque.
            mb.damping_mut().fill(0.0);
            mb.set_self_contacts_enabled(false);
            for (i, &bh) in bodies.iter().enumerate() {
                let link = mb
                    .links()
                    .find(|l| l.rigid_body_handle() == bh)
                    .ok_or_else(|| SimError::Model(format!("body {} is not in the multibody", model.bodies[i].name)))?;
                links[i] = link.link_id();
                if let Some(k) = model.bodies[i].joint {
                    joint_dof[k] = link.assembly_id();
                }
            }
            // Multibody coordinates start at zero whatever the body poses: displace them to the
            // initial configuration, then place the rigid bodies by forward kinematics.
            let mut disp = vec![0.0; mb.ndofs()];
            for (k, &dof) in joint_dof.iter().enumerate() {
                disp[dof] = st.joint_pos[k];
            }
            mb.apply_displacements(&disp);
            mb.forward_kinematics(&world.bodies, true);
            mb.update_rigid_bodies(&mut world.bodies, true);
        }

        // Floor: a thick box whose top face is z = 0.
        let floor_body = world.insert_body(RigidBodyBuilder::fixed().translation(DVec3::new(0.0, 0.0, -0.5)).build());
        let floor = world.insert_collider(
            ColliderBuilder::cuboid(50.0, 50.0, 0.5)
                .friction(friction)
                .collision_groups(InteractionGroups::new(FLOOR, ROBOT, InteractionTestMode::And))
                .build(),
            Some(floor_body),
        );

        let mut w = World {
            world,
            bodies,
            offsets,
            links,
            mb_handle,
            colliders: Vec::new(),
            floor,
            fixed_base,
            axes_world: vec![Vector3::zeros(); nb],
        };
        w.add_colliders(model, urdf, urdf_path, friction, collisions)?;
        Ok(w)
    }

    fn add_colliders(
        &mut self,
        model: &Model,
        urdf: &urdf_rs::Robot,
        urdf_path: &Path,
        friction: f64,
        collisions: Collisions,
    ) -> Result<(), SimError> {
        for link in &urdf.links {
            let Some(frame) = model.frame(&link.name) else { continue };
            let f = &model.frames[frame];
            for c in &link.collision {
                let origin = Se3::from_xyz_rpy(c.origin.xyz.0, c.origin.rpy.0);
                let shape = match &c.geometry {
                    urdf_rs::Geometry::Box { size } => {
                        Some(ColliderBuilder::cuboid(size[0] / 2.0, size[1] / 2.0, size[2] / 2.0))
                    }
                    urdf_rs::Geometry::Sphere { radius } => Some(ColliderBuilder::ball(*radius)),
                    urdf_rs::Geometry::Cylinder { radius, length } => {
                        Some(ColliderBuilder::cylinder(length / 2.0, *radius))
                    }
                    urdf_rs::Geometry::Capsule { radius, length } => {
                        Some(ColliderBuilder::capsule_z(length / 2.0, *radius))
                    }
                    urdf_rs::Geometry::Mesh { filename, scale } => {
                        if collisions == Collisions::Primitives {
                            None
                        } else {
                            let s = scale.map(|s| s.0).unwrap_or([1.0; 3]);
                            let points = resolve_mesh(urdf_path, filename)
                                .and_then(|p| read_stl_points(&p, s))
                                .map_err(|e| SimError::Model(format!("link {}: {e}", link.name)))?;
                            ColliderBuilder::convex_hull(&extreme_points(&points))
                        }
                    }
                };
                let Some(shape) = shape else { continue };
                // The shape's pose in the rigid body's frame.
                let in_body = self.offsets[f.body].inverse().compose(&f.placement).compose(&origin);
                let built = shape
                    .position(pose(&in_body) * builder_local_pose(&c.geometry))
                    .density(0.0)
                    .friction(friction)
                    .collision_groups(InteractionGroups::new(ROBOT, FLOOR, InteractionTestMode::And))
                    .build();
                let handle = self.world.insert_collider(built, Some(self.bodies[f.body]));
                self.colliders.push(RobotCollider { handle, body: f.body, frame, link: link.name.clone() });
            }
        }
        Ok(())
    }

    /// Reads the configuration and the MIXED generalized velocity into `st`.
    pub fn read_state(&mut self, model: &Model, st: &mut State) {
        let root = &self.world.bodies[self.bodies[0]];
        let rpose = se3(root.position());
        let base = rpose.compose(&self.offsets[0].inverse());
        st.base = base;
        let Some(h) = self.mb_handle else { return };
        let (mb, _) = self.world.multibody_joints.get(h).expect("the robot's multibody exists");
        let gv = mb.generalized_velocity();
        for (k, j) in model.joints.iter().enumerate() {
            let link = mb.link(self.links[j.body]).expect("link ids are valid");
            let c = link.joint().coords();
            st.joint_pos[k] = match j.kind {
                JointKind::Revolute => c[3],
                JointKind::Prismatic => c[0],
            };
            // Assembly ids move when rapier switches the root between free and fixed: ask.
            st.nu[model.base_dofs() + k] = gv[link.assembly_id()];
        }
        if model.floating {
            if self.fixed_base {
                st.nu.rows_mut(0, 6).fill(0.0);
            } else {
                // The root DoFs are the velocity of the base's centre of mass and the angular
                // velocity; the base origin moves with v_c − ω × (R c).
                let vc = Vector3::new(gv[0], gv[1], gv[2]);
                let w = Vector3::new(gv[3], gv[4], gv[5]);
                let v0 = vc - w.cross(&(base.rot * self.offsets[0].pos));
                for a in 0..3 {
                    st.nu[a] = v0[a];
                    st.nu[3 + a] = w[a];
                }
            }
        }
        for (i, b) in model.bodies.iter().enumerate().skip(1) {
            let j = &model.joints[b.joint.expect("non-base bodies have joints")];
            let rb = &self.world.bodies[self.bodies[i]];
            self.axes_world[i] = mat(rb.position().rotation) * self.offsets[i].rot * j.axis;
        }
    }

    /// Sets each joint's reflected rotor inertia (kg m², by joint index), added to the
    /// multibody's mass matrix on that DoF.
    pub fn set_armature(&mut self, model: &Model, armature: &[f64]) {
        if let Some((mb, _)) = self.mb_handle.and_then(|h| self.world.multibody_joints.get_mut(h)) {
            for (i, b) in model.bodies.iter().enumerate().skip(1) {
                let dof = mb.link(self.links[i]).expect("link ids are valid").assembly_id();
                mb.armature_mut()[dof] = armature[b.joint.expect("non-base bodies have joints")];
            }
        }
    }

    /// Applies one torque (or force, for prismatic joints) per joint, replacing the previous
    /// ones: the child receives `τ a` and the parent `−τ a` (joint axis `a` from the last
    /// [`World::read_state`]), which rapier maps exactly onto the joint's DoF. `damping` (one
    /// per joint, N m s/rad) is integrated implicitly: the joint also receives `−c θ̇` at the
    /// end of the step.
    pub fn apply_joint_torques(&mut self, model: &Model, tau: &[f64], damping: &[f64]) {
        if let Some((mb, _)) = self.mb_handle.and_then(|h| self.world.multibody_joints.get_mut(h)) {
            for (i, b) in model.bodies.iter().enumerate().skip(1) {
                let dof = mb.link(self.links[i]).expect("link ids are valid").assembly_id();
                mb.damping_mut()[dof] = damping[b.joint.expect("non-base bodies have joints")];
            }
        }
        for &h in &self.bodies {
            if let Some(rb) = self.world.bodies.get_mut(h) {
                rb.reset_torques(false);
                rb.reset_forces(false);
            }
        }
        for (i, b) in model.bodies.iter().enumerate().skip(1) {
            let k = b.joint.expect("non-base bodies have joints");
            let p = b.parent.expect("non-base bodies have parents");
            let a = v3(&(self.axes_world[i] * tau[k]));
            match model.joints[k].kind {
                JointKind::Revolute => {
                    self.world.bodies[self.bodies[i]].add_torque(a, false);
                    self.world.bodies[self.bodies[p]].add_torque(-a, false);
                }
                JointKind::Prismatic => {
                    let at = self.world.bodies[self.bodies[i]].mass_properties().world_com;
                    self.world.bodies[self.bodies[i]].add_force(a, false);
                    self.world.bodies[self.bodies[p]].add_force_at_point(-a, at, false);
                }
            }
        }
    }

    /// Adds an external wrench on a model body for the next step (after
    /// [`World::apply_joint_torques`], which clears forces): `force` (N) acting at the world
    /// point `at`, plus `torque` (N m), world axes.
    pub fn add_external_wrench(&mut self, body: usize, force: &Vector3<f64>, torque: &Vector3<f64>, at: &Vector3<f64>) {
        if let Some(rb) = self.bodies.get(body).and_then(|&h| self.world.bodies.get_mut(h)) {
            rb.add_force_at_point(v3(force), v3(at), true);
            rb.add_torque(v3(torque), true);
        }
    }

    /// One physics step.
    pub fn step(&mut self) {
        self.world.step();
    }

    /// The wrench each robot collider received from the floor in the last step, as
    /// [`FrameWrench`]es at its link frame, into `out`, with the index of the collider in
    /// [`World::colliders`] into `colliders` (both cleared first; colliders without contact
    /// are left out). `link_poses` are the world poses of the model frames of
    /// [`World::colliders`] (same order) at the start of the step, `body_coms` the world
    /// centres of mass of the model bodies then (the solver's lever arms start there).
    pub fn contact_wrenches(
        &self,
        link_poses: &[Se3],
        body_coms: &[Vector3<f64>],
        out: &mut Vec<FrameWrench>,
        colliders: &mut Vec<usize>,
    ) {
        out.clear();
        colliders.clear();
        let dt = self.world.integration_parameters.dt;
        for (ci, c) in self.colliders.iter().enumerate() {
            let Some(pair) = self.world.narrow_phase.contact_pair(self.floor, c.handle) else { continue };
            let robot_body = self.bodies[c.body];
            let com = body_coms[c.body];
            let (mut f, mut m) = (DVec3::ZERO, DVec3::ZERO);
            for manifold in pair.solver_manifolds() {
                let robot_is_1 = manifold.data.rigid_body1 == Some(robot_body);
                // The solver pushes body 1 along −n (`generic_contact_constraint.rs`).
                let dir1 = -manifold.data.normal;
                // Only the points the solver used this step: the others keep stale impulses.
                for sc in &manifold.data.solver_contacts {
                    let cid = (sc.contact_id[0] & !NEW_CONTACT_BIT) as usize;
                    let Some(pt) = manifold.points.get(cid) else { continue };
                    let d = &pt.data;
                    let on1 = dir1 * d.impulse + tangent_world(dir1, d);
                    let (force, arm) = if robot_is_1 { (on1, d.solver_dp1) } else { (-on1, d.solver_dp2) };
                    f += force / dt;
                    m += arm.cross(force) / dt;
                }
            }
            if f == DVec3::ZERO && m == DVec3::ZERO {
                continue;
            }
            // About the CoM, world axes → about the link frame origin, link axes.
            let x = &link_poses[ci];
            let fw = nv3(f);
            let mw = nv3(m) + (com - x.pos).cross(&fw);
            let wrench = Force::new(x.rot.transpose() * fw, x.rot.transpose() * mw);
            out.push(FrameWrench { frame: c.frame, wrench });
            colliders.push(ci);
        }
    }

    /// World pose of a model body as rapier has it.
    pub fn body_pose(&self, body: usize) -> Se3 {
        se3(self.world.bodies[self.bodies[body]].position()).compose(&self.offsets[body].inverse())
    }
}

/// The local pose a builder gives its shape before placement (cylinders are turned to z).
fn builder_local_pose(g: &urdf_rs::Geometry) -> Pose {
    match g {
        urdf_rs::Geometry::Cylinder { .. } => Pose::from_rotation(DQuat::from_rotation_x(std::f64::consts::FRAC_PI_2)),
        _ => Pose::IDENTITY,
    }
}

/// The friction impulse of a contact over the whole step, world axes, on body 1. The solver
/// reports it in its own tangent basis, which it does not keep; the last substep's impulse
/// is reported both in that basis and in world axes, which fixes the basis (the second
/// tangent is `dir1 × t1`).
fn tangent_world(dir1: DVec3, d: &ContactData) -> DVec3 {
    let (w, i, total) = (d.warmstart_tangent_world, d.warmstart_tangent_impulse, d.tangent_impulse);
    let norm = (i.x * i.x + i.y * i.y).sqrt();
    if norm == 0.0 || w.length() == 0.0 {
        // No friction in the last substep: with one substep (the default) none at all.
        return DVec3::ZERO;
    }
    let (sin, cos) = (i.y / norm, i.x / norm);
    let u = w / w.length();
    let u_perp = dir1.cross(u);
    let t1 = u * cos - u_perp * sin;
    let t2 = u * sin + u_perp * cos;
    t1 * total.x + t2 * total.y
}

/// The mesh's extreme points in 26 directions (the faces, edges and corners of a cube): a
/// hull of at most 26 vertices inside the mesh's own hull, which is all floor contacts need
/// and keeps rapier's per-step collider updates cheap.
fn extreme_points(points: &[DVec3]) -> Vec<DVec3> {
    let mut out: Vec<DVec3> = Vec::with_capacity(26);
    for x in -1..=1 {
        for y in -1..=1 {
            for z in -1..=1 {
                if (x, y, z) == (0, 0, 0) {
                    continue;
                }
                let d = DVec3::new(x as f64, y as f64, z as f64);
                if let Some(p) = points.iter().copied().max_by(|a, b| a.dot(d).total_cmp(&b.dot(d))) {
                    if !out.contains(&p) {
                        out.push(p);
                    }
                }
            }
        }
    }
    out
}

/// Finds a `package://` (or relative) mesh: `package://P/rest` is looked up as `rest` under
/// every ancestor directory of the URDF named `P`.
pub fn resolve_mesh(urdf: &Path, filename: &str) -> Result<PathBuf, String> {
    let dir = urdf.parent().unwrap_or(Path::new("."));
    if let Some(rest) = filename.strip_prefix("package://") {
        let (package, rel) = rest.split_once('/').ok_or_else(|| format!("bad mesh URI {filename}"))?;
        for anc in dir.ancestors() {
            if anc.file_name().is_some_and(|n| n == package) {
                let p = anc.join(rel);
                if p.is_file() {
                    return Ok(p);
                }
            }
            let p = anc.join(package).join(rel);
            if p.is_file() {
                return Ok(p);
            }
        }
        return Err(format!("mesh {filename} not found near {}", urdf.display()));
    }
    let p = Path::new(filename.strip_prefix("file://").unwrap_or(filename));
    let p = if p.is_absolute() { p.to_path_buf() } else { dir.join(p) };
    if p.is_file() {
        Ok(p)
    } else {
        Err(format!("mesh {} not found", p.display()))
    }
}

/// The vertices of a binary STL file, scaled. The triangle count is checked against the file
/// size before anything is allocated.
pub fn read_stl_points(path: &Path, scale: [f64; 3]) -> Result<Vec<DVec3>, String> {
    let bytes = std::fs::read(path).map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    if bytes.len() < 84 {
        return Err(format!("{} is too short for a binary STL", path.display()));
    }
    let n = u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]) as usize;
    if bytes.len() != 84 + 50 * n {
        return Err(format!("{}: not a binary STL ({} triangles but {} bytes)", path.display(), n, bytes.len()));
    }
    let f = |o: usize| f32::from_le_bytes([bytes[o], bytes[o + 1], bytes[o + 2], bytes[o + 3]]) as f64;
    let mut pts = Vec::with_capacity(3 * n);
    for t in 0..n {
        let base = 84 + 50 * t + 12;
        for v in 0..3 {
            let o = base + 12 * v;
            let p = DVec3::new(f(o) * scale[0], f(o + 4) * scale[1], f(o + 8) * scale[2]);
            if !p.is_finite() {
                return Err(format!("{}: non-finite vertex", path.display()));
            }
            pts.push(p);
        }
    }
    Ok(pts)
}
