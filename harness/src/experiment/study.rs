//! A robust study's files at any size: samples.csv written row by row as the runs finish, read
//! back row by row, shards merged as sorted streams, and the summary's quantiles found exactly by
//! selection passes over the rows. Memory is a histogram per controller (bounded by its 2^20
//! buckets), never a row per sample.
use std::collections::{BTreeMap, BinaryHeap};
use std::io::{BufRead, BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, Context, Result};

use super::robust::{RobustSpec, SampleRow, SummaryRow};

/// The columns after the drawn values.
const SAMPLE_TAIL: &str = "rms_um,max_pct,ma_um,diverged,degraded,rms_true_um,max_true_pct";

/// samples.csv's header line for `spec` (without the line end).
pub fn samples_header(spec: &RobustSpec) -> String {
    let mut s = String::from("sample,controller");
    for n in spec.parameter_names() {
        s += &format!(",{n}");
    }
    s + "," + SAMPLE_TAIL
}

/// One row of samples.csv (with its line end).
fn sample_line(spec: &RobustSpec, r: &SampleRow) -> String {
    let mut s = format!("{},{}", r.sample, spec.controllers[r.variant]);
    for v in &r.values {
        s += &format!(",{v:?}");
    }
    s + &format!(
        ",{:?},{:?},{:?},{},{},{:?},{:?}\n",
        r.rms_um,
        r.max_pct,
        r.ma_um,
        u8::from(r.diverged),
        u8::from(r.degraded),
        r.rms_true_um,
        r.max_true_pct
    )
}

/// The quantities a summary takes order statistics of: the RMS and the true RMS, a diverged run
/// counting as +inf.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Quantity {
    Rms,
    RmsTrue,
}

impl Quantity {
    const ALL: [Quantity; 2] = [Quantity::Rms, Quantity::RmsTrue];
    fn of(self, r: &SampleRow) -> f64 {
        match (self, r.diverged) {
            (_, true) => f64::INFINITY,
            (Quantity::Rms, false) => r.rms_um,
            (Quantity::RmsTrue, false) => r.rms_true_um,
        }
    }
}

/// A value's key in `f64::total_cmp` order.
fn key(x: f64) -> u64 {
    let b = x.to_bits();
    if b >> 63 == 1 {
        !b
    } else {
        b | 1 << 63
    }
}

fn unkey(k: u64) -> f64 {
    f64::from_bits(if k >> 63 == 1 { k & !(1 << 63) } else { !k })
}

/// The first pass' buckets: keys >> 44, 256 buckets per octave of a positive value (0.3 %).
const SHIFT0: u32 = 44;
/// Each refining pass splits a bucket by 20 more bits (44 -> 24 -> 4 -> 0: a single value).
const REFINE: u32 = 20;
/// A bucket of at most this many values is collected and sorted (8 MiB; small in the tests, so
/// that they refine).
const COLLECT: u64 = if cfg!(test) { 1 << 10 } else { 1 << 20 };

/// What one controller's rows add up to as they stream past.
#[derive(Debug, Clone, Default)]
pub struct Tally {
    pub n: u64,
    pub diverged: u64,
    pub degraded: u64,
    /// Per [`Quantity`]: bucket (key >> SHIFT0) -> count.
    hist: [BTreeMap<u64, u64>; 2],
}

impl Tally {
    pub fn push(&mut self, r: &SampleRow) {
        self.n += 1;
        self.diverged += u64::from(r.diverged);
        self.degraded += u64::from(r.degraded);
        for (h, q) in self.hist.iter_mut().zip(Quantity::ALL) {
            *h.entry(key(q.of(r)) >> SHIFT0).or_default() += 1;
        }
    }

    /// The RMS CDF at bucket resolution: (upper edge of the bucket, runs in it), finite RMS only.
    pub fn rms_buckets(&self) -> Vec<(f64, u64)> {
        self.hist[0]
            .iter()
            .map(|(&b, &c)| (unkey((b + 1) << SHIFT0), c))
            .filter(|(x, _)| x.is_finite() && *x > 0.0)
            .collect()
    }
}

/// One order statistic being found: rank `rank` of quantity `q` of controller `variant`, known to
/// lie in the keys whose top bits are `prefix` (at `shift`), at rank `rank_in` among them.
struct Target {
    variant: usize,
    q: Quantity,
    rank: u64,
    prefix: u64,
    shift: u32,
    rank_in: u64,
    state: Search,
}

enum Search {
    Collect(Vec<f64>),
    Count(BTreeMap<u64, u64>),
    Done(f64),
}

impl Target {
    /// Narrow to the bucket of `counts` (bucket -> count, at `shift`) that holds `rank_in`.
    fn narrow(&mut self, counts: &BTreeMap<u64, u64>, shift: u32) {
        let mut before = 0;
        for (&b, &c) in counts {
            if self.rank_in < before + c {
                (self.prefix, self.shift, self.rank_in) = (b, shift, self.rank_in - before);
                self.state = if shift == 0 {
                    Search::Done(unkey(b))
                } else if c <= COLLECT {
                    Search::Collect(Vec::with_capacity(c as usize))
                } else {
                    Search::Count(BTreeMap::new())
                };
                return;
            }
            before += c;
        }
        unreachable!("rank {} beyond the {before} counted values", self.rank_in)
    }

    fn visit(&mut self, x: f64) {
        let k = key(x);
        if k >> self.shift != self.prefix {
            return;
        }
        match &mut self.state {
            Search::Collect(v) => v.push(x),
            Search::Count(m) => *m.entry(k >> self.shift.saturating_sub(REFINE)).or_default() += 1,
            Search::Done(_) => {}
        }
    }

    /// After a pass: the value, or a narrower bucket for the next pass.
    fn settle(&mut self) {
        match std::mem::replace(&mut self.state, Search::Done(f64::NAN)) {
            Search::Collect(mut v) => {
                v.sort_by(f64::total_cmp);
                self.state = Search::Done(v[self.rank_in as usize]);
            }
            Search::Count(m) => self.narrow(&m, self.shift.saturating_sub(REFINE)),
            done => self.state = done,
        }
    }
}

/// The rows again, for one more pass: calls the visitor with (controller, row) for every row.
type Pass<'a> = dyn FnMut(&mut dyn FnMut(usize, &SampleRow)) -> Result<()> + 'a;

/// The order statistics (controller, quantity, rank) -> value of the rows, exactly, in at most
/// four passes over them (usually one).
fn order_statistics(
    tallies: &[Tally],
    wanted: &[(usize, Quantity, u64)],
    pass: &mut Pass<'_>,
) -> Result<BTreeMap<(usize, u8, u64), f64>> {
    let mut targets: Vec<Target> = wanted
        .iter()
        .map(|&(variant, q, rank)| {
            let mut t = Target { variant, q, rank, prefix: 0, shift: 0, rank_in: rank, state: Search::Done(f64::NAN) };
            t.narrow(&tallies[variant].hist[q as usize], SHIFT0);
            t
        })
        .collect();
    while targets.iter().any(|t| !matches!(t.state, Search::Done(_))) {
        pass(&mut |variant, r| {
            for t in targets.iter_mut().filter(|t| t.variant == variant) {
                t.visit(t.q.of(r));
            }
        })?;
        targets.iter_mut().for_each(Target::settle);
    }
    Ok(targets
        .iter()
        .map(|t| match t.state {
            Search::Done(v) => ((t.variant, t.q as u8, t.rank), v),
            _ => unreachable!("settled above"),
        })
        .collect())
}

/// The summary quantiles: (quantity, q).
const QUANTILES: [(Quantity, f64); 5] =
    [(Quantity::Rms, 0.5), (Quantity::Rms, 0.9), (Quantity::Rms, 0.99), (Quantity::Rms, 1.0), (Quantity::RmsTrue, 0.5)];

/// The order statistics a q-quantile of n values interpolates between (numpy's linear rule, as
/// [`super::metrics::quantile`]): (lower rank, upper rank, weight of the upper).
fn quantile_ranks(n: u64, q: f64) -> (u64, u64, f64) {
    let h = (n - 1) as f64 * q.clamp(0.0, 1.0);
    let lo = h.floor() as u64;
    let frac = h - lo as f64;
    (lo, (lo + 1).min(n - 1), frac)
}

/// The summary rows of `labels`' tallies, their quantiles read by passes over the rows.
fn summaries(labels: &[String], tallies: &[Tally], pass: &mut Pass<'_>) -> Result<Vec<SummaryRow>> {
    let mut wanted = Vec::new();
    for (j, t) in tallies.iter().enumerate().filter(|(_, t)| t.n > 0) {
        for (q, p) in QUANTILES {
            let (lo, hi, _) = quantile_ranks(t.n, p);
            wanted.extend([(j, q, lo), (j, q, hi)]);
        }
    }
    wanted.sort_by_key(|&(j, q, r)| (j, q as u8, r));
    wanted.dedup();
    let stats = order_statistics(tallies, &wanted, pass)?;
    Ok(labels
        .iter()
        .zip(tallies)
        .enumerate()
        .map(|(j, (label, t))| {
            let quantile = |q: Quantity, p: f64| {
                if t.n == 0 {
                    return f64::NAN;
                }
                let (lo, hi, frac) = quantile_ranks(t.n, p);
                let (a, b) = (stats[&(j, q as u8, lo)], stats[&(j, q as u8, hi)]);
                if frac == 0.0 || lo == hi {
                    a
                } else if b.is_infinite() {
                    f64::INFINITY
                } else {
                    a + frac * (b - a)
                }
            };
            let pct = |k: u64| if t.n == 0 { f64::NAN } else { 100.0 * k as f64 / t.n as f64 };
            let (dv_lo, dv_hi) = super::stats::clopper_pearson(t.diverged, t.n, 0.95);
            let (dg_lo, dg_hi) = super::stats::clopper_pearson(t.degraded, t.n, 0.95);
            SummaryRow {
                controller: label.clone(),
                samples: t.n as usize,
                median_rms_um: quantile(Quantity::Rms, 0.5),
                p90_rms_um: quantile(Quantity::Rms, 0.9),
                p99_rms_um: quantile(Quantity::Rms, 0.99),
                worst_rms_um: quantile(Quantity::Rms, 1.0),
                diverged_pct: pct(t.diverged),
                degraded_pct: pct(t.degraded),
                diverged_ci_lo_pct: 100.0 * dv_lo,
                diverged_ci_hi_pct: 100.0 * dv_hi,
                degraded_ci_lo_pct: 100.0 * dg_lo,
                degraded_ci_hi_pct: 100.0 * dg_hi,
                median_rms_true_um: quantile(Quantity::RmsTrue, 0.5),
            }
        })
        .collect())
}

/// The summary of rows held in memory (all counted as one controller, `label`).
pub fn summarize(label: &str, rows: &[&SampleRow]) -> SummaryRow {
    let mut t = Tally::default();
    rows.iter().for_each(|r| t.push(r));
    let mut pass = |f: &mut dyn FnMut(usize, &SampleRow)| {
        rows.iter().for_each(|r| f(0, r));
        Ok(())
    };
    summaries(&[label.to_string()], &[t], &mut pass).expect("in memory").remove(0)
}

/// A study's directory as it is written: samples.csv row by row (in controller, sample order),
/// then [`StudyWriter::finish`] writes summary.csv, rms_cdf.svg and robust.json.
pub struct StudyWriter {
    dir: PathBuf,
    spec: RobustSpec,
    out: BufWriter<std::fs::File>,
    tallies: Vec<Tally>,
    last: Option<(usize, u64)>,
}

impl StudyWriter {
    pub fn create(dir: &Path, spec: &RobustSpec) -> Result<StudyWriter> {
        let path = dir.join("samples.csv");
        let f = std::fs::File::create(&path).with_context(|| format!("cannot write {}", path.display()))?;
        let mut out = BufWriter::with_capacity(1 << 16, f);
        writeln!(out, "{}", samples_header(spec)).with_context(|| format!("writing {}", path.display()))?;
        let tallies = vec![Tally::default(); spec.controllers.len()];
        Ok(StudyWriter { dir: dir.to_path_buf(), spec: spec.clone(), out, tallies, last: None })
    }

    /// The rows written so far.
    pub fn rows(&self) -> u64 {
        self.tallies.iter().map(|t| t.n).sum()
    }

    pub fn push(&mut self, r: &SampleRow) -> Result<()> {
        let at = (r.variant, r.sample);
        if r.variant >= self.tallies.len() || self.last.is_some_and(|l| l >= at) {
            bail!("study rows out of (controller, sample) order at sample {} of controller {}", r.sample, r.variant);
        }
        self.last = Some(at);
        self.out
            .write_all(sample_line(&self.spec, r).as_bytes())
            .with_context(|| format!("writing {}", self.dir.join("samples.csv").display()))?;
        self.tallies[r.variant].push(r);
        Ok(())
    }

    /// Flush samples.csv, then write the summary (read back from it), the figure and
    /// robust.json (with `partial`).
    pub fn finish(self, partial: bool) -> Result<Vec<SummaryRow>> {
        let samples = self.dir.join("samples.csv");
        let f = self.out.into_inner().map_err(|e| anyhow!("writing {}: {}", samples.display(), e.error()))?;
        f.sync_all().with_context(|| format!("writing {}", samples.display()))?;
        let spec = RobustSpec { partial, ..self.spec };
        let mut pass = |visit: &mut dyn FnMut(usize, &SampleRow)| {
            StudyRows::open(&self.dir, &spec)?.try_for_each(|r| r.map(|r| visit(r.variant, &r)))
        };
        let sum = summaries(&spec.controllers, &self.tallies, &mut pass)?;
        crate::util::write_atomic(&self.dir.join("summary.csv"), summary_csv(&sum).as_bytes())?;
        crate::util::write_atomic(&self.dir.join("robust.json"), serde_json::to_string_pretty(&spec)?.as_bytes())?;
        let series: Vec<crate::chart::Series> = spec
            .controllers
            .iter()
            .zip(&self.tallies)
            .enumerate()
            .map(|(k, (l, t))| {
                let c = crate::chart::palette(k);
                crate::chart::cdf_series_counts(l, &t.rms_buckets(), t.diverged as usize, c)
            })
            .collect();
        let title = format!("{}: RMS over {} stages", spec.scenario, spec.samples);
        super::robust::cdf_svg(&self.dir.join("rms_cdf.svg"), &title, &series)?;
        Ok(sum)
    }
}

fn summary_csv(rows: &[SummaryRow]) -> String {
    let mut s = String::from(
        "controller,samples,median_rms_um,p90_rms_um,p99_rms_um,worst_rms_um,diverged_pct,degraded_pct,\
         diverged_ci_lo_pct,diverged_ci_hi_pct,degraded_ci_lo_pct,degraded_ci_hi_pct,median_rms_true_um\n",
    );
    for r in rows {
        s += &format!(
            "{},{},{:?},{:?},{:?},{:?},{:?},{:?},{:?},{:?},{:?},{:?},{:?}\n",
            r.controller,
            r.samples,
            r.median_rms_um,
            r.p90_rms_um,
            r.p99_rms_um,
            r.worst_rms_um,
            r.diverged_pct,
            r.degraded_pct,
            r.diverged_ci_lo_pct,
            r.diverged_ci_hi_pct,
            r.degraded_ci_lo_pct,
            r.degraded_ci_hi_pct,
            r.median_rms_true_um
        );
    }
    s
}

/// Write a study whose rows are in memory (in controller, sample order).
pub fn write_study(dir: &Path, spec: &RobustSpec, rows: &[SampleRow]) -> Result<Vec<SummaryRow>> {
    let mut w = StudyWriter::create(dir, spec)?;
    for r in rows {
        w.push(r)?;
    }
    w.finish(spec.partial)
}

/// A study directory's robust.json.
pub fn read_spec(dir: &Path) -> Result<RobustSpec> {
    let jp = dir.join("robust.json");
    serde_json::from_str(
        &crate::util::read_text(&jp, "study", crate::util::MAX_TEXT_BYTES)
            .with_context(|| format!("{}: not a `harness robust` result", dir.display()))?,
    )
    .with_context(|| format!("reading {}", jp.display()))
}

/// samples.csv's rows, one at a time, each checked as a row `harness robust` writes.
pub struct StudyRows {
    path: PathBuf,
    lines: std::io::Lines<BufReader<crate::record::BoundedReader<std::fs::File>>>,
    line: u64,
    controllers: Vec<String>,
    np: usize,
    /// The uniform laws' [lo, hi] of the drawn values, by position.
    laws: Vec<Option<(f64, f64)>>,
    names: Vec<String>,
}

impl StudyRows {
    pub fn open(dir: &Path, spec: &RobustSpec) -> Result<StudyRows> {
        let path = dir.join("samples.csv");
        let f = std::fs::File::open(&path).with_context(|| format!("cannot read samples {}", path.display()))?;
        if f.metadata().is_ok_and(|m| !m.is_file()) {
            bail!("{}: not a regular file", path.display());
        }
        // No cap on the total: the rows stream past. A line is capped.
        let limited = crate::record::BoundedReader::new(f, u64::MAX, crate::record::MAX_CSV_LINE_BYTES);
        let mut lines = BufReader::with_capacity(1 << 16, limited).lines();
        let head = lines.next().transpose().with_context(|| format!("reading {}", path.display()))?;
        let want = samples_header(spec);
        if head.as_deref() != Some(want.as_str()) {
            bail!("{}: header `{}` does not match robust.json's study", path.display(), head.unwrap_or_default());
        }
        let mut laws = Vec::new();
        if let Some(u) = &spec.uncertainty {
            for p in u["parameters"].as_array().into_iter().flatten() {
                laws.push(p["law"]["lo"].as_f64().zip(p["law"]["hi"].as_f64()));
            }
        }
        let names = spec.parameter_names();
        Ok(StudyRows { path, lines, line: 1, controllers: spec.controllers.clone(), np: names.len(), laws, names })
    }

    fn parse(&self, l: &str) -> Result<SampleRow> {
        let f: Vec<&str> = l.split(',').collect();
        let (path, n) = (self.path.display(), self.line);
        let bad = || anyhow!("{path} line {n}: cannot read `{l}`");
        let np = self.np;
        if f.len() != 2 + np + 7 {
            return Err(bad());
        }
        let flag = |s: &str| match s {
            "0" => Ok(false),
            "1" => Ok(true),
            _ => Err(bad()),
        };
        let num = |s: &str| s.parse::<f64>().map_err(|_| bad());
        let r = SampleRow {
            sample: f[0].parse().map_err(|_| bad())?,
            variant: self.controllers.iter().position(|c| c == f[1]).ok_or_else(bad)?,
            values: f[2..2 + np].iter().map(|s| num(s)).collect::<Result<_>>()?,
            rms_um: num(f[2 + np])?,
            max_pct: num(f[3 + np])?,
            ma_um: num(f[4 + np])?,
            diverged: flag(f[5 + np])?,
            degraded: flag(f[6 + np])?,
            rms_true_um: num(f[7 + np])?,
            max_true_pct: num(f[8 + np])?,
        };
        // A row a run could have written: a verdict is one of ok, degraded, diverged; an error is
        // not negative, and not finite only when the run diverged.
        let sane = |v: f64| v >= 0.0 || v.is_nan();
        if (r.diverged && r.degraded)
            || ![r.rms_um, r.max_pct, r.ma_um].iter().all(|v| sane(*v) && (v.is_finite() || r.diverged))
            || !r.values.iter().all(|v| v.is_finite())
        {
            bail!("{path} line {n}: not a row `harness robust` writes: `{l}`");
        }
        // Drawn values inside their laws (uniform entries of an uncertainty set).
        for (k, law) in self.laws.iter().enumerate() {
            if let (Some((lo, hi)), Some(v)) = (law, r.values.get(k)) {
                if !(lo..=hi).contains(&v) {
                    bail!(
                        "{path}: sample {} has {} = {v}, outside its law [{lo}, {hi}]: not a row `harness robust` writes",
                        r.sample,
                        self.names.get(k).cloned().unwrap_or_default(),
                    );
                }
            }
        }
        Ok(r)
    }
}

impl Iterator for StudyRows {
    type Item = Result<SampleRow>;
    fn next(&mut self) -> Option<Result<SampleRow>> {
        let l = match self.lines.next()? {
            Ok(l) => l,
            Err(e) => return Some(Err(anyhow!("reading {}: {e}", self.path.display()))),
        };
        self.line += 1;
        Some(self.parse(&l))
    }
}

/// Read a study directory whole (robust.json and samples.csv): for studies that fit in memory.
pub fn read_study(dir: &Path) -> Result<(RobustSpec, Vec<SampleRow>)> {
    let spec = read_spec(dir)?;
    let rows = StudyRows::open(dir, &spec)?.collect::<Result<_>>()?;
    Ok((spec, rows))
}

/// The samples of shard (K, N) of a study of `n`: K, K + N, ... below n (all of them without a
/// shard), and how many there are.
pub fn shard_sample(shard: Option<(u64, u64)>, j: u64) -> u64 {
    shard.map_or(j, |(k, m)| k + j * m)
}

pub fn shard_len(n: u64, shard: Option<(u64, u64)>) -> u64 {
    match shard {
        None => n,
        Some((k, m)) => n.saturating_sub(k).div_ceil(m.max(1)),
    }
}

/// One shard's rows in a merge, checked to be exactly its samples in order.
struct ShardStream {
    rows: StudyRows,
    dir: PathBuf,
    shard: (u64, u64),
    len: u64,
    /// The next (controller, index into the shard's samples) it must give.
    next: (usize, u64),
    controllers: usize,
}

impl ShardStream {
    fn wrong(&self) -> anyhow::Error {
        anyhow!("{}: shard {}/{} does not hold exactly its samples", self.dir.display(), self.shard.0, self.shard.1)
    }

    fn pull(&mut self) -> Result<Option<SampleRow>> {
        let Some(r) = self.rows.next().transpose()? else {
            return if self.next.0 == self.controllers || self.len == 0 { Ok(None) } else { Err(self.wrong()) };
        };
        if self.next.0 >= self.controllers
            || (r.variant, r.sample) != (self.next.0, shard_sample(Some(self.shard), self.next.1))
        {
            return Err(self.wrong());
        }
        self.next.1 += 1;
        if self.next.1 == self.len {
            self.next = (self.next.0 + 1, 0);
        }
        Ok(Some(r))
    }
}

/// The study the shards are of, and each shard's (K, N): every shard of one study, each once,
/// none missing, or an error naming the shard.
fn shard_specs(shards: &[PathBuf]) -> Result<(RobustSpec, Vec<(u64, u64)>)> {
    let mut first: Option<RobustSpec> = None;
    let mut seen: Vec<(u64, u64)> = Vec::new();
    for d in shards {
        let spec = read_spec(d)?;
        if spec.partial {
            bail!("{}: this shard was interrupted (robust.json says partial); run it again", d.display());
        }
        let Some((k, n)) = spec.shard else {
            bail!("{}: not a shard (robust.json has no shard): nothing to merge", d.display());
        };
        let whole = RobustSpec { shard: None, ..spec.clone() };
        if let Some(f) = &first {
            for ((a, ha), (_, hb)) in f.inputs.iter().zip(&whole.inputs) {
                if ha != hb {
                    bail!(
                        "{}: a shard of another study: its input {a} differs in content from {}'s (edited between the \
                         shards?): run the shards again from the same inputs",
                        d.display(),
                        shards[0].display()
                    );
                }
            }
        }
        match &first {
            None => first = Some(whole.clone()),
            Some(f) if *f != whole => bail!(
                "{}: a shard of another study (scenario, samples, seed, spreads or controllers differ from {})",
                d.display(),
                shards[0].display()
            ),
            _ => {}
        }
        if seen.iter().any(|(kk, _)| *kk == k) {
            bail!("{}: shard {k}/{n} is given twice", d.display());
        }
        seen.push((k, n));
    }
    let spec = first.expect("at least one shard");
    let n = seen[0].1;
    if seen.iter().any(|(_, m)| *m != n) {
        bail!("merge: the shards were cut into different numbers of parts");
    }
    if seen.len() as u64 != n {
        let mut missing: Vec<u64> = (0..n).filter(|k| !seen.iter().any(|(kk, _)| kk == k)).collect();
        missing.truncate(8);
        bail!("merge: {} of {n} shards given; missing shard(s) {:?}", seen.len(), missing);
    }
    Ok((spec, seen))
}

/// `harness merge`: join shard directories into the unsharded result in `out` (a ResultDir),
/// streaming: one row per shard in memory.
pub fn merge(out: &Path, shards: &[PathBuf]) -> Result<Vec<SummaryRow>> {
    if shards.is_empty() {
        bail!("merge: give the shard directories to join");
    }
    let inputs: Vec<&Path> = shards.iter().map(PathBuf::as_path).collect();
    crate::util::refuse_input_as_output(out, &inputs)?;
    let (spec, seen) = shard_specs(shards)?;
    let mut streams = Vec::new();
    for (d, &shard) in shards.iter().zip(&seen) {
        let sspec = RobustSpec { shard: Some(shard), ..spec.clone() };
        streams.push(ShardStream {
            rows: StudyRows::open(d, &sspec)?,
            dir: d.clone(),
            shard,
            len: shard_len(spec.samples, Some(shard)),
            next: (0, 0),
            controllers: spec.controllers.len(),
        });
    }
    let dir = crate::util::ResultDir::create(out)?;
    let mut w = StudyWriter::create(dir.path(), &spec)?;
    // A k-way merge on (controller, sample): the smallest head first.
    let mut heads = BinaryHeap::new();
    let mut held: Vec<Option<SampleRow>> = Vec::with_capacity(streams.len());
    for (s, st) in streams.iter_mut().enumerate() {
        let r = st.pull()?;
        if let Some(r) = &r {
            heads.push(std::cmp::Reverse((r.variant, r.sample, s)));
        }
        held.push(r);
    }
    while let Some(std::cmp::Reverse((_, _, s))) = heads.pop() {
        let r = held[s].take().expect("a head is held");
        w.push(&r)?;
        if w.rows() % 65536 == 0 {
            if let Some(sig) = crate::runtime::safety::SignalGuard::pending() {
                bail!(
                    "merge: interrupted ({}) after {} rows: nothing written to {}",
                    crate::endpoint::signal_name(sig),
                    w.rows(),
                    out.display()
                );
            }
        }
        if let Some(next) = streams[s].pull()? {
            heads.push(std::cmp::Reverse((next.variant, next.sample, s)));
            held[s] = Some(next);
        }
    }
    let sum = w.finish(false)?;
    dir.commit(serde_json::json!({
        "command": crate::util::command_line(),
        "stopped": "completed",
        "merged_from": shards.iter().map(|p| p.display().to_string()).collect::<Vec<_>>(),
    }))?;
    Ok(sum)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiment::metrics::quantile;

    fn row(variant: usize, sample: u64, rms: f64, diverged: bool) -> SampleRow {
        SampleRow {
            sample,
            variant,
            values: vec![],
            rms_um: rms,
            max_pct: 1.0,
            ma_um: rms,
            diverged,
            degraded: false,
            rms_true_um: rms * 0.5,
            max_true_pct: 1.0,
        }
    }

    /// The selection's quantiles are `quantile`'s, bit for bit, including on values that crowd
    /// one bucket (which needs refining passes) and on ties and +inf.
    #[test]
    fn streamed_quantiles_are_the_sorted_ones() {
        let mut g = piezo_models::rng::Rng::new(7);
        let spread: Vec<f64> = (0..5000).map(|_| 10f64.powf(4.0 * g.uniform() - 2.0)).collect();
        // 3 * COLLECT + 17 values within one 0.3 % bucket: three refining passes.
        let crowd: Vec<f64> = (0..3 * COLLECT + 17).map(|i| 1.0 + (i % 9973) as f64 * 1e-15).collect();
        let ties = vec![0.25; 5000];
        for (case, v) in [("spread", spread), ("crowd", crowd), ("ties", ties)] {
            let mut rows: Vec<SampleRow> = v.iter().enumerate().map(|(i, &x)| row(0, i as u64, x, false)).collect();
            if case == "spread" {
                rows.extend((0..40).map(|i| row(0, 10_000 + i, 0.0, true)));
            }
            let s = summarize("c", &rows.iter().collect::<Vec<_>>());
            let rms: Vec<f64> = rows.iter().map(|r| if r.diverged { f64::INFINITY } else { r.rms_um }).collect();
            let tru: Vec<f64> = rows.iter().map(|r| if r.diverged { f64::INFINITY } else { r.rms_true_um }).collect();
            for (got, want) in [
                (s.median_rms_um, quantile(&rms, 0.5)),
                (s.p90_rms_um, quantile(&rms, 0.9)),
                (s.p99_rms_um, quantile(&rms, 0.99)),
                (s.worst_rms_um, quantile(&rms, 1.0)),
                (s.median_rms_true_um, quantile(&tru, 0.5)),
            ] {
                assert_eq!(got.to_bits(), want.to_bits(), "{case}: {got} vs {want}");
            }
            assert_eq!(s.samples, rows.len());
        }
    }

    #[test]
    fn keys_keep_the_total_order() {
        let xs = [f64::NEG_INFINITY, -1.0, -0.0, 0.0, 1e-300, 1.0, 2.0, f64::INFINITY, f64::NAN];
        for w in xs.windows(2) {
            assert!(key(w[0]) < key(w[1]), "{} {}", w[0], w[1]);
            assert_eq!(unkey(key(w[0])).to_bits(), w[0].to_bits());
        }
    }

    #[test]
    fn shards_cover_the_samples_once() {
        for n in [0u64, 1, 7, 100] {
            for m in 1..5u64 {
                let mut all: Vec<u64> = (0..m)
                    .flat_map(|k| (0..shard_len(n, Some((k, m)))).map(move |j| shard_sample(Some((k, m)), j)))
                    .collect();
                all.sort_unstable();
                assert_eq!(all, (0..n).collect::<Vec<_>>(), "n {n}, m {m}");
            }
        }
    }
}
