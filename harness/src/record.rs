//! The one recorder: rows of a run, streamed to a CSV file through a bounded buffer and a writer
//! thread, and/or kept in memory up to a bound.
//!
//! The CSV layout is fmpy's `write_csv`: a header of double-quoted names, `"time"` first, comma
//! separated, one row per communication point. fmpy writes values with `%g` (6 significant
//! digits); we write Reals as the shortest text that round-trips the f64 exactly (zmij), Integers
//! as integers and Booleans as 0/1 (what `%g` makes of numpy booleans), so a file written here
//! reads in fmpy/numpy (`np.genfromtxt(..., names=True)`) like one of its own.
//!
//! Streaming: the loop copies each row into a chunk of a fixed pool allocated before the run; a
//! full chunk goes to the writer thread, which formats it into a temporary file beside the
//! destination and hands the chunk back. So memory does not grow with the run's length, the loop
//! never allocates, formats or writes, and a full pool (the disk slower than the loop) only
//! makes the loop wait. When the run ends, however it ends, the file is completed and renamed
//! into place: an existing file of that name is replaced only by a complete one, and only by a
//! run that completed ([`Recorder::finish_partial`] puts the rest beside it).
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender};
use std::thread::JoinHandle;

/// How a column's values are written.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ColumnKind {
    Real,
    Integer,
    Boolean,
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Column {
    pub name: String,
    pub kind: ColumnKind,
}

impl Column {
    pub fn real(name: impl Into<String>) -> Self {
        Column { name: name.into(), kind: ColumnKind::Real }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("{}: {source}", file.display())]
    Io { file: PathBuf, source: io::Error },
    #[error("{}: line {line}: {problem}", file.display())]
    Parse { file: PathBuf, line: usize, problem: String },
    #[error("{0}")]
    Limit(String),
}

/// Which variables a run records.
#[derive(Debug, Clone, PartialEq, Default)]
pub enum Columns {
    /// Nothing (metrics only).
    #[default]
    None,
    /// Every output of every component (fmpy's default for one FMU).
    Outputs,
    /// Every input and output of every component (OMSimulator's result file).
    InputsAndOutputs,
    /// These, with their CSV names.
    List(Vec<(String, (String, String))>),
}

/// What to record and where.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordSpec {
    pub columns: Columns,
    /// Record every n-th row (and always the first and the last).
    pub every: u64,
    /// Stream the rows to this CSV file.
    pub csv: Option<PathBuf>,
    /// Also keep them in memory ([`Recording`]), up to `memory_limit_bytes`.
    pub memory: bool,
    pub memory_limit_bytes: u64,
}

/// Rows kept in memory by default at most: 256 MiB (the paper suite keeps a few MiB per run).
pub const DEFAULT_MEMORY_LIMIT: u64 = 256 << 20;

impl RecordSpec {
    /// Record nothing (the metrics hook still sees every row).
    pub fn none() -> Self {
        RecordSpec {
            columns: Columns::None,
            every: 1,
            csv: None,
            memory: false,
            memory_limit_bytes: DEFAULT_MEMORY_LIMIT,
        }
    }
    pub fn to_csv(columns: Columns, path: impl Into<PathBuf>) -> Self {
        RecordSpec { csv: Some(path.into()), columns, ..Self::none() }
    }
    pub fn in_memory(columns: Columns) -> Self {
        RecordSpec { memory: true, columns, ..Self::none() }
    }
    pub fn records(&self) -> bool {
        self.columns != Columns::None && (self.csv.is_some() || self.memory)
    }
}

/// A table of rows `time, v1, v2, ...` stored row-major as f64 (Integer and Boolean values are
/// exact in an f64).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Recording {
    columns: Vec<Column>,
    data: Vec<f64>,
}

impl Recording {
    /// A recording with these value columns (time is implicit and first).
    pub fn new(columns: Vec<Column>) -> Self {
        Self { columns, data: Vec::new() }
    }

    /// Reserve room for `rows` rows (so recording in a loop does not reallocate).
    pub fn reserve_rows(&mut self, rows: usize) {
        self.data.reserve(rows * (self.columns.len() + 1));
    }

    pub fn columns(&self) -> &[Column] {
        &self.columns
    }

    /// Append a row; `values` has one entry per column.
    #[inline]
    pub fn push_row(&mut self, time: f64, values: &[f64]) {
        debug_assert_eq!(values.len(), self.columns.len());
        self.data.push(time);
        self.data.extend_from_slice(values);
    }

    /// Append a whole row (time first).
    #[inline]
    fn push_full(&mut self, row: &[f64]) {
        self.data.extend_from_slice(row);
    }

    pub fn len(&self) -> usize {
        self.data.len() / (self.columns.len() + 1)
    }

    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    /// Row `i` as `[time, v1, v2, ...]`.
    pub fn row(&self, i: usize) -> &[f64] {
        let w = self.columns.len() + 1;
        &self.data[i * w..(i + 1) * w]
    }

    pub fn time(&self) -> Vec<f64> {
        self.column_at(0)
    }

    /// The values of a column by name (`"time"` included).
    pub fn column(&self, name: &str) -> Option<Vec<f64>> {
        if name == "time" {
            return Some(self.time());
        }
        let i = self.columns.iter().position(|c| c.name == name)?;
        Some(self.column_at(i + 1))
    }

    fn column_at(&self, j: usize) -> Vec<f64> {
        let w = self.columns.len() + 1;
        self.data.chunks_exact(w).map(|r| r[j]).collect()
    }

    /// Write the CSV to any writer.
    pub fn write_csv_to(&self, w: impl Write) -> io::Result<()> {
        let kinds: Vec<ColumnKind> = self.columns.iter().map(|c| c.kind).collect();
        let mut w = BufWriter::new(w);
        write_header(&mut w, &self.columns)?;
        let mut buf = Vec::with_capacity(256);
        for row in self.data.chunks_exact(self.columns.len() + 1) {
            buf.clear();
            format_row(&mut buf, row, &kinds);
            w.write_all(&buf)?;
        }
        w.flush()
    }

    /// Write the CSV file through a temporary file and a rename (an existing file is replaced only
    /// by a complete one); parent directories are created.
    pub fn write_csv(&self, path: impl AsRef<Path>) -> Result<(), RecordError> {
        let path = path.as_ref();
        let io_err = |source| RecordError::Io { file: path.to_owned(), source };
        let mut out = Vec::new();
        self.write_csv_to(&mut out).map_err(io_err)?;
        crate::util::write_atomic(path, &out)
            .map_err(|e| RecordError::Io { file: path.to_owned(), source: io::Error::other(format!("{e:#}")) })
    }

    /// Read a CSV in this layout (or fmpy's: quoted or bare names, numbers in any float syntax).
    /// Every column reads back as Real. The first column must be `time`.
    pub fn read_csv(path: impl AsRef<Path>) -> Result<Recording, RecordError> {
        let path = path.as_ref();
        let table = read_table(path)?;
        if table.names.first().map(String::as_str) != Some("time") {
            return Err(RecordError::Parse {
                file: path.to_owned(),
                line: 1,
                problem: format!("first column is '{}', not 'time'", table.names.first().cloned().unwrap_or_default()),
            });
        }
        let columns = table.names[1..].iter().map(|n| Column::real(n.clone())).collect();
        Ok(Recording { columns, data: table.data })
    }
}

/// A numeric CSV table: header names and row-major values.
#[derive(Debug, Clone, PartialEq)]
pub struct Table {
    pub names: Vec<String>,
    pub data: Vec<f64>,
}

impl Table {
    pub fn rows(&self) -> usize {
        if self.names.is_empty() {
            0
        } else {
            self.data.len() / self.names.len()
        }
    }
    /// The column named `name` (exactly), if any.
    pub fn column(&self, name: &str) -> Option<Vec<f64>> {
        let j = self.names.iter().position(|n| n == name)?;
        Some(self.data.chunks_exact(self.names.len()).map(|r| r[j]).collect())
    }
}

/// Largest CSV file the harness reads whole (a reference table, a trace read back): 1 GiB, up to
/// a few GB of values in memory.
pub const MAX_CSV_BYTES: u64 = 1 << 30;

/// Longest line a CSV may have here (a header of many quoted names is a few kB).
pub const MAX_CSV_LINE_BYTES: usize = 1 << 20;

/// A reader that ends with an error once more than `max_total` bytes were read, or a line longer
/// than `max_line` bytes: what keeps a CSV reader's memory bounded on a device, a pipe or a binary
/// file (`/dev/zero` has no line ends at all).
pub struct BoundedReader<R> {
    inner: R,
    read: u64,
    line: usize,
    max_total: u64,
    max_line: usize,
}

impl<R: io::Read> BoundedReader<R> {
    pub fn new(inner: R, max_total: u64, max_line: usize) -> Self {
        BoundedReader { inner, read: 0, line: 0, max_total, max_line }
    }
}

impl<R: io::Read> io::Read for BoundedReader<R> {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.read += n as u64;
        if self.read > self.max_total {
            return Err(io::Error::other(format!(
                "more than {}, the most a CSV may have here",
                human_bytes(self.max_total)
            )));
        }
        for &b in &buf[..n] {
            if b == b'\n' {
                self.line = 0;
            } else {
                self.line += 1;
                if self.line > self.max_line {
                    return Err(io::Error::other(format!(
                        "a line longer than {} (is this a CSV text file?)",
                        human_bytes(self.max_line as u64)
                    )));
                }
            }
        }
        Ok(n)
    }
}

/// Read a numeric CSV with a header line (through the `csv` crate: quoted names such as
/// `"x[1,2]"` stay one column). Blank lines are skipped; every value must parse as a number
/// (`nan`, `inf` accepted); errors name the file, the line and the column.
pub fn read_table(path: &Path) -> Result<Table, RecordError> {
    let io_err = |source| RecordError::Io { file: path.to_owned(), source };
    let meta = std::fs::metadata(path).map_err(io_err)?;
    if meta.is_file() && meta.len() > MAX_CSV_BYTES {
        return Err(RecordError::Limit(format!(
            "{}: {} bytes is more than the {} GiB a CSV may have here",
            path.display(),
            meta.len(),
            MAX_CSV_BYTES >> 30
        )));
    }
    let file = std::fs::File::open(path).map_err(io_err)?;
    // Bounded even for a device or a pipe (`/dev/zero`).
    let limited = BoundedReader::new(file, MAX_CSV_BYTES, MAX_CSV_LINE_BYTES);
    let mut rd = csv::ReaderBuilder::new().has_headers(true).flexible(true).trim(csv::Trim::All).from_reader(limited);
    let perr = |line: usize, problem: String| RecordError::Parse { file: path.to_owned(), line, problem };
    let names: Vec<String> = match rd.headers() {
        Ok(h) if h.iter().any(|n| !n.is_empty()) => h.iter().map(str::to_owned).collect(),
        Ok(_) => return Err(perr(1, "empty file (no header)".into())),
        Err(e) => return Err(perr(1, csv_problem(&e))),
    };
    let mut data = Vec::new();
    let mut rec = csv::StringRecord::new();
    loop {
        match rd.read_record(&mut rec) {
            Ok(false) => break,
            Ok(true) => {}
            Err(e) => {
                let line = e.position().map(|p| p.line() as usize).unwrap_or(0);
                return Err(perr(line, csv_problem(&e)));
            }
        }
        let line = rec.position().map(|p| p.line() as usize).unwrap_or(0);
        if rec.iter().all(str::is_empty) {
            continue;
        }
        if rec.len() != names.len() {
            return Err(perr(line, format!("{} values for {} columns", rec.len(), names.len())));
        }
        for (j, s) in rec.iter().enumerate() {
            let v =
                s.parse::<f64>().map_err(|_| perr(line, format!("column '{}': '{s}' is not a number", names[j])))?;
            data.push(v);
        }
    }
    Ok(Table { names, data })
}

fn csv_problem(e: &csv::Error) -> String {
    match e.kind() {
        csv::ErrorKind::Utf8 { .. } => "not UTF-8 text".into(),
        csv::ErrorKind::Io(io) => io.to_string(),
        _ => e.to_string(),
    }
}

fn write_header(w: &mut impl Write, columns: &[Column]) -> io::Result<()> {
    write!(w, "\"time\"")?;
    for c in columns {
        write!(w, ",\"{}\"", c.name.replace('"', "\"\""))?;
    }
    writeln!(w)
}

/// One row as CSV text (the one formatter: files written in memory or streamed look alike).
#[inline]
fn format_row(buf: &mut Vec<u8>, row: &[f64], kinds: &[ColumnKind]) {
    let mut r = zmij::Buffer::new();
    push_real(buf, &mut r, row[0]);
    for (v, k) in row[1..].iter().zip(kinds) {
        buf.push(b',');
        match k {
            ColumnKind::Real => push_real(buf, &mut r, *v),
            ColumnKind::Integer | ColumnKind::Boolean => {
                let mut i = itoa::Buffer::new();
                buf.extend_from_slice(i.format(*v as i64).as_bytes());
            }
        }
    }
    buf.push(b'\n');
}

#[inline]
fn push_real(buf: &mut Vec<u8>, r: &mut zmij::Buffer, v: f64) {
    // The shortest decimal that parses back to the same f64; NaN and infinities as numpy reads them.
    if v.is_finite() {
        buf.extend_from_slice(r.format_finite(v).as_bytes());
    } else if v.is_nan() {
        buf.extend_from_slice(b"nan");
    } else if v > 0.0 {
        buf.extend_from_slice(b"inf");
    } else {
        buf.extend_from_slice(b"-inf");
    }
}

/// Rows per chunk handed to the writer thread, and chunks in the pool (allocated before the run).
const CHUNK_ROWS: usize = 2048;
const POOL: usize = 8;
/// The writer thread formats into one buffer and writes it out in blocks of this size.
const WRITE_BLOCK: usize = 1 << 18;
/// The longest text of one value and its separator: 24 characters of zmij (`-1.2345678901234567e-308`)
/// or an i64, and a comma.
const ROW_TEXT_MAX: usize = 26;

/// Memory a streamed recording of `columns` value columns holds, whatever the run's length: the
/// chunk pool (plus the chunk being filled) and the writer's buffers.
pub fn stream_memory_bytes(columns: usize) -> u64 {
    // The writer's buffer: a block and the row that crosses it.
    ((POOL + 1) * CHUNK_ROWS * (columns + 1) * 8 + WRITE_BLOCK + ROW_TEXT_MAX * (columns + 1)) as u64
}

/// A chunk of rows: always `cap` values long (filled in place, so a row costs no length
/// bookkeeping), of which the first `.1` hold rows.
type Chunk = (Vec<f64>, usize);

struct CsvStream {
    chunk: Vec<f64>,
    /// Values in `chunk` so far.
    at: usize,
    cap: usize,
    tx: Option<SyncSender<Chunk>>,
    free: Receiver<Vec<f64>>,
    join: Option<JoinHandle<io::Result<()>>>,
    tmp: PathBuf,
    dest: PathBuf,
}

/// Where a finished recording went.
#[derive(Debug, Default)]
pub struct RecordOutput {
    pub rows: u64,
    pub recording: Option<Recording>,
    /// The CSV written (complete, in place).
    pub file: Option<PathBuf>,
}

/// The running recorder (see the module documentation).
pub struct Recorder {
    columns: Vec<Column>,
    width: usize,
    mem: Option<Recording>,
    csv: Option<CsvStream>,
    rows: u64,
    /// The row slot when the rows go nowhere.
    spare: Vec<f64>,
}

impl Recorder {
    /// Start recording `columns` (time is implicit) for about `planned_rows` rows: checks the
    /// memory bound and the free disk space first, creates the CSV's directory and starts the
    /// writer thread.
    pub fn start(columns: Vec<Column>, spec: &RecordSpec, planned_rows: u64) -> Result<Recorder, RecordError> {
        let width = columns.len() + 1;
        let mem = if spec.memory {
            let bytes = planned_rows.saturating_mul(width as u64 * 8);
            if bytes > spec.memory_limit_bytes {
                return Err(RecordError::Limit(format!(
                    "keeping {planned_rows} rows of {width} values in memory needs {}, more than the {} allowed: \
                     record to a file, record fewer columns, or decimate (record_every / --record-every)",
                    human_bytes(bytes),
                    human_bytes(spec.memory_limit_bytes)
                )));
            }
            let mut r = Recording::new(columns.clone());
            r.reserve_rows(planned_rows as usize);
            Some(r)
        } else {
            None
        };
        let csv = match &spec.csv {
            Some(dest) => Some(CsvStream::start(dest, &columns, planned_rows)?),
            None => None,
        };
        Ok(Recorder { columns, width, mem, csv, rows: 0, spare: vec![0.0; width] })
    }

    pub fn columns(&self) -> &[Column] {
        &self.columns
    }

    /// Append one row (time first, then the columns).
    #[inline]
    pub fn push(&mut self, row: &[f64]) -> Result<(), RecordError> {
        debug_assert_eq!(row.len(), self.width);
        self.rows += 1;
        if let Some(m) = &mut self.mem {
            m.push_full(row);
        }
        if let Some(c) = &mut self.csv {
            c.chunk[c.at..c.at + row.len()].copy_from_slice(row);
            c.at += row.len();
            if c.at >= c.cap {
                c.flush_chunk()?;
            }
        }
        Ok(())
    }

    /// The slot of the next row (time first, then the columns), to be written in place and then
    /// appended by [`Recorder::commit_row`]: no copy through an intermediate row.
    #[inline(always)]
    pub fn row_slot(&mut self) -> &mut [f64] {
        let w = self.width;
        match (&mut self.csv, &mut self.mem) {
            (Some(c), _) => &mut c.chunk[c.at..c.at + w],
            (None, Some(m)) => {
                let at = m.data.len();
                m.data.resize(at + w, 0.0);
                &mut m.data[at..]
            }
            (None, None) => &mut self.spare,
        }
    }

    /// Append the row written into [`Recorder::row_slot`].
    #[inline]
    pub fn commit_row(&mut self) -> Result<(), RecordError> {
        self.rows += 1;
        if let Some(c) = &mut self.csv {
            let row = &c.chunk[c.at..c.at + self.width];
            if let Some(m) = &mut self.mem {
                m.push_full(row);
            }
            c.at += self.width;
            if c.at >= c.cap {
                c.flush_chunk()?;
            }
        }
        Ok(())
    }

    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// Complete the file (everything pushed so far) and rename it into place.
    pub fn finish(self) -> Result<RecordOutput, RecordError> {
        self.finish_as(false)
    }

    /// Complete the file of a run that stopped early: renamed into place when nothing is there,
    /// else beside it ([`crate::util::partial_path`]), so an earlier result survives.
    pub fn finish_partial(self) -> Result<RecordOutput, RecordError> {
        self.finish_as(true)
    }

    fn finish_as(mut self, partial: bool) -> Result<RecordOutput, RecordError> {
        let file = match self.csv.take() {
            Some(c) => Some(c.finish(partial)?),
            None => None,
        };
        Ok(RecordOutput { rows: self.rows, recording: self.mem.take(), file })
    }
}

impl CsvStream {
    fn start(dest: &Path, columns: &[Column], planned_rows: u64) -> Result<CsvStream, RecordError> {
        let io_err = |source| RecordError::Io { file: dest.to_owned(), source };
        crate::util::refuse_special_output(dest).map_err(|e| RecordError::Limit(format!("{e:#}")))?;
        let dir = dest.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
        crate::util::sweep_dead_partials(dir);
        std::fs::create_dir_all(dir).map_err(io_err)?;
        // About 20 characters per value: check the disk before the run, not when it is full.
        let need = planned_rows.saturating_mul((columns.len() as u64 + 1) * 20);
        if let Some(free) = free_bytes(dir) {
            if need > free {
                return Err(RecordError::Limit(format!(
                    "{}: {planned_rows} rows of {} columns need about {}, but only {} are free on that disk: \
                     record less: fewer columns, a shorter run, or decimated rows (record_every / --record-every where the command has it)",
                    dest.display(),
                    columns.len() + 1,
                    human_bytes(need),
                    human_bytes(free)
                )));
            }
        }
        let name = dest.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "trace.csv".into());
        let tmp = dir.join(format!(".{name}.partial-{}-{}", std::process::id(), unique()));
        let file = std::fs::OpenOptions::new().write(true).create_new(true).open(&tmp).map_err(io_err)?;
        let width = columns.len() + 1;
        let cap = CHUNK_ROWS * width;
        let (tx, rx) = sync_channel::<Chunk>(POOL);
        let (free_tx, free) = sync_channel::<Vec<f64>>(POOL + 1);
        for _ in 0..POOL {
            let _ = free_tx.send(vec![0.0; cap]);
        }
        let kinds: Vec<ColumnKind> = columns.iter().map(|c| c.kind).collect();
        let header_cols = columns.to_vec();
        let join = std::thread::Builder::new()
            .name("trace-writer".into())
            .spawn(move || -> io::Result<()> {
                // Formatted straight into one buffer and written in large blocks: formatting is
                // the writer's whole cost, so no second copy through a BufWriter.
                let mut w = file;
                let mut buf = Vec::with_capacity(WRITE_BLOCK + ROW_TEXT_MAX * width);
                write_header(&mut buf, &header_cols)?;
                while let Ok((chunk, n)) = rx.recv() {
                    for row in chunk[..n].chunks_exact(width) {
                        format_row(&mut buf, row, &kinds);
                        if buf.len() >= WRITE_BLOCK {
                            w.write_all(&buf)?;
                            buf.clear();
                        }
                    }
                    let _ = free_tx.send(chunk);
                }
                // Complete and renamed into place, not fsync'ed: an interrupt or a crash of the
                // harness never leaves a partial file under the name; a crash of the machine may
                // (as with fmpy's and OMSimulator's result files). A fsync of a trace costs more
                // than the run that wrote it here.
                w.write_all(&buf)
            })
            .map_err(|e| io_err(io::Error::other(format!("cannot start the trace writer: {e}"))))?;
        let chunk = free.recv().map_err(|_| io_err(io::Error::other("trace writer pool")))?;
        Ok(CsvStream { chunk, at: 0, cap, tx: Some(tx), free, join: Some(join), tmp, dest: dest.to_owned() })
    }

    fn flush_chunk(&mut self) -> Result<(), RecordError> {
        let next = match self.free.recv() {
            Ok(c) => c,
            Err(_) => return Err(self.writer_error()),
        };
        let full = std::mem::replace(&mut self.chunk, next);
        let n = std::mem::take(&mut self.at);
        if let Some(tx) = &self.tx {
            if tx.send((full, n)).is_err() {
                return Err(self.writer_error());
            }
        }
        Ok(())
    }

    /// The writer stopped: take its error (the temporary file is removed when this is dropped).
    fn writer_error(&mut self) -> RecordError {
        self.tx = None;
        let e = match self.join.take().map(|j| j.join()) {
            Some(Ok(Err(e))) => e,
            Some(Err(_)) => io::Error::other("the trace writer panicked"),
            _ => io::Error::other("the trace writer stopped"),
        };
        RecordError::Io { file: self.dest.clone(), source: e }
    }

    fn finish(mut self, partial: bool) -> Result<PathBuf, RecordError> {
        if self.at > 0 {
            let rest = (std::mem::take(&mut self.chunk), self.at);
            if let Some(tx) = &self.tx {
                if tx.send(rest).is_err() {
                    return Err(self.writer_error());
                }
            }
        }
        self.tx = None;
        let res = match self.join.take().map(|j| j.join()) {
            Some(Ok(r)) => r,
            Some(Err(_)) => Err(io::Error::other("the trace writer panicked")),
            None => Err(io::Error::other("the trace writer stopped")),
        };
        res.map_err(|source| RecordError::Io { file: self.dest.clone(), source })?;
        let io_err = |source| RecordError::Io { file: self.dest.clone(), source };
        std::fs::set_permissions(&self.tmp, std::os::unix::fs::PermissionsExt::from_mode(0o644)).map_err(io_err)?;
        let dest = if partial { crate::util::partial_path(&self.dest) } else { self.dest.clone() };
        crate::util::rename_into_place(&self.tmp, &dest)
            .map_err(|e| RecordError::Limit(crate::util::error_text(e.as_ref())))?;
        self.dest = PathBuf::new();
        Ok(dest)
    }
}

impl Drop for CsvStream {
    fn drop(&mut self) {
        // Not finished (an error): stop the writer and remove the partial file; whatever was at
        // the destination stays as it was.
        self.tx = None;
        if let Some(j) = self.join.take() {
            let _ = j.join();
        }
        if !self.dest.as_os_str().is_empty() {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

fn unique() -> u64 {
    use std::sync::atomic::{AtomicU64, Ordering};
    static N: AtomicU64 = AtomicU64::new(0);
    N.fetch_add(1, Ordering::Relaxed)
}

/// Free bytes for an unprivileged writer on the file system of `dir`.
pub fn free_bytes(dir: &Path) -> Option<u64> {
    let st = rustix::fs::statvfs(dir).ok()?;
    Some(st.f_bavail.saturating_mul(st.f_frsize))
}

pub use crate::util::human_bytes;

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Recording {
        let mut r = Recording::new(vec![
            Column { name: "x".into(), kind: ColumnKind::Real },
            Column { name: "n".into(), kind: ColumnKind::Integer },
            Column { name: "on".into(), kind: ColumnKind::Boolean },
        ]);
        r.push_row(0.0, &[0.1 + 0.2, 3.0, 1.0]);
        r.push_row(1e-4, &[-1.0e-300, -7.0, 0.0]);
        r
    }

    #[test]
    fn csv_layout_matches_fmpy_header_and_round_trips() {
        let r = sample();
        let mut out = Vec::new();
        r.write_csv_to(&mut out).unwrap();
        let text = String::from_utf8(out).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines[0], r#""time","x","n","on""#);
        assert_eq!(lines[1], "0.0,0.30000000000000004,3,1");
        assert_eq!(lines[2], "0.0001,-1e-300,-7,0");
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("r.csv");
        r.write_csv(&p).unwrap();
        let back = Recording::read_csv(&p).unwrap();
        assert_eq!(back.len(), 2);
        assert_eq!(back.column("x").unwrap(), vec![0.1 + 0.2, -1.0e-300]);
        assert_eq!(back.column("n").unwrap(), vec![3.0, -7.0]);
        assert_eq!(back.time(), vec![0.0, 1e-4]);
    }

    #[test]
    fn read_rejects_bad_files() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("bad.csv");
        std::fs::write(&p, "\"t\",\"x\"\n0,1\n").unwrap();
        assert!(Recording::read_csv(&p).unwrap_err().to_string().contains("not 'time'"));
        std::fs::write(&p, "\"time\",\"x\"\n0,abc\n").unwrap();
        let e = Recording::read_csv(&p).unwrap_err().to_string();
        assert!(e.contains("line 2") && e.contains("'abc'") && e.contains("column 'x'"), "{e}");
        std::fs::write(&p, "").unwrap();
        assert!(Recording::read_csv(&p).unwrap_err().to_string().contains("no header"));
    }

    #[test]
    fn quoted_names_with_commas_round_trip() {
        let mut r = Recording::new(vec![Column::real("x[1,2]"), Column::real("say \"hi\"")]);
        r.push_row(0.5, &[1.0, f64::INFINITY]);
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("q.csv");
        r.write_csv(&p).unwrap();
        let back = Recording::read_csv(&p).unwrap();
        assert_eq!(back.columns(), r.columns());
        assert_eq!(back.row(0), &[0.5, 1.0, f64::INFINITY]);
    }

    #[test]
    fn streamed_file_equals_the_in_memory_one_and_replaces_atomically() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("sub/s.csv");
        let cols = vec![Column::real("a"), Column { name: "k".into(), kind: ColumnKind::Integer }];
        let spec = RecordSpec { memory: true, ..RecordSpec::to_csv(Columns::Outputs, &p) };
        let n = 3 * CHUNK_ROWS as u64 + 17;
        let mut rec = Recorder::start(cols.clone(), &spec, n).unwrap();
        for i in 0..n {
            rec.push(&[i as f64 * 1e-4, (i as f64).sin(), (i % 7) as f64]).unwrap();
        }
        // While the run goes on, the destination does not exist yet (only a partial file beside it).
        assert!(!p.exists());
        let out = rec.finish().unwrap();
        assert_eq!(out.rows, n);
        let mem = out.recording.unwrap();
        let mut expect = Vec::new();
        mem.write_csv_to(&mut expect).unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), expect);
        assert_eq!(list(p.parent().unwrap()), vec!["s.csv".to_string()], "no partial file left");

        // A recorder dropped before finishing (an error) leaves the old file as it was.
        let mut rec = Recorder::start(cols, &RecordSpec::to_csv(Columns::Outputs, &p), 10).unwrap();
        rec.push(&[0.0, 1.0, 2.0]).unwrap();
        drop(rec);
        assert_eq!(std::fs::read(&p).unwrap(), expect);
        assert_eq!(list(p.parent().unwrap()), vec!["s.csv".to_string()]);
    }

    #[test]
    fn a_partial_recording_goes_beside_an_earlier_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("r.csv");
        let cols = vec![Column::real("a")];
        let write = |partial: bool, rows: u64| {
            let mut rec = Recorder::start(cols.clone(), &RecordSpec::to_csv(Columns::Outputs, &p), rows).unwrap();
            for i in 0..rows {
                rec.push(&[i as f64, 1.0]).unwrap();
            }
            if partial {
                rec.finish_partial().unwrap()
            } else {
                rec.finish().unwrap()
            }
        };
        // Nothing there yet: a partial recording takes the name itself.
        assert_eq!(write(true, 3).file.as_deref(), Some(p.as_path()));
        let out = write(false, 5);
        assert_eq!(out.file.as_deref(), Some(p.as_path()));
        let complete = std::fs::read(&p).unwrap();
        // An earlier result there: the partial one goes beside it, the earlier one stays whole.
        let out = write(true, 2);
        assert_eq!(out.file.as_deref(), Some(dir.path().join("r.partial.csv").as_path()));
        assert_eq!(std::fs::read(&p).unwrap(), complete);
        assert_eq!(Recording::read_csv(dir.path().join("r.partial.csv")).unwrap().len(), 2);
        assert_eq!(list(dir.path()), vec!["r.csv".to_string(), "r.partial.csv".to_string()]);
    }

    #[test]
    fn bounded_reader_stops_long_lines_and_large_inputs() {
        use std::io::Read;
        let mut buf = Vec::new();
        let e = BoundedReader::new(std::io::repeat(0), 1 << 30, 1000).read_to_end(&mut buf).unwrap_err();
        assert!(e.to_string().contains("a line longer than"), "{e}");
        assert!(buf.len() < 1 << 16, "stopped within a buffer of the limit: {} bytes", buf.len());
        let lines = std::io::repeat(b'\n');
        let e = BoundedReader::new(lines, 10_000, 1000).read_to_end(&mut Vec::new()).unwrap_err();
        assert!(e.to_string().contains("more than"), "{e}");
        let mut ok = String::new();
        BoundedReader::new(&b"time,x\n0,1\n"[..], 100, 10).read_to_string(&mut ok).unwrap();
        assert_eq!(ok, "time,x\n0,1\n");
    }

    #[test]
    fn limits_are_checked_before_the_run() {
        let spec = RecordSpec { memory_limit_bytes: 1000, ..RecordSpec::in_memory(Columns::Outputs) };
        let e = Recorder::start(vec![Column::real("a")], &spec, 1000).err().unwrap().to_string();
        assert!(e.contains("in memory") && e.contains("record_every"), "{e}");
        let dir = tempfile::tempdir().unwrap();
        let spec = RecordSpec::to_csv(Columns::Outputs, dir.path().join("big.csv"));
        let e = Recorder::start(vec![Column::real("a")], &spec, u64::MAX / 64).err().unwrap().to_string();
        assert!(e.contains("are free on that disk"), "{e}");
        assert!(list(dir.path()).is_empty());
    }

    fn list(d: &Path) -> Vec<String> {
        let mut v: Vec<String> =
            std::fs::read_dir(d).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
        v.sort();
        v
    }
}
