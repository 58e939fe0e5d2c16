//! qekf: a quaternion EKF for a 6-DOF Stewart platform whose hot spots run on an FPGA
//! coprocessor. The crate reads as the data path: data loaders, the f64 reference EKF, the
//! bit-accurate Q-format model, the hardware, simulation; the `no_std` pieces shared with the
//! driver and firmware live in `qekf-core`.

pub mod cli;
pub mod codegen;
pub mod cosim;
pub mod ekf;
pub mod envelope;
pub mod error;
pub mod evaluate;
pub mod hw;
pub mod m3;
pub mod output;
pub mod platform;
pub mod qmodel;
pub mod setup;
pub mod simulate;
pub mod sweep;
pub mod synth;
pub mod trace;

pub use qekf_core;

/// Number of filter states: q(4) omega(3) alpha(3) p(3) v(3) a(3) b_gyro(3) b_acc(3).
pub const N_STATE: usize = 25;
/// Number of measurements with the camera: gyro(3) acc(3) four markers x (u, v).
pub const N_MEAS: usize = 14;
