//! The shipped manoeuvre specs and protocol automata, embedded so that scenarios run from any
//! directory; and loading of user-supplied ones.

use super::scenario::{AutomataSource, ManoeuvreSource};
use crate::manoeuvre::{ManoeuvreError, ManoeuvreLibrary};
use crate::protocol::loader::{self, LoadError, ManoeuvreNames};
use crate::protocol::semantics::Compiled;
use std::path::{Path, PathBuf};

pub use crate::manoeuvre::library::BUILTIN_MANOEUVRES;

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
        ManoeuvreSource::Builtin => Ok(crate::manoeuvre::library::builtin()?),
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
