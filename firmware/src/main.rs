//! qekf firmware for the Cortex-M3 of QEMU's `mps2-an385`: the whole pose filter in fixed point.
//!
//! It replays `data/stewart/trace.csv` as the RS-485 packet stream the central module would
//! receive (encoded at build time by `build.rs` with the qekf-core protocol encoder), parses it
//! byte by byte with `qekf_core::protocol::Parser`, checks every sample against the values it
//! was encoded from, turns each sample into fixed-point inputs and runs the EKF step on it:
//! `qekf_core::filter` (the host share in `i32` words, the hot spots as the bit-exact datapath
//! in software, as the M3 runs them without a coprocessor) with the scaling plan of
//! `src/plan_generated.rs` (W = 26) and the setup of `data/stewart/setup.toml` (`build.rs`).
//! It prints over semihosting one comparison line per state and the instructions spent per
//! step (see `icount`), then totals. It exits with semihosting code 0 if everything decoded
//! exactly and the filter was built, 1 otherwise (and on panic or fault).
//!
//! Output (`sim/qemu/run-firmware.sh` runs it; `<n>` integers, `<x>` decimals):
//!
//! ```text
//! qekf-firmware: trace.csv through the sensor packet protocol into the fixed-point EKF (mps2-an385, Cortex-M3)
//! icount: shift=7 exact resolution=1 overhead=<n> wrap_handler=<n>
//! metering: <n> instructions per measured part (outside the parts' counts, inside a step's)
//! stream: samples=255 packets=510 bytes=10710
//! plan: W=26 rounding=Nearest whiten=true state_exp=[..] (src/plan_generated.rs)
//! columns: state,k,outcome,rows,imu,camera,x0..x24 (...),P~00..P~24,24 (...)
//! columns: instr,k,imu_packet,marker_packet,host,scaling,hot_spots,step,metering
//! state,0,init,0,-,-,<25 words>,<25 words>
//! state,1,ok,14,f,f,<25 words>,<25 words>
//! instr,1,<n>,<n>,<n>,<n>,<n>,<n>,<n>
//! ... (a state and an instr line per step)
//! stats: bytes=10710 packets=510 packet_bytes=10710 crc_errors=0 bad_length=0 truncated=0 garbage_bytes=0 buffered=0
//! instr imu: packets=255 bytes=19 min=<n> mean=<x> max=<n>
//! instr markers: packets=255 bytes=23 min=<n> mean=<x> max=<n>
//! instr per byte: mean=<x>
//! instr feed: bytes=10710 packets=510 total=<n> per_byte=<x> per_packet=<x>
//! instr step host: steps=254 min=<n> mean=<x> max=<n> total=<n>
//! instr step scaling: ...
//! instr step hot_spots: ...
//! instr step total: ...
//! filter: steps=254 updated=254 cholesky_failures=0 host_failures=0 device_errors=0 gate_gyro=0 gate_acc=0 gate_marker=0 saturations=0 out_of_envelope=0 imu_reused=0 camera_reused=0 camera_absent=0 macs_per_step=14222
//! final: x=<x> mm y=<x> mm z=<x> mm q=[<x>, <x>, <x>, <x>]
//! result: ok
//! ```
//!
//! `state` lines are `qekf_core::filter::StateLine`: the state words (`host::state_format`) and
//! P~'s diagonal (the plan's P format) after each step, all integers; `tests/firmware_filter.rs`
//! computes the same lines on the host with the same `no_std` code, and
//! `sim/qemu/run-firmware.sh` compares them line by line. `instr` lines count one step
//! (`icount::Icount::measure` around each part, `filter::Phase`): `host` is the host share
//! (f, A, normalisations, input policy, h, C, z - h), `scaling` the conversions into and out of
//! the program's scaled buffers (A~, H~, nu~, x + D dx~), `hot_spots` the hot-spot program on
//! the software datapath, `step` their sum (the measurements' own instructions are not
//! counted); `metering` is what the step's measurements add besides (their number times the
//! `metering:` line's cost of one, which `qekf cosim` reports apart from the driver's share: a
//! firmware without the counts would not run it); `imu_packet` / `marker_packet` are the
//! packets' parse counts (pushing their bytes
//! through `Parser::push`, the loop, the typed decode; empty without an IMU packet). The
//! sample's conversion into words is part of `host`. `instr feed` times `Parser::feed` over
//! the whole stream in one measurement. Lines starting with `error:` report a problem; the last
//! line is `result: ok` or `result: FAIL (<n> errors)`.
#![no_std]
#![no_main]

#[cfg(feature = "coproc")]
mod bridge;
mod icount;
/// The scaling plan: `src/plan_generated.rs`, or the file `QEKF_FIRMWARE_PLAN` names
/// (`build.rs` copies it).
mod plan_generated {
    include!(concat!(env!("OUT_DIR"), "/plan.rs"));
}

use core::fmt::Write as _;
use cortex_m_rt::{entry, exception, ExceptionFrame};
use cortex_m_semihosting::{debug, hio, hprintln};
use panic_semihosting as _;
use qekf_core::filter::{self, Filter, FilterConfig, InputScale, LossPolicy, Meter, Outcome, Phase, STATE_LINE_HEADER};
use qekf_core::host::{self, HostConfig, SetupF64};
use qekf_core::program::UpdateForm;
use qekf_core::protocol::{address, command, ImuSample, ImuScale, MarkerSet, Packet, Parser, ProtocolError, SensorPayload};

use icount::Icount;
use plan_generated::PLAN;

/// The embedded packet stream (`build.rs`).
static STREAM: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/trace_packets.bin"));

/// What sample k must decode to (`build.rs`).
struct Expected {
    k: u32,
    imu: Option<ImuSample>,
    markers: MarkerSet,
}

include!(concat!(env!("OUT_DIR"), "/trace_expected.rs"));
include!(concat!(env!("OUT_DIR"), "/setup_generated.rs"));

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
    Decoded { address: p.address, command: p.command, payload: p.sensor() }
}

/// Min / sum / max of instruction counts.
#[derive(Clone, Copy)]
struct Tally {
    n: u32,
    min: u64,
    max: u64,
    sum: u64,
}

impl Tally {
    const fn new() -> Self {
        Self { n: 0, min: u64::MAX, max: 0, sum: 0 }
    }
    fn add(&mut self, x: u64) {
        self.n += 1;
        self.min = self.min.min(x);
        self.max = self.max.max(x);
        self.sum += x;
    }
    fn mean(&self) -> f64 {
        self.sum as f64 / f64::from(self.n.max(1))
    }
    fn print_packets(&self, name: &str, bytes: usize) {
        if self.n == 0 {
            hprintln!("instr {}: packets=0", name);
            return;
        }
        hprintln!("instr {}: packets={} bytes={} min={} mean={:.2} max={}", name, self.n, bytes, self.min, self.mean(), self.max);
    }
    fn print_steps(&self, name: &str) {
        if self.n == 0 {
            hprintln!("instr step {}: steps=0", name);
            return;
        }
        hprintln!("instr step {}: steps={} min={} mean={:.1} max={} total={}", name, self.n, self.min, self.mean(), self.max, self.sum);
    }
}

/// Counts the instructions of each part of a step, and the measurements made.
struct StepMeter<'a> {
    ic: &'a Icount,
    counts: [u64; Phase::COUNT],
    calls: u64,
}

impl<'a> StepMeter<'a> {
    fn new(ic: &'a Icount) -> Self {
        Self { ic, counts: [0; Phase::COUNT], calls: 0 }
    }

    /// The instructions one measured part adds to the M3's timeline, beyond the part itself
    /// (the measurement's `measure` call and its bookkeeping, which the parts' counts leave
    /// out and a firmware without the counts would not run): one `run` of an empty part,
    /// measured from outside (the least of a few, to skip a SysTick wrap).
    fn cost_per_part(ic: &Icount) -> u64 {
        let mut m = StepMeter::new(ic);
        (0..4).map(|_| ic.measure(|| m.run(Phase::Host, || ())).1).min().unwrap_or(0)
    }
}

impl Meter for StepMeter<'_> {
    fn run<R>(&mut self, phase: Phase, f: impl FnOnce() -> R) -> R {
        let (r, n) = self.ic.measure(f);
        self.counts[phase as usize] += n;
        self.calls += 1;
        r
    }
}

/// A line buffer, so each output line is one semihosting write.
struct Line {
    buf: [u8; 1024],
    len: usize,
}

impl Line {
    const fn new() -> Self {
        Self { buf: [0; 1024], len: 0 }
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
    debug::exit(if ok { debug::EXIT_SUCCESS } else { debug::EXIT_FAILURE });
    #[allow(clippy::empty_loop)]
    loop {}
}

/// Where the hot spots run: in software on the M3, or (feature `coproc`) on the coprocessor
/// through `qekf-driver` over the cosimulation bridge.
#[cfg(not(feature = "coproc"))]
type Hot = filter::Software;
#[cfg(feature = "coproc")]
type Hot = qekf_driver::CoprocHotSpots<bridge::BridgeBus>;

/// What the cosimulation host is told around each step (nothing without a coprocessor).
trait StepMarks {
    fn begin(&mut self, k: u32);
    fn end(&mut self, k: u32, rows: u32);
}

impl StepMarks for filter::Software {
    fn begin(&mut self, _k: u32) {}
    fn end(&mut self, _k: u32, _rows: u32) {}
}

#[cfg(feature = "coproc")]
impl StepMarks for qekf_driver::CoprocHotSpots<bridge::BridgeBus> {
    // A failed mark shows as a device error at the next transfer.
    fn begin(&mut self, k: u32) {
        let _ = self.driver.bus_mut().step_begin(k);
    }
    fn end(&mut self, k: u32, rows: u32) {
        let _ = self.driver.bus_mut().step_end(k, rows);
    }
}

#[cfg(not(feature = "coproc"))]
fn hot_spots(_ic: &Icount, _word_bits: u32) -> Result<Hot, &'static str> {
    Ok(filter::Software)
}

#[cfg(feature = "coproc")]
fn hot_spots(ic: &Icount, word_bits: u32) -> Result<Hot, &'static str> {
    let bus = bridge::BridgeBus::open(ic.shift()).map_err(|e| match e {
        bridge::BridgeError::Open => "cannot open the bridge FIFOs (run under `qekf cosim`)",
        bridge::BridgeError::Version { .. } => "the cosimulation host speaks another bridge version",
        _ => "bridge handshake failed",
    })?;
    let d = qekf_driver::Driver::init(bus, word_bits).map_err(|e| match e {
        qekf_driver::Error::NoDevice { .. } => "no coprocessor (ID)",
        qekf_driver::Error::WordBits { .. } => "the coprocessor is built for another word length",
        _ => "coprocessor bring-up failed",
    })?;
    Ok(qekf_driver::CoprocHotSpots::new(d))
}

/// The filter of the firmware: the vendored setup, the generated plan, the published gyro
/// rows, the symmetric update, the paper's loss policy (as `tests/firmware_filter.rs`).
fn build_filter(hot: Hot) -> Result<(Filter<Hot>, InputScale), &'static str> {
    let host = HostConfig::from_f64(&SETUP).map_err(|_| "setup constant outside its format")?;
    let cfg =
        FilterConfig { host, plan: PLAN, variant: host::Variant::Published, form: UpdateForm::Symmetric, policy: LossPolicy::ReuseLast, gate: GATE };
    let x0 = filter::state_from_f64(&X0).map_err(|_| "x0 outside its format")?;
    let f = Filter::with_hot_spots(cfg, x0, hot).map_err(|e| match e {
        filter::ConfigError::Device(_) => "cannot load the coprocessor's constant words",
        _ => "bad scaling plan or measurement variance",
    })?;
    let conv = InputScale::new(&ImuScale::LSM6DS3H).map_err(|_| "IMU scale")?;
    Ok((f, conv))
}

#[entry]
fn main() -> ! {
    let cp = cortex_m::Peripherals::take().unwrap();
    hprintln!("qekf-firmware: trace.csv through the sensor packet protocol into the fixed-point EKF (mps2-an385, Cortex-M3)");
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
    let metering_per_part = StepMeter::cost_per_part(&ic);
    hprintln!("metering: {} instructions per measured part (outside the parts' counts, inside a step's)", metering_per_part);
    hprintln!("stream: samples={} packets={} bytes={}", SAMPLES, PACKETS, STREAM.len());
    let built = hot_spots(&ic, PLAN.word_bits).and_then(build_filter);
    let (mut filt, conv) = match built {
        Ok(f) => f,
        Err(e) => {
            hprintln!("error: filter: {}", e);
            exit(false);
        }
    };
    hprintln!(
        "plan: W={} rounding={:?} whiten={} state_exp={:?} (src/plan_generated.rs)",
        PLAN.word_bits,
        PLAN.rounding,
        PLAN.whiten,
        PLAN.state_exp
    );
    hprintln!(
        "hot_spots: {}",
        if cfg!(feature = "coproc") { "coprocessor (qekf-driver over the cosimulation bridge)" } else { "software (the bit-exact datapath)" }
    );
    hprintln!("columns: {}", STATE_LINE_HEADER);
    hprintln!("columns: instr,k,imu_packet,marker_packet,host,scaling,hot_spots,step,metering");

    let mut parser = Parser::<MAX_DATA>::new();
    let mut line = Line::new();
    let (mut errors, mut sample) = (0u32, 0usize);
    let mut imu: Option<(ImuSample, u64)> = None;
    let mut imu_tally = Tally::new();
    let mut marker_tally = Tally::new();
    let mut phase_tally = [Tally::new(); Phase::COUNT];
    let mut step_tally = Tally::new();
    let mut updated = 0usize;
    let mut total_instr = 0u64;

    let mut handle = |d: Decoded, instr: u64, errors: &mut u32, line: &mut Line| match (d.command, d.address, d.payload) {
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
                hprintln!("error: sample k={} decodes differently from what was encoded", exp.k);
                *errors += 1;
            }
            let k = i64::from(exp.k);
            let mut meter = StepMeter::new(&ic);
            let input = meter.run(Phase::Host, || conv.sample(this_imu.as_ref().map(|(s, _)| s), &m));
            // The sample's conversion is measured before the step begins on the bridge.
            let calls_before_step = meter.calls;
            if sample == 0 {
                // Sample 0 only initialises (the inputs later lost samples reuse).
                filt.initialise(&input);
                let _ = write!(line, "{}", filt.line(k, None));
                line.flush();
            } else {
                filt.hot.begin(exp.k);
                let report = filt.step_metered(&input, &mut meter);
                filt.hot.end(exp.k, report.rows as u32);
                if report.outcome == Outcome::Updated {
                    updated += 1;
                }
                if let Outcome::Device(e) = report.outcome {
                    hprintln!("error: k={}: the coprocessor failed: {}", exp.k, e);
                    *errors += 1;
                }
                let _ = write!(line, "{}", filt.line(k, Some(&report)));
                line.flush();
                let c = meter.counts;
                let step: u64 = c.iter().sum();
                for (t, n) in phase_tally.iter_mut().zip(c) {
                    t.add(n);
                }
                step_tally.add(step);
                let _ = write!(line, "instr,{}", k);
                match this_imu {
                    Some((_, n)) => {
                        let _ = write!(line, ",{}", n);
                    }
                    None => {
                        let _ = write!(line, ",");
                    }
                }
                let _ = write!(
                    line,
                    ",{},{},{},{},{},{}",
                    instr,
                    c[Phase::Host as usize],
                    c[Phase::Scaling as usize],
                    c[Phase::HotSpots as usize],
                    step,
                    (meter.calls - calls_before_step) * metering_per_part
                );
                line.flush();
            }
            sample += 1;
        }
        (c, a, p) => {
            hprintln!("error: unexpected packet: address {:#04x} command {:#04x} payload {:?}", a, c, p);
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
    imu_tally.print_packets("imu", qekf_core::protocol::frame_len(ImuSample::LEN));
    marker_tally.print_packets("markers", qekf_core::protocol::frame_len(MarkerSet::LEN));
    if !STREAM.is_empty() {
        hprintln!("instr per byte: mean={:.2}", total_instr as f64 / STREAM.len() as f64);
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
        hprintln!("error: bulk feed decoded {} of {} packets", decoded_ok, PACKETS);
        errors += 1;
    }

    phase_tally[Phase::Host as usize].print_steps("host");
    phase_tally[Phase::Scaling as usize].print_steps("scaling");
    phase_tally[Phase::HotSpots as usize].print_steps("hot_spots");
    step_tally.print_steps("total");
    let st = filt.stats;
    if st.device_errors > 0 {
        hprintln!("error: {} steps failed on the coprocessor", st.device_errors);
        errors += 1;
    }
    hprintln!(
        "filter: steps={} updated={} cholesky_failures={} host_failures={} device_errors={} gate_gyro={} gate_acc={} gate_marker={} saturations={} out_of_envelope={} imu_reused={} camera_reused={} camera_absent={} macs_per_step={}",
        st.steps,
        updated,
        st.cholesky_failures,
        st.host_failures,
        st.device_errors,
        st.gate.gyro,
        st.gate.acc,
        st.gate.marker,
        filt.saturations(),
        st.out_of_envelope,
        st.imu_reused,
        st.camera_reused,
        st.camera_absent,
        filt.macs.total()
    );
    let x = &filt.x;
    hprintln!(
        "final: x={:.4} mm y={:.4} mm z={:.4} mm q=[{:.7}, {:.7}, {:.7}, {:.7}]",
        1e3 * filter::state_value(x, host::idx::P),
        1e3 * filter::state_value(x, host::idx::P + 1),
        1e3 * filter::state_value(x, host::idx::P + 2),
        filter::state_value(x, 0),
        filter::state_value(x, 1),
        filter::state_value(x, 2),
        filter::state_value(x, 3)
    );

    let clean = s.rejected() == 0 && s.garbage_bytes == 0 && parser.buffered() == 0;
    if !clean {
        hprintln!("error: the parser rejected or skipped bytes of a clean stream");
        errors += 1;
    }
    if sample != SAMPLES || s.packets as usize != PACKETS {
        hprintln!("error: {} of {} samples, {} of {} packets", sample, SAMPLES, s.packets, PACKETS);
        errors += 1;
    }
    if errors == 0 {
        hprintln!("result: ok");
    } else {
        hprintln!("result: FAIL ({} errors)", errors);
    }
    #[cfg(feature = "coproc")]
    let _ = filt.hot.driver.bus_mut().bye(errors == 0);
    exit(errors == 0)
}

#[exception]
unsafe fn HardFault(ef: &ExceptionFrame) -> ! {
    hprintln!("error: HardFault at pc={:#010x}", ef.pc());
    exit(false)
}
