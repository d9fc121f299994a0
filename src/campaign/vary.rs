//! The grid: `--vary FIELD=v1,v2,..` ([`parse_vary`]) and the fields it can set.

use super::CampaignError;
use crate::sim::Scenario;
use serde::{Deserialize, Serialize};

/// One varied field and its values.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Vary {
    /// Field path (see [`VARY_FIELDS`]).
    pub field: String,
    /// Values, in the order given.
    pub values: Vec<f64>,
}

/// The fields `--vary` can set (dotted paths into the scenario).
pub const VARY_FIELDS: &[&str] = &[
    "duration_s",
    "blend_s",
    "protocol.network.loss",
    "protocol.network.latency_s",
    "protocol.network.jitter_s",
    "protocol.network.duplication",
    "protocol.state_period_s",
    "environment.current.speed_m_per_s",
    "environment.current.direction_rad",
    "environment.wind.speed_m_per_s",
    "environment.wind.from_rad",
    "sensors.pos_sigma_m",
    "sensors.yaw_sigma_rad",
    "controller.model_error.mass_scale",
    "controller.model_error.damping_scale",
    "waves.hs_m",
    "waves.tp_s",
];

/// Parse `FIELD=v1,v2,..`.
pub fn parse_vary(spec: &str) -> Result<Vary, CampaignError> {
    let bad = |why: String| CampaignError::Vary {
        spec: spec.to_string(),
        why,
    };
    let (field, vals) = spec
        .split_once('=')
        .ok_or_else(|| bad("expected FIELD=v1,v2,..".into()))?;
    if !VARY_FIELDS.contains(&field) {
        return Err(bad(format!(
            "unsupported field '{field}'; supported: {}",
            VARY_FIELDS.join(", ")
        )));
    }
    let mut values = Vec::new();
    for v in vals.split(',') {
        let x: f64 = v
            .trim()
            .parse()
            .map_err(|_| bad(format!("'{v}' is not a number")))?;
        if !x.is_finite() {
            return Err(bad(format!("'{v}' is not finite")));
        }
        values.push(x);
    }
    if values.is_empty() || values.len() > 10_000 {
        return Err(bad("give 1..=10000 values".into()));
    }
    Ok(Vary {
        field: field.to_string(),
        values,
    })
}

pub(super) fn set_field(s: &mut Scenario, field: &str, v: f64) -> Result<(), String> {
    let no = |what: &str| Err(format!("{field}: the scenario has no {what} section"));
    // a duration is refused here, as the parser refuses it in a file
    let positive = || {
        crate::units::PositiveSeconds::new(v).map_err(|e| {
            e.to_string()
                .replacen(crate::units::MESSAGE_PREFIX, &format!("{field} = "), 1)
        })
    };
    match field {
        "duration_s" => s.duration_s = positive()?,
        "blend_s" => s.blend_s = Some(v),
        "protocol.network.loss"
        | "protocol.network.latency_s"
        | "protocol.network.jitter_s"
        | "protocol.network.duplication"
        | "protocol.state_period_s" => {
            let Some(p) = &mut s.protocol else {
                return no("protocol");
            };
            let l = &mut p.network.default;
            match field {
                "protocol.network.loss" => l.loss = v,
                "protocol.network.latency_s" => l.latency_s = v,
                "protocol.network.jitter_s" => l.jitter_s = v,
                "protocol.network.duplication" => l.duplication = v,
                _ => p.state_period_s = positive()?,
            }
        }
        "environment.current.speed_m_per_s" => s.environment.current.speed_m_per_s = v,
        "environment.current.direction_rad" => s.environment.current.direction_rad = v,
        "environment.wind.speed_m_per_s" => s.environment.wind.speed_m_per_s = v,
        "environment.wind.from_rad" => s.environment.wind.from_rad = v,
        "sensors.pos_sigma_m" => s.sensors.pos_sigma_m = v,
        "sensors.yaw_sigma_rad" => s.sensors.yaw_sigma_rad = v,
        "controller.model_error.mass_scale" => s.controller.model_error.mass_scale = v,
        "controller.model_error.damping_scale" => s.controller.model_error.damping_scale = v,
        "waves.hs_m" | "waves.tp_s" => {
            let Some(w) = &mut s.waves else {
                return no("waves");
            };
            if field == "waves.hs_m" {
                w.hs_m = v
            } else {
                w.tp_s = positive()?
            }
        }
        _ => return Err(format!("unsupported field '{field}'")),
    }
    Ok(())
}
