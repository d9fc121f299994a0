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

use super::format::AutomatonSpec;
use super::semantics::Binding;
use super::semantics::{
    CmpOp, Compiled, CompiledGuard, CompiledTrigger, Dom, Event, Instance, Locus, MAX_PEERS,
    MAX_SYSTEM_MODULES, Operand, SourceFilter,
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

// ---------------------------------------------------------------------------------------------
// Source scanning.

/// (field name, name range, value range, item ranges if the value is a list)
type FieldLayout = (String, Range<usize>, Range<usize>, Vec<Range<usize>>);

/// Byte ranges of the top-level fields and of their list items.
#[derive(Debug, Default)]
struct Layout {
    fields: Vec<FieldLayout>,
}

fn trim_end(b: &[u8], s: usize, mut e: usize) -> usize {
    while e > s && b[e - 1].is_ascii_whitespace() {
        e -= 1;
    }
    e
}

fn scan(text: &str) -> Layout {
    let mut sc = Scanner {
        text,
        b: text.as_bytes(),
        i: 0,
        depth: 0,
        lay: Layout::default(),
        cur_field: None,
        item_start: None,
        in_list: false,
    };
    while sc.i < sc.b.len() {
        let c = sc.b[sc.i];
        if sc.skip_comment_or_string(c) {
            continue;
        }
        match c {
            b'(' | b'[' | b'{' => sc.open(c),
            b')' | b']' | b'}' => sc.close(),
            b',' => sc.comma(),
            _ if sc.depth == 1
                && (c.is_ascii_alphabetic() || c == b'_')
                && sc.cur_field.is_none() =>
            {
                sc.field_name();
                continue;
            }
            _ => sc.other(c),
        }
        sc.i += 1;
    }
    let mut lay = sc.lay;
    for f in &mut lay.fields {
        if f.2.start == usize::MAX {
            f.2 = f.1.clone();
        }
    }
    lay
}

/// The state of [`scan`]: the position, the bracket depth (1: the top-level fields) and the
/// field and list item being read.
struct Scanner<'a> {
    text: &'a str,
    b: &'a [u8],
    i: usize,
    depth: i32,
    lay: Layout,
    cur_field: Option<usize>,
    item_start: Option<usize>,
    in_list: bool,
}

impl Scanner<'_> {
    /// Skip a comment or a string starting at `c` (a string may start a list item); `true`
    /// when one was skipped.
    fn skip_comment_or_string(&mut self, c: u8) -> bool {
        let b = self.b;
        if c == b'/' && b.get(self.i + 1) == Some(&b'/') {
            while self.i < b.len() && b[self.i] != b'\n' {
                self.i += 1;
            }
            return true;
        }
        if c == b'/' && b.get(self.i + 1) == Some(&b'*') {
            self.i += 2;
            while self.i + 1 < b.len() && !(b[self.i] == b'*' && b[self.i + 1] == b'/') {
                self.i += 1;
            }
            self.i += 2;
            return true;
        }
        if c == b'"' {
            if self.depth == 2 && self.in_list && self.item_start.is_none() {
                self.item_start = Some(self.i);
            }
            self.i += 1;
            while self.i < b.len() && b[self.i] != b'"' {
                if b[self.i] == b'\\' {
                    self.i += 1;
                }
                self.i += 1;
            }
            self.i += 1;
            return true;
        }
        false
    }

    /// An opening bracket `c`.
    fn open(&mut self, c: u8) {
        let (i, depth) = (self.i, self.depth);
        if depth == 1
            && c == b'['
            && let Some(fi) = self.cur_field
            && self.lay.fields[fi].2.start == usize::MAX
        {
            self.in_list = true;
        }
        if depth == 1
            && let Some(fi) = self.cur_field
            && self.lay.fields[fi].2.start == usize::MAX
        {
            self.lay.fields[fi].2.start = i;
        }
        if depth == 2 && self.in_list && self.item_start.is_none() {
            self.item_start = Some(i);
        }
        self.depth += 1;
    }

    /// A closing bracket.
    fn close(&mut self) {
        let i = self.i;
        self.depth -= 1;
        if self.depth == 1 && self.in_list {
            if let (Some(s), Some(fi)) = (self.item_start.take(), self.cur_field) {
                self.lay.fields[fi].3.push(s..trim_end(self.b, s, i));
            }
            self.in_list = false;
        }
        if self.depth == 1
            && let Some(fi) = self.cur_field
        {
            self.lay.fields[fi].2.end = i + 1;
        }
    }

    /// A comma: ends a list item, or a top-level field.
    fn comma(&mut self) {
        if self.depth == 2 && self.in_list {
            if let (Some(s), Some(fi)) = (self.item_start.take(), self.cur_field) {
                self.lay.fields[fi].3.push(s..trim_end(self.b, s, self.i));
            }
        } else if self.depth == 1 {
            self.cur_field = None;
        }
    }

    /// A top-level field name: read it, and start the field.
    fn field_name(&mut self) {
        let b = self.b;
        let s = self.i;
        while self.i < b.len() && (b[self.i].is_ascii_alphanumeric() || b[self.i] == b'_') {
            self.i += 1;
        }
        let name = &self.text[s..self.i];
        self.lay
            .fields
            .push((name.to_string(), s..self.i, usize::MAX..usize::MAX, vec![]));
        self.cur_field = Some(self.lay.fields.len() - 1);
    }

    /// Any other byte `c`: may start a list item, or extend a top-level field's value.
    fn other(&mut self, c: u8) {
        let i = self.i;
        if self.depth == 2 && self.in_list && self.item_start.is_none() && !c.is_ascii_whitespace()
        {
            self.item_start = Some(i);
        }
        if self.depth == 1
            && let Some(fi) = self.cur_field
            && self.lay.fields[fi].2.start == usize::MAX
            && !c.is_ascii_whitespace()
            && c != b':'
        {
            self.lay.fields[fi].2.start = i;
        }
        if self.depth == 1
            && let Some(fi) = self.cur_field
            && !c.is_ascii_whitespace()
            && c != b':'
        {
            self.lay.fields[fi].2.end = i + 1;
        }
    }
}

pub(crate) fn find_token(text: &str, within: Range<usize>, token: &str) -> Option<Range<usize>> {
    // an empty token (e.g. `initial: ""`) matches everywhere and would never advance below
    if token.is_empty() {
        return None;
    }
    let hay = text.get(within.clone())?;
    let quoted = format!("\"{token}\"");
    if let Some(p) = hay.find(&quoted) {
        return Some(within.start + p + 1..within.start + p + 1 + token.len());
    }
    let bytes = hay.as_bytes();
    let mut from = 0;
    while let Some(p) = hay[from..].find(token) {
        let s = from + p;
        let e = s + token.len();
        let ident = |c: u8| c.is_ascii_alphanumeric() || c == b'_';
        let before_ok = s == 0 || !ident(bytes[s - 1]);
        let after_ok = e >= bytes.len() || !ident(bytes[e]);
        if before_ok && after_ok {
            return Some(within.start + s..within.start + e);
        }
        from = e;
    }
    None
}

fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let col = before.rfind('\n').map(|p| offset - p).unwrap_or(offset + 1);
    (line, col)
}

pub(crate) fn offset_of(text: &str, line: usize, col: usize) -> usize {
    let mut off = 0;
    for (i, l) in text.split_inclusive('\n').enumerate() {
        if i + 1 == line {
            return (off + col.saturating_sub(1)).min(text.len());
        }
        off += l.len();
    }
    text.len()
}

/// A source text with its scanned layout: turns a locus and a token into a span, and a span
/// into a [`Finding`] (also used by the property-file and table checks of `verify::validate`).
pub(crate) struct Src2<'a> {
    pub(crate) text: &'a str,
    path: &'a Path,
    layout: Layout,
}

impl<'a> Src2<'a> {
    /// Scan `text` (read from `path`).
    pub(crate) fn new(text: &'a str, path: &'a Path) -> Self {
        Self {
            text,
            path,
            layout: scan(text),
        }
    }

    pub(crate) fn range(&self, locus: &Locus, token: Option<&str>) -> Range<usize> {
        let (field, item) = match locus {
            Locus::Field(f) => (*f, None),
            Locus::Item(f, i) => (*f, Some(*i)),
        };
        let fld = self.layout.fields.iter().find(|x| x.0 == field);
        let within = match (fld, item) {
            (Some(f), Some(i)) => f.3.get(i).cloned().unwrap_or(f.2.clone()),
            (Some(f), None) => f.2.clone(),
            (None, _) => 0..self.text.len().min(1),
        };
        if let Some(t) = token
            && let Some(r) = find_token(self.text, within.clone(), t)
        {
            return r;
        }
        // The item's first line.
        let end = self.text[within.clone()]
            .find('\n')
            .map(|p| within.start + p)
            .unwrap_or(within.end);
        within.start..end.max(within.start)
    }

    pub(crate) fn finding(
        &self,
        severity: Severity,
        message: String,
        span: Range<usize>,
        label: &str,
        help: Option<String>,
    ) -> Finding {
        let (line, col) = line_col(self.text, span.start);
        Finding {
            severity,
            message,
            path: self.path.to_path_buf(),
            line,
            col,
            label: label.to_string(),
            help,
            src: NamedSource::new(self.path.display().to_string(), self.text.to_string()),
            span: (span.start, span.end - span.start).into(),
        }
    }
}

// ---------------------------------------------------------------------------------------------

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
    match std::fs::read_to_string(path) {
        Ok(text) => validate_str(&text, path, manoeuvres),
        Err(e) => {
            let mut r = ValidationReport::default();
            r.errors.push(Finding {
                severity: Severity::Error,
                message: format!("cannot read file: {e}"),
                path: path.to_path_buf(),
                line: 0,
                col: 0,
                label: String::new(),
                help: None,
                src: NamedSource::new(path.display().to_string(), String::new()),
                span: (0, 0).into(),
            });
            (None, r)
        }
    }
}

fn triggers_overlap(c: &Compiled, a: &CompiledTrigger, b: &CompiledTrigger) -> bool {
    match (a, b) {
        (
            CompiledTrigger::Receive { msg: m1, from: f1 },
            CompiledTrigger::Receive { msg: m2, from: f2 },
        ) => m1 == m2 && sources_overlap(c, f1, f2),
        (CompiledTrigger::Timeout(x), CompiledTrigger::Timeout(y)) => x == y,
        (
            CompiledTrigger::Supervisor {
                kind: k1,
                manoeuvre: m1,
            },
            CompiledTrigger::Supervisor {
                kind: k2,
                manoeuvre: m2,
            },
        ) => k1 == k2 && (m1.is_none() || m2.is_none() || m1 == m2),
        (CompiledTrigger::Operator(x), CompiledTrigger::Operator(y)) => x == y,
        (CompiledTrigger::Condition(x), CompiledTrigger::Condition(y)) => x == y,
        (CompiledTrigger::Lost { from: f1 }, CompiledTrigger::Lost { from: f2 }) => {
            sources_overlap(c, f1, f2)
        }
        _ => false,
    }
}

fn sources_overlap(c: &Compiled, f1: &SourceFilter, f2: &SourceFilter) -> bool {
    match (f1, f2) {
        (SourceFilter::Any, _) | (_, SourceFilter::Any) => true,
        (SourceFilter::Role(x), SourceFilter::Role(y)) => x == y,
        (SourceFilter::Peer(x), SourceFilter::Peer(y)) => x == y,
        (SourceFilter::Peer(p), SourceFilter::Role(r))
        | (SourceFilter::Role(r), SourceFilter::Peer(p)) => c.peers[*p as usize].1 == *r,
    }
}

#[derive(Clone, Copy, PartialEq)]
enum Atom {
    Var(u8),
    Sender,
    Payload,
}

fn atoms(g: &CompiledGuard, out: &mut Vec<Atom>) {
    let mut add = |v: &Operand| {
        let a = match v {
            Operand::Var(i) | Operand::Next(i) => Atom::Var(*i),
            Operand::Sender => Atom::Sender,
            Operand::Payload => Atom::Payload,
            _ => return,
        };
        if !out.contains(&a) {
            out.push(a);
        }
    };
    match g {
        CompiledGuard::True => {}
        CompiledGuard::Cmp(_, l, r) => {
            add(l);
            add(r);
        }
        CompiledGuard::And(v) | CompiledGuard::Or(v) => v.iter().for_each(|g| atoms(g, out)),
        CompiledGuard::Not(g) => atoms(g, out),
    }
}

/// Some(true) = jointly satisfiable, Some(false) = exclusive, None = too large to decide.
fn jointly_satisfiable(
    c: &Compiled,
    ta: &super::semantics::Transition,
    tb: &super::semantics::Transition,
) -> Option<bool> {
    let mut at = vec![];
    atoms(&ta.guard, &mut at);
    atoms(&tb.guard, &mut at);
    let n_peer_atoms = at
        .iter()
        .filter(|a| match a {
            Atom::Sender => true,
            Atom::Var(i) => matches!(c.vars[*i as usize].dom, Dom::Peer(_)),
            Atom::Payload => false,
        })
        .count();
    // Abstract module identities: peers are 0..npeers, the rest fresh; NOBODY = -1.
    let peer_hi = (c.peers.len() + n_peer_atoms) as i8;
    let msg = match ta.trigger {
        CompiledTrigger::Receive { msg, .. } => Some(msg),
        _ => None,
    };
    let lost = matches!(ta.trigger, CompiledTrigger::Lost { .. });
    let fixed_sender = [ta.trigger, tb.trigger].iter().find_map(|t| match t {
        CompiledTrigger::Receive {
            from: SourceFilter::Peer(p),
            ..
        }
        | CompiledTrigger::Lost {
            from: SourceFilter::Peer(p),
        } => Some(*p as i8),
        _ => None,
    });
    let doms: Vec<(i8, i8)> = at
        .iter()
        .map(|a| match a {
            Atom::Var(i) => match &c.vars[*i as usize].dom {
                Dom::Bool => (0, 1),
                Dom::Range(lo, hi) => (*lo, *hi),
                Dom::Enum(s) => (0, s.len() as i8 - 1),
                Dom::Peer(_) => (-1, peer_hi),
            },
            Atom::Sender => match fixed_sender {
                Some(p) => (p, p),
                None => (0, peer_hi),
            },
            Atom::Payload => match msg.and_then(|m| c.messages[m as usize].1.clone()) {
                Some(Dom::Range(lo, hi)) => (lo, hi),
                Some(Dom::Bool) => (0, 1),
                Some(Dom::Enum(s)) => (0, s.len() as i8 - 1),
                Some(Dom::Peer(_)) => (-1, peer_hi),
                None => (0, 0),
            },
        })
        .collect();
    let total: u64 = doms
        .iter()
        .map(|(l, h)| (*h as i64 - *l as i64 + 1) as u64)
        .product();
    if total > 1 << 16 {
        return None;
    }
    let mut peers = [0u8; MAX_PEERS];
    for (i, p) in peers.iter_mut().enumerate() {
        *p = i as u8;
    }
    let b = Binding {
        module: (MAX_SYSTEM_MODULES - 1) as u8,
        peers,
        role_of: [0; MAX_SYSTEM_MODULES],
        n_modules: MAX_SYSTEM_MODULES as u8,
    };
    let mut cur: Vec<i8> = doms.iter().map(|d| d.0).collect();
    loop {
        let mut inst = Instance::default();
        let (mut from, mut payload) = (0i8, 0i8);
        for (a, v) in at.iter().zip(&cur) {
            match a {
                Atom::Var(i) => inst.vars[*i as usize] = *v,
                Atom::Sender => from = *v,
                Atom::Payload => payload = *v,
            }
        }
        let ev = match msg {
            Some(m) => Event::Receive {
                msg: m,
                from: from as u8,
                payload,
            },
            None if lost => Event::Lost { from: from as u8 },
            None => Event::Operator(0),
        };
        if c.guard_holds(&b, &inst, &ev, &ta.guard) && c.guard_holds(&b, &inst, &ev, &tb.guard) {
            return Some(true);
        }
        // Next assignment.
        let mut k = 0;
        loop {
            if k == cur.len() {
                return Some(false);
            }
            if cur[k] < doms[k].1 {
                cur[k] += 1;
                break;
            }
            cur[k] = doms[k].0;
            k += 1;
        }
    }
}

fn analyse(c: &Compiled, src: &Src2, report: &mut ValidationReport) {
    // Overlapping transitions.
    for (s, list) in c.by_state.iter().enumerate() {
        for (x, &i) in list.iter().enumerate() {
            for &j in &list[x + 1..] {
                let (ta, tb) = (&c.transitions[i as usize], &c.transitions[j as usize]);
                if !triggers_overlap(c, &ta.trigger, &tb.trigger) {
                    continue;
                }
                let verdict = jointly_satisfiable(c, ta, tb);
                if verdict == Some(false) {
                    continue;
                }
                let r = src.range(&Locus::Item("transitions", j as usize), None);
                let (line_i, _) = line_col(
                    src.text,
                    src.range(&Locus::Item("transitions", i as usize), None)
                        .start,
                );
                let (sev, msg) = match verdict {
                    Some(_) => (
                        Severity::Error,
                        format!(
                            "in state `{}`, transitions #{} (line {line_i}) and #{} can both fire on the same event (guards not mutually exclusive)",
                            c.states[s], i, j
                        ),
                    ),
                    None => (
                        Severity::Warning,
                        format!(
                            "in state `{}`, could not decide whether transitions #{i} and #{j} are exclusive (guard domain too large)",
                            c.states[s]
                        ),
                    ),
                };
                report.push(
                    src.finding(
                        sev,
                        msg,
                        r,
                        "overlaps an earlier transition",
                        Some(
                            "make the guards exclusive, e.g. add the negation of the other guard"
                                .into(),
                        ),
                    ),
                );
            }
        }
    }
    // Reachability (ignoring guards).
    let mut seen = vec![false; c.states.len()];
    let mut stack = vec![c.initial];
    while let Some(s) = stack.pop() {
        if std::mem::replace(&mut seen[s as usize], true) {
            continue;
        }
        for &ti in &c.by_state[s as usize] {
            if let Some(t) = c.transitions[ti as usize].to
                && !seen[t as usize]
            {
                stack.push(t);
            }
        }
    }
    for (i, s) in c.states.iter().enumerate() {
        if !seen[i] {
            let r = src.range(&Locus::Item("states", i), Some(s));
            report.push(src.finding(
                Severity::Warning,
                format!(
                    "state `{s}` is unreachable from the initial state `{}`",
                    c.states[c.initial as usize]
                ),
                r,
                "unreachable",
                None,
            ));
        }
    }
    // Timeouts of timers nobody starts.
    for (ti, t) in c.transitions.iter().enumerate() {
        if let CompiledTrigger::Timeout(k) = t.trigger {
            let started = c.transitions.iter().any(|t| {
                t.actions
                    .iter()
                    .any(|a| matches!(a, super::semantics::Act::Start(x) if *x == k))
            });
            if !started {
                let name = &c.timers[k as usize].0;
                let r = src.range(&Locus::Item("transitions", ti), Some(name));
                report.push(src.finding(
                    Severity::Warning,
                    format!("timer `{name}` is never started: this transition can never fire"),
                    r,
                    "never started",
                    None,
                ));
            }
        }
    }
    let _ = CmpOp::Eq;
}

// ---------------------------------------------------------------------------------------------

pub(crate) fn read_error(path: &Path, e: &std::io::Error) -> Finding {
    Finding {
        severity: Severity::Error,
        message: format!("cannot read: {e}"),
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
