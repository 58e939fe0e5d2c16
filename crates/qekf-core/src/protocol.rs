//! The RS-485 sensor packet protocol of the paper's Table 4 (`no_std`, no allocation).
//!
//! # Frame
//!
//! ```text
//! START  ADDRESS  COMMAND  N_DATA  DATA[N]  CRC16(lo, hi)  STOP
//!  0x7E    1 B      1 B     1 B     N B        2 B         0x7F
//! ```
//!
//! The paper fixes the field order and sizes but gives no byte values; qekf chooses:
//!
//! * [`START`] = `0x7E`, [`STOP`] = `0x7F`.
//! * `N_DATA` is the number of DATA bytes, `0..=255` ([`MAX_DATA`]); a frame is `N + 7` bytes
//!   ([`OVERHEAD`], [`frame_len`]).
//! * CRC16 is CRC-16/MODBUS, the RS-485 (Modbus RTU) convention: polynomial `0x8005` reflected
//!   (`0xA001`), init `0xFFFF`, reflected in and out, no final XOR; check value `0x4B37` for
//!   `"123456789"`. It covers ADDRESS, COMMAND, N_DATA and DATA (not START, not STOP) and goes
//!   on the wire **low byte first**, as in Modbus RTU.
//! * Multi-byte payload fields are little-endian.
//! * Module addresses are in [`address`], command codes in [`command`].
//!
//! # Framing and resynchronisation
//!
//! Framing is **length-delimited, without byte stuffing**: START and STOP values may appear
//! anywhere inside ADDRESS..CRC16 and mean nothing there. So a START byte seen inside a frame
//! cannot, by itself, be told from data. The [`Parser`] therefore:
//!
//! 1. hunts for START, counting every other byte as garbage;
//! 2. takes ADDRESS, COMMAND and N_DATA, and rejects the frame at once if N_DATA exceeds the
//!    parser's capacity `MAX` (bad length);
//! 3. takes N data bytes and the two CRC bytes, then checks the STOP byte (a wrong one is a
//!    bad length: the length field lied or bytes were lost or inserted) and then the CRC.
//! 4. On any rejection it discards only the frame's START byte and **re-scans every byte
//!    after it** (they are still in its buffer) for the next START. A false START (garbage, or
//!    a corrupted or truncated frame) thus costs at most `MAX + 6` bytes of delay and never
//!    swallows a real packet that began inside it. The replayed bytes may hold several
//!    packets: [`Parser::push`] returns the first, [`Parser::poll`] the next ones (or use
//!    [`Parser::feed`]).
//!
//! A corrupted frame passes only if both its STOP byte and its CRC happen to match (about
//! 2^-24 for random corruption); CRC-16 detects every error burst of 16 bits or less.
//!
//! # Statistics
//!
//! [`ParserStats`] counts bytes and frames. Every byte pushed ends up in exactly one place:
//! `bytes == packet_bytes + garbage_bytes + parser.buffered()`. Every rejected frame is
//! counted once in `crc_errors`, `bad_length` or `truncated`: a rejection first counts as a
//! CRC error or a bad length; if a good packet is later found whose START lay inside the
//! rejected frame, that frame was cut short by the packet, and its count moves to
//! `truncated` (for nested rejections, only the outermost one is reclassified).
//!
//! # Payloads
//!
//! [`ImuSample`] (command [`command::IMU_SAMPLE`]) carries raw LSM6DS3H gyro and accelerometer
//! counts; [`MarkerSet`] (command [`command::MARKER_SET`]) carries the pixel centroids of the
//! four markers. Both validate their length and convert to physical units.

use core::fmt;

/// First byte of every frame.
pub const START: u8 = 0x7E;
/// Last byte of every frame.
pub const STOP: u8 = 0x7F;
/// Largest DATA length `N_DATA` can express.
pub const MAX_DATA: usize = 255;
/// Bytes of a frame besides DATA: START, ADDRESS, COMMAND, N_DATA, CRC16 (2), STOP.
pub const OVERHEAD: usize = 7;
/// Bytes before DATA: START, ADDRESS, COMMAND, N_DATA.
pub const HEADER_LEN: usize = 4;
/// Bytes after DATA: CRC16 (2), STOP.
pub const TRAILER_LEN: usize = 3;

/// Total length on the wire of a frame with `n` data bytes.
pub const fn frame_len(n: usize) -> usize {
    n + OVERHEAD
}

/// Module addresses on the RS-485 bus (the paper gives every module a unique address).
/// Sensor reports carry the address of the module that produced them.
pub mod address {
    /// The central module (the Cortex-M3 that runs the filter driver).
    pub const CENTRAL: u8 = 0x01;
    /// The FPGA coprocessor.
    pub const FPGA: u8 = 0x02;
    /// The IMU on the top plate of the platform.
    pub const IMU: u8 = 0x10;
    /// The camera / image-processing module (the Raspberry Pi).
    pub const CAMERA: u8 = 0x20;
    /// First of the six actuators: actuator `i` (0..6) is `ACTUATOR_0 + i`.
    pub const ACTUATOR_0: u8 = 0x30;
}

/// Command codes (the COMMAND byte).
pub mod command {
    /// DATA is an [`ImuSample`](super::ImuSample) (12 bytes).
    pub const IMU_SAMPLE: u8 = 0x01;
    /// DATA is a [`MarkerSet`](super::MarkerSet) (16 bytes).
    pub const MARKER_SET: u8 = 0x02;
}

/// Errors of encoding and payload decoding. (The [`Parser`] never fails: it counts.)
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ProtocolError {
    /// DATA longer than [`MAX_DATA`].
    DataTooLong { len: usize },
    /// The output buffer cannot hold the frame.
    BufferTooSmall { needed: usize, available: usize },
    /// A payload of the wrong length.
    WrongLength { expected: usize, found: usize },
    /// A packet whose command is not the payload's.
    WrongCommand { expected: u8, found: u8 },
    /// A command code with no payload type.
    UnknownCommand { command: u8 },
    /// A physical value that does not fit the raw field (or is NaN).
    OutOfRange,
}

impl fmt::Display for ProtocolError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::DataTooLong { len } => write!(f, "data of {len} bytes exceeds {MAX_DATA}"),
            Self::BufferTooSmall { needed, available } => {
                write!(f, "frame needs {needed} bytes, buffer has {available}")
            }
            Self::WrongLength { expected, found } => {
                write!(f, "payload of {found} bytes, expected {expected}")
            }
            Self::WrongCommand { expected, found } => {
                write!(f, "command {found:#04x}, expected {expected:#04x}")
            }
            Self::UnknownCommand { command } => write!(f, "unknown command {command:#04x}"),
            Self::OutOfRange => write!(f, "value out of range of the raw field"),
        }
    }
}

impl core::error::Error for ProtocolError {}

// ---------------------------------------------------------------------------------------------
// CRC-16/MODBUS
// ---------------------------------------------------------------------------------------------

/// CRC-16/MODBUS initial value.
pub const CRC_INIT: u16 = 0xFFFF;
/// CRC-16/MODBUS reflected polynomial (0x8005 reflected).
pub const CRC_POLY_REFLECTED: u16 = 0xA001;

const fn crc_table() -> [u16; 256] {
    let mut table = [0u16; 256];
    let mut i = 0;
    while i < 256 {
        let mut crc = i as u16;
        let mut bit = 0;
        while bit < 8 {
            crc = if crc & 1 != 0 { (crc >> 1) ^ CRC_POLY_REFLECTED } else { crc >> 1 };
            bit += 1;
        }
        table[i] = crc;
        i += 1;
    }
    table
}

/// Byte-wise lookup table (512 bytes of flash), built at compile time.
static CRC_TABLE: [u16; 256] = crc_table();

/// Continues a CRC-16/MODBUS over `bytes` (start from [`CRC_INIT`]).
pub fn crc16_update(mut crc: u16, bytes: &[u8]) -> u16 {
    for &b in bytes {
        crc = (crc >> 8) ^ CRC_TABLE[usize::from((crc as u8) ^ b)];
    }
    crc
}

/// CRC-16/MODBUS of `bytes`.
pub fn crc16(bytes: &[u8]) -> u16 {
    crc16_update(CRC_INIT, bytes)
}

/// Bit-by-bit CRC-16/MODBUS (no table), the definition the table is checked against.
pub fn crc16_bitwise(bytes: &[u8]) -> u16 {
    let mut crc = CRC_INIT;
    for &b in bytes {
        crc ^= u16::from(b);
        for _ in 0..8 {
            crc = if crc & 1 != 0 { (crc >> 1) ^ CRC_POLY_REFLECTED } else { crc >> 1 };
        }
    }
    crc
}

// ---------------------------------------------------------------------------------------------
// Encoder
// ---------------------------------------------------------------------------------------------

/// Writes one frame into `out` and returns its length, `data.len() + 7`.
pub fn encode(address: u8, command: u8, data: &[u8], out: &mut [u8]) -> Result<usize, ProtocolError> {
    let n = data.len();
    if n > MAX_DATA {
        return Err(ProtocolError::DataTooLong { len: n });
    }
    let len = frame_len(n);
    let available = out.len();
    let frame = out.get_mut(..len).ok_or(ProtocolError::BufferTooSmall { needed: len, available })?;
    let header = [START, address, command, n as u8];
    frame[..HEADER_LEN].copy_from_slice(&header);
    frame[HEADER_LEN..HEADER_LEN + n].copy_from_slice(data);
    let crc = crc16(&frame[1..HEADER_LEN + n]);
    let [lo, hi] = crc.to_le_bytes();
    frame[HEADER_LEN + n] = lo;
    frame[HEADER_LEN + n + 1] = hi;
    frame[HEADER_LEN + n + 2] = STOP;
    Ok(len)
}

// ---------------------------------------------------------------------------------------------
// Parser
// ---------------------------------------------------------------------------------------------

/// A good packet, borrowing the parser's buffer until the next `push`/`poll`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Packet<'a> {
    pub address: u8,
    pub command: u8,
    pub data: &'a [u8],
}

impl Packet<'_> {
    /// Decodes the payload by command code.
    pub fn sensor(&self) -> Result<SensorPayload, ProtocolError> {
        match self.command {
            command::IMU_SAMPLE => ImuSample::from_bytes(self.data).map(SensorPayload::Imu),
            command::MARKER_SET => MarkerSet::from_bytes(self.data).map(SensorPayload::Markers),
            c => Err(ProtocolError::UnknownCommand { command: c }),
        }
    }
}

/// Counters of a [`Parser`]. All wrap at 2^32.
///
/// Invariant: `bytes == packet_bytes + garbage_bytes + parser.buffered()` (mod 2^32).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ParserStats {
    /// Bytes pushed.
    pub bytes: u32,
    /// Good packets delivered.
    pub packets: u32,
    /// Bytes of the good packets (frame lengths, START to STOP).
    pub packet_bytes: u32,
    /// Frames whose STOP byte was right but whose CRC was wrong.
    pub crc_errors: u32,
    /// Frames with N_DATA over the parser's `MAX`, or without the STOP byte where N_DATA put it.
    pub bad_length: u32,
    /// Rejected frames inside which a good packet began (a START seen mid-packet).
    pub truncated: u32,
    /// Bytes discarded: bytes outside any frame, and the START byte of each rejected frame
    /// (its other bytes are re-scanned, and counted where they end up).
    pub garbage_bytes: u32,
}

impl ParserStats {
    /// Rejected frames of any kind.
    pub fn rejected(&self) -> u32 {
        self.crc_errors.wrapping_add(self.bad_length).wrapping_add(self.truncated)
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Reject {
    Crc,
    BadLength,
}

/// Streaming, byte-at-a-time parser for frames of at most `MAX` data bytes (`MAX <= 255`).
///
/// It holds one candidate frame (at most `MAX + 7` bytes) and the bytes after it that are
/// waiting to be re-scanned; it never panics and never allocates. See the module docs for
/// the resynchronisation rule.
///
/// ```
/// use qekf_core::protocol::{encode, Parser};
/// let mut wire = [0u8; 16];
/// let n = encode(0x10, 0x01, &[1, 2, 3], &mut wire).unwrap();
/// let mut parser = Parser::<32>::new();
/// let mut got = 0;
/// parser.feed(&wire[..n], |p| {
///     assert_eq!((p.address, p.command, p.data), (0x10, 0x01, &[1u8, 2, 3][..]));
///     got += 1;
/// });
/// assert_eq!(got, 1);
/// ```
#[derive(Clone, Debug)]
pub struct Parser<const MAX: usize> {
    // The frame buffer: logical index i < 4 in `head`, 4 <= i < 4 + MAX in `data`, the rest in
    // `tail`. The mapping is fixed, so DATA of any frame is `data[..n]`, contiguous.
    head: [u8; HEADER_LEN],
    data: [u8; MAX],
    tail: [u8; TRAILER_LEN],
    /// Bytes of the candidate frame at 0..len (buf[0] == START when len > 0).
    len: usize,
    /// Bytes held: len..end are received but not yet examined (re-scan queue).
    end: usize,
    /// Length of the packet returned last, still at 0..deliver; dropped on the next call.
    deliver: usize,
    /// The outermost rejected frame whose bytes are still held: 0..prov_end.
    prov: Option<(Reject, usize)>,
    stats: ParserStats,
}

impl<const MAX: usize> Default for Parser<MAX> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const MAX: usize> Parser<MAX> {
    const CAPACITY_OK: () = assert!(MAX <= MAX_DATA, "Parser MAX must be at most 255");
    /// Bytes the buffer holds: the largest frame.
    pub const CAPACITY: usize = MAX + OVERHEAD;

    pub const fn new() -> Self {
        #[allow(clippy::let_unit_value)]
        let () = Self::CAPACITY_OK;
        Self {
            head: [0; HEADER_LEN],
            data: [0; MAX],
            tail: [0; TRAILER_LEN],
            len: 0,
            end: 0,
            deliver: 0,
            prov: None,
            stats: ParserStats { bytes: 0, packets: 0, packet_bytes: 0, crc_errors: 0, bad_length: 0, truncated: 0, garbage_bytes: 0 },
        }
    }

    pub fn stats(&self) -> &ParserStats {
        &self.stats
    }

    /// Bytes received but not yet delivered or discarded (a partial frame, and bytes
    /// waiting to be re-scanned).
    pub fn buffered(&self) -> usize {
        self.end - self.deliver
    }

    /// Drops any partial frame (its bytes count as garbage); keeps the stats.
    pub fn reset(&mut self) {
        let held = self.buffered();
        self.stats.garbage_bytes = self.stats.garbage_bytes.wrapping_add(held as u32);
        self.len = 0;
        self.end = 0;
        self.deliver = 0;
        self.prov = None;
    }

    /// Pushes one byte; returns the next good packet, if one is complete. After `Some`, call
    /// [`poll`](Self::poll) until `None`: bytes re-scanned after a rejected frame may hold
    /// more packets.
    #[inline]
    pub fn push(&mut self, byte: u8) -> Option<Packet<'_>> {
        self.stats.bytes = self.stats.bytes.wrapping_add(1);
        if self.deliver != 0 && self.deliver == self.end {
            // The packet returned last, with nothing after it: drop it without shifting.
            // (Its delivery cleared `prov`.)
            self.deliver = 0;
            self.len = 0;
            self.end = 0;
        }
        if self.deliver == 0 && self.len == self.end && self.push_fast(byte) {
            return None;
        }
        self.push_slow(byte)
    }

    /// Every byte but STOP (and an N_DATA over MAX) when nothing waits to be re-scanned;
    /// `false` if the byte needs the general path.
    #[inline(always)]
    fn push_fast(&mut self, byte: u8) -> bool {
        let len = self.len;
        if len == 0 {
            if byte == START {
                self.head[0] = START;
                self.len = 1;
                self.end = 1;
            } else {
                self.stats.garbage_bytes = self.stats.garbage_bytes.wrapping_add(1);
            }
            return true;
        }
        if len < HEADER_LEN - 1 {
            self.head[len] = byte;
        } else if len == HEADER_LEN - 1 {
            if usize::from(byte) > MAX {
                return false;
            }
            self.head[len] = byte;
        } else {
            let i = len - HEADER_LEN;
            let n = usize::from(self.head[3]);
            if i < n {
                match self.data.get_mut(i) {
                    Some(slot) => *slot = byte,
                    None => return false,
                }
            } else if i < n + 2 {
                self.set(len, byte); // CRC, checked with STOP
            } else {
                return false;
            }
        }
        self.len = len + 1;
        self.end = len + 1;
        true
    }

    #[inline(never)]
    fn push_slow(&mut self, byte: u8) -> Option<Packet<'_>> {
        self.drop_delivered();
        if self.end < Self::CAPACITY {
            self.set(self.end, byte);
            self.end += 1;
        } else {
            // Unreachable (a call never leaves more than CAPACITY - 1 bytes held unless a
            // packet was delivered, which frees at least 7); kept so no input can panic.
            self.stats.garbage_bytes = self.stats.garbage_bytes.wrapping_add(1);
        }
        self.run()
    }

    /// Returns the next good packet among the bytes already received, without new input.
    pub fn poll(&mut self) -> Option<Packet<'_>> {
        self.drop_delivered();
        self.run()
    }

    /// Pushes every byte of `bytes`, calling `on_packet` for each good packet, in order.
    pub fn feed(&mut self, bytes: &[u8], mut on_packet: impl FnMut(Packet<'_>)) {
        for &b in bytes {
            if let Some(p) = self.push(b) {
                on_packet(p);
                while let Some(p) = self.poll() {
                    on_packet(p);
                }
            }
        }
    }

    fn get(&self, i: usize) -> u8 {
        if i < HEADER_LEN {
            self.head[i]
        } else if i < HEADER_LEN + MAX {
            self.data[i - HEADER_LEN]
        } else {
            self.tail.get(i - HEADER_LEN - MAX).copied().unwrap_or(0)
        }
    }

    fn set(&mut self, i: usize, b: u8) {
        if i < HEADER_LEN {
            self.head[i] = b;
        } else if i < HEADER_LEN + MAX {
            self.data[i - HEADER_LEN] = b;
        } else if let Some(slot) = self.tail.get_mut(i - HEADER_LEN - MAX) {
            *slot = b;
        }
    }

    /// Drops the first `k` held bytes (the caller has accounted for them).
    fn shift(&mut self, k: usize) {
        let k = k.min(self.end);
        if k == 0 {
            return;
        }
        for i in 0..self.end - k {
            let b = self.get(i + k);
            self.set(i, b);
        }
        self.end -= k;
        self.len = self.len.saturating_sub(k);
        self.deliver = self.deliver.saturating_sub(k);
        if let Some((kind, prov_end)) = self.prov {
            self.prov = if prov_end > k { Some((kind, prov_end - k)) } else { None };
        }
    }

    fn drop_delivered(&mut self) {
        if self.deliver > 0 {
            let d = self.deliver;
            self.deliver = 0;
            self.shift(d);
        }
    }

    fn garbage(&mut self, k: usize) {
        self.stats.garbage_bytes = self.stats.garbage_bytes.wrapping_add(k as u32);
        self.shift(k);
    }

    /// Rejects the candidate frame 0..len: counts it, discards its START, re-scans the rest.
    fn reject(&mut self, kind: Reject) {
        match kind {
            Reject::Crc => self.stats.crc_errors = self.stats.crc_errors.wrapping_add(1),
            Reject::BadLength => self.stats.bad_length = self.stats.bad_length.wrapping_add(1),
        }
        if self.prov.is_none() {
            self.prov = Some((kind, self.len));
        }
        self.len = 0;
        self.garbage(1);
    }

    /// Examines held bytes until a packet completes (returns it) or none is left.
    fn run(&mut self) -> Option<Packet<'_>> {
        let mut done = false;
        while self.len < self.end {
            if self.len == 0 {
                // Hunt: skip to the first START.
                let mut i = 0;
                while i < self.end && self.get(i) != START {
                    i += 1;
                }
                self.garbage(i);
                if self.end > 0 {
                    self.len = 1;
                }
                continue;
            }
            let b = self.get(self.len);
            self.len += 1;
            if self.len == HEADER_LEN {
                if usize::from(b) > MAX {
                    self.reject(Reject::BadLength);
                }
                continue;
            }
            if self.len < HEADER_LEN {
                continue;
            }
            let n = usize::from(self.head[3]);
            if self.len < frame_len(n) {
                continue;
            }
            // STOP position: the frame is complete.
            if b != STOP {
                self.reject(Reject::BadLength);
                continue;
            }
            let data = self.data.get(..n).unwrap_or(&[]);
            let crc = crc16_update(crc16_update(CRC_INIT, &self.head[1..HEADER_LEN]), data);
            let got = u16::from_le_bytes([self.get(HEADER_LEN + n), self.get(HEADER_LEN + n + 1)]);
            if crc != got {
                self.reject(Reject::Crc);
                continue;
            }
            done = true;
            break;
        }
        if !done {
            return None;
        }
        // A good packet at 0..len.
        if let Some((kind, _)) = self.prov.take() {
            // It began inside a rejected frame: that frame was truncated, not corrupted.
            match kind {
                Reject::Crc => self.stats.crc_errors = self.stats.crc_errors.wrapping_sub(1),
                Reject::BadLength => self.stats.bad_length = self.stats.bad_length.wrapping_sub(1),
            }
            self.stats.truncated = self.stats.truncated.wrapping_add(1);
        }
        self.stats.packets = self.stats.packets.wrapping_add(1);
        self.stats.packet_bytes = self.stats.packet_bytes.wrapping_add(self.len as u32);
        self.deliver = self.len;
        self.len = 0;
        let n = usize::from(self.head[3]);
        Some(Packet { address: self.head[1], command: self.head[2], data: self.data.get(..n).unwrap_or(&[]) })
    }
}

// ---------------------------------------------------------------------------------------------
// Payloads
// ---------------------------------------------------------------------------------------------

/// Standard gravity (m/s^2), for mg -> m/s^2. (`trace.csv` was decoded with it: its
/// accelerations are integer multiples of `0.061e-3 * 9.80665` to 4e-12 LSB.)
pub const STANDARD_GRAVITY: f64 = 9.80665;

/// Scale factors of the IMU (`setup.toml` `[imu]`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImuScale {
    /// Gyro sensitivity, degrees per second per LSB.
    pub gyro_lsb_dps: f64,
    /// Accelerometer sensitivity, milli-g per LSB.
    pub acc_lsb_mg: f64,
}

impl ImuScale {
    /// LSM6DS3H at +-245 dps and +-2 g: 8.75 mdps/LSB, 0.061 mg/LSB.
    pub const LSM6DS3H: Self = Self { gyro_lsb_dps: 0.00875, acc_lsb_mg: 0.061 };

    /// rad/s per LSB.
    pub fn gyro_rad_s_per_lsb(&self) -> f64 {
        self.gyro_lsb_dps * (core::f64::consts::PI / 180.0)
    }

    /// m/s^2 per LSB.
    pub fn acc_m_s2_per_lsb(&self) -> f64 {
        self.acc_lsb_mg * 1e-3 * STANDARD_GRAVITY
    }
}

/// Rounds to the nearest integer (half away from zero) if it lies in `lo..=hi`; no libm.
fn round_in(x: f64, lo: i32, hi: i32) -> Result<i32, ProtocolError> {
    let r = if x >= 0.0 { x + 0.5 } else { x - 0.5 };
    // NaN fails both comparisons.
    if r > f64::from(lo) - 1.0 && r < f64::from(hi) + 1.0 {
        Ok(r as i32) // truncation toward zero completes the rounding
    } else {
        Err(ProtocolError::OutOfRange)
    }
}

fn check_len(bytes: &[u8], expected: usize) -> Result<(), ProtocolError> {
    if bytes.len() == expected {
        Ok(())
    } else {
        Err(ProtocolError::WrongLength { expected, found: bytes.len() })
    }
}

fn check_command(packet: &Packet<'_>, expected: u8) -> Result<(), ProtocolError> {
    if packet.command == expected {
        Ok(())
    } else {
        Err(ProtocolError::WrongCommand { expected, found: packet.command })
    }
}

/// One raw IMU sample: gyro x, y, z then accelerometer x, y, z, each an `i16` count.
/// Wire layout (12 bytes): `gx gy gz ax ay az`, each little-endian.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ImuSample {
    pub gyro: [i16; 3],
    pub acc: [i16; 3],
}

impl ImuSample {
    pub const LEN: usize = 12;
    pub const COMMAND: u8 = command::IMU_SAMPLE;

    pub fn to_bytes(&self) -> [u8; Self::LEN] {
        let mut out = [0u8; Self::LEN];
        for (i, v) in self.gyro.iter().chain(self.acc.iter()).enumerate() {
            out[2 * i..2 * i + 2].copy_from_slice(&v.to_le_bytes());
        }
        out
    }

    pub fn from_bytes(bytes: &[u8]) -> Result<Self, ProtocolError> {
        check_len(bytes, Self::LEN)?;
        let w = |i: usize| i16::from_le_bytes([bytes[2 * i], bytes[2 * i + 1]]);
        Ok(Self { gyro: [w(0), w(1), w(2)], acc: [w(3), w(4), w(5)] })
    }

    /// Checks the command code, then decodes.
    pub fn from_packet(packet: &Packet<'_>) -> Result<Self, ProtocolError> {
        check_command(packet, Self::COMMAND)?;
        Self::from_bytes(packet.data)
    }

    /// Encodes as a frame from `address`.
    pub fn encode(&self, address: u8, out: &mut [u8]) -> Result<usize, ProtocolError> {
        encode(address, Self::COMMAND, &self.to_bytes(), out)
    }

    /// Angular rate in rad/s.
    pub fn gyro_rad_s(&self, scale: &ImuScale) -> [f64; 3] {
        let k = scale.gyro_rad_s_per_lsb();
        self.gyro.map(|v| f64::from(v) * k)
    }

    /// Specific force in m/s^2.
    pub fn acc_m_s2(&self, scale: &ImuScale) -> [f64; 3] {
        let k = scale.acc_m_s2_per_lsb();
        self.acc.map(|v| f64::from(v) * k)
    }

    /// Quantises physical values (rad/s, m/s^2) to the nearest count.
    pub fn from_physical(gyro_rad_s: [f64; 3], acc_m_s2: [f64; 3], scale: &ImuScale) -> Result<Self, ProtocolError> {
        let (kg, ka) = (scale.gyro_rad_s_per_lsb(), scale.acc_m_s2_per_lsb());
        let q = |x: f64, k: f64| round_in(x / k, i16::MIN.into(), i16::MAX.into()).map(|v| v as i16);
        Ok(Self {
            gyro: [q(gyro_rad_s[0], kg)?, q(gyro_rad_s[1], kg)?, q(gyro_rad_s[2], kg)?],
            acc: [q(acc_m_s2[0], ka)?, q(acc_m_s2[1], ka)?, q(acc_m_s2[2], ka)?],
        })
    }
}

/// Pixel centroids `(u, v)` of the four markers; a coordinate of [`MarkerSet::NOT_SEEN`]
/// means the marker was not seen. Wire layout (16 bytes): `u1 v1 u2 v2 u3 v3 u4 v4`, each
/// a little-endian `u16`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MarkerSet {
    pub uv: [[u16; 2]; 4],
}

impl Default for MarkerSet {
    fn default() -> Self {
        Self { uv: [[Self::NOT_SEEN; 2]; 4] }
    }
}

impl MarkerSet {
    pub const LEN: usize = 16;
    pub const COMMAND: u8 = command::MARKER_SET;
    /// Coordinate value of a marker that was not seen.
    pub const NOT_SEEN: u16 = 0xFFFF;

    pub fn to_bytes(&self) -> [u8; Self::LEN] {
        let mut out = [0u8; Self::LEN];
        for (i, v) in self.uv.iter().flatten().enumerate() {
            out[2 * i..2 * i + 2].copy_from_slice(&v.to_le_bytes());
        }
        out
    }

    pub fn from_bytes(bytes: &[u8]) -> Result<Self, ProtocolError> {
        check_len(bytes, Self::LEN)?;
        let w = |i: usize| u16::from_le_bytes([bytes[2 * i], bytes[2 * i + 1]]);
        Ok(Self { uv: [[w(0), w(1)], [w(2), w(3)], [w(4), w(5)], [w(6), w(7)]] })
    }

    /// Checks the command code, then decodes.
    pub fn from_packet(packet: &Packet<'_>) -> Result<Self, ProtocolError> {
        check_command(packet, Self::COMMAND)?;
        Self::from_bytes(packet.data)
    }

    /// Encodes as a frame from `address`.
    pub fn encode(&self, address: u8, out: &mut [u8]) -> Result<usize, ProtocolError> {
        encode(address, Self::COMMAND, &self.to_bytes(), out)
    }

    /// Marker `i` (0..4) was seen: both coordinates are valid.
    pub fn seen(&self, i: usize) -> bool {
        self.uv.get(i).is_some_and(|m| m[0] != Self::NOT_SEEN && m[1] != Self::NOT_SEEN)
    }

    /// Pixels as `f64`, with `-1.0` for a coordinate not seen (the `trace.csv` convention).
    pub fn to_pixels(&self) -> [[f64; 2]; 4] {
        self.uv.map(|m| m.map(|c| if c == Self::NOT_SEEN { -1.0 } else { f64::from(c) }))
    }

    /// From pixels: a negative coordinate (such as `-1`) is not seen; others round to the
    /// nearest pixel, which must be below 65535.
    pub fn from_pixels(px: [[f64; 2]; 4]) -> Result<Self, ProtocolError> {
        let mut uv = [[Self::NOT_SEEN; 2]; 4];
        for (m, p) in uv.iter_mut().zip(px.iter()) {
            for (c, &x) in m.iter_mut().zip(p.iter()) {
                *c = if x < 0.0 { Self::NOT_SEEN } else { round_in(x, 0, 0xFFFE)? as u16 };
            }
        }
        Ok(Self { uv })
    }
}

/// A decoded sensor payload.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SensorPayload {
    Imu(ImuSample),
    Markers(MarkerSet),
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn check_value() {
        assert_eq!(crc16(b"123456789"), 0x4B37);
        assert_eq!(crc16_bitwise(b"123456789"), 0x4B37);
    }

    #[test]
    fn rounding() {
        assert_eq!(round_in(2.5, -10, 10), Ok(3));
        assert_eq!(round_in(-2.5, -10, 10), Ok(-3));
        assert_eq!(round_in(-0.4, -10, 10), Ok(0));
        assert_eq!(round_in(10.4, -10, 10), Ok(10));
        assert_eq!(round_in(10.5, -10, 10), Err(ProtocolError::OutOfRange));
        assert_eq!(round_in(-10.5, -10, 10), Err(ProtocolError::OutOfRange));
        assert_eq!(round_in(f64::NAN, -10, 10), Err(ProtocolError::OutOfRange));
    }
}
