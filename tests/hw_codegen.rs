//! The checked-in Verilog in `hdl/` is what `qekf::hw::generate_verilog` makes for W = 24,
//! every generated module passes `verilator --lint-only -Wall`, and yosys maps the lane's
//! multiplier onto DSP blocks.
//!
//! Regenerate `hdl/` with `QEKF_UPDATE_HDL=1 cargo test --test hw_codegen` (or the
//! `qekf codegen` command).

use std::path::Path;
use std::process::Command;

use qekf::hw::verify::{self, INSTALL_HINT};
use qekf::hw::{generate_verilog, write_verilog, HwConfig};

const HDL_WORD_BITS: u32 = 24;

#[test]
fn hdl_dir_is_up_to_date() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("hdl");
    let config = HwConfig::new(HDL_WORD_BITS);
    if std::env::var_os("QEKF_UPDATE_HDL").is_some() {
        write_verilog(&config, &dir).unwrap();
    }
    let files = generate_verilog(&config).unwrap();
    let hint = "regenerate with `QEKF_UPDATE_HDL=1 cargo test --test hw_codegen`";
    for (name, text) in &files {
        let on_disk = std::fs::read_to_string(dir.join(name))
            .unwrap_or_else(|e| panic!("hdl/{name}: {e}; {hint}"));
        assert!(
            on_disk == *text,
            "hdl/{name} is not what the generator makes; {hint}"
        );
    }
    for entry in std::fs::read_dir(&dir).unwrap() {
        let name = entry.unwrap().file_name().into_string().unwrap();
        let ours = ["qekf_mac_", "qekf_sqrt_", "qekf_recip_"].iter().any(|p| name.starts_with(p));
        if ours && name.ends_with(".v") {
            assert!(
                files.iter().any(|(n, _)| *n == name),
                "hdl/{name} is stale (no longer generated); delete it"
            );
        }
    }
}

/// Every module file alone (sub-modules as their own top) and every top with its hierarchy.
#[test]
fn every_generated_module_is_lint_clean() {
    for w in qekf::hw::SUPPORTED_WORD_BITS {
        let files = generate_verilog(&HwConfig::new(w)).unwrap();
        for (name, _) in &files {
            let module = name.trim_end_matches(".v");
            // The module and the files it instantiates (its name is their prefix).
            let needed: Vec<_> = files
                .iter()
                .filter(|(n, _)| n.starts_with(module))
                .cloned()
                .collect();
            let dir = tempfile::tempdir().unwrap();
            if let Err(e) = verify::lint(&needed, module, dir.path()) {
                panic!("verilator --lint-only -Wall on {module}: {e}");
            }
        }
    }
}

/// yosys (`synth_xilinx`, `synth_ecp5`) packs the 24 x 24 product with its operand and product
/// registers into DSP blocks, and the whole lane synthesizes.
#[test]
fn yosys_maps_the_multiplier_to_dsp_blocks() {
    let files = generate_verilog(&HwConfig::new(HDL_WORD_BITS)).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let mut paths = Vec::new();
    for (name, text) in files.iter().filter(|(n, _)| n.starts_with("qekf_mac_")) {
        std::fs::write(dir.path().join(name), text).unwrap();
        paths.push(name.clone());
    }
    for (synth, dsp) in [
        ("synth_xilinx -family xc7", "DSP48E1"),
        ("synth_ecp5", "MULT18X18D"),
    ] {
        let script = format!(
            "read_verilog {}; {synth} -top qekf_mac_w24; stat",
            paths.join(" ")
        );
        let out = Command::new("yosys")
            .arg("-p")
            .arg(&script)
            .current_dir(dir.path())
            .output();
        let out = match out {
            Ok(o) => o,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                panic!("`yosys` is not installed; install the HDL tools with: {INSTALL_HINT}")
            }
            Err(e) => panic!("yosys: {e}"),
        };
        let text = String::from_utf8_lossy(&out.stdout).to_string()
            + &String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "yosys {synth} failed:\n{text}");
        let count: usize = text
            .lines()
            .filter(|l| l.trim_start().starts_with(dsp))
            .filter_map(|l| l.split_whitespace().last()?.parse().ok())
            .max()
            .unwrap_or(0);
        assert!(count > 0, "yosys {synth}: no {dsp} in the lane:\n{text}");
    }
}
