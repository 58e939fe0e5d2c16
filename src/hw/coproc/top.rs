//! The coprocessor top ([`CoprocTop`]): the AHB-Lite slave, the core and the matrix memory,
//! wired; the whole coprocessor as the Cortex-M3 sees it.

use qekf_core::memmap::MemMap;
use rust_hdl::prelude::*;

use super::builds::{build, top_module_name};
use super::core::Core;
use super::mem::MatrixMem;
use crate::hw::ahb::{AhbError, AhbSlave, ADDR_BITS};
use crate::hw::ucode::{self, UcodeImage, MEM_ADDR_BITS};
use crate::hw::{Clocked, HwError};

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
    };
}

impl<const W: usize, const P: usize, const L: usize, const TB: usize, const LA: usize, const LW: usize, const S: usize> Logic
    for CoprocTop<W, P, L, TB, LA, LW, S>
{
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
}

impl<const W: usize, const P: usize, const L: usize, const TB: usize, const LA: usize, const LW: usize, const S: usize> Clocked
    for CoprocTop<W, P, L, TB, LA, LW, S>
{
    fn clock_mut(&mut self) -> &mut Signal<In, Clock> {
        &mut self.hclk
    }
}
