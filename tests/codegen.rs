//! `hdl/` is exactly what `qekf codegen` writes (plus its README): no stale, missing or edited
//! file. Regenerate with `cargo run --release -- codegen`.

use std::collections::BTreeSet;
use std::path::Path;

#[test]
fn hdl_is_what_qekf_codegen_writes() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("hdl");
    let files = qekf::codegen::generate(qekf::hw::coproc::DEFAULT_WORD_BITS, 1).unwrap();
    let hint = "regenerate with `cargo run --release -- codegen`";
    for (name, text) in &files {
        let on_disk = std::fs::read_to_string(dir.join(name)).unwrap_or_else(|e| panic!("hdl/{name}: {e}; {hint}"));
        assert!(on_disk == *text, "hdl/{name} differs from the generator; {hint}");
    }
    let generated: BTreeSet<String> = files.iter().map(|(n, _)| n.clone()).collect();
    for entry in std::fs::read_dir(&dir).unwrap() {
        let name = entry.unwrap().file_name().into_string().unwrap();
        assert!(name == "README.md" || generated.contains(&name), "hdl/{name} is not generated (stale?); {hint}");
    }
    assert!(generated.contains("qekf_regs.h") && generated.contains("REGISTERS.md"));
}
