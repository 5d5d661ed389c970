//! `cargo bench -p nearmiss-sim`: the simulator step and the collision tests in isolation.

use criterion::{criterion_group, criterion_main, Criterion};
use nearmiss_sim::bench::BenchWorld;
use nearmiss_sim::geometry::{
    intersects, parry_bridge, segment_intersects, OrientedBox, Point, Segment, Shape,
};
use std::hint::black_box;

fn step(c: &mut Criterion) {
    let mut w = BenchWorld::halting_car(0.0);
    c.bench_function("step/halting-car", |b| b.iter(|| black_box(w.step())));
    let mut w = BenchWorld::halting_car_weaving(0.0);
    c.bench_function("step/halting-car-steering", |b| {
        b.iter(|| black_box(w.step()))
    });
}

fn collisions(c: &mut Criterion) {
    let p = OrientedBox::new(Point::new(0.0, 0.0), Point::new(4.0, 2.0), 0.3);
    let q = OrientedBox::new(Point::new(3.0, 2.2), Point::new(4.0, 2.0), 1.1);
    c.bench_function("box-box/ours", |b| {
        b.iter(|| intersects(black_box(&Shape::Box(p)), black_box(&Shape::Box(q))))
    });
    c.bench_function("box-box/parry", |b| {
        b.iter(|| parry_bridge::boxes_intersect(black_box(&p), black_box(&q)))
    });
    let s = Segment::new(Point::new(-10.0, -1.0), Point::new(10.0, 3.0));
    c.bench_function("segment-box/ours", |b| {
        b.iter(|| segment_intersects(black_box(&s), black_box(&Shape::Box(q))))
    });
    c.bench_function("segment-box/parry", |b| {
        b.iter(|| parry_bridge::segment_intersects_box(black_box(&s), black_box(&q)))
    });
}

criterion_group!(benches, step, collisions);
criterion_main!(benches);
