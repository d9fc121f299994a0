//! Wave-frequency motion for the measurement (vessel-data.md G).
//!
//! Two models of the wave elevation ζ(t) at the vessel, selectable in RON:
//!
//! - **JONSWAP**: S(ω) = (1 − 0.287 ln γ)(5/16) H_s² ω_p⁴ ω⁻⁵ exp(−1.25 (ω_p/ω)⁴)
//!   γ^exp(−(ω − ω_p)²/(2σ²ω_p²)), σ = 0.07 (ω < ω_p) or 0.09, ω_p = 2π/T_p. `components`
//!   frequencies, one per equal bin of [ω_p/2, 2.5 ω_p] at a seeded random position inside the
//!   bin (so the record does not repeat with period 2π/Δω), amplitudes a_k = √(2 S(ω_k) Δω),
//!   seeded random phases φ_k: ζ(t) = Σ a_k cos(ω_k t + φ_k), and its quadrature
//!   ζ_q(t) = Σ a_k sin(ω_k t + φ_k).
//! - **Shaping filter**: h(s) = K_w s / (s² + 2λω₀ s + ω₀²), ω₀ = ω_p, K_w = 2λω₀σ with
//!   σ² = max S(ω) (so |h(jω₀)|² = S(ω_p)), driven by seeded white noise of intensity π (so the
//!   output variance ≈ ∫₀^∞ |h|² dω). State x = [x₁, x₂], ẋ₁ = x₂,
//!   ẋ₂ = −ω₀² x₁ − 2λω₀ x₂ + K_w w, ζ = x₂, ζ_q = ω₀ x₁.
//!
//! **Response (a deliberately simple RAO, documented assumption)**: the wave-frequency pose in
//! the Earth frame for waves travelling towards `heading_rad` = β is
//! x_w = k_h cos β ζ_q, y_w = k_h sin β ζ_q (horizontal orbital motion, in quadrature with the
//! elevation, along the wave direction), ψ_w = k_ψ sin(2(β − ψ)) ζ (no yaw in head, following or
//! beam seas, most in quartering seas). Defaults k_h = 0.5 m/m (a 1.83 m module in ~1.5 m basin
//! waves follows the orbital motion only partly), k_ψ = 0.5 rad/m.
//!
//! Construction allocates nothing beyond the fixed arrays; sampling never allocates.

// Index loops over the fixed component arrays (several arrays per index).
#![allow(clippy::needless_range_loop)]

use super::EstimationError;
use crate::math::Vec3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};
use std::f64::consts::{PI, TAU};

/// Maximum number of JONSWAP components.
pub const MAX_WAVE_COMPONENTS: usize = 64;

/// Largest internal integration step of the shaping filter (s).
const FILTER_MAX_STEP_S: f64 = 0.002;

fn default_gamma() -> f64 {
    3.3
}
fn default_components() -> usize {
    25
}

/// Which wave-elevation model drives the wave-frequency motion.
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum WaveModel {
    /// Sum of JONSWAP components (default).
    #[default]
    Jonswap,
    /// Second-order shaping filter driven by white noise.
    ShapingFilter {
        /// Relative damping λ of the filter (dimensionless, 0 < λ ≤ 1; 0.1 is typical).
        lambda: f64,
    },
}

/// Per-DOF response gains from elevation to wave-frequency pose (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WaveRao {
    /// Horizontal motion per metre of elevation, along the wave direction (m/m).
    pub horizontal_m_per_m: f64,
    /// Yaw motion per metre of elevation at quartering incidence (rad/m).
    pub yaw_rad_per_m: f64,
}

impl Default for WaveRao {
    fn default() -> Self {
        Self {
            horizontal_m_per_m: 0.5,
            yaw_rad_per_m: 0.5,
        }
    }
}

/// Sea-state parameters (RON).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WaveSpec {
    /// Significant wave height H_s (m, ≥ 0; 0 = calm).
    pub hs_m: f64,
    /// Peak period T_p (s, > 0; refused by the parser otherwise).
    pub tp_s: crate::units::PositiveSeconds,
    /// JONSWAP peak enhancement γ (dimensionless, 1..=10; default 3.3).
    #[serde(default = "default_gamma")]
    pub gamma: f64,
    /// Direction the waves travel towards, Earth frame (rad).
    pub heading_rad: f64,
    /// Number of JONSWAP components (1..=64; default 25).
    #[serde(default = "default_components")]
    pub components: usize,
    /// Elevation model (default JONSWAP).
    #[serde(default)]
    pub model: WaveModel,
    /// Response gains (default k_h = 0.5 m/m, k_ψ = 0.5 rad/m).
    #[serde(default)]
    pub rao: WaveRao,
}

impl Default for WaveSpec {
    /// The basin sea state of vessel-data.md F: H_s = 3 cm, T_p = 1 s, γ = 3.3, head-on
    /// along x.
    fn default() -> Self {
        Self {
            hs_m: 0.03,
            tp_s: crate::units::PositiveSeconds::new(1.0).expect("1 s is positive"),
            gamma: 3.3,
            heading_rad: 0.0,
            components: 25,
            model: WaveModel::Jonswap,
            rao: WaveRao::default(),
        }
    }
}

impl WaveSpec {
    /// Peak frequency ω_p = 2π/T_p (rad/s).
    pub fn peak_frequency(&self) -> f64 {
        TAU / self.tp_s.get()
    }

    /// The JONSWAP spectral density S(ω) (m²·s/rad) at ω (rad/s).
    pub fn jonswap(&self, omega: f64) -> f64 {
        if omega <= 0.0 {
            return 0.0;
        }
        let wp = self.peak_frequency();
        let sigma = if omega < wp { 0.07 } else { 0.09 };
        let r = (-(omega - wp).powi(2) / (2.0 * sigma * sigma * wp * wp)).exp();
        (1.0 - 0.287 * self.gamma.ln())
            * (5.0 / 16.0)
            * self.hs_m.powi(2)
            * wp.powi(4)
            * omega.powi(-5)
            * (-1.25 * (wp / omega).powi(4)).exp()
            * self.gamma.powf(r)
    }

    /// Check every field; errors name the field and value.
    pub fn validate(&self) -> Result<(), EstimationError> {
        let bad = |name, value, reason| {
            Err(EstimationError::InvalidParameter {
                name,
                value,
                reason,
            })
        };
        if !(self.hs_m.is_finite() && self.hs_m >= 0.0) {
            return bad("hs_m", self.hs_m, "must be finite and >= 0");
        }
        if !(self.gamma.is_finite() && (1.0..=10.0).contains(&self.gamma)) {
            return bad("gamma", self.gamma, "must be in 1..=10");
        }
        if !self.heading_rad.is_finite() {
            return bad("heading_rad", self.heading_rad, "must be finite");
        }
        if self.components == 0 || self.components > MAX_WAVE_COMPONENTS {
            return bad("components", self.components as f64, "must be in 1..=64");
        }
        if let WaveModel::ShapingFilter { lambda } = self.model
            && !(lambda.is_finite() && lambda > 0.0 && lambda <= 1.0)
        {
            return bad("lambda", lambda, "must be in (0, 1]");
        }
        for (name, v) in [
            ("rao.horizontal_m_per_m", self.rao.horizontal_m_per_m),
            ("rao.yaw_rad_per_m", self.rao.yaw_rad_per_m),
        ] {
            if !v.is_finite() {
                return bad(name, v, "must be finite");
            }
        }
        Ok(())
    }
}

/// Wave elevation and wave-frequency pose at one instant.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct WaveSample {
    /// Elevation ζ at the vessel (m).
    pub elevation_m: f64,
    /// Wave-frequency pose η_w = [x_w, y_w, ψ_w] (m, m, rad), Earth frame, to add to the
    /// low-frequency pose in the measurement.
    pub pose: Vec3,
}

// Fixed arrays keep sampling allocation-free; the size difference is intended.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug)]
enum Kind {
    Jonswap {
        n: usize,
        omega: [f64; MAX_WAVE_COMPONENTS],
        amp: [f64; MAX_WAVE_COMPONENTS],
        phase: [f64; MAX_WAVE_COMPONENTS],
        /// Phasor cache for fixed-step sampling (see `sample`).
        cache: Box<PhasorCache>,
    },
    Filter {
        x1: f64,
        x2: f64,
        t: f64,
        omega0: f64,
        lambda: f64,
        kw: f64,
        rng: Box<ChaCha8Rng>,
    },
}

/// cos/sin of ω_k t + φ_k at the last sample time, and the rotation e^{iω_k Δt} for the last
/// step length, so equal steps cost a complex multiply per component instead of a sin/cos.
#[derive(Clone, Debug)]
struct PhasorCache {
    valid: bool,
    t: f64,
    dt: f64,
    steps_since_sync: u32,
    cos: [f64; MAX_WAVE_COMPONENTS],
    sin: [f64; MAX_WAVE_COMPONENTS],
    rot_cos: [f64; MAX_WAVE_COMPONENTS],
    rot_sin: [f64; MAX_WAVE_COMPONENTS],
}

/// Re-evaluate the phasors directly after this many rotated steps (bounds round-off drift).
const PHASOR_RESYNC_STEPS: u32 = 4096;

/// A seeded wave-frequency motion generator (see the module docs).
#[derive(Clone, Debug)]
pub struct WaveMotion {
    spec: WaveSpec,
    kind: Kind,
}

impl WaveMotion {
    /// Build from `spec` with RNG seed `seed` (phases / noise are reproducible per seed).
    pub fn new(spec: &WaveSpec, seed: u64) -> Result<Self, EstimationError> {
        spec.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let wp = spec.peak_frequency();
        let kind = match spec.model {
            WaveModel::Jonswap => {
                let n = spec.components;
                let (lo, hi) = (0.5 * wp, 2.5 * wp);
                let dw = (hi - lo) / n as f64;
                let mut omega = [0.0; MAX_WAVE_COMPONENTS];
                let mut amp = [0.0; MAX_WAVE_COMPONENTS];
                let mut phase = [0.0; MAX_WAVE_COMPONENTS];
                for k in 0..n {
                    let u: f64 = rng.random();
                    omega[k] = lo + (k as f64 + u) * dw;
                    amp[k] = (2.0 * spec.jonswap(omega[k]) * dw).sqrt();
                    phase[k] = TAU * rng.random::<f64>();
                }
                Kind::Jonswap {
                    n,
                    omega,
                    amp,
                    phase,
                    cache: Box::new(PhasorCache {
                        valid: false,
                        t: 0.0,
                        dt: 0.0,
                        steps_since_sync: 0,
                        cos: [0.0; MAX_WAVE_COMPONENTS],
                        sin: [0.0; MAX_WAVE_COMPONENTS],
                        rot_cos: [0.0; MAX_WAVE_COMPONENTS],
                        rot_sin: [0.0; MAX_WAVE_COMPONENTS],
                    }),
                }
            }
            WaveModel::ShapingFilter { lambda } => {
                let smax = spec.jonswap(wp);
                Kind::Filter {
                    x1: 0.0,
                    x2: 0.0,
                    t: 0.0,
                    omega0: wp,
                    lambda,
                    kw: 2.0 * lambda * wp * smax.sqrt(),
                    rng: Box::new(rng),
                }
            }
        };
        Ok(Self { spec: *spec, kind })
    }

    /// The sea state.
    pub fn spec(&self) -> &WaveSpec {
        &self.spec
    }

    /// JONSWAP components (ω_k rad/s, a_k m, φ_k rad); empty for the shaping filter.
    pub fn components(&self) -> (&[f64], &[f64], &[f64]) {
        match &self.kind {
            Kind::Jonswap {
                n,
                omega,
                amp,
                phase,
                ..
            } => (&omega[..*n], &amp[..*n], &phase[..*n]),
            Kind::Filter { .. } => (&[], &[], &[]),
        }
    }

    /// Elevation and wave-frequency pose at time `t` (s) for a vessel at heading `psi` (rad).
    /// JONSWAP is a pure function of t; the shaping filter integrates from its last sample to
    /// `t` (internal step ≤ 2 ms), so `t` must not decrease between calls.
    pub fn sample(&mut self, t: f64, psi: f64) -> Result<WaveSample, EstimationError> {
        if !t.is_finite() {
            return Err(EstimationError::NonFinite {
                what: "wave time",
                index: 0,
                value: t,
            });
        }
        if !psi.is_finite() {
            return Err(EstimationError::NonFinite {
                what: "heading",
                index: 0,
                value: psi,
            });
        }
        let (zeta, zq) = match &mut self.kind {
            Kind::Jonswap {
                n,
                omega,
                amp,
                phase,
                cache,
            } => {
                let n = *n;
                let c = cache.as_mut();
                let dt = t - c.t;
                let same_step = c.valid
                    && c.steps_since_sync < PHASOR_RESYNC_STEPS
                    && (dt - c.dt).abs() <= 1e-9 * c.dt.abs()
                    && c.dt > 0.0;
                if same_step {
                    // Rotate: e^{i(θ + ωΔt)} = e^{iθ} e^{iωΔt}.
                    for k in 0..n {
                        let (co, si) = (c.cos[k], c.sin[k]);
                        c.cos[k] = co * c.rot_cos[k] - si * c.rot_sin[k];
                        c.sin[k] = si * c.rot_cos[k] + co * c.rot_sin[k];
                    }
                    c.steps_since_sync += 1;
                } else {
                    for k in 0..n {
                        let (si, co) = (omega[k] * t + phase[k]).sin_cos();
                        c.cos[k] = co;
                        c.sin[k] = si;
                    }
                    if c.valid && dt > 0.0 && (dt - c.dt).abs() > 1e-9 * c.dt.abs() {
                        for k in 0..n {
                            let (si, co) = (omega[k] * dt).sin_cos();
                            c.rot_cos[k] = co;
                            c.rot_sin[k] = si;
                        }
                        c.dt = dt;
                    }
                    c.steps_since_sync = 0;
                    c.valid = true;
                }
                c.t = t;
                let (mut z, mut q) = (0.0, 0.0);
                for k in 0..n {
                    z += amp[k] * c.cos[k];
                    q += amp[k] * c.sin[k];
                }
                (z, q)
            }
            Kind::Filter {
                x1,
                x2,
                t: last,
                omega0,
                lambda,
                kw,
                rng,
            } => {
                if t < *last {
                    return Err(EstimationError::TimeWentBackwards { last: *last, t });
                }
                let span = t - *last;
                let steps = (span / FILTER_MAX_STEP_S).ceil() as usize;
                if steps > 0 {
                    let h = span / steps as f64;
                    let noise_scale = (PI / h).sqrt();
                    for _ in 0..steps {
                        let w: f64 = StandardNormal.sample(rng.as_mut());
                        // Semi-implicit Euler: velocity first, then position.
                        *x2 += h
                            * (-*omega0 * *omega0 * *x1 - 2.0 * *lambda * *omega0 * *x2
                                + *kw * noise_scale * w);
                        *x1 += h * *x2;
                    }
                }
                *last = t;
                (*x2, *omega0 * *x1)
            }
        };
        let beta = self.spec.heading_rad;
        let kh = self.spec.rao.horizontal_m_per_m;
        let kp = self.spec.rao.yaw_rad_per_m;
        Ok(WaveSample {
            elevation_m: zeta,
            pose: Vec3::new(
                kh * beta.cos() * zq,
                kh * beta.sin() * zq,
                kp * (2.0 * (beta - psi)).sin() * zeta,
            ),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jonswap_integrates_to_hs_squared_over_16() {
        let s = WaveSpec::default();
        let wp = s.peak_frequency();
        // Trapezoid over (0.2 ω_p, 6 ω_p): m0 = H_s²/16 within the normalisation's accuracy.
        let (a, b, n) = (0.2 * wp, 6.0 * wp, 20000);
        let h = (b - a) / n as f64;
        let m0: f64 = (0..=n)
            .map(|k| {
                let w = if k == 0 || k == n { 0.5 } else { 1.0 };
                w * s.jonswap(a + k as f64 * h) * h
            })
            .sum();
        let want = s.hs_m * s.hs_m / 16.0;
        assert!((m0 / want - 1.0).abs() < 0.05, "m0 {m0} vs {want}");
        // Peak at ω_p.
        assert!(s.jonswap(wp) > s.jonswap(0.95 * wp) && s.jonswap(wp) > s.jonswap(1.05 * wp));
    }

    #[test]
    fn components_carry_the_spectrum_and_sample_variance_matches() {
        let spec = WaveSpec {
            heading_rad: 0.5,
            ..WaveSpec::default()
        };
        let mut w = WaveMotion::new(&spec, 7).unwrap();
        let (om, amp, _) = w.components();
        assert_eq!(om.len(), 25);
        let wp = spec.peak_frequency();
        assert!(om.iter().all(|&o| o >= 0.5 * wp && o <= 2.5 * wp));
        let var_c: f64 = amp.iter().map(|a| a * a / 2.0).sum();
        let m0 = spec.hs_m * spec.hs_m / 16.0;
        assert!(var_c > 0.8 * m0 && var_c < 1.1 * m0, "{var_c} vs {m0}");
        // Time-average variance of ζ over a long record ≈ Σ a²/2.
        let (mut sz, mut n) = (0.0, 0);
        let mut t = 0.0;
        while t < 2000.0 {
            let s = w.sample(t, 0.0).unwrap();
            sz += s.elevation_m * s.elevation_m;
            // Horizontal motion along the wave direction.
            assert!((s.pose.y - s.pose.x * 0.5f64.tan()).abs() < 1e-12);
            n += 1;
            t += 0.05;
        }
        let var_t = sz / n as f64;
        assert!((var_t / var_c - 1.0).abs() < 0.1, "{var_t} vs {var_c}");
    }

    #[test]
    fn phasor_stepping_matches_direct_evaluation() {
        let spec = WaveSpec::default();
        let mut stepped = WaveMotion::new(&spec, 9).unwrap();
        let (om, amp, ph) = {
            let (a, b, c) = stepped.components();
            (a.to_vec(), b.to_vec(), c.to_vec())
        };
        for k in 0..20_000 {
            let t = k as f64 * 0.01;
            let s = stepped.sample(t, 0.0).unwrap();
            let direct: f64 = (0..om.len())
                .map(|j| amp[j] * (om[j] * t + ph[j]).cos())
                .sum();
            assert!(
                (s.elevation_m - direct).abs() < 1e-12,
                "t = {t}: {} vs {direct}",
                s.elevation_m
            );
        }
        // Going back in time falls back to direct evaluation.
        let s = stepped.sample(1.0, 0.0).unwrap();
        let direct: f64 = (0..om.len()).map(|j| amp[j] * (om[j] + ph[j]).cos()).sum();
        assert!((s.elevation_m - direct).abs() < 1e-15);
    }

    #[test]
    fn seeded_and_reproducible() {
        let spec = WaveSpec::default();
        let mut a = WaveMotion::new(&spec, 1).unwrap();
        let mut b = WaveMotion::new(&spec, 1).unwrap();
        let mut c = WaveMotion::new(&spec, 2).unwrap();
        let (sa, sb, sc) = (
            a.sample(3.3, 0.1).unwrap(),
            b.sample(3.3, 0.1).unwrap(),
            c.sample(3.3, 0.1).unwrap(),
        );
        assert_eq!(sa, sb);
        assert_ne!(sa, sc);
    }

    #[test]
    fn yaw_rao_zero_in_head_seas() {
        let mut w = WaveMotion::new(&WaveSpec::default(), 3).unwrap();
        let s = w.sample(1.7, 0.0).unwrap();
        assert!(s.pose.z.abs() < 1e-15 && s.pose.y.abs() < 1e-15);
        let s = w.sample(1.7, -PI / 4.0).unwrap();
        assert!((s.pose.z - 0.5 * s.elevation_m).abs() < 1e-15);
    }

    #[test]
    fn shaping_filter_variance_and_time_order() {
        let spec = WaveSpec {
            model: WaveModel::ShapingFilter { lambda: 0.1 },
            ..WaveSpec::default()
        };
        let mut w = WaveMotion::new(&spec, 11).unwrap();
        let (mut s2, mut n) = (0.0, 0);
        for k in 1..=400_000 {
            let s = w.sample(k as f64 * 0.01, 0.0).unwrap();
            if k > 1000 {
                s2 += s.elevation_m * s.elevation_m;
                n += 1;
            }
        }
        // Output variance of h(s) under white noise of intensity π: π K_w²/(4λω₀) = πλω₀S(ω_p).
        let wp = spec.peak_frequency();
        let want = PI * 0.1 * wp * spec.jonswap(wp);
        let got = s2 / n as f64;
        assert!((got / want - 1.0).abs() < 0.15, "{got} vs {want}");
        assert!(matches!(
            w.sample(1.0, 0.0),
            Err(EstimationError::TimeWentBackwards { .. })
        ));
    }

    #[test]
    fn bad_spec_and_ron() {
        let p = std::path::Path::new("w.ron");
        // T_p is a PositiveSeconds: the parser refuses it, naming the field
        let e = crate::ronfile::from_str::<WaveSpec>("(hs_m: 0.03, tp_s: -1.0)", p).unwrap_err();
        assert!(e.to_string().contains("tp_s = -1.0"), "{e}");
        let s: WaveSpec = crate::ronfile::from_str(
            "(hs_m: 0.03, tp_s: 1.0, heading_rad: 0.0, model: ShapingFilter(lambda: 0.1))",
            p,
        )
        .unwrap();
        assert_eq!(s.components, 25);
        assert!(
            crate::ronfile::from_str::<WaveSpec>(
                "(hs_m: 0.03, tp_s: 1.0, heading_rad: 0.0, hz: 1)",
                p
            )
            .is_err()
        );
        let mut w = WaveMotion::new(&WaveSpec::default(), 0).unwrap();
        assert!(w.sample(f64::NAN, 0.0).is_err());
    }
}
