//! The coprocessor top ([`CoprocTop`]): the AHB-Lite slave, the core and the matrix memory,
//! wired; the whole coprocessor as the Cortex-M3 sees it.

use qekf_core::memmap::MemMap;
use rust_hdl::prelude::*;

use super::builds::{build, top_module_name};
use super::core::Core;
use super::mem::MatrixMem;
use crate::hw::ahb::{AhbError, AhbSlave, ADDR_BITS};
use crate::hw::ucode::{self, UcodeImage, MEM_ADDR_BITS};
use crate::hw::HwError;

/// The coprocessor: [`AhbSlave`] + [`Core`]. Its ports are the slave's AHB-Lite ports and
/// `irq` (see `src/hw/ahb.rs`); `hresetn` and `CTRL.SOFT_RESET` reset the core.
#[derive(LogicBlock)]
pub struct CoprocTop<
    const W: usize,
    const P: usize,
    const L: usize = 1,
    const TB: usize = { ucode::TERM_BITS },
    const LA: usize = MEM_ADDR_BITS,
    const LW: usize = W,
    const S: usize = P,
> {
    pub hclk: Signal<In, Clock>,
    pub hresetn: Signal<In, Bit>,
    pub hsel: Signal<In, Bit>,
    pub haddr: Signal<In, Bits<ADDR_BITS>>,
    pub htrans: Signal<In, Bits<2>>,
    pub hwrite: Signal<In, Bit>,
    pub hsize: Signal<In, Bits<3>>,
    pub hwdata: Signal<In, Bits<32>>,
    pub hready: Signal<In, Bit>,
    pub hrdata: Signal<Out, Bits<32>>,
    pub hreadyout: Signal<Out, Bit>,
    pub hresp: Signal<Out, Bit>,
    pub irq: Signal<Out, Bit>,
    pub slave: AhbSlave<W>,
    pub core: Core<W, P, L, TB, LA, LW, S>,
    pub mem: MatrixMem<W, L, LA, LW>,
    /// The last [`CoprocTop::settle`] settled, and nothing has run since (see there).
    _settled: bool,
    /// What [`CoprocTop::settle`] has run so far (the simulator's work, clock-independent).
    _stats: SettleStats,
}

/// The RustHDL simulator's work in [`CoprocTop::settle`]: passes, and the runs of each child
/// (in the order slave, core, memory; a child a pass skips is not run). Divided by the clocks, a measure of
/// the simulation's cost that does not depend on the machine's load (#14 part 4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SettleStats {
    pub passes: u64,
    pub runs: [u64; 3],
}

impl<const W: usize, const P: usize, const L: usize, const TB: usize, const LA: usize, const LW: usize, const S: usize>
    CoprocTop<W, P, L, TB, LA, LW, S>
{
    /// The top for `image`; its Verilog reads the ROMs from `qekf_coproc_wW_{ops,terms}.hex`.
    pub fn new(image: &UcodeImage) -> Result<Self, HwError> {
        CoprocTop::with_rom_prefix(image, "")
    }

    /// The top whose Verilog reads the ROM files at `{rom_prefix}qekf_coproc_wW_*.hex` (e.g. an
    /// absolute directory for a simulator that runs elsewhere).
    pub fn with_rom_prefix(image: &UcodeImage, rom_prefix: &str) -> Result<Self, HwError> {
        let slave = AhbSlave::new(&build(W as u32, L as u32)).map_err(|e| match e {
            AhbError::Hw(h) => h,
            e => HwError::Check(e.to_string()),
        })?;
        Ok(CoprocTop {
            hclk: Default::default(),
            hresetn: Default::default(),
            hsel: Default::default(),
            haddr: Default::default(),
            htrans: Default::default(),
            hwrite: Default::default(),
            hsize: Default::default(),
            hwdata: Default::default(),
            hready: Default::default(),
            hrdata: Default::default(),
            hreadyout: Default::default(),
            hresp: Default::default(),
            irq: Default::default(),
            slave,
            core: Core::new(image, &format!("{rom_prefix}{}", top_module_name(W as u32, L as u32)))?,
            mem: MatrixMem::new(MemMap::new().words),
            _settled: false,
            _stats: SettleStats::default(),
        })
    }
}

/// The top's wiring from one table: each row `dst <= src;` becomes one statement of `update()`
/// (the simulation), one `connect()` of `dst`, and one `always @(*) dst = src;` of the Verilog
/// (`hdl()`), so the simulated and the generated wiring cannot differ. A port is `block.port`
/// (`block$port` in the Verilog) or a port of the top; a source is a port, or `!a | b` (the
/// core's reset), which is all the wiring needs.
///
/// One `always @(*)` per wire: the slave's and the core's logic are each one process, so wiring
/// them in one process would look like a combinational loop to Verilator (`UNOPTFLAT`). That is
/// why the table does not emit an `#[hdl_gen] fn update`: the attribute does accept an
/// `update()` emitted by a `macro_rules!` (it sees the expanded tokens), but RustHDL writes an
/// `#[hdl_gen]` body as a single `always @(*) begin ... end` process (and `!` as `~`), which is
/// that loop, and not the Verilog in `hdl/`. So the table emits a plain `update()`, its
/// `connect()` and the `Verilog::Custom` text side by side, from the same rows: the closest
/// equivalent of one `#[hdl_gen]` description.
macro_rules! top_wiring {
    ($($dst:ident $(. $dport:ident)? <= $(! $neg:ident $(. $nport:ident)? |)? $src:ident $(. $sport:ident)?;)*) => {
        impl<const W: usize, const P: usize, const L: usize, const TB: usize, const LA: usize, const LW: usize, const S: usize>
            CoprocTop<W, P, L, TB, LA, LW, S>
        {
            /// Which children ([`CHILDREN`] order) have an input port this table drives whose
            /// `next` differs from its `val()`: after [`Logic::update`], the children whose
            /// input ports change when they commit.
            fn inputs_pending(&self) -> [bool; 3] {
                let mut p = [false; 3];
                $($(
                    let _ = stringify!($dport);
                    p[child_index!($dst)] |= self.$dst.$dport.next != self.$dst.$dport.val();
                )?)*
                p
            }
        }

        impl<const W: usize, const P: usize, const L: usize, const TB: usize, const LA: usize, const LW: usize, const S: usize> Logic
            for CoprocTop<W, P, L, TB, LA, LW, S>
        {
        fn update(&mut self) {
            $(self.$dst$(.$dport)?.next = $(!self.$neg$(.$nport)?.val() |)? self.$src$(.$sport)?.val();)*
        }

        fn connect(&mut self) {
            $(self.$dst$(.$dport)?.connect();)*
        }

        fn hdl(&self) -> Verilog {
            let wires: &[&str] = &[$(concat!(
                "always @(*) ",
                stringify!($dst),
                $("$", stringify!($dport),)?
                " = ",
                $("!", stringify!($neg), $("$", stringify!($nport),)? " | ",)?
                stringify!($src),
                $("$", stringify!($sport),)?
                ";"
            )),*];
            Verilog::Custom(wires.join("\n"))
        }
        }
    };
}

/// The index of a child block in [`CHILDREN`] (a wiring row into any other block does not compile).
macro_rules! child_index {
    (slave) => {
        0
    };
    (core) => {
        1
    };
    (mem) => {
        2
    };
}

top_wiring! {
    slave.hclk <= hclk;
    core.clock <= hclk;
    mem.clock <= hclk;
    slave.hresetn <= hresetn;
    slave.hsel <= hsel;
    slave.haddr <= haddr;
    slave.htrans <= htrans;
    slave.hwrite <= hwrite;
    slave.hsize <= hsize;
    slave.hwdata <= hwdata;
    slave.hready <= hready;
    hrdata <= slave.hrdata;
    hreadyout <= slave.hreadyout;
    hresp <= slave.hresp;
    irq <= slave.irq;
    mem.host_addr <= slave.mem_addr;
    mem.host_wdata <= slave.mem_wdata;
    mem.host_we <= slave.mem_we;
    mem.host_re <= slave.mem_re;
    slave.mem_rdata <= mem.host_rdata;
    mem.core_sel <= core.busy;
    mem.we <= core.mem_we;
    mem.waddr <= core.mem_waddr;
    mem.wdata <= core.mem_wdata;
    mem.re_a <= core.mem_re_a;
    mem.raddr_a <= core.mem_raddr_a;
    mem.own <= core.mem_own;
    mem.own_addr <= core.mem_own_addr;
    mem.re_b <= core.mem_re_b;
    mem.raddr_b <= core.mem_raddr_b;
    core.mem_rdata_a <= mem.rdata_a;
    core.mem_rdata_b <= mem.rdata_b;
    core.mem_lzc_a <= mem.lzc_a;
    core.start_predict <= slave.start_predict;
    core.start_update <= slave.start_update;
    core.start_step <= slave.start_step;
    core.rows <= slave.rows;
    core.update_form <= slave.update_form;
    core.gate_en <= slave.gate_en;
    core.resume <= slave.resume;
    slave.paused <= core.paused;
    slave.busy <= core.busy;
    slave.done <= core.done;
    slave.err_saturated <= core.err_saturated;
    slave.err_not_pd <= core.err_not_pd;
    slave.err_acc_overflow <= core.err_acc_overflow;
    slave.npd_pivot <= core.npd_pivot;
    slave.cycles <= core.cycles;
    slave.sat_count <= core.sat_count;
    core.reset <= !hresetn | slave.soft_reset;
}

/// The top's child blocks, in the order its derived `update_all` runs them.
// Read by the test below and named by the docs (a wiring table's child order).
#[cfg_attr(not(test), allow(dead_code))]
pub const CHILDREN: [&str; 3] = ["slave", "core", "mem"];

/// The fields the derived `update_all` (and `accept`) visit, in order: the ports
/// [`CoprocTop::settle`] commits itself, then [`CHILDREN`] (a test checks it against `accept`).
#[cfg_attr(not(test), allow(dead_code))]
pub const FIELDS: [&str; 16] = [
    "hclk",
    "hresetn",
    "hsel",
    "haddr",
    "htrans",
    "hwrite",
    "hsize",
    "hwdata",
    "hready",
    "hrdata",
    "hreadyout",
    "hresp",
    "irq",
    "slave",
    "core",
    "mem",
];

impl<const W: usize, const P: usize, const L: usize, const TB: usize, const LA: usize, const LW: usize, const S: usize>
    CoprocTop<W, P, L, TB, LA, LW, S>
{
    /// RustHDL's settle ([`simulate`]: passes of the derived `update_all` until `has_changed`
    /// is false, at most `max_iters`; false if it does not settle), pass for pass, except that
    /// a child is not run in a pass where running it provably changes nothing: none of its
    /// signals changed in its previous pass and none of its input ports changes in this one
    /// (`CoprocTop::inputs_pending`). Every kernel under it would then read the values it
    /// read last time and every `changed` flag false, so the combinational kernels
    /// (`#[hdl_gen]`, the wiring, the hand-written ones) would write the same `next`s and the
    /// registers (RustHDL's `DFF`, and the hand-written blocks, which act on `pos_edge()` only
    /// and set their outputs in the same pass) would do nothing: no signal would change. So
    /// the signals after every pass are `simulate`'s. A settle that follows a settled one
    /// (`_settled`: only the top's input ports have been driven since, and they commit in
    /// the top) starts from that state; any other starts by running every child.
    pub fn settle(&mut self, max_iters: usize) -> bool {
        let mut changed = [!self._settled; 3];
        self._settled = false;
        for _ in 0..max_iters {
            self._stats.passes += 1;
            self.update();
            let pending = self.inputs_pending();
            let mut any = false;
            macro_rules! commit {
                ($($f:ident),*) => {
                    $(
                        self.$f.update_all();
                        any |= self.$f.has_changed();
                    )*
                };
            }
            commit!(hclk, hresetn, hsel, haddr, htrans, hwrite, hsize, hwdata, hready, hrdata, hreadyout, hresp, irq);
            if changed[0] || pending[0] {
                self.slave.update_all();
                changed[0] = self.slave.has_changed();
                self._stats.runs[0] += 1;
            }
            if changed[1] || pending[1] {
                self.core.update_all();
                changed[1] = self.core.has_changed();
                self._stats.runs[1] += 1;
            }
            if changed[2] || pending[2] {
                self.mem.update_all();
                changed[2] = self.mem.has_changed();
                self._stats.runs[2] += 1;
            }
            if !(any || changed.contains(&true)) {
                self._settled = true;
                return true;
            }
        }
        false
    }

    /// What [`CoprocTop::settle`] has run since the top was made.
    pub fn settle_stats(&self) -> SettleStats {
        self._stats
    }

    /// One clock (fall, settle, rise, settle: [`crate::hw::Clocked::cycle`]) with
    /// [`CoprocTop::settle`].
    pub fn cycle(&mut self) -> Result<(), HwError> {
        for high in [false, true] {
            self.hclk.next = Clock { clk: high };
            if !self.settle(crate::hw::SETTLE_ITERS) {
                return Err(HwError::NoConvergence);
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The scopes `accept` visits directly under the top.
    #[derive(Default)]
    struct Fields {
        depth: usize,
        names: Vec<String>,
    }

    impl rust_hdl::core::probe::Probe for Fields {
        fn visit_start_scope(&mut self, name: &str, _node: &dyn Block) {
            if self.depth == 1 {
                self.names.push(name.into());
            }
            self.depth += 1;
        }
        fn visit_end_scope(&mut self, _name: &str, _node: &dyn Block) {
            self.depth -= 1;
        }
        fn visit_atom(&mut self, name: &str, _signal: &dyn rust_hdl::core::atom::Atom) {
            if self.depth == 1 {
                self.names.push(name.into());
            }
        }
    }

    /// The one-lane top at W = 26 for the plan `hdl/` is built for.
    fn top() -> CoprocTop<26, 52> {
        let image = UcodeImage::for_plan(&crate::codegen::plan(26).unwrap(), 1).unwrap();
        CoprocTop::<26, 52>::new(&image).unwrap()
    }

    /// [`CoprocTop::settle_stats`] counts every pass and every child's run: at least two
    /// passes a settle (one that changes something, one that finds nothing changed), no child
    /// run more often than there are passes, and an idle clock's second settle of a settled top
    /// skipping the children it can.
    #[test]
    fn settle_stats_count_the_passes_and_runs() {
        let mut top = top();
        assert_eq!(top.settle_stats(), SettleStats::default());
        top.hresetn.next = true;
        let clocks = 20;
        for _ in 0..clocks {
            top.cycle().unwrap();
        }
        let st = top.settle_stats();
        assert!(st.passes >= 4 * clocks, "two settles a clock, two passes or more each: {st:?}");
        assert!(st.passes <= 2 * clocks * crate::hw::SETTLE_ITERS as u64, "{st:?}");
        for r in st.runs {
            assert!(r >= 2 * clocks && r <= st.passes, "each child runs in each settle, at most once a pass: {st:?}");
        }
        assert!(st.runs.iter().any(|&r| r < st.passes), "a pass skips a child whose inputs did not change: {st:?}");
    }

    /// [`CoprocTop::settle`] commits the fields the derived `update_all` does, in its order.
    #[test]
    fn settle_visits_every_field() {
        let top = top();
        let mut f = Fields::default();
        top.accept("top", &mut f);
        assert_eq!(f.names, FIELDS);
        assert_eq!(&FIELDS[13..], CHILDREN);
    }
}
