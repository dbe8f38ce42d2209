//! `docs/equations.md` against the code: every function it lists exists, at least one function
//! of each numbered row cites that number in its doc comment, and every `eq. N` the code cites
//! is a number the page lists.

use std::collections::BTreeSet;
use std::fs;
use std::path::{Path, PathBuf};

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The crates' directories, by the name code uses for them.
const CRATES: [(&str, &str); 7] = [
    ("uavnes_shared", "shared"),
    ("uavnes_wire", "wire"),
    ("uavnes_envsim", "envsim"),
    ("uavnes_actor", "actor"),
    ("uavnes_learner", "learner"),
    ("uavnes_lab", "lab"),
    ("uavnes", "cli"),
];

/// One row of the page's tables: its id (`24`, `S3`, `U1`) and the backticked paths of its
/// function column.
struct Row {
    id: String,
    functions: Vec<String>,
    not_coded: bool,
}

fn rows(page: &str) -> Vec<Row> {
    page.lines()
        .filter_map(|line| {
            // `\|` is a `|` inside a cell (|h|²).
            let line = line.replace("\\|", "¦");
            let cells: Vec<&str> = line.trim().strip_prefix('|')?.split('|').collect();
            if cells.len() < 4 {
                return None;
            }
            let id = cells[0].trim();
            let numbered = !id.is_empty() && id.bytes().all(|b| b.is_ascii_digit());
            let extra = id.len() > 1
                && (id.starts_with('S') || id.starts_with('U'))
                && id[1..].bytes().all(|b| b.is_ascii_digit());
            if !numbered && !extra {
                return None;
            }
            let functions = cells[2]
                .split('`')
                .skip(1)
                .step_by(2)
                .filter(|s| s.starts_with("uavnes") && s.contains("::"))
                .map(str::to_string)
                .collect();
            Some(Row {
                id: id.to_string(),
                functions,
                not_coded: cells[2].contains("not coded"),
            })
        })
        .collect()
}

/// The source of `path`'s module and the function's name, or what is wrong with the path.
fn resolve(path: &str) -> Result<(String, String), String> {
    let segments: Vec<&str> = path.split("::").collect();
    let dir = CRATES
        .iter()
        .find(|(name, _)| *name == segments[0])
        .map(|(_, dir)| *dir)
        .ok_or_else(|| format!("{path}: unknown crate"))?;
    let rest = &segments[1..];
    let modules: Vec<&str> = rest[..rest.len() - 1]
        .iter()
        .copied()
        .take_while(|s| s.starts_with(|c: char| c.is_ascii_lowercase()))
        .collect();
    let item = &rest[modules.len()..];
    let src = workspace().join(dir).join("src");
    let file = if modules.is_empty() {
        src.join("lib.rs")
    } else {
        let stem = modules.join("/");
        let flat = src.join(format!("{stem}.rs"));
        if flat.exists() {
            flat
        } else {
            src.join(stem).join("mod.rs")
        }
    };
    let text = fs::read_to_string(&file).map_err(|e| format!("{path}: {}: {e}", file.display()))?;
    if item.len() == 2 {
        let ty = item[0];
        let defined = ["struct", "enum", "trait", "type"]
            .iter()
            .any(|kw| contains_word_pair(&text, kw, ty));
        let implemented = text
            .lines()
            .any(|l| l.trim_start().starts_with("impl") && has_word(l, ty));
        if !defined && !implemented {
            return Err(format!("{path}: no type {ty} in {}", file.display()));
        }
    } else if item.len() != 1 {
        return Err(format!(
            "{path}: not crate::module::fn or crate::module::Type::fn"
        ));
    }
    Ok((text, item[item.len() - 1].to_string()))
}

fn is_ident(c: char) -> bool {
    c.is_alphanumeric() || c == '_'
}

fn has_word(text: &str, word: &str) -> bool {
    text.match_indices(word).any(|(i, _)| {
        let before = text[..i].chars().next_back().is_none_or(|c| !is_ident(c));
        let after = text[i + word.len()..]
            .chars()
            .next()
            .is_none_or(|c| !is_ident(c));
        before && after
    })
}

fn contains_word_pair(text: &str, first: &str, second: &str) -> bool {
    text.lines().any(|l| {
        let words: Vec<&str> = l
            .split(|c: char| !is_ident(c))
            .filter(|w| !w.is_empty())
            .collect();
        words.windows(2).any(|w| w[0] == first && w[1] == second)
    })
}

/// The doc comments (`///` lines, attributes skipped) of every `fn name` in `text`; empty when
/// there is no such function.
fn doc_comments(text: &str, name: &str) -> Vec<String> {
    let lines: Vec<&str> = text.lines().collect();
    let mut out = Vec::new();
    for (i, line) in lines.iter().enumerate() {
        let Some(at) = line.find(&format!("fn {name}")) else {
            continue;
        };
        let next = line[at + 3 + name.len()..].chars().next();
        if !matches!(next, Some('(' | '<'))
            || (at > 0 && is_ident(line[..at].chars().next_back().unwrap()))
        {
            continue;
        }
        let mut doc = Vec::new();
        for prev in lines[..i].iter().rev() {
            let t = prev.trim_start();
            if t.starts_with("///") {
                doc.push(t.trim_start_matches('/'));
            } else if !t.starts_with("#[") {
                break;
            }
        }
        doc.reverse();
        out.push(doc.join(" "));
    }
    out
}

/// The equation numbers `text` cites as `eq. N`, `eqs. A–B`, `eqs. A, B and C`; a citation that
/// follows "et al." or "&" on its line is another paper's and is skipped.
fn citations(text: &str) -> Vec<u32> {
    let mut out = Vec::new();
    for line in text.lines() {
        let lower = line.to_lowercase();
        let mut from = 0;
        while let Some(at) = lower[from..].find("eq").map(|a| a + from) {
            from = at + 2;
            let rest = &lower[at + 2..];
            let rest = rest.strip_prefix('s').unwrap_or(rest);
            let Some(rest) = rest.strip_prefix('.') else {
                continue;
            };
            if at > 0 && is_ident(lower[..at].chars().next_back().unwrap()) {
                continue;
            }
            if lower[..at].contains("et al.") || lower[..at].contains('&') {
                continue;
            }
            out.extend(numbers(rest));
        }
    }
    out
}

/// The numbers and ranges at the start of `s`: " 8–12", " 2, 3 and 5".
fn numbers(s: &str) -> Vec<u32> {
    let mut out = Vec::new();
    let mut s = s.trim_start();
    loop {
        let digits: String = s.chars().take_while(char::is_ascii_digit).collect();
        let Ok(lo) = digits.parse::<u32>() else { break };
        s = &s[digits.len()..];
        let mut hi = lo;
        if let Some(r) = s.strip_prefix('–').or_else(|| s.strip_prefix('-')) {
            let d: String = r.chars().take_while(char::is_ascii_digit).collect();
            if let Ok(h) = d.parse::<u32>() {
                hi = h;
                s = &r[d.len()..];
            }
        }
        out.extend(lo..=hi);
        let t = s.trim_start();
        s = if let Some(r) = t.strip_prefix(',') {
            r.trim_start()
        } else if let Some(r) = t.strip_prefix("and ") {
            r.trim_start()
        } else {
            break;
        };
    }
    out
}

fn page() -> String {
    fs::read_to_string(workspace().join("docs/equations.md")).expect("docs/equations.md")
}

#[test]
fn the_parser_reads_citations_as_written() {
    assert_eq!(citations("rate (eq. 9)"), [9]);
    assert_eq!(citations("(eqs. 8–12)"), [8, 9, 10, 11, 12]);
    assert_eq!(citations("eqs. 2 and 22, Eq. 3"), [2, 22, 3]);
    assert_eq!(citations("Zeng et al. 2019, eq. 12"), Vec::<u32>::new());
    assert_eq!(citations("sequence 4, freq. 5"), Vec::<u32>::new());
}

#[test]
fn every_listed_function_exists_and_each_numbered_row_is_cited_where_it_is_coded() {
    let page = page();
    let rows = rows(&page);
    let numbered = rows.iter().filter(|r| r.id.parse::<u32>().is_ok()).count();
    assert_eq!(
        numbered, 28,
        "the paper numbers 28 equations; the page lists {numbered}"
    );
    let mut problems = Vec::new();
    for row in &rows {
        let mut docs = Vec::new();
        for path in &row.functions {
            match resolve(path) {
                Ok((text, name)) => {
                    let found = doc_comments(&text, &name);
                    if found.is_empty() {
                        problems.push(format!("{}: {path}: no fn {name}", row.id));
                    }
                    docs.extend(found);
                }
                Err(e) => problems.push(format!("{}: {e}", row.id)),
            }
        }
        if let Ok(n) = row.id.parse::<u32>()
            && !row.not_coded
            && !docs.iter().any(|d| citations(d).contains(&n))
        {
            // A row that is coded names its functions (an empty list is caught here too).
            problems.push(format!(
                "eq. {n}: no doc comment of {:?} cites it",
                row.functions
            ));
        }
    }
    assert!(
        problems.is_empty(),
        "docs/equations.md:\n{}",
        problems.join("\n")
    );
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in fs::read_dir(dir).unwrap().flatten() {
        let path = entry.path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

#[test]
fn every_equation_the_code_cites_is_one_the_page_lists() {
    let page = page();
    let listed: BTreeSet<u32> = rows(&page)
        .iter()
        .filter_map(|r| r.id.parse().ok())
        .collect();
    let mut files = Vec::new();
    for (_, dir) in CRATES {
        rust_files(&workspace().join(dir), &mut files);
    }
    assert!(files.len() > 50, "found only {} source files", files.len());
    let mut stray = Vec::new();
    for file in files {
        let text = fs::read_to_string(&file).unwrap();
        for (n, line) in text.lines().enumerate() {
            for eq in citations(line) {
                if !listed.contains(&eq) {
                    stray.push(format!("{}:{}: eq. {eq}", file.display(), n + 1));
                }
            }
        }
    }
    assert!(
        stray.is_empty(),
        "cited but not in docs/equations.md:\n{}",
        stray.join("\n")
    );
}
