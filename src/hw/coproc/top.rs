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

/// The top's wiring, one `always @(*)` per wire: the slave's and the core's logic are each one
/// process, so wiring them in one process would look like a combinational loop to Verilator.
const TOP_WIRING: &str = "\
always @(*) slave$hclk = hclk;
always @(*) core$clock = hclk;
always @(*) mem$clock = hclk;
always @(*) slave$hresetn = hresetn;
always @(*) slave$hsel = hsel;
always @(*) slave$haddr = haddr;
always @(*) slave$htrans = htrans;
always @(*) slave$hwrite = hwrite;
always @(*) slave$hsize = hsize;
always @(*) slave$hwdata = hwdata;
always @(*) slave$hready = hready;
always @(*) hrdata = slave$hrdata;
always @(*) hreadyout = slave$hreadyout;
always @(*) hresp = slave$hresp;
always @(*) irq = slave$irq;
always @(*) mem$host_addr = slave$mem_addr;
always @(*) mem$host_wdata = slave$mem_wdata;
always @(*) mem$host_we = slave$mem_we;
always @(*) mem$host_re = slave$mem_re;
always @(*) slave$mem_rdata = mem$host_rdata;
always @(*) mem$core_sel = core$busy;
always @(*) mem$we = core$mem_we;
always @(*) mem$waddr = core$mem_waddr;
always @(*) mem$wdata = core$mem_wdata;
always @(*) mem$re_a = core$mem_re_a;
always @(*) mem$raddr_a = core$mem_raddr_a;
always @(*) mem$own = core$mem_own;
always @(*) mem$own_addr = core$mem_own_addr;
always @(*) mem$re_b = core$mem_re_b;
always @(*) mem$raddr_b = core$mem_raddr_b;
always @(*) core$mem_rdata_a = mem$rdata_a;
always @(*) core$mem_rdata_b = mem$rdata_b;
always @(*) core$mem_lzc_a = mem$lzc_a;
always @(*) core$start_predict = slave$start_predict;
always @(*) core$start_update = slave$start_update;
always @(*) core$start_step = slave$start_step;
always @(*) core$rows = slave$rows;
always @(*) core$update_form = slave$update_form;
always @(*) core$gate_en = slave$gate_en;
always @(*) core$resume = slave$resume;
always @(*) slave$paused = core$paused;
always @(*) slave$busy = core$busy;
always @(*) slave$done = core$done;
always @(*) slave$err_saturated = core$err_saturated;
always @(*) slave$err_not_pd = core$err_not_pd;
always @(*) slave$err_acc_overflow = core$err_acc_overflow;
always @(*) slave$npd_pivot = core$npd_pivot;
always @(*) slave$cycles = core$cycles;
always @(*) slave$sat_count = core$sat_count;
always @(*) core$reset = !hresetn | slave$soft_reset;";

impl<const W: usize, const P: usize, const L: usize, const TB: usize, const LA: usize, const LW: usize, const S: usize> Logic
    for CoprocTop<W, P, L, TB, LA, LW, S>
{
    fn update(&mut self) {
        self.slave.hclk.next = self.hclk.val();
        self.core.clock.next = self.hclk.val();
        self.mem.clock.next = self.hclk.val();
        self.slave.hresetn.next = self.hresetn.val();
        self.slave.hsel.next = self.hsel.val();
        self.slave.haddr.next = self.haddr.val();
        self.slave.htrans.next = self.htrans.val();
        self.slave.hwrite.next = self.hwrite.val();
        self.slave.hsize.next = self.hsize.val();
        self.slave.hwdata.next = self.hwdata.val();
        self.slave.hready.next = self.hready.val();
        self.hrdata.next = self.slave.hrdata.val();
        self.hreadyout.next = self.slave.hreadyout.val();
        self.hresp.next = self.slave.hresp.val();
        self.irq.next = self.slave.irq.val();
        self.mem.host_addr.next = self.slave.mem_addr.val();
        self.mem.host_wdata.next = self.slave.mem_wdata.val();
        self.mem.host_we.next = self.slave.mem_we.val();
        self.mem.host_re.next = self.slave.mem_re.val();
        self.slave.mem_rdata.next = self.mem.host_rdata.val();
        self.mem.core_sel.next = self.core.busy.val();
        self.mem.we.next = self.core.mem_we.val();
        self.mem.waddr.next = self.core.mem_waddr.val();
        self.mem.wdata.next = self.core.mem_wdata.val();
        self.mem.re_a.next = self.core.mem_re_a.val();
        self.mem.raddr_a.next = self.core.mem_raddr_a.val();
        self.mem.own.next = self.core.mem_own.val();
        self.mem.own_addr.next = self.core.mem_own_addr.val();
        self.mem.re_b.next = self.core.mem_re_b.val();
        self.mem.raddr_b.next = self.core.mem_raddr_b.val();
        self.core.mem_rdata_a.next = self.mem.rdata_a.val();
        self.core.mem_rdata_b.next = self.mem.rdata_b.val();
        self.core.mem_lzc_a.next = self.mem.lzc_a.val();
        self.core.start_predict.next = self.slave.start_predict.val();
        self.core.start_update.next = self.slave.start_update.val();
        self.core.start_step.next = self.slave.start_step.val();
        self.core.rows.next = self.slave.rows.val();
        self.core.update_form.next = self.slave.update_form.val();
        self.core.gate_en.next = self.slave.gate_en.val();
        self.core.resume.next = self.slave.resume.val();
        self.slave.paused.next = self.core.paused.val();
        self.slave.busy.next = self.core.busy.val();
        self.slave.done.next = self.core.done.val();
        self.slave.err_saturated.next = self.core.err_saturated.val();
        self.slave.err_not_pd.next = self.core.err_not_pd.val();
        self.slave.err_acc_overflow.next = self.core.err_acc_overflow.val();
        self.slave.npd_pivot.next = self.core.npd_pivot.val();
        self.slave.cycles.next = self.core.cycles.val();
        self.slave.sat_count.next = self.core.sat_count.val();
        self.core.reset.next = !self.hresetn.val() | self.slave.soft_reset.val();
    }

    fn connect(&mut self) {
        self.slave.hclk.connect();
        self.core.clock.connect();
        self.mem.clock.connect();
        self.slave.hresetn.connect();
        self.slave.hsel.connect();
        self.slave.haddr.connect();
        self.slave.htrans.connect();
        self.slave.hwrite.connect();
        self.slave.hsize.connect();
        self.slave.hwdata.connect();
        self.slave.hready.connect();
        self.hrdata.connect();
        self.hreadyout.connect();
        self.hresp.connect();
        self.irq.connect();
        self.mem.host_addr.connect();
        self.mem.host_wdata.connect();
        self.mem.host_we.connect();
        self.mem.host_re.connect();
        self.slave.mem_rdata.connect();
        self.mem.core_sel.connect();
        self.mem.we.connect();
        self.mem.waddr.connect();
        self.mem.wdata.connect();
        self.mem.re_a.connect();
        self.mem.raddr_a.connect();
        self.mem.own.connect();
        self.mem.own_addr.connect();
        self.mem.re_b.connect();
        self.mem.raddr_b.connect();
        self.core.mem_rdata_a.connect();
        self.core.mem_rdata_b.connect();
        self.core.mem_lzc_a.connect();
        self.core.start_predict.connect();
        self.core.start_update.connect();
        self.core.start_step.connect();
        self.core.rows.connect();
        self.core.update_form.connect();
        self.core.gate_en.connect();
        self.core.resume.connect();
        self.slave.paused.connect();
        self.slave.busy.connect();
        self.slave.done.connect();
        self.slave.err_saturated.connect();
        self.slave.err_not_pd.connect();
        self.slave.err_acc_overflow.connect();
        self.slave.npd_pivot.connect();
        self.slave.cycles.connect();
        self.slave.sat_count.connect();
        self.core.reset.connect();
    }

    fn hdl(&self) -> Verilog {
        Verilog::Custom(TOP_WIRING.into())
    }
}

impl<const W: usize, const P: usize, const L: usize, const TB: usize, const LA: usize, const LW: usize, const S: usize> Clocked
    for CoprocTop<W, P, L, TB, LA, LW, S>
{
    fn clock_mut(&mut self) -> &mut Signal<In, Clock> {
        &mut self.hclk
    }
}
