//! Loading and validating automaton files, with miette diagnostics (file, line, column, snippet).
//!
//! Checks: RON syntax and unknown fields (position from the RON parser); unknown state,
//! message, timer, variable, peer, offset parameter or manoeuvre (manoeuvre names checked against
//! a caller-supplied list); missing or duplicate names; type errors in guards, payloads and
//! assignments (all **errors**); unreachable states and timeouts of timers never started
//! (**warnings**); two transitions from the same state that can fire on the same event (same
//! trigger, overlapping senders, guards jointly satisfiable): an **error**, because the runtime
//! would silently pick the first in file order and the checker would explore a different
//! protocol than the author meant. Guard overlap is decided exactly by enumerating the finite
//! values of the variables, sender and payload the two guards mention (peer identities over an
//! abstract domain large enough for equality tests); if that product exceeds 2^16 the pair is
//! reported as a warning ("could not decide").
//!
//! Spans: RON gives no spans for deserialised values, so this module scans the source text
//! itself (skipping strings and comments, tracking bracket depth) to find the byte range of each
//! top-level field and of each item of the top-level lists (`states`, `transitions`, ...). A
//! finding names its item and an offending token; the span is the token's first occurrence
//! (quoted, then bare) inside that item, or the item itself.
//!
//! Exit rule for `flotilla validate`: any error refuses the file (exit status 1); warnings alone
//! do not (exit status 0). See [`ValidationReport::exit_code`].

mod analyse;
mod overlap;
mod source;

use analyse::analyse;
pub(crate) use source::{Src2, find_token, offset_of};
use source::{line_col, scan};

use super::format::AutomatonSpec;
use super::semantics::Binding;
use super::semantics::{
    CmpOp, Compiled, CompiledGuard, CompiledTrigger, Dom, Event, Instance, Locus, MAX_PEERS,
    MAX_SYSTEM_MODULES, Operand, OperatorId, RoleId, SourceFilter, VarId,
};
use crate::types::ManoeuvreKind;
use miette::{Diagnostic, LabeledSpan, NamedSource, Severity, SourceCode, SourceSpan};
use std::fmt;
use std::ops::Range;
use std::path::{Path, PathBuf};

/// The default manoeuvre names (one spec per [`ManoeuvreKind`]).
pub fn default_manoeuvres() -> Vec<&'static str> {
    ManoeuvreKind::ALL.iter().map(|k| k.name()).collect()
}

/// One finding.
#[derive(Debug, Clone)]
pub struct Finding {
    /// Error or warning.
    pub severity: Severity,
    /// What is wrong.
    pub message: String,
    /// The file.
    pub path: PathBuf,
    /// 1-based line of the span start.
    pub line: usize,
    /// 1-based column of the span start.
    pub col: usize,
    /// The label text under the snippet.
    pub label: String,
    /// Optional hint.
    pub help: Option<String>,
    /// Source text (for the snippet).
    pub src: NamedSource<String>,
    /// Byte span.
    pub span: SourceSpan,
}

impl fmt::Display for Finding {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}:{}:{}: {}",
            self.path.display(),
            self.line,
            self.col,
            self.message
        )
    }
}

impl std::error::Error for Finding {}

impl Diagnostic for Finding {
    fn severity(&self) -> Option<Severity> {
        Some(self.severity)
    }
    fn help<'a>(&'a self) -> Option<Box<dyn fmt::Display + 'a>> {
        self.help
            .as_ref()
            .map(|h| Box::new(h) as Box<dyn fmt::Display>)
    }
    fn source_code(&self) -> Option<&dyn SourceCode> {
        Some(&self.src)
    }
    fn labels(&self) -> Option<Box<dyn Iterator<Item = LabeledSpan> + '_>> {
        Some(Box::new(std::iter::once(LabeledSpan::new_with_span(
            Some(self.label.clone()),
            self.span,
        ))))
    }
}

/// All findings of a validation run.
#[derive(Debug, Default)]
pub struct ValidationReport {
    /// Errors (the file is refused).
    pub errors: Vec<Finding>,
    /// Warnings (the file is accepted).
    pub warnings: Vec<Finding>,
}

impl ValidationReport {
    /// True when there is no error.
    pub fn is_ok(&self) -> bool {
        self.errors.is_empty()
    }
    /// Process exit status: 1 if any error, else 0.
    pub fn exit_code(&self) -> i32 {
        if self.errors.is_empty() { 0 } else { 1 }
    }
    /// File a finding as an error or a warning by its severity.
    pub(crate) fn push(&mut self, f: Finding) {
        match f.severity {
            Severity::Error => self.errors.push(f),
            _ => self.warnings.push(f),
        }
    }
}

/// Parse, compile and analyse one automaton text. Returns the compiled automaton (if there are
/// no errors) and every finding.
pub fn validate_str(
    text: &str,
    path: &Path,
    manoeuvres: &[&str],
) -> (Option<(AutomatonSpec, Compiled)>, ValidationReport) {
    let mut report = ValidationReport::default();
    let src = Src2 {
        text,
        path,
        layout: scan(text),
    };
    let spec: AutomatonSpec = match crate::ronfile::options().from_str(text) {
        Ok(s) => s,
        Err(e) => {
            let s = offset_of(text, e.span.start.line, e.span.start.col);
            let t = offset_of(text, e.span.end.line, e.span.end.col)
                .max(s + 1)
                .min(text.len());
            // a scenario (or a property file under another name) beside the automata:
            // say so instead of only "Unexpected field `description`" (issue 24)
            let help = looks_like_scenario(text).then(|| {
                "this looks like a scenario file (it has `fleet` and `duration_s`): run it \
                 with `flotilla run FILE`, and keep scenarios out of the folders `validate` \
                 and `check` read (only automata and properties.ron / *.props.ron go there)"
                    .to_string()
            });
            report.push(src.finding(
                Severity::Error,
                format!(
                    "invalid automaton file: {}",
                    crate::ronfile::message(text, &e)
                ),
                s..t.max(s),
                "here",
                help,
            ));
            return (None, report);
        }
    };
    let compiled = match Compiled::compile(&spec, manoeuvres) {
        Ok(c) => c,
        Err(e) => {
            for p in e.problems {
                let r = src.range(&p.locus, p.token.as_deref());
                let label = p
                    .token
                    .clone()
                    .map(|t| format!("`{t}`"))
                    .unwrap_or_else(|| "here".into());
                report.push(src.finding(Severity::Error, p.message, r, &label, None));
            }
            return (None, report);
        }
    };
    analyse(&compiled, &src, &mut report);
    if report.is_ok() {
        (Some((spec, compiled)), report)
    } else {
        (None, report)
    }
}

/// Read and validate one file.
pub fn validate_file(
    path: &Path,
    manoeuvres: &[&str],
) -> (Option<(AutomatonSpec, Compiled)>, ValidationReport) {
    match crate::ronfile::read_text(path) {
        Ok(text) => validate_str(&text, path, manoeuvres),
        Err(e) => {
            let mut r = ValidationReport::default();
            r.errors
                .push(unreadable(path, format!("cannot read file: {e}")));
            (None, r)
        }
    }
}

pub(crate) fn read_error(path: &Path, e: &std::io::Error) -> Finding {
    unreadable(path, format!("cannot read: {e}"))
}

/// An error finding for a file that could not be read (no source to point into).
fn unreadable(path: &Path, message: String) -> Finding {
    Finding {
        severity: Severity::Error,
        message,
        path: path.to_path_buf(),
        line: 0,
        col: 0,
        label: String::new(),
        help: None,
        src: NamedSource::new(path.display().to_string(), String::new()),
        span: (0, 0).into(),
    }
}

/// Does `text` look like a scenario (top-level `fleet:` and `duration_s:`)?
fn looks_like_scenario(text: &str) -> bool {
    let fields: Vec<String> = scan(text).fields.into_iter().map(|f| f.0).collect();
    fields.iter().any(|f| f == "fleet") && fields.iter().any(|f| f == "duration_s")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scanner_finds_items() {
        let t = "(\n  name: \"x\", // c\n  states: [\"A\", \"B\"],\n  transitions: [ (from: \"A\"), (from: \"B\") ],\n)";
        let l = scan(t);
        let st = l.fields.iter().find(|f| f.0 == "states").unwrap();
        assert_eq!(st.3.len(), 2);
        assert_eq!(&t[st.3[1].clone()], "\"B\"");
        let tr = l.fields.iter().find(|f| f.0 == "transitions").unwrap();
        assert_eq!(tr.3.len(), 2);
        assert_eq!(&t[tr.3[1].clone()], "(from: \"B\")");
    }
}
