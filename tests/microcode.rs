//! The microcode compiled from the hot-spot program, run by the sequencer's Rust model through
//! the host interface (word memory + two commands), equals the program-level fixed-point model
//! bit for bit: same states CSV, same flags, same failures.

use qekf::ekf::{self, CovarianceEngine, Filter, LossPolicy, Variant};
use qekf::output;
use qekf::qmodel::coproc::{CoprocEngine, ModelCoprocessor};
use qekf::qmodel::microcode::{self, MemMap, Op, TMP};
use qekf::qmodel::{FixedEngine, Ranges, UpdateForm};
use qekf::setup::Setup;
use qekf::trace::Trace;
use qekf_core::program::{Buf, A_STRUCTURE, H_STRUCTURE};
use qekf_core::qformat::Rounding;

fn csv(r: &ekf::Replay) -> Vec<u8> {
    let mut buf = Vec::new();
    output::write_states(&mut buf, &r.rows).unwrap();
    buf
}

#[test]
fn machine_replay_is_byte_identical_to_the_fixed_model() {
    let setup = Setup::vendored().unwrap();
    let trace = Trace::vendored().unwrap();
    let ranges = Ranges::calibrate(&setup, &trace, true);
    for (w, form) in [(32, UpdateForm::Symmetric), (26, UpdateForm::Published), (24, UpdateForm::Symmetric), (16, UpdateForm::Symmetric)] {
        let plan = ranges.plan(w, Rounding::Nearest, 1).unwrap();
        let mut f = Filter::new(setup.clone(), Variant::Published, LossPolicy::ReuseLast, FixedEngine::fixed(&plan, form));
        let model = ekf::replay(&mut f, &trace, |_| {});
        let model_stats = f.engine.arith.stats.clone();
        let mut g =
            Filter::new(setup.clone(), Variant::Published, LossPolicy::ReuseLast, CoprocEngine::new(ModelCoprocessor::new(&plan), &plan, form));
        let machine = ekf::replay(&mut g, &trace, |_| {});
        assert!(csv(&model) == csv(&machine), "W = {w}, {form:?}: states differ");
        assert_eq!(model.reports, machine.reports, "W = {w}: step reports (failures, pivots) differ");
        assert_eq!(model_stats, g.engine.stats(), "W = {w}: saturation counts differ");
        if w == 16 {
            assert!(machine.stats.failures > 0, "16 bits should fail Cholesky pivots");
        }
    }
}

#[test]
fn memory_map_is_dense_and_disjoint() {
    let map = MemMap::new();
    let mut owner = vec![None; map.words];
    for b in Buf::ALL {
        let (base, len) = (map.base[b as usize], map.len[b as usize]);
        if len == 0 {
            continue;
        }
        for a in base as usize..base as usize + len {
            assert!(owner[a].is_none(), "word {a} belongs to {:?} and {b:?}", owner[a]);
            owner[a] = Some(b);
            assert_eq!(map.buffer_of(a as u16), Some(b));
        }
    }
    // After the buffers: the numerator scratch words, one per state row, owned by none.
    assert_eq!(map.num_base as usize, owner.iter().position(Option::is_none).unwrap());
    for i in 0..qekf_core::program::N_STATE {
        assert_eq!(map.num(i) as usize, map.num_base as usize + i);
        assert_eq!(map.buffer_of(map.num(i)), None);
    }
    assert!(owner[..map.num_base as usize].iter().all(Option::is_some), "holes in the memory map");
    assert_eq!(map.words, map.num_base as usize + qekf_core::program::N_STATE);
    let nnz_a: usize = A_STRUCTURE.iter().map(|r| r.len()).sum();
    let nnz_h: usize = H_STRUCTURE.iter().map(|r| r.len()).sum();
    assert_eq!((nnz_a, nnz_h), (58, 110));
    assert_eq!(map.words, 2509, "the README quotes this size");
    assert!(map.words < 4096, "fits a 12-bit address");
}

#[test]
fn microcode_reads_only_written_or_host_words() {
    // Every address an op reads was written earlier in the command, is host input, or is P.
    let map = MemMap::new();
    let host = [Buf::A, Buf::Q, Buf::H, Buf::R, Buf::Nu, Buf::P];
    for code in [
        microcode::compile_predict(&map),
        microcode::compile_update(&map, 14, UpdateForm::Symmetric),
        microcode::compile_update(&map, 14, UpdateForm::Published),
        microcode::compile_update(&map, 6, UpdateForm::Symmetric),
    ] {
        let mut written = vec![false; map.words];
        let mut tmp_valid = false;
        for (n, op) in code.ops.iter().enumerate() {
            let ok = |a: u16, written: &Vec<bool>| a == TMP || written[a as usize] || map.buffer_of(a).is_some_and(|b| host.contains(&b));
            let (reads, dst): (Vec<u16>, u16) = match op {
                Op::Dot { addend, terms, dst, .. } => (terms.iter().flat_map(|&(a, b)| [a, b]).chain(addend.map(|(_, a)| a)).collect(), *dst),
                Op::Sqrt { x, dst, .. } | Op::Recip { x, dst, .. } => (vec![*x], *dst),
                Op::Scale { num, inv, dst, .. } => {
                    assert!(*num != TMP || tmp_valid, "op {n}: scale without a numerator");
                    (vec![*num, *inv], *dst)
                }
            };
            for a in reads {
                assert!(ok(a, &written), "op {n} reads word {a} ({:?}) before it is written", map.buffer_of(a));
            }
            if dst == TMP {
                tmp_valid = true;
            } else {
                written[dst as usize] = true;
            }
        }
    }
}

#[test]
fn microcode_mac_counts_match_the_program() {
    let setup = Setup::vendored().unwrap();
    let trace = Trace::vendored().unwrap();
    let plan = Ranges::calibrate(&setup, &trace, true).plan(32, Rounding::Nearest, 1).unwrap();
    let mut f = Filter::new(setup, Variant::Published, LossPolicy::ReuseLast, FixedEngine::fixed(&plan, UpdateForm::Symmetric));
    f.initialise(&trace.samples[0]);
    f.step(&trace.samples[1]);
    let m = f.engine.macs;
    let map = MemMap::new();
    assert_eq!(microcode::compile_predict(&map).macs(), m.predict);
    assert_eq!(microcode::compile_update(&map, 14, UpdateForm::Symmetric).macs(), m.innovation + m.cholesky + m.solve + m.update);
    let _ = f.engine.covariance();
}
