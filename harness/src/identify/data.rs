//! Reading and checking an identification record: columns time, u, x (s, V, µm).
//!
//! Every error names the file, the line (1-based, as an editor shows it) and the column.
// Negated comparisons are deliberate: they also reject NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use std::path::Path;

/// A uniformly sampled record: `u[k]` is the input applied (and held) from `t0 + k ts`, `x[k]` the
/// output measured at that instant (the convention of [`piezo_models::duhem::simulate_zoh`]).
#[derive(Clone, Debug, PartialEq)]
pub struct Record {
    /// Where it came from (file name or "memory"), for error messages.
    pub source: String,
    pub t0: f64,
    pub ts: f64,
    pub u: Vec<f64>,
    pub x: Vec<f64>,
}

impl Record {
    pub fn new(source: impl Into<String>, t0: f64, ts: f64, u: Vec<f64>, x: Vec<f64>) -> Record {
        Record { source: source.into(), t0, ts, u, x }
    }
    pub fn len(&self) -> usize {
        self.u.len()
    }
    pub fn is_empty(&self) -> bool {
        self.u.is_empty()
    }
    /// Time of sample k.
    pub fn time(&self, k: usize) -> f64 {
        self.t0 + k as f64 * self.ts
    }
}

/// Column names in the CSV header.
#[derive(Clone, Debug, PartialEq)]
pub struct DataColumns {
    pub time: String,
    pub u: String,
    pub x: String,
}

impl Default for DataColumns {
    fn default() -> Self {
        DataColumns { time: "time".into(), u: "u".into(), x: "x".into() }
    }
}

/// How strictly the time column is checked.
#[derive(Clone, Debug, PartialEq)]
pub struct ReadOptions {
    /// Largest allowed |dt - Ts| / Ts of any step, Ts the mean step.
    pub dt_tol: f64,
    /// Skip the uniformity check (rows are consecutive samples at the mean step; for wall-clock
    /// time stamps with jitter). Time must still increase strictly.
    pub assume_uniform: bool,
}

impl Default for ReadOptions {
    fn default() -> Self {
        ReadOptions { dt_tol: 0.01, assume_uniform: false }
    }
}

/// Why a record cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    #[error("{file}: cannot read: {message}")]
    Io { file: String, message: String },
    #[error("{file}: line {line}: malformed CSV: {message}")]
    Csv { file: String, line: u64, message: String },
    #[error("{file}: no column `{column}` in the header (columns: {available}); map it with --{option}")]
    MissingColumn { file: String, column: String, available: String, option: &'static str },
    #[error("{file}: line {line}, column `{column}`: `{text}` is not a number")]
    Parse { file: String, line: u64, column: String, text: String },
    #[error("{file}: line {line}, column `{column}`: value is {value} (NaN and infinities are not allowed)")]
    NotFinite { file: String, line: u64, column: String, value: f64 },
    #[error(
        "{file}: line {line}: time does not increase strictly ({t} after {prev}); the record must be in \
         time order with one row per sample"
    )]
    TimeNotIncreasing { file: String, line: u64, prev: f64, t: f64 },
    #[error(
        "{file}: line {line}: non-uniform sampling: step {dt} s differs from the mean step {ts} s by more \
         than {tol_pct}% (resample the record to a fixed step, raise --dt-tol, or pass --assume-uniform \
         if the rows are consecutive samples with jittery time stamps)"
    )]
    NonUniform { file: String, line: u64, dt: f64, ts: f64, tol_pct: f64 },
    #[error("{file}: {n} data row(s): a record needs many samples (a header line, then one row per sample)")]
    NoData { file: String, n: usize },
    #[error("{file}: too short: {n} samples, the fit of {n_params} parameters needs at least {min}")]
    TooShort { file: String, n: usize, n_params: usize, min: usize },
    #[error("{file}: column `{column}` is constant ({value}): {why}")]
    Constant { file: String, column: String, value: f64, why: &'static str },
    #[error("{file}: sample {k}: {what} is {value} (NaN and infinities are not allowed)")]
    SampleNotFinite { file: String, k: usize, what: &'static str, value: f64 },
    #[error("{file}: sample time {ts} s is not a positive finite number")]
    BadStep { file: String, ts: f64 },
    #[error("{file}: u has {nu} samples but x has {nx}")]
    LengthMismatch { file: String, nu: usize, nx: usize },
    #[error("{file}: --{a} and --{b} both name column `{column}`: they must be different columns")]
    SameColumn { file: String, column: String, a: &'static str, b: &'static str },
    #[error(
        "{file}: more than {max} data rows, the most a fit takes here (see `harness identify --help`): \
         decimate the record or fit a part of it"
    )]
    TooManyRows { file: String, max: usize },
}

/// What looks wrong in a record without making it unusable: one line each, for the command to
/// print as warnings. The units are the harness's: u in V at the DAC (0-10 V, before the 15x
/// amplifier), x in µm.
pub fn warnings(rec: &Record) -> Vec<String> {
    let mut w = Vec::new();
    let range = |v: &[f64]| v.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| (a.min(x), b.max(x)));
    let (u_lo, u_hi) = range(&rec.u);
    if u_lo < 0.0 || u_hi > 10.0 {
        w.push(format!(
            "{}: u spans {u_lo} .. {u_hi} V, outside the stage's 0-10 V: u must be the DAC voltage (before the \
             15x amplifier), in V",
            rec.source
        ));
    }
    let (x_lo, x_hi) = range(&rec.x);
    // A stage moves micrometres (the nominal one 36 µm over 0-9 V); a span under 10 nm is the
    // sensor noise of a stage at rest, or x in metres (36 µm = 3.6e-5).
    if x_hi - x_lo < 0.01 {
        w.push(format!(
            "{}: x spans only {:e} µm ({x_lo} .. {x_hi}): x must be in µm (is it in metres or millimetres?)",
            rec.source,
            x_hi - x_lo
        ));
    }
    if !rec.u.is_empty() && rec.u == rec.x {
        w.push(format!("{}: the u and x columns hold the same values: is one column given twice?", rec.source));
    }
    w
}

/// Read `path` (CSV with a header; lines starting with `#` are comments) into a uniform record.
pub fn read_csv(path: &Path, cols: &DataColumns, opts: &ReadOptions) -> Result<Record, DataError> {
    let file = path.display().to_string();
    let io = |message: String| DataError::Io { file: file.clone(), message };
    let f = std::fs::File::open(path).map_err(|e| io(e.to_string()))?;
    if f.metadata().is_ok_and(|m| m.is_dir()) {
        return Err(io("it is a directory".into()));
    }
    // Bounded for devices and pipes too: the rows a fit can take, a few hundred bytes each.
    let max_bytes = (crate::identify::fit::MAX_FIT_SAMPLES as u64 + 1) * 1024;
    let bounded = crate::record::BoundedReader::new(f, max_bytes, crate::record::MAX_CSV_LINE_BYTES);
    let mut rdr = csv::ReaderBuilder::new()
        .comment(Some(b'#'))
        .trim(csv::Trim::All)
        .flexible(false)
        .from_reader(std::io::BufReader::new(bounded));
    let csv_err = |e: csv::Error| {
        let line = e.position().map(|p| p.line()).unwrap_or(0);
        match e.kind() {
            csv::ErrorKind::Io(_) => io(e.to_string()),
            _ => DataError::Csv { file: file.clone(), line, message: e.to_string() },
        }
    };
    let header = rdr.headers().map_err(csv_err)?.clone();
    let find = |name: &str, option: &'static str| {
        header.iter().position(|h| h == name).ok_or_else(|| DataError::MissingColumn {
            file: file.clone(),
            column: name.to_string(),
            available: header.iter().map(|h| format!("`{h}`")).collect::<Vec<_>>().join(", "),
            option,
        })
    };
    for (a, b, oa, ob) in [
        (&cols.time, &cols.u, "time-col", "u-col"),
        (&cols.time, &cols.x, "time-col", "x-col"),
        (&cols.u, &cols.x, "u-col", "x-col"),
    ] {
        if a == b {
            return Err(DataError::SameColumn { file: file.clone(), column: a.clone(), a: oa, b: ob });
        }
    }
    let idx = [find(&cols.time, "time-col")?, find(&cols.u, "u-col")?, find(&cols.x, "x-col")?];
    let names = [&cols.time, &cols.u, &cols.x];

    let (mut t, mut u, mut x) = (Vec::new(), Vec::new(), Vec::new());
    let mut lines = Vec::new();
    for rec in rdr.records() {
        let rec = rec.map_err(csv_err)?;
        let line = rec.position().map(|p| p.line()).unwrap_or(0);
        let mut vals = [0.0; 3];
        for (v, (&i, name)) in vals.iter_mut().zip(idx.iter().zip(names)) {
            let text = rec.get(i).unwrap_or("");
            *v = text.parse::<f64>().map_err(|_| DataError::Parse {
                file: file.clone(),
                line,
                column: name.to_string(),
                text: text.to_string(),
            })?;
            if !v.is_finite() {
                return Err(DataError::NotFinite { file: file.clone(), line, column: name.to_string(), value: *v });
            }
        }
        if t.len() >= crate::identify::fit::MAX_FIT_SAMPLES {
            return Err(DataError::TooManyRows { file: file.clone(), max: crate::identify::fit::MAX_FIT_SAMPLES });
        }
        t.push(vals[0]);
        u.push(vals[1]);
        x.push(vals[2]);
        lines.push(line);
    }
    if t.len() < 2 {
        return Err(DataError::NoData { file, n: t.len() });
    }
    for k in 1..t.len() {
        if !(t[k] > t[k - 1]) {
            return Err(DataError::TimeNotIncreasing { file, line: lines[k], prev: t[k - 1], t: t[k] });
        }
    }
    let ts = (t[t.len() - 1] - t[0]) / (t.len() - 1) as f64;
    if !opts.assume_uniform {
        for k in 1..t.len() {
            let dt = t[k] - t[k - 1];
            if (dt - ts).abs() > opts.dt_tol * ts {
                return Err(DataError::NonUniform { file, line: lines[k], dt, ts, tol_pct: 100.0 * opts.dt_tol });
            }
        }
    }
    Ok(Record { source: file, t0: t[0], ts, u, x })
}

/// Checks of a record in memory (whatever its origin): finite values, a positive step, enough
/// samples for `n_params`, an input that moves and an output that responds.
pub fn check_record(rec: &Record, n_params: usize) -> Result<(), DataError> {
    let file = rec.source.clone();
    if !(rec.ts.is_finite() && rec.ts > 0.0) {
        return Err(DataError::BadStep { file, ts: rec.ts });
    }
    if rec.u.len() != rec.x.len() {
        return Err(DataError::LengthMismatch { file, nu: rec.u.len(), nx: rec.x.len() });
    }
    for (what, v) in [("u", &rec.u), ("x", &rec.x)] {
        if let Some((k, &value)) = v.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(DataError::SampleNotFinite { file, k, what, value });
        }
    }
    // Twenty samples per parameter at least, and 200 in all: fewer cannot average out sensor noise.
    let min = (20 * n_params).max(200);
    if rec.len() < min {
        return Err(DataError::TooShort { file, n: rec.len(), n_params, min });
    }
    let span = |v: &[f64]| {
        let (lo, hi) = v.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| (a.min(x), b.max(x)));
        (lo, hi - lo)
    };
    let (u_lo, u_span) = span(&rec.u);
    if u_span <= 1e-9 * (1.0 + u_lo.abs()) {
        return Err(DataError::Constant {
            file,
            column: "u".into(),
            value: u_lo,
            why: "the input never moves, so the record holds no information about the model",
        });
    }
    let (x_lo, x_span) = span(&rec.x);
    if x_span <= 1e-12 * (1.0 + x_lo.abs()) {
        return Err(DataError::Constant {
            file,
            column: "x".into(),
            value: x_lo,
            why: "the output never responds (is the sensor connected?)",
        });
    }
    Ok(())
}
