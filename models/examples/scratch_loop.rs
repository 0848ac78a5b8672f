use piezo_models::duhem::*;
fn main() {
    let p = DuhemParams::nominal();
    for f in [1.0, 50.0, 100.0] {
        let ts = 1e-4;
        let n = (3.0 / f / ts) as usize;
        let u: Vec<f64> = (0..n).map(|k| 4.5 - 4.5 * (2.0 * std::f64::consts::PI * f * k as f64 * ts).cos()).collect();
        let x = simulate_zoh(&p, &u, ts, DuhemState::default());
        // last period: loop width = max over u-bins of (x_down - x_up)
        let per = (1.0 / f / ts) as usize;
        let start = n - per;
        let xs = &x[start..]; let us = &u[start..];
        let (mn, mx) = xs.iter().fold((f64::MAX, f64::MIN), |a, &v| (a.0.min(v), a.1.max(v)));
        let mut w: f64 = 0.0;
        let bins = 90;
        let mut up = vec![f64::NAN; bins]; let mut dn = vec![f64::NAN; bins];
        for k in 0..per - 1 {
            // x[k+1] responds to u[k]
            let b = ((us[k] / 9.0) * (bins as f64 - 1.0)).round() as usize;
            if us[(k + 1) % per] >= us[k] { up[b] = xs[k + 1] } else { dn[b] = xs[k + 1] }
        }
        for b in 0..bins { if up[b].is_finite() && dn[b].is_finite() { w = w.max((dn[b] - up[b]).abs()); } }
        println!("f {f} Hz: x range {mn:.3}..{mx:.3} µm, loop width {:.1} % of 36 µm", 100.0 * w / 36.0);
    }
}
