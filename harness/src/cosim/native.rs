//! Native components: the reference generator and the pure models of `piezo_models` behind the
//! same component interface as an FMU (outputs after `do_step(t, h)` are the values at t + h).
use piezo_models::control::{Controller, ControllerInputs, ControllerOutputs};
use piezo_models::plant::Plant;
use piezo_models::trajectory::Trajectory;

use std::sync::Arc;

use super::{Experiment, NativeModel, NativePort};

/// The reference x_ref (µm), dx_ref (µm/s): exactly what the TrajectoryGenerator FMU computes
/// (`eval(t0)` at initialisation, `eval(t + h)` after a step), so a scenario and its SSP with
/// that FMU give the same bits.
pub struct Reference {
    traj: Trajectory,
    out: (f64, f64),
    memo: Option<Arc<ReferenceMemo>>,
    k: usize,
}

impl Reference {
    pub fn new(traj: Trajectory) -> Self {
        Reference { traj, out: (0.0, 0.0), memo: None, k: 0 }
    }

    /// A reference that reads the samples of `memo` where its time matches (else it evaluates).
    pub fn memoised(memo: Arc<ReferenceMemo>) -> Self {
        Reference { memo: Some(memo.clone()), ..Reference::new(memo.traj.clone()) }
    }
}

/// A reference's samples along one experiment's grid, computed once: a tuner or a robust study
/// runs the same reference on every stage and candidate, and its sin/cos were 7 % of a tune.
/// Entry k holds the bits of step k's t + h with eval of it, so a run on another grid (or a
/// different trajectory's table, which `Prepared` never pairs) still gets eval's exact values.
#[derive(Debug)]
pub struct ReferenceMemo {
    traj: Trajectory,
    samples: Vec<(u64, f64, f64)>,
}

impl ReferenceMemo {
    /// The samples of `traj` at the `steps` step ends of `exp`.
    pub fn new(traj: &Trajectory, exp: &Experiment, steps: u64) -> Self {
        let mut t = exp.start_time;
        let samples = (0..steps)
            .map(|k| {
                let (next, h) = exp.next(k, t);
                let s = t + h;
                t = next;
                let (x, dx) = traj.eval(s);
                (s.to_bits(), x, dx)
            })
            .collect();
        ReferenceMemo { traj: traj.clone(), samples }
    }

    /// Whether these are samples of `traj`.
    pub fn is_for(&self, traj: &Trajectory) -> bool {
        self.traj == *traj
    }
}

impl NativeModel for Reference {
    fn describe(&self) -> String {
        format!("reference {:?}", self.traj)
    }
    fn ports(&self) -> Vec<NativePort> {
        vec![NativePort::output("x_ref"), NativePort::output("dx_ref")]
    }
    fn initialize(&mut self, t0: f64) -> Result<(), String> {
        self.out = self.traj.eval(t0);
        self.k = 0;
        Ok(())
    }
    fn set_inputs(&mut self, _values: &[f64]) {}
    #[inline]
    fn do_step(&mut self, t: f64, h: f64) -> Result<(), String> {
        let s = t + h;
        self.out = match self.memo.as_ref().and_then(|m| m.samples.get(self.k)) {
            Some(&(bits, x, dx)) if bits == s.to_bits() => (x, dx),
            _ => self.traj.eval(s),
        };
        self.k += 1;
        Ok(())
    }
    #[inline]
    fn outputs(&self, out: &mut [f64]) {
        out[0] = self.out.0;
        out[1] = self.out.1;
    }
}

/// The StageController's law without the FMI layer (same ports and semantics: one update per
/// step from the inputs at its start).
pub struct ModelController {
    pub ctl: Controller,
    inp: ControllerInputs,
    out: ControllerOutputs,
}

impl ModelController {
    pub fn new(ctl: Controller) -> Self {
        ModelController {
            ctl,
            inp: ControllerInputs { x_ref: 0.0, dx_ref: 0.0, x_meas: 0.0 },
            out: ControllerOutputs::default(),
        }
    }
}

impl NativeModel for ModelController {
    fn describe(&self) -> String {
        "controller model (piezo_models, no FMI)".into()
    }
    fn ports(&self) -> Vec<NativePort> {
        vec![
            NativePort::input("x_ref", 0.0),
            NativePort::input("dx_ref", 0.0),
            NativePort::input("x_meas", 0.0),
            NativePort::output("u"),
            NativePort::output("e"),
            NativePort::output("sigma"),
            NativePort::output("h_hat"),
            NativePort::output("u1"),
            NativePort::output("u2"),
            NativePort::output("phi_hat"),
        ]
    }
    fn initialize(&mut self, _t0: f64) -> Result<(), String> {
        Ok(())
    }
    #[inline]
    fn set_inputs(&mut self, v: &[f64]) {
        self.inp = ControllerInputs { x_ref: v[0], dx_ref: v[1], x_meas: v[2] };
    }
    #[inline]
    fn do_step(&mut self, _t: f64, h: f64) -> Result<(), String> {
        if h != self.ctl.sample_time() {
            self.ctl.set_sample_time(h)?;
        }
        self.out = self.ctl.step(&self.inp);
        Ok(())
    }
    #[inline]
    fn outputs(&self, out: &mut [f64]) {
        let o = &self.out;
        out[..7].copy_from_slice(&[o.u, o.e, o.sigma, o.h_hat, o.u1, o.u2, self.ctl.phi_hat()]);
    }
}

/// The PiezoStage model without the FMI layer (inputs u, phi and m_load, the FMU's tunable
/// payload; outputs x, h, v_amp, x_true).
pub struct ModelPlant {
    pub plant: Plant,
    u: f64,
    phi: f64,
    m_load: f64,
}

impl ModelPlant {
    pub fn new(plant: Plant) -> Self {
        let m_load = plant.config().flexure.m_load_kg;
        ModelPlant { plant, u: 0.0, phi: 0.0, m_load }
    }
}

impl NativeModel for ModelPlant {
    fn describe(&self) -> String {
        "plant model (piezo_models, no FMI)".into()
    }
    fn ports(&self) -> Vec<NativePort> {
        vec![
            NativePort::input("u", 0.0),
            NativePort::input("phi", 0.0),
            NativePort::input("m_load", self.m_load),
            NativePort::output("x"),
            NativePort::output("h"),
            NativePort::output("v_amp"),
            NativePort::output("x_true"),
        ]
    }
    fn initialize(&mut self, _t0: f64) -> Result<(), String> {
        self.plant.set_payload(self.m_load)
    }
    #[inline]
    fn set_inputs(&mut self, v: &[f64]) {
        self.u = v[0];
        self.phi = v[1];
        self.m_load = v[2];
    }
    #[inline]
    fn do_step(&mut self, _t: f64, h: f64) -> Result<(), String> {
        // As the FMU's fmi2SetReal of m_load does: from this step on.
        self.plant.set_payload(self.m_load)?;
        self.plant.try_step(self.u, self.phi, h).map(|_| ())
    }
    #[inline]
    fn outputs(&self, out: &mut [f64]) {
        let o = self.plant.outputs();
        out[..4].copy_from_slice(&[o.x, o.h, o.v_amp, o.x_true]);
    }
}

/// A signal u(t) as a component (identification excitation, open-loop tests): output `u` at t.
pub struct Signal<F: Fn(f64) -> f64> {
    f: F,
    u: f64,
    name: String,
}

impl<F: Fn(f64) -> f64> Signal<F> {
    pub fn new(name: &str, f: F) -> Self {
        Signal { f, u: 0.0, name: name.into() }
    }
}

impl<F: Fn(f64) -> f64> NativeModel for Signal<F> {
    fn describe(&self) -> String {
        self.name.clone()
    }
    fn ports(&self) -> Vec<NativePort> {
        vec![NativePort::output("u")]
    }
    fn initialize(&mut self, t0: f64) -> Result<(), String> {
        self.u = (self.f)(t0);
        Ok(())
    }
    fn set_inputs(&mut self, _values: &[f64]) {}
    fn do_step(&mut self, t: f64, h: f64) -> Result<(), String> {
        self.u = (self.f)(t + h);
        Ok(())
    }
    fn outputs(&self, out: &mut [f64]) {
        out[0] = self.u;
    }
}

/// Inputs driven over time (`[plant.inputs]` of a scenario): one output per signal, named by
/// its target (`plant.phi`), whose value at t is the signal's value at t, as the reference's is,
/// so the target gets the value at t_k over the step from t_k under either scheme.
pub struct Schedule {
    signals: Vec<(String, Trajectory)>,
    out: Vec<f64>,
}

impl Schedule {
    pub fn new(signals: Vec<(String, Trajectory)>) -> Self {
        let out = vec![0.0; signals.len()];
        Schedule { signals, out }
    }
    fn eval(&mut self, t: f64) {
        for (o, (_, s)) in self.out.iter_mut().zip(&self.signals) {
            *o = s.eval(t).0;
        }
    }
}

impl NativeModel for Schedule {
    fn describe(&self) -> String {
        let names: Vec<&str> = self.signals.iter().map(|(n, _)| n.as_str()).collect();
        format!("driven inputs {}", names.join(", "))
    }
    fn ports(&self) -> Vec<NativePort> {
        self.signals.iter().map(|(n, _)| NativePort::output_named(n.clone())).collect()
    }
    fn initialize(&mut self, t0: f64) -> Result<(), String> {
        self.eval(t0);
        Ok(())
    }
    fn set_inputs(&mut self, _values: &[f64]) {}
    fn do_step(&mut self, t: f64, h: f64) -> Result<(), String> {
        self.eval(t + h);
        Ok(())
    }
    fn outputs(&self, out: &mut [f64]) {
        out[..self.out.len()].copy_from_slice(&self.out);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cosim::TimeGrid;

    /// x_ref, dx_ref after each step of a run of `exp` (as the core drives a component).
    fn trace(r: &mut Reference, exp: &Experiment) -> Vec<(u64, u64)> {
        r.initialize(exp.start_time).unwrap();
        let mut t = exp.start_time;
        let mut out = Vec::new();
        for k in 0..exp.steps().unwrap() {
            let (next, h) = exp.next(k, t);
            r.do_step(t, h).unwrap();
            let mut o = [0.0; 2];
            r.outputs(&mut o);
            out.push((o[0].to_bits(), o[1].to_bits()));
            t = next;
        }
        out
    }

    #[test]
    fn a_memoised_reference_gives_evals_bits_on_any_grid() {
        let sine = Trajectory::paper_sine(50.0);
        let exact = Experiment::new(0.0, 0.05, 1e-4);
        let accumulate = Experiment { grid: TimeGrid::Accumulate, ..Experiment::new(0.0, 0.0503, 1e-4) };
        for (traj, exp) in [(sine.clone(), exact), (Trajectory::paper_triangle(), accumulate)] {
            let memo = Arc::new(ReferenceMemo::new(&traj, &exp, exp.steps().unwrap()));
            let plain = trace(&mut Reference::new(traj.clone()), &exp);
            assert_eq!(trace(&mut Reference::memoised(memo.clone()), &exp), plain);
            // The table is used: a poisoned entry at its own time shows through.
            let mut poisoned = ReferenceMemo::new(&traj, &exp, exp.steps().unwrap());
            poisoned.samples[7].1 = f64::MAX;
            let r = trace(&mut Reference::memoised(Arc::new(poisoned)), &exp);
            assert_eq!(f64::from_bits(r[7].0), f64::MAX);
            // Another grid (half the step, a later start) falls back to eval where the times differ.
            let other = Experiment::new(1e-3, 0.03, 5e-5);
            assert_eq!(trace(&mut Reference::memoised(memo.clone()), &other), trace(&mut Reference::new(traj), &other));
        }
        // A table is only ever paired with its own trajectory.
        let memo = ReferenceMemo::new(&sine, &exact, 3);
        assert!(memo.is_for(&sine) && !memo.is_for(&Trajectory::paper_sine(100.0)));
    }
}
