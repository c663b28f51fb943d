use super::*;
use proptest::prelude::*;

fn cfg(framing: Framing) -> ModbusConfig {
    ModbusConfig {
        framing,
        ..Default::default()
    }
}

fn rtu(unit: u8, pdu: &[u8]) -> Vec<u8> {
    let mut v = Vec::new();
    encode_adu(Framing::Rtu, 0, unit, pdu, &mut v);
    v
}

fn tcp(t: u16, unit: u8, pdu: &[u8]) -> Vec<u8> {
    let mut v = Vec::new();
    encode_adu(Framing::Tcp, t, unit, pdu, &mut v);
    v
}

#[test]
fn the_crc_is_modbus_s() {
    assert_eq!(crc16(b"123456789"), 0x4B37);
    // The serial line specification's kind of example: read 10 holding registers of unit 1.
    assert_eq!(
        rtu(1, &[0x03, 0, 0, 0, 0x0A]),
        [0x01, 0x03, 0, 0, 0, 0x0A, 0xC5, 0xCD]
    );
}

#[test]
fn mbap_says_where_each_adu_ends_across_any_split() {
    let mut bytes = tcp(7, 1, &[0x03, 0, 0, 0, 2]);
    bytes.extend(tcp(8, 1, &[0x04, 0, 1, 0, 3]));
    assert_eq!(&bytes[..7], &[0, 7, 0, 0, 0, 6, 1]);
    for cut in 0..bytes.len() {
        let mut f = TcpFramer::default();
        let mut got = vec![];
        f.push(&bytes[..cut], |a| got.push(a));
        f.push(&bytes[cut..], |a| got.push(a));
        assert_eq!(got.len(), 2, "cut at {cut}");
        assert_eq!((got[0].transaction, got[1].transaction), (7, 8));
        assert_eq!(got[1].pdu, [0x04, 0, 1, 0, 3]);
        assert_eq!(f.buffered(), 0);
    }
}

#[test]
fn a_header_no_adu_has_drops_the_buffer_and_is_counted() {
    let mut f = TcpFramer::default();
    let mut n = 0;
    // Protocol id 1, then a length of 300: both refused.
    f.push(&[0, 1, 0, 1, 0, 6, 1, 3, 0, 0, 0, 1], |_| n += 1);
    f.push(&[0, 1, 0, 0, 0x01, 0x2C, 1], |_| n += 1);
    assert_eq!((n, f.counters.bad_headers), (0, 2));
    f.push(&tcp(1, 1, &[0x03, 0, 0, 0, 1]), |_| n += 1);
    assert_eq!(n, 1, "the next good ADU is taken");
}

#[test]
fn rtu_frames_end_at_their_length_or_at_a_silence() {
    let c = cfg(Framing::Rtu);
    let t35 = c.t35_s();
    assert!((t35 - 3.5 * 11.0 / 19_200.0).abs() < 1e-12);
    // Two requests in one chunk (a pty's read): both found by their lengths.
    let mut two = rtu(1, &[0x03, 0, 0, 0, 2]);
    let w = rtu(1, &[0x10, 0, 0, 0, 2, 4, 0, 1, 0, 2]);
    two.extend(&w);
    let mut f = RtuFramer::new(RtuReads::Requests, t35);
    let mut got = vec![];
    f.push(&two, 0.0, |a| got.push(a));
    assert_eq!(got.len(), 2);
    assert_eq!(got[1].pdu, [0x10, 0, 0, 0, 2, 4, 0, 1, 0, 2]);
    // A function whose length is unknown ends at 3.5 characters of silence.
    let odd = rtu(1, &[0x2B, 0x0E, 1, 0]);
    let mut f = RtuFramer::new(RtuReads::Requests, t35);
    got.clear();
    f.push(&odd, 1.0, |a| got.push(a));
    assert!(got.is_empty());
    f.poll(1.0 + t35 / 2.0, |a| got.push(a));
    assert!(got.is_empty(), "not yet silent");
    assert_eq!(f.silence_due_s(), Some(1.0 + t35));
    f.poll(1.0 + 2.0 * t35, |a| got.push(a));
    assert_eq!(got.len(), 1);
    assert_eq!(got[0].pdu, [0x2B, 0x0E, 1, 0]);
    // Bytes after a silence start a new frame: a torn frame's start is dropped, counted.
    let r = rtu(1, &[0x03, 0, 0, 0, 2]);
    let mut f = RtuFramer::new(RtuReads::Requests, t35);
    got.clear();
    f.push(&r[..3], 2.0, |a| got.push(a));
    f.push(&r, 2.0 + 10.0 * t35, |a| got.push(a));
    assert_eq!(got.len(), 1);
    assert_eq!(f.counters.bad_crc, 1);
}

#[test]
fn a_bad_crc_is_dropped_and_the_next_frame_still_found() {
    let mut bad = rtu(1, &[0x03, 0, 0, 0, 2]);
    bad[7] ^= 0xFF;
    let good = rtu(1, &[0x04, 0, 0, 0, 13]);
    let mut f = RtuFramer::new(RtuReads::Requests, 0.002);
    let mut got = vec![];
    f.push(&[bad.clone(), good].concat(), 0.0, |a| got.push(a));
    assert_eq!(got.len(), 1);
    assert_eq!(got[0].pdu[0], 0x04);
    assert!(f.counters.bad_crc >= 1);
}

#[test]
fn requests_beyond_the_specs_quantities_are_exception_3_and_unknown_functions_1() {
    let read = |n: u16| [&[0x03u8, 0, 0][..], &n.to_be_bytes()].concat();
    assert!(Request::decode(&read(125)).is_ok());
    assert_eq!(
        Request::decode(&read(126)),
        Err((0x03, Exception::IllegalDataValue))
    );
    assert_eq!(
        Request::decode(&read(0)),
        Err((0x03, Exception::IllegalDataValue))
    );
    let write = |n: u16| {
        let mut p = vec![0x10, 0, 0];
        p.extend(n.to_be_bytes());
        p.push((2 * n) as u8);
        p.extend(std::iter::repeat_n(0, 2 * usize::from(n)));
        p
    };
    assert!(Request::decode(&write(123)).is_ok());
    assert_eq!(
        Request::decode(&write(124)),
        Err((0x10, Exception::IllegalDataValue))
    );
    // A byte count that disagrees with the quantity.
    let mut w = write(2);
    w[5] = 3;
    assert_eq!(
        Request::decode(&w),
        Err((0x10, Exception::IllegalDataValue))
    );
    assert_eq!(
        Request::decode(&[0x05, 0, 1, 0xFF, 0]),
        Err((0x05, Exception::IllegalFunction))
    );
    assert_eq!(Request::decode(&[]), Err((0, Exception::IllegalFunction)));
    // The encoder never writes more than the spec allows.
    let mut p = vec![];
    Request::WriteMultiple {
        address: 0,
        values: vec![1; 500],
    }
    .encode_into(&mut p);
    assert_eq!(p.len(), 6 + 2 * 123);
    assert!(p.len() <= MAX_PDU);
}

fn server(framing: Framing) -> ModbusServer {
    ModbusServer::new(&cfg(framing), 20_000.0)
}

fn ask(s: &mut ModbusServer, pdu: &[u8], now: f64) -> Vec<u8> {
    let mut out = vec![];
    s.feed(0, &tcp(9, 1, pdu), now, &mut out, |_| {});
    assert_eq!(&out[..2], &[0, 9], "the transaction id echoed");
    out[7..].to_vec()
}

#[test]
fn the_server_answers_by_the_map() {
    let mut s = server(Framing::Tcp);
    // Demands and heartbeat in one write: 12 kN at 90°, 0.5 kN at 359.99°, 20 kN at 0°.
    let w = [
        0x10, 0, 0, 0, 7, 14, 0x04, 0xB0, 0x23, 0x28, 0, 50, 0x8C, 0x9F, 0x07, 0xD0, 0, 0, 0, 1,
    ];
    assert_eq!(ask(&mut s, &w, 0.0), [0x10, 0, 0, 0, 7]);
    let (t, a) = s.demands();
    assert_eq!(t, [12_000.0, 500.0, 20_000.0]);
    assert!((a[0] - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    assert!(
        (a[1] - (-0.01f64).to_radians()).abs() < 1e-12,
        "359.99° is −0.01°"
    );
    assert_eq!(a[2], 0.0);
    assert_eq!(
        ask(&mut s, &[0x03, 0, 6, 0, 2], 0.0),
        [0x03, 4, 0, 1, 0, 30],
        "heartbeat 1, watchdog 3.0 s"
    );
    s.set_feedback(
        [1500.4, 0.0, 99.6],
        [-std::f64::consts::FRAC_PI_2, 0.0, 0.0],
        [11_996.0, -5.0, 0.0],
    );
    let r = ask(&mut s, &[0x04, 0, 0, 0, 13], 0.0);
    let v: Vec<u16> = r[2..]
        .chunks(2)
        .map(|c| u16::from_be_bytes([c[0], c[1]]))
        .collect();
    assert_eq!(v[..9], [1500, 27_000, 1200, 0, 0, 0, 100, 0, 0]);
    assert_eq!(v[9], map::STATUS_COMMANDED);
    assert_eq!(v[12], 2000, "rated 20 kN");
    // Out of the map: 0x02; a value out of range: 0x03, and nothing written.
    assert_eq!(ask(&mut s, &[0x03, 0, 7, 0, 2], 0.0), [0x83, 2]);
    assert_eq!(ask(&mut s, &[0x04, 0, 13, 0, 1], 0.0), [0x84, 2]);
    assert_eq!(ask(&mut s, &[0x06, 0, 20, 0, 1], 0.0), [0x86, 2]);
    assert_eq!(
        ask(&mut s, &[0x06, 0, 1, 0x8C, 0xA0], 0.0),
        [0x86, 3],
        "36000"
    );
    assert_eq!(
        ask(&mut s, &[0x06, 0, 0, 0x07, 0xD1], 0.0),
        [0x86, 3],
        "2001: over rated"
    );
    assert_eq!(
        ask(&mut s, &[0x06, 0, 7, 0, 0], 0.0),
        [0x86, 3],
        "watchdog off"
    );
    let half_bad = [0x10, 0, 0, 0, 2, 4, 0, 10, 0x8C, 0xA0];
    assert_eq!(ask(&mut s, &half_bad, 0.0), [0x90, 3]);
    assert_eq!(s.demands().0[0], 12_000.0, "all or nothing");
    assert_eq!(ask(&mut s, &[0x01, 0, 0, 0, 1], 0.0), [0x81, 1]);
    let c = s.counters;
    assert_eq!(
        (c.illegal_address, c.illegal_value, c.illegal_function),
        (3, 4, 1)
    );
    assert_eq!(s.input(map::ir::REFUSED), 8);
    // Another unit's request is not answered; a broadcast write is applied, unanswered.
    let mut out = vec![];
    s.feed(0, &tcp(1, 2, &[0x03, 0, 0, 0, 1]), 0.0, &mut out, |_| {});
    s.feed(0, &tcp(1, 0, &[0x06, 0, 0, 0, 1]), 0.0, &mut out, |_| {});
    assert!(out.is_empty());
    assert_eq!(s.demands().0[0], 10.0);
    assert_eq!(s.counters.other_unit, 1);
}

#[test]
fn the_watchdog_trips_when_the_heartbeat_stops_changing() {
    let mut s = server(Framing::Tcp);
    let mut events = vec![];
    let hb = |v: u16| [&[0x06u8, 0, 6][..], &v.to_be_bytes()].concat();
    // Disarmed until the first heartbeat.
    s.tick(100.0, |e| events.push(e));
    assert!(events.is_empty());
    ask(&mut s, &hb(1), 100.0);
    s.tick(102.9, |e| events.push(e));
    // The same value again is no heartbeat.
    ask(&mut s, &hb(1), 102.9);
    s.tick(103.05, |e| events.push(e));
    assert_eq!(events, [ServerEvent::WatchdogTripped]);
    assert!(s.tripped());
    s.tick(200.0, |e| events.push(e));
    assert_eq!(events.len(), 1, "trips once");
    assert_eq!(s.input(map::ir::WATCHDOG_TRIPS), 1);
    let r = ask(&mut s, &[0x04, 0, 9, 0, 1], 200.0);
    assert_eq!(r[3] & 1, 1, "status says so");
    ask(&mut s, &hb(2), 200.0);
    assert!(!s.tripped());
}

#[test]
fn client_and_server_agree_over_both_framings() {
    for framing in [Framing::Tcp, Framing::Rtu] {
        let mut s = server(framing);
        let mut c = ModbusClient::new(&cfg(framing));
        let mut wire = vec![];
        c.write_demands([6_004.0, 0.0, 19_999.0], [1.0, -1.0, 7.0], 0.0, &mut wire);
        let mut replies = vec![];
        let mut events = vec![];
        s.set_feedback([1200.0; 3], [0.5; 3], [5_990.0; 3]);
        s.feed(0, &wire, 0.0, &mut replies, |e| events.push(e));
        assert_eq!(
            events,
            [ServerEvent::Written { heartbeat: true }],
            "{framing:?}"
        );
        let (t, a) = s.demands();
        assert_eq!(t, [6_000.0, 0.0, 20_000.0]);
        for (got, want) in a.iter().zip([1.0f64, -1.0, 7.0 - std::f64::consts::TAU]) {
            assert!(
                (got - want).abs() <= 0.005f64.to_radians() + 1e-12,
                "{got} {want}"
            );
        }
        let mut next = vec![];
        assert!(c.on_bytes(&replies, 0.001, &mut next).is_empty());
        replies.clear();
        if framing == Framing::Rtu {
            // One request on the line at a time: the read goes once the write is answered.
            assert!(!next.is_empty());
            s.feed(0, &next, 0.002, &mut replies, |_| {});
            c.on_bytes(&replies, 0.003, &mut vec![]);
        }
        let f = c.feedback().expect("feedback read");
        assert_eq!(f.shaft_rpm, [1200.0; 3]);
        assert_eq!(f.thrust_n, [5_990.0; 3]);
        assert!((f.azimuth_rad[0] - 0.5).abs() < 1e-3);
        assert_eq!(c.counters.acknowledged, 2);
        assert_eq!(c.counters.feedback_reads, 1);
        assert_eq!(c.waiting(), 0);
        // An exception is counted as refused, and is an answer.
        let mut wire = vec![];
        c.request(
            Request::WriteSingle {
                address: 0,
                value: 9_999,
            },
            1.0,
            &mut wire,
        );
        let mut replies = vec![];
        s.feed(0, &wire, 1.0, &mut replies, |_| {});
        let refused = c.on_bytes(&replies, 1.0, &mut vec![]);
        assert_eq!(refused.len(), 1);
        assert!(refused[0].1.contains("0x03"), "{refused:?}");
        // A server that answers nothing: timeouts, and the time since the last answer.
        c.write_demands([0.0; 3], [0.0; 3], 2.0, &mut vec![]);
        assert_eq!(c.unanswered_for_s(2.0), None);
        c.expire(3.0, &mut vec![]);
        assert!(c.counters.timeouts >= 1);
        assert_eq!(c.unanswered_for_s(3.0), Some(2.0));
    }
}

#[test]
fn the_readme_table_is_the_map() {
    let readme = include_str!("../../../README.md");
    assert!(
        readme.contains(&markdown_table()),
        "README's Modbus register table differs from protocol::modbus::REGISTERS; paste:\n{}",
        markdown_table()
    );
}

proptest! {
    #[test]
    fn hostile_bytes_never_panic_and_stay_bounded(
        chunks in proptest::collection::vec(proptest::collection::vec(any::<u8>(), 0..300), 0..20),
        rtu in any::<bool>(),
    ) {
        let framing = if rtu { Framing::Rtu } else { Framing::Tcp };
        let mut s = server(framing);
        let mut c = ModbusClient::new(&cfg(framing));
        let mut replies = vec![];
        for (i, ch) in chunks.iter().enumerate() {
            let now = i as f64 * 0.001;
            s.feed(i as u64 % 11, ch, now, &mut replies, |_| {});
            s.poll(now + 1.0, &mut replies, |_| {});
            c.on_bytes(ch, now, &mut vec![]);
            prop_assert!(replies.len() <= 20 * 300 * 3);
        }
        for r in replies.chunks(MAX_TCP_ADU) {
            c.on_bytes(r, 5.0, &mut vec![]);
        }
        prop_assert!(s.counters.peers_evicted <= chunks.len() as u64);
    }

    #[test]
    fn any_valid_request_gets_one_response(address in 0u16..30, count in 0u16..130, f in prop::sample::select(vec![3u8, 4, 6, 16, 7])) {
        let mut s = server(Framing::Rtu);
        let pdu = match f {
            16 => {
                let n = count.min(123);
                let mut p = vec![16];
                p.extend(address.to_be_bytes());
                p.extend(n.to_be_bytes());
                p.push((2 * n) as u8);
                p.extend(std::iter::repeat_n(0, 2 * usize::from(n)));
                p
            }
            _ => [&[f][..], &address.to_be_bytes(), &count.to_be_bytes()].concat(),
        };
        let mut out = vec![];
        s.feed(0, &rtu(1, &pdu), 0.0, &mut out, |_| {});
        s.poll(1.0, &mut out, |_| {});
        prop_assert_eq!(s.counters.responses, 1);
        let mut c = RtuFramer::new(RtuReads::Responses, 0.002);
        let mut got = vec![];
        c.push(&out, 0.0, |a| got.push(a));
        prop_assert_eq!(got.len(), 1);
        prop_assert!(Response::decode(&got[0].pdu).is_some());
    }
}
