//! The coprocessor's register map, described once as `const` data (`no_std`, no allocation).
//!
//! Everything that knows an address or a bit position takes it from here: the AHB-Lite slave
//! generator (`qekf::hw::ahb` builds its decoder constants from [`REGISTERS`], [`MEM`] and the
//! fields below), the M3 driver and firmware (they use the typed constants, e.g.
//! `CTRL_ROWS.set(w, 14)`, directly: no Rust source is generated), the C header
//! ([`write_c_header`]) and the Markdown table ([`write_markdown`]). Compile-time checks
//! ([`check`], evaluated in a `const` item) reject a map with misaligned, overlapping or unordered
//! registers, fields outside 32 bits or overlapping, reset values outside the fields, or field
//! access types that do not fit their register (in the spirit of tock-registers'
//! `register_structs!` and SpinalHDL's `AhbLite3SlaveFactory`).
//!
//! # Map (32-bit registers, byte offsets from the slave's base)
//!
//! | offset | register | access | reset | what |
//! | --- | --- | --- | --- | --- |
//! | `0x000` | [`ID`] | RO | `0x5145_4B46` | "QEKF" |
//! | `0x004` | [`CONFIG`] | RO | per build | word_bits `[7:0]`, lanes `[15:8]`, n_state `[23:16]`, n_meas `[31:24]` ([`Build::config_word`]) |
//! | `0x008` | [`CTRL`] | RW | `0x0000_0E00` | START_PREDICT 0, START_UPDATE 1, START_STEP 2, RESUME 3 (WO strobes), ROWS `[11:8]`, UPDATE_FORM 12, IRQ_EN 16, GATE_EN 17 (RW), SOFT_RESET 31 (WO strobe) |
//! | `0x00C` | [`STATUS`] | W1C | 0 | BUSY 0 (RO), DONE 1 (W1C), IRQ 2 (RO), PAUSED 3 (RO) |
//! | `0x010` | [`ERROR`] | W1C | 0 | SATURATED 0, NOT_PD 1, ACC_OVERFLOW 2, BUS_MISUSE 3 (W1C), NPD_PIVOT `[11:8]` (RO) |
//! | `0x014` | [`CYCLES`] | RO | 0 | clocks of the last command |
//! | `0x018` | [`SAT_COUNT`] | RO | 0 | saturations of the last command |
//! | `0x01C` | [`SCRATCH`] | RW | 0 | free, for bus tests |
//! | `0x1000 + 4 i` | [`MEM`] | RW | - | matrix-memory word i, `i < Build::mem_words` (at most [`MEM_MAX_WORDS`]) |
//!
//! The slave decodes the low [`APERTURE_BITS`] address bits (the interconnect decodes the rest
//! into `HSEL`); everything in the aperture that is neither a register nor a word of the
//! memory window is unmapped.
//!
//! # Behaviour (what the RTL implements; the decisions the issue left open)
//!
//! * **Bus.** Only 32-bit (`HSIZE = WORD`), word-aligned transfers. Any other size, a
//!   misaligned address, or an unmapped address gets the two-cycle AHB ERROR response and sets
//!   `ERROR.BUS_MISUSE`; the transfer has no other effect (a read returns 0). Register reads
//!   and all writes take no wait state; a memory read takes one (the memory's read latency).
//!   Reads have no side effects. Writes to RO registers and to RO or zero bits are ignored
//!   (OKAY, no misuse).
//! * **Memory window.** A W-bit memory word (W = `Build::word_bits`, 1..=32) reads as its
//!   value sign-extended to 32 bits; a write stores the low W bits of the bus word
//!   ([`Build::bus_from_word`], [`Build::word_from_bus`]). The core owns the memory while
//!   `STATUS.BUSY`: a window write then is dropped, a window read returns 0, both set
//!   `BUS_MISUSE` (OKAY response).
//! * **CTRL.** START_PREDICT, START_UPDATE, START_STEP and SOFT_RESET are self-clearing strobes: writing
//!   1 sends a one-clock pulse to the core (on the clock after the write) and they read as 0.
//!   ROWS, UPDATE_FORM and IRQ_EN are stored and read back. Every CTRL write must carry an
//!   allowed ROWS value (6 = IMU rows only, 14 = IMU and camera); a write with any other ROWS
//!   is ignored entirely and sets BUS_MISUSE (unless it is a soft reset). Writing more than one
//!   start bit at once starts nothing and is misuse. START_STEP is START_PREDICT and then
//!   START_UPDATE as one command: the core goes from the prediction's last op straight to the
//!   update's first, one DONE at the end, CYCLES the clocks of both. While BUSY a write updates IRQ_EN only; a start
//!   bit, or a change of ROWS or UPDATE_FORM (the core uses them for the whole command), is
//!   ignored and sets BUS_MISUSE. An accepted start clears STATUS.DONE. SOFT_RESET pulses the
//!   core's reset and returns every register to its reset value (the rest of that write is
//!   ignored).
//! * **The innovation gate (GATE_EN, RESUME, PAUSED).** With CTRL.GATE_EN set, an update
//!   (START_UPDATE, or the update part of START_STEP) stops after its innovation phase (M = P
//!   H^T, S = H M + R written; the op after which it stops is fixed by the microcode, see
//!   `ucode`), once every write-back has landed: the core pulses done (DONE and the IRQ as for
//!   a finished command; CYCLES and SAT_COUNT are the clocks and saturations of the command
//!   so far) and waits with STATUS.PAUSED set and BUSY clear, so the host owns the memory
//!   window: it reads S and nu, decides ([`crate::gate`]) and writes the excluded rows' words
//!   ([`crate::program::exclude`]). A write of RESUME (the other configuration bits
//!   unchanged) clears DONE and PAUSED and continues with the Cholesky; at its done CYCLES and
//!   SAT_COUNT count the clocks and saturations from the resume. So CYCLES is per command
//!   *segment*: start to pause, resume to done (and start to done without a pause). Without
//!   GATE_EN nothing changes: no pause, no extra clock. While PAUSED a start, or a change of
//!   ROWS, UPDATE_FORM or GATE_EN, is ignored and is misuse, as while BUSY (IRQ_EN may
//!   change); RESUME when not PAUSED (or while BUSY) is ignored and is misuse; RESUME with a
//!   start bit is more than one start bit. SOFT_RESET ends a pause.
//! * **STATUS.** BUSY is the core's busy, or a start sent and not yet seen by the core. DONE
//!   is **sticky**: set by the core's done pulse, cleared by writing 1 to it (W1C, what an
//!   interrupt handler does) or by the next accepted start. IRQ = DONE and CTRL.IRQ_EN, the
//!   level of the slave's `irq` output. (STATUS is W1C rather than RO so that the interrupt
//!   can be acknowledged without starting a command.)
//! * **ERROR.** Sticky flags set by the core (SATURATED, NOT_PD, ACC_OVERFLOW, at any clock
//!   they are high) or by the bus (BUS_MISUSE); cleared by writing 1 (W1C); a set in the same
//!   clock as a clear wins. NPD_PIVOT is the pivot the core reported with the first NOT_PD
//!   since NOT_PD was last clear; it reads 0 while NOT_PD is 0.
//! * **CYCLES, SAT_COUNT** are the core's counts, latched on its done pulse.
//!
//! # Using it
//!
//! ```
//! use qekf_core::regmap::*;
//! // Start an update over all 14 rows with the symmetric form and the interrupt enabled:
//! let w = ctrl_word(14, qekf_core::program::UpdateForm::Symmetric, true) | CTRL_START_UPDATE.mask();
//! assert_eq!(CTRL_ROWS.get(w), 14);
//! assert!(CTRL_START_UPDATE.is_set(w) && CTRL_IRQ_EN.is_set(w));
//! assert_eq!(CTRL.offset, 0x008);
//! assert_eq!(MEM.word_offset(3), 0x100C);
//! ```

use core::fmt;

use crate::program::{UpdateForm, N_MEAS, N_STATE};

// ---------------------------------------------------------------------------------------------
// The description types
// ---------------------------------------------------------------------------------------------

/// How the bus may access a register or a field.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Access {
    /// Read-only; writes are ignored.
    Ro,
    /// Read-write storage.
    Rw,
    /// Sticky flags: read as set, writing 1 clears, writing 0 leaves them.
    W1c,
    /// Write-only (strobes): writing 1 acts, reads return 0.
    Wo,
}

impl Access {
    /// `RO`, `RW`, `W1C`, `WO`.
    pub const fn name(self) -> &'static str {
        match self {
            Access::Ro => "RO",
            Access::Rw => "RW",
            Access::W1c => "W1C",
            Access::Wo => "WO",
        }
    }

    /// Whether a read returns the field's value (WO fields read 0).
    pub const fn readable(self) -> bool {
        !matches!(self, Access::Wo)
    }

    /// Whether a write has an effect.
    pub const fn writable(self) -> bool {
        !matches!(self, Access::Ro)
    }

    /// Whether a field of this access may sit in a register of access `reg`: RO registers hold
    /// RO fields, WO registers WO fields, RW registers RW, WO and RO fields, W1C registers W1C
    /// and RO fields.
    pub const fn fits_in(self, reg: Access) -> bool {
        match reg {
            Access::Ro => matches!(self, Access::Ro),
            Access::Wo => matches!(self, Access::Wo),
            Access::Rw => matches!(self, Access::Rw | Access::Wo | Access::Ro),
            Access::W1c => matches!(self, Access::W1c | Access::Ro),
        }
    }
}

/// A named value of a field.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Value {
    pub name: &'static str,
    pub value: u32,
    pub doc: &'static str,
}

/// A bit field of a 32-bit register: bits `lsb .. lsb + width`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Field {
    pub name: &'static str,
    pub lsb: u32,
    pub width: u32,
    pub access: Access,
    /// Named values of the field.
    pub values: &'static [Value],
    /// Only the named values may be written; any other is bus misuse (`ERROR.BUS_MISUSE`).
    pub only_values: bool,
    pub doc: &'static str,
}

impl Field {
    /// A field with no named values.
    pub const fn new(name: &'static str, lsb: u32, width: u32, access: Access, doc: &'static str) -> Field {
        Field { name, lsb, width, access, values: &[], only_values: false, doc }
    }

    /// A one-bit field.
    pub const fn bit(name: &'static str, lsb: u32, access: Access, doc: &'static str) -> Field {
        Field::new(name, lsb, 1, access, doc)
    }

    /// Index of the highest bit.
    pub const fn msb(&self) -> u32 {
        self.lsb + self.width.saturating_sub(1)
    }

    /// The shift of the field (= `lsb`).
    pub const fn shift(&self) -> u32 {
        self.lsb
    }

    /// The field's largest value, `2^width - 1`.
    pub const fn max(&self) -> u32 {
        if self.width >= 32 {
            u32::MAX
        } else {
            (1u32 << self.width) - 1
        }
    }

    /// The field's bits in place (0 for a field outside the word, which [`check`] rejects).
    pub const fn mask(&self) -> u32 {
        match self.max().checked_shl(self.lsb) {
            Some(m) => m,
            None => 0,
        }
    }

    /// The field's value in the register word `word`.
    pub const fn get(&self, word: u32) -> u32 {
        match word.checked_shr(self.lsb) {
            Some(v) => v & self.max(),
            None => 0,
        }
    }

    /// Whether a one-bit field (or any bit of the field) is set in `word`.
    pub const fn is_set(&self, word: u32) -> bool {
        word & self.mask() != 0
    }

    /// `word` with the field replaced by `value` (truncated to the field's width: see
    /// [`Field::fits`]).
    pub const fn set(&self, word: u32, value: u32) -> u32 {
        let v = match (value & self.max()).checked_shl(self.lsb) {
            Some(v) => v,
            None => 0,
        };
        (word & !self.mask()) | v
    }

    /// `value` in place (a word with only this field set).
    pub const fn val(&self, value: u32) -> u32 {
        self.set(0, value)
    }

    /// Whether `value` fits the field's width.
    pub const fn fits(&self, value: u32) -> bool {
        value <= self.max()
    }

    /// Whether a write of `value` is allowed: it fits, and if the field has `only_values`, it is
    /// one of them.
    pub const fn allows(&self, value: u32) -> bool {
        if !self.fits(value) {
            return false;
        }
        if !self.only_values {
            return true;
        }
        let mut i = 0;
        while i < self.values.len() {
            if self.values[i].value == value {
                return true;
            }
            i += 1;
        }
        false
    }
}

/// A register's value after reset.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Reset {
    Value(u32),
    /// Fixed by the build (only [`CONFIG`]): [`Build::config_word`].
    Build,
}

/// A 32-bit register.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Reg {
    pub name: &'static str,
    /// Byte offset from the slave's base.
    pub offset: u32,
    pub access: Access,
    pub reset: Reset,
    /// In bit order, lowest first.
    pub fields: &'static [Field],
    pub doc: &'static str,
}

impl Reg {
    /// The reset value for `build`.
    pub const fn reset_value(&self, build: &Build) -> u32 {
        match self.reset {
            Reset::Value(v) => v,
            Reset::Build => build.config_word(),
        }
    }

    /// The address of the register when the slave is at `base`.
    pub const fn addr(&self, base: u32) -> u32 {
        base + self.offset
    }

    /// The bits of all fields.
    pub const fn fields_mask(&self) -> u32 {
        let mut m = 0;
        let mut i = 0;
        while i < self.fields.len() {
            m |= self.fields[i].mask();
            i += 1;
        }
        m
    }

    /// The bits of the fields with access `access`.
    pub const fn access_mask(&self, access: Access) -> u32 {
        let mut m = 0;
        let mut i = 0;
        while i < self.fields.len() {
            if matches!(
                (self.fields[i].access, access),
                (Access::Ro, Access::Ro) | (Access::Rw, Access::Rw) | (Access::W1c, Access::W1c) | (Access::Wo, Access::Wo)
            ) {
                m |= self.fields[i].mask();
            }
            i += 1;
        }
        m
    }

    /// The bits a read can return set (all fields but the WO ones).
    pub const fn read_mask(&self) -> u32 {
        self.fields_mask() & !self.access_mask(Access::Wo)
    }

    /// The field called `name`.
    pub fn field(&self, name: &str) -> Option<&'static Field> {
        self.fields.iter().find(|f| f.name == name)
    }
}

/// A window of memory words in the aperture: word `i` at `offset + 4 i`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Window {
    pub name: &'static str,
    pub offset: u32,
    /// The bound of the window; a build maps `Build::mem_words <= max_words` words.
    pub max_words: u32,
    pub doc: &'static str,
}

impl Window {
    /// Byte offset of word `i`.
    pub const fn word_offset(&self, i: u32) -> u32 {
        self.offset + 4 * i
    }

    /// One past the last byte of the window when `words` words are mapped.
    pub const fn end(&self, words: u32) -> u32 {
        self.offset + 4 * words
    }
}

// ---------------------------------------------------------------------------------------------
// The map
// ---------------------------------------------------------------------------------------------

/// `ID` value: the ASCII bytes "QEKF".
pub const ID_VALUE: u32 = 0x5145_4B46;

pub const ID_VALUE_FIELD: Field = Field::new("VALUE", 0, 32, Access::Ro, "0x5145_4B46, \"QEKF\" in ASCII");
/// `0x000` ID (RO).
pub const ID: Reg = Reg {
    name: "ID",
    offset: 0x000,
    access: Access::Ro,
    reset: Reset::Value(ID_VALUE),
    fields: &[ID_VALUE_FIELD],
    doc: "Identifies the coprocessor.",
};

pub const CONFIG_WORD_BITS: Field = Field::new("WORD_BITS", 0, 8, Access::Ro, "W, the width of a matrix-memory word");
pub const CONFIG_LANES: Field = Field::new("LANES", 8, 8, Access::Ro, "number of MAC lanes");
pub const CONFIG_N_STATE: Field = Field::new("N_STATE", 16, 8, Access::Ro, "number of filter states");
pub const CONFIG_N_MEAS: Field = Field::new("N_MEAS", 24, 8, Access::Ro, "number of measurement rows with the camera");
/// `0x004` CONFIG (RO): the build's parameters.
pub const CONFIG: Reg = Reg {
    name: "CONFIG",
    offset: 0x004,
    access: Access::Ro,
    reset: Reset::Build,
    fields: &[CONFIG_WORD_BITS, CONFIG_LANES, CONFIG_N_STATE, CONFIG_N_MEAS],
    doc: "The build's parameters (fixed by the generator).",
};

/// `CTRL.ROWS` values.
pub const ROWS_IMU: u32 = 6;
pub const ROWS_FULL: u32 = N_MEAS as u32;

pub const CTRL_START_PREDICT: Field = Field::bit("START_PREDICT", 0, Access::Wo, "1: start the covariance prediction (one-clock strobe; reads 0)");
pub const CTRL_START_UPDATE: Field =
    Field::bit("START_UPDATE", 1, Access::Wo, "1: start the update over ROWS rows with UPDATE_FORM (one-clock strobe; reads 0)");
pub const CTRL_START_STEP: Field = Field::bit(
    "START_STEP",
    2,
    Access::Wo,
    "1: start a whole step: the prediction, then the update over ROWS rows with UPDATE_FORM, as one command (one DONE; CYCLES counts both) (one-clock strobe; reads 0)",
);
pub const CTRL_RESUME: Field =
    Field::bit("RESUME", 3, Access::Wo, "1: continue a command PAUSED at the innovation gate (one-clock strobe; reads 0; misuse when not PAUSED)");
pub const CTRL_ROWS: Field = Field {
    name: "ROWS",
    lsb: 8,
    width: 4,
    access: Access::Rw,
    values: &[
        Value { name: "IMU", value: ROWS_IMU, doc: "the 6 IMU rows (markers lost)" },
        Value { name: "FULL", value: ROWS_FULL, doc: "IMU and camera, 14 rows" },
    ],
    only_values: true,
    doc: "measurement rows of the update; a write of any other value is ignored and is bus misuse",
};
pub const CTRL_UPDATE_FORM: Field = Field {
    name: "UPDATE_FORM",
    lsb: 12,
    width: 1,
    access: Access::Rw,
    values: &[
        Value { name: "SYMMETRIC", value: 0, doc: "P <- P - G G^T" },
        Value { name: "PUBLISHED", value: 1, doc: "P <- P - K M^T (the published form)" },
    ],
    only_values: false,
    doc: "covariance update form",
};
pub const CTRL_IRQ_EN: Field = Field::bit("IRQ_EN", 16, Access::Rw, "1: drive the irq output while STATUS.DONE");
pub const CTRL_GATE_EN: Field = Field::bit(
    "GATE_EN",
    17,
    Access::Rw,
    "1: an update pauses after its innovation phase (STATUS.PAUSED) until RESUME, for the host's innovation gate",
);
pub const CTRL_SOFT_RESET: Field =
    Field::bit("SOFT_RESET", 31, Access::Wo, "1: reset the core and every register (one-clock strobe; the rest of the write is ignored; reads 0)");
/// `0x008` CTRL (RW; strobes WO).
pub const CTRL: Reg = Reg {
    name: "CTRL",
    offset: 0x008,
    access: Access::Rw,
    reset: Reset::Value(ROWS_FULL << 8),
    fields: &[
        CTRL_START_PREDICT,
        CTRL_START_UPDATE,
        CTRL_START_STEP,
        CTRL_RESUME,
        CTRL_ROWS,
        CTRL_UPDATE_FORM,
        CTRL_IRQ_EN,
        CTRL_GATE_EN,
        CTRL_SOFT_RESET,
    ],
    doc: "Commands (self-clearing strobes) and their configuration. While BUSY or PAUSED only IRQ_EN may change.",
};

pub const STATUS_BUSY: Field = Field::bit("BUSY", 0, Access::Ro, "a command is running (or was started and not yet seen by the core)");
pub const STATUS_DONE: Field = Field::bit("DONE", 1, Access::W1c, "sticky: a command finished; cleared by writing 1 or by the next start");
pub const STATUS_IRQ: Field = Field::bit("IRQ", 2, Access::Ro, "DONE and CTRL.IRQ_EN: the irq output");
pub const STATUS_PAUSED: Field =
    Field::bit("PAUSED", 3, Access::Ro, "an update stopped at the innovation gate (CTRL.GATE_EN): the memory is the host's until CTRL.RESUME");
/// `0x00C` STATUS (W1C; BUSY and IRQ RO).
pub const STATUS: Reg = Reg {
    name: "STATUS",
    offset: 0x00C,
    access: Access::W1c,
    reset: Reset::Value(0),
    fields: &[STATUS_BUSY, STATUS_DONE, STATUS_IRQ, STATUS_PAUSED],
    doc: "Command status. Write DONE = 1 to acknowledge the interrupt.",
};

pub const ERROR_SATURATED: Field = Field::bit("SATURATED", 0, Access::W1c, "a written element saturated");
pub const ERROR_NOT_PD: Field = Field::bit("NOT_PD", 1, Access::W1c, "the innovation covariance was not positive definite");
pub const ERROR_ACC_OVERFLOW: Field = Field::bit("ACC_OVERFLOW", 2, Access::W1c, "a MAC accumulator overflowed");
pub const ERROR_BUS_MISUSE: Field = Field::bit(
    "BUS_MISUSE",
    3,
    Access::W1c,
    "bus misuse: unmapped, misaligned or non-word access, window access or start while BUSY, start while PAUSED, RESUME when not PAUSED, bad ROWS",
);
pub const ERROR_NPD_PIVOT: Field = Field::new("NPD_PIVOT", 8, 4, Access::Ro, "the failing Cholesky pivot of the first NOT_PD (0 while NOT_PD is 0)");
/// `0x010` ERROR (W1C, sticky; NPD_PIVOT RO).
pub const ERROR: Reg = Reg {
    name: "ERROR",
    offset: 0x010,
    access: Access::W1c,
    reset: Reset::Value(0),
    fields: &[ERROR_SATURATED, ERROR_NOT_PD, ERROR_ACC_OVERFLOW, ERROR_BUS_MISUSE, ERROR_NPD_PIVOT],
    doc: "Sticky error flags; write 1 to clear.",
};

pub const CYCLES_VALUE: Field = Field::new("VALUE", 0, 32, Access::Ro, "clocks of the last command segment (start or resume to done or pause)");
/// `0x014` CYCLES (RO).
pub const CYCLES: Reg = Reg {
    name: "CYCLES",
    offset: 0x014,
    access: Access::Ro,
    reset: Reset::Value(0),
    fields: &[CYCLES_VALUE],
    doc: "Clocks the last command segment took (latched at its done or pause).",
};

pub const SAT_COUNT_VALUE: Field = Field::new("VALUE", 0, 32, Access::Ro, "saturated elements of the last command segment");
/// `0x018` SAT_COUNT (RO).
pub const SAT_COUNT: Reg = Reg {
    name: "SAT_COUNT",
    offset: 0x018,
    access: Access::Ro,
    reset: Reset::Value(0),
    fields: &[SAT_COUNT_VALUE],
    doc: "Saturations of the last command segment (latched at its done or pause).",
};

pub const SCRATCH_VALUE: Field = Field::new("VALUE", 0, 32, Access::Rw, "any value");
/// `0x01C` SCRATCH (RW).
pub const SCRATCH: Reg =
    Reg { name: "SCRATCH", offset: 0x01C, access: Access::Rw, reset: Reset::Value(0), fields: &[SCRATCH_VALUE], doc: "Free storage for bus tests." };

/// Every register, in address order.
pub const REGISTERS: &[Reg] = &[ID, CONFIG, CTRL, STATUS, ERROR, CYCLES, SAT_COUNT, SCRATCH];

/// The default bound of the memory window, in words (the real size is the build's
/// `mem_words`).
pub const MEM_MAX_WORDS: u32 = 4096;

/// `0x1000 + 4 i`: matrix-memory word i.
pub const MEM: Window = Window {
    name: "MEM",
    offset: 0x1000,
    max_words: MEM_MAX_WORDS,
    doc: "Matrix-memory word i at 0x1000 + 4 i: W-bit words, sign-extended on read, low W bits taken on write.",
};

/// Address bits the slave decodes: the smallest power-of-two aperture holding every register
/// and the whole window.
pub const APERTURE_BITS: u32 = aperture_bits(REGISTERS, &MEM);
/// Bytes of the slave's aperture.
pub const APERTURE_BYTES: u32 = 1 << APERTURE_BITS;
/// Bits of a memory word index (`0..MEM_MAX_WORDS`).
pub const MEM_INDEX_BITS: u32 = bits_for(MEM_MAX_WORDS - 1);
/// Bits of a pivot index in `ERROR.NPD_PIVOT`.
pub const PIVOT_BITS: u32 = ERROR_NPD_PIVOT.width;

/// The register at byte `offset`.
pub fn register_at(offset: u32) -> Option<&'static Reg> {
    REGISTERS.iter().find(|r| r.offset == offset)
}

/// A CTRL word carrying the configuration (no start bit): `rows` must be allowed
/// ([`CTRL_ROWS`]`.allows`), else the slave ignores the write.
pub const fn ctrl_word(rows: u32, form: UpdateForm, irq_en: bool) -> u32 {
    let w = CTRL_ROWS.val(rows);
    let w = CTRL_UPDATE_FORM.set(w, update_form_value(form));
    CTRL_IRQ_EN.set(w, irq_en as u32)
}

/// [`ctrl_word`] with CTRL.GATE_EN: an update then pauses at the innovation gate.
pub const fn ctrl_word_gated(rows: u32, form: UpdateForm, irq_en: bool, gate_en: bool) -> u32 {
    CTRL_GATE_EN.set(ctrl_word(rows, form, irq_en), gate_en as u32)
}

/// The `CTRL.UPDATE_FORM` value of `form`.
pub const fn update_form_value(form: UpdateForm) -> u32 {
    match form {
        UpdateForm::Symmetric => 0,
        UpdateForm::Published => 1,
    }
}

/// The update form of a `CTRL.UPDATE_FORM` value.
pub const fn update_form_of(value: u32) -> UpdateForm {
    if value & 1 == 0 {
        UpdateForm::Symmetric
    } else {
        UpdateForm::Published
    }
}

// ---------------------------------------------------------------------------------------------
// The build (generator parameters)
// ---------------------------------------------------------------------------------------------

/// The generator's parameters the map depends on: the CONFIG value and the window size.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Build {
    /// W, 1..=32 (words wider than the bus are not supported).
    pub word_bits: u32,
    pub lanes: u32,
    pub n_state: u32,
    pub n_meas: u32,
    /// Mapped words of the window, 1..=[`MEM_MAX_WORDS`].
    pub mem_words: u32,
}

/// Why a [`Build`] does not fit the map.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BuildError {
    WordBits(u32),
    /// A CONFIG field that does not fit its 8 bits (or is 0): name and value.
    Config(&'static str, u32),
    MemWords(u32),
}

impl fmt::Display for BuildError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            BuildError::WordBits(w) => {
                write!(f, "word width {w} not supported on the 32-bit bus (1..=32)")
            }
            BuildError::Config(name, v) => write!(f, "CONFIG.{name} = {v} does not fit 1..=255"),
            BuildError::MemWords(n) => {
                write!(f, "{n} memory words: the window holds 1..={MEM_MAX_WORDS}")
            }
        }
    }
}

impl Build {
    /// W-bit words, `lanes` MAC lanes, the filter's 25 states and 14 rows, the whole window.
    pub const fn new(word_bits: u32, lanes: u32) -> Build {
        Build { word_bits, lanes, n_state: N_STATE as u32, n_meas: N_MEAS as u32, mem_words: MEM_MAX_WORDS }
    }

    /// Whether the build fits the map.
    pub const fn check(&self) -> Result<(), BuildError> {
        if self.word_bits == 0 || self.word_bits > 32 {
            return Err(BuildError::WordBits(self.word_bits));
        }
        let fields = [(CONFIG_LANES, self.lanes), (CONFIG_N_STATE, self.n_state), (CONFIG_N_MEAS, self.n_meas)];
        let mut i = 0;
        while i < fields.len() {
            let (f, v) = fields[i];
            if v == 0 || !f.fits(v) {
                return Err(BuildError::Config(f.name, v));
            }
            i += 1;
        }
        if self.mem_words == 0 || self.mem_words > MEM.max_words {
            return Err(BuildError::MemWords(self.mem_words));
        }
        Ok(())
    }

    /// The CONFIG register's value.
    pub const fn config_word(&self) -> u32 {
        let w = CONFIG_WORD_BITS.val(self.word_bits);
        let w = CONFIG_LANES.set(w, self.lanes);
        let w = CONFIG_N_STATE.set(w, self.n_state);
        CONFIG_N_MEAS.set(w, self.n_meas)
    }

    /// One past the last mapped byte of the window.
    pub const fn mem_end(&self) -> u32 {
        MEM.end(self.mem_words)
    }

    /// Whether `offset` is a mapped word of the window.
    pub const fn in_window(&self, offset: u32) -> bool {
        offset >= MEM.offset && offset < self.mem_end() && offset.is_multiple_of(4)
    }

    /// What a bus read of a memory word holding the W-bit pattern `raw` returns: the value
    /// sign-extended to 32 bits.
    pub const fn bus_from_word(&self, raw: u32) -> u32 {
        if self.word_bits == 0 || self.word_bits >= 32 {
            return if self.word_bits == 0 { 0 } else { raw };
        }
        let unused = 32 - self.word_bits;
        (((raw << unused) as i32) >> unused) as u32
    }

    /// The W-bit pattern a bus write of `data` stores: its low W bits.
    pub const fn word_from_bus(&self, data: u32) -> u32 {
        if self.word_bits == 0 {
            0
        } else if self.word_bits >= 32 {
            data
        } else {
            data & ((1u32 << self.word_bits) - 1)
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Compile-time checks
// ---------------------------------------------------------------------------------------------

/// What is wrong with a map.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MapErrorKind {
    /// A register or field name is empty or not `[A-Z][A-Z0-9_]*`.
    BadName,
    /// A register offset is not a multiple of 4.
    Misaligned,
    /// Two registers overlap.
    Overlap,
    /// Registers are not listed in increasing address order.
    Unordered,
    /// Two registers (or two fields of a register) share a name.
    DuplicateName,
    /// A register overlaps the memory window.
    InWindow,
    /// A field has width 0.
    EmptyField,
    /// A field reaches past bit 31.
    FieldOutside,
    /// Two fields of a register overlap.
    FieldOverlap,
    /// Fields are not listed lowest bit first.
    FieldsUnordered,
    /// A field's access does not fit its register's ([`Access::fits_in`]).
    AccessMismatch,
    /// A named value does not fit its field.
    ValueTooWide,
    /// `only_values` without values.
    NoValues,
    /// The reset value has bits outside the fields.
    ResetOutsideFields,
    /// The reset value sets a WO field or a value an `only_values` field forbids.
    BadReset,
    /// `Reset::Build` on a register that is not RO.
    BuildResetNotRo,
    /// The window's offset is not a multiple of 4, it has no words, or it ends past 2^32.
    BadWindow,
}

impl MapErrorKind {
    pub const fn message(self) -> &'static str {
        match self {
            MapErrorKind::BadName => "regmap: a name is not [A-Z][A-Z0-9_]*",
            MapErrorKind::Misaligned => "regmap: a register offset is not 4-byte aligned",
            MapErrorKind::Overlap => "regmap: two registers overlap",
            MapErrorKind::Unordered => "regmap: registers are not in increasing address order",
            MapErrorKind::DuplicateName => "regmap: duplicate register or field name",
            MapErrorKind::InWindow => "regmap: a register overlaps the memory window",
            MapErrorKind::EmptyField => "regmap: a field has width 0",
            MapErrorKind::FieldOutside => "regmap: a field reaches past bit 31",
            MapErrorKind::FieldOverlap => "regmap: two fields overlap",
            MapErrorKind::FieldsUnordered => "regmap: fields are not listed lowest bit first",
            MapErrorKind::AccessMismatch => "regmap: a field's access does not fit its register's",
            MapErrorKind::ValueTooWide => "regmap: a named value does not fit its field",
            MapErrorKind::NoValues => "regmap: only_values without values",
            MapErrorKind::ResetOutsideFields => "regmap: a reset value has bits outside the fields",
            MapErrorKind::BadReset => "regmap: a reset value sets a WO field or a forbidden value",
            MapErrorKind::BuildResetNotRo => "regmap: a build-defined reset on a register that is not RO",
            MapErrorKind::BadWindow => "regmap: the memory window is misaligned, empty or past 2^32",
        }
    }
}

/// A map error with the register (and field, if any) it is about.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MapError {
    pub kind: MapErrorKind,
    pub reg: &'static str,
    /// The field, or the other register, or "".
    pub other: &'static str,
}

impl fmt::Display for MapError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} ({}", self.kind.message(), self.reg)?;
        if !self.other.is_empty() {
            write!(f, ", {}", self.other)?;
        }
        f.write_str(")")
    }
}

const fn err(kind: MapErrorKind, reg: &'static str, other: &'static str) -> Result<(), MapError> {
    Err(MapError { kind, reg, other })
}

/// String equality in a `const` context (the compile-time checks of the map and of the
/// circuits built from it).
pub const fn str_eq(a: &str, b: &str) -> bool {
    let (a, b) = (a.as_bytes(), b.as_bytes());
    if a.len() != b.len() {
        return false;
    }
    let mut i = 0;
    while i < a.len() {
        if a[i] != b[i] {
            return false;
        }
        i += 1;
    }
    true
}

/// `[A-Z][A-Z0-9_]*`: usable in C macro names as is.
const fn valid_name(s: &str) -> bool {
    let b = s.as_bytes();
    if b.is_empty() || !b[0].is_ascii_uppercase() {
        return false;
    }
    let mut i = 1;
    while i < b.len() {
        if !(b[i].is_ascii_uppercase() || b[i].is_ascii_digit() || b[i] == b'_') {
            return false;
        }
        i += 1;
    }
    true
}

const fn check_fields(r: &Reg) -> Result<(), MapError> {
    let mut used = 0u32;
    let mut i = 0;
    while i < r.fields.len() {
        let f = &r.fields[i];
        if !valid_name(f.name) {
            return err(MapErrorKind::BadName, r.name, f.name);
        }
        if f.width == 0 {
            return err(MapErrorKind::EmptyField, r.name, f.name);
        }
        if f.lsb >= 32 || f.width > 32 - f.lsb {
            return err(MapErrorKind::FieldOutside, r.name, f.name);
        }
        if used & f.mask() != 0 {
            return err(MapErrorKind::FieldOverlap, r.name, f.name);
        }
        if i > 0 && f.lsb <= r.fields[i - 1].lsb {
            return err(MapErrorKind::FieldsUnordered, r.name, f.name);
        }
        used |= f.mask();
        let mut j = 0;
        while j < i {
            if str_eq(r.fields[j].name, f.name) {
                return err(MapErrorKind::DuplicateName, r.name, f.name);
            }
            j += 1;
        }
        if !f.access.fits_in(r.access) {
            return err(MapErrorKind::AccessMismatch, r.name, f.name);
        }
        if f.only_values && f.values.is_empty() {
            return err(MapErrorKind::NoValues, r.name, f.name);
        }
        let mut k = 0;
        while k < f.values.len() {
            if !f.fits(f.values[k].value) || !valid_name(f.values[k].name) {
                return err(MapErrorKind::ValueTooWide, r.name, f.name);
            }
            k += 1;
        }
        if let Reset::Value(v) = r.reset {
            if matches!(f.access, Access::Wo) && f.is_set(v) {
                return err(MapErrorKind::BadReset, r.name, f.name);
            }
            if !f.allows(f.get(v)) {
                return err(MapErrorKind::BadReset, r.name, f.name);
            }
        }
        i += 1;
    }
    Ok(())
}

/// Check a map: names, alignment, order, overlaps (registers with each other and with the
/// window), fields (inside 32 bits, non-overlapping, access fitting the register's), reset
/// values. Evaluated at compile time for [`REGISTERS`] and [`MEM`].
pub const fn check(regs: &[Reg], window: &Window) -> Result<(), MapError> {
    if !window.offset.is_multiple_of(4) || window.max_words == 0 || window.offset as u64 + 4 * window.max_words as u64 > 1 << 32 {
        return err(MapErrorKind::BadWindow, window.name, "");
    }
    let mut i = 0;
    while i < regs.len() {
        let r = &regs[i];
        if !valid_name(r.name) {
            return err(MapErrorKind::BadName, r.name, "");
        }
        if !r.offset.is_multiple_of(4) {
            return err(MapErrorKind::Misaligned, r.name, "");
        }
        let mut j = 0;
        while j < i {
            let o = &regs[j];
            if o.offset < r.offset.saturating_add(4) && r.offset < o.offset.saturating_add(4) {
                return err(MapErrorKind::Overlap, r.name, o.name);
            }
            if str_eq(o.name, r.name) {
                return err(MapErrorKind::DuplicateName, r.name, o.name);
            }
            j += 1;
        }
        if i > 0 && r.offset <= regs[i - 1].offset {
            return err(MapErrorKind::Unordered, r.name, regs[i - 1].name);
        }
        let win_end = window.offset as u64 + 4 * window.max_words as u64;
        if (r.offset as u64) < win_end && window.offset < r.offset.saturating_add(4) {
            return err(MapErrorKind::InWindow, r.name, window.name);
        }
        if let Err(e) = check_fields(r) {
            return Err(e);
        }
        match r.reset {
            Reset::Value(v) => {
                if v & !r.fields_mask() != 0 {
                    return err(MapErrorKind::ResetOutsideFields, r.name, "");
                }
            }
            Reset::Build => {
                if !matches!(r.access, Access::Ro) {
                    return err(MapErrorKind::BuildResetNotRo, r.name, "");
                }
            }
        }
        i += 1;
    }
    Ok(())
}

/// Bits to hold `v` (0 for 0).
pub const fn bits_for(v: u32) -> u32 {
    32 - v.leading_zeros()
}

/// Address bits covering every register and the whole window (a power-of-two aperture).
pub const fn aperture_bits(regs: &[Reg], window: &Window) -> u32 {
    let mut last = window.end(window.max_words) - 1;
    let mut i = 0;
    while i < regs.len() {
        if regs[i].offset + 3 > last {
            last = regs[i].offset + 3;
        }
        i += 1;
    }
    bits_for(last)
}

// The map is checked when the crate compiles.
const _: () = match check(REGISTERS, &MEM) {
    Ok(()) => (),
    Err(e) => panic!("{}", e.kind.message()),
};
const _: () = assert!(APERTURE_BITS == 15 && MEM_INDEX_BITS == 12);
// The RTL's view of the fields it decodes: one-bit strobes and flags, ROWS wide enough for 14.
const _: () = assert!(
    CTRL_START_PREDICT.width == 1
        && CTRL_START_UPDATE.width == 1
        && CTRL_START_STEP.width == 1
        && CTRL_RESUME.width == 1
        && CTRL_SOFT_RESET.width == 1
);
const _: () = assert!(CTRL_ROWS.allows(ROWS_IMU) && CTRL_ROWS.allows(ROWS_FULL) && CTRL_ROWS.values.len() == 2);
const _: () = assert!(ID_VALUE == u32::from_be_bytes(*b"QEKF"));

// ---------------------------------------------------------------------------------------------
// Generators
// ---------------------------------------------------------------------------------------------

/// `name` in upper case into `out` (names are already `[A-Z0-9_]`).
fn c_name(out: &mut impl fmt::Write, parts: &[&str]) -> fmt::Result {
    out.write_str("QEKF")?;
    for p in parts {
        out.write_char('_')?;
        out.write_str(p)?;
    }
    Ok(())
}

fn define(out: &mut impl fmt::Write, parts: &[&str], value: fmt::Arguments<'_>) -> fmt::Result {
    out.write_str("#define ")?;
    c_name(out, parts)?;
    writeln!(out, " {value}")
}

/// A C header for the driver: per register `QEKF_<REG>_OFFSET` (e.g.
/// `#define QEKF_CTRL_OFFSET 0x008`) and `QEKF_<REG>_RESET`; per field `_SHIFT`, `_WIDTH`,
/// `_MASK` and one define per named value; the window (`QEKF_MEM_OFFSET`, `QEKF_MEM_MAX_WORDS`,
/// `QEKF_MEM_WORD_OFFSET(i)`) and the aperture. With a `build`, its CONFIG value and
/// `QEKF_MEM_WORDS`; without one, CONFIG has no reset define.
pub fn write_c_header(out: &mut impl fmt::Write, build: Option<&Build>) -> fmt::Result {
    write_c_header_with(out, build, |_| Ok(()))
}

/// [`write_c_header`] with more definitions (`extra`, e.g. the matrix memory map of
/// [`crate::memmap::write_c_memmap`]) written inside the include guard, after the window.
pub fn write_c_header_with<O: fmt::Write>(out: &mut O, build: Option<&Build>, extra: impl FnOnce(&mut O) -> fmt::Result) -> fmt::Result {
    writeln!(out, "/* qekf coprocessor register map. Generated by qekf_core::regmap::write_c_header")?;
    writeln!(out, " * from crates/qekf-core/src/regmap.rs; do not edit. Offsets are bytes from the")?;
    writeln!(out, " * slave's base; all registers are 32 bits, word access only. */")?;
    writeln!(out, "#ifndef QEKF_REGMAP_H")?;
    writeln!(out, "#define QEKF_REGMAP_H")?;
    writeln!(out)?;
    define(out, &["APERTURE_BYTES"], format_args!("0x{APERTURE_BYTES:X}u"))?;
    writeln!(out, "/* A placeholder (the interconnect decides the base); the SVD file uses it too. */")?;
    define(out, &["BASE_PLACEHOLDER"], format_args!("0x{BASE_PLACEHOLDER:08X}u"))?;
    if let Some(b) = build {
        writeln!(out, "/* Build: W = {}, {} lanes, {} states, {} rows, {} memory words. */", b.word_bits, b.lanes, b.n_state, b.n_meas, b.mem_words)?;
        define(out, &["WORD_BITS"], format_args!("{}u", b.word_bits))?;
    }
    for r in REGISTERS {
        writeln!(out)?;
        writeln!(out, "/* {} ({}): {} */", r.name, r.access.name(), r.doc)?;
        define(out, &[r.name, "OFFSET"], format_args!("0x{:03X}", r.offset))?;
        match (r.reset, build) {
            (Reset::Value(v), _) => define(out, &[r.name, "RESET"], format_args!("0x{v:08X}u"))?,
            (Reset::Build, Some(b)) => define(out, &[r.name, "RESET"], format_args!("0x{:08X}u", b.config_word()))?,
            (Reset::Build, None) => writeln!(out, "/* {}: reset value fixed by the build */", r.name)?,
        }
        for f in r.fields {
            writeln!(out, "/* {}.{} [{}:{}] {}: {} */", r.name, f.name, f.msb(), f.lsb, f.access.name(), f.doc)?;
            define(out, &[r.name, f.name, "SHIFT"], format_args!("{}u", f.lsb))?;
            define(out, &[r.name, f.name, "WIDTH"], format_args!("{}u", f.width))?;
            define(out, &[r.name, f.name, "MASK"], format_args!("0x{:08X}u", f.mask()))?;
            for v in f.values {
                define(out, &[r.name, f.name, v.name], format_args!("{}u", v.value))?;
            }
        }
    }
    writeln!(out)?;
    writeln!(out, "/* {}: {} */", MEM.name, MEM.doc)?;
    define(out, &[MEM.name, "OFFSET"], format_args!("0x{:04X}", MEM.offset))?;
    define(out, &[MEM.name, "MAX_WORDS"], format_args!("{}u", MEM.max_words))?;
    if let Some(b) = build {
        define(out, &[MEM.name, "WORDS"], format_args!("{}u", b.mem_words))?;
    }
    out.write_str("#define ")?;
    c_name(out, &[MEM.name, "WORD_OFFSET(i)"])?;
    writeln!(out, " (0x{:04X}u + 4u * (unsigned)(i))", MEM.offset)?;
    writeln!(out)?;
    extra(out)?;
    writeln!(out, "#endif /* QEKF_REGMAP_H */")
}

/// A Markdown description: the register table, then one field table per register, then the
/// window. With a `build`, CONFIG's reset is its value.
pub fn write_markdown(out: &mut impl fmt::Write, build: Option<&Build>) -> fmt::Result {
    writeln!(out, "| offset | register | access | reset | description |")?;
    writeln!(out, "| --- | --- | --- | --- | --- |")?;
    for r in REGISTERS {
        write!(out, "| `0x{:03X}` | {} | {} | ", r.offset, r.name, r.access.name())?;
        match (r.reset, build) {
            (Reset::Value(v), _) => write!(out, "`0x{v:08X}`")?,
            (Reset::Build, Some(b)) => write!(out, "`0x{:08X}`", b.config_word())?,
            (Reset::Build, None) => out.write_str("per build")?,
        }
        writeln!(out, " | {} |", r.doc)?;
    }
    write!(out, "| `0x{:04X} + 4 i` | {} | RW | - | {}", MEM.offset, MEM.name, MEM.doc)?;
    match build {
        Some(b) => writeln!(out, " i < {}. |", b.mem_words)?,
        None => writeln!(out, " i < mem_words <= {}. |", MEM.max_words)?,
    }
    for r in REGISTERS {
        writeln!(out)?;
        writeln!(out, "### {} (`0x{:03X}`, {})", r.name, r.offset, r.access.name())?;
        writeln!(out)?;
        writeln!(out, "| bits | field | access | description |")?;
        writeln!(out, "| --- | --- | --- | --- |")?;
        for f in r.fields {
            let (hi, lo) = (f.msb(), f.lsb);
            if hi == lo {
                write!(out, "| {lo} | {} | {} | {}", f.name, f.access.name(), f.doc)?;
            } else {
                write!(out, "| [{hi}:{lo}] | {} | {} | {}", f.name, f.access.name(), f.doc)?;
            }
            for (k, v) in f.values.iter().enumerate() {
                let sep = if k == 0 { ": " } else { ", " };
                write!(out, "{sep}{} = {} ({})", v.value, v.name, v.doc)?;
            }
            writeln!(out, " |")?;
        }
    }
    Ok(())
}

/// The peripheral's base address in the generated CMSIS-SVD file and the C header
/// (`QEKF_BASE_PLACEHOLDER`): a placeholder, since the integrator's interconnect decides where
/// the slave sits (no firmware in this repository maps it yet). Patch the SVD's `baseAddress`
/// (e.g. with svdtools) or define your own base in C.
pub const BASE_PLACEHOLDER: u32 = 0x4010_0000;

/// The SVD `access` of an access type (W1C is `read-write` with `oneToClear` writes).
pub const fn svd_access(a: Access) -> &'static str {
    match a {
        Access::Ro => "read-only",
        Access::Rw | Access::W1c => "read-write",
        Access::Wo => "write-only",
    }
}

/// Text with `&`, `<`, `>`, `"` escaped for XML.
fn xml(out: &mut impl fmt::Write, s: &str) -> fmt::Result {
    for c in s.chars() {
        match c {
            '&' => out.write_str("&amp;")?,
            '<' => out.write_str("&lt;")?,
            '>' => out.write_str("&gt;")?,
            '"' => out.write_str("&quot;")?,
            c => out.write_char(c)?,
        }
    }
    Ok(())
}

fn xml_el(out: &mut impl fmt::Write, indent: usize, tag: &str, text: &str) -> fmt::Result {
    write!(out, "{:indent$}<{tag}>", "")?;
    xml(out, text)?;
    writeln!(out, "</{tag}>")
}

/// A CMSIS-SVD (1.3) description of the peripheral for debuggers and svd2rust: one peripheral
/// `QEKF` at `base`, an address block for the registers and one for the memory window
/// (`build.mem_words` words), every register of [`REGISTERS`] with offset, access, reset value
/// and fields (bit range, access, named values; W1C as `oneToClear`), and the window as the
/// register array `MEM[%s]`.
pub fn write_svd(out: &mut impl fmt::Write, build: &Build, base: u32) -> fmt::Result {
    writeln!(out, r#"<?xml version="1.0" encoding="utf-8"?>"#)?;
    writeln!(out, "<!-- Generated by qekf_core::regmap::write_svd from crates/qekf-core/src/regmap.rs; do not edit. -->")?;
    writeln!(
        out,
        r#"<device schemaVersion="1.3" xmlns:xs="http://www.w3.org/2001/XMLSchema-instance" xs:noNamespaceSchemaLocation="CMSIS-SVD.xsd">"#
    )?;
    xml_el(out, 2, "vendor", "qekf")?;
    xml_el(out, 2, "name", "QEKF_COPROC")?;
    xml_el(out, 2, "version", "0.1.0")?;
    writeln!(
        out,
        "  <description>qekf EKF coprocessor (AHB-Lite slave): W = {} bit words, {} lanes, {} states, {} rows, {} memory words.</description>",
        build.word_bits, build.lanes, build.n_state, build.n_meas, build.mem_words
    )?;
    xml_el(out, 2, "addressUnitBits", "8")?;
    xml_el(out, 2, "width", "32")?;
    xml_el(out, 2, "size", "32")?;
    xml_el(out, 2, "access", "read-write")?;
    xml_el(out, 2, "resetValue", "0x00000000")?;
    xml_el(out, 2, "resetMask", "0xFFFFFFFF")?;
    writeln!(out, "  <peripherals>")?;
    writeln!(out, "    <peripheral>")?;
    xml_el(out, 6, "name", "QEKF")?;
    writeln!(out, "      <description>qekf coprocessor. The base address 0x{base:08X} is a placeholder: the interconnect decides it.</description>")?;
    writeln!(out, "      <baseAddress>0x{base:08X}</baseAddress>")?;
    let regs_end = REGISTERS.iter().map(|r| r.offset + 4).max().unwrap_or(0);
    writeln!(out, "      <addressBlock>\n        <offset>0x0</offset>\n        <size>0x{regs_end:X}</size>\n        <usage>registers</usage>\n      </addressBlock>")?;
    writeln!(
        out,
        "      <addressBlock>\n        <offset>0x{:X}</offset>\n        <size>0x{:X}</size>\n        <usage>buffer</usage>\n      </addressBlock>",
        MEM.offset,
        4 * build.mem_words
    )?;
    writeln!(out, "      <registers>")?;
    for r in REGISTERS {
        writeln!(out, "        <register>")?;
        xml_el(out, 10, "name", r.name)?;
        xml_el(out, 10, "description", r.doc)?;
        writeln!(out, "          <addressOffset>0x{:X}</addressOffset>", r.offset)?;
        xml_el(out, 10, "size", "32")?;
        xml_el(out, 10, "access", svd_access(r.access))?;
        writeln!(out, "          <resetValue>0x{:08X}</resetValue>", r.reset_value(build))?;
        xml_el(out, 10, "resetMask", "0xFFFFFFFF")?;
        writeln!(out, "          <fields>")?;
        for f in r.fields {
            writeln!(out, "            <field>")?;
            xml_el(out, 14, "name", f.name)?;
            xml_el(out, 14, "description", f.doc)?;
            writeln!(out, "              <bitRange>[{}:{}]</bitRange>", f.msb(), f.lsb)?;
            xml_el(out, 14, "access", svd_access(f.access))?;
            if matches!(f.access, Access::W1c) {
                xml_el(out, 14, "modifiedWriteValues", "oneToClear")?;
            }
            if !f.values.is_empty() {
                writeln!(out, "              <enumeratedValues>")?;
                for v in f.values {
                    writeln!(out, "                <enumeratedValue>")?;
                    xml_el(out, 18, "name", v.name)?;
                    xml_el(out, 18, "description", v.doc)?;
                    writeln!(out, "                  <value>{}</value>", v.value)?;
                    writeln!(out, "                </enumeratedValue>")?;
                }
                writeln!(out, "              </enumeratedValues>")?;
            }
            writeln!(out, "            </field>")?;
        }
        writeln!(out, "          </fields>")?;
        writeln!(out, "        </register>")?;
    }
    writeln!(out, "        <register>")?;
    writeln!(out, "          <dim>{}</dim>", build.mem_words)?;
    xml_el(out, 10, "dimIncrement", "0x4")?;
    xml_el(out, 10, "name", "MEM[%s]")?;
    xml_el(out, 10, "description", MEM.doc)?;
    writeln!(out, "          <addressOffset>0x{:X}</addressOffset>", MEM.offset)?;
    xml_el(out, 10, "size", "32")?;
    xml_el(out, 10, "access", "read-write")?;
    xml_el(out, 10, "resetValue", "0x00000000")?;
    xml_el(out, 10, "resetMask", "0x00000000")?;
    writeln!(out, "        </register>")?;
    writeln!(out, "      </registers>")?;
    writeln!(out, "    </peripheral>")?;
    writeln!(out, "  </peripherals>")?;
    writeln!(out, "</device>")
}

/// [`write_svd`] into a `String`.
#[cfg(feature = "std")]
pub fn svd(build: &Build, base: u32) -> String {
    let mut s = String::new();
    write_svd(&mut s, build, base).expect("writing to a String cannot fail");
    s
}

/// [`write_c_header`] into a `String`.
#[cfg(feature = "std")]
pub fn c_header(build: Option<&Build>) -> String {
    let mut s = String::new();
    write_c_header(&mut s, build).expect("writing to a String cannot fail");
    s
}

/// [`write_markdown`] into a `String`.
#[cfg(feature = "std")]
pub fn markdown(build: Option<&Build>) -> String {
    let mut s = String::new();
    write_markdown(&mut s, build).expect("writing to a String cannot fail");
    s
}
