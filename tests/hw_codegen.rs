//! Every generated datapath module passes `verilator --lint-only -Wall`, and yosys maps the
//! lane's multiplier onto DSP blocks. (That `hdl/` is what the generators make, these blocks
//! included, is tests/codegen.rs.)

use std::process::Command;

use qekf::hw::verify::{self, INSTALL_HINT};
use qekf::hw::{generate_verilog, HwConfig};

const HDL_WORD_BITS: u32 = 24;

/// Every module file alone (sub-modules as their own top) and every top with its hierarchy.
#[test]
fn every_generated_module_is_lint_clean() {
    for w in qekf::hw::SUPPORTED_WORD_BITS {
        let files = generate_verilog(&HwConfig::new(w)).unwrap();
        for (name, _) in &files {
            let module = name.trim_end_matches(".v");
            // The module and the files it instantiates (its name is their prefix).
            let needed: Vec<_> = files.iter().filter(|(n, _)| n.starts_with(module)).cloned().collect();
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
    for (synth, dsp) in [("synth_xilinx -family xc7", "DSP48E1"), ("synth_ecp5", "MULT18X18D")] {
        let script = format!("read_verilog {}; {synth} -top qekf_mac_w24; stat", paths.join(" "));
        let out = Command::new("yosys").arg("-p").arg(&script).current_dir(dir.path()).output();
        let out = match out {
            Ok(o) => o,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                panic!("`yosys` is not installed; install the HDL tools with: {INSTALL_HINT}")
            }
            Err(e) => panic!("yosys: {e}"),
        };
        let text = String::from_utf8_lossy(&out.stdout).to_string() + &String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "yosys {synth} failed:\n{text}");
        let count: usize =
            text.lines().filter(|l| l.trim_start().starts_with(dsp)).filter_map(|l| l.split_whitespace().last()?.parse().ok()).max().unwrap_or(0);
        assert!(count > 0, "yosys {synth}: no {dsp} in the lane:\n{text}");
    }
}
