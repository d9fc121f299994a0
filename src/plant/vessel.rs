//! Vessel parameters and the low-frequency model of eqs (1)–(3):
//! M ν̇ + C(ν) ν + D(ν) ν = τ + τ_env, η̇ = J(ψ) ν.
//!
//! Parameter provenance (see `docs/vessel-model.md`): CyberShip II after Skjetne, Smogeli &
//! Fossen (2004), set A of `docs/vessel-data.md`; the 6 ft module is set A Froude
//! scaled to L = 1.8288 m by [`VesselParams::froude_scaled`], computed here, never copied.

use crate::math::{Mat3, Vec3};
use serde::{Deserialize, Serialize};

/// Hydrodynamic added-mass derivatives (SNAME notation, all usually ≤ 0).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AddedMass {
    /// X_u̇ (kg).
    pub x_udot: f64,
    /// Y_v̇ (kg).
    pub y_vdot: f64,
    /// Y_ṙ (kg·m).
    pub y_rdot: f64,
    /// N_v̇ (kg·m).
    pub n_vdot: f64,
    /// N_ṙ (kg·m²).
    pub n_rdot: f64,
}

/// Damping derivatives of the D(ν) of set A (linear, quadratic, cubic surge).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Damping {
    /// X_u (kg/s).
    pub x_u: f64,
    /// X_|u|u (kg/m).
    pub x_uu: f64,
    /// X_uuu (kg·s/m²).
    pub x_uuu: f64,
    /// Y_v (kg/s).
    pub y_v: f64,
    /// Y_|v|v (kg/m).
    pub y_vv: f64,
    /// Y_|r|v (kg).
    pub y_rv: f64,
    /// Y_r (kg·m/s).
    pub y_r: f64,
    /// Y_|v|r (kg).
    pub y_vr: f64,
    /// Y_|r|r (kg·m).
    pub y_rr: f64,
    /// N_v (kg·m/s).
    pub n_v: f64,
    /// N_|v|v (kg).
    pub n_vv: f64,
    /// N_|r|v (kg·m).
    pub n_rv: f64,
    /// N_r (kg·m²/s).
    pub n_r: f64,
    /// N_|v|r (kg·m).
    pub n_vr: f64,
    /// N_|r|r (kg·m²).
    pub n_rr: f64,
}

/// Rigid-body and hydrodynamic parameters of one 3-DOF vessel.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VesselParams {
    /// Human-readable name.
    pub name: String,
    /// Length overall (m).
    pub length_m: f64,
    /// Beam (m).
    pub beam_m: f64,
    /// Mass m (kg).
    pub mass_kg: f64,
    /// Yaw moment of inertia about the CO, I_z (kg·m²).
    pub iz_kg_m2: f64,
    /// Longitudinal centre of gravity x_g (m).
    pub xg_m: f64,
    /// Added mass.
    pub added_mass: AddedMass,
    /// Damping.
    pub damping: Damping,
}

/// A vessel file: published parameters, or a Froude-scaled version of another vessel file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum VesselSpec {
    /// Parameters given directly.
    Params(VesselParams),
    /// Set `base` (a built-in name or a path relative to this file) Froude-scaled to `length_m`.
    FroudeScaled {
        /// Built-in name (`"cybership2"`) or a vessel file path.
        base: String,
        /// Target length (m).
        length_m: f64,
        /// New name.
        name: String,
    },
}

/// An invalid vessel parameter.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum VesselError {
    /// A value that must be finite and positive is not.
    #[error("vessel '{vessel}': {field} = {value} must be finite and > 0")]
    NotPositive {
        /// Vessel name.
        vessel: String,
        /// Offending field.
        field: &'static str,
        /// Offending value.
        value: f64,
    },
    /// M is not symmetric positive definite.
    #[error("vessel '{vessel}': mass matrix M is not symmetric positive definite")]
    MassNotSpd {
        /// Vessel name.
        vessel: String,
    },
    /// A field is NaN or infinite.
    #[error("vessel '{vessel}': {field} is not finite")]
    NotFinite {
        /// Vessel name.
        vessel: String,
        /// Offending field.
        field: &'static str,
    },
    /// Unknown built-in vessel name.
    #[error("unknown built-in vessel '{0}' (known: cybership2, module_6ft)")]
    UnknownBuiltin(String),
    /// A hull dimension beyond [`MAX_HULL_M`] (issue 24: `length_m: 1e12` hung the viewer).
    #[error("vessel '{vessel}': {field} = {value} m is beyond the {max} m a hull may measure", max = MAX_HULL_M)]
    TooLarge {
        /// Vessel name.
        vessel: String,
        /// Offending field.
        field: &'static str,
        /// Offending value.
        value: f64,
    },
}

/// The largest hull length or beam a vessel file may give (m).
pub const MAX_HULL_M: f64 = 500.0;

impl VesselParams {
    /// CyberShip II (set A: Skjetne, Smogeli & Fossen 2004). The 2004 values are pinned (not the
    /// slightly different 2005 ones).
    pub fn cybership2() -> Self {
        Self {
            name: "CyberShip II (Skjetne, Smogeli & Fossen 2004)".into(),
            length_m: 1.255,
            beam_m: 0.29,
            mass_kg: 23.8,
            iz_kg_m2: 1.76,
            xg_m: 0.046,
            added_mass: AddedMass {
                x_udot: -2.0,
                y_vdot: -10.0,
                y_rdot: 0.0,
                n_vdot: 0.0,
                n_rdot: -1.0,
            },
            damping: Damping {
                x_u: -0.72253,
                x_uu: -1.32742,
                x_uuu: -5.86643,
                y_v: -0.88965,
                y_vv: -36.47287,
                y_rv: -0.805,
                y_r: -7.250,
                y_vr: -0.845,
                y_rr: -3.450,
                n_v: 0.03130,
                n_vv: 3.95645,
                n_rv: 0.130,
                n_r: -1.900,
                n_vr: 0.080,
                n_rr: -0.750,
            },
        }
    }

    /// The paper's 6 ft (1.8288 m) MOB module: CyberShip II Froude-scaled (set C).
    pub fn module_6ft() -> Self {
        let mut p = Self::cybership2().froude_scaled(1.8288);
        p.name = "6 ft MOB module (CyberShip II Froude-scaled to 1.8288 m)".into();
        p
    }

    /// A built-in vessel by name: `"cybership2"` or `"module_6ft"`.
    pub fn builtin(name: &str) -> Result<Self, VesselError> {
        match name {
            "cybership2" => Ok(Self::cybership2()),
            "module_6ft" => Ok(Self::module_6ft()),
            other => Err(VesselError::UnknownBuiltin(other.to_string())),
        }
    }

    /// Froude scaling to a new length: with λ = L_new / L, mass λ³, inertia λ⁵, m·x_g λ⁴,
    /// X_u, Y_v λ^2.5, X_|u|u, Y_|v|v λ², X_uuu λ^1.5, Y_r, N_v λ^3.5, N_r λ^4.5,
    /// Y_|r|v, Y_|v|r, N_|v|v λ³, Y_|r|r, N_|r|v, N_|v|r λ⁴, N_|r|r λ⁵ (vessel-data.md C).
    pub fn froude_scaled(&self, length_m: f64) -> Self {
        let l = length_m / self.length_m;
        let p = |e: f64| l.powf(e);
        let a = &self.added_mass;
        let d = &self.damping;
        Self {
            name: format!("{} scaled to {length_m} m", self.name),
            length_m,
            beam_m: self.beam_m * l,
            mass_kg: self.mass_kg * p(3.0),
            iz_kg_m2: self.iz_kg_m2 * p(5.0),
            xg_m: self.xg_m * l,
            added_mass: AddedMass {
                x_udot: a.x_udot * p(3.0),
                y_vdot: a.y_vdot * p(3.0),
                y_rdot: a.y_rdot * p(4.0),
                n_vdot: a.n_vdot * p(4.0),
                n_rdot: a.n_rdot * p(5.0),
            },
            damping: Damping {
                x_u: d.x_u * p(2.5),
                x_uu: d.x_uu * p(2.0),
                x_uuu: d.x_uuu * p(1.5),
                y_v: d.y_v * p(2.5),
                y_vv: d.y_vv * p(2.0),
                y_rv: d.y_rv * p(3.0),
                y_r: d.y_r * p(3.5),
                y_vr: d.y_vr * p(3.0),
                y_rr: d.y_rr * p(4.0),
                n_v: d.n_v * p(3.5),
                n_vv: d.n_vv * p(3.0),
                n_rv: d.n_rv * p(4.0),
                n_r: d.n_r * p(4.5),
                n_vr: d.n_vr * p(4.0),
                n_rr: d.n_rr * p(5.0),
            },
        }
    }

    /// Check physical consistency: positive mass, inertia, length; finite values; M SPD.
    pub fn validate(&self) -> Result<(), VesselError> {
        let pos = |field: &'static str, value: f64| {
            if value.is_finite() && value > 0.0 {
                Ok(())
            } else {
                Err(VesselError::NotPositive {
                    vessel: self.name.clone(),
                    field,
                    value,
                })
            }
        };
        pos("length_m", self.length_m)?;
        pos("beam_m", self.beam_m)?;
        for (field, value) in [("length_m", self.length_m), ("beam_m", self.beam_m)] {
            if value > MAX_HULL_M {
                return Err(VesselError::TooLarge {
                    vessel: self.name.clone(),
                    field,
                    value,
                });
            }
        }
        pos("mass_kg", self.mass_kg)?;
        pos("iz_kg_m2", self.iz_kg_m2)?;
        let a = &self.added_mass;
        let d = &self.damping;
        let all = [
            ("xg_m", self.xg_m),
            (
                "added_mass",
                a.x_udot + a.y_vdot + a.y_rdot + a.n_vdot + a.n_rdot,
            ),
            (
                "damping",
                d.x_u + d.x_uu + d.x_uuu + d.y_v + d.y_vv + d.y_rv + d.y_r + d.y_vr,
            ),
            (
                "damping",
                d.y_rr + d.n_v + d.n_vv + d.n_rv + d.n_r + d.n_vr + d.n_rr,
            ),
        ];
        for (field, v) in all {
            if !v.is_finite() {
                return Err(VesselError::NotFinite {
                    vessel: self.name.clone(),
                    field,
                });
            }
        }
        let m = self.mass_matrix();
        if (m - m.transpose()).norm() > 1e-9 * m.norm() || m.cholesky().is_none() {
            return Err(VesselError::MassNotSpd {
                vessel: self.name.clone(),
            });
        }
        Ok(())
    }

    /// M = M_RB + M_A (eq. 1), symmetrised: m23 = m32 = m x_g − ½(Y_ṙ + N_v̇).
    pub fn mass_matrix(&self) -> Mat3 {
        let a = &self.added_mass;
        let m = self.mass_kg;
        let m23 = m * self.xg_m - 0.5 * (a.y_rdot + a.n_vdot);
        Mat3::new(
            m - a.x_udot,
            0.0,
            0.0,
            0.0,
            m - a.y_vdot,
            m23,
            0.0,
            m23,
            self.iz_kg_m2 - a.n_rdot,
        )
    }

    /// Linear part of D (ν = 0), for observers and linear analysis.
    pub fn linear_damping(&self) -> Mat3 {
        let d = &self.damping;
        Mat3::new(-d.x_u, 0.0, 0.0, 0.0, -d.y_v, -d.y_r, 0.0, -d.n_v, -d.n_r)
    }
}

/// Coriolis–centripetal matrix built from M alone (rigid body + added mass), skew-symmetric:
/// C(ν) = [[0, 0, −(m22 v + m23 r)], [0, 0, m11 u], [m22 v + m23 r, −m11 u, 0]].
/// For set A this equals C_RB + C_A of vessel-data.md A.
#[inline]
pub fn coriolis(m: &Mat3, nu: &Vec3) -> Mat3 {
    let (u, v, r) = (nu.x, nu.y, nu.z);
    let c13 = -(m[(1, 1)] * v + m[(1, 2)] * r);
    let c23 = m[(0, 0)] * u;
    Mat3::new(0.0, 0.0, c13, 0.0, 0.0, c23, -c13, -c23, 0.0)
}

/// The damping matrix D(ν) of set A (linear + quadratic + cubic surge).
#[inline]
pub fn damping_matrix(d: &Damping, nu: &Vec3) -> Mat3 {
    let (u, v, r) = (nu.x, nu.y, nu.z);
    let (au, av, ar) = (u.abs(), v.abs(), r.abs());
    Mat3::new(
        -d.x_u - d.x_uu * au - d.x_uuu * u * u,
        0.0,
        0.0,
        0.0,
        -d.y_v - d.y_vv * av - d.y_rv * ar,
        -d.y_r - d.y_vr * av - d.y_rr * ar,
        0.0,
        -d.n_v - d.n_vv * av - d.n_rv * ar,
        -d.n_r - d.n_vr * av - d.n_rr * ar,
    )
}

/// The vessel model used in simulation: parameters with M and M⁻¹ precomputed.
#[derive(Clone, Debug)]
pub struct VesselModel {
    /// The parameters.
    pub params: VesselParams,
    /// M (eq. 1).
    pub m: Mat3,
    /// M⁻¹.
    pub m_inv: Mat3,
}

impl VesselModel {
    /// Validate parameters and precompute M⁻¹.
    pub fn new(params: VesselParams) -> Result<Self, VesselError> {
        params.validate()?;
        let m = params.mass_matrix();
        let m_inv = m.try_inverse().ok_or_else(|| VesselError::MassNotSpd {
            vessel: params.name.clone(),
        })?;
        Ok(Self { params, m, m_inv })
    }

    /// ν̇ from eq. (1) with relative velocity ν_r = ν − ν_c:
    /// M ν̇ = τ + τ_env − C(ν_r) ν_r − D(ν_r) ν_r (constant, irrotational current).
    #[inline]
    pub fn acceleration(&self, nu_r: &Vec3, tau_total: &Vec3) -> Vec3 {
        let c = coriolis(&self.m, nu_r);
        let d = damping_matrix(&self.params.damping, nu_r);
        self.m_inv * (tau_total - c * nu_r - d * nu_r)
    }

    /// Kinetic energy ½ νᵀ M ν (J).
    pub fn kinetic_energy(&self, nu: &Vec3) -> f64 {
        0.5 * nu.dot(&(self.m * nu))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rel(a: f64, b: f64) -> f64 {
        ((a - b) / b).abs()
    }

    #[test]
    fn froude_scaling_reproduces_set_c() {
        let p = VesselParams::module_6ft();
        let m = p.mass_matrix();
        // Set C of vessel-data.md, printed to 3–5 significant figures.
        assert!(rel(p.mass_kg, 73.65) < 1e-3, "{}", p.mass_kg);
        assert!(rel(p.iz_kg_m2, 11.56) < 1e-3, "{}", p.iz_kg_m2);
        assert!(rel(p.xg_m, 0.0670) < 2e-3);
        assert!(rel(m[(0, 0)], 79.834) < 1e-4, "{}", m[(0, 0)]);
        assert!(rel(m[(1, 1)], 104.589) < 1e-4, "{}", m[(1, 1)]);
        assert!(rel(m[(1, 2)], 4.9366) < 1e-4, "{}", m[(1, 2)]);
        assert!(rel(m[(2, 2)], 18.135) < 1e-4, "{}", m[(2, 2)]);
        let d = &p.damping;
        let table = [
            (d.x_u, -1.852),
            (d.x_uu, -2.819),
            (d.x_uuu, -10.319),
            (d.y_v, -2.280),
            (d.y_vv, -77.449),
            (d.y_rv, -2.491),
            (d.y_r, -27.081),
            (d.y_vr, -2.615),
            (d.y_rr, -15.556),
            (d.n_v, 0.1169),
            (d.n_vv, 12.243),
            (d.n_rv, 0.586),
            (d.n_r, -10.342),
            (d.n_vr, 0.361),
            (d.n_rr, -4.928),
        ];
        for (i, (got, want)) in table.iter().enumerate() {
            assert!(rel(*got, *want) < 2e-3, "entry {i}: {got} vs {want}");
        }
    }

    #[test]
    fn set_a_mass_matrix_matches_publication() {
        let m = VesselParams::cybership2().mass_matrix();
        let want = Mat3::new(25.8, 0.0, 0.0, 0.0, 33.8, 1.0948, 0.0, 1.0948, 2.76);
        assert!((m - want).norm() < 1e-12);
    }

    #[test]
    fn coriolis_is_skew_and_does_no_work() {
        let m = VesselParams::module_6ft().mass_matrix();
        for k in 0..20 {
            let nu = Vec3::new(
                0.3 * (k as f64).sin(),
                -0.2 + 0.03 * k as f64,
                0.1 * (k as f64).cos(),
            );
            let c = coriolis(&m, &nu);
            assert!((c + c.transpose()).norm() < 1e-14);
            assert!(nu.dot(&(c * nu)).abs() < 1e-12);
        }
    }

    #[test]
    fn coriolis_from_m_equals_crb_plus_ca_of_set_a() {
        let p = VesselParams::cybership2();
        let m = p.mass_matrix();
        let nu = Vec3::new(0.2, -0.1, 0.3);
        let (u, v, r) = (nu.x, nu.y, nu.z);
        let a = &p.added_mass;
        let c13 = -p.mass_kg * (p.xg_m * r + v) + a.y_vdot * v + 0.5 * (a.n_vdot + a.y_rdot) * r;
        let c23 = p.mass_kg * u - a.x_udot * u;
        let want = Mat3::new(0.0, 0.0, c13, 0.0, 0.0, c23, -c13, -c23, 0.0);
        assert!((coriolis(&m, &nu) - want).norm() < 1e-12);
    }

    #[test]
    fn bad_parameters_are_rejected_with_the_value() {
        let mut p = VesselParams::cybership2();
        p.mass_kg = -1.0;
        let e = p.validate().unwrap_err().to_string();
        assert!(e.contains("mass_kg") && e.contains("-1"), "{e}");
        let mut p = VesselParams::cybership2();
        p.damping.x_u = f64::NAN;
        assert!(matches!(p.validate(), Err(VesselError::NotFinite { .. })));
        assert!(VesselParams::builtin("nope").is_err());
    }
}
