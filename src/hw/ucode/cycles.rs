//! The cycle model (the module doc of [`crate::hw::ucode`], "Cycle model" and "The innovation
//! gate"): the clocks of a command, of a step and of each segment of a gated run, exactly as
//! the RTL counts them in `CYCLES`, and op by op.

use std::collections::BTreeMap;

use qekf_core::program::UpdateForm;

use super::encode::UcodeImage;
use super::format::{Command, First, RomOp, TMP_FIELD};
use crate::hw::mac::MAC_LATENCY;
use crate::hw::HwError;

/// Clocks from a command's issue (memory read) to the end of the cycle its word is written.
pub const ISSUE_TO_WRITE: u64 = 1 + MAC_LATENCY as u64;

/// The cycle of a command's first issue after its start strobe (cycle 0): the start loads the
/// prefetch queues and reads the first words ([`crate::hw::prefetch`]), which are at the
/// queues' heads in cycle 2.
pub const START_ISSUE: u64 = 2;

/// The cycle of the first issue after a RESUME strobe (cycle 0): the queues are full.
pub const RESUME_ISSUE: u64 = 1;

/// Clocks a square root (`recip` false) or a reciprocal takes from its issue to the clock after
/// its write-back (when a read of its result may issue): the operand's read (the issue clock)
/// and register (SX), the start (SY), the unit's clocks after its start edge and the
/// write-back clock. The sequencer issues other ops meanwhile from the clock after SY
/// ([`SERIAL_ISSUE_CLOCKS`]). The units run two iterations a
/// clock ([`crate::hw::sqrt::sqrt_cycles`] = 1 + floor(W / 2)); a reciprocal starts a clock
/// later (SZ: the memory registers the word, then its leading-zero count, the exponent) and
/// its unit has a load clock ([`crate::hw::recip::recip_cycles`] = 2 + floor((W - 1) / 2)):
/// floor(W / 2) + 4 clocks per square root, floor((W - 1) / 2) + 6 per reciprocal (17 and 18
/// at W = 26, against W + 3 and W + 5 one bit a clock).
pub const fn serial_clocks(word_bits: u32, recip: bool) -> u64 {
    if recip {
        crate::hw::recip::recip_cycles(word_bits) as u64 + 4
    } else {
        crate::hw::sqrt::sqrt_cycles(word_bits) as u64 + 3
    }
}

/// Clocks a serial op holds the issue: its issue clock, SX (the operand registered) and SY
/// (its failure decided: on a failure the command stops there, nothing after it issued).
pub const SERIAL_ISSUE_CLOCKS: u64 = 3;

/// The clock count of a command and where it goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CycleCount {
    /// Busy clocks: what `CYCLES` reads.
    pub cycles: u64,
    /// Lane commands issued (a dot's term words, chunks of L terms, + addend loads + clears;
    /// scales).
    pub lane_commands: u64,
    /// Clocks a command waited: for a write-back (a lane's or a serial op's), for the serial
    /// unit (a second serial op), or at the write port's hole.
    pub stalls: u64,
    /// Clocks the square roots and reciprocals hold the issue ([`SERIAL_ISSUE_CLOCKS`] each;
    /// their units then run beside the ops after them, [`serial_clocks`]).
    pub serial: u64,
    /// Multiply-accumulates (terms and scales): the work bound, `macs / L` clocks.
    pub macs: u64,
}

/// The RTL's clock count for `cmd` (see the module doc), stopping at the sqrt of pivot
/// `stop_at` if given (a failing Cholesky: its failure is decided in its SY clock, nothing
/// after it issues).
pub fn cycle_model(image: &UcodeImage, cmd: Command, stop_at: Option<u32>) -> Result<CycleCount, HwError> {
    cycle_trace(image, cmd, stop_at).map(|(total, _)| total)
}

/// [`cycle_model`] op by op: the total and, for each op executed (in ROM order), its share:
/// the clocks from the end of the previous op's issue (the start strobe's clock for the
/// first) to the end of its own, the last op also taking the final drain, so the shares'
/// `cycles` add up to the total; likewise its lane commands, stalls, serial clocks and MACs.
pub fn cycle_trace(image: &UcodeImage, cmd: Command, stop_at: Option<u32>) -> Result<(CycleCount, Vec<CycleCount>), HwError> {
    trace_ops(image, &image.decode(cmd)?, stop_at, START_ISSUE)
}

/// The clock count of a step (`CTRL.START_STEP`): the prediction's ops and then the update's,
/// one stream (the core goes from the prediction's last op to the update's first with no
/// bubble), stopping after the sqrt of pivot `stop_at` if given.
pub fn step_cycle_model(image: &UcodeImage, rows: usize, form: UpdateForm, stop_at: Option<u32>) -> Result<CycleCount, HwError> {
    let mut ops = image.decode(Command::Predict)?;
    ops.extend(image.decode(Command::Update { rows, form })?);
    trace_ops(image, &ops, stop_at, START_ISSUE).map(|(total, _)| total)
}

/// The ops the sequencer runs for `cmd` (an update chained after the prediction with
/// `with_predict`: a step, `CTRL.START_STEP`), and the number of them before the innovation
/// gate's pause (an update's; `None` for the prediction alone).
pub fn run_ops(image: &UcodeImage, cmd: Command, with_predict: bool) -> Result<(Vec<RomOp>, Option<usize>), HwError> {
    let mut ops = if with_predict && cmd != Command::Predict { image.decode(Command::Predict)? } else { Vec::new() };
    let base = ops.len();
    ops.extend(image.decode(cmd)?);
    Ok((ops, image.commands[cmd.index()].pause_index().map(|k| base + k as usize)))
}

/// The clock counts of the segments of a run (see the module doc, "The innovation gate"):
/// with `gate` (CTRL.GATE_EN) an update runs as two segments, start to pause and resume to done,
/// each with its own CYCLES (the first drains its write-backs before the pause, the second
/// starts on an empty pipeline); without, one segment, [`cycle_model`] or [`step_cycle_model`].
/// A failing pivot `stop_at` stops the last segment.
pub fn segments_cycle_model(
    image: &UcodeImage,
    cmd: Command,
    with_predict: bool,
    gate: bool,
    stop_at: Option<u32>,
) -> Result<Vec<CycleCount>, HwError> {
    let (ops, pause) = run_ops(image, cmd, with_predict)?;
    Ok(match pause.filter(|_| gate) {
        Some(k) => vec![trace_ops(image, &ops[..k], None, START_ISSUE)?.0, trace_ops(image, &ops[k..], stop_at, RESUME_ISSUE)?.0],
        None => vec![trace_ops(image, &ops, stop_at, START_ISSUE)?.0],
    })
}

fn trace_ops(image: &UcodeImage, ops: &[RomOp], stop_at: Option<u32>, first_issue: u64) -> Result<(CycleCount, Vec<CycleCount>), HwError> {
    let w = image.word_bits as u64;
    let mut c = CycleCount::default();
    let mut per_op: Vec<CycleCount> = Vec::with_capacity(ops.len());
    let mut before = (0u64, c);
    // The cycle the next command may issue in; the last write-back cycle of each word.
    let mut cur: u64 = first_issue;
    let mut written: BTreeMap<u32, u64> = BTreeMap::new();
    let mut last_wb: u64 = 0;
    // The serial op in flight: its dst and write-back cycle. Every command of an op writing
    // its dst, and any serial op, issues after the write-back; no command that writes back
    // issues ISSUE_TO_WRITE cycles before it (the memory's one write port).
    let mut serial: Option<(u32, u64)> = None;
    let ready = |written: &BTreeMap<u32, u64>, a: u32| -> u64 {
        match written.get(&a) {
            // TMP is read from its register one clock after the issue.
            Some(&wb) if a == TMP_FIELD => wb,
            Some(&wb) => wb + 1,
            None => 0,
        }
    };
    // The first cycle >= `t` a command of an op writing `dst` may issue in (`writes`: it is the
    // op's last, which writes back), given the serial op in flight.
    let serial_ok = |serial: Option<(u32, u64)>, dst: u32, writes: bool, t: u64| -> u64 {
        match serial {
            Some((d, wb)) if d == dst => t.max(wb + 1),
            Some((_, wb)) if writes && wb >= ISSUE_TO_WRITE && t == wb - ISSUE_TO_WRITE => t + 1,
            _ => t,
        }
    };
    for op in ops {
        let stop = match op {
            RomOp::Dot { first, commands, dst, reads, .. } => {
                c.macs += op.macs();
                let mut reads = reads.iter();
                let bad = || HwError::Encode("a dot with fewer reads than commands".into());
                for k in 0..*commands {
                    // Ready when every word of all its pairs is (an addend load: the addend).
                    let needs = match (k, first) {
                        (0, First::Clear) => 0,
                        (0, First::Load | First::LoadDst) => ready(&written, reads.next().and_then(|p| p.first()).ok_or_else(bad)?.0),
                        _ => reads.next().ok_or_else(bad)?.iter().map(|&(a, b)| ready(&written, a).max(ready(&written, b))).max().unwrap_or(0),
                    };
                    let issue = serial_ok(serial, *dst, k + 1 == *commands, cur.max(needs));
                    c.stalls += issue - cur;
                    c.lane_commands += 1;
                    cur = issue + 1;
                    if k + 1 == *commands {
                        last_wb = issue + ISSUE_TO_WRITE;
                        written.insert(*dst, last_wb);
                    }
                }
                false
            }
            RomOp::Scale { dst, num, inv, .. } => {
                let needs = cur.max(ready(&written, *num)).max(ready(&written, *inv));
                let issue = serial_ok(serial, *dst, true, needs);
                c.stalls += issue - cur;
                c.lane_commands += 1;
                c.macs += 1;
                cur = issue + 1;
                last_wb = issue + ISSUE_TO_WRITE;
                written.insert(*dst, last_wb);
                false
            }
            RomOp::Sqrt { x, dst, .. } | RomOp::Recip { x, dst, .. } => {
                // After the serial op in flight (the unit free, its dst written).
                let mut issue = cur.max(ready(&written, *x));
                if let Some((_, wb)) = serial.take() {
                    issue = issue.max(wb + 1);
                }
                c.stalls += issue - cur;
                c.serial += SERIAL_ISSUE_CLOCKS;
                cur = issue + SERIAL_ISSUE_CLOCKS;
                let fails = matches!((op, stop_at), (RomOp::Sqrt { pivot, .. }, Some(p)) if *pivot == p);
                if !fails {
                    let wb = issue + serial_clocks(w as u32, matches!(op, RomOp::Recip { .. })) - 1;
                    // A serial result is read the clock after its write-back, TMP too.
                    written.insert(*dst, if *dst == TMP_FIELD { wb + 1 } else { wb });
                    last_wb = last_wb.max(wb);
                    serial = Some((*dst, wb));
                }
                fails
            }
        };
        per_op.push(CycleCount {
            cycles: cur - before.0,
            lane_commands: c.lane_commands - before.1.lane_commands,
            stalls: c.stalls - before.1.stalls,
            serial: c.serial - before.1.serial,
            macs: c.macs - before.1.macs,
        });
        before = (cur, c);
        if stop {
            break;
        }
    }
    // Drain: the cycle after the last write-back (or after the last issue) ends the command.
    c.cycles = cur.max(last_wb + 1);
    if let Some(last) = per_op.last_mut() {
        last.cycles += c.cycles - cur;
    }
    Ok((c, per_op))
}

#[cfg(test)]
mod tests {
    use qekf_core::program::N_MEAS;

    use super::*;
    use crate::hw::ucode::test_plan::plan;

    const UPDATE_14: [Command; 2] = [Command::ALL[1], Command::ALL[2]];

    /// The one-lane figures the README and hdl/README quote (W = 26, the vendored-trace plan).
    #[test]
    fn one_lane_cycle_figures_are_unchanged() {
        let img = UcodeImage::for_plan(&plan(26), 1).unwrap();
        let cycles: Vec<u64> = Command::ALL.iter().map(|&c| cycle_model(&img, c, None).unwrap().cycles).collect();
        // (Before the serial units ran beside the issue and the program's finish phase was
        // interleaved: 13,362 / 16,070 / 5,184 / 5,750 for the updates, 305 stalls and 490
        // serial clocks, steps of 15,861 / 18,569.)
        assert_eq!(cycles, [2_510, 12_695, 15_551, 4_880, 5_526]);
        let u = cycle_model(&img, UPDATE_14[0], None).unwrap();
        assert_eq!((u.macs, u.lane_commands - u.macs, u.stalls, u.serial), (11_748, 808, 44, 84));
        let step = step_cycle_model(&img, N_MEAS, UpdateForm::Symmetric, None).unwrap();
        assert_eq!((step.cycles, step.macs), (15_194, 14_222));
        assert_eq!(step_cycle_model(&img, N_MEAS, UpdateForm::Published, None).unwrap().cycles, 18_050);
    }

    #[test]
    fn more_lanes_take_fewer_cycles_but_no_fewer_than_macs_over_l() {
        let plan = plan(26);
        let one = UcodeImage::for_plan(&plan, 1).unwrap();
        for lanes in [2, 4, 8] {
            let img = UcodeImage::for_plan(&plan, lanes).unwrap();
            let l = lanes as u64;
            for c in Command::ALL {
                let (c1, cl) = (cycle_model(&one, c, None).unwrap(), cycle_model(&img, c, None).unwrap());
                println!("L = {lanes}, {c:?}: {cl:?} (L = 1: {} cycles)", c1.cycles);
                assert_eq!(cl.macs, c1.macs, "{c:?}: the products do not change");
                assert_eq!(cl.serial, c1.serial);
                assert!(cl.cycles < c1.cycles, "L = {lanes}, {c:?}: {cl:?} vs {c1:?}");
                assert!(cl.cycles >= cl.macs.div_ceil(l), "L = {lanes}, {c:?}: {cl:?}");
                // The same sum as at one lane: issue slots, stalls, serial units, the drain.
                assert_eq!(cl.cycles, cl.lane_commands + cl.stalls + cl.serial + START_ISSUE + ISSUE_TO_WRITE, "{c:?}");
                // A failing Cholesky stops after its sqrt at every L.
                if c != Command::Predict {
                    assert!(cycle_model(&img, c, Some(3)).unwrap().cycles < cl.cycles);
                }
            }
            for form in [UpdateForm::Symmetric, UpdateForm::Published] {
                let (s1, sl) = (step_cycle_model(&one, N_MEAS, form, None).unwrap(), step_cycle_model(&img, N_MEAS, form, None).unwrap());
                println!("L = {lanes}, step {form:?}: {sl:?}");
                assert!(sl.cycles < s1.cycles && sl.cycles >= sl.macs.div_ceil(l));
            }
        }
    }
}
