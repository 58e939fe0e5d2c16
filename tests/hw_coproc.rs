//! The coprocessor (GitHub issue #4): the microcode ROM, the RustHDL core behind the AHB-Lite
//! slave, and the `rtl` engine that reaches it only through the M3 driver.
//!
//! * The ROM decodes to what the encoder made of the microcode, and executed with the lane's
//!   integer semantics it computes what the sequencer model (`Machine`) computes.
//! * After every command the circuit's memory, read back over the bus, equals `Machine`'s
//!   word for word (random inputs; real steps of the vendored trace; failing Cholesky
//!   pivots), and CYCLES equals the cycle model of `qekf::hw::ucode`.
//! * A soft reset in the middle of a command leaves a core that runs the next one exactly.
//! * `hdl/` holds the generated top for W = 26 and the vendored-trace plan; it lints clean
//!   with `verilator --lint-only -Wall` (no waiver), its Verilog in Icarus gives the RustHDL
//!   circuit's AHB outputs on every clock of a bus session (writes, predict, update, reads,
//!   error responses), and yosys `synth_ecp5` maps its memories to block RAM and the lane to
//!   DSP blocks (the resource counts are printed).
//!
//! That `hdl/` holds this Verilog is tests/codegen.rs (regenerate with `qekf codegen`).

use std::process::Command as Process;
use std::sync::OnceLock;

use qekf::ekf::{self, CovarianceEngine, Filter, LossPolicy, Variant};
use qekf::hw::coproc::{generate_coproc_verilog, top_module_name, DEFAULT_WORD_BITS};
use qekf::hw::rtl::RtlCoprocessor;
use qekf::hw::ucode::{cycle_model, Command, RomExecutor, UcodeImage};
use qekf::hw::verify::{self, INSTALL_HINT};
use qekf::qmodel::coproc::{CoprocEngine, Coprocessor, ModelCoprocessor};
use qekf::qmodel::microcode::{Machine, MachineError, MemMap};
use qekf::qmodel::{Ranges, ScalingPlan, UpdateForm};
use qekf::setup::Setup;
use qekf::trace::Trace;
use qekf_core::program::{Buf, N_MEAS, N_STATE};
use qekf_core::qformat::Rounding;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

#[path = "common/outliers.rs"]
mod outliers;
use outliers::{outlier_thresholds, outlier_trace};

fn ranges() -> &'static Ranges {
    static R: OnceLock<Ranges> = OnceLock::new();
    R.get_or_init(|| Ranges::calibrate(&Setup::vendored().unwrap(), &Trace::vendored().unwrap(), true))
}

fn plan(w: u32) -> ScalingPlan {
    ranges().plan(w, Rounding::Nearest, 1).unwrap()
}

/// The update commands of the ROM (every command but the prediction).
fn updates() -> impl Iterator<Item = Command> {
    Command::ALL.into_iter().filter(|&c| c != Command::Predict)
}

// ---------------------------------------------------------------------------------------------
// The ROM
// ---------------------------------------------------------------------------------------------

#[test]
fn rom_decodes_to_the_encoded_microcode() {
    for w in [16, 26, 32] {
        let plan = plan(w);
        let img = UcodeImage::for_plan(&plan, 1).unwrap();
        for c in Command::ALL {
            assert_eq!(img.decode(c).unwrap(), img.expected(&plan.formats, c).unwrap(), "W = {w}, {c:?}");
            assert_eq!(img.decode(c).unwrap().len(), c.compile(&MemMap::new()).ops.len());
        }
        // The published updates share the symmetric ones' innovation and Cholesky.
        assert!(img.commands[2].op_jump_at != 0 && img.commands[4].op_jump_at != 0);
        assert!(img.ops.len() < 1 << qekf::hw::ucode::OP_PTR_BITS && img.terms.len() < 1 << qekf::hw::ucode::TERM_PTR_BITS);
    }
}

#[test]
fn in_place_updates_load_their_addend_from_dst_without_a_term_word() {
    use qekf::hw::ucode::{First, RomOp};
    use qekf::qmodel::microcode::Op;
    let img = UcodeImage::for_plan(&plan(DEFAULT_WORD_BITS), 1).unwrap();
    let map = MemMap::new();
    for c in updates() {
        let code = c.compile(&map);
        let rom = img.decode(c).unwrap();
        let mut own = 0;
        for (op, r) in code.ops.iter().zip(&rom) {
            if let (Op::Dot { dst, addend, .. }, RomOp::Dot { first, reads, dst: rdst, .. }) = (op, r) {
                let in_place = addend.is_some_and(|(_, a)| a == *dst);
                assert_eq!(*first == First::LoadDst, in_place, "{c:?}: {op:?}");
                if in_place {
                    own += 1;
                    assert_eq!(reads[0], [(*rdst, 0)]);
                }
            }
        }
        // P -= G G^T (or K M^T): one in-place dot per element of P's triangle.
        assert_eq!(own, N_STATE * (N_STATE + 1) / 2, "{c:?}");
    }
    // Every term word the ROM holds is read by exactly one lane command, scale or serial op of
    // some command (the shared prefixes once): the in-place loads have none.
    let words: usize = Command::ALL
        .iter()
        .map(|&c| img.commands[c.index()])
        .zip(Command::ALL)
        .filter(|(e, _)| e.term_jump_at == 0)
        .map(|(_, c)| {
            img.decode(c)
                .unwrap()
                .iter()
                .map(|op| match op {
                    RomOp::Dot { first, reads, .. } => reads.len() - (*first == First::LoadDst) as usize,
                    _ => 1,
                })
                .sum::<usize>()
        })
        .sum();
    let shared_tails: usize = Command::ALL
        .iter()
        .filter(|&&c| img.commands[c.index()].term_jump_at != 0)
        .map(|&c| {
            let e = img.commands[c.index()];
            let total: usize = img
                .decode(c)
                .unwrap()
                .iter()
                .map(|op| match op {
                    RomOp::Dot { first, reads, .. } => reads.len() - (*first == First::LoadDst) as usize,
                    _ => 1,
                })
                .sum();
            total - (e.term_jump_at - e.term_start) as usize
        })
        .sum();
    assert_eq!(img.terms.len(), words + shared_tails + 1, "term words (+ the pad word)");
}

/// Random words for every buffer, and for an update a positive-definite P and S.
fn random_memory(rng: &mut StdRng, plan: &ScalingPlan, for_update: bool) -> Vec<i64> {
    let map = MemMap::new();
    let w = plan.word_bits;
    let mut mem: Vec<i64> = (0..map.words).map(|_| rng.gen_range(-(1i64 << (w - 6))..(1 << (w - 6)))).collect();
    if for_update {
        let put = |mem: &mut Vec<i64>, b: Buf, a: u16, v: f64| {
            mem[a as usize] = plan.formats[b as usize].from_f64(v, Rounding::Nearest).unwrap().0;
        };
        for i in 0..N_STATE {
            for j in 0..=i {
                let v = if i == j { rng.gen_range(0.2..1.0) } else { rng.gen_range(-0.01..0.01) };
                put(&mut mem, Buf::P, map.p(i, j), v);
            }
        }
        for r in 0..N_MEAS {
            for j in 0..N_STATE {
                if let Some(a) = map.h(r, j) {
                    put(&mut mem, qekf_core::program::h_buf(r), a, rng.gen_range(-0.5..0.5));
                }
            }
            put(&mut mem, Buf::R, map.vec(Buf::R, r), rng.gen_range(0.5..1.5));
            put(&mut mem, Buf::Nu, map.vec(Buf::Nu, r), rng.gen_range(-1.0..1.0));
        }
    }
    mem
}

#[test]
fn rom_executor_equals_the_machine_on_random_inputs() {
    let mut rng = StdRng::seed_from_u64(4);
    for w in [16, 26, 32] {
        let plan = plan(w);
        let img = UcodeImage::for_plan(&plan, 1).unwrap();
        for round in 0..3 {
            for c in Command::ALL {
                let mem = random_memory(&mut rng, &plan, c != Command::Predict);
                let mut m = Machine::new(plan.formats, plan.rounding);
                m.mem = mem.clone();
                let mut ex = RomExecutor::new(mem.len());
                ex.mem = mem;
                let r1 = m.run(&c.compile(&m.map));
                let r2 = ex.run(&img, c);
                match (&r1, &r2) {
                    (Ok(()), Ok(())) => {}
                    (Err(MachineError::NotPositiveDefinite { pivot: a }), Err(qekf::hw::ucode::ExecError::NotPositiveDefinite { pivot: b })) => {
                        assert_eq!(*a as u32, *b)
                    }
                    _ => panic!("W = {w}, {c:?}: machine {r1:?}, ROM {r2:?}"),
                }
                if c != Command::Predict && round == 0 && w >= 26 {
                    assert!(r1.is_ok(), "W = {w}, {c:?}: the random inputs should be positive definite");
                }
                assert!(m.mem == ex.mem, "W = {w}, {c:?}: memories differ");
                assert_eq!(m.stats.total_saturations(), ex.saturations, "W = {w}, {c:?}");
                assert_eq!(m.stats.acc_overflows, ex.acc_overflows, "W = {w}, {c:?}");
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// The circuit
// ---------------------------------------------------------------------------------------------

/// Reads the whole memory back over the bus and compares it with the model's.
fn assert_same_memory(rtl: &mut RtlCoprocessor, model: &mut ModelCoprocessor, what: &str) {
    for a in 0..model.machine.mem.len() {
        let got = rtl.read_word(a as u16).unwrap();
        let want = model.machine.mem[a];
        assert!(got == want, "{what}: word {a} ({:?}) is {got} in the RTL, {want} in the model", MemMap::new().buffer_of(a as u16));
    }
}

fn assert_cycles_as_modelled(rtl: &RtlCoprocessor, what: &str) {
    let rec = *rtl.last_command().unwrap();
    let model = rtl.modelled_cycles(&rec).unwrap();
    assert_eq!(rec.cycles as u64, model, "{what}: CYCLES vs the cycle model");
}

#[test]
fn rtl_memory_equals_the_machine_after_every_command_on_random_inputs() {
    for lanes in [1, 2, 4, 8] {
        rtl_memory_equals_the_machine_at(lanes, if lanes == 1 { 2 } else { 1 });
    }
}

/// Every command on random memory, `rounds` times, on the circuit with `lanes` MAC lanes.
fn rtl_memory_equals_the_machine_at(lanes: u32, rounds: usize) {
    let plan = plan(DEFAULT_WORD_BITS);
    let mut rtl = RtlCoprocessor::new(&plan, lanes).unwrap();
    let mut model = ModelCoprocessor::new(&plan);
    let mut rng = StdRng::seed_from_u64(26 + lanes as u64);
    for round in 0..rounds {
        for c in Command::ALL {
            let mem = random_memory(&mut rng, &plan, c != Command::Predict);
            for (a, &v) in mem.iter().enumerate() {
                rtl.write_word(a as u16, v).unwrap();
                model.write_word(a as u16, v).unwrap();
            }
            let (r1, r2) = match c {
                Command::Predict => (rtl.predict(), model.predict()),
                Command::Update { rows, form } => (rtl.update(rows, form), model.update(rows, form)),
            };
            let what = format!("L = {lanes}, round {round}, {c:?}");
            match (&r1, &r2) {
                (Ok(()), Ok(())) => {}
                (Err(ekf::EngineError::NotPositiveDefinite { pivot: a, .. }), Err(ekf::EngineError::NotPositiveDefinite { pivot: b, .. })) => {
                    assert_eq!(a, b, "{what}")
                }
                _ => panic!("{what}: rtl {r1:?}, model {r2:?}"),
            }
            assert_same_memory(&mut rtl, &mut model, &what);
            assert_cycles_as_modelled(&rtl, &what);
            let rec = rtl.last_command().unwrap();
            println!("{what}: {} cycles, {} saturations, {} bus clocks", rec.cycles, rec.saturations, rec.bus_clocks);
        }
    }
    assert_eq!(rtl.stats().total_saturations(), model.stats().total_saturations());
    let bus = rtl.bus_counters();
    println!("{} clocks, {} transfers, {:.0} clocks/s", bus.clocks, bus.transfers, bus.clocks_per_second());
}

/// Both engines through the filter, step by step: the same states, covariances and reports.
fn replay_both(w: u32, form: UpdateForm, steps: usize) -> (RtlCoprocessor, usize) {
    replay_both_gated(w, form, steps, Some(qekf_core::gate::DEFAULT_THRESHOLDS))
}

/// [`replay_both`] with the gate `gate` (`None`: off).
fn replay_both_gated(w: u32, form: UpdateForm, steps: usize, gate: Option<qekf_core::gate::Thresholds>) -> (RtlCoprocessor, usize) {
    let plan = plan(w);
    let setup = Setup::vendored().unwrap();
    let trace = Trace::vendored().unwrap();
    let mut rtl =
        Filter::new(setup.clone(), Variant::Published, LossPolicy::ReuseLast, CoprocEngine::new(RtlCoprocessor::new(&plan, 1).unwrap(), &plan, form))
            .with_gate(gate);
    let mut model =
        Filter::new(setup, Variant::Published, LossPolicy::ReuseLast, CoprocEngine::new(ModelCoprocessor::new(&plan), &plan, form)).with_gate(gate);
    rtl.initialise(&trace.samples[0]);
    model.initialise(&trace.samples[0]);
    let mut failures = 0;
    for (k, s) in trace.samples[1..=steps].iter().enumerate() {
        let a = rtl.step(s);
        let b = model.step(s);
        let what = format!("W = {w}, {form:?}, step {}", k + 1);
        match (&a.failure, &b.failure) {
            (None, None) => {}
            (Some(ekf::EngineError::NotPositiveDefinite { pivot: p, .. }), Some(ekf::EngineError::NotPositiveDefinite { pivot: q, .. })) => {
                assert_eq!(p, q, "{what}: failing pivot");
                failures += 1;
            }
            _ => panic!("{what}: rtl {:?}, model {:?}", a.failure, b.failure),
        }
        assert_eq!((a.rows, a.imu, a.camera), (b.rows, b.imu, b.camera), "{what}");
        assert!(rtl.x == model.x, "{what}: states differ");
        assert!(rtl.engine.covariance() == model.engine.covariance(), "{what}: covariances differ");
        assert_eq!(rtl.engine.stats().total_saturations(), model.engine.stats().total_saturations(), "{what}");
        // The whole memory, read over the bus, after the step's last command.
        assert_same_memory(&mut rtl.engine.coproc, &mut model.engine.coproc, &what);
        assert_cycles_as_modelled(&rtl.engine.coproc, &what);
    }
    (rtl.engine.coproc, failures)
}

#[test]
fn rtl_replays_the_vendored_trace_like_the_model() {
    for form in [UpdateForm::Symmetric, UpdateForm::Published] {
        let (rtl, failures) = replay_both(DEFAULT_WORD_BITS, form, 3);
        assert_eq!(failures, 0);
        // Every step is one command (CTRL.START_STEP): the prediction and the update.
        let (ns, cs) = rtl.cycles_of(|r| r.with_predict);
        assert_eq!((ns, rtl.commands.len()), (3, 3), "{:?}", rtl.commands);
        let bus = rtl.bus_counters();
        println!("W = 26, {form:?}: {} cycles per step; {} clocks in all, {:.0} clocks/s", cs / ns, bus.clocks, bus.clocks_per_second());
    }
}

#[test]
fn failing_cholesky_pivots_are_the_models() {
    // With the gate off (the published filter), on the vendored trace's plan: W = 16 fails from
    // step 1; W = 18 symmetric at steps 2 and 4, published at step 4. (With the gate on, its
    // decisions at W = 18 exclude the rows whose pivots would fail.)
    for (w, form, steps) in [(16, UpdateForm::Symmetric, 1), (18, UpdateForm::Symmetric, 3), (18, UpdateForm::Published, 4)] {
        let (rtl, failures) = replay_both_gated(w, form, steps, None);
        assert!(failures > 0, "W = {w}, {form:?}: expected a failing pivot");
        assert!(rtl.commands.iter().any(|r| r.not_pd.is_some()));
    }
}

#[test]
fn a_pivot_failing_mid_cholesky_stops_the_command_where_the_models_do() {
    // Row `j` of H~ zero and R~_j the most negative word: S_jj < 0 while the pivots before it
    // pass, so the Cholesky fails at pivot j with its serial ops before it in flight beside the
    // issue (issue #14 part 3). Nothing after the failing square root may run: the memory
    // (L, the scratch words, inv_d), SAT_COUNT and CYCLES are the models' at every L.
    let plan = plan(DEFAULT_WORD_BITS);
    let map = MemMap::new();
    for lanes in [1, 2, 4, 8] {
        let mut rtl = RtlCoprocessor::new(&plan, lanes).unwrap();
        let mut model = ModelCoprocessor::new(&plan);
        let mut rng = StdRng::seed_from_u64(140 + lanes as u64);
        for (j, form) in [(5, UpdateForm::Symmetric), (1, UpdateForm::Published), (13, UpdateForm::Symmetric)] {
            let mut mem = random_memory(&mut rng, &plan, true);
            for c in 0..N_STATE {
                if let Some(a) = map.h(j, c) {
                    mem[a as usize] = 0;
                }
            }
            let r_fmt = plan.formats[Buf::R as usize];
            mem[map.vec(Buf::R, j) as usize] = -((1i64 << (r_fmt.word_bits - 1)) - 1);
            // Row j + 1 of H~ at its largest (its column of M, its row of S and L: words the
            // pivots up to j do not read, computed before the failure or, L's, not at all).
            if j + 1 < N_MEAS {
                let h_fmt = plan.formats[qekf_core::program::h_buf(j + 1) as usize];
                for c in 0..N_STATE {
                    if let Some(a) = map.h(j + 1, c) {
                        mem[a as usize] = (1i64 << (h_fmt.word_bits - 1)) - 1;
                    }
                }
            }
            for (a, &v) in mem.iter().enumerate() {
                rtl.write_word(a as u16, v).unwrap();
                model.write_word(a as u16, v).unwrap();
            }
            let before = model.stats().total_saturations();
            let (r1, r2) = (rtl.update(N_MEAS, form), model.update(N_MEAS, form));
            let what = format!("L = {lanes}, pivot {j}, {form:?}");
            match (&r1, &r2) {
                (Err(ekf::EngineError::NotPositiveDefinite { pivot: a, .. }), Err(ekf::EngineError::NotPositiveDefinite { pivot: b, .. })) => {
                    assert_eq!((*a, *b), (j, j), "{what}");
                }
                _ => panic!("{what}: rtl {r1:?}, model {r2:?}"),
            }
            let rec = *rtl.last_command().unwrap();
            assert_eq!(rec.not_pd, Some(j as u32), "{what}");
            // SAT_COUNT (the driver does not read it after a failing pivot).
            let sat_count = rtl.reg(&qekf_core::regmap::SAT_COUNT).unwrap() as u64;
            assert_eq!(sat_count, model.stats().total_saturations() - before, "{what}: SAT_COUNT");
            assert_same_memory(&mut rtl, &mut model, &what);
            assert_cycles_as_modelled(&rtl, &what);
            println!("{what}: {} cycles, SAT_COUNT {sat_count}", rec.cycles);
        }
    }
}

fn w_half(plan: &ScalingPlan) -> u64 {
    plan.word_bits as u64 / 2
}

#[test]
fn soft_reset_mid_command_leaves_a_working_core() {
    // A driver re-init (soft reset) while an update runs, then the same command again.
    let plan = plan(DEFAULT_WORD_BITS);
    let mut model = ModelCoprocessor::new(&plan);
    let mut rng = StdRng::seed_from_u64(7);
    let mem = random_memory(&mut rng, &plan, true);
    let mut bus = qekf::hw::rtl::AhbMaster::new(&UcodeImage::for_plan(&plan, 1).unwrap()).unwrap();
    let ctrl = qekf_core::regmap::CTRL.offset;
    for (a, &v) in mem.iter().enumerate() {
        bus.transfer(true, qekf_core::regmap::MEM.word_offset(a as u32), v as u32).unwrap();
        model.write_word(a as u16, v).unwrap();
    }
    let cfg = qekf_core::regmap::ctrl_word(14, UpdateForm::Symmetric, false);
    bus.transfer(true, ctrl, cfg | qekf_core::regmap::CTRL_START_UPDATE.mask()).unwrap();
    // Into the Cholesky (the first square root running), then reset.
    let img = UcodeImage::for_plan(&plan, 1).unwrap();
    let to_sqrt = cycle_model(&img, Command::Update { rows: 14, form: UpdateForm::Symmetric }, Some(0)).unwrap().cycles;
    bus.idle(to_sqrt - w_half(&plan) - 3).unwrap();
    bus.transfer(true, ctrl, qekf_core::regmap::CTRL_SOFT_RESET.mask()).unwrap();
    bus.idle(2).unwrap();
    let st = bus.transfer(false, qekf_core::regmap::STATUS.offset, 0).unwrap();
    assert_eq!(st & qekf_core::regmap::STATUS_BUSY.mask(), 0, "busy after a soft reset");
    // P is untouched by the aborted update (written only after the Cholesky): restore the
    // work buffers the aborted command wrote, run the update to completion.
    for (a, &v) in mem.iter().enumerate() {
        bus.transfer(true, qekf_core::regmap::MEM.word_offset(a as u32), v as u32).unwrap();
    }
    bus.transfer(true, ctrl, cfg | qekf_core::regmap::CTRL_START_UPDATE.mask()).unwrap();
    let mut polls = 0;
    while bus.transfer(false, qekf_core::regmap::STATUS.offset, 0).unwrap() & qekf_core::regmap::STATUS_DONE.mask() == 0 {
        polls += 1;
        assert!(polls < 100_000);
    }
    model.update(14, UpdateForm::Symmetric).unwrap();
    let w = plan.word_bits;
    for a in 0..mem.len() {
        let got = bus.transfer(false, qekf_core::regmap::MEM.word_offset(a as u32), 0).unwrap() as i32 as i64;
        assert_eq!((got << (64 - w)) >> (64 - w), model.machine.mem[a], "word {a}");
    }
    let cycles = bus.transfer(false, qekf_core::regmap::CYCLES.offset, 0).unwrap();
    let model_cycles =
        cycle_model(&UcodeImage::for_plan(&plan, 1).unwrap(), Command::Update { rows: 14, form: UpdateForm::Symmetric }, None).unwrap();
    assert_eq!(cycles as u64, model_cycles.cycles);
}

#[test]
fn cycle_counts_against_the_mac_bound() {
    let img = UcodeImage::for_plan(&plan(DEFAULT_WORD_BITS), 1).unwrap();
    let p = cycle_model(&img, Command::Predict, None).unwrap();
    println!("predict: {p:?}");
    // The busy clocks before the first issue (the prefetch queues fill: the first issue is in
    // cycle START_ISSUE) and the last command's write-back latency.
    let drain = qekf::hw::ucode::START_ISSUE + qekf::hw::ucode::ISSUE_TO_WRITE;
    for c in updates() {
        let u = cycle_model(&img, c, None).unwrap();
        println!("{c:?}: {u:?}; step with predict {} cycles for {} MACs", p.cycles + u.cycles, p.macs + u.macs);
        assert_eq!(u.cycles, u.lane_commands + u.stalls + u.serial + drain, "{c:?}: the cycle model's parts");
    }
    assert_eq!(p.stalls, 0, "the prediction streams without a stall");
    // Cycle START_ISSUE issues the first command; the last one's word is written
    // ISSUE_TO_WRITE clocks after it.
    assert_eq!(p.cycles, p.lane_commands + drain);
}

// ---------------------------------------------------------------------------------------------
// The Verilog
// ---------------------------------------------------------------------------------------------

fn default_image() -> UcodeImage {
    UcodeImage::for_plan(&plan(DEFAULT_WORD_BITS), 1).unwrap()
}

#[test]
fn coprocessor_top_is_lint_clean() {
    // Every lane count built (hdl/ holds L = 1's, which scripts/test.sh lints as committed).
    for lanes in qekf::hw::ucode::SUPPORTED_LANES {
        let files = generate_coproc_verilog(&UcodeImage::for_plan(&plan(DEFAULT_WORD_BITS), lanes).unwrap()).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let top = top_module_name(DEFAULT_WORD_BITS, lanes);
        let sources: Vec<_> = files.iter().filter(|(n, _)| n.ends_with(".v")).cloned().collect();
        if let Err(e) = verify::lint(&sources, &top, dir.path()) {
            panic!("verilator --lint-only -Wall on {top}: {e}");
        }
    }
}

#[test]
fn ecp5_synthesis_maps_memories_to_block_ram_and_the_lane_to_dsp() {
    let files = generate_coproc_verilog(&default_image()).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let mut sources = Vec::new();
    for (name, text) in &files {
        std::fs::write(dir.path().join(name), text).unwrap();
        if name.ends_with(".v") {
            sources.push(name.clone());
        }
    }
    let top = top_module_name(DEFAULT_WORD_BITS, 1);
    let script = format!("read_verilog {}; synth_ecp5 -top {top}; stat", sources.join(" "));
    let out = match Process::new("yosys").arg("-p").arg(&script).current_dir(dir.path()).output() {
        Ok(o) => o,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            panic!("`yosys` is not installed; install the HDL tools with: {INSTALL_HINT}")
        }
        Err(e) => panic!("yosys: {e}"),
    };
    let text = String::from_utf8_lossy(&out.stdout).to_string() + &String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "yosys synth_ecp5 failed:\n{text}");
    let count = |cell: &str| -> usize {
        text.lines().filter(|l| l.trim_start().starts_with(cell)).filter_map(|l| l.split_whitespace().last()?.parse().ok()).next_back().unwrap_or(0)
    };
    let (lut, ff, dsp, bram) = (count("LUT4"), count("TRELLIS_FF"), count("MULT18X18D"), count("DP16KD"));
    println!("synth_ecp5 {top}: {lut} LUT4, {ff} TRELLIS_FF, {dsp} MULT18X18D, {bram} DP16KD");
    assert!(dsp > 0, "no DSP blocks:\n{text}");
    // Two memory copies and the two ROMs, each at least one block.
    assert!(bram >= 4, "memories not in block RAM:\n{text}");
    assert!(text.contains("Number of memories:               0") || !text.contains("$mem"), "an unmapped memory:\n{text}");
}

/// The AHB pins of a session of bus transfers, as the RustHDL circuit sees them, replayed
/// through the generated Verilog in Icarus: the outputs agree on every clock.
#[test]
fn generated_verilog_matches_the_rusthdl_circuit_clock_by_clock() {
    use qekf::hw::rtl::AhbMaster;
    use qekf::hw::verify::{first_mismatch, run_hdl, Port, Simulator};
    use qekf_core::regmap::{self, MEM};
    let plan = plan(DEFAULT_WORD_BITS);
    let img = UcodeImage::for_plan(&plan, 1).unwrap();
    let mut bus = AhbMaster::new(&img).unwrap();
    // Record from a reset: the Verilog starts from its initial values, which are the reset values.
    bus.trace = Some(Vec::new());
    bus.reset().unwrap();
    let mut rng = StdRng::seed_from_u64(11);
    let mem = random_memory(&mut rng, &plan, true);
    for (a, &v) in mem.iter().enumerate() {
        bus.transfer(true, MEM.word_offset(a as u32), v as u32).unwrap();
    }
    let run = |bus: &mut AhbMaster, ctrl: u32| {
        bus.transfer(true, regmap::CTRL.offset, ctrl).unwrap();
        while bus.transfer(false, regmap::STATUS.offset, 0).unwrap() & regmap::STATUS_DONE.mask() == 0 {}
        bus.transfer(true, regmap::STATUS.offset, regmap::STATUS_DONE.mask()).unwrap();
        for r in [regmap::CYCLES, regmap::ERROR, regmap::SAT_COUNT] {
            bus.transfer(false, r.offset, 0).unwrap();
        }
    };
    run(&mut bus, regmap::ctrl_word(14, UpdateForm::Symmetric, true) | regmap::CTRL_START_PREDICT.mask());
    let cfg = regmap::ctrl_word(6, UpdateForm::Published, false);
    bus.transfer(true, regmap::CTRL.offset, cfg).unwrap();
    run(&mut bus, cfg | regmap::CTRL_START_UPDATE.mask());
    for a in 0..mem.len() {
        bus.transfer(false, MEM.word_offset(a as u32), 0).unwrap();
    }
    // Misuse: an unmapped word and a misaligned address (ERROR responses).
    assert!(bus.transfer(false, MEM.word_offset(mem.len() as u32), 0).is_err());
    assert!(bus.transfer(true, 0x2, 0).is_err());
    let trace = bus.trace.take().unwrap();

    let p = |name, bits| Port { name, bits };
    let ins = [
        p("hresetn", 1),
        p("hsel", 1),
        p("haddr", qekf::hw::ahb::ADDR_BITS as u32),
        p("htrans", 2),
        p("hwrite", 1),
        p("hsize", 3),
        p("hwdata", 32),
        p("hready", 1),
    ];
    let outs = [p("hrdata", 32), p("hreadyout", 1), p("hresp", 1), p("irq", 1)];
    let vectors: Vec<Vec<u128>> = trace
        .iter()
        .map(|(i, _)| {
            vec![
                i.hresetn as u128,
                i.hsel as u128,
                i.haddr as u128,
                i.htrans as u128,
                i.hwrite as u128,
                i.hsize as u128,
                i.hwdata as u128,
                i.hready as u128,
            ]
        })
        .collect();
    let expected: Vec<Vec<u128>> = trace.iter().map(|(_, o)| vec![o.hrdata as u128, o.hreadyout as u128, o.hresp as u128, o.irq as u128]).collect();

    let top = top_module_name(DEFAULT_WORD_BITS, 1);
    let dir = tempfile::tempdir().unwrap();
    let mut sources = Vec::new();
    for (name, text) in generate_coproc_verilog(&img).unwrap() {
        if name.ends_with(".v") {
            sources.push((name, text));
        } else {
            std::fs::write(dir.path().join(&name), text).unwrap();
        }
    }
    // The testbench clocks a port named `clock`.
    let wrapper = format!(
        "module qekf_coproc_clocked(input clock, input hresetn, input hsel, input [{am1}:0] haddr, input [1:0] htrans,\n\
         input hwrite, input [2:0] hsize, input [31:0] hwdata, input hready, output [31:0] hrdata, output hreadyout,\n\
         output hresp, output irq);\n\
         {top} dut(.hclk(clock), .hresetn(hresetn), .hsel(hsel), .haddr(haddr), .htrans(htrans), .hwrite(hwrite),\n\
         .hsize(hsize), .hwdata(hwdata), .hready(hready), .hrdata(hrdata), .hreadyout(hreadyout), .hresp(hresp), .irq(irq));\n\
         endmodule\n",
        am1 = qekf::hw::ahb::ADDR_BITS - 1
    );
    sources.push(("qekf_coproc_clocked.v".into(), wrapper));
    let t = std::time::Instant::now();
    let got = match run_hdl(Simulator::Icarus, &sources, "qekf_coproc_clocked", &ins, &outs, &vectors, dir.path()) {
        Ok(g) => g,
        Err(e) => panic!("icarus: {e}"),
    };
    println!("{} clocks through Icarus in {:.1} s", vectors.len(), t.elapsed().as_secs_f64());
    if let Some(m) = first_mismatch(&outs, &expected, &got) {
        panic!("generated Verilog differs from the RustHDL circuit: {m}");
    }
}

#[test]
fn an_unbuilt_word_length_is_an_error_naming_the_built_ones() {
    let e = RtlCoprocessor::new(&plan(20), 1).unwrap_err().to_string();
    assert!(e.contains("word width 20 not supported"), "{e}");
    assert!(e.contains(&format!("{:?}", qekf::hw::coproc::COPROC_WORD_BITS)), "{e}");
    // Lanes: built at the default width only; an encoder limit elsewhere.
    let e = RtlCoprocessor::new(&plan(16), 2).unwrap_err().to_string();
    assert!(e.contains("2 MAC lanes not supported") && e.contains("[1]"), "{e}");
    let e = RtlCoprocessor::new(&plan(DEFAULT_WORD_BITS), 16).unwrap_err().to_string();
    assert!(e.contains("16 MAC lanes not supported"), "{e}");
    let e = qekf::hw::mac::MacGeometry::new(40, 90).unwrap_err().to_string();
    assert!(e.contains("8 to 32 bits"), "{e}");
}

#[test]
fn a_step_command_is_the_prediction_then_the_update_in_one() {
    for lanes in [1, 4] {
        step_command_at(lanes);
    }
}

fn step_command_at(lanes: u32) {
    use qekf::hw::ucode::step_cycle_model;
    let plan = plan(DEFAULT_WORD_BITS);
    let mut rtl = RtlCoprocessor::new(&plan, lanes).unwrap();
    let mut model = ModelCoprocessor::new(&plan);
    let mut rng = StdRng::seed_from_u64(104);
    let mut completed = 0;
    for c in updates() {
        let Command::Update { rows, form } = c else { unreachable!() };
        let mem = random_memory(&mut rng, &plan, true);
        for (a, &v) in mem.iter().enumerate() {
            rtl.write_word(a as u16, v).unwrap();
            model.write_word(a as u16, v).unwrap();
        }
        let r1 = rtl.step(rows, form);
        let r2 = model.predict().and_then(|()| model.update(rows, form));
        let what = format!("L = {lanes}, step, {c:?}");
        match (&r1, &r2) {
            (Ok(()), Ok(())) => completed += 1,
            (Err(ekf::EngineError::NotPositiveDefinite { pivot: a, .. }), Err(ekf::EngineError::NotPositiveDefinite { pivot: b, .. })) => {
                assert_eq!(a, b, "{what}")
            }
            _ => panic!("{what}: rtl {r1:?}, model {r2:?}"),
        }
        assert_same_memory(&mut rtl, &mut model, &what);
        let rec = *rtl.last_command().unwrap();
        assert!(rec.with_predict && rec.command == c, "{what}: {rec:?}");
        let m = step_cycle_model(rtl.image(), rows, form, rec.not_pd).unwrap();
        assert_eq!(rec.cycles as u64, m.cycles, "{what}: CYCLES vs the step's cycle model");
        assert_eq!(rtl.modelled_cycles(&rec).unwrap(), m.cycles);
        println!("{what}: {} cycles, stopped at {:?}", rec.cycles, rec.not_pd);
        if rec.not_pd.is_none() {
            // One command: the prediction's drain is saved, nothing else changes.
            let p = cycle_model(rtl.image(), Command::Predict, None).unwrap();
            let u = cycle_model(rtl.image(), c, None).unwrap();
            assert_eq!(m.macs, p.macs + u.macs, "{what}");
            assert!(m.cycles < p.cycles + u.cycles, "{what}: {m:?} vs {p:?} + {u:?}");
        }
    }
    assert!(completed > 0, "at least one random step ran to the end");
    assert!(rtl.step(7, UpdateForm::Symmetric).is_err(), "7 rows is refused");
}

/// The engine starts the prediction with the update as one step command, and on its own when
/// a step has no update (no IMU sample seen yet): the same states as the fixed-point model,
/// which runs every phase as it comes.
#[test]
fn steps_without_an_update_run_the_prediction_alone() {
    use qekf::qmodel::FixedEngine;
    let plan = plan(DEFAULT_WORD_BITS);
    let mut trace = Trace::vendored().unwrap();
    trace.samples.truncate(9);
    for s in &mut trace.samples[..3] {
        s.imu = None;
    }
    trace.samples[5].markers[2] = None;
    let setup = Setup::vendored().unwrap();
    let form = UpdateForm::Symmetric;
    let mut rtl =
        Filter::new(setup.clone(), Variant::Published, LossPolicy::ReuseLast, CoprocEngine::new(RtlCoprocessor::new(&plan, 1).unwrap(), &plan, form));
    let mut fixed = Filter::new(setup, Variant::Published, LossPolicy::ReuseLast, FixedEngine::fixed(&plan, form));
    let a = ekf::replay(&mut rtl, &trace, |_| {});
    let b = ekf::replay(&mut fixed, &trace, |_| {});
    assert_eq!(a.reports.iter().map(|r| r.rows).collect::<Vec<_>>(), [0, 0, 14, 14, 14, 14, 14, 14]);
    for (k, (x, y)) in a.rows.iter().zip(&b.rows).enumerate() {
        assert_eq!(x.x, y.x, "state at k = {k}");
        assert_eq!(x.p_diag, y.p_diag, "P diagonal at k = {k}");
    }
    let cmds = &rtl.engine.coproc.commands;
    assert_eq!(cmds.iter().filter(|c| c.command == Command::Predict).count(), 2, "{cmds:?}");
    assert_eq!(cmds.iter().filter(|c| c.with_predict).count(), 6, "{cmds:?}");
    assert_eq!(cmds.len(), 8);
}

// ---------------------------------------------------------------------------------------------
// The innovation gate: pause, host patches, resume
// ---------------------------------------------------------------------------------------------

/// A coprocessor's word accesses for `coproc_gate::gate_paused`.
struct Words<'a, C>(&'a mut C);

impl<C: Coprocessor> qekf_core::coproc_gate::WordPort for Words<'_, C> {
    type Error = ekf::EngineError;
    fn read_word(&mut self, addr: u16) -> Result<i64, ekf::EngineError> {
        self.0.read_word(addr)
    }
    fn write_word(&mut self, addr: u16, raw: i64) -> Result<(), ekf::EngineError> {
        self.0.write_word(addr, raw)
    }
}

/// Gated updates (and a gated step) on random memory: at the pause the circuit's memory is the
/// model's (M and S written, nothing else); the host's gate (every gyro and marker group
/// rejected, the accelerometer's kept) patches both alike; after the resume the memory and
/// every segment's CYCLES are the model's.
#[test]
fn gated_commands_pause_patch_and_resume_like_the_model() {
    use qekf_core::gate::Thresholds;
    let plan = plan(DEFAULT_WORD_BITS);
    let th = Thresholds { gyro: -1.0, acc: f64::INFINITY, marker: -1.0 };
    for lanes in [1, 4] {
        let mut rtl = RtlCoprocessor::new(&plan, lanes).unwrap();
        let mut model = ModelCoprocessor::new(&plan);
        let mut rng = StdRng::seed_from_u64(0x6a7e + lanes as u64);
        let runs: Vec<(Command, bool)> = updates().map(|c| (c, false)).chain([(Command::ALL[1], true)]).collect();
        for (c, step) in runs {
            let Command::Update { rows, form } = c else { unreachable!() };
            let mem = random_memory(&mut rng, &plan, true);
            for (a, &v) in mem.iter().enumerate() {
                rtl.write_word(a as u16, v).unwrap();
                model.write_word(a as u16, v).unwrap();
            }
            let what = format!("L = {lanes}, {c:?}, step {step}");
            if step {
                rtl.step_to_gate(rows, form).unwrap();
                model.step_to_gate(rows, form).unwrap();
            } else {
                rtl.update_to_gate(rows, form).unwrap();
                model.update_to_gate(rows, form).unwrap();
            }
            assert_same_memory(&mut rtl, &mut model, &format!("{what}, paused"));
            // The host's share: R~ and nu~ as written, S's blocks from the bus.
            let map = MemMap::new();
            let mut scratch: Box<qekf_core::program::Memory<i64, qekf_core::datapath::Recip>> = Box::default();
            for r in 0..rows {
                scratch.r[r] = mem[map.vec(Buf::R, r) as usize];
                scratch.nu[r] = mem[map.vec(Buf::Nu, r) as usize];
            }
            let mut scratch2 = scratch.clone();
            let (mut xa, mut xb) = (plan.arith(), plan.arith());
            let da = qekf_core::coproc_gate::gate_paused(&mut xa, &mut scratch, &map, rows, &th, &mut Words(&mut rtl)).unwrap();
            let db = qekf_core::coproc_gate::gate_paused(&mut xb, &mut scratch2, &map, rows, &th, &mut Words(&mut model)).unwrap();
            assert_eq!(da, db, "{what}");
            let groups = qekf_core::gate::groups(rows).len();
            assert_eq!(da.rejected.count_ones() as usize, groups - 1, "{what}: every group but the accelerometer's rejected");
            // No resume while the record waits: a second start is refused.
            assert!(rtl.predict().is_err(), "{what}: a start while paused");
            let (r1, r2) = (rtl.resume(), model.resume());
            match (&r1, &r2) {
                (Ok(()), Ok(())) => {}
                (Err(ekf::EngineError::NotPositiveDefinite { pivot: a, .. }), Err(ekf::EngineError::NotPositiveDefinite { pivot: b, .. })) => {
                    assert_eq!(a, b, "{what}")
                }
                _ => panic!("{what}: rtl {r1:?}, model {r2:?}"),
            }
            assert_same_memory(&mut rtl, &mut model, &format!("{what}, resumed"));
            // The excluded rows' gain columns are exactly zero (the circuit's G).
            if r1.is_ok() {
                let g0 = rtl.read_word(map.base[Buf::G as usize]).unwrap();
                assert_eq!(g0, 0, "{what}: G[0][0] of an excluded gyro row");
            }
            let rec = *rtl.last_command().unwrap();
            let segs = rtl.modelled_segments(&rec).unwrap();
            assert_eq!((rec.with_predict, segs.len()), (step, 2), "{what}: {rec:?}");
            assert_eq!(rec.gate_cycles.map(u64::from), Some(segs[0]), "{what}: CYCLES to the pause");
            assert_eq!(rec.cycles as u64, segs[0] + segs[1], "{what}: CYCLES of the two segments");
            println!("{what}: {} + {} cycles", segs[0], segs[1]);
        }
        // Resume with nothing paused is an error, not a hang.
        assert!(rtl.resume().is_err() && model.resume().is_err());
    }
}

/// The outlier trace with the gate on: the rtl engine's states are the fixed engine's, byte
/// for byte, with the same decision at every step, and groups are rejected.
#[test]
fn outlier_trace_gated_rtl_equals_fixed() {
    let steps = 11;
    let plan = plan(DEFAULT_WORD_BITS);
    let th = outlier_thresholds(&plan, steps);
    let trace = outlier_trace();
    let setup = Setup::vendored().unwrap();
    let mut fixed =
        Filter::new(setup.clone(), Variant::Published, LossPolicy::ReuseLast, qekf::qmodel::FixedEngine::fixed(&plan, UpdateForm::Symmetric))
            .with_gate(Some(th));
    let mut rtl = Filter::new(
        setup,
        Variant::Published,
        LossPolicy::ReuseLast,
        CoprocEngine::new(RtlCoprocessor::new(&plan, 1).unwrap(), &plan, UpdateForm::Symmetric),
    )
    .with_gate(Some(th));
    fixed.initialise(&trace.samples[0]);
    rtl.initialise(&trace.samples[0]);
    for (k, s) in trace.samples[1..=steps].iter().enumerate() {
        let (a, b) = (fixed.step(s), rtl.step(s));
        let what = format!("step {}", k + 1);
        assert_eq!((&a.failure, a.rows), (&b.failure, b.rows), "{what}");
        assert_eq!(a.gate, b.gate, "{what}: the gate's decision");
        assert!(fixed.x == rtl.x && fixed.engine.covariance() == rtl.engine.covariance(), "{what}: states differ");
        assert_cycles_as_modelled(&rtl.engine.coproc, &what);
    }
    assert_eq!(fixed.stats.gate, rtl.stats.gate);
    println!("thresholds {th:?}: {}", rtl.stats.gate);
    assert!(rtl.stats.gate.total() > 0 && rtl.stats.gate.marker > 0 && rtl.stats.gate.gyro > 0, "{}", rtl.stats.gate);
    // Every gated update paused; the step after one that left the envelope runs ungated (its
    // clamped P is too small to judge the returning data: `Filter::step`).
    let paused = rtl.engine.coproc.commands.iter().filter(|r| r.gate_cycles.is_some()).count();
    let flagged = fixed.stats.out_of_envelope;
    assert!(paused > 0 && paused + flagged >= steps, "{paused} of {steps} updates paused, {flagged} steps out of the envelope");
}
