//! Build script of the firmware:
//! - puts `memory.x` (the MPS2 AN385 memory map) on the linker search path for cortex-m-rt;
//! - encodes `../data/stewart/trace.csv` with the qekf-core protocol encoder into
//!   `$OUT_DIR/trace_packets.bin` (the firmware's embedded RS-485 stream), and writes
//!   `$OUT_DIR/trace_expected.rs`, the raw values each sample must decode to;
//! - reads the constants of `../data/stewart/setup.toml` into `$OUT_DIR/setup_generated.rs`
//!   (`SETUP: qekf_core::host::SetupF64` and `X0`), the f64 values exactly as the root crate's
//!   loader parses them (Rust's correctly rounded `str::parse`), so that the firmware's
//!   `HostConfig::from_f64` gets the same words as the host's (`tests/firmware_filter.rs`).
//!
//! Per sample k, in order: an IMU packet (address IMU, command IMU_SAMPLE) unless one of the
//! six IMU fields is empty (lost), then always a marker packet (address CAMERA, command
//! MARKER_SET), whose "-1" (or empty) coordinates become 0xFFFF. The marker packet closes
//! the sample.

use qekf_core::protocol::{address, frame_len, ImuSample, ImuScale, MarkerSet};
use std::{env, fmt::Write as _, fs, path::PathBuf};

/// Inputs, each overridable by an environment variable (`qekf cosim` builds the firmware for
/// the trace and word length it is asked for): `QEKF_FIRMWARE_TRACE`, `QEKF_FIRMWARE_SETUP`,
/// `QEKF_FIRMWARE_PLAN` (a file written by `qekf plan --emit-rust`), and `QEKF_FIRMWARE_GATE`
/// (`on`, the default, or `off`).
const TRACE_DEFAULT: &str = "../data/stewart/trace.csv";
const SETUP_DEFAULT: &str = "../data/stewart/setup.toml";
const PLAN_DEFAULT: &str = "src/plan_generated.rs";

fn input(var: &str, default: &'static str) -> &'static str {
    println!("cargo:rerun-if-env-changed={var}");
    match env::var(var) {
        // A build script runs once: leaking the path is fine.
        Ok(v) if !v.is_empty() => Box::leak(v.into_boxed_str()),
        _ => default,
    }
}

static SETUP_PATH: std::sync::OnceLock<&'static str> = std::sync::OnceLock::new();

/// The setup file (for messages).
fn setup_path() -> &'static str {
    SETUP_PATH.get().copied().unwrap_or(SETUP_DEFAULT)
}
const HEADER: &str = "k,gyro_x,gyro_y,gyro_z,acc_x,acc_y,acc_z,m1_u,m1_v,m2_u,m2_v,m3_u,m3_v,m4_u,m4_v";

fn main() {
    let (trace, setup, plan) =
        (input("QEKF_FIRMWARE_TRACE", TRACE_DEFAULT), input("QEKF_FIRMWARE_SETUP", SETUP_DEFAULT), input("QEKF_FIRMWARE_PLAN", PLAN_DEFAULT));
    SETUP_PATH.set(setup).expect("set once");
    #[allow(non_snake_case)]
    let (TRACE, SETUP) = (trace, setup);
    let out = PathBuf::from(env::var_os("OUT_DIR").expect("OUT_DIR"));
    println!("cargo:rerun-if-changed={plan}");
    fs::copy(plan, out.join("plan.rs")).unwrap_or_else(|e| panic!("copy {plan}: {e}"));
    fs::copy("memory.x", out.join("memory.x")).expect("copy memory.x");
    println!("cargo:rustc-link-search={}", out.display());
    println!("cargo:rerun-if-changed=memory.x");
    println!("cargo:rerun-if-changed={TRACE}");
    println!("cargo:rerun-if-changed={SETUP}");
    fs::write(out.join("setup_generated.rs"), setup_source()).expect("write setup_generated.rs");
    println!("cargo:rerun-if-changed=build.rs");

    let text = fs::read_to_string(TRACE).unwrap_or_else(|e| panic!("reading {TRACE}: {e}"));
    let mut lines = text.lines();
    let header = lines.next().map(str::trim).unwrap_or("");
    assert_eq!(header, HEADER, "{TRACE}: unexpected header");

    let scale = ImuScale::LSM6DS3H;
    let mut stream = Vec::new();
    let mut expected = String::new();
    let (mut samples, mut packets) = (0usize, 0usize);
    for (i, line) in lines.enumerate() {
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        let lineno = i + 2;
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        assert_eq!(fields.len(), 15, "{TRACE}:{lineno}: expected 15 fields");
        let num = |s: &str| -> f64 { s.parse().unwrap_or_else(|e| panic!("{TRACE}:{lineno}: bad number {s:?}: {e}")) };
        let k: u32 = fields[0].parse().unwrap_or_else(|e| panic!("{TRACE}:{lineno}: bad k: {e}"));

        let imu = if fields[1..7].iter().any(|f| f.is_empty()) {
            None
        } else {
            let v: Vec<f64> = fields[1..7].iter().map(|f| num(f)).collect();
            let s = ImuSample::from_physical([v[0], v[1], v[2]], [v[3], v[4], v[5]], &scale)
                .unwrap_or_else(|e| panic!("{TRACE}:{lineno}: IMU sample: {e}"));
            Some(s)
        };
        let mut px = [[-1.0f64; 2]; 4];
        for (j, f) in fields[7..15].iter().enumerate() {
            px[j / 2][j % 2] = if f.is_empty() { -1.0 } else { num(f) };
        }
        let markers = MarkerSet::from_pixels(px).unwrap_or_else(|e| panic!("{TRACE}:{lineno}: markers: {e}"));

        let mut buf = [0u8; frame_len(MarkerSet::LEN)];
        if let Some(s) = &imu {
            let n = s.encode(address::IMU, &mut buf).expect("encode IMU");
            stream.extend_from_slice(&buf[..n]);
            packets += 1;
        }
        let n = markers.encode(address::CAMERA, &mut buf).expect("encode markers");
        stream.extend_from_slice(&buf[..n]);
        packets += 1;

        let imu_src = match imu {
            Some(s) => format!("Some(ImuSample {{ gyro: {:?}, acc: {:?} }})", s.gyro, s.acc),
            None => "None".to_string(),
        };
        writeln!(expected, "    Expected {{ k: {k}, imu: {imu_src}, markers: MarkerSet {{ uv: {:?} }} }},", markers.uv).unwrap();
        samples += 1;
    }

    fs::write(out.join("trace_packets.bin"), &stream).expect("write trace_packets.bin");
    let src = format!(
        "// Generated by build.rs from {TRACE}.\n\
         const SAMPLES: usize = {samples};\n\
         const PACKETS: usize = {packets};\n\
         static EXPECTED: [Expected; SAMPLES] = [\n{expected}];\n"
    );
    fs::write(out.join("trace_expected.rs"), src).expect("write trace_expected.rs");
}

/// A value of the TOML subset `setup.toml` uses: numbers and (nested, multi-line) arrays.
#[derive(Debug)]
enum Value {
    Num(f64),
    Arr(Vec<Value>),
}

impl Value {
    fn num(&self, key: &str) -> f64 {
        #[allow(non_snake_case)]
        let SETUP = setup_path();
        match self {
            Value::Num(v) => *v,
            Value::Arr(_) => panic!("{SETUP}: {key}: expected a number"),
        }
    }
    fn vec<const N: usize>(&self, key: &str) -> [f64; N] {
        match self {
            Value::Arr(a) if a.len() == N => std::array::from_fn(|i| a[i].num(key)),
            _ => panic!("{}: {key}: expected {N} numbers", setup_path()),
        }
    }
    fn mat<const R: usize, const C: usize>(&self, key: &str) -> [[f64; C]; R] {
        match self {
            Value::Arr(a) if a.len() == R => std::array::from_fn(|i| a[i].vec::<C>(key)),
            _ => panic!("{}: {key}: expected {R} rows of {C}", setup_path()),
        }
    }
}

/// `section.key -> value` of `setup.toml`: `[section]` headers, `key = value` lines, `#`
/// comments (the file has no strings), arrays across lines. Anything else panics.
fn parse_setup(text: &str) -> Vec<(String, Value)> {
    let clean: String = text.lines().map(|l| l.split('#').next().unwrap_or("")).collect::<Vec<_>>().join("\n");
    let b = clean.as_bytes();
    let mut i = 0;
    let skip_ws = |i: &mut usize| {
        while *i < b.len() && (b[*i] as char).is_whitespace() {
            *i += 1;
        }
    };
    fn value(b: &[u8], i: &mut usize) -> Value {
        #[allow(non_snake_case)]
        let SETUP = setup_path();
        while (b[*i] as char).is_whitespace() {
            *i += 1;
        }
        if b[*i] == b'[' {
            *i += 1;
            let mut items = Vec::new();
            loop {
                while (b[*i] as char).is_whitespace() || b[*i] == b',' {
                    *i += 1;
                }
                if b[*i] == b']' {
                    *i += 1;
                    return Value::Arr(items);
                }
                items.push(value(b, i));
            }
        }
        let start = *i;
        while *i < b.len() && !matches!(b[*i], b',' | b']') && !(b[*i] as char).is_whitespace() {
            *i += 1;
        }
        let s = std::str::from_utf8(&b[start..*i]).unwrap();
        Value::Num(s.replace('_', "").parse().unwrap_or_else(|e| panic!("{SETUP}: bad number {s:?}: {e}")))
    }
    let (mut section, mut out) = (String::new(), Vec::new());
    loop {
        skip_ws(&mut i);
        if i >= b.len() {
            return out;
        }
        if b[i] == b'[' {
            let end = clean[i..].find(']').map(|e| i + e).expect("section header");
            section = clean[i + 1..end].trim().to_string();
            i = end + 1;
            continue;
        }
        let eq = clean[i..].find('=').map(|e| i + e).expect("key = value");
        let key = clean[i..eq].trim().to_string();
        i = eq + 1;
        out.push((format!("{section}.{key}"), value(b, &mut i)));
    }
}

/// `const SETUP: SetupF64`, `const X0: [f64; 25]` and `const GATE: Option<Thresholds>` (the
/// optional `[gate]` section, each key defaulting to `qekf_core::gate::DEFAULT_THRESHOLDS`;
/// `None` when `QEKF_FIRMWARE_GATE=off`) from `setup.toml`.
fn setup_source() -> String {
    #[allow(non_snake_case)]
    let SETUP = setup_path();
    let text = fs::read_to_string(SETUP).unwrap_or_else(|e| panic!("reading {SETUP}: {e}"));
    let kv = parse_setup(&text);
    let get = |key: &str| kv.iter().find(|(k, _)| k == key).map(|(_, v)| v).unwrap_or_else(|| panic!("{SETUP}: no {key}"));
    let qx_value = get("filter.qx_diag_value").num("qx_diag_value");
    let qx_count = get("filter.qx_diag_count").num("qx_diag_count");
    assert!((0.0..=25.0).contains(&qx_count) && qx_count.fract() == 0.0, "{SETUP}: qx_diag_count");
    let qx: [f64; 25] = std::array::from_fn(|i| if (i as f64) < qx_count { qx_value } else { 0.0 });
    let gate = |key: &str, field: &str| match kv.iter().find(|(k, _)| k == key) {
        Some((_, v)) => format!("{:?}", v.num(key)),
        None => format!("qekf_core::gate::DEFAULT_THRESHOLDS.{field}"),
    };
    // `QEKF_FIRMWARE_GATE=off` builds the published filter, without the gate.
    let gate_on = input("QEKF_FIRMWARE_GATE", "on");
    assert!(gate_on == "on" || gate_on == "off", "QEKF_FIRMWARE_GATE={gate_on}: on or off");
    let gate_src = format!(
        "const GATE: Option<qekf_core::gate::Thresholds> = {};\n",
        if gate_on == "on" {
            format!(
                "Some(qekf_core::gate::Thresholds {{ gyro: {}, acc: {}, marker: {} }})",
                gate("gate.gyro", "gyro"),
                gate("gate.acc", "acc"),
                gate("gate.marker", "marker")
            )
        } else {
            "None".to_string()
        }
    );
    gate_src
        + &format!(
            "// Generated by build.rs from {SETUP}.\n\
         const SETUP: SetupF64 = SetupF64 {{\n    ts: {:?},\n    gravity: {:?},\n    r_imu: {:?},\n    o_imu: {:?},\n    \
         k_int: {:?},\n    r_cam: {:?},\n    markers: {:?},\n    qx_diag: {:?},\n    qz_diag: {:?},\n}};\n\
         const X0: [f64; 25] = {:?};\n",
            get("filter.ts").num("ts"),
            get("filter.gravity").vec::<3>("gravity"),
            get("imu.r_imu").mat::<3, 3>("r_imu"),
            get("imu.o_imu").vec::<3>("o_imu"),
            get("camera.k_int").mat::<3, 3>("k_int"),
            get("camera.r_cam").mat::<3, 3>("r_cam"),
            get("markers.positions").mat::<4, 3>("positions"),
            qx,
            get("filter.qz_diag").vec::<14>("qz_diag"),
            get("filter.x0").vec::<25>("x0"),
        )
}
