//! Tests of the sensor packet protocol: CRC, encoder, streaming parser, payloads.

use proptest::prelude::*;
use proptest::test_runner::RngSeed;
use qekf_core::protocol::*;

// ---------------------------------------------------------------------------------------------
// Helpers
// ---------------------------------------------------------------------------------------------

#[derive(Clone, Debug, PartialEq, Eq)]
struct Owned {
    address: u8,
    command: u8,
    data: Vec<u8>,
}

impl Owned {
    fn frame(&self) -> Vec<u8> {
        let mut out = vec![0u8; frame_len(self.data.len())];
        let n = encode(self.address, self.command, &self.data, &mut out).unwrap();
        assert_eq!(n, out.len());
        out
    }
}

fn own(p: Packet<'_>) -> Owned {
    Owned { address: p.address, command: p.command, data: p.data.to_vec() }
}

fn stream_of(packets: &[Owned]) -> Vec<u8> {
    packets.iter().flat_map(Owned::frame).collect()
}

/// Pushes byte by byte (draining with `poll` after each packet), checking the byte-accounting
/// invariant and the integrity of every packet after every call.
fn parse_checked<const MAX: usize>(parser: &mut Parser<MAX>, bytes: &[u8]) -> Vec<Owned> {
    let mut out = Vec::new();
    fn check<const MAX: usize>(parser: &Parser<MAX>) {
        let s = parser.stats();
        assert_eq!(
            u64::from(s.bytes),
            u64::from(s.packet_bytes) + u64::from(s.garbage_bytes) + parser.buffered() as u64,
            "byte accounting: {s:?}, buffered {}",
            parser.buffered()
        );
        assert!(parser.buffered() < Parser::<MAX>::CAPACITY);
    }
    for &b in bytes {
        let mut got = parser.push(b).map(own);
        check(parser);
        while let Some(p) = got {
            assert!(p.data.len() <= MAX);
            out.push(p);
            got = parser.poll().map(own);
            check(parser);
        }
    }
    assert!(parser.poll().is_none(), "poll must be drained");
    out
}

/// A non-streaming reference for the parser's rule, over a whole stream: hunt for START; take
/// the frame there if complete and valid; else (if it can already be rejected) skip the START
/// and re-scan from the next byte. Returns packets and the stats it expects.
fn reference(stream: &[u8], max: usize) -> (Vec<Owned>, ParserStats, usize) {
    let mut s = ParserStats { bytes: stream.len() as u32, ..ParserStats::default() };
    let mut out = Vec::new();
    let mut prov: Option<(bool, usize)> = None; // (is_crc, absolute end)
    let mut pos = 0;
    fn reject(s: &mut ParserStats, pos: usize, len: usize, is_crc: bool, prov: &mut Option<(bool, usize)>) {
        if is_crc {
            s.crc_errors += 1;
        } else {
            s.bad_length += 1;
        }
        if prov.is_none_or(|(_, e)| pos >= e) {
            *prov = Some((is_crc, pos + len));
        }
        s.garbage_bytes += 1;
    }
    while pos < stream.len() {
        if stream[pos] != START {
            s.garbage_bytes += 1;
            pos += 1;
            continue;
        }
        let rest = &stream[pos..];
        if rest.len() < 4 {
            break; // incomplete header: held
        }
        let n = rest[3] as usize;
        if n > max {
            reject(&mut s, pos, 4, false, &mut prov);
            pos += 1;
            continue;
        }
        if rest.len() < n + 7 {
            break; // incomplete frame: held
        }
        if rest[n + 6] != STOP {
            reject(&mut s, pos, n + 7, false, &mut prov);
            pos += 1;
            continue;
        }
        let crc = u16::from_le_bytes([rest[n + 4], rest[n + 5]]);
        if crc16_bitwise(&rest[1..n + 4]) != crc {
            reject(&mut s, pos, n + 7, true, &mut prov);
            pos += 1;
            continue;
        }
        if let Some((is_crc, e)) = prov.take() {
            if pos < e {
                if is_crc {
                    s.crc_errors -= 1;
                } else {
                    s.bad_length -= 1;
                }
                s.truncated += 1;
            }
        }
        out.push(Owned { address: rest[1], command: rest[2], data: rest[4..4 + n].to_vec() });
        s.packets += 1;
        s.packet_bytes += (n + 7) as u32;
        pos += n + 7;
    }
    (out, s, stream.len() - pos)
}

fn arb_packet(max: usize) -> impl Strategy<Value = Owned> {
    (any::<u8>(), any::<u8>(), prop::collection::vec(any::<u8>(), 0..=max)).prop_map(|(address, command, data)| Owned { address, command, data })
}

/// Bytes biased toward the values that steer the parser: START, STOP, small lengths.
fn arb_byte() -> impl Strategy<Value = u8> {
    prop_oneof![3 => Just(START), 2 => Just(STOP), 3 => 0u8..12, 6 => any::<u8>()]
}

/// A stream of valid frames, garbage runs and corrupted frames.
fn arb_mixed_stream() -> impl Strategy<Value = Vec<u8>> {
    let piece = prop_oneof![
        3 => arb_packet(20).prop_map(|p| p.frame()),
        2 => prop::collection::vec(arb_byte(), 0..30),
        2 => (arb_packet(20), any::<prop::sample::Index>(), any::<u8>()).prop_map(|(p, i, x)| {
            let mut f = p.frame();
            let k = i.index(f.len());
            f[k] ^= x | 1;
            f
        }),
        1 => (arb_packet(20), any::<prop::sample::Index>()).prop_map(|(p, i)| {
            let f = p.frame();
            f[..i.index(f.len())].to_vec()
        }),
    ];
    prop::collection::vec(piece, 0..20).prop_map(|v| v.concat())
}

// ---------------------------------------------------------------------------------------------
// CRC and encoder
// ---------------------------------------------------------------------------------------------

#[test]
fn crc_check_value() {
    assert_eq!(crc16(b"123456789"), 0x4B37);
    assert_eq!(crc16_bitwise(b"123456789"), 0x4B37);
    assert_eq!(crc16(b""), 0xFFFF);
    // The Modbus RTU "read 10 holding registers" request 01 03 00 00 00 0A ends C5 CD on the
    // wire: low byte first.
    assert_eq!(crc16(&[0x01, 0x03, 0x00, 0x00, 0x00, 0x0A]).to_le_bytes(), [0xC5, 0xCD]);
}

#[test]
fn encode_layout() {
    let mut out = [0u8; 16];
    let n = encode(0x10, 0x01, &[0xAA, START, STOP], &mut out).unwrap();
    assert_eq!(n, 10);
    let crc = crc16(&[0x10, 0x01, 0x03, 0xAA, START, STOP]).to_le_bytes();
    assert_eq!(&out[..n], &[START, 0x10, 0x01, 0x03, 0xAA, START, STOP, crc[0], crc[1], STOP]);
    assert_eq!(out[n..], [0u8; 6], "nothing written past the frame");
    // Empty payload.
    let n = encode(0x02, 0x7E, &[], &mut out).unwrap();
    assert_eq!(n, OVERHEAD);
    assert_eq!(out[3], 0);
}

#[test]
fn encode_errors() {
    let mut out = [0u8; 300];
    assert_eq!(encode(1, 1, &[0; 256], &mut out), Err(ProtocolError::DataTooLong { len: 256 }));
    assert_eq!(encode(1, 1, &[0; 255], &mut out), Ok(262));
    let mut small = [0u8; 9];
    assert_eq!(encode(1, 1, &[9, 9, 9], &mut small), Err(ProtocolError::BufferTooSmall { needed: 10, available: 9 }));
    assert_eq!(small, [0u8; 9], "a failed encode writes nothing");
}

proptest! {
    #[test]
    fn crc_table_matches_bitwise(data in prop::collection::vec(any::<u8>(), 0..300), split in any::<prop::sample::Index>()) {
        prop_assert_eq!(crc16(&data), crc16_bitwise(&data));
        let k = split.index(data.len() + 1);
        prop_assert_eq!(crc16_update(crc16(&data[..k]), &data[k..]), crc16(&data));
    }
}

// ---------------------------------------------------------------------------------------------
// Parser: deterministic cases
// ---------------------------------------------------------------------------------------------

fn pkt(address: u8, command: u8, data: &[u8]) -> Owned {
    Owned { address, command, data: data.to_vec() }
}

#[test]
fn packet_split_across_pushes() {
    let p = pkt(0x10, 0x01, &[1, 2, 3, 4, 5]);
    let frame = p.frame();
    for split in 0..frame.len() {
        let mut parser = Parser::<16>::new();
        let mut got = Vec::new();
        parser.feed(&frame[..split], |q| got.push(own(q)));
        assert!(got.is_empty(), "no packet before the STOP byte (split {split})");
        assert_eq!(parser.buffered(), split);
        parser.feed(&frame[split..], |q| got.push(own(q)));
        assert_eq!(got, vec![p.clone()], "split {split}");
        assert_eq!(parser.buffered(), 0);
    }
    // Byte at a time: None until the last byte.
    let mut parser = Parser::<16>::new();
    for &b in &frame[..frame.len() - 1] {
        assert!(parser.push(b).is_none());
    }
    let q = parser.push(*frame.last().unwrap()).map(own);
    assert_eq!(q, Some(p));
    assert_eq!(parser.stats().packets, 1);
}

#[test]
fn start_and_stop_inside_data() {
    let packets = vec![pkt(START, START, &[START; 12]), pkt(STOP, STOP, &[STOP, START, STOP, START, 3]), pkt(0x20, 0x02, &[START, 4, 0, 0])];
    let mut parser = Parser::<32>::new();
    assert_eq!(parse_checked(&mut parser, &stream_of(&packets)), packets);
    let s = *parser.stats();
    assert_eq!((s.packets, s.rejected(), s.garbage_bytes), (3, 0, 0));
}

#[test]
fn crc_error_counts_and_next_packet_survives() {
    let a = pkt(1, 1, &[10, 20, 30, 40]);
    let b = pkt(2, 2, &[50, 60]);
    let mut fa = a.frame();
    fa[5] ^= 0x01; // a data bit
    let stream = [fa.clone(), b.frame()].concat();
    let mut parser = Parser::<16>::new();
    assert_eq!(parse_checked(&mut parser, &stream), vec![b]);
    let s = *parser.stats();
    assert_eq!((s.crc_errors, s.bad_length, s.truncated, s.packets), (1, 0, 0, 1));
    assert_eq!(s.garbage_bytes as usize, fa.len());
}

#[test]
fn wrong_stop_is_bad_length() {
    let mut f = pkt(1, 1, &[1, 2, 3]).frame();
    *f.last_mut().unwrap() = 0x00;
    let good = pkt(3, 3, &[9]);
    let mut parser = Parser::<16>::new();
    assert_eq!(parse_checked(&mut parser, &[f, good.frame()].concat()), vec![good]);
    let s = *parser.stats();
    assert_eq!((s.crc_errors, s.bad_length, s.truncated, s.packets), (0, 1, 0, 1));
}

#[test]
fn length_over_max_is_rejected_at_once() {
    let big = pkt(1, 1, &[7; 9]);
    let good = pkt(2, 2, &[1, 2, 3]);
    let mut parser = Parser::<8>::new();
    let big_frame = big.frame();
    // The rejection happens at the N_DATA byte, before the data arrives.
    for &b in &big_frame[..4] {
        assert!(parser.push(b).is_none());
    }
    assert_eq!(parser.stats().bad_length, 1);
    assert_eq!(parser.buffered(), 0, "the 3 bytes after START held no START");
    let rest = [&big_frame[4..], &good.frame()[..]].concat();
    assert_eq!(parse_checked(&mut parser, &rest), vec![good]);
    let s = *parser.stats();
    assert_eq!((s.bad_length, s.crc_errors, s.truncated, s.packets), (1, 0, 0, 1));
    assert_eq!(s.garbage_bytes as usize, big_frame.len());
}

#[test]
fn truncated_packet_then_good_packet() {
    let cut = pkt(1, 1, &[1, 2, 3, 4, 5, 6, 7, 8]).frame();
    let good = [pkt(2, 2, &[0xA0, 0xA1]), pkt(3, 3, &[])];
    let stream = [&cut[..6], &stream_of(&good)[..]].concat();
    let mut parser = Parser::<16>::new();
    assert_eq!(parse_checked(&mut parser, &stream), good.to_vec());
    let s = *parser.stats();
    assert_eq!((s.truncated, s.crc_errors, s.bad_length, s.packets), (1, 0, 0, 2));
    assert_eq!(s.garbage_bytes, 6);
}

#[test]
fn false_start_swallowing_several_packets_recovers_them_all() {
    // Garbage START with N = 40 takes the next 43 bytes as its body; the three real packets
    // inside it come back, in order, when it is rejected.
    let good = vec![pkt(1, 1, &[1]), pkt(2, 2, &[2, 2]), pkt(3, 3, &[3, 3, 3]), pkt(4, 4, &[0; 30])];
    let stream = [&[0x55, START, 0x10, 0x01, 40][..], &stream_of(&good)].concat();
    let mut parser = Parser::<64>::new();
    let mut first = Vec::new();
    let mut via_feed = Vec::new();
    // With push alone, later packets of one re-scan wait for poll.
    let mut p2 = Parser::<64>::new();
    for &b in &stream {
        if let Some(p) = p2.push(b) {
            first.push(own(p));
        }
    }
    while let Some(p) = p2.poll() {
        first.push(own(p));
    }
    parser.feed(&stream, |p| via_feed.push(own(p)));
    assert_eq!(via_feed, good);
    assert_eq!(first, good);
    let s = *parser.stats();
    assert_eq!((s.packets, s.truncated, s.crc_errors, s.bad_length), (4, 1, 0, 0));
    assert_eq!(s.garbage_bytes, 5, "0x55, the false START and its 3 header bytes");
}

#[test]
fn garbage_without_start_is_counted_exactly() {
    let good = vec![pkt(9, 9, &[1, 2]), pkt(8, 8, &[3])];
    let garbage: Vec<u8> = (0u8..=255).filter(|&b| b != START).collect();
    let stream = [&garbage[..], &stream_of(&good[..1]), &garbage[..], &stream_of(&good[1..])].concat();
    let mut parser = Parser::<8>::new();
    assert_eq!(parse_checked(&mut parser, &stream), good);
    let s = *parser.stats();
    assert_eq!(s.garbage_bytes as usize, 2 * garbage.len());
    assert_eq!(s.rejected(), 0);
}

#[test]
fn reset_discards_partial_frame() {
    let f = pkt(1, 1, &[1, 2, 3]).frame();
    let mut parser = Parser::<8>::new();
    parser.feed(&f[..5], |_| panic!("no packet"));
    parser.reset();
    assert_eq!(parser.buffered(), 0);
    assert_eq!(parser.stats().garbage_bytes, 5);
    let mut n = 0;
    parser.feed(&f, |_| n += 1);
    assert_eq!(n, 1);
}

#[test]
fn zero_capacity_parser() {
    let mut parser = Parser::<0>::new();
    let stream = [pkt(1, 2, &[]).frame(), pkt(1, 2, &[5]).frame(), pkt(3, 4, &[]).frame()].concat();
    assert_eq!(parse_checked(&mut parser, &stream), vec![pkt(1, 2, &[]), pkt(3, 4, &[])]);
    assert_eq!(parser.stats().bad_length, 1);
}

// ---------------------------------------------------------------------------------------------
// Parser: properties
// ---------------------------------------------------------------------------------------------

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn round_trip_random_packets(packets in prop::collection::vec(arb_packet(64), 0..12)) {
        let stream = stream_of(&packets);
        let mut parser = Parser::<64>::new();
        prop_assert_eq!(parse_checked(&mut parser, &stream), packets.clone());
        let s = *parser.stats();
        prop_assert_eq!(s.packets as usize, packets.len());
        prop_assert_eq!(s.packet_bytes as usize, stream.len());
        prop_assert_eq!((s.rejected(), s.garbage_bytes, parser.buffered()), (0, 0, 0));
    }

    #[test]
    fn round_trip_full_size(packets in prop::collection::vec(arb_packet(255), 1..4)) {
        let mut parser = Parser::<255>::new();
        prop_assert_eq!(parse_checked(&mut parser, &stream_of(&packets)), packets);
    }

    #[test]
    fn chunking_does_not_matter(stream in arb_mixed_stream(), cuts in prop::collection::vec(any::<prop::sample::Index>(), 0..8)) {
        let mut whole = Parser::<24>::new();
        let expect = parse_checked(&mut whole, &stream);
        let mut at: Vec<usize> = cuts.iter().map(|i| i.index(stream.len() + 1)).collect();
        at.push(0);
        at.push(stream.len());
        at.sort_unstable();
        let mut chunked = Parser::<24>::new();
        let mut got = Vec::new();
        for w in at.windows(2) {
            chunked.feed(&stream[w[0]..w[1]], |p| got.push(own(p)));
        }
        prop_assert_eq!(got, expect);
        prop_assert_eq!(chunked.stats(), whole.stats());
    }

    /// Fuzz: any bytes, never a panic, every byte accounted for, and exactly the behaviour of
    /// the non-streaming reference (packets, every counter, bytes held).
    #[test]
    fn arbitrary_bytes_match_reference(stream in prop::collection::vec(arb_byte(), 0..800)) {
        let mut p8 = Parser::<8>::new();
        let got = parse_checked(&mut p8, &stream);
        let (expect, stats, held) = reference(&stream, 8);
        prop_assert_eq!(got, expect);
        prop_assert_eq!(*p8.stats(), stats);
        prop_assert_eq!(p8.buffered(), held);
    }

    #[test]
    fn mixed_streams_match_reference(stream in arb_mixed_stream()) {
        let mut p = Parser::<24>::new();
        let got = parse_checked(&mut p, &stream);
        let (expect, stats, held) = reference(&stream, 24);
        prop_assert_eq!(got, expect);
        prop_assert_eq!(*p.stats(), stats);
        prop_assert_eq!(p.buffered(), held);
        // A small parser on the same bytes: still consistent.
        let mut p3 = Parser::<3>::new();
        let got3 = parse_checked(&mut p3, &stream);
        let (expect3, stats3, held3) = reference(&stream, 3);
        prop_assert_eq!(got3, expect3);
        prop_assert_eq!(*p3.stats(), stats3);
        prop_assert_eq!(p3.buffered(), held3);
    }

    #[test]
    fn uniform_bytes_never_panic(stream in prop::collection::vec(any::<u8>(), 0..2000)) {
        let mut p = Parser::<255>::new();
        let _ = parse_checked(&mut p, &stream);
        let mut p0 = Parser::<0>::new();
        let _ = parse_checked(&mut p0, &stream);
    }
}

#[derive(Clone, Debug)]
enum Corruption {
    Flip { at: prop::sample::Index, mask: u8 },
    Drop { at: prop::sample::Index },
    Insert { at: prop::sample::Index, byte: u8 },
}

fn arb_corruption() -> impl Strategy<Value = Corruption> {
    prop_oneof![
        (any::<prop::sample::Index>(), 1u8..=255).prop_map(|(at, mask)| Corruption::Flip { at, mask }),
        any::<prop::sample::Index>().prop_map(|at| Corruption::Drop { at }),
        (any::<prop::sample::Index>(), arb_byte()).prop_map(|(at, byte)| Corruption::Insert { at, byte }),
    ]
}

proptest! {
    // A corrupted frame is accepted (wrongly) or makes a false frame accepted with probability
    // about 2^-24 per try; a fixed seed makes the run reproducible.
    #![proptest_config(ProptestConfig { cases: 2000, rng_seed: RngSeed::Fixed(0x7E7F_4B37), ..ProptestConfig::default() })]

    /// One frame of a valid stream is corrupted (a byte flipped, dropped, or inserted inside
    /// it): that frame is not delivered (unless the corruption left it intact: a doubled START
    /// or STOP), the damage shows in the stats, and every other packet comes through.
    #[test]
    fn corruption_is_detected_and_recovered(
        packets in prop::collection::vec(arb_packet(32), 1..8),
        victim in any::<prop::sample::Index>(),
        c in arb_corruption(),
    ) {
        let v = victim.index(packets.len());
        let mut frames: Vec<Vec<u8>> = packets.iter().map(Owned::frame).collect();
        let f = &mut frames[v];
        let (intact_possible, what) = match c {
            Corruption::Flip { at, mask } => { let k = at.index(f.len()); f[k] ^= mask; (false, k) }
            Corruption::Drop { at } => { let k = at.index(f.len()); f.remove(k); (false, k) }
            Corruption::Insert { at, byte } => {
                // Inside the frame: after START, before or at STOP.
                let k = 1 + at.index(f.len() - 1);
                f.insert(k, byte);
                // Intact only if the byte is a second START right after START (the first
                // then reads as garbage) or a second STOP right before STOP.
                ((k == 1 && byte == START) || (k == f.len() - 2 && byte == STOP), k)
            }
        };
        // Filler after the stream, so that a frame still open at the end (a false START
        // waiting for its STOP position) is resolved: it is all garbage in the end.
        let filler = frame_len(32);
        let stream = [frames.concat(), vec![0u8; filler]].concat();
        let mut parser = Parser::<32>::new();
        let got = parse_checked(&mut parser, &stream);
        let s = *parser.stats();
        prop_assert_eq!(parser.buffered(), 0);
        let mut others = packets.clone();
        others.remove(v);
        if got.len() == packets.len() {
            prop_assert!(intact_possible, "corrupted frame {} accepted (at {})", v, what);
            prop_assert_eq!(&got, &packets);
            prop_assert!(s.garbage_bytes as usize > filler);
        } else {
            prop_assert_eq!(&got, &others, "victim {} at {}", v, what);
            // Detected: a rejected frame, or a START lost (the frame's bytes were garbage).
            prop_assert!(s.rejected() > 0 || s.garbage_bytes as usize > filler, "{:?}", s);
        }
    }

    /// Garbage (START bytes included) before, between and after valid packets loses none.
    #[test]
    fn garbage_between_packets_loses_nothing(
        packets in prop::collection::vec(arb_packet(32), 1..6),
        gaps in prop::collection::vec(prop::collection::vec(arb_byte(), 0..40), 6),
    ) {
        let mut stream = Vec::new();
        for (p, g) in packets.iter().zip(gaps.iter()) {
            stream.extend_from_slice(g);
            stream.extend_from_slice(&p.frame());
        }
        // Enough trailing bytes to flush any false frame opened by the last gap.
        stream.extend(std::iter::repeat_n(0u8, frame_len(32)));
        let mut parser = Parser::<32>::new();
        let got = parse_checked(&mut parser, &stream);
        prop_assert_eq!(got, packets);
    }
}

// ---------------------------------------------------------------------------------------------
// Payloads
// ---------------------------------------------------------------------------------------------

#[test]
fn imu_layout_and_scale() {
    let s = ImuSample { gyro: [356, -1, i16::MIN], acc: [55, 0x1234, i16::MAX] };
    let b = s.to_bytes();
    assert_eq!(&b[..4], &[0x64, 0x01, 0xFF, 0xFF]);
    assert_eq!(&b[8..10], &[0x34, 0x12]);
    assert_eq!(ImuSample::from_bytes(&b), Ok(s));
    let k = ImuScale::LSM6DS3H;
    assert_eq!(k, ImuScale { gyro_lsb_dps: 0.00875, acc_lsb_mg: 0.061 });
    let g = s.gyro_rad_s(&k);
    assert!((g[0] - 356.0 * 0.00875 * std::f64::consts::PI / 180.0).abs() < 1e-15);
    let a = s.acc_m_s2(&k);
    assert!((a[0] - 55.0 * 0.061e-3 * 9.80665).abs() < 1e-15);
}

#[test]
fn payload_validation() {
    assert_eq!(ImuSample::from_bytes(&[0; 11]), Err(ProtocolError::WrongLength { expected: 12, found: 11 }));
    assert_eq!(ImuSample::from_bytes(&[0; 13]), Err(ProtocolError::WrongLength { expected: 12, found: 13 }));
    assert_eq!(MarkerSet::from_bytes(&[0; 12]), Err(ProtocolError::WrongLength { expected: 16, found: 12 }));
    let data = [0u8; 16];
    let p = Packet { address: address::CAMERA, command: command::MARKER_SET, data: &data };
    assert!(MarkerSet::from_packet(&p).is_ok());
    assert_eq!(ImuSample::from_packet(&p), Err(ProtocolError::WrongCommand { expected: command::IMU_SAMPLE, found: command::MARKER_SET }));
    let q = Packet { command: 0x55, ..p };
    assert_eq!(q.sensor(), Err(ProtocolError::UnknownCommand { command: 0x55 }));
    assert!(matches!(p.sensor(), Ok(SensorPayload::Markers(_))));
    let k = ImuScale::LSM6DS3H;
    let big = 33000.0 * k.gyro_rad_s_per_lsb();
    assert_eq!(ImuSample::from_physical([big, 0.0, 0.0], [0.0; 3], &k), Err(ProtocolError::OutOfRange));
    assert_eq!(ImuSample::from_physical([0.0; 3], [f64::NAN, 0.0, 0.0], &k), Err(ProtocolError::OutOfRange));
    assert_eq!(MarkerSet::from_pixels([[65535.0, 0.0]; 4]), Err(ProtocolError::OutOfRange));
}

#[test]
fn markers_not_seen() {
    let m = MarkerSet::from_pixels([[183.0, 237.0], [-1.0, -1.0], [474.4, 236.6], [0.0, -1.0]]).unwrap();
    assert_eq!(m.uv, [[183, 237], [0xFFFF, 0xFFFF], [474, 237], [0, 0xFFFF]]);
    assert_eq!([m.seen(0), m.seen(1), m.seen(2), m.seen(3), m.seen(4)], [true, false, true, false, false]);
    assert_eq!(m.to_pixels()[1], [-1.0, -1.0]);
    assert_eq!(m.to_pixels()[3], [0.0, -1.0]);
    assert_eq!(MarkerSet::from_bytes(&m.to_bytes()), Ok(m));
    assert_eq!(&m.to_bytes()[..4], &[183, 0, 237, 0]);
}

proptest! {
    #[test]
    fn imu_round_trips(gyro in any::<[i16; 3]>(), acc in any::<[i16; 3]>()) {
        let s = ImuSample { gyro, acc };
        prop_assert_eq!(ImuSample::from_bytes(&s.to_bytes()), Ok(s));
        let k = ImuScale::LSM6DS3H;
        prop_assert_eq!(ImuSample::from_physical(s.gyro_rad_s(&k), s.acc_m_s2(&k), &k), Ok(s));
        let mut wire = [0u8; 19];
        let n = s.encode(address::IMU, &mut wire).unwrap();
        let mut parser = Parser::<16>::new();
        parser.feed(&wire[..n], |p| {
            assert_eq!(p.address, address::IMU);
            assert_eq!(p.sensor(), Ok(SensorPayload::Imu(s)));
        });
        prop_assert_eq!(parser.stats().packets, 1);
    }

    #[test]
    fn markers_round_trip(uv in any::<[[u16; 2]; 4]>()) {
        let m = MarkerSet { uv };
        prop_assert_eq!(MarkerSet::from_bytes(&m.to_bytes()), Ok(m));
        prop_assert_eq!(MarkerSet::from_pixels(m.to_pixels()), Ok(m));
    }
}

/// The real trace quantises exactly to LSM6DS3H counts with these scale factors (it was
/// decoded from raw samples), so a packet round trip reproduces it to rounding error.
#[test]
fn trace_csv_is_exact_in_counts() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/stewart/trace.csv");
    let text = std::fs::read_to_string(path).expect("trace.csv");
    let k = ImuScale::LSM6DS3H;
    let mut rows = 0;
    for line in text.lines().skip(1).filter(|l| !l.trim().is_empty()) {
        let f: Vec<f64> = line.split(',').map(|x| x.trim().parse().expect("number")).collect();
        assert_eq!(f.len(), 15);
        let (g, a) = ([f[1], f[2], f[3]], [f[4], f[5], f[6]]);
        let s = ImuSample::from_physical(g, a, &k).unwrap();
        for i in 0..3 {
            let cg = g[i] / k.gyro_rad_s_per_lsb();
            let ca = a[i] / k.acc_m_s2_per_lsb();
            assert!((cg - f64::from(s.gyro[i])).abs() < 1e-6, "gyro count {cg}");
            assert!((ca - f64::from(s.acc[i])).abs() < 1e-6, "acc count {ca}");
            assert!((s.gyro_rad_s(&k)[i] - g[i]).abs() < 1e-12);
            assert!((s.acc_m_s2(&k)[i] - a[i]).abs() < 1e-12);
        }
        let px = [[f[7], f[8]], [f[9], f[10]], [f[11], f[12]], [f[13], f[14]]];
        let m = MarkerSet::from_pixels(px).unwrap();
        assert_eq!(m.to_pixels(), px);
        rows += 1;
    }
    assert_eq!(rows, 255);
}

/// A doubled START or a doubled STOP leaves a packet intact (one garbage byte); a doubled
/// byte anywhere else corrupts it, and the next packet still comes through.
#[test]
fn doubled_bytes() {
    let p = pkt(0x10, 0x01, &[1, 2, 3]);
    let next = pkt(0x20, 0x02, &[4]);
    let f = p.frame();
    for k in 0..f.len() {
        let mut g = f.clone();
        g.insert(k, f[k]);
        let mut parser = Parser::<16>::new();
        let got = parse_checked(&mut parser, &[g, next.frame(), vec![0; 23]].concat());
        let intact = k == 0 || k == f.len() - 1;
        if intact {
            assert_eq!(got, vec![p.clone(), next.clone()], "doubled byte {k}");
        } else {
            assert_eq!(got, vec![next.clone()], "doubled byte {k}");
            assert!(parser.stats().rejected() > 0);
        }
    }
}
