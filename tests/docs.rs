//! The docs' links lead somewhere: every relative link in the README, the changelog and
//! `docs/*.md` names a file or folder that exists, and a `#anchor` into a Markdown file names
//! one of its headings, by the slugs GitHub gives headings.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The docs whose links are checked: the README, the changelog and every `docs/*.md`.
fn docs() -> Vec<PathBuf> {
    let mut files = vec![root().join("README.md"), root().join("CHANGELOG.md")];
    let mut more: Vec<PathBuf> = std::fs::read_dir(root().join("docs"))
        .expect("the repository has a docs/ folder")
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "md"))
        .collect();
    more.sort();
    assert!(!more.is_empty(), "docs/ has no Markdown files");
    files.extend(more);
    files
}

/// The text outside fenced code blocks, line by line (a fenced line becomes empty, so line
/// numbers stay right).
fn prose(text: &str) -> Vec<&str> {
    let mut fence: Option<&str> = None;
    text.lines()
        .map(|line| {
            let trimmed = line.trim_start();
            let marker = ["```", "~~~"].into_iter().find(|m| trimmed.starts_with(m));
            match (fence, marker) {
                (None, Some(m)) => {
                    fence = Some(m);
                    ""
                }
                (Some(f), Some(m)) if f == m => {
                    fence = None;
                    ""
                }
                (Some(_), _) => "",
                (None, None) => line,
            }
        })
        .collect()
}

/// A line with its inline code spans blanked out, so `[x](y)` inside backticks is no link.
fn without_code(line: &str) -> String {
    let mut out = String::with_capacity(line.len());
    let mut in_code = false;
    for c in line.chars() {
        if c == '`' {
            in_code = !in_code;
            out.push(' ');
        } else if in_code {
            out.push(' ');
        } else {
            out.push(c);
        }
    }
    out
}

/// The slug GitHub gives a heading: lower case, only letters, digits, spaces, `-` and `_`
/// kept, spaces turned into `-`.
fn slug(heading: &str) -> String {
    heading
        .to_lowercase()
        .chars()
        .filter(|c| c.is_alphanumeric() || *c == ' ' || *c == '-' || *c == '_')
        .map(|c| if c == ' ' { '-' } else { c })
        .collect()
}

/// The anchors of a Markdown text's headings; a repeated slug gets `-1`, `-2`, … as on GitHub.
fn anchors(text: &str) -> Vec<String> {
    let mut seen: HashMap<String, usize> = HashMap::new();
    let mut out = Vec::new();
    for line in prose(text) {
        let hashes = line.chars().take_while(|c| *c == '#').count();
        if !(1..=6).contains(&hashes) || !line[hashes..].starts_with(' ') {
            continue;
        }
        let title = line[hashes..].trim().trim_end_matches('#').trim();
        // A link in a heading counts by its text.
        let title = title.replace("](", "\u{0}");
        let title: String = title
            .split('\u{0}')
            .enumerate()
            .map(|(i, part)| {
                if i == 0 {
                    part.to_string()
                } else {
                    part.split_once(')')
                        .map_or(part, |(_, rest)| rest)
                        .to_string()
                }
            })
            .collect();
        let base = slug(&title);
        let n = seen.entry(base.clone()).or_insert(0);
        out.push(if *n == 0 {
            base.clone()
        } else {
            format!("{base}-{n}")
        });
        *n += 1;
    }
    out
}

/// Every inline link target in a Markdown text, with its line number (from 1).
fn links(text: &str) -> Vec<(usize, String)> {
    let mut out = Vec::new();
    for (n, line) in prose(text).into_iter().enumerate() {
        let line = without_code(line);
        let mut rest = line.as_str();
        while let Some(at) = rest.find("](") {
            let after = &rest[at + 2..];
            let Some(end) = after.find(')') else { break };
            let target = after[..end].trim();
            // `<path>` and a `"title"` after the path are allowed.
            let target = target.split_whitespace().next().unwrap_or_default();
            let target = target.trim_start_matches('<').trim_end_matches('>');
            out.push((n + 1, target.to_string()));
            rest = &after[end..];
        }
    }
    out
}

/// What is wrong with the links of the file at `path`, whose text is `text`.
fn dead_links(path: &Path, text: &str) -> Vec<String> {
    let mut wrong = Vec::new();
    let dir = path.parent().unwrap();
    for (line, target) in links(text) {
        let at = format!("{}:{line}: {target}", path.display());
        if target.is_empty() {
            wrong.push(format!("{at}: an empty link"));
            continue;
        }
        if target.contains("://") || target.starts_with("mailto:") {
            continue;
        }
        let (file, anchor) = match target.split_once('#') {
            Some((file, anchor)) => (file, Some(anchor)),
            None => (target.as_str(), None),
        };
        let file = if file.is_empty() {
            path.to_path_buf()
        } else {
            dir.join(file)
        };
        if !file.exists() {
            wrong.push(format!("{at}: no such file"));
            continue;
        }
        let Some(anchor) = anchor else { continue };
        if file.extension().is_none_or(|e| e != "md") {
            continue;
        }
        let linked = if file == path {
            text.to_string()
        } else {
            std::fs::read_to_string(&file).unwrap()
        };
        if !anchors(&linked).iter().any(|a| a == anchor) {
            wrong.push(format!("{at}: no heading with that anchor"));
        }
    }
    wrong
}

#[test]
fn every_relative_link_in_the_docs_leads_somewhere() {
    let mut wrong = Vec::new();
    let mut count = 0;
    for file in docs() {
        let text = std::fs::read_to_string(&file).unwrap();
        count += links(&text).len();
        wrong.extend(dead_links(&file, &text));
    }
    assert!(
        count > 20,
        "only {count} links found: is the parser reading the docs?"
    );
    assert!(wrong.is_empty(), "dead links:\n{}", wrong.join("\n"));
}

#[test]
fn the_readme_maps_every_doc() {
    let readme = std::fs::read_to_string(root().join("README.md")).unwrap();
    let linked: Vec<String> = links(&readme).into_iter().map(|(_, t)| t).collect();
    for file in docs().into_iter().skip(2) {
        let name = format!("docs/{}", file.file_name().unwrap().to_string_lossy());
        assert!(
            linked.iter().any(|t| t == &name),
            "the README's map of the docs does not link {name}"
        );
    }
}

#[test]
fn a_dead_link_or_a_missing_heading_is_found() {
    let readme = root().join("README.md");
    let text = "# Title\n\n## A heading, with `code`\n\nSee [gone](docs/gone.md), \
                [here](#a-heading-with-code), [there](#nowhere),\n\
                [tasks](docs/tasks.md#no-such-heading), [web](https://example.org/x)\n\
                and `[not a link](nowhere.md)`.\n\n```\n[in a block](nowhere.md)\n```\n";
    let wrong = dead_links(&readme, text);
    assert_eq!(wrong.len(), 3, "{wrong:#?}");
    assert!(
        wrong[0].contains("docs/gone.md: no such file"),
        "{}",
        wrong[0]
    );
    assert!(wrong[1].contains("#nowhere: no heading"), "{}", wrong[1]);
    assert!(
        wrong[2].contains("#no-such-heading: no heading"),
        "{}",
        wrong[2]
    );
}

#[test]
fn slugs_follow_githubs_rules() {
    let text = "# Simulated study (`lams bench`)\n## Profiles: lams and the published system\n\
                ### The method's numbers\n## Shadow mode (`lams run --shadow`, `lams shadow`)\n\
                ## Example\n## Example\n```\n# not a heading\n```\n#not one either\n";
    assert_eq!(
        anchors(text),
        [
            "simulated-study-lams-bench",
            "profiles-lams-and-the-published-system",
            "the-methods-numbers",
            "shadow-mode-lams-run---shadow-lams-shadow",
            "example",
            "example-1",
        ]
    );
}
