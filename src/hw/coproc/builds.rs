//! The builds of the coprocessor: the (W, L) pairs it is monomorphised for
//! ([`COPROC_BUILDS`]), the register-map build and the top module's name of each, the runtime
//! (W, L) of a ROM image turned into a type (`dispatch`: [`build_top`], the Verilog), and the
//! Verilog files ([`generate_coproc_verilog`], [`write_coproc_verilog`]).

use std::path::{Path, PathBuf};

use qekf_core::memmap::MemMap;
use qekf_core::regmap::Build;
use rust_hdl::prelude::*;

use super::top::CoprocTop;
use crate::hw::ahb_pins::AhbPins;
use crate::hw::ucode::UcodeImage;
use crate::hw::HwError;

/// Word widths the coprocessor top is built for (each is a monomorphised circuit).
pub const COPROC_WORD_BITS: [u32; 5] = [16, 18, 24, 26, 32];

/// The default build: the sweep's smallest sufficient word length.
pub const DEFAULT_WORD_BITS: u32 = 26;

/// The (W, L) builds of the coprocessor top (each a monomorphised circuit): every word width
/// at one lane, the default width at 2, 4 and 8 lanes.
pub const COPROC_BUILDS: [(u32, u32); 8] = [(16, 1), (18, 1), (24, 1), (26, 1), (32, 1), (26, 2), (26, 4), (26, 8)];

/// The register-map build of the coprocessor for W-bit words and L lanes: the memory map's words.
pub fn build(word_bits: u32, lanes: u32) -> Build {
    Build { mem_words: MemMap::new().words as u32, ..Build::new(word_bits, lanes) }
}

/// The top module's name: `qekf_coproc_wW`, `qekf_coproc_wW_lL` for L > 1 lanes.
pub fn top_module_name(word_bits: u32, lanes: u32) -> String {
    if lanes == 1 {
        format!("qekf_coproc_w{word_bits}")
    } else {
        format!("qekf_coproc_w{word_bits}_l{lanes}")
    }
}

/// Something done with the top of one build, generic over the build's widths (see [`dispatch`]).
trait WithTop {
    type Out;
    fn run<const W: usize, const P: usize, const L: usize, const TB: usize, const LA: usize, const LW: usize, const S: usize>(
        self,
        image: &UcodeImage,
    ) -> Result<Self::Out, HwError>;
}

/// Calls `f` with the monomorphised top of `image`'s (W, L) ([`COPROC_BUILDS`]).
fn dispatch<F: WithTop>(image: &UcodeImage, f: F) -> Result<F::Out, HwError> {
    match (image.word_bits, image.lanes) {
        (16, 1) => f.run::<16, 32, 1, 24, 12, 16, 32>(image),
        (18, 1) => f.run::<18, 36, 1, 24, 12, 18, 36>(image),
        (24, 1) => f.run::<24, 48, 1, 24, 12, 24, 48>(image),
        (26, 1) => f.run::<26, 52, 1, 24, 12, 26, 52>(image),
        (32, 1) => f.run::<32, 64, 1, 24, 12, 32, 64>(image),
        (26, 2) => f.run::<26, 52, 2, 50, 24, 52, 53>(image),
        (26, 4) => f.run::<26, 52, 4, 100, 48, 104, 54>(image),
        (26, 8) => f.run::<26, 52, 8, 200, 96, 208, 55>(image),
        (w, 1) => Err(HwError::WordBits { word_bits: w, supported: crate::hw::WordSet::OneOf(&COPROC_WORD_BITS) }),
        (w, l) if COPROC_WORD_BITS.contains(&w) => Err(HwError::Lanes { lanes: l, supported: crate::hw::WordSet::OneOf(lanes_built(w)) }),
        (w, _) => Err(HwError::WordBits { word_bits: w, supported: crate::hw::WordSet::OneOf(&COPROC_WORD_BITS) }),
    }
}

/// The lane counts the coprocessor is built with at W-bit words.
pub fn lanes_built(word_bits: u32) -> &'static [u32] {
    if word_bits == DEFAULT_WORD_BITS {
        &[1, 2, 4, 8]
    } else {
        &[1]
    }
}

/// Builds the top for `image` at its word width and lanes (one of [`COPROC_BUILDS`]), connected.
pub fn build_top(image: &UcodeImage) -> Result<Box<dyn AhbPins>, HwError> {
    struct Top;
    impl WithTop for Top {
        type Out = Box<dyn AhbPins>;
        fn run<const W: usize, const P: usize, const L: usize, const TB: usize, const LA: usize, const LW: usize, const S: usize>(
            self,
            image: &UcodeImage,
        ) -> Result<Self::Out, HwError> {
            let mut top = CoprocTop::<W, P, L, TB, LA, LW, S>::new(image)?;
            top.connect_all();
            rust_hdl::core::check_error::check_all(&top).map_err(|e| HwError::Check(format!("{e:?}")))?;
            Ok(Box::new(top))
        }
    }
    dispatch(image, Top)
}

/// The Verilog of the coprocessor for `image`: `(file name, text)`, one module per file (the
/// top [`top_module_name`] first), then the two ROM files the Verilog reads (by their bare
/// names: run the tools in their directory, as yosys, Icarus and Verilator's `--lint-only` do).
pub fn generate_coproc_verilog(image: &UcodeImage) -> Result<Vec<(String, String)>, HwError> {
    generate_coproc_verilog_with_rom_prefix(image, "")
}

/// [`generate_coproc_verilog`] with the ROM files read at `{rom_prefix}{name}` (a compiled
/// Verilator model opens them relative to its working directory at run time).
pub fn generate_coproc_verilog_with_rom_prefix(image: &UcodeImage, rom_prefix: &str) -> Result<Vec<(String, String)>, HwError> {
    struct Gen<'a>(&'a str);
    impl WithTop for Gen<'_> {
        type Out = Vec<(String, String)>;
        fn run<const W: usize, const P: usize, const L: usize, const TB: usize, const LA: usize, const LW: usize, const S: usize>(
            self,
            image: &UcodeImage,
        ) -> Result<Self::Out, HwError> {
            let name = top_module_name(W as u32, L as u32);
            let mut top = CoprocTop::<W, P, L, TB, LA, LW, S>::with_rom_prefix(image, self.0)?;
            top.connect_all();
            let modules = crate::hw::verilog_modules(&top, &name)?;
            let header = format!(
                "// Generated by qekf::hw::coproc::generate_coproc_verilog (src/hw) for W = {W}, accumulator A = {}, {L} lane{},\n\
                 // {} rounding, {} op headers / {} term words of microcode ({} term loops); do not edit.\n",
                image.acc_bits,
                if L == 1 { "" } else { "s" },
                match image.rounding {
                    qekf_core::qformat::Rounding::Nearest => "nearest",
                    qekf_core::qformat::Rounding::Truncate => "truncating",
                },
                image.ops.len() - 1,
                image.terms.len() - 1,
                crate::hw::ucode::CompactImage::new(image)?.loops.len(),
            );
            let mut files: Vec<(String, String)> = modules.into_iter().map(|(m, body)| (format!("{m}.v"), format!("{header}{body}"))).collect();
            let (ops, _) = image.hex_files();
            files.push((format!("{name}_ops.hex"), ops));
            files.push((format!("{name}_term_loops.hex"), crate::hw::termgen::term_rom_hex(&crate::hw::ucode::CompactImage::new(image)?, L)));
            Ok(files)
        }
    }
    dispatch(image, Gen(rom_prefix))
}

/// [`generate_coproc_verilog`] written into `dir` (created if missing); returns the paths.
pub fn write_coproc_verilog(image: &UcodeImage, dir: &Path) -> Result<Vec<PathBuf>, HwError> {
    crate::hw::write_files(dir, generate_coproc_verilog(image)?)
}
