//! qekf firmware for the Cortex-M3 of QEMU's `mps2-an385`.
//!
//! For now it replays `data/stewart/trace.csv` as the RS-485 packet stream the central module
//! would receive (encoded at build time by `build.rs` with the qekf-core protocol encoder),
//! parses it byte by byte with `qekf_core::protocol::Parser`, checks every sample against the
//! values it was encoded from, and prints over semihosting, one line per sample, the decoded
//! values in physical units and the instructions spent parsing (see `icount`). It exits with
//! semihosting code 0 if everything decoded exactly, 1 otherwise (and on panic or fault).
//!
//! Output (`sim/qemu/run-firmware.sh` runs it; `<n>` integers, `<x>` decimals):
//!
//! ```text
//! qekf-firmware: trace.csv replay over the sensor packet protocol (mps2-an385, Cortex-M3)
//! icount: shift=7 exact resolution=1 overhead=<n> wrap_handler=<n>
//! stream: samples=255 packets=510 bytes=10710
//! k,gyro_x,gyro_y,gyro_z,acc_x,acc_y,acc_z,m1_u,m1_v,m2_u,m2_v,m3_u,m3_v,m4_u,m4_v,imu_instr,markers_instr
//! 0,0.05436700619962337,-0.09269879989654883,...,9.86979501935,183,237,328,91,474,237,327,415,<n>,<n>
//! ... (one line per sample)
//! stats: bytes=10710 packets=510 packet_bytes=10710 crc_errors=0 bad_length=0 truncated=0 garbage_bytes=0 buffered=0
//! instr imu: packets=255 bytes=19 min=<n> mean=<x> max=<n>
//! instr markers: packets=255 bytes=23 min=<n> mean=<x> max=<n>
//! instr per byte: mean=<x>
//! instr feed: bytes=10710 packets=510 total=<n> per_byte=<x> per_packet=<x>
//! result: ok
//! ```
//!
//! The sample lines have `trace.csv`'s columns, decoded back to physical units (gyro rad/s,
//! acc m/s^2, marker pixels with -1 for not seen; the six IMU fields are empty where the
//! sample had no IMU packet), plus the instructions spent on each packet: pushing its bytes
//! through `Parser::push` (from the byte after the previous packet to its STOP), the loop
//! over them, and the typed decode (`Packet::sensor`); `imu_instr` is empty without an IMU
//! packet. `instr feed` times `Parser::feed` over the whole stream in one measurement.
//! Lines starting with `error:` report a problem; the last line is `result: ok` or
//! `result: FAIL (<n> errors)`.
#![no_std]
#![no_main]

mod icount;

use core::fmt::Write as _;
use cortex_m_rt::{entry, exception, ExceptionFrame};
use cortex_m_semihosting::{debug, hio, hprintln};
use panic_semihosting as _;
use qekf_core::protocol::{
    address, command, ImuSample, ImuScale, MarkerSet, Packet, Parser, ProtocolError, SensorPayload,
};

use icount::Icount;

/// The embedded packet stream (`build.rs`).
static STREAM: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/trace_packets.bin"));

/// What sample k must decode to (`build.rs`).
struct Expected {
    k: u32,
    imu: Option<ImuSample>,
    markers: MarkerSet,
}

include!(concat!(env!("OUT_DIR"), "/trace_expected.rs"));

/// Largest payload the firmware accepts.
const MAX_DATA: usize = 32;

/// A packet decoded inside the measured region (owned: it outlives the parser borrow).
#[derive(Clone, Copy)]
struct Decoded {
    address: u8,
    command: u8,
    payload: Result<SensorPayload, ProtocolError>,
}

fn decode(p: Packet<'_>) -> Decoded {
    Decoded {
        address: p.address,
        command: p.command,
        payload: p.sensor(),
    }
}

/// Min / sum / max of instruction counts.
#[derive(Clone, Copy)]
struct Tally {
    n: u32,
    bytes: usize,
    min: u64,
    max: u64,
    sum: u64,
}

impl Tally {
    const fn new(bytes: usize) -> Self {
        Self {
            n: 0,
            bytes,
            min: u64::MAX,
            max: 0,
            sum: 0,
        }
    }
    fn add(&mut self, x: u64) {
        self.n += 1;
        self.min = self.min.min(x);
        self.max = self.max.max(x);
        self.sum += x;
    }
    fn print(&self, name: &str) {
        if self.n == 0 {
            hprintln!("instr {}: packets=0", name);
            return;
        }
        hprintln!(
            "instr {}: packets={} bytes={} min={} mean={:.2} max={}",
            name,
            self.n,
            self.bytes,
            self.min,
            self.sum as f64 / f64::from(self.n),
            self.max
        );
    }
}

/// A line buffer, so each output line is one semihosting write.
struct Line {
    buf: [u8; 512],
    len: usize,
}

impl Line {
    const fn new() -> Self {
        Self {
            buf: [0; 512],
            len: 0,
        }
    }
    fn flush(&mut self) {
        if let Ok(mut out) = hio::hstdout() {
            let _ = out.write_all(&self.buf[..self.len]);
            let _ = out.write_all(b"\n");
        }
        self.len = 0;
    }
}

impl core::fmt::Write for Line {
    fn write_str(&mut self, s: &str) -> core::fmt::Result {
        let end = self.len + s.len();
        if end > self.buf.len() {
            return Err(core::fmt::Error);
        }
        self.buf[self.len..end].copy_from_slice(s.as_bytes());
        self.len = end;
        Ok(())
    }
}

fn exit(ok: bool) -> ! {
    debug::exit(if ok {
        debug::EXIT_SUCCESS
    } else {
        debug::EXIT_FAILURE
    });
    #[allow(clippy::empty_loop)]
    loop {}
}

#[entry]
fn main() -> ! {
    let cp = cortex_m::Peripherals::take().unwrap();
    hprintln!(
        "qekf-firmware: trace.csv replay over the sensor packet protocol (mps2-an385, Cortex-M3)"
    );
    let ic = match Icount::init(cp.SYST) {
        Ok(ic) => ic,
        Err(e) => {
            hprintln!("error: icount: {}", e);
            exit(false);
        }
    };
    hprintln!(
        "icount: shift={} {} resolution={} overhead={} wrap_handler={}",
        ic.shift(),
        if ic.exact() { "exact" } else { "approximate" },
        ic.resolution(),
        ic.overhead(),
        ic.handler_cost()
    );
    hprintln!(
        "stream: samples={} packets={} bytes={}",
        SAMPLES,
        PACKETS,
        STREAM.len()
    );
    hprintln!(
        "k,gyro_x,gyro_y,gyro_z,acc_x,acc_y,acc_z,m1_u,m1_v,m2_u,m2_v,m3_u,m3_v,m4_u,m4_v,imu_instr,markers_instr"
    );

    let scale = ImuScale::LSM6DS3H;
    let mut parser = Parser::<MAX_DATA>::new();
    let mut line = Line::new();
    let (mut errors, mut sample) = (0u32, 0usize);
    let mut imu: Option<(ImuSample, u64)> = None;
    let mut imu_tally = Tally::new(qekf_core::protocol::frame_len(ImuSample::LEN));
    let mut marker_tally = Tally::new(qekf_core::protocol::frame_len(MarkerSet::LEN));
    let mut total_instr = 0u64;

    let mut handle = |d: Decoded, instr: u64, errors: &mut u32, line: &mut Line| match (
        d.command, d.address, d.payload,
    ) {
        (command::IMU_SAMPLE, address::IMU, Ok(SensorPayload::Imu(s))) => {
            if imu.is_some() {
                hprintln!("error: sample {}: two IMU packets", sample);
                *errors += 1;
            }
            imu = Some((s, instr));
            imu_tally.add(instr);
        }
        (command::MARKER_SET, address::CAMERA, Ok(SensorPayload::Markers(m))) => {
            marker_tally.add(instr);
            let this_imu = imu.take();
            let Some(exp) = EXPECTED.get(sample) else {
                hprintln!("error: packet beyond the {} samples", SAMPLES);
                *errors += 1;
                return;
            };
            if this_imu.map(|(s, _)| s) != exp.imu || m != exp.markers {
                hprintln!(
                    "error: sample k={} decodes differently from what was encoded",
                    exp.k
                );
                *errors += 1;
            }
            let _ = write!(line, "{}", exp.k);
            match this_imu {
                Some((s, _)) => {
                    for v in s.gyro_rad_s(&scale).iter().chain(s.acc_m_s2(&scale).iter()) {
                        let _ = write!(line, ",{}", v);
                    }
                }
                None => {
                    let _ = write!(line, ",,,,,,");
                }
            }
            for uv in m.to_pixels() {
                for c in uv {
                    let _ = write!(line, ",{}", c as i32);
                }
            }
            match this_imu {
                Some((_, n)) => {
                    let _ = write!(line, ",{},{}", n, instr);
                }
                None => {
                    let _ = write!(line, ",,{}", instr);
                }
            }
            line.flush();
            sample += 1;
        }
        (c, a, p) => {
            hprintln!(
                "error: unexpected packet: address {:#04x} command {:#04x} payload {:?}",
                a,
                c,
                p
            );
            *errors += 1;
        }
    };

    // Parse packet by packet: each measurement pushes bytes until a packet completes (and
    // decodes it), so a packet's count covers its bytes, the loop over them, and the decode.
    let mut pos = 0usize;
    loop {
        let (got, n) = ic.measure(|| {
            while let Some(&b) = STREAM.get(pos) {
                pos += 1;
                if let Some(p) = parser.push(b) {
                    return Some(decode(p));
                }
            }
            None
        });
        let Some(mut d) = got else { break };
        total_instr += n;
        let mut instr = n;
        loop {
            handle(d, instr, &mut errors, &mut line);
            // More packets among bytes re-scanned after a rejected frame (none in a clean
            // stream).
            let (next, n) = ic.measure(|| parser.poll().map(decode));
            total_instr += n;
            match next {
                Some(x) => (d, instr) = (x, n),
                None => break,
            }
        }
    }
    let s = *parser.stats();
    hprintln!(
        "stats: bytes={} packets={} packet_bytes={} crc_errors={} bad_length={} truncated={} garbage_bytes={} buffered={}",
        s.bytes,
        s.packets,
        s.packet_bytes,
        s.crc_errors,
        s.bad_length,
        s.truncated,
        s.garbage_bytes,
        parser.buffered()
    );
    imu_tally.print("imu");
    marker_tally.print("markers");
    if !STREAM.is_empty() {
        hprintln!(
            "instr per byte: mean={:.2}",
            total_instr as f64 / STREAM.len() as f64
        );
    }

    // The whole stream in one measurement: the parser's cost without per-byte measuring.
    let mut bulk = Parser::<MAX_DATA>::new();
    let mut decoded_ok = 0u32;
    let ((), bulk_instr) = ic.measure(|| {
        bulk.feed(STREAM, |p| {
            if p.sensor().is_ok() {
                decoded_ok += 1;
            }
        })
    });
    hprintln!(
        "instr feed: bytes={} packets={} total={} per_byte={:.2} per_packet={:.2}",
        STREAM.len(),
        decoded_ok,
        bulk_instr,
        bulk_instr as f64 / STREAM.len() as f64,
        bulk_instr as f64 / f64::from(decoded_ok.max(1))
    );
    if decoded_ok as usize != PACKETS {
        hprintln!(
            "error: bulk feed decoded {} of {} packets",
            decoded_ok,
            PACKETS
        );
        errors += 1;
    }

    let clean = s.rejected() == 0 && s.garbage_bytes == 0 && parser.buffered() == 0;
    if !clean {
        hprintln!("error: the parser rejected or skipped bytes of a clean stream");
        errors += 1;
    }
    if sample != SAMPLES || s.packets as usize != PACKETS {
        hprintln!(
            "error: {} of {} samples, {} of {} packets",
            sample,
            SAMPLES,
            s.packets,
            PACKETS
        );
        errors += 1;
    }
    if errors == 0 {
        hprintln!("result: ok");
    } else {
        hprintln!("result: FAIL ({} errors)", errors);
    }
    exit(errors == 0)
}

#[exception]
unsafe fn HardFault(ef: &ExceptionFrame) -> ! {
    hprintln!("error: HardFault at pc={:#010x}", ef.pc());
    exit(false)
}
