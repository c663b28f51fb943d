//! `dp-fuzz`: a mutation-fuzzing campaign over every parser of outside input in the rig, on
//! stable Rust (cargo-fuzz needs nightly's sanitizers, which this toolchain does not have).
//!
//! Each target starts from a corpus of valid inputs (what the plant writes, the shipped
//! recordings, scenarios and configurations), mutates them (bit flips, byte insertions and
//! deletions, splices, NMEA's special bytes, runs of garbage) from a seeded ChaCha stream, and
//! feeds them to the sans-IO code the processes run. A panic, or an invariant broken (a
//! buffer past its bound, a frame with a non-finite value decoded, a command that is not finite),
//! is a crash: the input is written to `fuzz-crashes/` and the campaign exits 1. Not coverage-
//! guided; its reach comes from the corpora.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use clap::Parser;
use rand::RngExt;
use rand::rngs::ChaCha8Rng;

use controller::{ControlLoop, ControllerConfig, Input};
use links::address::Carries;
use links::replay::{LogReplay, MAX_REPLAY_LINE_BYTES};
use protocol::nmea::{
    GgaFields, LineFramer, MAX_LINE_BYTES, RmcFields, TimeOfDay, parse_sentence_with_limit,
    write_gga, write_hdt, write_rmc, write_ths,
};
use protocol::{FrameDecoder, JetCommandFrame};

/// Fuzz the rig's input parsers for a given time, reproducibly from a seed.
#[derive(Parser, Debug)]
#[command(name = "dp-fuzz", version, about)]
struct Cli {
    /// Seconds per target.
    #[arg(long, default_value_t = 5.0)]
    seconds: f64,
    /// Only these targets (default: all): nmea, frame, modbus, gpsd, replay, controller, recording,
    /// scenario, config.
    #[arg(long, value_delimiter = ',')]
    targets: Vec<String>,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Where the fixtures are (corpora of recordings, scenarios, configurations).
    #[arg(long, default_value = "fixtures")]
    fixtures: PathBuf,
    /// Print one JSON object with the executions per target.
    #[arg(long)]
    json: bool,
}

const TARGETS: [&str; 9] = [
    "nmea",
    "frame",
    "modbus",
    "gpsd",
    "replay",
    "controller",
    "recording",
    "scenario",
    "config",
];

fn sentences() -> Vec<Vec<u8>> {
    let mut v = vec![];
    for k in 0..20 {
        let t = 86_399.0 + 0.2 * k as f64;
        let g = GgaFields {
            time: TimeOfDay(t % 86_400.0),
            lat_deg: 36.62 + 1e-5 * k as f64,
            lon_deg: 21.58 - 1e-5 * k as f64,
            quality: (k % 9) as u8,
            satellites: 12,
            hdop: 0.8,
            altitude_m: 3.0,
            geoid_separation_m: 26.7,
        };
        v.push(write_gga("GP", &g).into_bytes());
        v.push(
            write_rmc(
                "GN",
                &RmcFields {
                    time: TimeOfDay(t % 86_400.0),
                    valid: k % 3 != 0,
                    lat_deg: g.lat_deg,
                    lon_deg: g.lon_deg,
                    sog_kn: 0.3,
                    cog_deg: 359.9,
                    date: protocol::nmea::Date {
                        year: 2026,
                        month: 12,
                        day: 31,
                    },
                    mode: ['A', 'D', 'R', 'F', 'E', 'S'][k % 6],
                },
            )
            .into_bytes(),
        );
        v.push(write_hdt("GP", 359.0 + k as f64).into_bytes());
        v.push(write_ths("GP", 10.0 * k as f64, 'A').into_bytes());
    }
    v.push(b"$PTNL,AVR,181059.6,+149.4688,Yaw,+0.0134,Tilt,,,60.191,3,2.5,6*00\r\n".to_vec());
    // The heading sentences as receivers write them: Trimble's yaw (with and without one), a
    // gyrocompass's HEHDT, a magnetic compass's HDG and HDM.
    for body in [
        "PTNL,AVR,140143.00,+17.7861,Yaw,-0.6458,Tilt,,,0.314,3,2.0,12",
        "PTNL,AVR,235942.00,,Yaw,,Tilt,,,,0,,00",
        "PTNL,AVR,140143.00,-12.5000,Yaw,,Tilt,,,0.31,2,2.0,9",
        "HEHDT,4.0,T",
        "HCHDG,82.9,,,3.1,E",
        "HCHDM,82.9,M",
        // The controller's alarm sentences (ALR), active and cleared, with and without a time.
        "DPALR,120102.50,011,A,V,DP position alarm: 5.3 m from target",
        "DPALR,,031,V,V,DP loss of position",
    ] {
        v.push(protocol::nmea::sentence(body).into_bytes());
    }
    v
}

fn gpsd_reports() -> Vec<Vec<u8>> {
    vec![
        br#"{"class":"TPV","device":"/dev/pts/0","mode":3,"time":"2026-06-01T12:00:06.800Z","lat":36.62005295,"lon":21.5801816,"altHAE":29.7,"status":2}"#.to_vec(),
        br#"{"class":"ATT","device":"/dev/pts/0","heading":329.740,"mag_st":"T"}"#.to_vec(),
        br#"{"class":"VERSION","release":"3.22","rev":"3.22","proto_major":3,"proto_minor":14}"#.to_vec(),
        br#"{"class":"SKY","satellites":[{"PRN":1,"el":10,"az":20,"ss":30,"used":true}]}"#.to_vec(),
        br#"{"class":"TPV","mode":1}"#.to_vec(),
        // gpsd's JSON with the NMEA it relays between the reports, as a gpsd:// link watches.
        b"$GPTHS,80.5,A*0A\r\n{\"class\":\"ATT\",\"heading\":80.5}\r\n$PTNL,AVR,100003.80,+80.5000,Yaw,-0.6458,Tilt,,,0.314,3,2.0,12*04\r\n".to_vec(),
    ]
}

fn frames() -> Vec<Vec<u8>> {
    (0..8)
        .map(|k| {
            JetCommandFrame {
                version: protocol::frame::FRAME_VERSION,
                seq: k,
                fix_time_ms: 43_200_000 + 200 * k,
                flags: (k % 4) as u8,
                thrust_n: [1000.0 * k as f64, 20_000.0, 0.0],
                azimuth_rad: [0.0, -3.1, 3.2],
            }
            .encode()
        })
        .collect()
}

/// Requests of every function the jets' server takes, and some it refuses, in both framings.
fn modbus_adus() -> Vec<Vec<u8>> {
    use protocol::modbus::{Framing, encode_adu};
    let pdus: [&[u8]; 6] = [
        &[0x03, 0, 0, 0, 8],
        &[0x04, 0, 0, 0, 13],
        &[0x06, 0, 6, 0, 1],
        &[
            0x10, 0, 0, 0, 7, 14, 1, 0xF4, 0x23, 0x28, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1,
        ],
        &[0x06, 0, 1, 0x8C, 0xA0],
        &[0x2B, 0x0E, 1, 0],
    ];
    let mut v = Vec::new();
    for framing in [Framing::Tcp, Framing::Rtu] {
        for (i, pdu) in pdus.iter().enumerate() {
            let mut adu = Vec::new();
            encode_adu(framing, i as u16, 1, pdu, &mut adu);
            v.push(adu);
        }
    }
    v
}

fn files(dir: &Path, exts: &[&str], out: &mut Vec<Vec<u8>>) {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return;
    };
    for e in rd.flatten() {
        let p = e.path();
        if p.is_dir() {
            files(&p, exts, out);
        } else if p
            .extension()
            .and_then(|x| x.to_str())
            .is_some_and(|x| exts.contains(&x))
            && let Ok(b) = std::fs::read(&p)
        {
            // Long recordings: their first 64 KiB carry every sentence type they have.
            out.push(b[..b.len().min(64 * 1024)].to_vec());
        }
    }
}

/// One mutated input from the corpus.
fn mutate(rng: &mut ChaCha8Rng, corpus: &[Vec<u8>]) -> Vec<u8> {
    const SPECIAL: &[u8] = b"$!*,\r\n\x00.-0123456789ABCDEF{}\":[] \xff\x80";
    let mut v = corpus[rng.random_range(0..corpus.len())].clone();
    for _ in 0..rng.random_range(1..=8) {
        let len = v.len();
        match rng.random_range(0..8) {
            0 if len > 0 => {
                let i = rng.random_range(0..len);
                v[i] ^= 1 << rng.random_range(0..8);
            }
            1 => {
                let i = rng.random_range(0..=len);
                v.insert(i, SPECIAL[rng.random_range(0..SPECIAL.len())]);
            }
            2 if len > 0 => {
                let i = rng.random_range(0..len);
                let n = rng.random_range(1..=(len - i).min(16));
                v.drain(i..i + n);
            }
            3 => {
                let other = &corpus[rng.random_range(0..corpus.len())];
                let cut = rng.random_range(0..=v.len());
                let from = rng.random_range(0..=other.len());
                v.truncate(cut);
                v.extend_from_slice(&other[from..]);
            }
            4 if len > 0 => {
                let i = rng.random_range(0..len);
                v[i] = rng.random();
            }
            5 => {
                let n = rng.random_range(0..300);
                let i = rng.random_range(0..=len);
                let junk: Vec<u8> = (0..n).map(|_| rng.random()).collect();
                v.splice(i..i, junk);
            }
            6 if len > 1 => {
                // Repeat a slice (long fields, long lines).
                let i = rng.random_range(0..len);
                let n = rng.random_range(1..=(len - i).min(64));
                let piece = v[i..i + n].to_vec();
                for _ in 0..rng.random_range(1..40) {
                    v.splice(i..i, piece.iter().copied());
                }
            }
            _ => {
                let i = rng.random_range(0..=len);
                v.insert(i, SPECIAL[rng.random_range(0..SPECIAL.len())]);
            }
        }
    }
    v
}

/// Splits `v` at random points (a stream arrives in pieces).
fn pieces<'a>(rng: &mut ChaCha8Rng, v: &'a [u8]) -> Vec<&'a [u8]> {
    let mut out = vec![];
    let mut at = 0;
    while at < v.len() {
        let n = rng.random_range(1..=(v.len() - at).min(200));
        out.push(&v[at..at + n]);
        at += n;
    }
    out
}

fn check(cond: bool, what: &str) {
    if !cond {
        panic!("invariant broken: {what}");
    }
}

struct Campaign {
    rng: ChaCha8Rng,
    controller: ControlLoop,
    now: f64,
}

impl Campaign {
    fn run_one(&mut self, target: &str, corpus: &[Vec<u8>], input: &[u8]) {
        let rng = &mut self.rng;
        match target {
            "nmea" => {
                let mut f = LineFramer::new();
                for p in pieces(rng, input) {
                    f.push(p, |line| {
                        let _ = parse_sentence_with_limit(line, 102);
                    });
                    check(f.pending() <= MAX_LINE_BYTES, "the NMEA framer's buffer");
                }
            }
            "frame" => {
                let mut stream = FrameDecoder::new();
                let mut each = |r: Result<JetCommandFrame, protocol::FrameError>| {
                    if let Ok(f) = r {
                        check(
                            f.thrust_n
                                .iter()
                                .chain(&f.azimuth_rad)
                                .all(|x| x.is_finite()),
                            "a decoded frame is finite",
                        );
                        let again =
                            JetCommandFrame::decode_block(&f.encode()[..f.encode().len() - 1]);
                        check(again == Ok(f), "a decoded frame re-encodes to itself");
                    }
                };
                for p in pieces(rng, input) {
                    stream.push(p, &mut each);
                    check(
                        stream.pending() <= protocol::frame::MAX_FRAME_BYTES,
                        "the frame decoder's buffer",
                    );
                }
                FrameDecoder::new().push_datagram(input, &mut each);
            }
            "gpsd" => {
                let mut d = protocol::gpsd::GpsdDecoder::new();
                for p in pieces(rng, input) {
                    d.push(p, |_| {});
                }
                let _ = protocol::gpsd::parse_report(input);
            }
            "replay" => {
                let mut r = LogReplay::new(rng.random_range(0.0..4.0));
                let (mut last, mut last_clock) = (0.0, 0.0);
                let mut each = |line: &[u8], t: links::replay::LineTime| {
                    check(line.len() <= MAX_REPLAY_LINE_BYTES + 2, "replay line bound");
                    check(
                        t.due_s.is_finite() && t.due_s >= last,
                        "replay times never go back",
                    );
                    check(
                        t.log_s.is_finite() && t.log_s >= last_clock,
                        "the log's clock never goes back",
                    );
                    (last, last_clock) = (t.due_s, t.log_s);
                };
                for p in pieces(rng, input) {
                    r.push(p, &mut each);
                }
                r.finish(&mut each);
            }
            "controller" => {
                let c = &mut self.controller;
                for p in pieces(rng, input) {
                    self.now += rng.random_range(0.0..0.3);
                    let input = if rng.random_bool(0.2) {
                        Input::Heading
                    } else {
                        Input::Position
                    };
                    let carries = if corpus.len() > 200 && rng.random_bool(0.1) {
                        Carries::GpsdJson
                    } else {
                        Carries::Bytes
                    };
                    c.on_input(input, carries, p, self.now);
                    if rng.random_bool(0.1) {
                        c.on_tick(self.now);
                    }
                    let out = c.take_output();
                    check(out.len() < 4096, "the controller's output per input");
                    FrameDecoder::new().push(&out, |f| {
                        let f =
                            f.unwrap_or_else(|e| panic!("the controller wrote a bad frame: {e}"));
                        check(
                            f.thrust_n
                                .iter()
                                .chain(&f.azimuth_rad)
                                .all(|x| x.is_finite()),
                            "the controller's commands are finite",
                        );
                    });
                }
                // Now and then a fresh controller, so early states are reached again.
                if rng.random_bool(0.001) {
                    self.controller = ControlLoop::new(ControllerConfig::default())
                        .expect("the default configuration");
                }
            }
            "modbus" => {
                use protocol::modbus::{
                    Framing, MAX_TCP_ADU, ModbusClient, ModbusConfig, ModbusServer,
                };
                for framing in [Framing::Tcp, Framing::Rtu] {
                    let cfg = ModbusConfig {
                        framing,
                        ..Default::default()
                    };
                    let mut server = ModbusServer::new(&cfg, 20_000.0);
                    let mut client = ModbusClient::new(&cfg);
                    let (mut replies, mut out, mut t) = (Vec::new(), Vec::new(), 0.0);
                    for p in pieces(rng, input) {
                        t += rng.random_range(0.0..0.01);
                        replies.clear();
                        server.feed(rng.random_range(0..12), p, t, &mut replies, |_| {});
                        server.poll(t + 0.01, &mut replies, |_| {});
                        // A request is at least 8 bytes; what a piece completes is at most
                        // its bytes and one ADU held before them, each answered once.
                        check(
                            replies.len() <= ((p.len() + MAX_TCP_ADU) / 8 + 1) * MAX_TCP_ADU,
                            "the Modbus server's responses per input",
                        );
                        let (thrust, azimuth) = server.demands();
                        check(
                            thrust.iter().all(|x| (0.0..=20_000.0).contains(x))
                                && azimuth.iter().all(|a| a.abs() <= std::f64::consts::PI),
                            "the Modbus demands stay in the map's ranges",
                        );
                        out.clear();
                        client.on_bytes(p, t, &mut out);
                        client.on_bytes(&replies, t, &mut out);
                        check(client.waiting() <= 40, "the Modbus client's queue");
                    }
                }
            }
            "recording" => {
                let _ = hil_bridge::recorded_noise::RecordedNoise::from_bytes(input, "fuzz");
            }
            "scenario" => {
                if let Ok(text) = std::str::from_utf8(input) {
                    let _ = plant::Scenario::from_toml_str(text, "fuzz");
                }
            }
            "config" => {
                if let Ok(text) = std::str::from_utf8(input) {
                    let _ = ControllerConfig::from_toml_str(text, "fuzz");
                }
            }
            _ => unreachable!("targets are checked"),
        }
    }
}

fn corpus_for(target: &str, fixtures: &Path) -> Vec<Vec<u8>> {
    let mut c = match target {
        "nmea" | "replay" | "recording" => sentences(),
        "frame" => frames(),
        "modbus" => modbus_adus(),
        "gpsd" => gpsd_reports(),
        "controller" => {
            let mut v = sentences();
            v.extend(gpsd_reports());
            // Whole epochs, in order, so the loop gets past its refusals into control.
            let s = sentences();
            for k in 0..s.len() / 4 {
                v.push([s[4 * k + 2].clone(), s[4 * k].clone()].concat());
            }
            v
        }
        _ => vec![],
    };
    match target {
        "nmea" | "replay" | "recording" | "controller" => {
            files(&fixtures.join("gps-noise"), &["log", "nmea"], &mut c)
        }
        "scenario" => files(&fixtures.join("scenarios"), &["toml"], &mut c),
        "config" => files(&fixtures.join("controller"), &["toml"], &mut c),
        _ => {}
    }
    c
}

// The campaign's length is wall time (--seconds).
#[allow(clippy::disallowed_methods)]
fn main() {
    let cli = Cli::parse();
    let targets: Vec<String> = if cli.targets.is_empty() {
        TARGETS.iter().map(|s| s.to_string()).collect()
    } else {
        cli.targets.clone()
    };
    if let Some(bad) = targets.iter().find(|t| !TARGETS.contains(&t.as_str())) {
        eprintln!(
            "dp-fuzz: unknown target {bad:?} (one of {})",
            TARGETS.join(", ")
        );
        std::process::exit(2);
    }
    // A panic is reported once, with its input, by the loop below.
    std::panic::set_hook(Box::new(|_| {}));
    let mut results = serde_json::Map::new();
    let mut total = 0u64;
    for target in &targets {
        let corpus = corpus_for(target, &cli.fixtures);
        if corpus.is_empty() {
            eprintln!(
                "dp-fuzz: no corpus for {target} (is --fixtures {} right?)",
                cli.fixtures.display()
            );
            std::process::exit(2);
        }
        let mut campaign = Campaign {
            rng: record::seeds::rng_for(cli.seed, record::seeds::Stream::Fuzz),
            controller: ControlLoop::new(ControllerConfig::default()).expect("defaults"),
            now: 0.0,
        };
        let deadline = Instant::now() + Duration::from_secs_f64(cli.seconds.max(0.0));
        let mut n = 0u64;
        while Instant::now() < deadline {
            for _ in 0..64 {
                let input = mutate(&mut campaign.rng, &corpus);
                let r = catch_unwind(AssertUnwindSafe(|| {
                    campaign.run_one(target, &corpus, &input)
                }));
                n += 1;
                if let Err(e) = r {
                    let what = e
                        .downcast_ref::<String>()
                        .cloned()
                        .or_else(|| e.downcast_ref::<&str>().map(|s| s.to_string()))
                        .unwrap_or_default();
                    let dir = PathBuf::from("fuzz-crashes");
                    let _ = std::fs::create_dir_all(&dir);
                    let file = dir.join(format!("{target}-{}-{n}", cli.seed));
                    let _ = std::fs::write(&file, &input);
                    eprintln!(
                        "dp-fuzz: {target} crashed after {n} executions: {what}; input in {}",
                        file.display()
                    );
                    std::process::exit(1);
                }
            }
        }
        total += n;
        results.insert(target.clone(), n.into());
        if !cli.json {
            println!("{target}: {n} executions, no crash");
        }
    }
    if cli.json {
        results.insert("total".into(), total.into());
        println!("{}", serde_json::Value::Object(results));
    } else {
        println!("total: {total} executions, no crash");
    }
}
