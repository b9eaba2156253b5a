//! docs/adding-an-algorithm.md names only files and items that exist: every backticked path
//! (`coord/src/coverage/yamauchi.rs`) is a file or folder of the repository, and every
//! backticked item path (`coord::coverage::node::CoverageNode`, `sim_host::SimulationSetup::for_algorithm`)
//! names a module file that declares (or re-exports) the item, with any further segment (a
//! variant, a method, a field) written in that file. The new algorithm the guide has the reader
//! write (`mine`) and the output directories (`runs/...`) are left out.
// Test code: a panic is how a test fails.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};

fn repository() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The text between single backticks, fences included as (skipped) multi-line spans.
fn backticked(text: &str) -> Vec<String> {
    text.split('`').skip(1).step_by(2).map(|span| span.trim_end_matches([',', '.', ':', ';']).to_owned()).collect()
}

/// The file of a module path's longest prefix that is a module, and the segments after it.
fn module_file(crate_dir: &Path, modules: &[&str]) -> Option<(PathBuf, usize)> {
    (0..=modules.len()).rev().find_map(|taken| {
        let base = modules[..taken].iter().fold(crate_dir.join("src"), |dir, m| dir.join(m));
        let candidates = if taken == 0 { vec![crate_dir.join("src/lib.rs")] } else { vec![base.with_extension("rs"), base.join("mod.rs")] };
        candidates.into_iter().find(|p| p.is_file()).map(|p| (p, taken))
    })
}

#[test]
fn the_algorithm_guide_names_only_what_exists() {
    let root = repository();
    let guide = std::fs::read_to_string(root.join("docs/adding-an-algorithm.md")).unwrap();
    let crates = [("coord", "coord"), ("sim_host", "sim-host"), ("wire", "wire"), ("world", "world"), ("orchestrator", "orchestrator")];
    let (mut paths, mut items) = (0, 0);
    for span in backticked(&guide) {
        if span.chars().any(char::is_whitespace) || span.to_lowercase().contains("mine") || span.starts_with("runs/") {
            continue;
        }
        if let Some((krate, rest)) = span.split_once("::") {
            let Some((_, dir)) = crates.iter().find(|(name, _)| *name == krate) else { continue };
            let segments: Vec<&str> = rest.split("::").collect();
            let (file, taken) = module_file(&root.join(dir), &segments).unwrap_or_else(|| panic!("`{span}`: no module file"));
            let text = std::fs::read_to_string(&file).unwrap();
            let item = segments.get(taken).unwrap_or_else(|| panic!("`{span}` names a module, not an item"));
            let declared =
                ["struct", "enum", "trait", "fn", "type", "const"].iter().any(|kind| text.contains(&format!("pub {kind} {item}")))
                    || text.lines().any(|line| line.trim_start().starts_with("pub use") && line.contains(item));
            assert!(declared, "`{span}`: {} declares no `{item}`", file.display());
            for further in &segments[taken + 1..] {
                assert!(text.contains(further), "`{span}`: {} has no `{further}`", file.display());
            }
            items += 1;
        } else if span.contains('/') && !span.contains('(') {
            assert!(root.join(&span).exists(), "`{span}` does not exist in the repository");
            paths += 1;
        }
    }
    // The check saw what the guide is made of (a guide without paths would pass vacuously).
    assert!(paths >= 15 && items >= 15, "only {paths} paths and {items} items found");
}
