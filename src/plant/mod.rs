//! The plant: the 3-DOF low-frequency vessel model (eqs 1–3), its environment, and the
//! fixed-step RK4 integration of one hull.

pub mod environment;
pub mod sensor;
pub mod vessel;

pub use environment::{Environment, EnvironmentSpec};
pub use vessel::{VesselModel, VesselParams, VesselSpec};

use crate::math::{Mat3, Vec3, rotation, wrap_angle};

/// The state of one hull: η (Earth-fixed pose) and ν (body velocity).
#[derive(Clone, Copy, Debug, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct HullState {
    /// η = [x (m), y (m), ψ (rad)], ψ wrapped to (−π, π].
    pub eta: Vec3,
    /// ν = [u (m/s), v (m/s), r (rad/s)].
    pub nu: Vec3,
}

/// Time derivative of (η, ν) per eqs (1)–(2), with the current ν_c = Jᵀ(ψ) V_c (Earth-fixed,
/// constant) entering through ν_r = ν − ν_c, and the loads held over the step:
/// `tau_body` in the body frame, `load_earth` Earth-fixed (rotated with ψ inside the step).
#[inline]
pub fn derivative(
    model: &VesselModel,
    s: &HullState,
    tau_body: &Vec3,
    load_earth: &Vec3,
    current_earth: &Vec3,
) -> (Vec3, Vec3) {
    derivative_rotated(
        model,
        s,
        &rotation(s.eta.z),
        tau_body,
        load_earth,
        current_earth,
    )
}

/// [`derivative`] with J(ψ) of `s` given (`j` must be `rotation(s.eta.z)`): a host that
/// already rotated by the hull's heading this step hands it on instead of a second `sin_cos`.
#[inline]
pub fn derivative_rotated(
    model: &VesselModel,
    s: &HullState,
    j: &Mat3,
    tau_body: &Vec3,
    load_earth: &Vec3,
    current_earth: &Vec3,
) -> (Vec3, Vec3) {
    let jt = j.transpose();
    let nu_c = jt * current_earth;
    let nu_r = s.nu - nu_c;
    let tau = tau_body + jt * load_earth;
    (j * s.nu, model.acceleration(&nu_r, &tau))
}

/// One fixed-step classical RK4 step of eqs (1)–(2); the heading is wrapped after the step.
#[inline]
pub fn rk4_step(
    model: &VesselModel,
    s: &HullState,
    tau_body: &Vec3,
    load_earth: &Vec3,
    current_earth: &Vec3,
    h: f64,
) -> HullState {
    rk4_step_rotated(
        model,
        s,
        &rotation(s.eta.z),
        tau_body,
        load_earth,
        current_earth,
        h,
    )
}

/// [`rk4_step`] with J(ψ) of the start state given (`j0` must be `rotation(s.eta.z)`): the
/// first stage reuses it (the same numbers, one `sin_cos` fewer per step).
#[inline]
pub fn rk4_step_rotated(
    model: &VesselModel,
    s: &HullState,
    j0: &Mat3,
    tau_body: &Vec3,
    load_earth: &Vec3,
    current_earth: &Vec3,
    h: f64,
) -> HullState {
    let f = |st: &HullState| derivative(model, st, tau_body, load_earth, current_earth);
    let add = |st: &HullState, k: &(Vec3, Vec3), a: f64| HullState {
        eta: st.eta + k.0 * a,
        nu: st.nu + k.1 * a,
    };
    let k1 = derivative_rotated(model, s, j0, tau_body, load_earth, current_earth);
    let k2 = f(&add(s, &k1, 0.5 * h));
    let k3 = f(&add(s, &k2, 0.5 * h));
    let k4 = f(&add(s, &k3, h));
    let mut eta = s.eta + (k1.0 + 2.0 * k2.0 + 2.0 * k3.0 + k4.0) * (h / 6.0);
    let nu = s.nu + (k1.1 + 2.0 * k2.1 + 2.0 * k3.1 + k4.1) * (h / 6.0);
    eta.z = wrap_angle(eta.z);
    HullState { eta, nu }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::vessel::Damping;

    fn undamped() -> VesselModel {
        let mut p = VesselParams::module_6ft();
        p.damping = Damping {
            x_u: 0.0,
            x_uu: 0.0,
            x_uuu: 0.0,
            y_v: 0.0,
            y_vv: 0.0,
            y_rv: 0.0,
            y_r: 0.0,
            y_vr: 0.0,
            y_rr: 0.0,
            n_v: 0.0,
            n_vv: 0.0,
            n_rv: 0.0,
            n_r: 0.0,
            n_vr: 0.0,
            n_rr: 0.0,
        };
        VesselModel::new(p).unwrap()
    }

    #[test]
    fn rk4_conserves_kinetic_energy_without_forces_or_damping() {
        // ½νᵀMν is a first integral of M ν̇ + C(ν)ν = 0 (νᵀCν = 0). RK4 at h = 0.01 s over
        // 100 s (10⁴ steps) must keep it to a relative 1e-9.
        let m = undamped();
        let mut s = HullState {
            eta: Vec3::new(1.0, 2.0, 0.3),
            nu: Vec3::new(0.2, -0.1, 0.25),
        };
        let e0 = m.kinetic_energy(&s.nu);
        let z = Vec3::zeros();
        for _ in 0..10_000 {
            s = rk4_step(&m, &s, &z, &z, &z, 0.01);
        }
        let e1 = m.kinetic_energy(&s.nu);
        assert!(((e1 - e0) / e0).abs() < 1e-9, "{e0} -> {e1}");
    }

    #[test]
    fn damping_dissipates_and_integration_is_deterministic() {
        let m = VesselModel::new(VesselParams::module_6ft()).unwrap();
        let z = Vec3::zeros();
        let mut a = HullState {
            eta: Vec3::zeros(),
            nu: Vec3::new(0.3, 0.1, 0.2),
        };
        let mut b = a;
        let mut e = m.kinetic_energy(&a.nu);
        for _ in 0..1000 {
            a = rk4_step(&m, &a, &z, &z, &z, 0.01);
            b = rk4_step(&m, &b, &z, &z, &z, 0.01);
            let e1 = m.kinetic_energy(&a.nu);
            assert!(e1 <= e + 1e-15);
            e = e1;
        }
        assert_eq!(a, b);
    }

    #[test]
    fn steady_current_drifts_an_uncontrolled_hull_at_current_speed() {
        let m = VesselModel::new(VesselParams::module_6ft()).unwrap();
        let z = Vec3::zeros();
        let vc = Vec3::new(0.0, 0.05, 0.0);
        let mut s = HullState::default();
        for _ in 0..30_000 {
            s = rk4_step(&m, &s, &z, &z, &vc, 0.01);
        }
        let ned_vel = rotation(s.eta.z) * s.nu;
        assert!((ned_vel - vc).norm() < 2e-3, "{ned_vel:?}");
    }
}
