//! The shipped manoeuvre specs (`automata/manoeuvres/*.ron`), embedded so that scenarios run
//! and automata check from any directory. Below `sim` (which loads a scenario's library,
//! [`crate::sim::library::manoeuvres`]) and `verify` (whose table check starts from these
//! specs), so that neither needs the other.

use super::{ManoeuvreError, ManoeuvreLibrary, ManoeuvreSpec};
use std::path::{Path, PathBuf};

/// `automata/manoeuvres/*.ron`, embedded (path, text).
pub const BUILTIN_MANOEUVRES: [(&str, &str); 6] = [
    (
        "automata/manoeuvres/assemble.ron",
        include_str!("../../automata/manoeuvres/assemble.ron"),
    ),
    (
        "automata/manoeuvres/coordinated_dp.ron",
        include_str!("../../automata/manoeuvres/coordinated_dp.ron"),
    ),
    (
        "automata/manoeuvres/dp.ron",
        include_str!("../../automata/manoeuvres/dp.ron"),
    ),
    (
        "automata/manoeuvres/off.ron",
        include_str!("../../automata/manoeuvres/off.ron"),
    ),
    (
        "automata/manoeuvres/rotate_into_wind.ron",
        include_str!("../../automata/manoeuvres/rotate_into_wind.ron"),
    ),
    (
        "automata/manoeuvres/separate.ron",
        include_str!("../../automata/manoeuvres/separate.ron"),
    ),
];

/// The shipped specs as a validated library (the scenario's `manoeuvres: Builtin`).
pub fn builtin() -> Result<ManoeuvreLibrary, ManoeuvreError> {
    let mut specs = Vec::with_capacity(BUILTIN_MANOEUVRES.len());
    for (path, text) in BUILTIN_MANOEUVRES {
        let spec: ManoeuvreSpec =
            crate::ronfile::from_str(text, Path::new(path)).map_err(ManoeuvreError::from)?;
        specs.push((spec, PathBuf::from(path)));
    }
    ManoeuvreLibrary::from_specs(specs)
}
