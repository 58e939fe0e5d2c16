//! The cosimulation bridge's wire format: how firmware under QEMU reaches a simulated
//! coprocessor. Stock QEMU cannot model a custom AHB device, so the firmware's bus
//! (`firmware/src/bridge.rs`) sends each transfer as a [`Request`] over semihosting file I/O
//! (a host FIFO) to `qekf cosim`, which owns the simulated circuit (RustHDL or Verilator), runs
//! the transfer on its AHB pins and answers with a [`Response`] on a second FIFO.
//!
//! Time: every request carries two time stamps from the M3: `t_in`, taken as the bridge call
//! began, and `t_prev_out`, taken as the previous call returned, both in SysTick ticks
//! extended to 64 bits (`firmware/src/icount.rs`; under QEMU `-icount shift=S` an interval of
//! `n` instructions is `n 2^S / 40` ticks, so [`instructions`] gives `n` exactly for S >= 7).
//! The instructions in between are the M3's own work since the last transfer (the bridge's
//! code is outside the window but for a constant calibrated with [`Kind::Calibrate`]), so the
//! host can clock the coprocessor for exactly the cycles the M3 computed while it ran: the
//! cycle timeline, overlap included, is the host's (`qekf::cosim`).
//!
//! Little-endian, fixed sizes: a request is [`REQUEST_BYTES`], a response
//! [`RESPONSE_BYTES`].

/// What a request asks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum Kind {
    /// The first request: `value` = the firmware's bridge version ([`VERSION`]), `offset` = the
    /// QEMU icount shift the firmware measured (the unit of the stamps, [`instructions`]). The response's data is the host's [`VERSION`].
    Hello = 1,
    /// A 32-bit read at byte `offset` of the aperture.
    Read = 2,
    /// A 32-bit write of `value` at byte `offset`.
    Write = 3,
    /// Sleep until the coprocessor's irq output is high, at most `value` clocks; data 1 if
    /// it rose, 0 if not.
    WaitIrq = 4,
    /// A step begins: `value` = k.
    StepBegin = 5,
    /// The step ends: `value` = k, `offset` = its measurement rows (0: no update).
    StepEnd = 6,
    /// Sent twice in a row with nothing in between: the host takes the instructions between
    /// them as the bridge's own per-call overhead.
    Calibrate = 7,
    /// The firmware is done: `value` = its exit status (0 = ok).
    Bye = 8,
}

impl Kind {
    pub fn from_u32(v: u32) -> Option<Kind> {
        Some(match v {
            1 => Kind::Hello,
            2 => Kind::Read,
            3 => Kind::Write,
            4 => Kind::WaitIrq,
            5 => Kind::StepBegin,
            6 => Kind::StepEnd,
            7 => Kind::Calibrate,
            8 => Kind::Bye,
            _ => return None,
        })
    }
}

/// Version of this format; [`Kind::Hello`] checks it on both sides.
pub const VERSION: u32 = 1;
/// The FIFOs, by name in the directory QEMU runs in: the firmware opens the request FIFO for
/// writing first, then the response FIFO for reading (the host opens them in the same order).
pub const REQUEST_FIFO: &str = "qekf-bridge.req";
pub const RESPONSE_FIFO: &str = "qekf-bridge.rsp";
pub const REQUEST_BYTES: usize = 28;
pub const RESPONSE_BYTES: usize = 8;

/// One request.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Request {
    pub kind: Kind,
    pub offset: u32,
    pub value: u32,
    /// SysTick ticks (extended) when this call began.
    pub t_in: u64,
    /// SysTick ticks when the previous call returned.
    pub t_prev_out: u64,
}

/// Virtual nanoseconds per SysTick tick on mps2-an385 (25 MHz SYSCLK).
pub const TICK_NS: u64 = 40;

/// Instructions in an interval of `ticks` SysTick ticks under `-icount shift=S`: the nearest
/// integer to `ticks * 40 / 2^S`, exact for S >= 7 (3.2 ticks per instruction, so the phase
/// error of under one tick is under half an instruction).
pub fn instructions(ticks: u64, shift: u32) -> u64 {
    let num = u128::from(ticks) * u128::from(TICK_NS);
    let half = 1u128 << shift >> 1;
    ((num + half) >> shift) as u64
}

/// How a request ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum Status {
    Ok = 0,
    /// The slave answered the transfer with an AHB ERROR response.
    BusError = 1,
    /// The simulator failed (the host reports why); the firmware must stop.
    SimError = 2,
    /// The request was not understood.
    BadRequest = 3,
}

/// One response.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Response {
    pub status: Status,
    pub data: u32,
}

/// Why bytes are not a request or a response.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DecodeError {
    Kind(u32),
    Status(u32),
}

impl core::fmt::Display for DecodeError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            DecodeError::Kind(k) => write!(f, "unknown request kind {k}"),
            DecodeError::Status(s) => write!(f, "unknown response status {s}"),
        }
    }
}

/// The format as C definitions (`hdl/qekf_bridge.h`, for the example C driver's bridge):
/// version, sizes, FIFO names, request kinds, response statuses and field offsets.
pub fn write_c_header(out: &mut impl core::fmt::Write) -> core::fmt::Result {
    writeln!(out, "/* Generated by `qekf codegen` from qekf_core::bridge: the cosimulation bridge's wire format")?;
    writeln!(out, " * (requests and responses over two host FIFOs by semihosting; little-endian, fixed sizes). */")?;
    writeln!(out, "#ifndef QEKF_BRIDGE_H")?;
    writeln!(out, "#define QEKF_BRIDGE_H")?;
    writeln!(out)?;
    writeln!(out, "#define QEKF_BRIDGE_VERSION {VERSION}u")?;
    writeln!(out, "#define QEKF_BRIDGE_REQUEST_FIFO \"{REQUEST_FIFO}\"")?;
    writeln!(out, "#define QEKF_BRIDGE_RESPONSE_FIFO \"{RESPONSE_FIFO}\"")?;
    writeln!(out, "#define QEKF_BRIDGE_REQUEST_BYTES {REQUEST_BYTES}u")?;
    writeln!(out, "#define QEKF_BRIDGE_RESPONSE_BYTES {RESPONSE_BYTES}u")?;
    writeln!(out, "/* Request: kind, offset, value (u32 each), t_in, t_prev_out (u64 SysTick ticks). */")?;
    for (name, at) in [("KIND", 0), ("OFFSET", 4), ("VALUE", 8), ("T_IN", 12), ("T_PREV_OUT", 20)] {
        writeln!(out, "#define QEKF_BRIDGE_REQ_{name}_AT {at}u")?;
    }
    writeln!(out, "/* Response: status, data (u32 each). */")?;
    writeln!(out, "#define QEKF_BRIDGE_RSP_STATUS_AT 0u")?;
    writeln!(out, "#define QEKF_BRIDGE_RSP_DATA_AT 4u")?;
    for (name, k) in [
        ("HELLO", Kind::Hello),
        ("READ", Kind::Read),
        ("WRITE", Kind::Write),
        ("WAIT_IRQ", Kind::WaitIrq),
        ("STEP_BEGIN", Kind::StepBegin),
        ("STEP_END", Kind::StepEnd),
        ("CALIBRATE", Kind::Calibrate),
        ("BYE", Kind::Bye),
    ] {
        writeln!(out, "#define QEKF_BRIDGE_KIND_{name} {}u", k as u32)?;
    }
    for (name, st) in [("OK", Status::Ok), ("BUS_ERROR", Status::BusError), ("SIM_ERROR", Status::SimError), ("BAD_REQUEST", Status::BadRequest)] {
        writeln!(out, "#define QEKF_BRIDGE_STATUS_{name} {}u", st as u32)?;
    }
    writeln!(out)?;
    writeln!(out, "#endif /* QEKF_BRIDGE_H */")
}

fn u32_at(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

fn u64_at(b: &[u8], at: usize) -> u64 {
    u64::from(u32_at(b, at)) | (u64::from(u32_at(b, at + 4)) << 32)
}

impl Request {
    pub fn to_bytes(&self) -> [u8; REQUEST_BYTES] {
        let mut b = [0u8; REQUEST_BYTES];
        b[0..4].copy_from_slice(&(self.kind as u32).to_le_bytes());
        b[4..8].copy_from_slice(&self.offset.to_le_bytes());
        b[8..12].copy_from_slice(&self.value.to_le_bytes());
        b[12..20].copy_from_slice(&self.t_in.to_le_bytes());
        b[20..28].copy_from_slice(&self.t_prev_out.to_le_bytes());
        b
    }

    pub fn from_bytes(b: &[u8; REQUEST_BYTES]) -> Result<Request, DecodeError> {
        let k = u32_at(b, 0);
        Ok(Request {
            kind: Kind::from_u32(k).ok_or(DecodeError::Kind(k))?,
            offset: u32_at(b, 4),
            value: u32_at(b, 8),
            t_in: u64_at(b, 12),
            t_prev_out: u64_at(b, 20),
        })
    }
}

impl Response {
    pub fn to_bytes(&self) -> [u8; RESPONSE_BYTES] {
        let mut b = [0u8; RESPONSE_BYTES];
        b[0..4].copy_from_slice(&(self.status as u32).to_le_bytes());
        b[4..8].copy_from_slice(&self.data.to_le_bytes());
        b
    }

    pub fn from_bytes(b: &[u8; RESPONSE_BYTES]) -> Result<Response, DecodeError> {
        let s = u32_at(b, 0);
        let status = match s {
            0 => Status::Ok,
            1 => Status::BusError,
            2 => Status::SimError,
            3 => Status::BadRequest,
            _ => return Err(DecodeError::Status(s)),
        };
        Ok(Response { status, data: u32_at(b, 4) })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn requests_and_responses_round_trip() {
        for kind in [Kind::Hello, Kind::Read, Kind::Write, Kind::WaitIrq, Kind::StepBegin, Kind::StepEnd, Kind::Calibrate, Kind::Bye] {
            let r = Request { kind, offset: 0x1234_5678, value: 0x9abc_def0, t_in: 0x0123_4567_89ab_cdef, t_prev_out: u64::MAX - 7 };
            assert_eq!(Request::from_bytes(&r.to_bytes()), Ok(r));
        }
        for status in [Status::Ok, Status::BusError, Status::SimError, Status::BadRequest] {
            let r = Response { status, data: 0xdead_beef };
            assert_eq!(Response::from_bytes(&r.to_bytes()), Ok(r));
        }
    }

    #[test]
    fn ticks_give_exact_instruction_counts_at_shift_7() {
        // n instructions last n * 3.2 ticks, seen as the floor or ceiling of that.
        for n in [0u64, 1, 2, 3, 5, 17, 1000, 123_457, 5_000_001] {
            let exact = n * 128;
            for ticks in [exact / 40, exact.div_ceil(40)] {
                assert_eq!(instructions(ticks, 7), n, "{ticks} ticks");
            }
        }
        assert_eq!(instructions(3, 0), 120);
    }

    #[test]
    fn unknown_codes_are_errors() {
        let mut b = Request { kind: Kind::Read, offset: 0, value: 0, t_in: 0, t_prev_out: 0 }.to_bytes();
        b[0] = 99;
        assert_eq!(Request::from_bytes(&b), Err(DecodeError::Kind(99)));
        let mut b = Response { status: Status::Ok, data: 0 }.to_bytes();
        b[0] = 9;
        assert_eq!(Response::from_bytes(&b), Err(DecodeError::Status(9)));
    }
}
