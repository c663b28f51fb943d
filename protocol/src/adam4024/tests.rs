//! The ADAM-4024 protocol's tests: both sides against the manual's command table.

use super::config::wrap_pi;
use super::*;

fn bus() -> Adam4024Bus {
    Adam4024Bus::new(&Adam4024Config::default())
}

fn feed(b: &mut Adam4024Bus, text: &str, now: f64) -> String {
    let mut r = Vec::new();
    b.feed(text.as_bytes(), now, &mut r, |_| {});
    String::from_utf8(r).unwrap()
}

#[test]
fn the_manuals_commands_get_the_manuals_replies() {
    let mut b = bus();
    // Data out to channel 0 of module 01 (4-20 mA): ">".
    assert_eq!(feed(&mut b, "#01C0+12.000\r", 0.0), ">\r");
    let c = ChannelRef {
        address: 1,
        channel: 0,
    };
    assert!((b.output(c) - 12.0).abs() < 16.0 / 4095.0);
    // Out of range: "?01", and the nearest value in range is output.
    assert_eq!(feed(&mut b, "#01C0+25.000\r", 0.0), "?01\r");
    assert_eq!(b.output(c), 20.0);
    assert_eq!(b.counters.out_of_range, 1);
    // Watchdog set (12.3 s) and read back; module name; last value read back.
    assert_eq!(feed(&mut b, "$01X00123\r", 0.0), "!01\r");
    assert_eq!(feed(&mut b, "$01X1\r", 0.0), "!010123\r");
    assert_eq!(feed(&mut b, "$02M\r", 0.0), "!024024\r");
    assert_eq!(feed(&mut b, "$016C0\r", 0.0), "!01+20.000\r");
    // A channel the 4024 does not have, and a command it does not know: "?AA".
    assert_eq!(feed(&mut b, "#01C7+05.000\r", 0.0), "?01\r");
    assert_eq!(feed(&mut b, "$01Z\r", 0.0), "?01\r");
    // An address no module has, and garbage: no reply at all.
    assert_eq!(feed(&mut b, "#07C0+05.000\r", 0.0), "");
    assert_eq!(feed(&mut b, "hello\r", 0.0), "");
    assert_eq!(feed(&mut b, &format!("#01C0{}\r", "9".repeat(40)), 0.0), "");
    assert_eq!(
        (b.counters.unknown_address, b.counters.garbage),
        (1, 2),
        "{:?}",
        b.counters
    );
    // Split across reads, with LF after the CR: one command.
    let mut r = Vec::new();
    b.feed(b"#01C1+0", 0.0, &mut r, |_| {});
    b.feed(b"8.000\r\n", 0.0, &mut r, |_| {});
    assert_eq!(r, b">\r");
}

#[test]
fn with_checksums_a_wrong_one_gets_no_reply() {
    let cfg = Adam4024Config {
        checksum: true,
        ..Default::default()
    };
    let mut b = Adam4024Bus::new(&cfg);
    let mut good = Vec::new();
    wire("#01C0+12.000", true, &mut good);
    // '#' + '0' + '1' + 'C' + '0' + '+' + '1' + '2' + '.' + '0' + '0' + '0'
    // = 35 + 48 + 49 + 67 + 48 + 43 + 49 + 50 + 46 + 48 + 48 + 48 = 579 = 0x243 → "43".
    assert_eq!(good, b"#01C0+12.00043\r");
    let mut r = Vec::new();
    b.feed(&good, 0.0, &mut r, |_| {});
    // ">" with its own checksum: 0x3E.
    assert_eq!(r, b">3E\r");
    r.clear();
    b.feed(b"#01C0+12.00044\r#01C0+12.000\r", 0.0, &mut r, |_| {});
    assert!(r.is_empty());
    assert_eq!(b.counters.bad_checksum, 2);
}

#[test]
fn the_watchdog_sends_every_channel_to_its_emergency_value_until_the_next_write() {
    let cfg = Adam4024Config::default();
    let mut b = Adam4024Bus::new(&cfg);
    let idle = JetSignals {
        thrust_n: [100.0; 3],
        azimuth_rad: [0.0, 2.0, -2.0],
    };
    let mut host = Adam4024Host::new(&cfg);
    let mut out = Vec::new();
    host.setup(&idle, 0.0, &mut out);
    let mut r = Vec::new();
    b.feed(&out, 0.0, &mut r, |_| {});
    host.on_replies(&r, 0.0);
    assert_eq!(host.counters.acknowledged, host.counters.commands);
    let cmd = JetSignals {
        thrust_n: [9000.0, 12000.0, 3000.0],
        azimuth_rad: [1.0, -1.0, 3.0],
    };
    out.clear();
    host.write(&cmd, 1.0, &mut out);
    b.feed(&out, 1.0, &mut b_replies(), |_| {});
    let j = b.jets();
    for i in 0..3 {
        assert!((j.thrust_n[i] - cmd.thrust_n[i]).abs() <= 20_000.0 / 4095.0);
        assert!((j.azimuth_rad[i] - cmd.azimuth_rad[i]).abs() <= std::f64::consts::TAU / 4095.0);
    }
    let mut trips = 0;
    b.tick(3.9, |_| trips += 1);
    assert_eq!(
        trips, 0,
        "3 s after the last command is not yet more than 3 s"
    );
    b.tick(4.1, |e| {
        assert!(matches!(e, BusEvent::WatchdogTripped(_)));
        trips += 1
    });
    assert_eq!(trips, 2, "both modules");
    let j = b.jets();
    for i in 0..3 {
        assert!((j.thrust_n[i] - 100.0).abs() <= 20_000.0 / 4095.0, "{j:?}");
        assert!(
            (j.azimuth_rad[i] - idle.azimuth_rad[i]).abs() <= 0.002,
            "{j:?}"
        );
    }
    // The next write brings the module back.
    out.clear();
    host.write(&cmd, 5.0, &mut out);
    b.feed(&out, 5.0, &mut b_replies(), |_| {});
    assert!((b.jets().thrust_n[0] - 9000.0).abs() < 5.0);
}

fn b_replies() -> Vec<u8> {
    Vec::new()
}

#[test]
fn sin_cos_azimuths_round_trip_without_a_jump_at_north() {
    let cfg = Adam4024Config {
        azimuth_signal: AzimuthSignal::SinCos,
        ..Default::default()
    };
    assert_eq!(cfg.modules(), vec![1, 2, 3]);
    let mut b = Adam4024Bus::new(&cfg);
    let mut host = Adam4024Host::new(&cfg);
    for az in [-3.1, -0.001, 0.0, 0.001, 1.5, std::f64::consts::PI] {
        let mut out = Vec::new();
        let cmd = JetSignals {
            thrust_n: [5000.0; 3],
            azimuth_rad: [az; 3],
        };
        host.write(&cmd, 0.0, &mut out);
        b.feed(&out, 0.0, &mut Vec::new(), |_| {});
        let got = b.jets().azimuth_rad[0];
        let err = wrap_pi(got - az).abs();
        assert!(err < 0.002, "{az} → {got}");
    }
}

#[test]
fn the_host_counts_refusals_and_timeouts() {
    let cfg = Adam4024Config::default();
    let mut host = Adam4024Host::new(&cfg);
    let mut out = Vec::new();
    let cmd = JetSignals {
        thrust_n: [1.0; 3],
        azimuth_rad: [0.0; 3],
    };
    host.write(&cmd, 0.0, &mut out);
    assert_eq!(host.waiting(), 6);
    let refused = host.on_replies(b">\r?02\r>\r", 0.01);
    assert_eq!(refused.len(), 1);
    assert!(refused[0].0.starts_with("#02C0"), "{refused:?}");
    // Each command and its reply take (13 + 8) × 10 / 9600 s on the line, behind the ones
    // before: the fourth's reply is due 4 × 21.9 ms + 50 ms after the writes, the sixth's
    // 6 × 21.9 ms + 50 ms.
    let slot = 21.0 * 10.0 / 9600.0;
    assert_eq!(host.expire(4.0 * slot + 0.0499), 0);
    assert_eq!(host.expire(4.0 * slot + 0.0501), 1);
    assert_eq!(host.expire(6.0 * slot + 0.0501), 2);
    assert_eq!(host.counters.timeouts, 3);
    assert_eq!(host.counters.acknowledged, 2);
    host.on_replies(b">\r", 0.07);
    assert_eq!(host.counters.unexpected, 1);
    // Six writes and six replies a fix at 9600 baud, 5 Hz: (13 + 2) × 6 × 10 / 9600 × 5.
    assert_eq!(cfg.bytes_per_fix(), 90);
    assert!((cfg.line_load(5.0) - 0.46875).abs() < 1e-12);
}

#[test]
fn channel_tables_parse_and_bad_ones_are_refused() {
    let t: Adam4024Config = toml::from_str(
        "thrust_channels = [\"0A:0\", \"0A:1\", \"0A:2\"]\nazimuth_channels = [\"0B:0\", \"0B:1\", \"0A:3\"]\n",
    )
    .unwrap();
    assert_eq!(t.modules(), vec![10, 11]);
    t.validate().unwrap();
    let dup = Adam4024Config {
        azimuth_channels: t.thrust_channels,
        ..t.clone()
    };
    assert_eq!(dup.validate(), Err(Adam4024ConfigError::ChannelUsedTwice));
    for bad in ["1:0", "01:4", "0x:1", "01"] {
        assert!(bad.parse::<ChannelRef>().is_err(), "{bad}");
    }
}

#[test]
fn values_are_written_as_the_module_takes_them() {
    let c = ChannelRef {
        address: 0x1f,
        channel: 2,
    };
    assert_eq!(data_command("C", c, 4.0), "#1FC2+04.000");
    assert_eq!(data_command("EC", c, -9.87654), "#1FEC2-09.877");
    assert_eq!(data_command("C", c, f64::NAN), "#1FC2+00.000");
    assert_eq!(parse_value("+12.5"), Some(12.5));
    for bad in ["", "+", "1.2.3", "12e3", "+-1", "123456789"] {
        assert_eq!(parse_value(bad), None, "{bad}");
    }
}
