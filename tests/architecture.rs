//! The module dependency graph has no cycle (issue 26; `docs/architecture.md`, "Layers").
//!
//! The nodes are the crate's top-level modules: the folders and files under `src/` except
//! `lib.rs` and `bin/` (the CLI is a separate crate on top of the library). An edge `a -> b`
//! is a path into `b` in the non-test code of `a`: `crate::b::...`, `crate::{b, ..}` or a
//! `super::` chain from a top-level file that reaches the crate root. Comments (doc comments
//! too: an intra-doc link is not a dependency), string and char literals, and every item under
//! `#[cfg(test)]` (an inline `mod tests { .. }` or a `mod tests;` file) are left out. The test
//! fails on any cycle, naming its modules and one `file:line` for each of its edges.
//!
//! Run it with `cargo test --test architecture`.

use petgraph::algo::tarjan_scc;
use petgraph::graph::{DiGraph, NodeIndex};
use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::path::{Path, PathBuf};

/// One use of module `to` by module `from`, at `site` (`src/x/y.rs:12`).
#[derive(Clone, Debug, PartialEq, Eq)]
struct Edge {
    from: String,
    to: String,
    site: String,
}

// ---------------------------------------------------------------------------------------------
// Lexing: code tokens with their line, comments and literals dropped.

#[derive(Clone, Debug, PartialEq, Eq)]
enum Tok {
    Ident(String),
    /// `::`
    Path,
    Punct(char),
}

/// The tokens of Rust source `text`, each with its 1-based line. Comments (line, block, nested
/// block, doc) are dropped; string, raw string, byte string and char literals become one
/// `Punct('"')`; lifetimes are dropped.
fn lex(text: &str) -> Vec<(Tok, usize)> {
    let b = text.as_bytes();
    let mut out = vec![];
    let mut i = 0;
    let mut line = 1;
    let n = b.len();
    // Advance over b[i..j], counting newlines.
    let skip_to = |i: &mut usize, j: usize, line: &mut usize| {
        *line += b[*i..j.min(n)].iter().filter(|&&c| c == b'\n').count();
        *i = j.min(n);
    };
    while i < n {
        let c = b[i];
        if c == b'\n' {
            line += 1;
            i += 1;
        } else if c.is_ascii_whitespace() {
            i += 1;
        } else if b[i..].starts_with(b"//") {
            let j = text[i..].find('\n').map_or(n, |p| i + p);
            i = j;
        } else if b[i..].starts_with(b"/*") {
            let mut depth = 0;
            let mut j = i;
            while j < n {
                if b[j..].starts_with(b"/*") {
                    depth += 1;
                    j += 2;
                } else if b[j..].starts_with(b"*/") {
                    depth -= 1;
                    j += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    j += 1;
                }
            }
            skip_to(&mut i, j, &mut line);
        } else if let Some(j) = raw_string_end(b, i) {
            out.push((Tok::Punct('"'), line));
            skip_to(&mut i, j, &mut line);
        } else if c == b'"' || (c == b'b' && b.get(i + 1) == Some(&b'"')) {
            let mut j = if c == b'b' { i + 2 } else { i + 1 };
            while j < n && b[j] != b'"' {
                j += if b[j] == b'\\' { 2 } else { 1 };
            }
            out.push((Tok::Punct('"'), line));
            skip_to(&mut i, j + 1, &mut line);
        } else if c == b'\'' || (c == b'b' && b.get(i + 1) == Some(&b'\'')) {
            let s = if c == b'b' { i + 1 } else { i };
            // A char literal closes within a few bytes ('a', '\n', '\u{1F600}'); else a lifetime.
            let close = if b.get(s + 1) == Some(&b'\\') {
                (s + 3..n.min(s + 12)).find(|&k| b[k] == b'\'')
            } else {
                let ch = text[s + 1..].chars().next().map_or(1, char::len_utf8);
                (b.get(s + 1 + ch) == Some(&b'\'')).then_some(s + 1 + ch)
            };
            match close {
                Some(k) => {
                    out.push((Tok::Punct('"'), line));
                    i = k + 1;
                }
                None => {
                    // a lifetime or label: skip the quote and its name
                    i = s + 1;
                    while i < n && (b[i].is_ascii_alphanumeric() || b[i] == b'_') {
                        i += 1;
                    }
                }
            }
        } else if c.is_ascii_alphabetic() || c == b'_' {
            let mut j = i;
            while j < n && (b[j].is_ascii_alphanumeric() || b[j] == b'_') {
                j += 1;
            }
            out.push((Tok::Ident(text[i..j].to_string()), line));
            i = j;
        } else if b[i..].starts_with(b"::") {
            out.push((Tok::Path, line));
            i += 2;
        } else {
            let ch = text[i..].chars().next().unwrap_or(' ');
            out.push((Tok::Punct(ch), line));
            i += ch.len_utf8();
        }
    }
    out
}

/// If a raw (byte) string literal `r"..."`, `r#"..."#`, `br"..."` starts at `i`, its end.
fn raw_string_end(b: &[u8], i: usize) -> Option<usize> {
    if i > 0 && (b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'_') {
        return None;
    }
    let mut j = i;
    if b.get(j) == Some(&b'b') {
        j += 1;
    }
    if b.get(j) != Some(&b'r') {
        return None;
    }
    j += 1;
    let hashes = b[j..].iter().take_while(|&&c| c == b'#').count();
    j += hashes;
    if b.get(j) != Some(&b'"') {
        return None;
    }
    let mut close = vec![b'"'];
    close.extend(std::iter::repeat_n(b'#', hashes));
    let end = b[j + 1..]
        .windows(close.len())
        .position(|w| w == close.as_slice())?;
    Some(j + 1 + end + close.len())
}

// ---------------------------------------------------------------------------------------------
// References to top-level modules in one file.

/// What one file uses: `(module, line)` for every path into a top-level module other than its
/// own, and the `#[cfg(test)] mod name;` declarations (files to leave out).
#[derive(Debug, Default, PartialEq, Eq)]
struct FileUses {
    uses: Vec<(String, usize)>,
    test_mods: Vec<String>,
}

fn is(t: Option<&(Tok, usize)>, want: &Tok) -> bool {
    t.is_some_and(|(x, _)| x == want)
}

fn ident(t: Option<&(Tok, usize)>) -> Option<&str> {
    match t {
        Some((Tok::Ident(s), _)) => Some(s),
        _ => None,
    }
}

/// The index just past the item starting at `i` (outer attributes, then up to its `;` or its
/// `{ .. }` block at bracket depth 0).
fn skip_item(toks: &[(Tok, usize)], mut i: usize) -> usize {
    let mut depth = 0i32;
    while i < toks.len() {
        match &toks[i].0 {
            Tok::Punct('(' | '[') => depth += 1,
            Tok::Punct(')' | ']') => depth -= 1,
            Tok::Punct(';') if depth == 0 => return i + 1,
            Tok::Punct('{') if depth == 0 => {
                let mut d = 0;
                while i < toks.len() {
                    match toks[i].0 {
                        Tok::Punct('{') => d += 1,
                        Tok::Punct('}') => {
                            d -= 1;
                            if d == 0 {
                                return i + 1;
                            }
                        }
                        _ => {}
                    }
                    i += 1;
                }
                return i;
            }
            _ => {}
        }
        i += 1;
    }
    i
}

/// The uses of top-level `modules` in the source `text` of module `path` (its module path
/// from the crate root: `["verify", "packed", "symmetry"]`; `path[0]` is its top-level
/// module).
fn file_uses(text: &str, path: &[String], modules: &BTreeSet<String>) -> FileUses {
    let toks = lex(text);
    let own = &path[0];
    let mut out = FileUses::default();
    // Inline modules open in this file: (the brace depth inside them).
    let mut inline: Vec<i32> = vec![];
    let mut depth = 0i32;
    let mut i = 0;
    let push = |m: &str, line: usize, out: &mut FileUses| {
        if m != own && modules.contains(m) {
            out.uses.push((m.to_string(), line));
        }
    };
    while i < toks.len() {
        let t = &toks[i].0;
        // #[cfg(test)] <item>: left out (a `mod name;` names a file to leave out).
        if *t == Tok::Punct('#')
            && is(toks.get(i + 1), &Tok::Punct('['))
            && ident(toks.get(i + 2)) == Some("cfg")
            && is(toks.get(i + 3), &Tok::Punct('('))
            && ident(toks.get(i + 4)) == Some("test")
            && is(toks.get(i + 5), &Tok::Punct(')'))
            && is(toks.get(i + 6), &Tok::Punct(']'))
        {
            let start = i + 7;
            let end = skip_item(&toks, start);
            let item = &toks[start..end];
            if let Some(k) = item
                .iter()
                .position(|(t, _)| *t == Tok::Ident("mod".into()))
                && let Some(name) = ident(item.get(k + 1))
                && is(item.get(k + 2), &Tok::Punct(';'))
            {
                out.test_mods.push(name.to_string());
            }
            i = end;
            continue;
        }
        match t {
            Tok::Punct('{') => depth += 1,
            Tok::Punct('}') => {
                depth -= 1;
                if inline.last().is_some_and(|&d| d > depth) {
                    inline.pop();
                }
            }
            Tok::Ident(k)
                if k == "mod"
                    && ident(toks.get(i + 1)).is_some()
                    && is(toks.get(i + 2), &Tok::Punct('{')) =>
            {
                inline.push(depth + 1);
            }
            _ => {}
        }
        let after_path = i > 0 && is(toks.get(i - 1), &Tok::Path);
        if let Tok::Ident(k) = t
            && !after_path
            && is(toks.get(i + 1), &Tok::Path)
        {
            let line = toks[i].1;
            // The module path this reference starts from, and where its next segment is.
            let mut at = i + 2;
            let root = if k == "crate" {
                Some(0)
            } else if k == "super" {
                let mut up = 1;
                while ident(toks.get(at)) == Some("super") && is(toks.get(at + 1), &Tok::Path) {
                    up += 1;
                    at += 2;
                }
                // The enclosing module of the code here: the file's module plus inline modules.
                let here = path.len() + inline.len();
                Some(here.saturating_sub(up))
            } else {
                None
            };
            if root == Some(0) {
                if let Some(m) = ident(toks.get(at)) {
                    push(m, line, &mut out);
                } else if is(toks.get(at), &Tok::Punct('{')) {
                    // crate::{a::x, b, ..}: the first segment of each part
                    let mut d = 0;
                    let mut first = true;
                    let mut j = at;
                    while j < toks.len() {
                        match &toks[j].0 {
                            Tok::Punct('{') => {
                                d += 1;
                                first = d == 1;
                            }
                            Tok::Punct('}') => {
                                d -= 1;
                                if d == 0 {
                                    break;
                                }
                            }
                            Tok::Punct(',') if d == 1 => first = true,
                            Tok::Ident(m) if d == 1 && first => {
                                push(m, toks[j].1, &mut out);
                                first = false;
                            }
                            _ => first = false,
                        }
                        j += 1;
                    }
                }
            }
        }
        i += 1;
    }
    out
}

// ---------------------------------------------------------------------------------------------
// The crate's files and its graph.

/// The top-level modules under `src`: its folders and `*.rs` files, except `bin` and `lib.rs`.
fn top_level_modules(src: &Path) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    for e in std::fs::read_dir(src).expect("src/ is readable") {
        let p = e.expect("src/ entry").path();
        let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
        if p.is_dir() && name != "bin" {
            out.insert(name.to_string());
        } else if let Some(stem) = name.strip_suffix(".rs")
            && stem != "lib"
        {
            out.insert(stem.to_string());
        }
    }
    out
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)
        .expect("folder is readable")
        .map(|e| e.expect("entry").path())
        .collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// The module path of `file` (relative to `src`): `verify/packed/mod.rs` is
/// `["verify", "packed"]`, `units.rs` is `["units"]`.
fn module_path(rel: &Path) -> Vec<String> {
    let mut v: Vec<String> = rel
        .iter()
        .map(|s| s.to_string_lossy().into_owned())
        .collect();
    let last = v.pop().unwrap_or_default();
    let stem = last.strip_suffix(".rs").unwrap_or(&last).to_string();
    if stem != "mod" {
        v.push(stem);
    }
    v
}

/// Every edge between top-level modules of the crate under `src`, from its non-test code.
fn crate_edges(src: &Path) -> Vec<Edge> {
    let modules = top_level_modules(src);
    let mut files = vec![];
    for m in &modules {
        let dir = src.join(m);
        if dir.is_dir() {
            rust_files(&dir, &mut files);
        } else {
            files.push(src.join(format!("{m}.rs")));
        }
    }
    // Files declared `#[cfg(test)] mod name;` and everything under them.
    let mut test_only: Vec<PathBuf> = vec![];
    let mut edges = vec![];
    for f in &files {
        let rel = f.strip_prefix(src).expect("under src");
        if test_only.iter().any(|t| f.starts_with(t)) {
            continue;
        }
        let text = std::fs::read_to_string(f).expect("source is readable");
        let path = module_path(rel);
        let uses = file_uses(&text, &path, &modules);
        let dir = if rel.file_name().is_some_and(|n| n == "mod.rs") {
            f.parent().expect("parent").to_path_buf()
        } else {
            f.with_extension("")
        };
        for t in uses.test_mods {
            test_only.push(dir.join(format!("{t}.rs")));
            test_only.push(dir.join(&t));
        }
        for (to, line) in uses.uses {
            edges.push(Edge {
                from: path[0].clone(),
                to,
                site: format!("src/{}:{line}", rel.display()),
            });
        }
    }
    edges
}

/// The cycles of the graph of `edges`: one per strongly connected component of more than one
/// module, as its edges in order (each with the first site of that edge), the component's
/// smallest module first.
fn cycles(edges: &[Edge]) -> Vec<Vec<Edge>> {
    let mut g: DiGraph<String, ()> = DiGraph::new();
    let mut ix: BTreeMap<&str, NodeIndex> = BTreeMap::new();
    let mut site: BTreeMap<(&str, &str), &str> = BTreeMap::new();
    for e in edges {
        for m in [&e.from, &e.to] {
            if !ix.contains_key(m.as_str()) {
                ix.insert(m, g.add_node(m.clone()));
            }
        }
        if !site.contains_key(&(e.from.as_str(), e.to.as_str())) {
            site.insert((&e.from, &e.to), &e.site);
            g.add_edge(ix[e.from.as_str()], ix[e.to.as_str()], ());
        }
    }
    let mut out: Vec<Vec<Edge>> = vec![];
    for comp in tarjan_scc(&g) {
        let self_loop = comp.len() == 1 && g.contains_edge(comp[0], comp[0]);
        if comp.len() < 2 && !self_loop {
            continue;
        }
        let inside: BTreeSet<NodeIndex> = comp.iter().copied().collect();
        let start = *comp.iter().min_by_key(|n| &g[**n]).expect("non-empty");
        // Shortest way back to `start` within the component (breadth first).
        let mut prev: BTreeMap<NodeIndex, NodeIndex> = BTreeMap::new();
        let mut queue = VecDeque::from([start]);
        let mut back = None;
        while let Some(n) = queue.pop_front() {
            let mut next: Vec<NodeIndex> = g.neighbors(n).filter(|m| inside.contains(m)).collect();
            next.sort_by_key(|m| &g[*m]);
            for m in next {
                if m == start {
                    back = Some(n);
                    break;
                }
                if let std::collections::btree_map::Entry::Vacant(e) = prev.entry(m) {
                    e.insert(n);
                    queue.push_back(m);
                }
            }
            if back.is_some() {
                break;
            }
        }
        let mut nodes = vec![start];
        let mut n = back.expect("a strongly connected component has a cycle through each node");
        while n != start {
            nodes.push(n);
            n = prev[&n];
        }
        nodes[1..].reverse();
        nodes.push(start);
        out.push(
            nodes
                .windows(2)
                .map(|w| {
                    let (a, b) = (g[w[0]].as_str(), g[w[1]].as_str());
                    Edge {
                        from: a.into(),
                        to: b.into(),
                        site: site[&(a, b)].into(),
                    }
                })
                .collect(),
        );
    }
    out.sort_by(|a, b| a[0].from.cmp(&b[0].from));
    out
}

fn describe(cycle: &[Edge]) -> String {
    let mut names: Vec<&str> = cycle.iter().map(|e| e.from.as_str()).collect();
    names.push(&cycle[0].from);
    let mut s = format!("cycle: {}\n", names.join(" -> "));
    for e in cycle {
        s += &format!("  {} -> {}: {}\n", e.from, e.to, e.site);
    }
    s
}

#[test]
fn the_module_graph_has_no_cycle() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let edges = crate_edges(&src);
    // The scan sees the crate's real dependencies (a scan that found nothing would pass).
    for (a, b) in [
        ("sim", "world"),
        ("verify", "protocol"),
        ("onboard", "control"),
    ] {
        assert!(
            edges.iter().any(|e| e.from == a && e.to == b),
            "the scan missed {a} -> {b}"
        );
    }
    let found = cycles(&edges);
    assert!(
        found.is_empty(),
        "the module dependency graph has {} cycle(s) (docs/architecture.md, \"Layers\"):\n{}",
        found.len(),
        found.iter().map(|c| describe(c)).collect::<String>()
    );
}

// ---------------------------------------------------------------------------------------------
// The detector and the scanner on small inputs.

fn edge(from: &str, to: &str, site: &str) -> Edge {
    Edge {
        from: from.into(),
        to: to.into(),
        site: site.into(),
    }
}

#[test]
fn the_detector_finds_a_cycle_and_names_every_edge() {
    let edges = [
        edge("sim", "world", "src/sim/a.rs:1"),
        edge("world", "onboard", "src/world/mod.rs:14"),
        edge("onboard", "protocol", "src/onboard/io.rs:9"),
        edge("protocol", "verify", "src/protocol/loader.rs:272"),
        edge("protocol", "verify", "src/protocol/validate.rs:748"),
        edge("verify", "protocol", "src/verify/dot.rs:3"),
        edge("verify", "sim", "src/verify/commands.rs:128"),
        edge("math", "units", "src/math.rs:2"),
    ];
    let found = cycles(&edges);
    assert_eq!(found.len(), 1, "{found:?}");
    // The smallest module of the component first, then the shortest way back to it.
    assert_eq!(
        found[0],
        vec![
            edge("onboard", "protocol", "src/onboard/io.rs:9"),
            edge("protocol", "verify", "src/protocol/loader.rs:272"),
            edge("verify", "sim", "src/verify/commands.rs:128"),
            edge("sim", "world", "src/sim/a.rs:1"),
            edge("world", "onboard", "src/world/mod.rs:14"),
        ]
    );
    let text = describe(&found[0]);
    assert!(
        text.starts_with("cycle: onboard -> protocol -> verify -> sim -> world -> onboard\n"),
        "{text}"
    );
    assert!(
        text.contains("verify -> sim: src/verify/commands.rs:128"),
        "{text}"
    );

    // Two separate cycles are both reported; a DAG has none.
    let two = [
        edge("a", "b", "a:1"),
        edge("b", "a", "b:1"),
        edge("c", "d", "c:1"),
        edge("d", "c", "d:1"),
    ];
    assert_eq!(cycles(&two).len(), 2);
    let dag = [
        edge("a", "b", "a:1"),
        edge("b", "c", "b:1"),
        edge("a", "c", "a:2"),
    ];
    assert!(cycles(&dag).is_empty());
}

#[test]
fn the_scanner_skips_comments_literals_and_test_code() {
    let modules: BTreeSet<String> = ["protocol", "verify", "sim", "math", "types"]
        .into_iter()
        .map(String::from)
        .collect();
    let text = r####"
//! Doc: [`crate::sim::Simulation`] is not a dependency.
use crate::{math::Vec3, types::{A, B}};
use super::inner::X;
/* block crate::sim::x /* nested crate::sim */ still comment */
fn f<'a>(x: &'a str) -> char {
    let _ = "crate::sim::y // not a comment";
    let _ = r#"crate::sim::raw"#;
    let _ = crate::verify::props::parse;
    'x'
}
pub(crate) fn g() {}
mod inline {
    fn h() { let _ = super::super::sim::z; }
}
#[cfg(test)]
mod tests {
    use crate::sim::Scenario;
}
#[cfg(test)]
mod more_tests;
#[cfg(test)]
fn helper() { crate::sim::w(); }
fn after() { crate::protocol::p(); }
"####;
    let path = vec!["protocol".to_string(), "validate".to_string()];
    let u = file_uses(text, &path, &modules);
    // crate::protocol is the file's own module; super::super from `inline` in
    // protocol::validate is protocol, not the crate root.
    assert_eq!(
        u.uses,
        vec![
            ("math".into(), 3),
            ("types".into(), 3),
            ("verify".into(), 9)
        ]
    );
    assert_eq!(u.test_mods, vec!["more_tests".to_string()]);

    // From a top-level file, `super::` is the crate root.
    let u = file_uses("use super::sim::X;", &["units".to_string()], &modules);
    assert_eq!(u.uses, vec![("sim".into(), 1)]);
}
