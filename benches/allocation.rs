//! Benchmarks of the per-step cost of thrust allocation, the actuator bank and the observer.
//!
//! Run: `cargo bench --bench allocation` (needs the `[[bench]] name = "allocation",
//! harness = false` stanza in Cargo.toml).

use criterion::{Criterion, criterion_group, criterion_main};
use flotilla::allocation::{
    Allocator, AllocatorConfig, PolygonFit, ThrusterCommand, ThrusterSpec, ThrusterState, Thrusters,
};
use flotilla::estimation::{ObserverGains, PassiveObserver, WaveMotion, WaveSpec};
use flotilla::math::{Mat3, Vec3};
use flotilla::units::TimeStep;
use std::hint::black_box;
use std::time::Duration;

fn allocation(c: &mut Criterion) {
    let h = TimeStep::new(0.01).unwrap();
    let specs = ThrusterSpec::module_corners();
    let current = [ThrusterState {
        thrust_n: 0.5,
        angle_rad: 0.3,
    }; 4];

    let mut pi = Allocator::new(&AllocatorConfig::default(), &specs).unwrap();
    let mut k = 0u64;
    c.bench_function("pseudo_inverse_allocate", |b| {
        b.iter(|| {
            k += 1;
            let s = (k % 100) as f64 * 0.01;
            let tau = Vec3::new(0.5 + s, -0.3, 0.1 - 0.1 * s);
            black_box(
                pi.allocate(black_box(tau), &current, h)
                    .unwrap()
                    .achieved_tau,
            )
        })
    });
    c.bench_function("pseudo_inverse_allocate_saturated", |b| {
        b.iter(|| {
            black_box(
                pi.allocate(black_box(Vec3::new(4.5, 4.5, 1.8)), &current, h)
                    .unwrap()
                    .achieved_tau,
            )
        })
    });
    c.bench_function("pseudo_inverse_allocate_infeasible", |b| {
        b.iter(|| {
            black_box(
                pi.allocate(black_box(Vec3::new(20.0, 10.0, 0.5)), &current, h)
                    .unwrap()
                    .achieved_tau,
            )
        })
    });

    let mut qp = Allocator::new(
        &AllocatorConfig::Qp {
            polygon_sides: 16,
            polygon: PolygonFit::Inscribed,
            slack_weight: 1e6,
            delta_weight: 1.0,
            demand_filter_s: 0.0,
        },
        &specs,
    )
    .unwrap();
    c.bench_function("qp_allocate", |b| {
        b.iter(|| {
            black_box(
                qp.allocate(black_box(Vec3::new(0.8, -0.3, 0.1)), &current, h)
                    .unwrap()
                    .achieved_tau,
            )
        })
    });

    let mut th = Thrusters::new(&specs).unwrap();
    let cmds = [ThrusterCommand {
        thrust_n: 1.2,
        angle_rad: 2.0,
    }; 4];
    c.bench_function("thrusters_step", |b| {
        b.iter(|| black_box(th.step(black_box(&cmds), h).unwrap()))
    });

    let m = Mat3::new(79.834, 0.0, 0.0, 0.0, 104.589, 4.9366, 0.0, 4.9366, 18.135);
    let d = Mat3::from_diagonal(&Vec3::new(4.0, 10.0, 2.0));
    let mut obs = PassiveObserver::new(&ObserverGains::default(), m, d, Vec3::zeros()).unwrap();
    let mut k = 0u64;
    c.bench_function("observer_step", |b| {
        b.iter(|| {
            k += 1;
            let y = Vec3::new(1e-3 * (k % 7) as f64, 0.0, 1e-3);
            black_box(obs.step(black_box(y), Vec3::new(0.1, 0.0, 0.0), h).unwrap())
        })
    });

    let mut waves = WaveMotion::new(&WaveSpec::default(), 1).unwrap();
    let mut t = 0.0;
    c.bench_function("jonswap_sample_25", |b| {
        b.iter(|| {
            t += 0.01;
            black_box(waves.sample(black_box(t), 0.0).unwrap())
        })
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2))
        .sample_size(30);
    targets = allocation
}
criterion_main!(benches);
