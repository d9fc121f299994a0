//! Constrained thrust allocation as a quadratic programme, solved with clarabel
//! (after Johansen, Fossen & Berge 2004; vessel-data.md E).
//!
//! Variables: per active thruster the Cartesian thrust f_i = (F_xi, F_yi), plus a slack
//! s ∈ R³ on τ. Problem:
//!
//! ```text
//! minimise   Σ ‖f_i‖²  +  w_s ‖s‖²  +  w_Δ Σ ‖f_i − f_i,prev‖²
//! subject to T f + s = τ                                  (extended thrust configuration)
//!            n_kᵀ f_i ≤ r_i,  k = 0..N−1                   (thrust circle as a regular N-gon)
//!            |F_xi − c_xi| ≤ h_i,  |F_yi − c_yi| ≤ h_i      (rate limit, h_i = rate_i·dt/√2)
//! ```
//!
//! Σ‖f_i‖² = Σ F_i² is the convex stand-in for fuel. n_k = (cos 2πk/N, sin 2πk/N); the polygon
//! is inscribed in the circle (r_i = F_max cos(π/N), never exceeds F_max) or circumscribed
//! (r_i = F_max, may exceed F_max by the factor 1/cos(π/N); the actuator clips). The square
//! of half-width h_i = rate·dt/√2 around the previous thrust c_i keeps ‖Δf_i‖ ≤ rate·dt, hence
//! |ΔF_i| ≤ rate·dt. c_i is the previous thrust pulled inside the polygon's inner circle so the
//! constraints always intersect. The w_Δ term stands in for the Δα penalty: it keeps the
//! solution close to the present thrust in the null space of T.
//!
//! Allocation note: the constraint and cost matrices are built once per failure set, but
//! clarabel allocates its workspace inside every `solve`; this optional allocator is therefore
//! not allocation-free per step (the pseudo-inverse default is).

#![allow(clippy::needless_range_loop)]

use super::AllocError;
use super::pseudo_inverse::Cart;
use super::thruster::{MAX_THRUSTERS, ThrusterSpec, ThrusterState};
use crate::math::Vec3;
use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

/// How the thrust circle is approximated by a polygon.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum PolygonFit {
    /// Vertices on the circle: the polygon lies inside, F never exceeds F_max.
    #[default]
    Inscribed,
    /// Edges tangent to the circle: the polygon contains it (F may exceed F_max slightly).
    Circumscribed,
}

/// Parameters of the QP allocator.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct QpParams {
    /// Number of polygon sides N (≥ 3).
    pub polygon_sides: usize,
    /// Inscribed or circumscribed polygon.
    pub polygon: PolygonFit,
    /// Slack weight w_s (1/N² relative to the fuel term, dimensionless ratio).
    pub slack_weight: f64,
    /// Change penalty w_Δ on ‖f − f_prev‖² (dimensionless ratio).
    pub delta_weight: f64,
}

/// The QP allocator (see the module docs).
pub struct QpAllocator {
    count: usize,
    specs: [ThrusterSpec; MAX_THRUSTERS],
    active: [bool; MAX_THRUSTERS],
    params: QpParams,
    /// Index of each active thruster's first variable (2 per thruster).
    var_of: [usize; MAX_THRUSTERS],
    n_active: usize,
    p: CscMatrix<f64>,
    a: CscMatrix<f64>,
    cones: Vec<SupportedConeT<f64>>,
    q: Vec<f64>,
    b: Vec<f64>,
    settings: DefaultSettings<f64>,
    /// The solver of the current failure set, kept between steps: only q and b change from
    /// step to step, so its equilibration and KKT structure are reused (`None` until the first
    /// solve after a rebuild).
    solver: Option<Box<DefaultSolver<f64>>>,
}

impl std::fmt::Debug for QpAllocator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("QpAllocator")
            .field("count", &self.count)
            .field("active", &&self.active[..self.count])
            .field("params", &self.params)
            .finish()
    }
}

impl QpAllocator {
    /// Build for validated `specs` with `params`.
    pub fn new(specs: &[ThrusterSpec], params: QpParams) -> Result<Self, AllocError> {
        let spec_arr = super::thruster::spec_array(specs)?;
        if params.polygon_sides < 3 || params.polygon_sides > 256 {
            return Err(AllocError::InvalidConfig {
                field: "polygon_sides",
                value: params.polygon_sides as f64,
                reason: "must be in 3..=256",
            });
        }
        for (field, value) in [
            ("slack_weight", params.slack_weight),
            ("delta_weight", params.delta_weight),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(AllocError::InvalidConfig {
                    field,
                    value,
                    reason: "must be finite and >= 0",
                });
            }
        }
        if params.slack_weight <= 0.0 {
            return Err(AllocError::InvalidConfig {
                field: "slack_weight",
                value: params.slack_weight,
                reason: "must be > 0 (the slack keeps the QP feasible)",
            });
        }
        let mut active = [false; MAX_THRUSTERS];
        active[..specs.len()].fill(true);
        let settings = DefaultSettings {
            verbose: false,
            max_iter: 200,
            // Halves the solve time on this small, well-scaled problem (measured: 13 iterations
            // either way, solution equal to 1e-8).
            iterative_refinement_enable: false,
            // data updates between steps need both off (no bound here is infinite, so presolve
            // would remove nothing)
            presolve_enable: false,
            input_sparse_dropzeros: false,
            ..DefaultSettings::default()
        };
        let mut s = Self {
            count: specs.len(),
            specs: spec_arr,
            active,
            params,
            var_of: [0; MAX_THRUSTERS],
            n_active: 0,
            p: CscMatrix::zeros((0, 0)),
            a: CscMatrix::zeros((0, 0)),
            cones: Vec::new(),
            q: Vec::new(),
            b: Vec::new(),
            settings,
            solver: None,
        };
        s.rebuild();
        Ok(s)
    }

    /// Mark thruster `i` failed (removed from the problem) or back in service.
    pub fn set_failed(&mut self, i: usize, failed: bool) -> Result<(), AllocError> {
        if i >= self.count {
            return Err(AllocError::IndexOutOfRange {
                index: i,
                count: self.count,
            });
        }
        self.active[i] = !failed;
        self.rebuild();
        Ok(())
    }

    /// Facet distance r_i of thruster i's polygon (N).
    fn radius(&self, i: usize) -> f64 {
        let fmax = self.specs[i].max_thrust_n;
        match self.params.polygon {
            PolygonFit::Inscribed => {
                fmax * (std::f64::consts::PI / self.params.polygon_sides as f64).cos()
            }
            PolygonFit::Circumscribed => fmax,
        }
    }

    fn rebuild(&mut self) {
        let nsides = self.params.polygon_sides;
        let mut k = 0;
        for i in 0..self.count {
            if self.active[i] {
                self.var_of[i] = 2 * k;
                k += 1;
            }
        }
        self.n_active = k;
        let nf = 2 * k;
        let nvar = nf + 3;
        // Cost ½xᵀPx + qᵀx: P diagonal (upper triangle is the diagonal).
        let (mut pi, mut pj, mut pv) = (Vec::new(), Vec::new(), Vec::new());
        for v in 0..nvar {
            pi.push(v);
            pj.push(v);
            pv.push(if v < nf {
                2.0 * (1.0 + self.params.delta_weight)
            } else {
                2.0 * self.params.slack_weight
            });
        }
        self.p = CscMatrix::new_from_triplets(nvar, nvar, pi, pj, pv);
        // Constraints: 3 equalities, N polygon rows and 4 box rows per thruster.
        let (mut ai, mut aj, mut av) = (Vec::new(), Vec::new(), Vec::new());
        let mut push = |r: usize, c: usize, v: f64| {
            if v != 0.0 {
                ai.push(r);
                aj.push(c);
                av.push(v);
            }
        };
        for i in 0..self.count {
            if !self.active[i] {
                continue;
            }
            let (c, s) = (self.var_of[i], &self.specs[i]);
            push(0, c, 1.0);
            push(1, c + 1, 1.0);
            push(2, c, -s.y_m);
            push(2, c + 1, s.x_m);
        }
        for d in 0..3 {
            push(d, nf + d, 1.0);
        }
        let mut row = 3;
        for i in 0..self.count {
            if !self.active[i] {
                continue;
            }
            let c = self.var_of[i];
            for kk in 0..nsides {
                let th = std::f64::consts::TAU * kk as f64 / nsides as f64;
                push(row, c, th.cos());
                push(row, c + 1, th.sin());
                row += 1;
            }
        }
        for i in 0..self.count {
            if !self.active[i] {
                continue;
            }
            let c = self.var_of[i];
            push(row, c, 1.0);
            push(row + 1, c, -1.0);
            push(row + 2, c + 1, 1.0);
            push(row + 3, c + 1, -1.0);
            row += 4;
        }
        self.a = CscMatrix::new_from_triplets(row, nvar, ai, aj, av);
        self.cones = vec![
            SupportedConeT::ZeroConeT(3),
            SupportedConeT::NonnegativeConeT(row - 3),
        ];
        self.q = vec![0.0; nvar];
        self.b = vec![0.0; row];
        self.solver = None;
    }

    /// Solve for τ given the thrusters' present state and the step `dt` (s).
    pub(crate) fn solve(
        &mut self,
        tau: &Vec3,
        current: &[ThrusterState],
        dt: f64,
    ) -> Result<(Cart, bool), AllocError> {
        let nsides = self.params.polygon_sides;
        let nf = 2 * self.n_active;
        let wd = self.params.delta_weight;
        self.b[0] = tau.x;
        self.b[1] = tau.y;
        self.b[2] = tau.z;
        let mut row = 3;
        for i in 0..self.count {
            if self.active[i] {
                let r = self.radius(i);
                self.b[row..row + nsides].fill(r);
                row += nsides;
            }
        }
        for i in 0..self.count {
            if !self.active[i] {
                continue;
            }
            let st = &current[i];
            let (s, c) = st.angle_rad.sin_cos();
            let prev = Vector2::new(st.thrust_n * c, st.thrust_n * s);
            let v = self.var_of[i];
            self.q[v] = -2.0 * wd * prev.x;
            self.q[v + 1] = -2.0 * wd * prev.y;
            // Centre of the rate box, inside the polygon's inner circle.
            let r_in = self.radius(i) * (std::f64::consts::PI / nsides as f64).cos();
            let centre = if prev.norm() > r_in {
                prev * (r_in / prev.norm())
            } else {
                prev
            };
            let h = self.specs[i].thrust_rate_n_per_s * dt / std::f64::consts::SQRT_2;
            self.b[row] = centre.x + h;
            self.b[row + 1] = -centre.x + h;
            self.b[row + 2] = centre.y + h;
            self.b[row + 3] = -centre.y + h;
            row += 4;
        }
        for v in nf..nf + 3 {
            self.q[v] = 0.0;
        }
        let setup_err = |e: &dyn std::fmt::Debug| AllocError::Solver {
            status: format!("setup: {e:?}"),
        };
        // taken out for the solve and put back after (a failed solve drops it: rebuilt next step)
        let mut solver = match self.solver.take() {
            Some(mut solver) => {
                solver.update_q(&self.q).map_err(|e| setup_err(&e))?;
                solver.update_b(&self.b).map_err(|e| setup_err(&e))?;
                solver
            }
            None => Box::new(
                DefaultSolver::new(
                    &self.p,
                    &self.q,
                    &self.a,
                    &self.b,
                    &self.cones,
                    self.settings.clone(),
                )
                .map_err(|e| setup_err(&e))?,
            ),
        };
        solver.solve();
        let sol = &solver.solution;
        match sol.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => {}
            // A real-time allocator takes the last iterate if it satisfies the constraints.
            SolverStatus::MaxIterations | SolverStatus::InsufficientProgress
                if sol.r_prim <= 1e-6 => {}
            other => {
                return Err(AllocError::Solver {
                    status: format!("{other:?}"),
                });
            }
        }
        let mut f: Cart = [Vector2::zeros(); MAX_THRUSTERS];
        let mut saturated = false;
        for i in 0..self.count {
            if self.active[i] {
                let v = self.var_of[i];
                f[i] = Vector2::new(sol.x[v], sol.x[v + 1]);
                if f[i].norm()
                    >= self.radius(i) * (std::f64::consts::PI / nsides as f64).cos() - 1e-6
                {
                    saturated = true;
                }
            }
        }
        let slack = Vec3::new(sol.x[nf], sol.x[nf + 1], sol.x[nf + 2]);
        if slack.norm() > 1e-4 * (1.0 + tau.norm()) {
            saturated = true;
        }
        self.solver = Some(solver);
        Ok((f, saturated))
    }
}
