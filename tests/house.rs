//! The house's layout, read from the source: no loop among src/'s top-level modules, and no module
//! importing one on a floor above its own (the floors are the table "The house: floors" in
//! src/lib.rs's crate docs). An import is a `crate::` path in code: doc comments, comments, string
//! literals and `#[cfg(test)]` items are left out, and a name the crate root re-exports is taken
//! from the module it re-exports it from.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// Module → module it imports → where (file and line of the first such path).
type Graph = BTreeMap<String, BTreeMap<String, String>>;

/// `text` with comments, string and character literals blanked (lines kept) and every
/// `#[cfg(test)]` item removed.
fn code_of(text: &str) -> String {
    let b = text.as_bytes();
    let mut out = String::with_capacity(text.len());
    let mut i = 0;
    while i < b.len() {
        let rest = &text[i..];
        if rest.starts_with("//") {
            let end = rest.find('\n').map_or(b.len(), |n| i + n);
            i = end;
        } else if rest.starts_with("/*") {
            let end = rest.find("*/").map_or(b.len(), |n| i + n + 2);
            out.extend(text[i..end].chars().filter(|&c| c == '\n'));
            i = end;
        } else if rest.starts_with("r#\"") || rest.starts_with("r\"") {
            let hashes = rest[1..].chars().take_while(|&c| c == '#').count();
            let close = format!("\"{}", "#".repeat(hashes));
            let start = i + 2 + hashes;
            let end = text[start..].find(&close).map_or(b.len(), |n| start + n + close.len());
            out.push_str("\"\"");
            out.extend(text[i..end].chars().filter(|&c| c == '\n'));
            i = end;
        } else if b[i] == b'"' {
            let mut j = i + 1;
            while j < b.len() && b[j] != b'"' {
                j += if b[j] == b'\\' { 2 } else { 1 };
            }
            out.push_str("\"\"");
            out.extend(text[i..j.min(b.len())].chars().filter(|&c| c == '\n'));
            i = j + 1;
        } else if let Some(n) = char_literal_len(rest) {
            out.push_str("' '");
            i += n;
        } else {
            let c = rest.chars().next().unwrap_or(' ');
            out.push(c);
            i += c.len_utf8();
        }
    }
    without_test_items(&out)
}

/// The length of the character literal `rest` starts with ('x', '\n', '\u{..}', a multi-byte
/// character), or None where its quote starts a lifetime or a label.
fn char_literal_len(rest: &str) -> Option<usize> {
    let body = rest.strip_prefix('\'')?;
    if let Some(escaped) = body.strip_prefix('\\') {
        return Some(escaped.find('\'')? + 3);
    }
    let c = body.chars().next()?;
    body[c.len_utf8()..].starts_with('\'').then_some(2 + c.len_utf8())
}

/// `code` without the items marked `#[cfg(test)]` (up to their `;` or their closing brace), their
/// lines kept.
fn without_test_items(code: &str) -> String {
    let mut out = String::new();
    let mut rest = code;
    while let Some(at) = rest.find("#[cfg(test)]") {
        out.push_str(&rest[..at]);
        let item = &rest[at..];
        let b = item.as_bytes();
        let (mut depth, mut end) = (0usize, item.len());
        for (k, &c) in b.iter().enumerate().skip("#[cfg(test)]".len()) {
            match c {
                b'{' => depth += 1,
                b'}' if depth == 1 => {
                    end = k + 1;
                    break;
                }
                b'}' => depth = depth.saturating_sub(1),
                b';' if depth == 0 => {
                    end = k + 1;
                    break;
                }
                _ => {}
            }
        }
        out.extend(item[..end].chars().filter(|&c| c == '\n'));
        rest = &item[end..];
    }
    out.push_str(rest);
    out
}

/// The top-level modules the crate root declares.
fn declared_modules(lib: &str) -> BTreeSet<String> {
    lib.lines()
        .filter_map(|l| {
            let l = l.trim().trim_start_matches("pub ").trim_start_matches("pub(crate) ");
            let name = l.strip_prefix("mod ")?.strip_suffix(';')?;
            Some(name.trim().to_string())
        })
        .collect()
}

/// Names the crate root re-exports → the module they come from (`pub use module::{a, b};`).
fn reexports(lib: &str, modules: &BTreeSet<String>) -> BTreeMap<String, String> {
    let code = code_of(lib);
    let mut names = BTreeMap::new();
    for stmt in code.split(';') {
        let Some(path) = stmt.trim().strip_prefix("pub use ") else { continue };
        let Some((module, rest)) = path.split_once("::") else { continue };
        if !modules.contains(module) {
            continue;
        }
        for name in rest.trim_matches(|c: char| c == '{' || c == '}' || c.is_whitespace()).split(',') {
            let name = name.trim().rsplit("::").next().unwrap_or("").trim();
            if !name.is_empty() {
                names.insert(name.to_string(), module.to_string());
            }
        }
    }
    names
}

/// The first segments of the paths a `crate::` reference names at byte `at` of `code` (one, or
/// each of a `crate::{a, b::c}` group's).
fn named_at(code: &str, at: usize) -> Vec<String> {
    let rest = &code[at..];
    let ident = |s: &str| s.chars().take_while(|c| c.is_alphanumeric() || *c == '_').collect::<String>();
    if let Some(group) = rest.strip_prefix('{') {
        let (mut depth, mut names, mut start) = (0, Vec::new(), true);
        for (k, c) in group.char_indices() {
            match c {
                '{' => depth += 1,
                '}' if depth == 0 => break,
                '}' => depth -= 1,
                ',' if depth == 0 => start = true,
                c if start && !c.is_whitespace() => {
                    names.push(ident(&group[k..]));
                    start = false;
                }
                _ => {}
            }
        }
        return names;
    }
    vec![ident(rest)]
}

/// Every top-level module's imports of the others, read from the files under `src`.
fn module_graph(src: &Path) -> Result<Graph, String> {
    let lib = std::fs::read_to_string(src.join("lib.rs")).map_err(|e| format!("{}: {e}", src.display()))?;
    let modules = declared_modules(&lib);
    let names = reexports(&lib, &modules);
    let mut graph = Graph::new();
    for module in &modules {
        graph.entry(module.clone()).or_default();
        let file = src.join(format!("{module}.rs"));
        let files = if file.exists() { vec![file] } else { rust_files(&src.join(module)) };
        for f in files {
            let text = std::fs::read_to_string(&f).map_err(|e| format!("{}: {e}", f.display()))?;
            let code = code_of(&text);
            let top = f.parent() == Some(src);
            for prefix in ["crate::", "super::"].iter().filter(|p| **p == "crate::" || top) {
                for (at, _) in code.match_indices(prefix) {
                    let before = code[..at].chars().next_back();
                    if before.is_some_and(|c| c.is_alphanumeric() || c == '_' || c == '$') {
                        continue;
                    }
                    let line = code[..at].matches('\n').count() + 1;
                    for name in named_at(&code, at + prefix.len()) {
                        let to = if modules.contains(&name) {
                            name
                        } else if let Some(m) = names.get(&name) {
                            m.clone()
                        } else {
                            return Err(format!(
                                "{}:{line}: crate::{name} is neither a module nor re-exported from one",
                                f.display()
                            ));
                        };
                        if &to != module {
                            let place = format!("{}:{line}", f.strip_prefix(src).unwrap_or(&f).display());
                            graph.entry(module.clone()).or_default().entry(to).or_insert(place);
                        }
                    }
                }
            }
        }
    }
    Ok(graph)
}

fn rust_files(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        let p = e.path();
        if p.is_dir() {
            out.extend(rust_files(&p));
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
    out.sort();
    out
}

/// A loop of imports, as the modules along it with where each imports the next; None where the
/// graph has none.
fn find_loop(graph: &Graph) -> Option<Vec<String>> {
    fn visit(m: &str, graph: &Graph, state: &mut BTreeMap<String, u8>, path: &mut Vec<String>) -> Option<Vec<String>> {
        state.insert(m.to_string(), 1);
        path.push(m.to_string());
        for to in graph.get(m).into_iter().flat_map(|t| t.keys()) {
            match state.get(to.as_str()) {
                Some(1) => {
                    let from = path.iter().position(|p| p == to).unwrap_or(0);
                    let mut cycle: Vec<String> = path[from..].to_vec();
                    cycle.push(to.clone());
                    return Some(cycle);
                }
                Some(_) => {}
                None => {
                    if let Some(c) = visit(to, graph, state, path) {
                        return Some(c);
                    }
                }
            }
        }
        path.pop();
        state.insert(m.to_string(), 2);
        None
    }
    let mut state = BTreeMap::new();
    for m in graph.keys() {
        if !state.contains_key(m) {
            if let Some(c) = visit(m, graph, &mut state, &mut Vec::new()) {
                return Some(c);
            }
        }
    }
    None
}

/// The loop written out: each step with the line that takes it.
fn describe(graph: &Graph, cycle: &[String]) -> String {
    cycle.windows(2).map(|w| format!("{} → {} ({})", w[0], w[1], graph[&w[0]][&w[1]])).collect::<Vec<_>>().join(", ")
}

/// The floors table of the crate docs: module → floor (1 is the top).
fn floors(lib: &str) -> BTreeMap<String, u32> {
    let mut floors = BTreeMap::new();
    let mut inside = false;
    for line in lib.lines() {
        let l = line.trim_start_matches("//!").trim();
        if l.starts_with("## ") {
            inside = l == "## The house: floors";
            continue;
        }
        let cells: Vec<&str> = l.split('|').map(str::trim).collect();
        if !inside || cells.len() < 4 {
            continue;
        }
        let Ok(floor) = cells[1].parse::<u32>() else { continue };
        for m in cells[2].split(',') {
            let m = m.trim().trim_matches(|c| c == '`' || c == '[' || c == ']').trim_start_matches("mod@");
            floors.insert(m.to_string(), floor);
        }
    }
    floors
}

/// Imports of a module on a higher floor (a smaller number) than the importer's, and modules the
/// table leaves out or names though they do not exist.
fn floor_errors(graph: &Graph, floors: &BTreeMap<String, u32>) -> Vec<String> {
    let mut errors = Vec::new();
    for m in graph.keys().filter(|m| !floors.contains_key(*m)) {
        errors.push(format!("{m} is on no floor of the table"));
    }
    for m in floors.keys().filter(|m| !graph.contains_key(*m)) {
        errors.push(format!("the table names {m}, which src/lib.rs does not declare"));
    }
    for (from, tos) in graph {
        for (to, place) in tos {
            if let (Some(a), Some(b)) = (floors.get(from), floors.get(to)) {
                if b < a {
                    errors.push(format!("{from} (floor {a}) imports {to} (floor {b}) at {place}"));
                }
            }
        }
    }
    errors
}

/// Functions of `code` (as [`code_of`] leaves it, lines kept) spanning `limit` lines or more, from
/// their `fn` line to their closing brace: (first line, lines).
fn long_functions(code: &str, limit: usize) -> Vec<(usize, usize)> {
    let lines: Vec<&str> = code.lines().collect();
    let mut long = Vec::new();
    for (i, l) in lines.iter().enumerate() {
        let t = l.trim_start();
        let t = t
            .strip_prefix("pub ")
            .or_else(|| t.strip_prefix("pub(super) "))
            .or_else(|| t.strip_prefix("pub(crate) "))
            .unwrap_or(t);
        let t = t.strip_prefix("async ").unwrap_or(t);
        if !t.starts_with("fn ") {
            continue;
        }
        let (mut depth, mut opened) = (0i32, false);
        for (j, line) in lines.iter().enumerate().skip(i) {
            for c in line.chars() {
                match c {
                    '{' => (depth, opened) = (depth + 1, true),
                    '}' => depth -= 1,
                    _ => {}
                }
            }
            if !opened && line.trim_end().ends_with(';') {
                break;
            }
            if opened && depth == 0 {
                if j - i + 1 >= limit {
                    long.push((i + 1, j - i + 1));
                }
                break;
            }
        }
    }
    long
}

fn src() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("src")
}

#[test]
fn no_top_level_module_imports_itself_back_through_another() {
    let graph = module_graph(&src()).unwrap();
    assert!(graph.len() > 20, "only {} modules read", graph.len());
    if let Some(cycle) = find_loop(&graph) {
        panic!("the modules import each other in a loop: {}", describe(&graph, &cycle));
    }
}

#[test]
fn no_module_imports_one_on_a_floor_above_its_own() {
    let lib = std::fs::read_to_string(src().join("lib.rs")).unwrap();
    let floors = floors(&lib);
    assert!(floors.len() > 20, "the floors table names {} modules", floors.len());
    let errors = floor_errors(&module_graph(&src()).unwrap(), &floors);
    assert!(errors.is_empty(), "{}", errors.join("\n"));
}

#[test]
fn no_function_in_src_spans_a_hundred_lines_or_more() {
    // clippy's too_many_lines counts code lines only; this counts every line, comments included.
    let mut long = Vec::new();
    for f in rust_files(&src()) {
        let code = code_of(&std::fs::read_to_string(&f).unwrap());
        for (line, n) in long_functions(&code, 100) {
            long.push(format!("{}:{line}: {n} lines", f.strip_prefix(src()).unwrap_or(&f).display()));
        }
    }
    assert!(long.is_empty(), "functions of 100 lines or more:\n{}", long.join("\n"));
    // The measure itself: a 100-line function is found, a 99-line one is not.
    let body = |n: usize| format!("fn f() {{\n{}}}\n", "    x();\n".repeat(n - 2));
    assert_eq!(long_functions(&body(100), 100), [(1, 100)]);
    assert!(long_functions(&body(99), 100).is_empty());
}

/// The checks above, on a crate written for them: each finds what it is there to find.
#[test]
fn the_house_checks_find_a_loop_and_an_import_from_above() {
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path();
    let write = |name: &str, text: &str| std::fs::write(src.join(name), text).unwrap();
    write("lib.rs", "//! ## The house: floors\n//!\n//! | floor | modules |\n//! |---|---|\n//! | 1 | `a` |\n//! | 2 | `b`, `c` |\npub mod a;\npub mod b;\nmod c;\npub use c::Thing;\n");
    // b → c through a root re-export and a group; c → b only in a test, a comment and a string.
    write("a.rs", "use crate::b::X;\n");
    write("b.rs", "use crate::{Thing, a::Y};\n");
    write(
        "c.rs",
        "// crate::b\nconst S: &str = \"crate::b\";\nconst Q: char = '\"';\n#[cfg(test)]\nmod tests { use crate::b; }\npub struct Thing;\n",
    );
    let graph = module_graph(src).unwrap();
    assert_eq!(graph["b"].keys().collect::<Vec<_>>(), ["a", "c"]);
    assert!(graph["c"].is_empty(), "{:?}", graph["c"]);
    let cycle = find_loop(&graph).expect("a → b → a is a loop");
    assert_eq!(describe(&graph, &cycle), "a → b (a.rs:1), b → a (b.rs:1)");
    let errors = floor_errors(&graph, &floors(&std::fs::read_to_string(src.join("lib.rs")).unwrap()));
    assert_eq!(errors, ["b (floor 2) imports a (floor 1) at b.rs:1"]);
    // Without the import from above, no loop and no error.
    write("b.rs", "use crate::Thing;\n");
    let graph = module_graph(src).unwrap();
    assert!(find_loop(&graph).is_none());
    write("c.rs", "use crate::nowhere::Z;\n");
    assert!(module_graph(src).unwrap_err().contains("crate::nowhere is neither a module"));
}
