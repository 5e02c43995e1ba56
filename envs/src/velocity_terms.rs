//! Bullet's explicit treatment of a multibody's velocity-product (Coriolis, centripetal and
//! gyroscopic) terms, on top of rapier's semi-implicit one.
//!
//! rapier solves a multibody's free motion as `(M + dt·D)·a = Q − c(q̇)`, with `c` the
//! velocity-product terms and `D` a linearization of them (`Multibody::update_mass_matrix`, its
//! `acc_augmented_mass`); Bullet's `btMultiBody` solves `M·a = Q − c(q̇)`. Adding the generalized
//! force `dt·D·a_e`, with `a_e = M⁻¹·(Q − c)` Bullet's acceleration, makes rapier's solve return
//! exactly `a_e`. [`ExplicitVelocityTerms`] computes that force from rapier's public state (body
//! Jacobians, link poses, generalized velocities, user forces) and applies it as a wrench on a
//! free root and torque pairs on the revolute joints.
//!
//! `D` is not `∂c/∂q̇` (that would give `D·q̇ = 2·c`; measured on the Ant, it does not), so it is
//! rebuilt term for term as rapier builds it and applied to `a_e` as one recursion over the links,
//! never assembled. Trees of revolute and fixed joints on a fixed or free root, or on a link
//! jointed to the fixed world by world-fixed slides and hinges (the walkers' planar root, the
//! double pendulum's cart), only (rapier's terms for a joint with linear velocity deeper in the
//! tree differ; the pendulum's slider has its own closed form,
//! `pendulum::explicit_velocity_terms_force`).
//!
//! rapier falls back to `M·a = Q − c` by itself when its implicit result gains more energy than
//! the forces supply (`Multibody::free_velocity_energy_guard`); with the correction added that
//! fallback would be off by `M⁻¹·dt·D·a_e`. The corrected solve's result is `a_e`, so whether the
//! guard trips on it is known before rapier steps; where it would, no correction is added, and
//! rapier's own solve is what it is without one (its fallback, Bullet's explicit step, wherever
//! that trips the guard too). On the Ant it never tripped (12 000 substeps of random and bang-bang
//! torques, contacts included); on the planar walkers it trips whenever a torque drives a joint
//! into its limit (the unconstrained `a_e` is then in the thousands).
//!
//! Where nothing constrains the multibody in the substep (no contact, no joint past a limit),
//! its owner may let the correction pass the guard instead ([`ExplicitVelocityTerms::
//! set_guard_bypass`]): an armature `r` on every DoF (rapier's `Multibody::armature_mut`, added
//! to the mass matrix's diagonal) with the generalized force `r·a_e` added to the correction
//! leaves the result `a_e` and the guard's energy-minus-work unchanged, but raises the kinetic
//! energy its margin is a hundredth of, so the excess falls by `0.005·r·|v|²`; `r` is chosen to
//! make it negative. The armature also changes the mass every constraint of the multibody is
//! solved against, hence only where none acts. Reacher, the light two-link arm, needs it: its
//! fast swings trip the guard on about a quarter of its random-policy steps. The double
//! pendulum uses it too (its pair's fast swings trip the guard, while the cart is mid-rail).
//!
//! The products skip each link's zero Jacobian columns (the DoFs that do not move it) and
//! otherwise add in nalgebra's order for the same dense products, so the result is the dense
//! one's bit for bit (a skipped column adds only zeros) at about half the cost; no allocation
//! per substep.

use rapier3d::na::{DMatrix, DVector, Matrix3, Vector3, Vector6};
use rapier3d::prelude::*;

type V3 = Vector3<f64>;

fn v3(v: Vector) -> V3 {
    V3::new(v.x as f64, v.y as f64, v.z as f64)
}

fn to_vector(v: V3) -> Vector {
    Vector::new(v.x as Real, v.y as Real, v.z as Real)
}

/// One link at the start of a substep (world frame).
#[derive(Clone, Copy)]
struct Link {
    parent: Option<usize>,
    /// The joint's generalized coordinates: `first_dof..first_dof + dofs`.
    first_dof: usize,
    dofs: usize,
    mass: f64,
    inertia: Matrix3<f64>,
    com: V3,
    /// The joint's anchor on this link.
    anchor: V3,
    /// This link's nonzero Jacobian columns: `ExplicitVelocityTerms::columns[columns.0..columns.1]`.
    columns: (usize, usize),
    ang_vel: V3,
    /// Velocity-product accelerations (`J̇·q̇`): the COM's and the angular one.
    acc: V3,
    ang_acc: V3,
}

/// The workspace for one multibody; reused every substep.
pub struct ExplicitVelocityTerms {
    links: Vec<Link>,
    jacobians: Vec<DMatrix<f64>>,
    /// Every link's nonzero Jacobian columns in ascending order, concatenated.
    columns: Vec<usize>,
    mass_matrix: DMatrix<f64>,
    /// The Cholesky factorization's storage, kept between substeps.
    factor: DMatrix<f64>,
    /// `I·J_ω` of the link being assembled (its nonzero columns only).
    inertia_times_angular: DMatrix<f64>,
    /// `Q − c(q̇)`, then the correction `dt·D·a_e`.
    forces: DVector<f64>,
    /// `Q`, the applied generalized forces (for rapier's energy test).
    applied: DVector<f64>,
    /// `Q − c(q̇)`, kept for rapier's energy test.
    free_forces: DVector<f64>,
    velocity: DVector<f64>,
    explicit: DVector<f64>,
    corrected: bool,
    /// Whether the owner allows the guard bypass this substep (nothing constrains the multibody).
    bypass_guard: bool,
    /// The bypass's armature this substep (0: none).
    guard_armature: f64,
    /// Per link, rapier's `coriolis_v·a_e`, `coriolis_w·a_e` and `J_w·a_e`.
    coriolis_v: Vec<V3>,
    coriolis_w: Vec<V3>,
    ang_jacobian_times: Vec<V3>,
}

impl ExplicitVelocityTerms {
    pub fn new(ndofs: usize) -> Self {
        Self {
            links: Vec::new(),
            jacobians: Vec::new(),
            columns: Vec::new(),
            mass_matrix: DMatrix::zeros(ndofs, ndofs),
            factor: DMatrix::zeros(ndofs, ndofs),
            inertia_times_angular: DMatrix::zeros(3, ndofs),
            forces: DVector::zeros(ndofs),
            applied: DVector::zeros(ndofs),
            free_forces: DVector::zeros(ndofs),
            velocity: DVector::zeros(ndofs),
            explicit: DVector::zeros(ndofs),
            corrected: false,
            bypass_guard: false,
            guard_armature: 0.0,
            coriolis_v: Vec::new(),
            coriolis_w: Vec::new(),
            ang_jacobian_times: Vec::new(),
        }
    }

    /// Bullet's generalized acceleration `M⁻¹·(Q − c)` of the last [`Self::apply`].
    pub fn explicit_acceleration(&self) -> &DVector<f64> {
        &self.explicit
    }

    /// Whether the last [`Self::apply`] added the correction (false where rapier's energy test
    /// would have rejected the corrected solve).
    pub fn corrected(&self) -> bool {
        self.corrected
    }

    /// Allows (or forbids) the guard bypass for the following [`Self::apply`] calls: allow it
    /// only for a substep in which no contact and no joint limit acts on the multibody, and
    /// then call [`Self::set_guard_armature`] after each `apply`.
    pub fn set_guard_bypass(&mut self, allowed: bool) {
        self.bypass_guard = allowed;
    }

    /// Sets the bypass's armature of the last [`Self::apply`] on every DoF of the multibody (0
    /// where it needs none).
    pub fn set_guard_armature(&self, multibody: &mut Multibody) {
        multibody.armature_mut().fill(self.guard_armature as Real);
    }

    /// Adds the correction to the bodies' user forces. Call it once every other force of the
    /// substep is on the bodies (drag, joint torques) and the link poses and Jacobians are
    /// current, before rapier steps; `gravity` and `dt` are the world's.
    pub fn apply(
        &mut self,
        multibody: &Multibody,
        bodies: &mut RigidBodySet,
        gravity: Vector,
        dt: Real,
    ) {
        self.corrected = false;
        self.guard_armature = 0.0;
        if multibody.ndofs() == 0 {
            return;
        }
        self.load(multibody, bodies);
        self.assemble(multibody, bodies, v3(gravity));
        self.applied.copy_from(&self.forces);
        self.subtract_velocity_terms();
        self.free_forces.copy_from(&self.forces);
        let mut factor = std::mem::take(&mut self.factor);
        factor.copy_from(&self.mass_matrix);
        let Some(cholesky) = factor.cholesky() else {
            self.factor = DMatrix::zeros(self.velocity.len(), self.velocity.len());
            return;
        };
        self.explicit.copy_from(&self.forces);
        cholesky.solve_mut(&mut self.explicit);
        self.factor = cholesky.unpack_dirty();
        self.linearized_terms_times_explicit();
        self.forces *= dt as f64;
        let excess = self.corrected_solve_excess(dt as f64);
        self.corrected = excess <= 0.0 || (self.bypass_guard && self.add_guard_armature(excess));
        if self.corrected {
            self.apply_generalized_force(multibody, bodies);
        }
    }

    /// Chooses the bypass's armature for a guard excess of `excess` > 0 (four times what cancels
    /// it, against the f32 arithmetic of rapier's own test) and adds the force `r·a_e` that
    /// keeps the result to the correction. False, adding nothing, at rest (where the test does
    /// not run anyway).
    fn add_guard_armature(&mut self, excess: f64) -> bool {
        let speed_squared = self.velocity.norm_squared();
        if speed_squared <= 0.0 {
            return false;
        }
        self.guard_armature = 4.0 * excess / (0.005 * speed_squared);
        self.forces.axpy(self.guard_armature, &self.explicit, 1.0);
        true
    }

    /// rapier's energy test's excess (positive: it rejects its implicit solve) once the
    /// correction `F = self.forces` is added, so that it would re-solve with `M` alone and return
    /// `a_e + M⁻¹·F`; 0 where the test does not run.
    /// The corrected solve returns `a_e` (`M·a_e = Q − c`), so with rapier's generalized forces
    /// `Q − c + F` and applied forces `Q + F` the test's excess is `dt·v·(M·a_e) + ½dt²·a_e·(M·a_e)
    /// − dt·v·(Q − c + F) − ½dt²·a_e·(Q + F) − (0.01·½·vᵀ·M·v + 1e-8)`; it runs only while
    /// `dt·max|v| ≥ 1e-3`. The mass matrix is `M` itself: these multibodies have no joint damping
    /// or armature.
    fn corrected_solve_excess(&self, dt: f64) -> f64 {
        let v = &self.velocity;
        if dt * v.amax() < 1.0e-3 {
            return 0.0;
        }
        let (a, f) = (&self.explicit, &self.forces);
        let m_a = &self.free_forces;
        // vᵀ·M·v from the lower triangle, which holds M (the factorization read only that).
        let mut v_m_v = 0.0;
        for r in 0..v.len() {
            v_m_v += self.mass_matrix[(r, r)] * v[r] * v[r];
            for c in 0..r {
                v_m_v += 2.0 * self.mass_matrix[(r, c)] * v[r] * v[c];
            }
        }
        let energy_delta = dt * v.dot(m_a) + 0.5 * dt * dt * a.dot(m_a);
        let work = dt * (v.dot(&self.free_forces) + v.dot(f))
            + 0.5 * dt * dt * (a.dot(&self.applied) + a.dot(f));
        let margin = 1.0e-2 * 0.5 * v_m_v + 1.0e-8;
        energy_delta - work - margin
    }

    /// Reads the links' frames, mass properties, Jacobians and the generalized velocity.
    fn load(&mut self, multibody: &Multibody, bodies: &RigidBodySet) {
        let ndofs = multibody.ndofs();
        if self.velocity.len() != ndofs {
            *self = Self::new(ndofs);
        }
        self.links.clear();
        self.columns.clear();
        self.jacobians
            .resize_with(multibody.num_links(), || DMatrix::zeros(6, ndofs));
        for (i, link) in multibody.links().enumerate() {
            let mprops = &bodies[link.rigid_body_handle()]
                .mass_properties()
                .local_mprops;
            let pose = link.local_to_world();
            let frame = pose.rotation * mprops.principal_inertia_local_frame;
            let axes = [Vector::X, Vector::Y, Vector::Z].map(|a| v3(frame * a));
            let rotation = Matrix3::from_columns(&axes);
            let principal = Matrix3::from_diagonal(&v3(mprops.principal_inertia()));
            self.links.push(Link {
                parent: link.parent_id(),
                first_dof: link.assembly_id(),
                dofs: link.joint().ndofs(),
                mass: mprops.mass() as f64,
                inertia: rotation * principal * rotation.transpose(),
                com: v3(*pose * mprops.local_com),
                anchor: v3(*pose * link.joint().data.local_frame2.translation),
                columns: (0, 0),
                ang_vel: V3::zeros(),
                acc: V3::zeros(),
                ang_acc: V3::zeros(),
            });
            let jacobian = multibody.body_jacobian(i);
            let target = &mut self.jacobians[i];
            if target.ncols() != ndofs {
                *target = DMatrix::zeros(6, ndofs);
            }
            target.zip_apply(jacobian, |t, j| *t = j as f64);
            let start = self.columns.len();
            self.columns
                .extend((0..ndofs).filter(|&k| jacobian.column(k).iter().any(|&x| x != 0.0)));
            self.links[i].columns = (start, self.columns.len());
        }
        for (v, &q) in self
            .velocity
            .iter_mut()
            .zip(multibody.generalized_velocity())
        {
            *v = q as f64;
        }
    }

    /// `M` and `Q` (the user forces, drag and torques, plus gravity) from the body Jacobians:
    /// per link `Q += Jᵀ·[f; τ]`, `M += m·J_vᵀ·J_v + J_ωᵀ·(I·J_ω)` (its lower triangle), as nalgebra's `gemv_tr` and
    /// `gemm_tr` add them.
    fn assemble(&mut self, multibody: &Multibody, bodies: &RigidBodySet, gravity: V3) {
        self.mass_matrix.fill(0.0);
        self.forces.fill(0.0);
        for (i, handle) in multibody.links().map(|l| l.rigid_body_handle()).enumerate() {
            let rb = &bodies[handle];
            let link = &self.links[i];
            let j = &self.jacobians[i];
            let columns = &self.columns[link.columns.0..link.columns.1];
            let force = v3(rb.user_force()) + link.mass * gravity;
            let wrench = Vector6::from_iterator(force.iter().chain(&v3(rb.user_torque())).copied());
            add_transpose_times(&mut self.forces, 1.0, j, columns, &wrench);
            let ij = &mut self.inertia_times_angular;
            for &c in columns {
                for r in 0..3 {
                    // gemv's column order: I[r,0]·J[3,c], then + I[r,1]·J[4,c], + I[r,2]·J[5,c].
                    let mut sum = link.inertia[(r, 0)] * j[(3, c)];
                    sum += link.inertia[(r, 1)] * j[(4, c)];
                    sum += link.inertia[(r, 2)] * j[(5, c)];
                    ij[(r, c)] = sum;
                }
            }
            // The lower triangle only: the Cholesky factorization reads no other part.
            for (n, &c) in columns.iter().enumerate() {
                for &r in &columns[n..] {
                    let linear = dot3(|k| j[(k, r)] * j[(k, c)]);
                    self.mass_matrix[(r, c)] += link.mass * linear;
                }
            }
            for (n, &c) in columns.iter().enumerate() {
                for &r in &columns[n..] {
                    let angular = dot3(|k| j[(3 + k, r)] * ij[(k, c)]);
                    self.mass_matrix[(r, c)] += angular;
                }
            }
        }
    }

    /// Subtracts `c(q̇) = Σ Jᵀ·[m·J̇q̇; I·(J̇q̇)_ω + ω × I·ω]` from `self.forces`, and leaves each
    /// link's angular velocity and velocity-product accelerations in `self.links`.
    fn subtract_velocity_terms(&mut self) {
        for i in 0..self.links.len() {
            let link = self.links[i];
            let columns = &self.columns[link.columns.0..link.columns.1];
            let twist = times(&self.jacobians[i], columns, &self.velocity);
            let ang_vel = V3::new(twist[3], twist[4], twist[5]);
            let arm = link.com - link.anchor;
            let (anchor_acc, ang_acc) = match link.parent {
                None => (V3::zeros(), V3::zeros()),
                Some(p) => {
                    let parent = self.links[p];
                    let to_anchor = link.anchor - parent.com;
                    (
                        parent.acc
                            + parent.ang_acc.cross(&to_anchor)
                            + parent.ang_vel.cross(&parent.ang_vel.cross(&to_anchor)),
                        parent.ang_acc + parent.ang_vel.cross(&(ang_vel - parent.ang_vel)),
                    )
                }
            };
            let acc = anchor_acc + ang_acc.cross(&arm) + ang_vel.cross(&ang_vel.cross(&arm));
            let l = &mut self.links[i];
            (l.ang_vel, l.acc, l.ang_acc) = (ang_vel, acc, ang_acc);
            let force = link.mass * acc;
            let torque = link.inertia * ang_acc + ang_vel.cross(&(link.inertia * ang_vel));
            let wrench = Vector6::from_iterator(force.iter().chain(&torque).copied());
            add_transpose_times(&mut self.forces, -1.0, &self.jacobians[i], columns, &wrench);
        }
    }

    /// `D·a_e` into `self.forces`, with rapier's `D` at the link velocities of
    /// [`Self::subtract_velocity_terms`]: per link its `coriolis_v` and `coriolis_w` recursion
    /// (`Multibody::update_mass_matrix`; `[s]×ᵀ·x = x × s`) applied to `a_e`, weighted by the
    /// link's mass and inertia, plus the gyroscopic derivative `([ω]×·I − [I·ω]×)·J_w·a_e`.
    fn linearized_terms_times_explicit(&mut self) {
        let n = self.links.len();
        self.coriolis_v.resize(n, V3::zeros());
        self.coriolis_w.resize(n, V3::zeros());
        self.ang_jacobian_times.resize(n, V3::zeros());
        self.forces.fill(0.0);
        for i in 0..n {
            let link = self.links[i];
            let columns = &self.columns[link.columns.0..link.columns.1];
            let jx = times(&self.jacobians[i], columns, &self.explicit);
            let jw = V3::new(jx[3], jx[4], jx[5]);
            self.ang_jacobian_times[i] = jw;
            let (mut cv, mut cw) = (V3::zeros(), V3::zeros());
            if let Some(p) = link.parent {
                let parent = self.links[p];
                let (parent_cv, parent_cw, parent_jw) = (
                    self.coriolis_v[p],
                    self.coriolis_w[p],
                    self.ang_jacobian_times[p],
                );
                let shift02 = link.anchor - parent.com;
                cv = parent_cv
                    + parent_cw.cross(&shift02)
                    + parent_jw.cross(&link.ang_vel.cross(&shift02))
                    + parent.ang_vel.cross(&parent_jw.cross(&shift02));
                cw = parent_cw - (link.ang_vel - parent.ang_vel).cross(&parent_jw);
                if link.dofs == 1 {
                    // A revolute DoF: its axis is the link's angular Jacobian column.
                    let k = link.first_dof;
                    let j = &self.jacobians[i];
                    let axis = V3::new(j[(3, k)], j[(4, k)], j[(5, k)]);
                    cw += parent.ang_vel.cross(&axis) * self.explicit[k];
                }
            }
            let shift23 = link.com - link.anchor;
            cv += cw.cross(&shift23)
                + jw.cross(&link.ang_vel.cross(&shift23))
                + link.ang_vel.cross(&jw.cross(&shift23));
            self.coriolis_v[i] = cv;
            self.coriolis_w[i] = cw;
            let gyroscopic =
                link.ang_vel.cross(&(link.inertia * jw)) - (link.inertia * link.ang_vel).cross(&jw);
            let force = link.mass * cv;
            let torque = link.inertia * cw + gyroscopic;
            let wrench = Vector6::from_iterator(force.iter().chain(&torque).copied());
            add_transpose_times(&mut self.forces, 1.0, &self.jacobians[i], columns, &wrench);
        }
    }

    /// Applies `self.forces` as a generalized force: on a free root, or a link jointed to the
    /// world by slides and hinges, a force at its COM and a torque (its generalized force is
    /// `(F, τ + s × F)`, `s` the COM's offset from the joint frame); on each revolute DoF, a
    /// torque pair about its axis on the link and its parent, which acts on that DoF alone.
    fn apply_generalized_force(&self, multibody: &Multibody, bodies: &mut RigidBodySet) {
        let f = &self.forces;
        for (i, mb_link) in multibody.links().enumerate() {
            let link = &self.links[i];
            let k = link.first_dof;
            let handle = mb_link.rigid_body_handle();
            match (link.parent, link.dofs) {
                (None, 6) => {
                    let linear = V3::new(f[k], f[k + 1], f[k + 2]);
                    let angular = V3::new(f[k + 3], f[k + 4], f[k + 5]);
                    let torque = angular - (link.com - link.anchor).cross(&linear);
                    let rb = &mut bodies[handle];
                    rb.add_force(to_vector(linear), false);
                    rb.add_torque(to_vector(torque), false);
                }
                (parent, dofs)
                    if (1..6).contains(&dofs) && parent.is_none_or(|p| self.links[p].dofs == 0) =>
                {
                    // Jointed to the fixed world by slides and hinges (the walkers' planar root
                    // on the anchor link, the double pendulum's cart on its rail): a slide's
                    // Jacobian column is its axis, a hinge's angular column its axis; the force
                    // at the COM and the torque as above.
                    let j = &self.jacobians[i];
                    let (mut linear, mut angular) = (V3::zeros(), V3::zeros());
                    for d in k..k + dofs {
                        let lin = V3::new(j[(0, d)], j[(1, d)], j[(2, d)]);
                        let ang = V3::new(j[(3, d)], j[(4, d)], j[(5, d)]);
                        if ang == V3::zeros() {
                            linear += lin * f[d];
                        } else {
                            angular += ang * f[d];
                        }
                    }
                    let torque = angular - (link.com - link.anchor).cross(&linear);
                    let rb = &mut bodies[handle];
                    rb.add_force(to_vector(linear), false);
                    rb.add_torque(to_vector(torque), false);
                }
                (Some(parent), 1) => {
                    let j = &self.jacobians[i];
                    let axis = V3::new(j[(3, k)], j[(4, k)], j[(5, k)]);
                    let torque = to_vector(axis * f[k]);
                    let parent_handle = multibody
                        .link(parent)
                        .expect("a link's parent is in its multibody")
                        .rigid_body_handle();
                    bodies[handle].add_torque(torque, false);
                    bodies[parent_handle].add_torque(-torque, false);
                }
                _ => {}
            }
        }
    }
}

/// `(p(0) + p(1)) + p(2)`: nalgebra's dot product of 3-vectors.
fn dot3(p: impl Fn(usize) -> f64) -> f64 {
    p(0) + p(1) + p(2)
}

/// `J·x` (6 rows) over the nonzero `columns`, accumulated column by column as nalgebra's `gemv`.
fn times(j: &DMatrix<f64>, columns: &[usize], x: &DVector<f64>) -> Vector6<f64> {
    let mut y = Vector6::zeros();
    for (n, &k) in columns.iter().enumerate() {
        for r in 0..6 {
            let term = j[(r, k)] * x[k];
            y[r] = if n == 0 { term } else { term + y[r] };
        }
    }
    y
}

/// `y += alpha·Jᵀ·w` on the nonzero `columns`: each entry `alpha·(J_c·w) + y_c` with the dot
/// product summed row by row, as nalgebra's `gemv_tr` with `beta = 1`.
fn add_transpose_times(
    y: &mut DVector<f64>,
    alpha: f64,
    j: &DMatrix<f64>,
    columns: &[usize],
    w: &Vector6<f64>,
) {
    for &c in columns {
        let mut dot = j[(0, c)] * w[0];
        for r in 1..6 {
            dot += j[(r, c)] * w[r];
        }
        y[c] += alpha * dot;
    }
}

/// Test support: asserts that a step took DoF `dof`'s velocity from `v0` to `v1` at Bullet's
/// explicit acceleration `explicit[dof]`, within a thousandth of it (of `floor` where it is
/// smaller).
#[cfg(test)]
pub(crate) fn assert_stepped_explicitly(
    dof: usize,
    (v0, v1): (Real, Real),
    explicit: &DVector<f64>,
    dt: Real,
    floor: f64,
) {
    let stepped = ((v1 - v0) / dt) as f64;
    assert!(
        (stepped - explicit[dof]).abs() < 1e-3 * explicit[dof].abs().max(floor),
        "DoF {dof}: stepped {stepped}, explicit {}",
        explicit[dof]
    );
}

/// Test support: the guard bypass's coverage over a sequence of steps. Every step that starts
/// inside the env's limits must have been corrected (Bullet's explicit step, the bypass
/// working); steps that start past them are counted, and some of them must be left alone
/// (the limit acts there and the bypass stays off), or the sequence never tested that side.
#[cfg(test)]
#[derive(Debug, Default)]
pub(crate) struct GuardCoverage {
    inside: usize,
    past: usize,
    past_uncorrected: usize,
}

#[cfg(test)]
impl GuardCoverage {
    /// Records the step just taken; `inside`: it started inside the limits. Returns `inside`,
    /// so the caller goes on to check the explicit step only where it must hold.
    pub(crate) fn record(&mut self, inside: bool, terms: &ExplicitVelocityTerms) -> bool {
        if inside {
            self.inside += 1;
            assert!(
                terms.corrected(),
                "step {} inside the limits left uncorrected",
                self.inside
            );
        } else {
            self.past += 1;
            self.past_uncorrected += usize::from(!terms.corrected());
        }
        inside
    }

    /// At least `min_inside` steps inside, some past the limits, and the guard tripped there.
    pub(crate) fn assert_covered(&self, min_inside: usize) {
        assert!(
            self.inside > min_inside && self.past > 0,
            "{} steps inside, {} past",
            self.inside,
            self.past
        );
        assert!(
            self.past_uncorrected > 0,
            "the guard never tripped past the limit"
        );
    }
}
