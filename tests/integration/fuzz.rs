//! The fuzz targets' corpora (tests/fuzz/corpus/<target>/), replayed
//! through the same entry points the fuzzers drive (`ctaflow::fuzz`): no
//! input panics, and the seeds keep their verdicts: a file named `ok-*` is
//! accepted, `bad-*` refused with a message, `any-*` either way. Files the
//! fuzzers found (named by their hash) are replayed for panics only.

use std::path::Path;

#[test]
fn every_corpus_input_is_answered_and_the_seeds_keep_their_verdicts() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fuzz/corpus");
    let mut replayed = 0;
    for (name, target) in ctaflow::fuzz::TARGETS {
        let dir = root.join(name);
        let mut files: Vec<_> = std::fs::read_dir(&dir)
            .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
            .flatten()
            .map(|e| e.path())
            .collect();
        files.sort();
        assert!(
            files
                .iter()
                .any(|f| file_name(f).starts_with("ok-") || file_name(f).starts_with("any-")),
            "{name}: no seed"
        );
        for f in &files {
            let data = std::fs::read(f).unwrap();
            let outcome = std::panic::catch_unwind(|| target(&data))
                .unwrap_or_else(|_| panic!("{name}: {} panics", f.display()));
            let seed = file_name(f);
            if seed.starts_with("ok-") {
                assert!(outcome.is_ok(), "{name}/{seed}: refused: {outcome:?}");
            } else if seed.starts_with("bad-") {
                let message = outcome.expect_err(&format!("{name}/{seed}: accepted"));
                assert!(
                    message.len() > 10,
                    "{name}/{seed}: terse message {message:?}"
                );
            }
            replayed += 1;
        }
    }
    assert!(replayed >= 30, "only {replayed} inputs");
}

fn file_name(p: &Path) -> String {
    p.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}
