//! The coprocessor's bus under QEMU (feature `coproc`): every register access of the driver
//! is a [`qekf_core::bridge::Request`] written over semihosting to a host FIFO, answered on a
//! second one by `qekf cosim`, which runs the transfer on the simulated circuit's AHB pins.
//!
//! Stock QEMU cannot model a custom memory-mapped device; semihosting file I/O is in every
//! QEMU and needs nothing but two named pipes (the project is MIT; an ARM emulator with MMIO
//! hooks, unicorn, is GPL-2.0). The FIFOs are opened by relative name, so in the directory
//! QEMU runs in: `qekf_core::bridge::REQUEST_FIFO` (written) and `RESPONSE_FIFO` (read), in
//! that order, as the host opens them.
//!
//! Each call stamps the SysTick time as it begins and as it returns ([`icount::ticks`]), so
//! the host knows how many instructions the M3 executed between two transfers and clocks the
//! coprocessor for as many cycles: the bridge's own instructions drop out, but for a constant
//! the host calibrates from two back-to-back [`Kind::Calibrate`] calls.
//!
//! As a [`Bus`] it cannot fail (`Error = Never`, as [`qekf_driver::Mmio`]): an AHB ERROR
//! response is a bus fault on the target, and so is a failed bridge here: the firmware reports
//! it and exits with status 1. So the driver compiles exactly as for the target's MMIO bus, and
//! the instructions counted between transfers are the ones it would execute there.

use cortex_m_semihosting::syscall;
use qekf_core::bridge::{self, Kind, Request, Response, Status, REQUEST_BYTES, RESPONSE_BYTES, VERSION};
use qekf_driver::{Bus, Never};

use crate::icount;

/// What can go wrong on the bridge.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BridgeError {
    /// A FIFO could not be opened (no `qekf cosim` on the other side).
    Open,
    /// A request or response was cut short (the host went away).
    Io,
    /// The response did not decode.
    Decode,
    /// The host speaks another version of the format.
    Version { host: u32 },
    /// The slave answered with an AHB ERROR response.
    BusError,
    /// The host's simulator failed.
    Sim,
    /// The host did not understand the request.
    BadRequest,
}

/// The bridge's two FIFOs and the last return stamp.
pub struct BridgeBus {
    req: usize,
    rsp: usize,
    last_out: u64,
}

fn open(name: &str, mode: usize) -> Result<usize, BridgeError> {
    // Semihosting wants a C string.
    let mut c = [0u8; 64];
    if name.len() >= c.len() {
        return Err(BridgeError::Open);
    }
    c[..name.len()].copy_from_slice(name.as_bytes());
    // SAFETY: `c` is NUL-terminated and lives across the call; the length excludes the NUL.
    let fd = unsafe { syscall!(OPEN, c.as_ptr(), mode, name.len()) } as isize;
    if fd < 0 {
        Err(BridgeError::Open)
    } else {
        Ok(fd as usize)
    }
}

impl BridgeBus {
    /// Opens the FIFOs, says hello (the format's version and the icount shift, the unit of
    /// the stamps) and calibrates the per-call overhead.
    pub fn open(icount_shift: u32) -> Result<BridgeBus, BridgeError> {
        let req = open(bridge::REQUEST_FIFO, cortex_m_semihosting::nr::open::W_TRUNC_BINARY)?;
        let rsp = open(bridge::RESPONSE_FIFO, cortex_m_semihosting::nr::open::R_BINARY)?;
        let mut b = BridgeBus { req, rsp, last_out: icount::ticks() };
        let host = b.call(Kind::Hello, icount_shift, VERSION)?;
        if host != VERSION {
            return Err(BridgeError::Version { host });
        }
        // Through the very function every transfer takes, so that the calibrated overhead is
        // the one between two transfers.
        b.transfer(Kind::Calibrate, 0, 0);
        b.transfer(Kind::Calibrate, 0, 0);
        Ok(b)
    }

    /// One request and its response.
    #[inline(always)]
    fn call(&mut self, kind: Kind, offset: u32, value: u32) -> Result<u32, BridgeError> {
        let t_in = icount::ticks();
        let bytes = Request { kind, offset, value, t_in, t_prev_out: self.last_out }.to_bytes();
        // SAFETY: the buffer lives across the call; WRITE returns the bytes not written.
        let left = unsafe { syscall!(WRITE, self.req, bytes.as_ptr(), REQUEST_BYTES) };
        if left != 0 {
            return Err(BridgeError::Io);
        }
        let mut buf = [0u8; RESPONSE_BYTES];
        let mut got = 0;
        while got < RESPONSE_BYTES {
            let want = RESPONSE_BYTES - got;
            // SAFETY: writes at most `want` bytes into `buf[got..]`; READ returns the bytes
            // not read (all of them at end of file).
            let left = unsafe { syscall!(READ, self.rsp, buf[got..].as_mut_ptr(), want) };
            if left >= want {
                return Err(BridgeError::Io);
            }
            got += want - left;
        }
        let r = Response::from_bytes(&buf).map_err(|_| BridgeError::Decode)?;
        self.last_out = icount::ticks();
        match r.status {
            Status::Ok => Ok(r.data),
            Status::BusError => Err(BridgeError::BusError),
            Status::SimError => Err(BridgeError::Sim),
            Status::BadRequest => Err(BridgeError::BadRequest),
        }
    }

    /// Step k begins (the host's cycle accounting of a step runs from here).
    pub fn step_begin(&mut self, k: u32) -> Result<(), BridgeError> {
        self.call(Kind::StepBegin, 0, k).map(|_| ())
    }

    /// Step k ended after an update over `rows` rows (0: none).
    pub fn step_end(&mut self, k: u32, rows: u32) -> Result<(), BridgeError> {
        self.call(Kind::StepEnd, rows, k).map(|_| ())
    }

    /// The last request: the firmware's verdict.
    pub fn bye(&mut self, ok: bool) -> Result<(), BridgeError> {
        self.call(Kind::Bye, 0, u32::from(!ok)).map(|_| ())
    }
}

/// The accesses inline into the driver, so that between the driver's code and the stamped
/// window there is only the call of [`BridgeBus::call`] (where an MMIO bus has its load or
/// store): what the host subtracts as the calibrated overhead.
impl Bus for BridgeBus {
    type Error = Never;
    #[inline(always)]
    fn read(&mut self, offset: u32) -> Result<u32, Never> {
        Ok(self.transfer(Kind::Read, offset, 0))
    }
    #[inline(always)]
    fn write(&mut self, offset: u32, value: u32) -> Result<(), Never> {
        self.transfer(Kind::Write, offset, value);
        Ok(())
    }
    fn has_irq(&self) -> bool {
        true
    }
    fn wait_irq(&mut self, budget: u32) -> Result<bool, Never> {
        Ok(self.transfer(Kind::WaitIrq, 0, budget) == 1)
    }
}

impl BridgeBus {
    /// A transfer that cannot fail: a failure is the target's bus fault (reported, exit 1).
    #[inline(never)]
    fn transfer(&mut self, kind: Kind, offset: u32, value: u32) -> u32 {
        match self.call(kind, offset, value) {
            Ok(v) => v,
            Err(e) => {
                cortex_m_semihosting::hprintln!("error: bus fault on the cosimulation bridge ({:?} at offset {:#x}): {:?}", kind, offset, e);
                cortex_m_semihosting::debug::exit(cortex_m_semihosting::debug::EXIT_FAILURE);
                #[allow(clippy::empty_loop)]
                loop {}
            }
        }
    }
}
