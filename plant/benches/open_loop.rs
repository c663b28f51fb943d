//! Simulated seconds per wall second of the plant alone: a 3600 s open-loop run with waves on
//! (disturbance set B, 40 wave components, 0.05 s RK4 step), every row hashed into the truth
//! record. Criterion's throughput line reads "elem/s" = simulated seconds per wall second.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use plant::{JetCommand, Plant, Scenario, TruthRecorder};

const SCENARIO: &str = include_str!("../../fixtures/scenarios/paper-fig16.toml");

fn open_loop(c: &mut Criterion) {
    let scenario = Scenario::from_toml_str(SCENARIO, "paper-fig16.toml").unwrap();
    let mut g = c.benchmark_group("plant");
    g.sample_size(10);
    g.throughput(Throughput::Elements(3600));
    g.bench_function("open_loop_3600s_waves", |b| {
        b.iter(|| {
            let mut plant = Plant::new(&scenario).unwrap();
            plant.set_command(JetCommand {
                thrust_n: [5000.0; 3],
                azimuth_rad: [0.3, 2.0, -1.5],
            });
            let mut rec = TruthRecorder::new(None).unwrap();
            plant.advance_to(3600.0, |row| rec.record(row).unwrap());
            rec.finish().0
        })
    });
    g.finish();
}

criterion_group!(benches, open_loop);
criterion_main!(benches);
