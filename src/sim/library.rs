//! The shipped manoeuvre specs and protocol automata, embedded so that scenarios run from any
//! directory; and loading of user-supplied ones.

use super::scenario::{AutomataSource, ManoeuvreSource};
use crate::manoeuvre::{ManoeuvreError, ManoeuvreLibrary, ManoeuvreSpec};
use crate::protocol::semantics::Compiled;
use crate::protocol::validate::{ValidationReport, validate_str};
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
    /// An automaton file failed validation (first error shown; run `flotilla validate`).
    #[error("{file}: {first} ({count} error(s); run `flotilla validate {file}` for all)")]
    Automaton {
        /// File.
        file: String,
        /// First error.
        first: String,
        /// Number of errors.
        count: usize,
    },
    /// A file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// File.
        path: PathBuf,
        /// Cause.
        #[source]
        source: std::io::Error,
    },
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

/// Load and validate the automata a scenario names, against the manoeuvre names it knows.
pub fn automata(
    src: &AutomataSource,
    base: &Path,
    manoeuvre_names: &[&str],
) -> Result<Vec<Compiled>, LibraryError> {
    let mut files: Vec<(String, String)> = Vec::new();
    match src {
        AutomataSource::BuiltinDocking => {
            for (p, t) in BUILTIN_DOCKING {
                files.push((p.to_string(), t.to_string()));
            }
        }
        AutomataSource::Files(list) => {
            for f in list {
                files.push(read(&base.join(f))?);
            }
        }
        AutomataSource::Dir(d) => {
            let dir = base.join(d);
            let rd = std::fs::read_dir(&dir).map_err(|source| LibraryError::Io {
                path: dir.clone(),
                source,
            })?;
            let mut paths: Vec<PathBuf> = rd
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|f| f.extension().is_some_and(|x| x == "ron") && !is_property_file(f))
                .collect();
            paths.sort();
            if paths.is_empty() {
                return Err(LibraryError::Io {
                    path: dir,
                    source: std::io::Error::new(
                        std::io::ErrorKind::NotFound,
                        "no automaton (*.ron other than properties) in this folder",
                    ),
                });
            }
            for p in paths {
                files.push(read(&p)?);
            }
        }
    }
    let mut out = Vec::with_capacity(files.len());
    for (path, text) in files {
        match validate_str(&text, Path::new(&path), manoeuvre_names) {
            (Some((_, c)), r) if r.is_ok() => out.push(c),
            (_, r) => return Err(first_error(&path, &r)),
        }
    }
    Ok(out)
}

/// A property file, by name (`properties.ron` or `*.props.ron`), not an automaton.
pub fn is_property_file(p: &Path) -> bool {
    let n = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
    n == "properties.ron" || n.ends_with(".props.ron")
}

fn read(path: &Path) -> Result<(String, String), LibraryError> {
    let text = std::fs::read_to_string(path).map_err(|source| LibraryError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    Ok((path.display().to_string(), text))
}

fn first_error(path: &str, r: &ValidationReport) -> LibraryError {
    LibraryError::Automaton {
        file: path.to_string(),
        first: r
            .errors
            .first()
            .map(|e| e.to_string())
            .unwrap_or_else(|| "invalid".into()),
        count: r.errors.len(),
    }
}
