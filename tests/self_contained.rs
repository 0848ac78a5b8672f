//! The repository stands alone: no tracked file (`git ls-files`) points outside it. A user's clone has
//! nothing beside it and cannot see the project's tracker, so no file may name the design notes that
//! lived outside the repository (docs/design.md replaces them), a path into a sibling `shared`
//! directory, or an issue by its number. This file is the one exception: it holds the patterns.
use std::path::Path;
use std::process::Command;

/// The patterns a tracked file must not contain, each with why.
const FORBIDDEN: [(&str, &str); 2] =
    [("NOTES.md", "the design notes are docs/design.md"), ("../shared", "a clone has no ../shared beside it")];

/// Every `issue <number>` in `text` (case-insensitive; also `issues 3`, `issue #3`, `issue  3`), as
/// byte offsets.
fn issue_references(text: &str) -> Vec<usize> {
    let lower = text.to_ascii_lowercase();
    let b = lower.as_bytes();
    let mut hits = Vec::new();
    let mut from = 0;
    while let Some(i) = lower[from..].find("issue").map(|i| i + from) {
        let mut j = i + "issue".len();
        if b.get(j) == Some(&b's') {
            j += 1;
        }
        let spaces = j;
        while b.get(j).is_some_and(|c| *c == b' ' || *c == b'\t') {
            j += 1;
        }
        if b.get(j) == Some(&b'#') {
            j += 1;
        }
        let separated = j > spaces;
        if separated && b.get(j).is_some_and(u8::is_ascii_digit) {
            hits.push(i);
        }
        from = i + 1;
    }
    hits
}

fn line_of(text: &str, offset: usize) -> (usize, &str) {
    let n = text[..offset].matches('\n').count() + 1;
    let start = text[..offset].rfind('\n').map_or(0, |i| i + 1);
    let end = text[offset..].find('\n').map_or(text.len(), |i| offset + i);
    (n, &text[start..end])
}

#[test]
fn the_matcher_finds_issue_numbers_and_nothing_else() {
    assert_eq!(issue_references("see issue 11 and Issue #4, issues 2-3"), vec![4, 17, 27]);
    assert_eq!(issue_references("ISSUE\t7"), vec![0]);
    for clean in ["the issue's starting point", "issue7", "an issue: 3 of them", "reissued", "issue #x"] {
        assert!(issue_references(clean).is_empty(), "{clean}");
    }
}

#[test]
fn no_tracked_file_points_outside_the_repository() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let out = Command::new("git")
        .arg("-C")
        .arg(root)
        .args(["ls-files", "-z"])
        .output()
        .unwrap_or_else(|e| panic!("cannot run `git ls-files` in {} (git is needed): {e}", root.display()));
    assert!(
        out.status.success(),
        "`git ls-files` failed in {} (the test needs the git work tree): {}",
        root.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    let this = Path::new(file!());
    let files: Vec<&str> =
        std::str::from_utf8(&out.stdout).expect("UTF-8 paths").split('\0').filter(|p| !p.is_empty()).collect();
    assert!(files.len() > 100, "git ls-files listed only {} files", files.len());
    assert!(files.iter().any(|p| Path::new(p) == this), "{} is not tracked", this.display());

    let mut found = Vec::new();
    for path in files.iter().filter(|p| Path::new(p) != this) {
        let bytes = match std::fs::read(root.join(path)) {
            Ok(b) => b,
            // Deleted in the work tree but not yet in the index: nothing to check.
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => continue,
            Err(e) => panic!("cannot read {path}: {e}"),
        };
        let text = String::from_utf8_lossy(&bytes);
        for (pattern, why) in FORBIDDEN {
            for (offset, _) in text.match_indices(pattern) {
                let (n, line) = line_of(&text, offset);
                found.push(format!("{path}:{n}: `{pattern}` ({why}): {}", line.trim()));
            }
        }
        for offset in issue_references(&text) {
            let (n, line) = line_of(&text, offset);
            found.push(format!(
                "{path}:{n}: an issue number (the tracker is not part of the repository): {}",
                line.trim()
            ));
        }
    }
    assert!(found.is_empty(), "{} reference(s) to what a clone does not have:\n{}", found.len(), found.join("\n"));
}

/// The relative links `](target)` of a Markdown text (no URLs, no in-page anchors), without their
/// `#anchor`.
fn relative_links(text: &str) -> Vec<&str> {
    let mut out = Vec::new();
    let mut from = 0;
    while let Some(i) = text[from..].find("](").map(|i| i + from) {
        let rest = &text[i + 2..];
        let end = rest.find([')', ' ']).unwrap_or(rest.len());
        let target = rest[..end].split('#').next().unwrap_or("");
        if !target.is_empty() && !target.contains("://") && !target.starts_with("mailto:") {
            out.push(target);
        }
        from = i + 2;
    }
    out
}

/// The README and docs/ link only to files that exist: the reference moved into docs/, and a page
/// that moves again must take its links along.
#[test]
fn every_relative_link_of_the_documentation_resolves() {
    assert_eq!(
        relative_links("[a](docs/x.md#y) [b](https://e.org) [c](#z) [d](../README.md)"),
        ["docs/x.md", "../README.md"]
    );
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut pages = vec![root.join("README.md")];
    for e in std::fs::read_dir(root.join("docs")).expect("docs/") {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "md") {
            pages.push(p);
        }
    }
    assert!(pages.len() >= 8, "{pages:?}");
    let mut broken = Vec::new();
    for page in &pages {
        let text = std::fs::read_to_string(page).unwrap();
        for link in relative_links(&text) {
            if !page.parent().unwrap().join(link).exists() {
                broken.push(format!("{}: {link}", page.strip_prefix(root).unwrap().display()));
            }
        }
    }
    assert!(broken.is_empty(), "links to nothing: {broken:?}");
}
