//! Source scanning: the byte ranges of the top-level fields and list items of an automaton
//! text, and the spans of findings.

use super::*;

/// (field name, name range, value range, item ranges if the value is a list)
type FieldLayout = (String, Range<usize>, Range<usize>, Vec<Range<usize>>);

/// Byte ranges of the top-level fields and of their list items.
#[derive(Debug, Default)]
pub(super) struct Layout {
    pub(super) fields: Vec<FieldLayout>,
}

fn trim_end(b: &[u8], s: usize, mut e: usize) -> usize {
    while e > s && b[e - 1].is_ascii_whitespace() {
        e -= 1;
    }
    e
}

pub(super) fn scan(text: &str) -> Layout {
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

pub(super) fn line_col(text: &str, offset: usize) -> (usize, usize) {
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
    pub(super) path: &'a Path,
    pub(super) layout: Layout,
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
