//! A fixed-base `wbi` model as the solvers' [`Dynamics`]: explicit Euler, `∂q̈/∂τ = M⁻¹` by
//! CRBA, the RNEA's partials by one-sided differences; and a frame's position as a reaching
//! task's [`Residual`].

use nalgebra::{DMatrix, DVector};

use super::problem::{Dynamics, OcError, Residual};

/// A fixed-base `wbi` model as `x = (q, q̇)`, `u = τ`, integrated by explicit Euler:
/// `q' = q + dt q̇`, `q̇' = q̇ + dt q̈(q, q̇, τ)` (ABA). Joint damping is left out (the
/// thesis's model has none, and 1 N m s/rad on the iCub's light links is stiff at 20 ms).
pub struct RobotDynamics {
    model: wbi::Model,
    data: wbi::Data,
    st: wbi::State,
    tau: DVector<f64>,
    qdd: DVector<f64>,
    m_inv: DMatrix<f64>,
    rnea_p: DVector<f64>,
    rnea_m: DVector<f64>,
    qdd_col: DVector<f64>,
    /// The Euler step (s).
    pub dt: f64,
}

impl RobotDynamics {
    /// The dynamics of `model` (fixed base) with step `dt`.
    pub fn new(model: wbi::Model, dt: f64) -> Result<RobotDynamics, OcError> {
        if model.base_dofs() != 0 {
            return Err(OcError::Config("RobotDynamics needs a fixed-base model".into()));
        }
        if !(dt.is_finite() && dt > 0.0) {
            return Err(OcError::Config(format!("dt = {dt} must be finite and > 0")));
        }
        let n = model.n_joints();
        Ok(RobotDynamics {
            data: wbi::Data::new(&model),
            st: wbi::State::zeros(&model),
            tau: DVector::zeros(n),
            qdd: DVector::zeros(n),
            m_inv: DMatrix::zeros(n, n),
            rnea_p: DVector::zeros(n),
            rnea_m: DVector::zeros(n),
            qdd_col: DVector::zeros(n),
            dt,
            model,
        })
    }

    /// The model.
    pub fn model(&self) -> &wbi::Model {
        &self.model
    }

    fn set(&mut self, x: &[f64]) {
        let n = self.model.n_joints();
        self.st.joint_pos.copy_from_slice(&x[..n]);
        self.st.nu.copy_from_slice(&x[n..]);
    }

    /// The gravity torques at `q` (the initial guess of §5.5.2).
    pub fn gravity(&mut self, q: &[f64]) -> Result<DVector<f64>, OcError> {
        self.st.joint_pos.copy_from_slice(q);
        self.st.nu.fill(0.0);
        wbi::dynamics::gravity_forces(&self.model, &mut self.data, &self.st)
            .map_err(|e| OcError::Model(e.to_string()))?;
        Ok(self.data.tau.clone())
    }

    /// The RNEA's torques at the current state for `qdd` into `out`.
    fn rnea_into(&mut self, which: bool) -> Result<(), OcError> {
        wbi::dynamics::rnea(&self.model, &mut self.data, &self.st, &self.qdd, None)
            .map_err(|e| OcError::Model(e.to_string()))?;
        if which {
            self.rnea_p.copy_from(&self.data.tau);
        } else {
            self.rnea_m.copy_from(&self.data.tau);
        }
        Ok(())
    }
}

impl Dynamics for RobotDynamics {
    fn nx(&self) -> usize {
        2 * self.model.n_joints()
    }
    fn nu(&self) -> usize {
        self.model.n_joints()
    }
    fn step(&mut self, x: &[f64], u: &[f64], next: &mut [f64]) -> Result<(), OcError> {
        let n = self.model.n_joints();
        if x.len() != 2 * n || u.len() != n || next.len() != 2 * n {
            return Err(OcError::Dimension { what: "x, u or next", got: x.len(), want: 2 * n });
        }
        self.set(x);
        self.tau.copy_from_slice(u);
        wbi::dynamics::aba(&self.model, &mut self.data, &self.st, &self.tau)
            .map_err(|e| OcError::Model(e.to_string()))?;
        for j in 0..n {
            next[j] = x[j] + self.dt * x[n + j];
            next[n + j] = x[n + j] + self.dt * self.data.nu_dot[j];
        }
        Ok(())
    }

    /// `fu = [0; dt M⁻¹]` (CRBA); `fx = [[I, dt I], [dt ∂q̈/∂q, I + dt ∂q̈/∂q̇]]` with
    /// `∂q̈/∂(q, q̇) = −M⁻¹ ∂RNEA/∂(q, q̇)` at the current q̈, the RNEA's partials by
    /// one-sided differences.
    fn derivatives(
        &mut self,
        x: &[f64],
        u: &[f64],
        fx: &mut DMatrix<f64>,
        fu: &mut DMatrix<f64>,
    ) -> Result<(), OcError> {
        let n = self.model.n_joints();
        self.set(x);
        self.tau.copy_from_slice(u);
        wbi::dynamics::aba(&self.model, &mut self.data, &self.st, &self.tau)
            .map_err(|e| OcError::Model(e.to_string()))?;
        self.qdd.copy_from(&self.data.nu_dot);
        wbi::dynamics::crba(&self.model, &mut self.data, &self.st).map_err(|e| OcError::Model(e.to_string()))?;
        self.m_inv.copy_from(&self.data.mass_matrix);
        if !self.m_inv.try_inverse_mut() {
            return Err(OcError::Model("M is singular".into()));
        }
        fx.fill(0.0);
        fu.fill(0.0);
        for j in 0..n {
            fx[(j, j)] = 1.0;
            fx[(j, n + j)] = self.dt;
            fx[(n + j, n + j)] = 1.0;
            for r in 0..n {
                fu[(n + r, j)] = self.dt * self.m_inv[(r, j)];
            }
        }
        // The RNEA at the point, then one-sided differences (n + n calls): the RNEA is
        // quadratic in q̇ and smooth in q, and a Gauss-Newton model needs no more.
        self.rnea_into(false)?;
        let mut col = DVector::zeros(n);
        for j in 0..2 * n {
            let base = x[j];
            let h = 1e-7 * (1.0 + base.abs());
            if j < n {
                self.st.joint_pos[j] = base + h;
            } else {
                self.st.nu[j - n] = base + h;
            }
            self.rnea_into(true)?;
            if j < n {
                self.st.joint_pos[j] = base;
            } else {
                self.st.nu[j - n] = base;
            }
            for r in 0..n {
                col[r] = (self.rnea_p[r] - self.rnea_m[r]) / h;
            }
            // ∂q̈/∂x_j = −M⁻¹ ∂RNEA/∂x_j.
            self.qdd_col.gemv(1.0, &self.m_inv, &col, 0.0);
            for r in 0..n {
                fx[(n + r, j)] -= self.dt * self.qdd_col[r];
            }
        }
        Ok(())
    }
}

/// The reaching residual `h(q) − h̄` of a frame's origin (world), on the `q` half of a
/// [`RobotDynamics`] state.
pub struct FrameReach {
    model: wbi::Model,
    data: wbi::Data,
    st: wbi::State,
    frame: usize,
    /// The target h̄ (m, world).
    pub target: [f64; 3],
}

impl FrameReach {
    /// The frame `name` of `model` (fixed base) reaching `target`.
    pub fn new(model: &wbi::Model, name: &str, target: [f64; 3]) -> Result<FrameReach, OcError> {
        let frame = model.frame(name).ok_or_else(|| OcError::Config(format!("no frame {name:?}")))?;
        if target.iter().any(|v| !v.is_finite()) {
            return Err(OcError::NotFinite("the target"));
        }
        Ok(FrameReach {
            data: wbi::Data::new(model),
            st: wbi::State::zeros(model),
            model: model.clone(),
            frame,
            target,
        })
    }

    /// The frame's position at `q`.
    pub fn position(&mut self, q: &[f64]) -> Result<[f64; 3], OcError> {
        self.st.joint_pos.copy_from_slice(q);
        wbi::dynamics::forward_kinematics(&self.model, &mut self.data, &self.st)
            .map_err(|e| OcError::Model(e.to_string()))?;
        let p = wbi::dynamics::frame_pose(&self.model, &self.data, self.frame)
            .map_err(|e| OcError::Model(e.to_string()))?
            .pos;
        Ok([p.x, p.y, p.z])
    }
}

impl Residual for FrameReach {
    fn dim(&self) -> usize {
        3
    }
    fn eval(&mut self, x: &[f64], r: &mut [f64], jac: &mut DMatrix<f64>) -> Result<(), OcError> {
        let n = self.model.n_joints();
        let p = self.position(&x[..n])?;
        for a in 0..3 {
            r[a] = p[a] - self.target[a];
        }
        wbi::dynamics::frame_jacobian(&self.model, &mut self.data, &self.st, self.frame)
            .map_err(|e| OcError::Model(e.to_string()))?;
        jac.fill(0.0);
        for a in 0..3 {
            for c in 0..n {
                jac[(a, c)] = self.data.jacobian[(a, c)];
            }
        }
        Ok(())
    }
}
