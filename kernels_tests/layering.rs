//! The crate's top-level modules form a DAG: parses every file under `src/` for
//! `crate::x` paths (in `use` lines and inline, `crate::{a, b}` groups too) and fails
//! on any cycle between top-level modules, printing it. Also: no file cites a reference
//! a user cannot open (the design document, issue numbers); cite `docs/*.md` or the paper.
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// Top-level module → the top-level modules its files name.
fn module_graph(src: &Path) -> BTreeMap<String, BTreeSet<String>> {
    let mut files = Vec::new();
    let mut stack = vec![src.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for e in std::fs::read_dir(&dir).expect("src/ is readable").flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|x| x == "rs") {
                files.push(p);
            }
        }
    }
    let top = |p: &Path| -> String {
        let rel = p.strip_prefix(src).expect("under src");
        let first = rel.components().next().expect("non-empty").as_os_str().to_string_lossy().into_owned();
        first.trim_end_matches(".rs").to_string()
    };
    let mods: BTreeSet<String> = files.iter().map(|p| top(p)).filter(|m| m != "lib" && m != "main").collect();
    let mut graph: BTreeMap<String, BTreeSet<String>> =
        mods.iter().map(|m| (m.clone(), BTreeSet::new())).collect();
    for f in &files {
        let from = top(f);
        if !mods.contains(&from) {
            continue;
        }
        let text = std::fs::read_to_string(f).expect("source is UTF-8");
        for line in text.lines() {
            let code = line.split("//").next().unwrap_or("");
            for (i, _) in code.match_indices("crate::") {
                let rest = &code[i + "crate::".len()..];
                let names: Vec<&str> = match rest.strip_prefix('{') {
                    // `crate::{a, b::c}`: each item's first segment (one line's worth).
                    Some(group) => {
                        group.split([',', '}']).map(|s| s.trim().split("::").next().unwrap_or("")).collect()
                    }
                    None => {
                        vec![rest.split(|c: char| !(c.is_alphanumeric() || c == '_')).next().unwrap_or("")]
                    }
                };
                for n in names {
                    if n != from && mods.contains(n) {
                        graph.entry(from.clone()).or_default().insert(n.to_string());
                    }
                }
            }
        }
    }
    graph
}

/// A cycle through `start`, if any (depth-first search over the graph).
fn cycle_from(g: &BTreeMap<String, BTreeSet<String>>, start: &str) -> Option<Vec<String>> {
    fn dfs(
        g: &BTreeMap<String, BTreeSet<String>>,
        at: &str,
        start: &str,
        path: &mut Vec<String>,
        seen: &mut BTreeSet<String>,
    ) -> bool {
        for next in g.get(at).into_iter().flatten() {
            if next == start {
                return true;
            }
            if seen.insert(next.clone()) {
                path.push(next.clone());
                if dfs(g, next, start, path, seen) {
                    return true;
                }
                path.pop();
            }
        }
        false
    }
    let mut path = vec![start.to_string()];
    dfs(g, start, start, &mut path, &mut BTreeSet::new()).then(|| {
        path.push(start.to_string());
        path
    })
}

#[test]
fn top_level_modules_have_no_import_cycles() {
    let g = module_graph(&Path::new(env!("CARGO_MANIFEST_DIR")).join("src"));
    assert!(g.len() > 10 && g["cli"].contains("train"), "the parser found the crate's modules: {g:?}");
    let cycles: Vec<String> = g.keys().filter_map(|m| cycle_from(&g, m)).map(|c| c.join(" -> ")).collect();
    assert!(cycles.is_empty(), "import cycles between top-level modules:\n{}", cycles.join("\n"));
}

/// The checker itself finds a cycle it is shown (so a pass above means something).
#[test]
fn the_cycle_finder_finds_a_planted_cycle() {
    let mut g = BTreeMap::new();
    g.insert("a".to_string(), BTreeSet::from(["b".to_string()]));
    g.insert("b".to_string(), BTreeSet::from(["c".to_string()]));
    g.insert("c".to_string(), BTreeSet::from(["a".to_string()]));
    assert_eq!(cycle_from(&g, "a").map(|c| c.join(" -> ")).as_deref(), Some("a -> b -> c -> a"));
    g.get_mut("c").map(BTreeSet::clear);
    assert_eq!(cycle_from(&g, "a"), None);
}

/// The references a user cannot follow: the design document by name (its name as a
/// word), and issue numbers ("issue", "issue-" or "(" before a hash and a digit). The
/// needles are built at run time so this file does not match itself.
fn unfollowable(line: &str) -> Option<&'static str> {
    let spec = ["SP", "EC"].concat();
    let word = |i: usize, len: usize| {
        let b = line.as_bytes();
        let edge = |c: Option<&u8>| c.is_none_or(|c| !c.is_ascii_alphanumeric() && *c != b'_');
        edge(i.checked_sub(1).and_then(|j| b.get(j))) && edge(b.get(i + len))
    };
    if line.match_indices(&spec).any(|(i, _)| word(i, spec.len())) {
        return Some("the design document");
    }
    let low = line.to_ascii_lowercase();
    for lead in ["issue #", "issue-#", "issues #", "(#"] {
        let digit_after =
            |(i, _): (usize, &str)| low[i + lead.len()..].starts_with(|c: char| c.is_ascii_digit());
        if low.match_indices(lead).any(digit_after) {
            return Some("an issue number");
        }
    }
    None
}

/// `line` and `next` as one line, with `next`'s comment or quote marker dropped: a
/// reference wrapped across two comment lines ("issue" / "#12").
fn wrapped(line: &str, next: &str) -> String {
    let tail = next.trim_start().trim_start_matches(['/', '!', '#', '*', '>', '-']);
    let tail = if tail.len() < next.trim_start().len() && tail.starts_with(' ') { tail } else { next };
    format!("{} {}", line.trim_end(), tail.trim_start())
}

/// Every text file of the checkout outside build outputs, data and tools' folders.
fn repository_text_files(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
    const SKIP: [&str; 6] = ["target", ".git", "datasets", "runs", "node_modules", "__pycache__"];
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    for e in entries.flatten() {
        let p = e.path();
        let name = e.file_name().to_string_lossy().into_owned();
        if p.is_dir() {
            // Hidden folders are tools' (caches, virtual environments, .git), but .ci.
            if !SKIP.contains(&name.as_str()) && (!name.starts_with('.') || name == ".ci") {
                repository_text_files(&p, out);
            }
        } else if std::fs::read_to_string(&p).is_ok() {
            out.push(p);
        }
    }
}

#[test]
fn no_file_cites_the_design_document_or_an_issue_number() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut files = vec![];
    repository_text_files(root, &mut files);
    assert!(files.len() > 100, "the walk found the repository: {} files", files.len());
    let mut found = vec![];
    for f in &files {
        let text = std::fs::read_to_string(f).unwrap_or_default();
        let lines: Vec<&str> = text.lines().collect();
        for (n, line) in lines.iter().enumerate() {
            let next = lines.get(n + 1).copied().unwrap_or("");
            if let Some(what) = unfollowable(line).or_else(|| unfollowable(&wrapped(line, next))) {
                found.push(format!(
                    "{}:{}: {what}: {}",
                    f.strip_prefix(root).unwrap_or(f).display(),
                    n + 1,
                    line.trim()
                ));
            }
        }
    }
    assert!(found.is_empty(), "cite docs/*.md or the paper instead:\n{}", found.join("\n"));
}

#[test]
fn the_citation_check_finds_each_form() {
    let spec = ["SP", "EC"].concat();
    let n = "#1";
    for bad in [
        format!("// {spec} §2.3"),
        format!("({spec}: H = 200)"),
        format!("issue {n}9"),
        format!("the API ({n}6)"),
        format!("an Issue-{n}2 figure"),
        format!("# Issues {n}2, {n}5: a check"),
    ] {
        assert!(unfollowable(&bad).is_some(), "{bad}");
    }
    assert!(unfollowable(&wrapped("screened (issue", &format!("/// {n}9), on"))).is_some());
    assert!(unfollowable(&wrapped("see the", "#[test]")).is_none());
    for fine in ["docs/data.md, \"The simulator\"", "#[test]", "(#anchor)", "SPECTRUM", "spec.stride", "[#3]"]
    {
        assert!(unfollowable(fine).is_none(), "{fine}");
    }
}

/// Source files under `dir` (recursively) that name clap in code, comments aside.
fn files_naming_clap(dir: &Path, out: &mut Vec<String>) {
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    for e in entries.flatten() {
        let p = e.path();
        if p.is_dir() {
            files_naming_clap(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            let text = std::fs::read_to_string(&p).unwrap_or_default();
            let names = |l: &str| {
                let code = l.split("//").next().unwrap_or("");
                code.contains("clap::") || code.contains("clap_complete") || code.contains("use clap")
            };
            if text.lines().any(names) {
                out.push(p.display().to_string());
            }
        }
    }
}

/// clap belongs to the command line: `src/main.rs` and `src/cli/` only. Library types a
/// user picks by name implement `zlik::choice::Choice`, which the CLI turns into parsers.
#[test]
fn clap_only_in_the_command_line() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut found = vec![];
    for dir in ["src", "python/src"] {
        files_naming_clap(&root.join(dir), &mut found);
    }
    assert!(found.iter().any(|f| f.ends_with("src/cli/mod.rs")), "the scan sees the CLI: {found:?}");
    let src = root.join("src");
    let outside: Vec<&String> = found
        .iter()
        .filter(|f| !(f.starts_with(&*src.join("cli").to_string_lossy()) || f.ends_with("src/main.rs")))
        .collect();
    assert!(outside.is_empty(), "clap outside src/cli and src/main.rs: {outside:?}");
}

/// The Python module's dependency tree has no clap (the library without its `cli` feature);
/// the CLI's tree, as a control, has it.
#[test]
fn the_python_module_builds_without_clap() {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let tree = |package: &str| {
        let out = std::process::Command::new(&cargo)
            .args(["tree", "--offline", "-e", "normal", "-i", "clap", "-p", package])
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .output()
            .expect("cargo runs");
        (
            out.status.success(),
            String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr),
        )
    };
    let (found, text) = tree("zlik");
    assert!(found && text.contains("zlik v"), "the control: the CLI depends on clap:\n{text}");
    let (found, text) = tree("zlik-python");
    assert!(!found && text.contains("did not match any packages"), "zlik-python depends on clap:\n{text}");
}
