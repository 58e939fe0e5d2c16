//! Tests of the register map (`qekf_core::regmap`): the map as the issue specifies it, the
//! compile-time checks (run here on deliberately broken maps), field accessors, the build's
//! CONFIG word and bus-word conversions, and the generated C header and Markdown.

use proptest::prelude::*;
use qekf_core::program::UpdateForm;
use qekf_core::regmap::*;

// ---------------------------------------------------------------------------------------------
// The map itself
// ---------------------------------------------------------------------------------------------

#[test]
fn map_passes_its_checks() {
    assert_eq!(check(REGISTERS, &MEM), Ok(()));
}

#[test]
fn map_is_as_specified() {
    let expect: [(&str, u32, Access, Reset); 8] = [
        ("ID", 0x000, Access::Ro, Reset::Value(0x5145_4B46)),
        ("CONFIG", 0x004, Access::Ro, Reset::Build),
        ("CTRL", 0x008, Access::Rw, Reset::Value(14 << 8)),
        ("STATUS", 0x00C, Access::W1c, Reset::Value(0)),
        ("ERROR", 0x010, Access::W1c, Reset::Value(0)),
        ("CYCLES", 0x014, Access::Ro, Reset::Value(0)),
        ("SAT_COUNT", 0x018, Access::Ro, Reset::Value(0)),
        ("SCRATCH", 0x01C, Access::Rw, Reset::Value(0)),
    ];
    assert_eq!(REGISTERS.len(), expect.len());
    for (r, (name, offset, access, reset)) in REGISTERS.iter().zip(expect) {
        assert_eq!((r.name, r.offset, r.access, r.reset), (name, offset, access, reset));
    }
    assert_eq!(&ID_VALUE.to_be_bytes(), b"QEKF");
    let fields = |r: &Reg| r.fields.iter().map(|f| (f.name, f.msb(), f.lsb, f.access)).collect::<Vec<_>>();
    assert_eq!(
        fields(&CONFIG),
        [("WORD_BITS", 7, 0, Access::Ro), ("LANES", 15, 8, Access::Ro), ("N_STATE", 23, 16, Access::Ro), ("N_MEAS", 31, 24, Access::Ro)]
    );
    assert_eq!(
        fields(&CTRL),
        [
            ("START_PREDICT", 0, 0, Access::Wo),
            ("START_UPDATE", 1, 1, Access::Wo),
            ("START_STEP", 2, 2, Access::Wo),
            ("RESUME", 3, 3, Access::Wo),
            ("ROWS", 11, 8, Access::Rw),
            ("UPDATE_FORM", 12, 12, Access::Rw),
            ("IRQ_EN", 16, 16, Access::Rw),
            ("GATE_EN", 17, 17, Access::Rw),
            ("SOFT_RESET", 31, 31, Access::Wo),
        ]
    );
    assert_eq!(fields(&STATUS), [("BUSY", 0, 0, Access::Ro), ("DONE", 1, 1, Access::W1c), ("IRQ", 2, 2, Access::Ro), ("PAUSED", 3, 3, Access::Ro)]);
    assert_eq!(
        fields(&ERROR),
        [
            ("SATURATED", 0, 0, Access::W1c),
            ("NOT_PD", 1, 1, Access::W1c),
            ("ACC_OVERFLOW", 2, 2, Access::W1c),
            ("BUS_MISUSE", 3, 3, Access::W1c),
            ("NPD_PIVOT", 11, 8, Access::Ro),
        ]
    );
    for r in [&ID, &CYCLES, &SAT_COUNT, &SCRATCH] {
        assert_eq!((r.fields.len(), r.fields[0].lsb, r.fields[0].width), (1, 0, 32), "{}", r.name);
    }
    // ROWS: only 6 and 14; UPDATE_FORM: 0 symmetric, 1 published.
    let allowed: Vec<u32> = (0..16).filter(|&v| CTRL_ROWS.allows(v)).collect();
    assert_eq!(allowed, [6, 14]);
    const { assert!(CTRL_ROWS.only_values && !CTRL_UPDATE_FORM.only_values) };
    assert_eq!(update_form_value(UpdateForm::Symmetric), 0);
    assert_eq!(update_form_value(UpdateForm::Published), 1);
    for f in [UpdateForm::Symmetric, UpdateForm::Published] {
        assert_eq!(update_form_of(update_form_value(f)), f);
    }
    // The window and the aperture.
    assert_eq!((MEM.offset, MEM.max_words, MEM.word_offset(0), MEM.word_offset(4095)), (0x1000, 4096, 0x1000, 0x4FFC));
    assert_eq!((APERTURE_BITS, APERTURE_BYTES, MEM_INDEX_BITS, PIVOT_BITS), (15, 0x8000, 12, 4));
    assert!(MEM.end(MEM.max_words) <= APERTURE_BYTES && REGISTERS.iter().all(|r| r.offset + 4 <= MEM.offset));
}

#[test]
fn register_lookup() {
    for r in REGISTERS {
        assert_eq!(register_at(r.offset), Some(r));
        for f in r.fields {
            assert_eq!(r.field(f.name), Some(f));
        }
        assert_eq!(r.field("NO_SUCH"), None);
        assert_eq!(r.addr(0x4000_0000), 0x4000_0000 + r.offset);
    }
    for off in (0..0x1000).step_by(4).filter(|o| REGISTERS.iter().all(|r| r.offset != *o)) {
        assert_eq!(register_at(off), None);
    }
    assert_eq!(register_at(0x009), None);
}

#[test]
fn access_masks_partition_the_fields() {
    for r in REGISTERS {
        let by_access: Vec<u32> = [Access::Ro, Access::Rw, Access::W1c, Access::Wo].iter().map(|&a| r.access_mask(a)).collect();
        assert_eq!(by_access.iter().fold(0, |a, m| a | m), r.fields_mask(), "{}", r.name);
        for (i, a) in by_access.iter().enumerate() {
            for b in &by_access[i + 1..] {
                assert_eq!(a & b, 0, "{}", r.name);
            }
        }
        assert_eq!(r.read_mask(), r.fields_mask() & !r.access_mask(Access::Wo));
        for f in r.fields {
            assert!(f.access.fits_in(r.access));
            assert_eq!(f.access.readable(), f.access != Access::Wo);
            assert_eq!(f.access.writable(), f.access != Access::Ro);
        }
    }
    assert_eq!(CTRL.read_mask(), CTRL_ROWS.mask() | CTRL_UPDATE_FORM.mask() | CTRL_IRQ_EN.mask() | CTRL_GATE_EN.mask());
    // The gate's strobe and flag: RESUME a WO strobe of CTRL, PAUSED an RO flag of STATUS.
    assert_eq!(CTRL.access_mask(Access::Wo) & CTRL_RESUME.mask(), CTRL_RESUME.mask());
    assert_eq!(STATUS.access_mask(Access::Ro), STATUS_BUSY.mask() | STATUS_IRQ.mask() | STATUS_PAUSED.mask());
    let w = ctrl_word_gated(14, qekf_core::program::UpdateForm::Published, false, true);
    assert!(CTRL_GATE_EN.is_set(w) && !CTRL_IRQ_EN.is_set(w) && CTRL_ROWS.get(w) == 14 && CTRL_UPDATE_FORM.is_set(w));
    assert!(!CTRL_GATE_EN.is_set(ctrl_word_gated(6, qekf_core::program::UpdateForm::Symmetric, true, false)));
}

// ---------------------------------------------------------------------------------------------
// The checks reject broken maps
// ---------------------------------------------------------------------------------------------

const F0: Field = Field::bit("A", 0, Access::Rw, "");
const F0B: Field = Field::bit("B", 0, Access::Rw, "");
const F4: Field = Field::new("B", 4, 4, Access::Rw, "");
const F8: Field = Field::new("C", 8, 4, Access::Rw, "");
const fn reg(name: &'static str, offset: u32, fields: &'static [Field]) -> Reg {
    Reg { name, offset, access: Access::Rw, reset: Reset::Value(0), fields, doc: "" }
}
const OK_A: Reg = reg("A", 0, &[F0, F4]);
const OK_B: Reg = reg("B", 4, &[F8]);
const WIN: Window = Window { name: "MEM", offset: 0x100, max_words: 16, doc: "" };

/// A field list that lives for the test (the cases are built at run time).
fn leak(fields: &[Field]) -> &'static [Field] {
    Box::leak(fields.to_vec().into_boxed_slice())
}

fn kind(regs: &[Reg], window: &Window) -> Option<MapErrorKind> {
    check(regs, window).err().map(|e| e.kind)
}

#[test]
fn checks_accept_a_small_good_map() {
    assert_eq!(check(&[OK_A, OK_B], &WIN), Ok(()));
    assert_eq!(aperture_bits(&[OK_A, OK_B], &WIN), 9); // 0x100 + 64 bytes
}

#[test]
fn checks_reject_broken_maps() {
    use MapErrorKind::*;
    let cases: Vec<(MapErrorKind, Vec<Reg>, Window)> = vec![
        (Misaligned, vec![OK_A, reg("B", 6, &[F8])], WIN),
        (Overlap, vec![OK_A, reg("B", 0, &[F8])], WIN),
        (Unordered, vec![OK_B, OK_A], WIN),
        (DuplicateName, vec![OK_A, reg("A", 4, &[F8])], WIN),
        (InWindow, vec![OK_A, reg("B", 0x13C, &[F8])], WIN),
        (InWindow, vec![OK_A, reg("B", 0x100, &[F8])], WIN),
        (BadName, vec![reg("a", 0, &[F0])], WIN),
        (BadName, vec![reg("", 0, &[F0])], WIN),
        (BadName, vec![reg("A", 0, leak(&[Field::bit("X-Y", 0, Access::Rw, "")]))], WIN),
        (EmptyField, vec![reg("A", 0, leak(&[Field::new("X", 0, 0, Access::Rw, "")]))], WIN),
        (FieldOutside, vec![reg("A", 0, leak(&[Field::new("X", 30, 4, Access::Rw, "")]))], WIN),
        (FieldOutside, vec![reg("A", 0, leak(&[Field::bit("X", 32, Access::Rw, "")]))], WIN),
        (FieldOverlap, vec![reg("A", 0, leak(&[Field::new("X", 0, 4, Access::Rw, ""), Field::new("Y", 3, 2, Access::Rw, "")]))], WIN),
        (FieldsUnordered, vec![reg("A", 0, &[F4, F0])], WIN),
        (DuplicateName, vec![reg("A", 0, leak(&[F0, Field::bit("A", 1, Access::Rw, "")]))], WIN),
        (FieldOverlap, vec![reg("A", 0, &[F0, F0B])], WIN),
        (AccessMismatch, vec![Reg { access: Access::Ro, ..reg("A", 0, &[F0]) }], WIN),
        (AccessMismatch, vec![Reg { access: Access::W1c, ..reg("A", 0, leak(&[Field::bit("X", 0, Access::Wo, "")])) }], WIN),
        (AccessMismatch, vec![Reg { access: Access::Wo, ..reg("A", 0, leak(&[Field::bit("X", 0, Access::Ro, "")])) }], WIN),
        (ResetOutsideFields, vec![Reg { reset: Reset::Value(0x4), ..OK_A }], WIN),
        (BadReset, vec![Reg { reset: Reset::Value(1), ..reg("A", 0, leak(&[Field::bit("GO", 0, Access::Wo, "")])) }], WIN),
        (BadReset, vec![Reg { reset: Reset::Value(0), ..reg("A", 0, &[CTRL_ROWS]) }], WIN),
        (BuildResetNotRo, vec![Reg { reset: Reset::Build, ..OK_A }], WIN),
        (NoValues, vec![reg("A", 0, &[Field { only_values: true, ..F4 }])], WIN),
        (ValueTooWide, vec![reg("A", 0, &[Field { values: &[Value { name: "BIG", value: 16, doc: "" }], ..F4 }])], WIN),
        (BadWindow, vec![OK_A], Window { offset: 0x102, ..WIN }),
        (BadWindow, vec![OK_A], Window { max_words: 0, ..WIN }),
        (BadWindow, vec![OK_A], Window { offset: 0xFFFF_FF00, max_words: 0x100, ..WIN }),
    ];
    for (want, regs, window) in cases {
        let e = check(&regs, &window).expect_err(&format!("{want:?} must be rejected"));
        assert_eq!(e.kind, want, "{e}");
        assert!(e.to_string().starts_with(want.message()), "{e}");
    }
    assert_eq!(kind(&[OK_A, OK_B], &WIN), None);
    // The error names what it is about.
    let e = check(&[OK_A, reg("B", 0, &[F8])], &WIN).unwrap_err();
    assert_eq!(e.to_string(), "regmap: two registers overlap (B, A)");
}

// ---------------------------------------------------------------------------------------------
// Field accessors
// ---------------------------------------------------------------------------------------------

fn all_fields() -> Vec<(&'static Reg, &'static Field)> {
    REGISTERS.iter().flat_map(|r| r.fields.iter().map(move |f| (r, f))).collect()
}

proptest! {
    #[test]
    fn field_get_set_round_trips(word in any::<u32>(), value in any::<u32>()) {
        for (r, f) in all_fields() {
            let w = f.set(word, value);
            prop_assert_eq!(f.get(w), value & f.max(), "{}.{}", r.name, f.name);
            prop_assert_eq!(w & !f.mask(), word & !f.mask(), "{}.{}: other bits kept", r.name, f.name);
            prop_assert_eq!(f.set(word, f.get(word)), word);
            prop_assert_eq!(f.val(value), f.set(0, value));
            prop_assert_eq!(f.val(value) & !f.mask(), 0);
            prop_assert_eq!(f.is_set(w), value & f.max() != 0);
            prop_assert_eq!(f.fits(value), value <= f.max());
            prop_assert_eq!(f.mask(), f.max() << f.shift());
            prop_assert_eq!(f.mask().count_ones(), f.width);
            prop_assert_eq!(f.mask().trailing_zeros(), f.lsb);
        }
    }

    #[test]
    fn ctrl_word_composes_fields(rows in 0u32..16, published: bool, irq: bool) {
        let form = if published { UpdateForm::Published } else { UpdateForm::Symmetric };
        let w = ctrl_word(rows, form, irq);
        prop_assert_eq!(CTRL_ROWS.get(w), rows);
        prop_assert_eq!(update_form_of(CTRL_UPDATE_FORM.get(w)), form);
        prop_assert_eq!(CTRL_IRQ_EN.is_set(w), irq);
        prop_assert_eq!(w & CTRL.access_mask(Access::Wo), 0, "no strobe");
    }

    #[test]
    fn bus_words_sign_extend_and_truncate(word_bits in 1u32..=32, data in any::<u32>()) {
        let b = Build::new(word_bits, 1);
        let raw = b.word_from_bus(data);
        prop_assert!(word_bits == 32 || raw < 1 << word_bits);
        prop_assert_eq!(raw, data & (u32::MAX >> (32 - word_bits)));
        let bus = b.bus_from_word(raw);
        // The bus value is the W-bit two's-complement value of raw.
        let value = if word_bits < 32 && raw >= 1 << (word_bits - 1) { raw as i64 - (1i64 << word_bits) } else { raw as i32 as i64 };
        prop_assert_eq!(bus as i32 as i64, value);
        prop_assert_eq!(b.word_from_bus(bus), raw, "a read value written back stores the same word");
    }
}

// ---------------------------------------------------------------------------------------------
// The build
// ---------------------------------------------------------------------------------------------

#[test]
fn build_config_word_and_checks() {
    let b = Build::new(24, 4);
    assert_eq!((b.n_state, b.n_meas, b.mem_words), (25, 14, MEM_MAX_WORDS));
    assert_eq!(b.check(), Ok(()));
    let c = b.config_word();
    assert_eq!(c, 0x0E19_0418);
    assert_eq!((CONFIG_WORD_BITS.get(c), CONFIG_LANES.get(c), CONFIG_N_STATE.get(c), CONFIG_N_MEAS.get(c)), (24, 4, 25, 14));
    assert_eq!(CONFIG.reset_value(&b), c);
    assert_eq!(ID.reset_value(&b), ID_VALUE);
    assert_eq!(b.mem_end(), 0x5000);
    assert!(b.in_window(0x1000) && b.in_window(0x4FFC) && !b.in_window(0x5000) && !b.in_window(0x1002) && !b.in_window(0xFFC));
    let small = Build { mem_words: 10, ..b };
    assert!(small.in_window(0x1024) && !small.in_window(0x1028));
    assert_eq!(Build::new(0, 1).check(), Err(BuildError::WordBits(0)));
    assert_eq!(Build::new(33, 1).check(), Err(BuildError::WordBits(33)));
    assert_eq!(Build::new(24, 0).check(), Err(BuildError::Config("LANES", 0)));
    assert_eq!(Build::new(24, 256).check(), Err(BuildError::Config("LANES", 256)));
    assert_eq!(Build { n_meas: 300, ..b }.check(), Err(BuildError::Config("N_MEAS", 300)));
    assert_eq!(Build { mem_words: 0, ..b }.check(), Err(BuildError::MemWords(0)));
    assert_eq!(Build { mem_words: 4097, ..b }.check(), Err(BuildError::MemWords(4097)));
    assert!(BuildError::MemWords(4097).to_string().contains("1..=4096"));
}

// ---------------------------------------------------------------------------------------------
// Generated C header and Markdown
// ---------------------------------------------------------------------------------------------

fn header(build: Option<&Build>) -> String {
    let mut s = String::new();
    write_c_header(&mut s, build).unwrap();
    s
}

fn define_value(header: &str, name: &str) -> Option<String> {
    header.lines().find_map(|l| {
        let rest = l.strip_prefix("#define ")?;
        let (n, v) = rest.split_once(' ')?;
        (n == name).then(|| v.trim().to_string())
    })
}

#[test]
fn c_header_has_every_register_and_field() {
    let b = Build::new(24, 4);
    let h = header(Some(&b));
    assert!(h.starts_with("/* qekf coprocessor register map."));
    assert!(h.contains("#ifndef QEKF_REGMAP_H\n#define QEKF_REGMAP_H\n") && h.trim_end().ends_with("#endif /* QEKF_REGMAP_H */"));
    assert!(h.contains("#define QEKF_CTRL_OFFSET 0x008\n"));
    assert!(h.contains("#define QEKF_CTRL_ROWS_SHIFT 8u\n"));
    assert!(h.contains("#define QEKF_CTRL_ROWS_MASK 0x00000F00u\n"));
    assert!(h.contains("#define QEKF_CTRL_ROWS_IMU 6u\n") && h.contains("#define QEKF_CTRL_ROWS_FULL 14u\n"));
    assert!(h.contains("#define QEKF_CTRL_SOFT_RESET_MASK 0x80000000u\n"));
    assert!(h.contains("#define QEKF_ID_RESET 0x51454B46u\n"));
    assert!(h.contains("#define QEKF_CONFIG_RESET 0x0E190418u\n"));
    assert!(h.contains("#define QEKF_MEM_OFFSET 0x1000\n") && h.contains("#define QEKF_MEM_WORDS 4096u\n"));
    for r in REGISTERS {
        let off = define_value(&h, &format!("QEKF_{}_OFFSET", r.name)).unwrap_or_else(|| panic!("{}", r.name));
        assert_eq!(u32::from_str_radix(off.trim_start_matches("0x"), 16).unwrap(), r.offset);
        let reset = define_value(&h, &format!("QEKF_{}_RESET", r.name)).unwrap();
        assert_eq!(u32::from_str_radix(reset.trim_start_matches("0x").trim_end_matches('u'), 16).unwrap(), r.reset_value(&b));
        for f in r.fields {
            let get = |what: &str| define_value(&h, &format!("QEKF_{}_{}_{what}", r.name, f.name)).unwrap();
            assert_eq!(get("SHIFT"), format!("{}u", f.lsb));
            assert_eq!(get("WIDTH"), format!("{}u", f.width));
            assert_eq!(get("MASK"), format!("0x{:08X}u", f.mask()));
            for v in f.values {
                assert_eq!(get(v.name), format!("{}u", v.value));
            }
        }
    }
    // Without a build, CONFIG has no reset define.
    let h = header(None);
    assert_eq!(define_value(&h, "QEKF_CONFIG_RESET"), None);
    assert_eq!(define_value(&h, "QEKF_MEM_WORDS"), None);
    assert!(h.contains("reset value fixed by the build"));
}

/// The header compiles as C11 with every warning as an error, and the C compiler agrees with
/// the Rust values (static assertions generated from the const data).
#[test]
fn c_header_compiles_and_agrees() {
    let b = Build { mem_words: 1000, ..Build::new(18, 2) };
    let dir = std::env::temp_dir().join(format!("qekf_regmap_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("qekf_regmap.h"), header(Some(&b))).unwrap();
    let mut c = String::from("#include <assert.h>\n#include \"qekf_regmap.h\"\n");
    let mut check = |expr: String, value: u32| c += &format!("static_assert(({expr}) == {value}u, \"{expr}\");\n");
    check("QEKF_APERTURE_BYTES".into(), APERTURE_BYTES);
    check("QEKF_WORD_BITS".into(), 18);
    check("QEKF_MEM_WORDS".into(), 1000);
    check("QEKF_MEM_WORD_OFFSET(7)".into(), MEM.word_offset(7));
    for r in REGISTERS {
        check(format!("QEKF_{}_OFFSET", r.name), r.offset);
        check(format!("QEKF_{}_RESET", r.name), r.reset_value(&b));
        for f in r.fields {
            check(format!("QEKF_{}_{}_MASK", r.name, f.name), f.mask());
            check(format!("(0xFFFFFFFFu >> (32u - QEKF_{0}_{1}_WIDTH)) << QEKF_{0}_{1}_SHIFT", r.name, f.name), f.mask());
        }
    }
    std::fs::write(dir.join("check.c"), c).unwrap();
    let out = std::process::Command::new("cc")
        .args(["-std=c11", "-Wall", "-Wextra", "-Werror", "-pedantic", "-fsyntax-only", "check.c"])
        .current_dir(&dir)
        .output()
        .unwrap_or_else(|e| panic!("a C compiler (`cc`) is required for this test, not skipped: {e}"));
    assert!(out.status.success(), "cc rejected the header:\n{}", String::from_utf8_lossy(&out.stderr));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn markdown_has_a_row_per_register_and_field() {
    let mut md = String::new();
    write_markdown(&mut md, Some(&Build::new(24, 4))).unwrap();
    assert!(md.starts_with("| offset | register | access | reset | description |\n| --- | --- | --- | --- | --- |\n"));
    assert!(md.contains("| `0x008` | CTRL | RW | `0x00000E00` |"));
    assert!(md.contains("| `0x004` | CONFIG | RO | `0x0E190418` |"));
    assert!(md.contains("| `0x1000 + 4 i` | MEM | RW | - |"));
    assert!(md.contains("| [11:8] | ROWS | RW | "));
    assert!(md.contains(": 6 = IMU (the 6 IMU rows (markers lost)), 14 = FULL (IMU and camera, 14 rows) |"));
    assert!(md.contains("| 31 | SOFT_RESET | WO | "));
    for r in REGISTERS {
        assert!(md.contains(&format!("### {} (`0x{:03X}`, {})", r.name, r.offset, r.access.name())), "{}", r.name);
        assert!(md.contains(&format!("| {} | {} |", r.name, r.access.name())));
        for f in r.fields {
            let bits = if f.width == 1 { format!("{}", f.lsb) } else { format!("[{}:{}]", f.msb(), f.lsb) };
            assert!(md.contains(&format!("| {bits} | {} | {} | {}", f.name, f.access.name(), f.doc)), "{}.{}", r.name, f.name);
        }
    }
    // Every table row has the table's column count.
    for line in md.lines().filter(|l| l.starts_with('|')) {
        let cols = line.matches(" | ").count() + 1;
        assert!(cols == 5 || cols == 4, "{line}");
    }
    let mut md = String::new();
    write_markdown(&mut md, None).unwrap();
    assert!(md.contains("| `0x004` | CONFIG | RO | per build |"));
}
