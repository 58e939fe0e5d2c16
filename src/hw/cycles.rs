//! The cycle report (`qekf cycles`): for every command of the coprocessor and every hot spot
//! in it, the multiply-accumulates, the clocks the sequencer spends ([`ucode::cycle_trace`],
//! the model the RTL's `CYCLES` register is tested against), where they go (lane commands,
//! write-back stalls, the serial square-root and reciprocal units) and the ratio to the work
//! bound `MACs / L` of an L-lane build.
//!
//! A hot spot is recognised by the buffer an op writes (the program of `qekf_core::program`
//! names them): `T`, `P` in the prediction; `M`, `S`, the Cholesky factor `L` (its numerators,
//! square roots and reciprocals), the solves `G`, `y`, `K`, and `dx`, `P` in the update.

use std::fmt::Write as _;

use qekf_core::program::{Buf, UpdateForm};

use super::ucode::{self, Command, CycleCount, UcodeImage};
use super::HwError;
use crate::qmodel::microcode::{MemMap, Op};

/// One hot spot of a command.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HotSpotCycles {
    /// What it computes, e.g. `S = H M + R`.
    pub name: &'static str,
    /// Ops of the microcode in it.
    pub ops: usize,
    pub count: CycleCount,
}

/// The report of one command.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CommandCycles {
    pub command: Command,
    /// Hot spots in program order.
    pub hot_spots: Vec<HotSpotCycles>,
    /// The whole command (what `CYCLES` reads).
    pub total: CycleCount,
}

/// The hot spot an op belongs to.
fn hot_spot(cmd: Command, op: &Op) -> &'static str {
    let published = matches!(cmd, Command::Update { form: UpdateForm::Published, .. });
    let out = match op {
        Op::Dot { out, .. } | Op::Scale { out, .. } => *out,
        Op::Sqrt { .. } | Op::Recip { .. } => Buf::L,
    };
    match (cmd, out) {
        (Command::Predict, Buf::T) => "T = A P",
        (Command::Predict, _) => "P = T A^T + Q",
        (_, Buf::M) => "M = P H^T",
        (_, Buf::S) => "S = H M + R",
        (_, Buf::L | Buf::TmpL | Buf::InvD) => "Cholesky S = L L^T",
        (_, Buf::G | Buf::TmpG) => "G = M L^-T",
        (_, Buf::Y | Buf::TmpY) => "y = L^-1 nu",
        (_, Buf::K | Buf::TmpK) => "K = G L^-1",
        (_, Buf::Dx) if published => "dx = K nu",
        (_, Buf::Dx) => "dx = G y",
        _ if published => "P -= K M^T",
        _ => "P -= G G^T",
    }
}

/// The report of `cmd` on `image`.
pub fn command_cycles(image: &UcodeImage, cmd: Command) -> Result<CommandCycles, HwError> {
    let (total, per_op) = ucode::cycle_trace(image, cmd, None)?;
    let code = cmd.compile(&MemMap::new());
    if code.ops.len() != per_op.len() {
        return Err(HwError::Encode(format!("the ROM has {} ops for {cmd:?}, the microcode {}", per_op.len(), code.ops.len())));
    }
    let mut hot_spots: Vec<HotSpotCycles> = Vec::new();
    for (op, c) in code.ops.iter().zip(&per_op) {
        let name = hot_spot(cmd, op);
        let row = match hot_spots.iter_mut().find(|h| h.name == name) {
            Some(row) => row,
            None => {
                hot_spots.push(HotSpotCycles { name, ops: 0, count: CycleCount::default() });
                hot_spots.last_mut().expect("just pushed")
            }
        };
        row.ops += 1;
        row.count.cycles += c.cycles;
        row.count.lane_commands += c.lane_commands;
        row.count.stalls += c.stalls;
        row.count.serial += c.serial;
        row.count.macs += c.macs;
    }
    Ok(CommandCycles { command: cmd, hot_spots, total })
}

/// The report of every command of the ROM.
pub fn all_commands(image: &UcodeImage) -> Result<Vec<CommandCycles>, HwError> {
    Command::ALL.iter().map(|&c| command_cycles(image, c)).collect()
}

/// A command's name for reports.
pub fn command_name(cmd: Command) -> String {
    match cmd {
        Command::Predict => "predict".into(),
        Command::Update { rows, form } => format!(
            "update {rows} rows, {}",
            match form {
                UpdateForm::Symmetric => "symmetric",
                UpdateForm::Published => "published",
            }
        ),
    }
}

/// Clocks over the work bound `macs / lanes` (0 without MACs).
pub fn bound_ratio(c: &CycleCount, lanes: u32) -> f64 {
    if c.macs == 0 {
        0.0
    } else {
        c.cycles as f64 / (c.macs as f64 / lanes as f64)
    }
}

fn row(s: &mut String, name: &str, ops: usize, c: &CycleCount, lanes: u32) {
    let _ = writeln!(
        s,
        "| {name} | {ops} | {} | {} | {} | {} | {} | {:.2} |",
        c.macs,
        c.lane_commands,
        c.stalls,
        c.serial,
        c.cycles,
        bound_ratio(c, lanes)
    );
}

/// The report as Markdown tables, one per command, and the whole step (predict + the full
/// update) of each update form.
pub fn markdown(image: &UcodeImage, reports: &[CommandCycles]) -> String {
    let mut s = String::new();
    let lanes = image.lanes;
    let _ = writeln!(
        s,
        "Coprocessor cycles at W = {}, L = {lanes} lane{} (the cycle model of src/hw/ucode/cycles.rs, \
         which {} proves equal to the RTL's CYCLES register). \
         Bound = MACs / L; stalls = clocks waiting for a write-back (a lane's or a serial unit's: \
         floor(W / 2) + 4 clocks from a square root's issue, floor((W - 1) / 2) + 6 from a \
         reciprocal's) or at the write port's hole; serial = the clocks the square roots and \
         reciprocals hold the issue (3 each: their units run beside the ops after them).",
        image.word_bits,
        if lanes == 1 { "" } else { "s" },
        if lanes == 1 { "tests/hw_coproc.rs".to_string() } else { format!("`replay --engine rtl --lanes {lanes}`") }
    );
    if let Ok(r) = image.rom_size() {
        let _ = writeln!(s, "\nThe ROM: {r}.");
    }
    if let Ok(c) = image.compact_size() {
        let _ = writeln!(s, "\nThe microcode {c}.");
    }
    for r in reports {
        let _ = writeln!(s, "\n{}\n", command_name(r.command));
        let _ = writeln!(s, "| hot spot | ops | MACs | lane commands | stall clocks | serial clocks | cycles | cycles / bound |");
        let _ = writeln!(s, "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |");
        for h in &r.hot_spots {
            row(&mut s, h.name, h.ops, &h.count, lanes);
        }
        let ops = r.hot_spots.iter().map(|h| h.ops).sum();
        row(&mut s, "**total**", ops, &r.total, lanes);
    }
    let predict = reports.iter().find(|r| r.command == Command::Predict);
    let _ = writeln!(
        s,
        "\nWhole step (predict + 14-row update; the step command, CTRL.START_STEP, saves the prediction's drain; \
        with CTRL.GATE_EN it pauses after the innovation phase for the host's gate: two segments, each its own CYCLES)\n"
    );
    let _ = writeln!(s, "| update form | MACs | ops | cycles, two commands | cycles, one step command | gated step: to the pause + from the resume | bound | cycles / bound | issue bound |");
    let _ = writeln!(s, "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |");
    let mut issue_bound_note = None;
    for r in reports.iter().filter(|r| matches!(r.command, Command::Update { rows, .. } if rows == qekf_core::program::N_MEAS)) {
        if let (Some(p), Command::Update { form, .. }) = (predict, r.command) {
            let c = CycleCount { cycles: p.total.cycles + r.total.cycles, macs: p.total.macs + r.total.macs, ..CycleCount::default() };
            let one = ucode::step_cycle_model(image, qekf_core::program::N_MEAS, form, None)
                .map(|c| c.cycles.to_string())
                .unwrap_or_else(|e| format!("({e})"));
            let gated = ucode::segments_cycle_model(image, r.command, true, true, None)
                .map(|g| {
                    let v: Vec<String> = g.iter().map(|c| c.cycles.to_string()).collect();
                    format!("{} = {}", v.join(" + "), g.iter().map(|c| c.cycles).sum::<u64>())
                })
                .unwrap_or_else(|e| format!("({e})"));
            let ops = p.hot_spots.iter().chain(&r.hot_spots).map(|h| h.ops as u64).sum::<u64>();
            let issue = issue_bound(c.macs, ops, lanes);
            let _ = writeln!(
                s,
                "| {form:?} | {} | {ops} | {} | {one} | {gated} | {} | {:.2} | {issue} ({:.2}x) |",
                c.macs,
                c.cycles,
                c.macs.div_ceil(lanes as u64),
                bound_ratio(&c, lanes),
                c.cycles as f64 / issue.max(1) as f64
            );
            if ops > c.macs.div_ceil(lanes as u64) {
                issue_bound_note.get_or_insert(ops);
            }
        }
    }
    let _ = writeln!(
        s,
        "\nIssue bound: the sequencer issues one op a clock and each op writes one word through the memory's one write port, \
         so a command takes at least max(MACs / L, ops) clocks{}.",
        if issue_bound_note.is_some() { "; at this L the ops bound it, not the MACs" } else { "" }
    );
    s
}

/// The clocks no schedule can beat on this sequencer: the work bound `MACs / L` or, when it is
/// larger, the op count (one op issues a clock, and every op writes one word through the
/// matrix memory's single write port).
pub fn issue_bound(macs: u64, ops: u64, lanes: u32) -> u64 {
    macs.div_ceil(u64::from(lanes.max(1))).max(ops)
}

/// The clocks of each hot spot of `reports` (predict, then each update given), as stacked
/// horizontal bars: the work bound (MACs / L, rounded up), the other lane commands (addend
/// loads and clears; at L > 1 also the partly filled term words), write-back stalls, the
/// serial units, and the rest (the start and the drain).
pub fn plot_svg(path: &std::path::Path, image: &UcodeImage, reports: &[&CommandCycles]) -> anyhow::Result<()> {
    use anyhow::Context;
    use plotters::prelude::*;
    let rows: Vec<(String, CycleCount)> = reports
        .iter()
        .flat_map(|r| {
            let cmd = match r.command {
                Command::Predict => "predict".to_string(),
                Command::Update { rows, form } => format!("update {rows} {}", if form == UpdateForm::Symmetric { "sym" } else { "pub" }),
            };
            r.hot_spots.iter().map(move |h| (format!("{cmd}: {}", h.name), h.count))
        })
        .collect();
    anyhow::ensure!(!rows.is_empty(), "no hot spots to plot");
    let n = rows.len();
    let max = rows.iter().map(|(_, c)| c.cycles).max().unwrap_or(1).max(1);
    let total: u64 = reports.iter().map(|r| r.total.cycles).sum();
    let macs: u64 = reports.iter().map(|r| r.total.macs).sum();
    let root = SVGBackend::new(path, (1000, 90 + 44 * n as u32)).into_drawing_area();
    root.fill(&WHITE).context("plot")?;
    let lanes = image.lanes as u64;
    let title = format!("coprocessor clocks per hot spot, W = {}, L = {lanes}: {total} clocks for {macs} MACs", image.word_bits);
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 18))
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(230)
        // Segments 0..=n-1, the first hot spot at the top.
        .build_cartesian_2d(0u64..max + max / 20, (0..n - 1).into_segmented())
        .context("plot")?;
    let names: Vec<String> = rows.iter().map(|(s, _)| s.clone()).collect();
    chart
        .configure_mesh()
        .disable_y_mesh()
        .x_desc("clocks")
        .y_labels(n)
        .y_label_formatter(&|v| match v {
            SegmentValue::CenterOf(i) | SegmentValue::Exact(i) => names.get(n.wrapping_sub(1 + *i)).cloned().unwrap_or_default(),
            SegmentValue::Last => String::new(),
        })
        .draw()
        .context("plot")?;
    // Each part of a bar from the count and L.
    type Part = fn(&CycleCount, u64) -> u64;
    let parts: [(&str, RGBColor, Part); 5] = [
        (if lanes == 1 { "multiply-accumulates (the bound)" } else { "MACs / L (the bound)" }, RGBColor(70, 130, 180), |c, l| c.macs.div_ceil(l)),
        (if lanes == 1 { "addend loads, clears" } else { "addend loads, clears, part-filled words" }, RGBColor(150, 190, 220), |c, l| {
            c.lane_commands.saturating_sub(c.macs.div_ceil(l))
        }),
        ("write-back stalls", RGBColor(220, 80, 60), |c, _| c.stalls),
        ("square roots, reciprocals", RGBColor(240, 170, 60), |c, _| c.serial),
        ("start, drain", RGBColor(170, 170, 170), |c, _| c.cycles.saturating_sub(c.lane_commands + c.stalls + c.serial)),
    ];
    for (k, (label, color, part)) in parts.iter().enumerate() {
        let bars: Vec<Rectangle<(u64, SegmentValue<usize>)>> = rows
            .iter()
            .enumerate()
            .map(|(i, (_, c))| {
                let i = n - 1 - i;
                let x0: u64 = parts[..k].iter().map(|(_, _, f)| f(c, lanes)).sum();
                let x1 = x0 + part(c, lanes);
                let mut r = Rectangle::new([(x0, SegmentValue::Exact(i)), (x1, SegmentValue::Exact(i + 1))], color.filled());
                r.set_margin(6, 6, 0, 0);
                r
            })
            .collect();
        let color = *color;
        chart.draw_series(bars).context("plot")?.label(*label).legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 14, y + 5)], color.filled()));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .context("plot")?;
    root.present().context("plot")?;
    Ok(())
}
