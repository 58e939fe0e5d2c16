//! The coprocessor: the sequencer core around the MAC lane and the serial units, the matrix
//! memory, and the top with the AHB-Lite slave (GitHub issue #4, part 2).
//!
//! [`Core`] executes the microcode ROM of [`super::ucode`] (format and cycle model there) on
//! the matrix memory; [`CoprocTop`] = [`super::ahb::AhbSlave`] + [`Core`] + [`MatrixMem`]:
//! the whole coprocessor as the Cortex-M3 sees it, generated to `hdl/` as `qekf_coproc_wW`
//! ([`generate_coproc_verilog`]) with its ROM files `qekf_coproc_wW_{ops,terms}.hex`.
//!
//! # Blocks
//!
//! | block | what | FPGA resource |
//! | --- | --- | --- |
//! | [`MatrixMem`] (top) | 2,509 W-bit words, 2L copies written together: 2L reads per clock (operand pairs a, b of L lanes); the host port (the slave's) has it while the core is idle; a leading-zero count on pair 0's read port a | 2L simple dual-port block RAMs |
//! | [`OpRom`] `core.op_rom` | op headers, the shape table on its output, the exponent file and the scale shifts | block RAM + LUTs |
//! | [`TermFetch`](super::fetch::TermFetch) `core.fetch` | term words (L address pairs each) from the term generator (the loop ROM and its address generators, [`super::termgen`]), the write-back scoreboard and the operand flags | block RAM + LUTs |
//! | `core.lane` ([`super::mac::MacLane`]) | one MAC lane taking L products per clock (L terms of one dot) | DSP |
//! | `core.sqrt`, `core.recip` | the serial units, two bits per clock: 1 + floor(W / 2) and 2 + floor((W - 1) / 2) clocks (14 and 14 at W = 26) | LUTs |
//!
//! The sequencer (the `#[hdl_gen]` logic of [`Core`]) is a state machine: IDLE, RUN
//! (issue one lane command per clock, or read a serial op's operand), SX (register the operand,
//! the square root's shift and the op's failure threshold), SY (decide the failure: stop with
//! NOT_PD and the pivot, nothing after the op issued; else start the square root, or the
//! reciprocal the clock after, when the memory has registered the word's leading-zero count,
//! and go back to RUN while the unit runs: the serial op's write-back, a fixed number of clocks
//! after its issue, is the scoreboard's serial entry, `ser_pend`/`ser_dst`/`ser_cnt`, with the
//! write-port hole: [`super::ucode::cycle_model`], DEVELOPERS.md), DRAIN (wait for the last
//! write-back, a serial op's too, then pulse `done`), PAUSE (the innovation gate, below). A nine-stage shadow of the lane
//! pipeline (`fetch.d_w`, `fetch.d_dst`: write enable and destination of each command in
//! flight, [`crate::hw::fetch::DEPTH`] = 1 + [`crate::hw::mac::MAC_LATENCY`]) is the
//! scoreboard: a command one of whose read addresses is being written stalls, nothing else
//! does. At L lanes the widths are const parameters (`Core<W, P, L, TB, LA, LW, S>`, the
//! defaults one lane); every part that depends on L (the term word's pairs, their hazards and
//! operand flags, the memory copies, the L products) is a leaf block with a `Verilog::Custom`
//! body and a Rust model, so the sequencer is the same at every L. The command entry points are constants selected by the start strobe, ROWS and
//! UPDATE_FORM; a start loads them into the op and term ROMs' prefetch queues
//! ([`crate::hw::prefetch`]: each ROM streams ahead on its own address counter, so the issue
//! decision reads only the queues' heads and the scoreboard). A step (`start_step`,
//! CTRL.START_STEP) loads the prediction's streams and the update's (the queues take the
//! update's when the prediction's words are read); when the prediction's last op issues the
//! core loads the update's op count and stays in RUN (no drain, no bubble), so CYCLES is the
//! two commands' clocks less the prediction's drain ([`super::ucode::step_cycle_model`]). `reset` (synchronous: HRESETn or CTRL.SOFT_RESET) returns the sequencer to
//! IDLE and drops every write in flight; all registers also have `initial` values.
//!
//! The innovation gate: with `gate_en` (CTRL.GATE_EN), the op taken while the ops-left counter
//! equals the command's `pause_left` (a constant table beside the entry points, loaded with
//! them, also at a step's chaining) sends the core to DRAIN with `pausing` set; when the drain
//! ends it pulses `done` and goes to PAUSE (a seventh state: not busy, so the memory is the
//! host's; `paused` high) instead of IDLE. There the queues hold the next op and its term
//! words at their heads; `resume` (CTRL.RESUME) returns to RUN with the clock and saturation
//! counters cleared, a new segment ([`super::ucode`], "The innovation gate"). Without
//! `gate_en` nothing changes, clock for clock.
//!
//! The status ports follow the slave's contract (`src/hw/ahb.rs`): `busy` from the clock after
//! the start strobe to the last clock of the command, `done` the clock after; `err_*`
//! one-clock events; `cycles` (the busy clocks) and `sat_count` of the command, latched by the
//! slave on `done`.
//!
//! RustHDL puts each block's logic into one `always @(*)`; so that Verilator sees no false
//! combinational loop, every leaf the sequencer reads is registered or combinational on its
//! own registers only, and the top's wiring is one `always @(*)` per wire, all from one table
//! (`top_wiring!` in `top.rs`: the simulation's `update()` and the Verilog come from the same rows).

mod builds;
mod core;
mod mem;
mod op_rom;
mod top;

pub use self::builds::{
    build, build_top, generate_coproc_verilog, generate_coproc_verilog_with_rom_prefix, lanes_built, top_module_name, write_coproc_verilog,
    COPROC_BUILDS, COPROC_WORD_BITS, DEFAULT_WORD_BITS,
};
pub use self::core::{term_stream, Core};
pub use self::mem::{lzc_reference, lzc_test_module, MatrixMem};
pub use self::op_rom::OpRom;
pub use self::top::{CoprocTop, SettleStats};
/// The top's pins ([`super::ahb_pins`]), also reachable here, beside [`build_top`].
pub use super::ahb_pins::{AhbIn, AhbOut, AhbPins};
