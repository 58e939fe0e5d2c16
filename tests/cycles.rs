//! The cycle report (`qekf cycles`, src/hw/cycles.rs): at every supported lane count its hot
//! spots add up to the cycle model of the whole command (which tests/hw_coproc.rs proves equal
//! to the RTL's CYCLES at one lane), and its MAC counts per hot spot equal the program's own
//! count of each phase.

use qekf::hw::cycles::{self, CommandCycles};
use qekf::hw::ucode::{cycle_model, Command, UcodeImage, SUPPORTED_LANES};
use qekf::qmodel::microcode::MemMap;
use qekf::qmodel::{Ranges, ScalingPlan};
use qekf::setup::{Setup, VENDORED_SETUP};
use qekf::trace::{Trace, VENDORED_TRACE};
use qekf_core::qformat::Rounding;

fn image(lanes: u32) -> UcodeImage {
    let setup = Setup::load(VENDORED_SETUP).unwrap();
    let trace = Trace::load(VENDORED_TRACE).unwrap();
    let plan: ScalingPlan = Ranges::calibrate(&setup, &trace, true).plan(26, Rounding::Nearest, qekf::qmodel::plan::DEFAULT_MARGIN_BITS).unwrap();
    UcodeImage::for_plan(&plan, lanes).unwrap()
}

fn sum(r: &CommandCycles, f: impl Fn(&qekf::hw::ucode::CycleCount) -> u64) -> u64 {
    r.hot_spots.iter().map(|h| f(&h.count)).sum()
}

fn macs_of(r: &CommandCycles, names: &[&str]) -> u64 {
    r.hot_spots.iter().filter(|h| names.contains(&h.name)).map(|h| h.count.macs).sum()
}

#[test]
fn hot_spots_add_up_to_the_command_and_match_the_programs_mac_counts() {
    for lanes in SUPPORTED_LANES {
        hot_spots_add_up(&image(lanes));
    }
}

fn hot_spots_add_up(img: &UcodeImage) {
    let reports = cycles::all_commands(img).unwrap();
    assert_eq!(reports.len(), Command::ALL.len());
    for r in &reports {
        let whole = cycle_model(img, r.command, None).unwrap();
        assert_eq!(r.total, whole);
        assert_eq!(sum(r, |c| c.cycles), whole.cycles, "L = {}, {:?}", img.lanes, r.command);
        assert_eq!(sum(r, |c| c.macs), whole.macs);
        assert_eq!(sum(r, |c| c.stalls), whole.stalls);
        assert_eq!(sum(r, |c| c.serial), whole.serial);
        assert_eq!(sum(r, |c| c.lane_commands), whole.lane_commands);
        // Every op is in exactly one hot spot.
        let code = r.command.compile(&MemMap::new());
        assert_eq!(r.hot_spots.iter().map(|h| h.ops).sum::<usize>(), code.ops.len());
        let n = code.counts;
        match r.command {
            Command::Predict => {
                assert_eq!(r.hot_spots.len(), 2);
                assert_eq!(whole.macs, n.predict as u64);
            }
            Command::Update { rows, .. } => {
                assert_eq!(macs_of(r, &["M = P H^T", "S = H M + R"]), n.innovation as u64);
                assert_eq!(macs_of(r, &["Cholesky S = L L^T"]), n.cholesky as u64);
                assert_eq!(macs_of(r, &["G = M L^-T", "y = L^-1 nu", "K = G L^-1"]), n.solve as u64);
                assert_eq!(macs_of(r, &["dx = G y", "dx = K nu", "P -= G G^T", "P -= K M^T"]), n.update as u64);
                // Square roots and reciprocals: one each per row, each holding the issue for
                // its issue clock, SX and SY (their units run on beside the ops after them).
                let chol = r.hot_spots.iter().find(|h| h.name == "Cholesky S = L L^T").unwrap();
                assert_eq!(chol.count.serial, rows as u64 * 2 * qekf::hw::ucode::SERIAL_ISSUE_CLOCKS);
            }
        }
    }
}

#[test]
fn the_markdown_report_names_every_hot_spot_and_the_whole_step() {
    for lanes in SUPPORTED_LANES {
        markdown_report(image(lanes));
    }
}

fn markdown_report(img: UcodeImage) {
    let reports = cycles::all_commands(&img).unwrap();
    let md = cycles::markdown(&img, &reports);
    for r in &reports {
        assert!(md.contains(&cycles::command_name(r.command)));
        for h in &r.hot_spots {
            assert!(md.contains(&format!("| {} | {} | {} |", h.name, h.ops, h.count.macs)), "{}", h.name);
        }
    }
    let p = reports[0].total;
    let u = reports[1].total;
    let one = qekf::hw::ucode::step_cycle_model(&img, 14, qekf_core::program::UpdateForm::Symmetric, None).unwrap();
    let bound = (p.macs + u.macs).div_ceil(img.lanes as u64);
    let g = qekf::hw::ucode::segments_cycle_model(&img, reports[1].command, true, true, None).unwrap();
    let gated = format!("{} + {} = {}", g[0].cycles, g[1].cycles, g[0].cycles + g[1].cycles);
    let ops: u64 = reports[..2].iter().flat_map(|r| &r.hot_spots).map(|h| h.ops as u64).sum();
    assert!(
        md.contains(&format!("| Symmetric | {} | {ops} | {} | {} | {gated} | {bound} |", p.macs + u.macs, p.cycles + u.cycles, one.cycles)),
        "{md}"
    );
    // The issue bound holds: one op a clock, one write-back a clock, so no command (and no
    // step) takes fewer clocks than max(MACs / L, ops).
    // Which side binds: one lane's MACs, eight lanes' ops (the 14-row step's 2,707 ops
    // against 1,778 MAC clocks); the markdown says so exactly then.
    let ops_bind = cycles::issue_bound(p.macs + u.macs, ops, img.lanes) == ops && ops > bound;
    assert_eq!(ops_bind, img.lanes == 8, "L = {}: {ops} ops, MACs / L {bound}", img.lanes);
    assert_eq!(md.contains("at this L the ops bound it"), ops_bind, "{md}");
    assert!(one.cycles >= cycles::issue_bound(one.macs, ops, img.lanes), "{md}");
    for r in &reports {
        let n: u64 = r.hot_spots.iter().map(|h| h.ops as u64).sum();
        assert!(r.total.cycles >= cycles::issue_bound(r.total.macs, n, img.lanes), "{}", cycles::command_name(r.command));
    }
    assert!(md.contains(&format!("L = {} lane", img.lanes)));
    assert!(one.cycles < p.cycles + u.cycles && one.macs == p.macs + u.macs);
    // The work bound of L lanes is MACs / L: the ratio is at least 1.
    assert!(reports.iter().all(|r| cycles::bound_ratio(&r.total, img.lanes) >= 1.0));
}

#[test]
fn the_plot_draws_every_hot_spot_of_a_step() {
    for lanes in [1, 4] {
        plot(image(lanes));
    }
}

fn plot(img: UcodeImage) {
    let reports = cycles::all_commands(&img).unwrap();
    let step: Vec<&CommandCycles> = reports[..2].iter().collect();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("cycles.svg");
    cycles::plot_svg(&path, &img, &step).unwrap();
    let svg = std::fs::read_to_string(&path).unwrap();
    for r in &step {
        for h in &r.hot_spots {
            let label = h.name.replace('>', "&gt;").replace('<', "&lt;");
            assert!(svg.contains(&label), "{} not in the plot", h.name);
        }
    }
    assert!(svg.contains(&format!("{} clocks for {} MACs", step[0].total.cycles + step[1].total.cycles, step[0].total.macs + step[1].total.macs)));
    assert!(cycles::plot_svg(&path, &img, &[]).is_err(), "nothing to plot is an error");
}

/// The innovation gate's pause: without CTRL.GATE_EN a command is one segment, exactly the
/// ungated model (no clock added); with it an update is two segments whose ops are the whole
/// command's, split after the innovation phase (M, S), and whose clocks exceed the unpaused
/// run's only by the first segment's drain.
#[test]
fn the_gate_splits_an_update_into_two_segments_and_costs_nothing_when_off() {
    use qekf::hw::ucode::{run_ops, segments_cycle_model, step_cycle_model, ISSUE_TO_WRITE};
    use qekf_core::program::N_MEAS;
    for lanes in SUPPORTED_LANES {
        let img = image(lanes);
        for c in Command::ALL {
            for step in [false, true] {
                let step = step && c != Command::Predict;
                let off = segments_cycle_model(&img, c, step, false, None).unwrap();
                let whole = match c {
                    Command::Update { rows, form } if step => step_cycle_model(&img, rows, form, None).unwrap(),
                    _ => cycle_model(&img, c, None).unwrap(),
                };
                assert_eq!(off, [whole], "L = {lanes}, {c:?}, step {step}");
                let on = segments_cycle_model(&img, c, step, true, None).unwrap();
                let (ops, pause) = run_ops(&img, c, step).unwrap();
                if c == Command::Predict {
                    assert_eq!((on, pause), (off, None));
                    continue;
                }
                let k = pause.unwrap();
                let code = c.compile(&MemMap::new());
                assert_eq!(k - (ops.len() - code.ops.len()), code.pause.unwrap(), "{c:?}");
                let Command::Update { rows, .. } = c else { unreachable!() };
                // The innovation's ops: one per element of M and of S's triangle.
                assert_eq!(code.pause.unwrap(), 25 * rows + rows * (rows + 1) / 2);
                assert_eq!(on.len(), 2);
                assert_eq!(on[0].macs + on[1].macs, whole.macs);
                assert_eq!(on[0].lane_commands + on[1].lane_commands, whole.lane_commands);
                let extra = on[0].cycles + on[1].cycles - whole.cycles;
                assert!(extra <= ISSUE_TO_WRITE + 1, "L = {lanes}, {c:?}: {extra} clocks for the pause");
                if lanes == 1 && rows == N_MEAS && step {
                    println!(
                        "L = {lanes}, {c:?} step: {} + {} = {} cycles gated, {} ungated (+{extra})",
                        on[0].cycles,
                        on[1].cycles,
                        on[0].cycles + on[1].cycles,
                        whole.cycles
                    );
                }
            }
        }
    }
}
