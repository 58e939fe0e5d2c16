//! The C side of the coprocessor (issue #13, item 4): the generated header `hdl/qekf_regs.h`
//! and the CMSIS-SVD file `hdl/qekf_coproc.svd` agree with `qekf_core::regmap`,
//! `qekf_core::memmap` and the plan `hdl/` is built for; the header's window is what the
//! generated slave decodes. (tests/codegen.rs proves the files on disk are the generator's.)

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use qekf::hw::coproc::DEFAULT_WORD_BITS;
use qekf_core::memmap::{MemMap, Order, HOST_BUFFERS};
use qekf_core::program::{Buf, A_STRUCTURE, H_STRUCTURE, N_MEAS, N_STATE};
use qekf_core::qformat::Rounding;
use qekf_core::regmap::{self, Access, APERTURE_BYTES, BASE_PLACEHOLDER, MEM, REGISTERS};

fn hdl(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("hdl").join(name)
}

fn read(name: &str) -> String {
    std::fs::read_to_string(hdl(name)).unwrap_or_else(|e| panic!("hdl/{name}: {e}"))
}

/// Object-like `#define NAME VALUE` lines (function-like macros are left to the C program of
/// `header_macros_address_what_memmap_does`).
fn defines(header: &str) -> BTreeMap<String, String> {
    let mut m = BTreeMap::new();
    for l in header.lines() {
        let Some(rest) = l.strip_prefix("#define ") else { continue };
        let (name, value) = rest.split_once(' ').unwrap_or((rest, ""));
        if name.contains('(') || name == "QEKF_REGMAP_H" {
            continue;
        }
        assert!(m.insert(name.to_string(), value.trim().to_string()).is_none(), "{name} defined twice");
    }
    m
}

/// A C integer constant (`0x1Fu`, `12u`, `-5`) or a brace list of them.
fn values(v: &str) -> Vec<i64> {
    let one = |t: &str| -> i64 {
        let t = t.trim().trim_end_matches('u');
        match t.strip_prefix("0x") {
            Some(h) => i64::from_str_radix(h, 16).unwrap_or_else(|e| panic!("{t}: {e}")),
            None => t.parse().unwrap_or_else(|e| panic!("{t}: {e}")),
        }
    };
    match v.strip_prefix('{').and_then(|v| v.strip_suffix('}')) {
        Some(list) => list.split(',').map(one).collect(),
        None => vec![one(v)],
    }
}

/// Every object-like define the header must have, from the Rust sources of truth.
fn expected_defines() -> BTreeMap<String, Vec<i64>> {
    let build = qekf::hw::coproc::build(DEFAULT_WORD_BITS, 1);
    let plan = qekf::codegen::plan(DEFAULT_WORD_BITS).unwrap().words();
    let map = MemMap::new();
    let mut e: BTreeMap<String, Vec<i64>> = BTreeMap::new();
    let mut put = |n: String, v: Vec<i64>| assert!(e.insert(n, v).is_none());
    put("QEKF_APERTURE_BYTES".into(), vec![APERTURE_BYTES as i64]);
    put("QEKF_BASE_PLACEHOLDER".into(), vec![BASE_PLACEHOLDER as i64]);
    put("QEKF_WORD_BITS".into(), vec![build.word_bits as i64]);
    for r in REGISTERS {
        put(format!("QEKF_{}_OFFSET", r.name), vec![r.offset as i64]);
        put(format!("QEKF_{}_RESET", r.name), vec![r.reset_value(&build) as i64]);
        for f in r.fields {
            put(format!("QEKF_{}_{}_SHIFT", r.name, f.name), vec![f.lsb as i64]);
            put(format!("QEKF_{}_{}_WIDTH", r.name, f.name), vec![f.width as i64]);
            put(format!("QEKF_{}_{}_MASK", r.name, f.name), vec![f.mask() as i64]);
            for v in f.values {
                put(format!("QEKF_{}_{}_{}", r.name, f.name, v.name), vec![v.value as i64]);
            }
        }
    }
    put("QEKF_MEM_OFFSET".into(), vec![MEM.offset as i64]);
    put("QEKF_MEM_MAX_WORDS".into(), vec![MEM.max_words as i64]);
    put("QEKF_MEM_WORDS".into(), vec![build.mem_words as i64]);
    put("QEKF_N_STATE".into(), vec![N_STATE as i64]);
    put("QEKF_N_MEAS".into(), vec![N_MEAS as i64]);
    put("QEKF_MEM_USED_WORDS".into(), vec![map.words as i64]);
    for h in HOST_BUFFERS {
        let f = plan.format(h.buf);
        put(format!("QEKF_MEM_{}_BASE", h.name), vec![map.base[h.buf as usize] as i64]);
        put(format!("QEKF_MEM_{}_LEN", h.name), vec![map.len[h.buf as usize] as i64]);
        put(format!("QEKF_MEM_{}_WORD_BITS", h.name), vec![f.word_bits as i64]);
        put(format!("QEKF_MEM_{}_FRAC_BITS", h.name), vec![f.frac_bits as i64]);
        if h.buf == Buf::H {
            let c = plan.format(Buf::HCam);
            put("QEKF_MEM_H_IMU_ROWS".into(), vec![qekf_core::program::IMU_MEAS_ROWS as i64]);
            put("QEKF_MEM_H_CAM_WORD_BITS".into(), vec![c.word_bits as i64]);
            put("QEKF_MEM_H_CAM_FRAC_BITS".into(), vec![c.frac_bits as i64]);
        }
        let s: Option<&[&[usize]]> = match h.order {
            Order::AStructure => Some(&A_STRUCTURE),
            Order::HStructure => Some(&H_STRUCTURE),
            _ => None,
        };
        if let Some(s) = s {
            let pairs: Vec<(i64, i64)> = s.iter().enumerate().flat_map(|(i, c)| c.iter().map(move |&j| (i as i64, j as i64))).collect();
            put(format!("QEKF_MEM_{}_ROW_INIT", h.name), pairs.iter().map(|p| p.0).collect());
            put(format!("QEKF_MEM_{}_COL_INIT", h.name), pairs.iter().map(|p| p.1).collect());
        }
    }
    put("QEKF_PLAN_STATE_EXP_INIT".into(), plan.state_exp.iter().map(|&x| x as i64).collect());
    put("QEKF_PLAN_WHITEN".into(), vec![plan.whiten as i64]);
    put("QEKF_PLAN_MEAS_EXP_INIT".into(), plan.meas_exp.iter().map(|&x| x as i64).collect());
    put("QEKF_PLAN_ROUND_NEAREST".into(), vec![matches!(plan.rounding, Rounding::Nearest) as i64]);
    e
}

#[test]
fn header_window_is_what_the_slave_decodes() {
    // The slave's decoder constant in the generated Verilog: the last mapped byte of the window.
    let v = read(&format!("{}_slave.v", qekf::hw::coproc::top_module_name(DEFAULT_WORD_BITS, 1)));
    let bits = |name: &str| -> u64 {
        let line = v
            .lines()
            .find(|l| l.trim_start().starts_with(&format!("localparam  {name} = ")))
            .unwrap_or_else(|| panic!("no localparam {name} in the slave"));
        let lit = line.split('=').nth(1).unwrap().trim().trim_end_matches(';');
        let (_, b) = lit.split_once("'b").unwrap_or_else(|| panic!("{lit}: not a binary literal"));
        u64::from_str_radix(b, 2).unwrap()
    };
    let (first, last) = (bits("mem_first"), bits("mem_last"));
    assert_eq!(first, MEM.offset as u64);
    let decoded = (last - first) / 4 + 1;
    let d = defines(&read("qekf_regs.h"));
    assert_eq!(values(&d["QEKF_MEM_WORDS"]), vec![decoded as i64], "the header's window is not what the slave decodes");
    assert_eq!(decoded, MemMap::new().words as u64);
    assert!(decoded < MEM.max_words as u64, "the window bound, not the build's size");
    let md = read("REGISTERS.md");
    assert!(md.contains(&format!("i < {decoded}. |")), "REGISTERS.md does not give the build's window");
    assert!(!md.contains("i < 4096"));
}

#[test]
fn every_header_define_agrees_with_regmap_memmap_and_the_plan() {
    let got = defines(&read("qekf_regs.h"));
    let want = expected_defines();
    for (name, v) in &got {
        let w = want.get(name).unwrap_or_else(|| panic!("{name} is in the header but not in the Rust map"));
        assert_eq!(&values(v), w, "{name}");
    }
    for name in want.keys() {
        assert!(got.contains_key(name), "{name} is missing from the header");
    }
    // The gate's controls, named.
    for n in ["QEKF_CTRL_GATE_EN_MASK", "QEKF_CTRL_RESUME_MASK", "QEKF_STATUS_PAUSED_MASK", "QEKF_MEM_S_BASE", "QEKF_MEM_S_FRAC_BITS"] {
        assert!(got.contains_key(n), "{n}");
    }
    assert_eq!(values(&got["QEKF_CTRL_GATE_EN_MASK"]), vec![regmap::CTRL_GATE_EN.mask() as i64]);
    assert_eq!(values(&got["QEKF_STATUS_PAUSED_MASK"]), vec![regmap::STATUS_PAUSED.mask() as i64]);
}

/// The function-like macros and the structure lists address what `MemMap` addresses: a C
/// program built with the host compiler prints, per element of every host buffer, the word the
/// header's macros give it.
#[test]
fn header_macros_address_what_memmap_does() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = String::from("#include <stdio.h>\n#include \"qekf_regs.h\"\nint main(void) {\n");
    c += "  static const unsigned a_row[] = QEKF_MEM_A_ROW_INIT, a_col[] = QEKF_MEM_A_COL_INIT;\n";
    c += "  static const unsigned h_row[] = QEKF_MEM_H_ROW_INIT, h_col[] = QEKF_MEM_H_COL_INIT;\n";
    c += "  unsigned i, j;\n";
    c += "  if (sizeof a_row / sizeof a_row[0] != QEKF_MEM_A_LEN || sizeof h_row / sizeof h_row[0] != QEKF_MEM_H_LEN) return 1;\n";
    c += "  for (i = 0; i < QEKF_MEM_A_LEN; i++) printf(\"A %u %u %u\\n\", a_row[i], a_col[i], QEKF_MEM_WORD_OFFSET(QEKF_MEM_A_BASE + i));\n";
    c += "  for (i = 0; i < QEKF_MEM_H_LEN; i++) printf(\"H %u %u %u\\n\", h_row[i], h_col[i], QEKF_MEM_WORD_OFFSET(QEKF_MEM_H_BASE + i));\n";
    for (n, len) in [("Q", "QEKF_N_STATE"), ("DX", "QEKF_N_STATE"), ("R", "QEKF_N_MEAS"), ("NU", "QEKF_N_MEAS")] {
        c += &format!("  for (i = 0; i < {len}; i++) printf(\"{n} %u 0 %u\\n\", i, QEKF_MEM_WORD_OFFSET(QEKF_MEM_{n}_BASE + i));\n");
    }
    c += "  for (i = 0; i < QEKF_N_STATE; i++) for (j = 0; j <= i; j++) printf(\"P %u %u %u\\n\", i, j, QEKF_MEM_WORD_OFFSET(QEKF_MEM_P_BASE + QEKF_MEM_TRI(i, j)));\n";
    c += "  for (i = 0; i < QEKF_N_MEAS; i++) for (j = 0; j <= i; j++) printf(\"S %u %u %u\\n\", i, j, QEKF_MEM_WORD_OFFSET(QEKF_MEM_S_BASE + QEKF_MEM_TRI(i, j)));\n";
    c += "  for (i = 0; i < QEKF_N_STATE; i++) for (j = 0; j < QEKF_N_MEAS; j++) printf(\"M %u %u %u\\n\", i, j, QEKF_MEM_WORD_OFFSET(QEKF_MEM_M_BASE + QEKF_MEM_M_INDEX(i, j)));\n";
    c += "  return 0;\n}\n";
    std::fs::write(dir.path().join("main.c"), c).unwrap();
    let cc = std::process::Command::new("cc")
        .args(["-std=c11", "-Wall", "-Wextra", "-Werror", "-pedantic", "-I"])
        .arg(hdl(""))
        .args(["main.c", "-o", "main"])
        .current_dir(dir.path())
        .output()
        .unwrap_or_else(|e| panic!("a C compiler (`cc`) is required for this test, not skipped: {e}"));
    assert!(cc.status.success(), "cc:\n{}", String::from_utf8_lossy(&cc.stderr));
    let out = std::process::Command::new(dir.path().join("main")).output().unwrap();
    assert!(out.status.success(), "the structure lists do not have the buffers' lengths");
    let map = MemMap::new();
    let mut seen = BTreeMap::new();
    for l in String::from_utf8(out.stdout).unwrap().lines() {
        let mut t = l.split(' ');
        let b = t.next().unwrap();
        let [i, j, off]: [u32; 3] = std::array::from_fn(|_| t.next().unwrap().parse().unwrap());
        let (i, j) = (i as usize, j as usize);
        let addr = match b {
            "A" => map.a(i, j).unwrap_or_else(|| panic!("A({i},{j}) not in the structure")),
            "H" => map.h(i, j).unwrap_or_else(|| panic!("H({i},{j}) not in the structure")),
            "Q" => map.vec(Buf::Q, i),
            "DX" => map.vec(Buf::Dx, i),
            "R" => map.vec(Buf::R, i),
            "NU" => map.vec(Buf::Nu, i),
            "P" => map.p(i, j),
            "S" => map.s(i, j),
            "M" => map.m(i, j),
            _ => unreachable!(),
        };
        assert_eq!(off, MEM.word_offset(addr as u32), "{l}");
        *seen.entry(b.to_string()).or_insert(0usize) += 1;
    }
    for h in HOST_BUFFERS {
        assert_eq!(seen.get(h.name).copied(), Some(map.len[h.buf as usize]), "{}", h.name);
    }
}

fn svd_access(a: Access) -> svd_parser::svd::Access {
    use svd_parser::svd::Access as S;
    match a {
        Access::Ro => S::ReadOnly,
        Access::Rw | Access::W1c => S::ReadWrite,
        Access::Wo => S::WriteOnly,
    }
}

#[test]
fn svd_parses_and_agrees_with_the_register_map() {
    use svd_parser::svd::{AddressBlockUsage, ModifiedWriteValues, Register};
    let text = read("qekf_coproc.svd");
    let cfg = svd_parser::Config::default().validate_level(svd_parser::ValidateLevel::Strict);
    let dev = svd_parser::parse_with_config(&text, &cfg).unwrap_or_else(|e| panic!("svd-parser rejects hdl/qekf_coproc.svd: {e:#}"));
    let build = qekf::hw::coproc::build(DEFAULT_WORD_BITS, 1);
    assert_eq!(dev.peripherals.len(), 1);
    let p = &dev.peripherals[0];
    assert_eq!(p.name, "QEKF");
    assert_eq!(p.base_address, BASE_PLACEHOLDER as u64);
    let blocks = p.address_block.as_ref().expect("address blocks");
    let win = blocks.iter().find(|b| b.usage == AddressBlockUsage::Buffer).expect("the window's address block");
    assert_eq!((win.offset, win.size), (MEM.offset, 4 * build.mem_words));
    let regs: Vec<&Register> = p.registers().collect();
    assert_eq!(regs.len(), REGISTERS.len() + 1, "every register and the window array, nothing else");
    for r in REGISTERS {
        let s = regs.iter().find(|s| s.name == r.name).unwrap_or_else(|| panic!("{} missing from the SVD", r.name));
        assert!(matches!(s, Register::Single(_)), "{}", r.name);
        assert_eq!(s.address_offset, r.offset, "{}", r.name);
        assert_eq!(s.properties.size, Some(32), "{}", r.name);
        assert_eq!(s.properties.access, Some(svd_access(r.access)), "{}", r.name);
        assert_eq!(s.properties.reset_value, Some(r.reset_value(&build) as u64), "{}", r.name);
        let fields = s.fields.as_ref().unwrap_or_else(|| panic!("{}: no fields", r.name));
        assert_eq!(fields.len(), r.fields.len(), "{}", r.name);
        for (f, sf) in r.fields.iter().zip(fields) {
            let what = format!("{}.{}", r.name, f.name);
            assert_eq!(sf.name, f.name, "{what}");
            assert_eq!((sf.bit_range.offset, sf.bit_range.width), (f.lsb, f.width), "{what}");
            assert_eq!(sf.access, Some(svd_access(f.access)), "{what}");
            let w1c = sf.modified_write_values == Some(ModifiedWriteValues::OneToClear);
            assert_eq!(w1c, f.access == Access::W1c, "{what}: oneToClear");
            let named: Vec<(String, u64)> =
                sf.enumerated_values.iter().flat_map(|e| e.values.iter().map(|v| (v.name.clone(), v.value.unwrap()))).collect();
            let want: Vec<(String, u64)> = f.values.iter().map(|v| (v.name.to_string(), v.value as u64)).collect();
            assert_eq!(named, want, "{what}");
        }
    }
    let mem = regs.iter().find(|s| s.name == "MEM[%s]").expect("the window as a register array");
    match mem {
        Register::Array(info, dim) => {
            assert_eq!(info.address_offset, MEM.offset);
            assert_eq!((dim.dim, dim.dim_increment), (build.mem_words, 4));
        }
        Register::Single(_) => panic!("MEM is not an array"),
    }
}

/// The example C driver (sim/c-driver: hdl/qekf_regs.h only) compiles and links for the
/// Cortex-M3 with `-Wall -Wextra -Werror`: an ELF whose vector table starts with the stack top
/// and the reset handler. (It is not run: nothing bridges it to a simulated coprocessor yet.)
#[test]
fn c_example_driver_builds_for_cortex_m3() {
    let dir = tempfile::tempdir().unwrap();
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("sim/c-driver");
    let out = std::process::Command::new("make")
        .arg("-C")
        .arg(&src)
        .arg(format!("BUILD={}", dir.path().display()))
        .output()
        .unwrap_or_else(|e| panic!("make is required for this test, not skipped: {e}"));
    assert!(
        out.status.success(),
        "make in sim/c-driver failed (arm-none-eabi-gcc: apt-get install gcc-arm-none-eabi; scripts/install-tools.sh does):\n{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let elf = std::fs::read(dir.path().join("qekf_step.elf")).unwrap();
    assert_eq!(&elf[..4], b"\x7fELF");
    assert_eq!(u16::from_le_bytes([elf[18], elf[19]]), 40, "not an ARM ELF");
    let nm = std::process::Command::new("arm-none-eabi-nm").arg(dir.path().join("qekf_step.elf")).output().unwrap();
    let syms = String::from_utf8(nm.stdout).unwrap();
    let addr = |s: &str| -> u32 {
        let l = syms.lines().find(|l| l.ends_with(&format!(" {s}"))).unwrap_or_else(|| panic!("no {s} in the ELF"));
        u32::from_str_radix(l.split(' ').next().unwrap(), 16).unwrap()
    };
    for s in ["qekf_init", "qekf_step_to_gate", "qekf_resume", "main"] {
        addr(s);
    }
    assert_eq!(addr("vectors"), 0, "the vector table is not at address 0");
    let objcopy = dir.path().join("vectors.bin");
    let st = std::process::Command::new("arm-none-eabi-objcopy")
        .args(["-O", "binary", "-j", ".text"])
        .arg(dir.path().join("qekf_step.elf"))
        .arg(&objcopy)
        .status()
        .unwrap();
    assert!(st.success());
    let text = std::fs::read(&objcopy).unwrap();
    let word = |i: usize| u32::from_le_bytes(text[4 * i..4 * i + 4].try_into().unwrap());
    assert_eq!(word(0), 0x2040_0000, "initial stack pointer: the top of the RAM");
    assert_eq!(word(1), addr("Reset_Handler") | 1, "reset vector (Thumb)");
}

/// The example C driver runs in the loop: built with the bridge bus (`make BUS=bridge`), it
/// runs under QEMU mps2-an385 and drives the RustHDL coprocessor through the cosimulation
/// bridge (`qekf::cosim`, the Rust firmware's host side). Its gated step's S and dx~ equal the
/// hot-spot program's on the same inputs (P0's diagonal, A~ = I, Q~, H~, R~, nu~ as example.c
/// writes them; the other words of the RustHDL memory power up as 0, as the model's do).
#[test]
fn c_example_driver_runs_against_the_rtl_coprocessor() {
    use qekf_core::datapath::FixedArith;
    use qekf_core::program::{self, MacCounts, Memory, UpdateForm};
    let dir = tempfile::tempdir().unwrap();
    let build = dir.path().join("build");
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("sim/c-driver");
    let out = std::process::Command::new("make")
        .arg("-C")
        .arg(&src)
        .arg("BUS=bridge")
        .arg(format!("BUILD={}", build.display()))
        .output()
        .unwrap_or_else(|e| panic!("make: {e}"));
    assert!(out.status.success(), "make BUS=bridge failed:\n{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    let plan = qekf::codegen::plan(DEFAULT_WORD_BITS).unwrap();
    let image = qekf::hw::ucode::UcodeImage::for_plan(&plan, 1).unwrap();
    let mut master = qekf::hw::rtl::AhbMaster::new(&image).unwrap();
    let (log, tl) = qekf::cosim::run_firmware(&build.join("qekf_step.elf"), dir.path(), Some(&mut master), 300, false, |_| {}).unwrap();
    let tl = tl.unwrap();
    assert!(tl.errors.is_empty() && tl.bye == Some(true), "bridge: {:?}, bye {:?}", tl.errors, tl.bye);
    let field = |name: &str| -> Vec<i64> {
        let l = log.iter().find(|l| l.starts_with(&format!("{name},"))).unwrap_or_else(|| panic!("no {name} line in {log:?}"));
        l.split(',').skip(1).map(|v| v.parse().unwrap()).collect()
    };
    let (s, dx, done) = (field("s"), field("dx"), field("done"));
    assert_eq!(done[2], 1, "the step stopped at the gate's pause");
    assert_eq!(done[3], 0, "the C driver's status");
    // CYCLES of the two segments (start to pause, resume to done): the cycle model's.
    let update = qekf::hw::ucode::Command::Update { rows: N_MEAS, form: qekf_core::program::UpdateForm::Symmetric };
    let segs = qekf::hw::ucode::segments_cycle_model(&image, update, true, true, None).unwrap();
    assert_eq!((done[0] as u64, done[1] as u64), (segs[0].cycles, segs[1].cycles), "CYCLES of the two segments");

    // The same inputs through the hot-spot program on the bit-exact datapath.
    let w = plan.words();
    let f = |b: Buf| w.formats[b as usize].frac_bits;
    let p2 = |e: i32, b: Buf| 1i64 << (e + f(b));
    let mut arith = FixedArith::new(w.formats, w.rounding);
    let mut mem: Memory<i64, _> = Memory::default();
    for i in 0..N_STATE {
        mem.p[i][i] = p2(-2, Buf::P);
        mem.q[i] = p2(-10, Buf::Q);
        for &j in A_STRUCTURE[i] {
            mem.a[i][j] = if i == j { p2(0, Buf::A) } else { 0 };
        }
    }
    for r in 0..N_MEAS {
        for &j in H_STRUCTURE[r] {
            mem.h[r][j] = p2(-3, qekf_core::program::h_buf(r));
        }
        mem.r[r] = p2(-4, Buf::R);
        mem.nu[r] = p2(-4, Buf::Nu);
    }
    let mut macs = MacCounts::default();
    program::predict(&mut arith, &mut mem, &mut macs);
    program::innovation(&mut arith, &mut mem, N_MEAS, &mut macs);
    let map = MemMap::new();
    let s0 = map.base[Buf::S as usize];
    for i in 0..N_MEAS {
        for j in 0..=i {
            assert_eq!(s[(map.s(i, j) - s0) as usize], mem.s[i][j], "S[{i}][{j}]");
        }
    }
    program::finish(&mut arith, &mut mem, N_MEAS, UpdateForm::Symmetric, &mut macs).unwrap();
    assert_eq!(dx, mem.dx.to_vec(), "dx~");
    assert!(dx.iter().any(|&v| v != 0), "a step that moved nothing proves little");
}
