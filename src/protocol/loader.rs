//! The one automata loader. `flotilla run` (through a scenario's `protocol.automata`),
//! `check`, `validate` and `dot` find automaton files, tell them from property files, and
//! compile them against the manoeuvre names they may command, all here, so an automaton that
//! runs in the simulator also checks, validates and draws (and one that is refused is refused
//! by all four with the same findings, with file, line and column).
//!
//! The manoeuvre names an automaton may command ([`ManoeuvreNames`]) are the default spec of
//! each kind plus every spec of the manoeuvre library in use: the scenario's
//! (`manoeuvres: Dir(..)`), or the folder given to `check`/`validate`/`dot --manoeuvres DIR`.

use super::ir::Compiled;
use super::validate::{Finding, default_manoeuvres, validate_str};
use crate::manoeuvre::{ManoeuvreError, ManoeuvreLibrary};
use std::path::{Path, PathBuf};

/// Why automata could not be loaded.
#[derive(Debug, thiserror::Error, miette::Diagnostic)]
pub enum LoadError {
    /// A file or folder could not be read.
    #[error("{path}: {source}")]
    Io {
        /// Path.
        path: PathBuf,
        /// Cause.
        #[source]
        source: std::io::Error,
    },
    /// A folder holds no automaton (no `*.ron` other than property files).
    #[error("{}: no automaton (*.ron other than properties) in this folder", path.display())]
    Empty {
        /// The folder.
        path: PathBuf,
    },
    /// No automaton file was given.
    #[error("no automaton files given (pass a folder or .ron files)")]
    NoAutomata,
    /// An automaton file did not validate: every error, each with file, line and column.
    #[error("{}: {} error(s){}", path.display(), findings.len(), first(findings))]
    Invalid {
        /// The file.
        path: PathBuf,
        /// The validator's errors (miette diagnostics with spans).
        #[related]
        findings: Vec<Finding>,
    },
    /// The manoeuvre folder given for the names could not be loaded.
    #[error("manoeuvre specs: {0}")]
    Manoeuvres(#[from] ManoeuvreError),
}

fn first(findings: &[Finding]) -> String {
    findings
        .first()
        .map(|f| format!("; first: {f}"))
        .unwrap_or_default()
}

/// A property file, by name (`properties.ron` or `*.props.ron`), not an automaton.
pub fn is_property_file(p: &Path) -> bool {
    let n = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
    n == "properties.ron" || n.ends_with(".props.ron")
}

/// The files under some paths, sorted into automata and property files.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ProtocolFiles {
    /// Automaton files, in the order given (a folder's in name order).
    pub automata: Vec<PathBuf>,
    /// Property files (`properties.ron`, `*.props.ron`), in the same order.
    pub properties: Vec<PathBuf>,
}

/// Expand folders (their `*.ron` files, in name order) and sort files into automata and
/// property files. A folder that cannot be read is an error; a named file is taken as given
/// (reading it reports a missing one).
pub fn collect(paths: &[PathBuf]) -> Result<ProtocolFiles, LoadError> {
    let mut out = ProtocolFiles::default();
    for p in paths {
        let files = if p.is_dir() {
            let rd = std::fs::read_dir(p).map_err(|source| LoadError::Io {
                path: p.clone(),
                source,
            })?;
            let mut v: Vec<PathBuf> = rd
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|f| f.extension().is_some_and(|x| x == "ron"))
                .collect();
            v.sort();
            v
        } else {
            vec![p.clone()]
        };
        for f in files {
            if is_property_file(&f) {
                out.properties.push(f);
            } else {
                out.automata.push(f);
            }
        }
    }
    Ok(out)
}

/// The manoeuvre spec names automata may command.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ManoeuvreNames(Vec<String>);

impl Default for ManoeuvreNames {
    fn default() -> Self {
        Self::builtin()
    }
}

impl ManoeuvreNames {
    /// The default spec of each kind (`off`, `dp`, `coordinated_dp`, ...).
    pub fn builtin() -> Self {
        Self(default_manoeuvres().iter().map(|s| s.to_string()).collect())
    }

    /// The default names plus every spec of `library`.
    pub fn with_library(library: &ManoeuvreLibrary) -> Self {
        let mut n = Self::builtin();
        for c in library.specs() {
            if !n.0.contains(&c.spec.name) {
                n.0.push(c.spec.name.clone());
            }
        }
        n
    }

    /// The default names plus the specs of a manoeuvre folder (`None`: the defaults only).
    pub fn from_dir(dir: Option<&Path>) -> Result<Self, LoadError> {
        match dir {
            None => Ok(Self::builtin()),
            Some(d) => Ok(Self::with_library(&ManoeuvreLibrary::load_dir(d)?)),
        }
    }

    /// The names, as the validator takes them.
    pub fn as_strs(&self) -> Vec<&str> {
        self.0.iter().map(String::as_str).collect()
    }
}

/// Compile one automaton from its text (`path` names it in findings): the compiled automaton
/// and its warnings.
pub fn load_text(
    text: &str,
    path: &Path,
    names: &ManoeuvreNames,
) -> Result<(Compiled, Vec<Finding>), LoadError> {
    match validate_str(text, path, &names.as_strs()) {
        (Some((_, c)), r) if r.is_ok() => Ok((c, r.warnings)),
        (_, r) => Err(LoadError::Invalid {
            path: path.to_path_buf(),
            findings: r.errors,
        }),
    }
}

/// Read and compile one automaton file.
pub fn load_file(
    path: &Path,
    names: &ManoeuvreNames,
) -> Result<(Compiled, Vec<Finding>), LoadError> {
    let text = crate::ronfile::read_text(path).map_err(|source| LoadError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    load_text(&text, path, names)
}

/// Read and compile automaton files, in order (warnings dropped; `flotilla validate` shows
/// them). At least one file.
pub fn load_files(files: &[PathBuf], names: &ManoeuvreNames) -> Result<Vec<Compiled>, LoadError> {
    if files.is_empty() {
        return Err(LoadError::NoAutomata);
    }
    files
        .iter()
        .map(|f| load_file(f, names).map(|(c, _)| c))
        .collect()
}

/// The automata of a folder (property files skipped), in name order; an empty folder is an
/// error.
pub fn load_dir(dir: &Path, names: &ManoeuvreNames) -> Result<Vec<Compiled>, LoadError> {
    let files = collect(&[dir.to_path_buf()])?;
    if files.automata.is_empty() {
        return Err(LoadError::Empty {
            path: dir.to_path_buf(),
        });
    }
    load_files(&files.automata, names)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn folders_sort_into_automata_and_properties() {
        let f = collect(&[PathBuf::from("automata/docking")]).unwrap();
        assert!(f.automata.iter().any(|p| p.ends_with("stationary.ron")));
        assert!(f.automata.iter().any(|p| p.ends_with("moving.ron")));
        assert!(f.properties.iter().all(|p| is_property_file(p)));
        assert!(!f.properties.is_empty());
    }

    #[test]
    fn library_names_extend_the_defaults() {
        let n = ManoeuvreNames::from_dir(Some(Path::new("automata/manoeuvres"))).unwrap();
        assert_eq!(
            n,
            ManoeuvreNames::builtin(),
            "the shipped specs are the defaults"
        );
        let err = ManoeuvreNames::from_dir(Some(Path::new("no/such/folder"))).unwrap_err();
        assert!(matches!(err, LoadError::Manoeuvres(_)), "{err}");
    }

    #[test]
    fn an_unknown_manoeuvre_is_refused_with_a_span() {
        let text = std::fs::read_to_string("automata/docking/moving.ron")
            .unwrap()
            .replace("\"assemble\"", "\"assemble_slow\"");
        let p = Path::new("moving_slow.ron");
        let err = load_text(&text, p, &ManoeuvreNames::builtin()).unwrap_err();
        let LoadError::Invalid { findings, .. } = &err else {
            panic!("{err}")
        };
        assert!(findings[0].line > 0, "{}", findings[0]);
        assert!(
            findings[0].message.contains("assemble_slow"),
            "{}",
            findings[0]
        );
        // with the custom spec known, the same text compiles
        let mut names = ManoeuvreNames::builtin();
        names.0.push("assemble_slow".into());
        assert!(load_text(&text, p, &names).is_ok());
    }
}
