//! The AHB-Lite pins of the coprocessor top as plain values ([`AhbIn`], [`AhbOut`]) and the
//! top behind them ([`AhbPins`]): what the AHB master ([`super::rtl::AhbMaster`]) drives and
//! samples, clock by clock.
//!
//! The pins have a file of their own because three sides meet on them and none should
//! depend on another to reach them: the master that drives them (`rtl.rs`), the RustHDL top
//! that answers them (the impl below for [`CoprocTop`], the pins to and from its signals) and
//! the Verilated model of the top's Verilog (`verilator.rs`, [`super::verilator::VerilatorTop`]).
//! They are not in `ahb.rs` because that is the slave circuit (its ports as RustHDL signals,
//! with the HTRANS and HSIZE codes the master puts on these pins), and the trait is the whole
//! top's (its word width, its memory probe), not the slave's. `coproc` re-exports the three
//! names.

use super::bits::{from_bits, to_bits};
use super::coproc::CoprocTop;
use super::HwError;

/// AHB-Lite pins of the top (inputs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct AhbIn {
    pub hresetn: bool,
    pub hsel: bool,
    pub haddr: u32,
    pub htrans: u32,
    pub hwrite: bool,
    pub hsize: u32,
    pub hwdata: u32,
    pub hready: bool,
}

/// AHB-Lite pins of the top (outputs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct AhbOut {
    pub hrdata: u32,
    pub hreadyout: bool,
    pub hresp: bool,
    pub irq: bool,
}

/// The top at any word width, behind its pins (what an AHB master drives).
pub trait AhbPins {
    fn word_bits(&self) -> u32;
    /// Sets the input pins (they take effect at the next [`AhbPins::settle`] or clock).
    fn drive(&mut self, pins: &AhbIn);
    /// Lets combinational logic settle with the current inputs.
    fn settle(&mut self) -> Result<(), HwError>;
    /// One clock (fall, settle, rise, settle).
    fn clock(&mut self) -> Result<(), HwError>;
    fn sample(&self) -> AhbOut;
    /// The matrix memory, if the implementation can show it (a debugging probe; the bus is
    /// the interface).
    fn memory(&self) -> Option<Vec<u64>> {
        None
    }
    /// The RustHDL simulator's settle work so far, if the implementation is that simulator.
    fn settle_stats(&self) -> Option<super::coproc::SettleStats> {
        None
    }
}

impl<const W: usize, const P: usize, const L: usize, const TB: usize, const LA: usize, const LW: usize, const S: usize> AhbPins
    for CoprocTop<W, P, L, TB, LA, LW, S>
{
    fn word_bits(&self) -> u32 {
        W as u32
    }

    fn drive(&mut self, p: &AhbIn) {
        self.hresetn.next = p.hresetn;
        self.hsel.next = p.hsel;
        self.haddr.next = to_bits(p.haddr as u128);
        self.htrans.next = to_bits(p.htrans as u128);
        self.hwrite.next = p.hwrite;
        self.hsize.next = to_bits(p.hsize as u128);
        self.hwdata.next = to_bits(p.hwdata as u128);
        self.hready.next = p.hready;
    }

    fn settle(&mut self) -> Result<(), HwError> {
        if CoprocTop::settle(self, super::SETTLE_ITERS) {
            Ok(())
        } else {
            Err(HwError::NoConvergence)
        }
    }

    fn clock(&mut self) -> Result<(), HwError> {
        CoprocTop::cycle(self)
    }

    fn sample(&self) -> AhbOut {
        AhbOut { hrdata: from_bits(self.hrdata.val()) as u32, hreadyout: self.hreadyout.val(), hresp: self.hresp.val(), irq: self.irq.val() }
    }

    fn memory(&self) -> Option<Vec<u64>> {
        Some(self.mem.words().to_vec())
    }

    fn settle_stats(&self) -> Option<super::coproc::SettleStats> {
        Some(CoprocTop::settle_stats(self))
    }
}
