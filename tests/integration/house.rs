//! The house rules a newcomer relies on, checked on the source itself.

use std::path::Path;
use std::process::Command;

use crate::support::peers::peer;

/// One-way roads: no module of src/ depends, through others, on itself.
#[test]
fn no_module_of_src_imports_itself_round_a_circle() {
    let Some(python) = peer("python3") else {
        return;
    };
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let out = Command::new(python)
        .arg(root.join("tests/tools/module_circles.py"))
        .arg(root.join("src"))
        .arg("-v")
        .output()
        .expect("the module graph script runs");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success() && text.contains("circles: 0"),
        "import circles in src/:\n{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// The check finds a circle where there is one: two files naming each
/// other, one through its parent's re-export.
#[test]
fn the_circle_check_finds_a_planted_circle() {
    let Some(python) = peer("python3") else {
        return;
    };
    let dir = tempfile::tempdir().expect("a temporary directory");
    let src = dir.path().join("src");
    std::fs::create_dir_all(src.join("room")).expect("src/room");
    let files = [
        ("lib.rs", "pub mod room;\n"),
        ("room/mod.rs", "mod a;\nmod b;\npub use b::B;\n"),
        ("room/a.rs", "use crate::room::B;\npub struct A(B);\n"),
        (
            "room/b.rs",
            "use super::a::A;\npub struct B(Option<Box<A>>);\n",
        ),
    ];
    for (name, text) in files {
        std::fs::write(src.join(name), text).expect("a planted file");
    }
    let out = Command::new(python)
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/tools/module_circles.py"))
        .arg(&src)
        .output()
        .expect("the module graph script runs");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(!out.status.success(), "{text}");
    assert!(
        text.contains("room::a room::b") && text.contains("circles: 1"),
        "{text}"
    );
}
