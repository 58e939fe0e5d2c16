//! `qekf synth`: the report parsers, and one real place-and-route of the MAC lane on ECP5
//! (the tools are installed by `.ci/run`; a missing tool fails with the install command).

use qekf::synth::{self, Target};

#[test]
fn parses_yosys_stat() {
    let log = "=== design hierarchy ===\n\n   Number of cells:               12\n     LUT4                          9\n     TRELLIS_FF                    3\n\n   Chip area for module: 0\n";
    let r = synth::parse_yosys_stat(log);
    assert_eq!(r.len(), 2);
    assert_eq!((r[0].name.as_str(), r[0].used), ("LUT4", 9));
    assert_eq!((r[1].name.as_str(), r[1].used), ("TRELLIS_FF", 3));
}

#[test]
fn parses_nextpnr_report() {
    let json = r#"{"fmax": {"$glbnet$clock": {"achieved": 42.05, "constraint": 50.0}}, "utilization": {"MULT18X18D": {"available": 28, "used": 4}, "DP16KD": {"available": 56, "used": 0}}}"#;
    let (r, f) = synth::parse_nextpnr_report(json).unwrap();
    assert_eq!(f, Some(42.05));
    assert_eq!(r.len(), 1, "unused resources are left out");
    assert_eq!((r[0].name.as_str(), r[0].used, r[0].available), ("MULT18X18D", 4, Some(28)));
    assert!(synth::parse_nextpnr_report("not json").is_err());
}

#[test]
fn mac_lane_places_and_routes_on_ecp5() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = qekf::hw::HwConfig::new(18);
    let files = qekf::hw::write_verilog(&cfg, &dir.path().join("hdl")).unwrap();
    let r = synth::synth(
        Target::Ecp5_25f,
        &files,
        &cfg.module_names()[0],
        "clock",
        synth::PnrOptions { freq_mhz: 50.0, ..Default::default() },
        dir.path(),
    )
    .expect("yosys + nextpnr-ecp5 (see .ci/run)");
    let get = |n: &str| r.resources.iter().find(|x| x.name == n).map(|x| x.used);
    assert!(get("MULT18X18D").unwrap_or(0) >= 1, "the 18x18 product maps onto a DSP block: {r}");
    assert!(get("TRELLIS_FF").unwrap_or(0) > 50, "{r}");
    let f = r.fmax_mhz.expect("nextpnr reports Fmax");
    assert!(f > 10.0 && f < 500.0, "{f}");
}

/// `--router router2` reaches nextpnr (its log names the router) and routes the design.
#[test]
fn mac_lane_routes_with_router2() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = qekf::hw::HwConfig::new(18);
    let files = qekf::hw::write_verilog(&cfg, &dir.path().join("hdl")).unwrap();
    let pnr = synth::PnrOptions { freq_mhz: 50.0, router: synth::Router::Router2, ..Default::default() };
    let r = synth::synth(Target::Ecp5_25f, &files, &cfg.module_names()[0], "clock", pnr, dir.path()).expect("yosys + nextpnr-ecp5 (see .ci/run)");
    let log = std::fs::read_to_string(dir.path().join("nextpnr.log")).unwrap();
    assert!(log.contains("Running router2"), "nextpnr ran router2");
    let f = r.fmax_mhz.expect("nextpnr reports Fmax");
    assert!(f > 10.0 && f < 500.0, "{f}");
}

/// A second run on the same sources reuses the yosys netlist (a seed sweep costs only the
/// placements); a changed source runs yosys again (no stale netlist).
#[test]
fn the_yosys_netlist_is_reused_only_for_the_same_sources() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = qekf::hw::HwConfig::new(18);
    let files = qekf::hw::write_verilog(&cfg, &dir.path().join("hdl")).unwrap();
    let top = cfg.module_names()[0].clone();
    let pnr = synth::PnrOptions { freq_mhz: 50.0, ..Default::default() };
    let out = dir.path().join("yosys.out");
    let first = synth::synth(Target::Xc7a35t, &files, &top, "clock", pnr, dir.path()).expect("yosys (see .ci/run)");
    assert!(out.exists() && dir.path().join("yosys.key").exists());
    std::fs::remove_file(&out).unwrap();
    let again = synth::synth(Target::Xc7a35t, &files, &top, "clock", synth::PnrOptions { seed: Some(7), ..pnr }, dir.path()).unwrap();
    assert!(!out.exists(), "yosys ran again on the same sources");
    assert_eq!(first.resources, again.resources, "the reused netlist's statistics");
    let text = std::fs::read_to_string(&files[0]).unwrap();
    std::fs::write(&files[0], text + "\n// changed\n").unwrap();
    synth::synth(Target::Xc7a35t, &files, &top, "clock", pnr, dir.path()).unwrap();
    assert!(out.exists(), "a changed source must run yosys again");
}
