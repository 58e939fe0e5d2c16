//! The Verilator harness (`qekf-sim`) on a generated block: the Verilated MAC lane, driven
//! through the C ABI from random power-up values, gives the outputs of the lane's cycle-accurate
//! model at every clock. Verilator is installed by `.ci/run`; without it this test fails and
//! says how to install it.

use proptest::prelude::*;
use qekf::hw::mac::{MacCmd, MacGeometry, MacIn, MacModel};
use qekf::hw::HwConfig;
use qekf_core::qformat::Rounding;
use qekf_sim::VerilatedTop;

fn build(dir: &std::path::Path) -> (VerilatedTop, HwConfig) {
    let cfg = HwConfig::new(24);
    let files = qekf::hw::write_verilog(&cfg, &dir.join("hdl")).unwrap();
    let top = cfg.module_names()[0].clone();
    let (lib, ports) = qekf_sim::build(&files, &top, &dir.join("vl"), false).unwrap_or_else(|e| panic!("{e}"));
    (VerilatedTop::load(&lib, ports, 7).unwrap(), cfg)
}

fn cmd_strategy() -> impl Strategy<Value = Vec<MacIn>> {
    let one = (0u8..6, -(1i64 << 23)..(1i64 << 23), -(1i64 << 23)..(1i64 << 23), 0u32..8, prop::bool::weighted(0.2), 0u32..60, any::<bool>())
        .prop_map(|(c, a, b, shift, last, rshift, nearest)| MacIn {
            cmd: MacCmd::from_code(c),
            a,
            b,
            shift,
            last,
            rshift,
            rounding: if nearest { Rounding::Nearest } else { Rounding::Truncate },
            ..MacIn::default()
        });
    prop::collection::vec(one, 50..400)
}

#[test]
fn ports_are_read_from_the_generated_verilog() {
    let cfg = HwConfig::new(24);
    let files = qekf::hw::generate_verilog(&cfg).unwrap();
    let ports = qekf_sim::parse_ports(&files[0].1, &cfg.module_names()[0]).unwrap();
    let names: Vec<&str> = ports.iter().map(|p| p.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "clock", "cmd", "a", "b", "tmp", "a_tmp", "b_tmp", "b_zero", "b_fold", "kf", "shift", "last", "rshift", "nearest", "valid", "y", "sat",
            "acc_ovf"
        ]
    );
    assert_eq!(ports[2].width, 24);
    let y = names.iter().position(|&n| n == "y").unwrap();
    assert!(ports[2].input && !ports[y].input && ports[y].width == 24);
    assert!(qekf_sim::parse_ports(&files[0].1, "no_such_module").is_err());
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(16))]
    #[test]
    fn verilated_mac_lane_equals_its_model(cmds in cmd_strategy()) {
        let dir = std::env::temp_dir().join("qekf-verilator-harness-test");
        let (mut vl, cfg) = build(&dir);
        let mut model = MacModel::new(MacGeometry::new(cfg.word_bits, cfg.acc_bits).unwrap());
        let p = |n: &str| vl.port(n).unwrap();
        let (clk, cmd, a, b, shift, last, rshift, nearest) = (p("clock"), p("cmd"), p("a"), p("b"), p("shift"), p("last"), p("rshift"), p("nearest"));
        let (valid, y, sat, ovf) = (p("valid"), p("y"), p("sat"), p("acc_ovf"));
        // The core's operand selects: unused by a stand-alone lane.
        let selects = [p("tmp"), p("a_tmp"), p("b_tmp"), p("b_zero"), p("b_fold"), p("kf")];
        for s in selects {
            vl.set(s, 0);
        }
        // flush the random power-up state through the pipeline with clears
        let clear = MacIn::op(MacCmd::Clear, 0, 0, 0);
        for x in std::iter::repeat_n(clear, 6).chain(cmds.iter().copied()) {
            vl.set(cmd, x.cmd as u64);
            vl.set(a, x.a as u64);
            vl.set(b, x.b as u64);
            vl.set(shift, x.shift as u64);
            vl.set(last, x.last as u64);
            vl.set(rshift, x.rshift as u64);
            vl.set(nearest, (x.rounding == Rounding::Nearest) as u64);
            vl.tick(clk);
            let m = model.clock(x);
            if m.valid {
                prop_assert_eq!(vl.get(valid), 1);
                prop_assert_eq!(vl.get_signed(y), m.y, "{:?}", x);
                prop_assert_eq!(vl.get(sat) == 1, m.sat);
                prop_assert_eq!(vl.get(ovf) == 1, m.acc_ovf);
            } else {
                prop_assert_eq!(vl.get(valid), 0);
            }
        }
    }
}
