//! The module graph of a crate, read from its sources, and its cycles: which module's code
//! refers to which other module's items. A cycle among a crate's modules (two modules, or
//! more, that each reach the other) is what `tests/tests/architecture.rs` forbids.
//!
//! What counts as a reference of module `A` to module `B`:
//! - a `use` of an item of `B` (`crate::`, `super::`, `self::` or a child module's path);
//! - a path into `B` in `A`'s code (`crate::b::f()`, `super::b::X`, `child::Y`).
//!
//! A path through a `pub use` re-export is followed to the module that defines the item.
//! `mod` declarations and `pub use` re-exports themselves are a module's interface, not its
//! code's dependencies, and make no edge; nor do `#[cfg(test)]` modules. Inline modules
//! (`mod os { ... }`) belong to their file's module. A node is a file: `src/a/b.rs` (or
//! `src/a/b/mod.rs`) is `a::b`, `src/lib.rs` is `crate`. The reading is lexical (comments
//! and string literals removed, no macro expansion): a reference made only inside a macro's
//! expansion is not seen.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// A crate's modules and the references between them.
#[derive(Debug, Default)]
pub struct ModuleGraph {
    /// Each module (`crate`, `a`, `a::b`) and the modules its code refers to.
    pub edges: BTreeMap<String, BTreeSet<String>>,
    /// Where each module's file is.
    pub files: BTreeMap<String, PathBuf>,
}

/// The library crate whose root is `src/lib.rs` under `src` (binaries' files, `src/main.rs`
/// and `src/bin/`, excluded).
pub fn library_graph(src: &Path) -> Result<ModuleGraph, String> {
    let mut files = BTreeMap::new();
    collect(src, src, &mut files)?;
    files.retain(|m: &String, _| m != "main" && m != "bin" && !m.starts_with("bin::"));
    let mut texts = BTreeMap::new();
    for (m, p) in &files {
        let t = std::fs::read_to_string(p).map_err(|e| format!("{}: {e}", p.display()))?;
        texts.insert(m.clone(), strip(&t));
    }
    Ok(graph_of(&texts, files))
}

/// The graph of modules whose (comment- and string-free) texts are `texts`, keyed by module
/// path (`crate` for the root); `files` is only carried along.
pub fn graph_of(texts: &BTreeMap<String, String>, files: BTreeMap<String, PathBuf>) -> ModuleGraph {
    let modules: BTreeSet<String> = texts.keys().cloned().collect();
    // Re-exports: per module, a name and where it comes from (a full path).
    let mut reexports: BTreeMap<String, Vec<(String, Vec<String>)>> = BTreeMap::new();
    let mut defined: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    let mut uses: BTreeMap<String, Vec<Vec<String>>> = BTreeMap::new();
    let mut code: BTreeMap<String, String> = BTreeMap::new();
    for (m, text) in texts {
        let text = drop_test_modules(text);
        let mut rest = String::new();
        for (stmt, public, body) in statements(&text) {
            match stmt {
                Stmt::Use(tree) => {
                    for p in expand_use(&tree) {
                        if public {
                            let name = p.last().cloned().unwrap_or_default();
                            reexports.entry(m.clone()).or_default().push((name, p.clone()));
                        } else {
                            uses.entry(m.clone()).or_default().push(p);
                        }
                    }
                }
                Stmt::Mod => {}
                Stmt::Other => {
                    if let Some(name) = defined_name(&body) {
                        defined.entry(m.clone()).or_default().insert(name);
                    }
                    rest.push_str(&body)
                }
            }
            rest.push('\n');
        }
        code.insert(m.clone(), rest);
    }
    let resolver = Resolver { modules: &modules, reexports: &reexports, defined: &defined };
    let mut edges: BTreeMap<String, BTreeSet<String>> = modules.iter().map(|m| (m.clone(), BTreeSet::new())).collect();
    for m in &modules {
        let mut targets = BTreeSet::new();
        for p in uses.get(m).into_iter().flatten() {
            if let Some(t) = resolver.resolve(m, p, 0) {
                targets.insert(t);
            }
        }
        let body = code.get(m).map(String::as_str).unwrap_or("");
        for p in inline_paths(body).into_iter().chain(inner_uses(body)) {
            if let Some(t) = resolver.resolve(m, &p, 0) {
                targets.insert(t);
            }
        }
        targets.remove(m);
        edges.insert(m.clone(), targets);
    }
    ModuleGraph { edges, files }
}

impl ModuleGraph {
    /// The cycles: each strongly connected set of two modules or more, sorted.
    pub fn cycles(&self) -> Vec<Vec<String>> {
        // Tarjan's algorithm, iteratively deep enough for any crate's module tree.
        struct St<'a> {
            g: &'a BTreeMap<String, BTreeSet<String>>,
            index: BTreeMap<&'a str, usize>,
            low: BTreeMap<&'a str, usize>,
            on: BTreeSet<&'a str>,
            stack: Vec<&'a str>,
            next: usize,
            out: Vec<Vec<String>>,
        }
        fn visit<'a>(s: &mut St<'a>, v: &'a str) {
            s.index.insert(v, s.next);
            s.low.insert(v, s.next);
            s.next += 1;
            s.stack.push(v);
            s.on.insert(v);
            let g = s.g;
            for w in g.get(v).into_iter().flatten() {
                let w = w.as_str();
                if !g.contains_key(w) {
                    continue;
                }
                if !s.index.contains_key(w) {
                    visit(s, w);
                    let lw = s.low[w];
                    let lv = s.low[v];
                    s.low.insert(v, lv.min(lw));
                } else if s.on.contains(w) {
                    let iw = s.index[w];
                    let lv = s.low[v];
                    s.low.insert(v, lv.min(iw));
                }
            }
            if s.low[v] == s.index[v] {
                let mut comp = Vec::new();
                while let Some(w) = s.stack.pop() {
                    s.on.remove(w);
                    comp.push(w.to_string());
                    if w == v {
                        break;
                    }
                }
                if comp.len() > 1 {
                    comp.sort();
                    s.out.push(comp);
                }
            }
        }
        let mut s = St {
            g: &self.edges,
            index: BTreeMap::new(),
            low: BTreeMap::new(),
            on: BTreeSet::new(),
            stack: Vec::new(),
            next: 0,
            out: Vec::new(),
        };
        for v in self.edges.keys() {
            if !s.index.contains_key(v.as_str()) {
                visit(&mut s, v);
            }
        }
        s.out.sort();
        s.out
    }

    /// For a cycle, each of its edges (`a → b`), to say what to break.
    pub fn explain(&self, cycle: &[String]) -> Vec<String> {
        let set: BTreeSet<&String> = cycle.iter().collect();
        let mut out = Vec::new();
        for a in cycle {
            for b in self.edges.get(a).into_iter().flatten() {
                if set.contains(b) {
                    out.push(format!("{a} → {b}"));
                }
            }
        }
        out
    }
}

struct Resolver<'a> {
    modules: &'a BTreeSet<String>,
    reexports: &'a BTreeMap<String, Vec<(String, Vec<String>)>>,
    defined: &'a BTreeMap<String, BTreeSet<String>>,
}

fn join(parts: &[String]) -> String {
    if parts.is_empty() {
        "crate".into()
    } else {
        parts.join("::")
    }
}

fn split(m: &str) -> Vec<String> {
    if m == "crate" {
        Vec::new()
    } else {
        m.split("::").map(str::to_string).collect()
    }
}

impl Resolver<'_> {
    /// The module a path written in module `from` leads to (the item's defining module), or
    /// `None` for a path outside the crate.
    fn resolve(&self, from: &str, path: &[String], depth: usize) -> Option<String> {
        if depth > 16 || path.is_empty() {
            return None;
        }
        let here = split(from);
        let (mut base, rest): (Vec<String>, &[String]) = match path[0].as_str() {
            "crate" => (Vec::new(), &path[1..]),
            "self" => (here.clone(), &path[1..]),
            "super" => {
                let mut b = here.clone();
                let mut k = 0;
                while path.get(k).is_some_and(|s| s == "super") {
                    b.pop();
                    k += 1;
                }
                (b, &path[k..])
            }
            first => {
                // A child module of `from`, else not ours (an external crate, std, a local
                // name in scope).
                let mut child = here.clone();
                child.push(first.to_string());
                if self.modules.contains(&join(&child)) {
                    (here.clone(), path)
                } else {
                    return None;
                }
            }
        };
        // The longest module prefix of the path.
        let mut k = 0;
        while k < rest.len() {
            let mut next = base.clone();
            next.push(rest[k].clone());
            if self.modules.contains(&join(&next)) {
                base = next;
                k += 1;
            } else {
                break;
            }
        }
        let module = join(&base);
        // The next segment names an item of `module`: defined there, or re-exported (by name,
        // or through a glob) from where it is defined.
        if let Some(item) = rest.get(k) {
            if let Some(t) = self.item_home(&module, item, depth) {
                return Some(t);
            }
        }
        Some(module)
    }

    /// The module defining `item` as seen from `module`'s namespace, if this reading can tell.
    fn item_home(&self, module: &str, item: &str, depth: usize) -> Option<String> {
        if depth > 16 {
            return None;
        }
        if self.defined.get(module).is_some_and(|d| d.contains(item)) {
            return Some(module.to_string());
        }
        let list = self.reexports.get(module)?;
        if let Some((_, p)) = list.iter().find(|(n, _)| n == item) {
            return self.resolve(module, p, depth + 1);
        }
        for (n, p) in list {
            if n == "*" {
                let mut glob = p.clone();
                glob.pop();
                if let Some(g) = self.resolve(module, &glob, depth + 1) {
                    if g != module {
                        if let Some(t) = self.item_home(&g, item, depth + 1) {
                            return Some(t);
                        }
                    }
                }
            }
        }
        None
    }
}

/// The name an item statement defines (`fn f`, `pub struct S`, `macro_rules! m`, ...).
fn defined_name(stmt: &str) -> Option<String> {
    let words: Vec<&str> =
        stmt.split(|c: char| !(c.is_alphanumeric() || c == '_' || c == '!')).filter(|w| !w.is_empty()).collect();
    let kinds = ["fn", "struct", "enum", "trait", "type", "const", "static", "union", "macro_rules!"];
    let k = words.iter().position(|w| kinds.contains(w))?;
    let name = words.get(k + 1)?;
    // `const fn f`, `unsafe fn f`, `async fn f`
    if *name == "fn" {
        return words.get(k + 2).map(|s| s.to_string());
    }
    Some(name.to_string())
}

enum Stmt {
    Use(String),
    Mod,
    Other,
}

/// The top-level statements of a module's text, cut at `;` and balanced braces: `use` and
/// `mod` statements apart, with whether they are `pub`.
fn statements(text: &str) -> Vec<(Stmt, bool, String)> {
    let mut out = Vec::new();
    let b = text.as_bytes();
    let mut start = 0;
    let mut depth = 0i32;
    let mut i = 0;
    while i < b.len() {
        match b[i] {
            b'{' => depth += 1,
            b'}' => {
                depth -= 1;
                if depth == 0 {
                    out.push(classify(&text[start..=i]));
                    start = i + 1;
                }
            }
            b';' if depth == 0 => {
                out.push(classify(&text[start..=i]));
                start = i + 1;
            }
            _ => {}
        }
        i += 1;
    }
    if start < text.len() {
        out.push(classify(&text[start..]));
    }
    out
}

fn classify(stmt: &str) -> (Stmt, bool, String) {
    // Attributes and visibility ahead of the keyword.
    let mut s = stmt.trim_start();
    while s.starts_with("#[") || s.starts_with("#![") {
        match s.find(']') {
            Some(e) => s = s[e + 1..].trim_start(),
            None => break,
        }
    }
    let mut public = false;
    if let Some(r) = s.strip_prefix("pub") {
        public = true;
        s = r.trim_start();
        if s.starts_with('(') {
            if let Some(e) = s.find(')') {
                // `pub(crate)` and the like re-export inside the crate only.
                public = false;
                s = s[e + 1..].trim_start();
            }
        }
    }
    if let Some(r) = s.strip_prefix("use ") {
        let tree = r.trim_end().trim_end_matches(';').trim().to_string();
        return (Stmt::Use(tree), public, String::new());
    }
    if s.starts_with("mod ") && (s.trim_end().ends_with(';')) {
        return (Stmt::Mod, public, String::new());
    }
    (Stmt::Other, public, stmt.to_string())
}

/// The paths a use tree names (`a::{b, c::{d, e}}` → `a::b`, `a::c::d`, `a::c::e`; `self`
/// inside braces names the prefix; a rename keeps the original; a glob ends in `*`).
pub fn expand_use(tree: &str) -> Vec<Vec<String>> {
    fn go(prefix: &[String], t: &str, out: &mut Vec<Vec<String>>) {
        let t = t.trim().trim_start_matches("::");
        if t.is_empty() {
            return;
        }
        if let Some(open) = t.find('{') {
            let head: Vec<String> =
                t[..open].split("::").map(|s| s.trim().to_string()).filter(|s| !s.is_empty()).collect();
            let close = t.rfind('}').unwrap_or(t.len());
            let inner = &t[open + 1..close];
            let mut p = prefix.to_vec();
            p.extend(head);
            for part in split_top(inner) {
                let part = part.trim();
                if part == "self" {
                    out.push(p.clone());
                } else {
                    go(&p, part, out);
                }
            }
            return;
        }
        let t = t.split(" as ").next().unwrap_or(t);
        let mut p = prefix.to_vec();
        p.extend(t.split("::").map(|s| s.trim().to_string()).filter(|s| !s.is_empty()));
        if p.last().is_some_and(|s| s == "self") {
            p.pop();
        }
        out.push(p);
    }
    let mut out = Vec::new();
    go(&[], tree, &mut out);
    out
}

fn split_top(s: &str) -> Vec<&str> {
    let mut out = Vec::new();
    let (mut depth, mut start) = (0, 0);
    for (i, c) in s.char_indices() {
        match c {
            '{' => depth += 1,
            '}' => depth -= 1,
            ',' if depth == 0 => {
                out.push(&s[start..i]);
                start = i + 1;
            }
            _ => {}
        }
    }
    out.push(&s[start..]);
    out
}

/// Paths of two segments or more in code (`a::b`, `crate::x::y`, `super::z`), generics and
/// method calls aside.
fn inline_paths(code: &str) -> Vec<Vec<String>> {
    let b = code.as_bytes();
    let ident = |c: u8| c.is_ascii_alphanumeric() || c == b'_';
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        if ident(b[i]) && (i == 0 || !(ident(b[i - 1]) || b[i - 1] == b':' || b[i - 1] == b'.')) {
            let mut parts = Vec::new();
            let mut j = i;
            loop {
                let s = j;
                while j < b.len() && ident(b[j]) {
                    j += 1;
                }
                parts.push(code[s..j].to_string());
                if j + 2 < b.len() && &b[j..j + 2] == b"::" && ident(b[j + 2]) {
                    j += 2;
                } else {
                    break;
                }
            }
            if parts.len() >= 2 && parts[0].as_bytes()[0].is_ascii_alphabetic() {
                out.push(parts);
            }
            i = j.max(i + 1);
        } else {
            i += 1;
        }
    }
    out
}

/// The paths of the `use` statements inside items (a function's own imports).
fn inner_uses(code: &str) -> Vec<Vec<String>> {
    let mut out = Vec::new();
    let mut rest = code;
    while let Some(k) = rest.find("use ") {
        let before = rest[..k].chars().last();
        let after = &rest[k + 4..];
        let Some(end) = after.find(';') else { break };
        if before.is_none_or(|c| !(c.is_alphanumeric() || c == '_')) {
            out.extend(expand_use(&after[..end]));
        }
        rest = &after[end..];
    }
    out
}

/// Removes `#[cfg(test)]` items (a test module refers to its parent by `super::*`).
fn drop_test_modules(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut rest = text;
    while let Some(k) = rest.find("#[cfg(test)]") {
        out.push_str(&rest[..k]);
        let after = &rest[k..];
        // Skip to the end of the item: its `;` or its balanced braces.
        let mut depth = 0i32;
        let mut end = after.len();
        for (i, c) in after.char_indices() {
            match c {
                '{' => depth += 1,
                '}' => {
                    depth -= 1;
                    if depth == 0 {
                        end = i + 1;
                        break;
                    }
                }
                ';' if depth == 0 => {
                    end = i + 1;
                    break;
                }
                _ => {}
            }
        }
        rest = &after[end..];
    }
    out.push_str(rest);
    out
}

/// The text without comments, string and character literals (each replaced by a space),
/// so that braces and paths in them are not read as code.
pub fn strip(src: &str) -> String {
    let b = src.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        let c = b[i];
        if c == b'/' && b.get(i + 1) == Some(&b'/') {
            while i < b.len() && b[i] != b'\n' {
                i += 1;
            }
        } else if c == b'/' && b.get(i + 1) == Some(&b'*') {
            let mut depth = 0;
            while i < b.len() {
                if b[i] == b'/' && b.get(i + 1) == Some(&b'*') {
                    depth += 1;
                    i += 2;
                } else if b[i] == b'*' && b.get(i + 1) == Some(&b'/') {
                    depth -= 1;
                    i += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    i += 1;
                }
            }
            out.push(b' ');
        } else if c == b'r'
            && (b.get(i + 1) == Some(&b'"') || b.get(i + 1) == Some(&b'#'))
            && (i == 0 || !b[i - 1].is_ascii_alphanumeric() && b[i - 1] != b'_')
        {
            // A raw string r"..." or r#"..."#.
            let mut j = i + 1;
            let mut hashes = 0;
            while b.get(j) == Some(&b'#') {
                hashes += 1;
                j += 1;
            }
            if b.get(j) != Some(&b'"') {
                out.push(c);
                i += 1;
                continue;
            }
            j += 1;
            loop {
                if j >= b.len() {
                    break;
                }
                if b[j] == b'"' && (0..hashes).all(|h| b.get(j + 1 + h) == Some(&b'#')) {
                    j += 1 + hashes;
                    break;
                }
                j += 1;
            }
            out.push(b' ');
            i = j;
        } else if c == b'"' {
            i += 1;
            while i < b.len() && b[i] != b'"' {
                if b[i] == b'\\' {
                    i += 1;
                }
                i += 1;
            }
            i += 1;
            out.push(b' ');
        } else if c == b'\'' {
            // A char literal ('a', '\n', '\u{..}'), or a lifetime ('a) kept as it is.
            let close = if b.get(i + 1) == Some(&b'\\') {
                b[i + 2..].iter().position(|&x| x == b'\'').map(|p| i + 2 + p)
            } else if b.get(i + 2) == Some(&b'\'') {
                Some(i + 2)
            } else {
                // A multi-byte character: up to 4 bytes before the quote.
                (i + 2..(i + 6).min(b.len())).find(|&k| b[k] == b'\'' && !b[i + 1].is_ascii())
            };
            match close {
                Some(e) => {
                    out.push(b' ');
                    i = e + 1;
                }
                None => {
                    out.push(c);
                    i += 1;
                }
            }
        } else {
            out.push(c);
            i += 1;
        }
    }
    String::from_utf8_lossy(&out).into_owned()
}

fn collect(root: &Path, dir: &Path, out: &mut BTreeMap<String, PathBuf>) -> Result<(), String> {
    let entries = std::fs::read_dir(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    for e in entries {
        let p = e.map_err(|e| e.to_string())?.path();
        if p.is_dir() {
            collect(root, &p, out)?;
        } else if p.extension().is_some_and(|x| x == "rs") {
            let rel = p.strip_prefix(root).map_err(|e| e.to_string())?;
            let mut parts: Vec<String> =
                rel.iter().map(|c| c.to_string_lossy().trim_end_matches(".rs").to_string()).collect();
            if parts.last().is_some_and(|s| s == "mod") {
                parts.pop();
            }
            let name = if parts == ["lib"] { "crate".to_string() } else { parts.join("::") };
            out.insert(name, p);
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn graph(files: &[(&str, &str)]) -> ModuleGraph {
        let texts = files.iter().map(|(m, t)| (m.to_string(), strip(t))).collect();
        graph_of(&texts, BTreeMap::new())
    }

    #[test]
    fn use_trees_expand() {
        let p = expand_use("crate::a::{b, c::{d, e as f}, self}");
        let p: Vec<String> = p.iter().map(|p| p.join("::")).collect();
        assert_eq!(p, ["crate::a::b", "crate::a::c::d", "crate::a::c::e", "crate::a"]);
    }

    #[test]
    fn a_two_module_cycle_is_found_and_a_reexport_followed() {
        // a → b through the parent's re-export; b → a directly: a cycle.
        let g = graph(&[
            ("crate", "pub mod a; pub mod b; pub use b::Thing;"),
            ("a", "use crate::Thing; fn f() -> Thing { Thing }"),
            ("b", "pub struct Thing; fn g() { crate::a::h(); }"),
        ]);
        assert_eq!(g.cycles(), vec![vec!["a".to_string(), "b".to_string()]]);
        assert!(g.explain(&g.cycles()[0]).contains(&"a → b".to_string()));
        // Without b's call into a: none.
        let g = graph(&[
            ("crate", "pub mod a; pub mod b; pub use b::Thing;"),
            ("a", "use crate::Thing; fn f() -> Thing { Thing }"),
            ("b", "pub struct Thing; // crate::a::h() in a comment\nconst S: &str = \"crate::a::h\";"),
        ]);
        assert!(g.cycles().is_empty(), "{:?}", g.edges);
    }

    #[test]
    fn a_parent_using_its_child_and_the_child_its_parent_is_a_cycle() {
        let g = graph(&[
            ("crate", "pub mod p;"),
            ("p", "mod c; pub struct Shared; fn run() { c::work(); }"),
            ("p::c", "use super::Shared; pub fn work() {}"),
        ]);
        assert_eq!(g.cycles(), vec![vec!["p".to_string(), "p::c".to_string()]]);
        // The same parent only re-exporting its child: no cycle.
        let g = graph(&[
            ("crate", "pub mod p;"),
            ("p", "mod c; pub struct Shared; pub use c::work;"),
            ("p::c", "use super::Shared; pub fn work() {}"),
        ]);
        assert!(g.cycles().is_empty(), "{:?}", g.edges);
    }

    #[test]
    fn test_modules_and_literals_make_no_edges() {
        let g = graph(&[
            ("crate", "pub mod a; pub mod b;"),
            ("a", "pub fn f() {} #[cfg(test)] mod tests { use crate::b::g; }"),
            ("b", "pub fn g() { let c = '{'; let s = r#\"crate::a::f }\"#; crate::a::f(); }"),
        ]);
        assert!(g.cycles().is_empty(), "{:?}", g.edges);
        assert!(g.edges["b"].contains("a"));
        assert!(!g.edges["a"].contains("b"));
    }
}
