//! The shipped manoeuvre specs and protocol automata, embedded so that scenarios run from any
//! directory; and loading of user-supplied ones.

use super::scenario::{AutomataSource, ManoeuvreSource};
use crate::manoeuvre::{ManoeuvreError, ManoeuvreLibrary, ManoeuvreSpec};
use crate::protocol::loader::{self, LoadError, ManoeuvreNames};
use crate::protocol::semantics::Compiled;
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

/// `automata/docking/*.ron`, embedded (path, text).
pub const BUILTIN_DOCKING: [(&str, &str); 2] = [
    (
        "automata/docking/stationary.ron",
        include_str!("../../automata/docking/stationary.ron"),
    ),
    (
        "automata/docking/moving.ron",
        include_str!("../../automata/docking/moving.ron"),
    ),
];

/// Failure to load specs or automata.
#[derive(Debug, thiserror::Error)]
pub enum LibraryError {
    /// A manoeuvre spec is invalid.
    #[error(transparent)]
    Manoeuvre(#[from] ManoeuvreError),
    /// An automaton could not be loaded (every finding kept, with file, line and column).
    #[error(transparent)]
    Automaton(#[from] LoadError),
}

/// Load the manoeuvre library a scenario names.
pub fn manoeuvres(src: &ManoeuvreSource, base: &Path) -> Result<ManoeuvreLibrary, LibraryError> {
    match src {
        ManoeuvreSource::Dir(d) => Ok(ManoeuvreLibrary::load_dir(&base.join(d))?),
        ManoeuvreSource::Builtin => {
            let mut specs = Vec::with_capacity(BUILTIN_MANOEUVRES.len());
            for (path, text) in BUILTIN_MANOEUVRES {
                let spec: ManoeuvreSpec = crate::ronfile::from_str(text, Path::new(path))
                    .map_err(ManoeuvreError::from)?;
                specs.push((spec, PathBuf::from(path)));
            }
            Ok(ManoeuvreLibrary::from_specs(specs)?)
        }
    }
}

/// Load and validate the automata a scenario names, against the manoeuvre names it knows (the
/// one loader, [`crate::protocol::loader`], that `check`, `validate` and `dot` use too).
pub fn automata(
    src: &AutomataSource,
    base: &Path,
    names: &ManoeuvreNames,
) -> Result<Vec<Compiled>, LibraryError> {
    Ok(match src {
        AutomataSource::BuiltinDocking => BUILTIN_DOCKING
            .iter()
            .map(|(p, t)| loader::load_text(t, Path::new(p), names).map(|(c, _)| c))
            .collect::<Result<_, _>>()?,
        AutomataSource::Files(list) => {
            let files: Vec<PathBuf> = list.iter().map(|f| base.join(f)).collect();
            loader::load_files(&files, names)?
        }
        AutomataSource::Dir(d) => loader::load_dir(&base.join(d), names)?,
    })
}

pub use crate::protocol::loader::is_property_file;
