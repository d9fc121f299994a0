//! The scenario's vessel: a builtin name or a vessel file (`Params(..)` or `FroudeScaled(..)`),
//! resolved and validated once, where it is read.

use super::{ScenarioError, VesselRef, limits};
use crate::plant::{VesselParams, VesselSpec};
use crate::ronfile;
use std::path::Path;

/// The vessel `v` names, validated (a file's parameters where the file is read).
pub(super) fn resolve_vessel(
    v: &VesselRef,
    base: &Path,
    origin: &Path,
) -> Result<VesselParams, ScenarioError> {
    let invalid = |what: String| ScenarioError::Invalid {
        file: origin.display().to_string(),
        what,
        field: None,
    };
    match v {
        VesselRef::Builtin(name) => {
            let p = VesselParams::builtin(name).map_err(|e| invalid(e.to_string()))?;
            p.validate().map_err(|e| invalid(e.to_string()))?;
            Ok(p)
        }
        // the vessel file's own errors keep its name and position; the scenario's field that
        // names the file is added (a missing file named neither before); validated there
        VesselRef::File(rel) => {
            load_vessel_file(&base.join(rel)).map_err(|e| ScenarioError::Invalid {
                file: origin.display().to_string(),
                what: format!("vessel = File({rel:?}): {e}"),
                field: Some("vessel".into()),
            })
        }
    }
}

/// Load a vessel file (`Params(..)` or `FroudeScaled(..)`), resolving a scaled base (at most
/// [`limits::MAX_VESSEL_DEPTH`] files deep, so a file naming itself as its base is refused).
pub fn load_vessel_file(path: &Path) -> Result<VesselParams, ScenarioError> {
    load_vessel_file_at(path, 0)
}

fn load_vessel_file_at(path: &Path, depth: usize) -> Result<VesselParams, ScenarioError> {
    let invalid = |what: String| ScenarioError::Invalid {
        file: path.display().to_string(),
        what,
        field: None,
    };
    if depth >= limits::MAX_VESSEL_DEPTH {
        return Err(invalid(format!(
            "vessel files nest more than {} deep (a FroudeScaled base naming itself, or a cycle)",
            limits::MAX_VESSEL_DEPTH
        )));
    }
    let spec: VesselSpec = ronfile::load(path)?;
    if let Some(b) = crate::sim::floats::first_bad_float(&spec, limits::MAX_VESSEL_FLOAT) {
        return Err(invalid(format!(
            "{} = {:?} must be finite with magnitude at most {:e}",
            b.path,
            b.value,
            limits::MAX_VESSEL_FLOAT
        )));
    }
    match spec {
        VesselSpec::Params(p) => {
            p.validate().map_err(|e| invalid(e.to_string()))?;
            Ok(p)
        }
        VesselSpec::FroudeScaled {
            base,
            length_m,
            name,
        } => {
            if !(length_m.is_finite() && length_m > 0.0) {
                return Err(invalid(format!("length_m = {length_m} must be > 0")));
            }
            let b = match VesselParams::builtin(&base) {
                Ok(b) => b,
                Err(_) => load_vessel_file_at(
                    &path.parent().unwrap_or(Path::new(".")).join(&base),
                    depth + 1,
                )?,
            };
            let mut p = b.froude_scaled(length_m);
            p.name = name;
            // scaling can overflow (length_m = 1e9 on a 1 m base)
            if let Some(b) = crate::sim::floats::first_bad_float(&p, limits::MAX_VESSEL_FLOAT) {
                return Err(invalid(format!(
                    "FroudeScaled to length_m = {length_m:?} gives {} = {:?}, beyond {:e}",
                    b.path,
                    b.value,
                    limits::MAX_VESSEL_FLOAT
                )));
            }
            p.validate().map_err(|e| invalid(e.to_string()))?;
            Ok(p)
        }
    }
}
