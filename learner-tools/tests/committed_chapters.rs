//! Every committed results chapter follows from its committed raw data: for each grid in
//! `studies/` with a chapter in `docs/results/`, the chapter, its figures and its raw files are
//! written again from that raw data alone (no run directory), and every file comes out byte for
//! byte as committed.

use std::path::{Path, PathBuf};

use learner_tools::study::{grid::Grid, plan, write_chapter, Assets};

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("the crate lies in the workspace")
        .to_path_buf()
}

/// Every file under `dir`, relative to it, sorted.
fn files(dir: &Path) -> Vec<PathBuf> {
    let mut found = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(next) = stack.pop() {
        for entry in std::fs::read_dir(&next).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else {
                found.push(path.strip_prefix(dir).unwrap().to_path_buf());
            }
        }
    }
    found.sort();
    found
}

fn copy_tree(from: &Path, to: &Path) {
    for file in files(from) {
        let target = to.join(&file);
        std::fs::create_dir_all(target.parent().unwrap()).unwrap();
        std::fs::copy(from.join(&file), target).unwrap();
    }
}

#[test]
fn every_committed_chapter_is_rewritten_byte_for_byte_from_its_raw_data() {
    let root = workspace();
    let results = root.join("docs/results");
    let mut checked = Vec::new();
    let mut grids: Vec<PathBuf> = std::fs::read_dir(root.join("studies"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    grids.sort();
    for path in grids {
        let name = path.file_stem().unwrap().to_string_lossy().into_owned();
        if !results.join(format!("{name}.md")).exists() {
            continue;
        }
        // Named as the chapter's command names it, from the workspace root.
        let relative = Path::new("studies").join(path.file_name().unwrap());
        let grid = Grid::parse(&std::fs::read_to_string(&path).unwrap(), &relative).unwrap();
        let scratch = tempfile::tempdir().unwrap();
        let out = scratch.path().join("out");
        copy_tree(
            &results.join(&name).join("raw"),
            &out.join(&name).join("raw"),
        );
        // A runs directory that does not exist: the chapter comes from the raw data alone.
        let runs = plan(&grid, &scratch.path().join("no-runs").join(&name)).unwrap();
        let command = format!("learner study {}", relative.display());
        write_chapter(&grid, &runs, &command, &Assets::new(&out, &name))
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        let mut committed = vec![PathBuf::from(format!("{name}.md"))];
        committed.extend(
            files(&results.join(&name))
                .into_iter()
                .map(|f| Path::new(&name).join(f)),
        );
        committed.sort();
        let written = files(&out);
        assert_eq!(
            written, committed,
            "{name}: the files written are not the files committed"
        );
        for file in &written {
            assert!(
                std::fs::read(out.join(file)).unwrap()
                    == std::fs::read(results.join(file)).unwrap(),
                "{}: written again from its raw data, it differs from the committed file",
                file.display()
            );
        }
        checked.push(name);
    }
    assert!(!checked.is_empty(), "no committed chapter was checked");
}
