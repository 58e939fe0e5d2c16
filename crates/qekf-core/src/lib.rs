//! `qekf-core`: the `no_std` single source of truth shared by every layer of qekf.
//!
//! The model (`qekf`), the hardware generator, the driver and the firmware all take their
//! number formats and register map from here, so no layer can drift from another.
#![cfg_attr(not(feature = "std"), no_std)]
#![forbid(unsafe_code)]
pub mod bridge;
pub mod coproc_gate;
pub mod datapath;
pub mod filter;
pub mod gate;
pub mod host;
pub mod kernels;
pub mod lean;
pub mod memmap;
pub mod plan;
pub mod program;
pub mod protocol;
pub mod qformat;
pub mod regmap;
pub mod scaled;
