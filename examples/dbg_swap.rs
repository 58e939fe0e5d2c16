use qekf::ekf::{self, filter::pose_deviation, F64Published, Filter, LossPolicy, Variant};
fn main() {
    let setup = qekf::setup::Setup::vendored().unwrap();
    let base = qekf::trace::Trace::vendored().unwrap();
    let run = |t: &qekf::trace::Trace, g| { let mut f = Filter::new(setup.clone(), Variant::Published, LossPolicy::ReuseLast, F64Published::new(&Default::default())).with_gate(g); ekf::replay(&mut f, t, |_| {}) };
    let clean = run(&base, Some(qekf_core::gate::DEFAULT_THRESHOLDS));
    let cases: Vec<(&str, Box<dyn Fn(&mut qekf::trace::Sample)>)> = vec![
        ("marker", Box::new(|s| s.markers[0] = s.markers[0].map(|p| p + nalgebra::Vector2::new(100.0, 0.0)))),
        ("swap", Box::new(|s| s.markers.swap(0, 2))),
        ("gyro", Box::new(|s| s.imu.as_mut().unwrap().gyro.y += 1.5)),
        ("acc", Box::new(|s| s.imu.as_mut().unwrap().acc.x = 20.0)),
    ];
    for (n, e) in &cases {
        let mut t = base.clone(); e(&mut t.samples[100]);
        for g in [None, Some(qekf_core::gate::DEFAULT_THRESHOLDS)] {
            let r = run(&t, g);
            let (mut mp, mut ma) = (0.0f64, 0.0f64);
            for (a, b) in r.rows.iter().zip(&clean.rows) { let (p, q) = pose_deviation(&a.x, &b.x); mp = mp.max(p); ma = ma.max(q); }
            let (ep, ea) = pose_deviation(&r.rows.last().unwrap().x, &clean.rows.last().unwrap().x);
            println!("{n} gate {:?}: max {mp:.3e} mm {ma:.3e} deg; end {ep:.3e} mm {ea:.3e} deg; failures {} rejected {}", g.is_some(), r.stats.failures, r.stats.gate);
        }
    }
}
