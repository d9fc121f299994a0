//! Durations validated once, where they are read.
//!
//! Every duration in Flotilla is in **seconds** (SI), held as an `f64`. A field that must be a
//! positive duration (a time step, a run length, a timer, a broadcast period) is a
//! [`PositiveSeconds`]: finite and > 0. One that may be zero (a hold time, a fault length, a
//! lease) is a [`NonNegativeSeconds`]: finite and ≥ 0. Both are built only through their
//! checking constructors, so code holding one never re-checks it.
//!
//! In files they are plain numbers (`dt_s: 0.01`): deserialising goes through
//! `TryFrom<f64>`, so a bad value is refused *by the parser*, and [`crate::ronfile`] reports it
//! with the file, line, column, field and value (`x.ron:4:9: dt_s = -0.01 s must be finite and
//! > 0`). They serialise as the plain `f64`, so every written file is byte-identical to one
//! written from an `f64` field.

use serde::{Deserialize, Serialize};
use std::fmt;

/// How a duration's message starts; [`crate::ronfile`] replaces it with the field's name when it
/// reports a parse error (`dt_s = -0.01 s ...`).
pub(crate) const MESSAGE_PREFIX: &str = "duration = ";

/// A value refused as a duration.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum DurationError {
    /// NaN, ±∞, zero or negative where a positive duration is needed.
    #[error("duration = {0:?} s must be finite and > 0")]
    NotPositive(f64),
    /// NaN, ±∞ or negative where a non-negative duration is needed.
    #[error("duration = {0:?} s must be finite and ≥ 0")]
    Negative(f64),
}

impl DurationError {
    /// The refused value (s).
    pub fn value(&self) -> f64 {
        match *self {
            DurationError::NotPositive(v) | DurationError::Negative(v) => v,
        }
    }
}

/// A duration in seconds, finite and > 0 (a time step, a run length, a timer, a period).
///
/// `Debug` prints the plain number (as the `f64` field it replaces did).
#[derive(Clone, Copy, PartialEq, PartialOrd, Serialize, Deserialize)]
#[serde(try_from = "f64", into = "f64")]
pub struct PositiveSeconds(f64);

impl PositiveSeconds {
    /// `seconds` if it is finite and > 0.
    pub fn new(seconds: f64) -> Result<Self, DurationError> {
        if seconds.is_finite() && seconds > 0.0 {
            Ok(Self(seconds))
        } else {
            Err(DurationError::NotPositive(seconds))
        }
    }
}

/// The ratio of two durations (dimensionless): `duration_s / dt_s` is the step count.
impl std::ops::Div for PositiveSeconds {
    type Output = f64;
    #[inline]
    fn div(self, rhs: Self) -> f64 {
        self.0 / rhs.0
    }
}

/// A duration in seconds, finite and ≥ 0 (a hold time, a fault's length, a lease).
///
/// `Debug` prints the plain number (as the `f64` field it replaces did).
#[derive(Clone, Copy, Default, PartialEq, PartialOrd, Serialize, Deserialize)]
#[serde(try_from = "f64", into = "f64")]
pub struct NonNegativeSeconds(f64);

impl NonNegativeSeconds {
    /// Zero seconds.
    pub const ZERO: Self = Self(0.0);

    /// `seconds` if it is finite and ≥ 0.
    pub fn new(seconds: f64) -> Result<Self, DurationError> {
        if seconds.is_finite() && seconds >= 0.0 {
            Ok(Self(seconds))
        } else {
            Err(DurationError::Negative(seconds))
        }
    }
}

impl From<PositiveSeconds> for NonNegativeSeconds {
    fn from(d: PositiveSeconds) -> Self {
        Self(d.0)
    }
}

/// What both duration types share: `get`, `TryFrom<f64>` (the checking constructor),
/// `From<_> for f64`, `Debug` as the plain number, `Display` with the unit.
macro_rules! duration_impls {
    ($t:ident) => {
        impl $t {
            /// The duration (s).
            #[inline]
            pub fn get(self) -> f64 {
                self.0
            }
        }

        impl TryFrom<f64> for $t {
            type Error = DurationError;
            fn try_from(seconds: f64) -> Result<Self, DurationError> {
                Self::new(seconds)
            }
        }

        impl From<$t> for f64 {
            #[inline]
            fn from(d: $t) -> f64 {
                d.0
            }
        }

        impl fmt::Debug for $t {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                fmt::Debug::fmt(&self.0, f)
            }
        }

        impl fmt::Display for $t {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                write!(f, "{:?} s", self.0)
            }
        }
    };
}

duration_impls!(PositiveSeconds);
duration_impls!(NonNegativeSeconds);

/// A control or integration period (s): finite and > 0, checked once where it is resolved (a
/// scenario's `dt_s`, whose range [1e-4, 0.1] s `LoadedScenario::validate` checks; a
/// `StackConfig`'s `dt_s`), then handed down typed: the controller
/// ([`crate::control::Controller::compute`]), the allocator, the thrusters, the observer and
/// the manoeuvre layer take a `TimeStep` and never re-check it.
///
/// `Debug` prints the plain number, `Display` the number with its unit (`0.01 s`).
#[derive(Clone, Copy, PartialEq, PartialOrd)]
pub struct TimeStep(PositiveSeconds);

impl TimeStep {
    /// `seconds` if it is finite and > 0 ([`DurationError::NotPositive`] names it otherwise).
    pub fn new(seconds: f64) -> Result<Self, DurationError> {
        PositiveSeconds::new(seconds).map(Self)
    }

    /// The step (s).
    #[inline]
    pub fn get(self) -> f64 {
        self.0.get()
    }

    /// The step as a positive duration.
    #[inline]
    pub fn seconds(self) -> PositiveSeconds {
        self.0
    }
}

impl From<PositiveSeconds> for TimeStep {
    #[inline]
    fn from(d: PositiveSeconds) -> Self {
        Self(d)
    }
}

impl TryFrom<f64> for TimeStep {
    type Error = DurationError;
    fn try_from(seconds: f64) -> Result<Self, DurationError> {
        Self::new(seconds)
    }
}

impl From<TimeStep> for f64 {
    #[inline]
    fn from(d: TimeStep) -> f64 {
        d.get()
    }
}

impl fmt::Debug for TimeStep {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt::Debug::fmt(&self.0, f)
    }
}

impl fmt::Display for TimeStep {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt::Display::fmt(&self.0, f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constructors_refuse_what_they_must() {
        for v in [0.0, -1.0, f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            assert!(PositiveSeconds::new(v).is_err(), "{v}");
        }
        for v in [-1e-300, -1.0, f64::NAN, f64::INFINITY] {
            assert!(NonNegativeSeconds::new(v).is_err(), "{v}");
        }
        assert_eq!(PositiveSeconds::new(0.01).unwrap().get(), 0.01);
        assert_eq!(
            NonNegativeSeconds::new(0.0).unwrap(),
            NonNegativeSeconds::ZERO
        );
        for v in [0.0, -0.01, f64::NAN, f64::INFINITY] {
            let e = TimeStep::new(v).unwrap_err();
            assert!(matches!(e, DurationError::NotPositive(x) if x.to_bits() == v.to_bits()));
            assert!(e.to_string().contains(&format!("{v:?} s")), "{e}");
        }
        let dt = TimeStep::new(0.01).unwrap();
        assert_eq!((dt.get(), f64::from(dt)), (0.01, 0.01));
        assert_eq!(TimeStep::from(PositiveSeconds::new(0.01).unwrap()), dt);
        assert_eq!(
            (format!("{dt:?}"), dt.to_string()),
            ("0.01".into(), "0.01 s".into())
        );
        let e = PositiveSeconds::new(-1.0).unwrap_err();
        assert_eq!(e.value(), -1.0);
        assert_eq!(e.to_string(), "duration = -1.0 s must be finite and > 0");
        assert!(e.to_string().starts_with(MESSAGE_PREFIX));
    }

    #[test]
    fn serialises_as_the_plain_number() {
        let d = PositiveSeconds::new(0.1).unwrap();
        assert_eq!(
            crate::ronfile::to_string(&d).unwrap(),
            crate::ronfile::to_string(&0.1f64).unwrap()
        );
        let n = NonNegativeSeconds::new(2.5).unwrap();
        assert_eq!(
            crate::ronfile::to_string(&[n]).unwrap(),
            crate::ronfile::to_string(&[2.5f64]).unwrap()
        );
    }

    #[derive(Debug, serde::Deserialize)]
    #[allow(dead_code)]
    struct T {
        name: String,
        duration_s: PositiveSeconds,
    }

    #[test]
    fn a_bad_value_in_a_file_names_file_line_column_field_and_value() {
        let text = "(\n  name: \"t\",\n  duration_s: -1.0,\n)";
        let e = crate::ronfile::from_str::<T>(text, std::path::Path::new("a.ron")).unwrap_err();
        assert_eq!(
            e.to_string(),
            "a.ron:3:15: duration_s = -1.0 s must be finite and > 0"
        );
        let ok: T =
            crate::ronfile::from_str("(name: \"t\", duration_s: 2.0)", "b.ron".as_ref()).unwrap();
        assert_eq!(ok.duration_s.get(), 2.0);
    }

    #[test]
    fn a_scenario_with_a_bad_duration_is_refused_by_the_parser() {
        use crate::sim::LoadedScenario;
        let fig4 = include_str!("../examples/scenarios/fig4_single_dp.ron");
        let path = std::path::Path::new("examples/scenarios/fig4_single_dp.ron");
        let (line, _) = fig4
            .lines()
            .enumerate()
            .find(|(_, l)| l.trim_start().starts_with("duration_s:"))
            .unwrap();
        let bad = fig4.replacen("duration_s: 450.0", "duration_s: -1.0", 1);
        assert_ne!(bad, fig4);
        let e = LoadedScenario::from_str(&bad, path)
            .unwrap_err()
            .to_string();
        let at = format!("examples/scenarios/fig4_single_dp.ron:{}:", line + 1);
        assert!(e.starts_with(&at), "{e}");
        assert!(
            e.ends_with(": duration_s = -1.0 s must be finite and > 0"),
            "{e}"
        );
        // a non-negative one: an event's length
        let fig5 = include_str!("../examples/scenarios/fig5_coordinated_dp.ron");
        let bad = fig5.replacen(
            "Disturbance(duration_s: 30.0",
            "Disturbance(duration_s: -2.0",
            1,
        );
        assert_ne!(bad, fig5);
        let e = LoadedScenario::from_str(&bad, "f5.ron".as_ref())
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("f5.ron:"), "{e}");
        assert!(
            e.ends_with(": duration_s = -2.0 s must be finite and ≥ 0"),
            "{e}"
        );
    }

    #[test]
    fn an_automaton_timer_with_a_bad_duration_is_refused_by_the_parser() {
        let text = include_str!("../automata/docking/moving.ron");
        let (line, l) = text
            .lines()
            .enumerate()
            .find(|(_, l)| l.contains("(name: \"wait_t\""))
            .unwrap();
        let col = l.find("5.0").unwrap() + 1;
        let bad = text.replacen(
            "(name: \"wait_t\",  duration_s: 5.0)",
            "(name: \"wait_t\",  duration_s: 0.0)",
            1,
        );
        assert_ne!(bad, text);
        let (c, report) = crate::protocol::validate::validate_str(&bad, "m.ron".as_ref(), &[]);
        assert!(c.is_none());
        let e = report.errors[0].to_string();
        assert_eq!(
            e,
            format!(
                "m.ron:{}:{col}: invalid automaton file: duration_s = 0.0 s must be finite and > 0",
                line + 1
            )
        );
    }
}
