//! Recorded results and their CSV form.
//!
//! The layout is fmpy's `write_csv`: a header of double-quoted names, `"time"` first, comma
//! separated, one row per communication point. fmpy writes values with `%g` (6 significant
//! digits); we write Reals as the shortest text that round-trips the f64 exactly (Rust's `{:?}`),
//! Integers as integers and Booleans as 0/1 (what `%g` makes of numpy booleans), so a file
//! written here reads in fmpy/numpy (`np.genfromtxt(..., names=True)`) like one of its own.
use std::io::{self, BufRead, BufWriter, Write};
use std::path::Path;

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

/// A table of rows `time, v1, v2, ...` stored row-major as f64 (Integer and Boolean values are
/// exact in an f64).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Recording {
    columns: Vec<Column>,
    data: Vec<f64>,
}

#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("{}: {source}", file.display())]
    Io { file: std::path::PathBuf, source: io::Error },
    #[error("{}: line {line}: {problem}", file.display())]
    Parse { file: std::path::PathBuf, line: usize, problem: String },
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
        let mut w = BufWriter::new(w);
        write!(w, "\"time\"")?;
        for c in &self.columns {
            write!(w, ",\"{}\"", c.name.replace('"', "\"\""))?;
        }
        writeln!(w)?;
        let width = self.columns.len() + 1;
        for row in self.data.chunks_exact(width) {
            write_real(&mut w, row[0])?;
            for (c, v) in self.columns.iter().zip(&row[1..]) {
                w.write_all(b",")?;
                match c.kind {
                    ColumnKind::Real => write_real(&mut w, *v)?,
                    ColumnKind::Integer | ColumnKind::Boolean => write!(w, "{}", *v as i64)?,
                }
            }
            w.write_all(b"\n")?;
        }
        w.flush()
    }

    /// Write the CSV file (created or truncated).
    pub fn write_csv(&self, path: impl AsRef<Path>) -> Result<(), RecordError> {
        let path = path.as_ref();
        let io_err = |source| RecordError::Io { file: path.to_owned(), source };
        let f = std::fs::File::create(path).map_err(io_err)?;
        self.write_csv_to(f).map_err(io_err)
    }

    /// Read a CSV in this layout (or fmpy's: quoted or bare names, numbers in any float syntax).
    /// Every column reads back as Real.
    pub fn read_csv(path: impl AsRef<Path>) -> Result<Recording, RecordError> {
        let path = path.as_ref();
        let perr = |line: usize, problem: String| RecordError::Parse { file: path.to_owned(), line, problem };
        let f = std::fs::File::open(path).map_err(|source| RecordError::Io { file: path.to_owned(), source })?;
        let mut lines = io::BufReader::new(f).lines();
        let header = match lines.next() {
            Some(Ok(h)) => h,
            Some(Err(source)) => return Err(RecordError::Io { file: path.to_owned(), source }),
            None => return Err(perr(1, "empty file (no header)".into())),
        };
        let names: Vec<String> = header.split(',').map(|s| s.trim().trim_matches('"').replace("\"\"", "\"")).collect();
        if names.first().map(String::as_str) != Some("time") {
            return Err(perr(
                1,
                format!("first column is '{}', not 'time'", names.first().cloned().unwrap_or_default()),
            ));
        }
        let columns = names[1..].iter().map(|n| Column { name: n.clone(), kind: ColumnKind::Real }).collect();
        let mut rec = Recording::new(columns);
        for (i, line) in lines.enumerate() {
            let line = line.map_err(|source| RecordError::Io { file: path.to_owned(), source })?;
            if line.trim().is_empty() {
                continue;
            }
            let vals: Vec<f64> = line
                .split(',')
                .map(|s| s.trim().parse::<f64>())
                .collect::<Result<_, _>>()
                .map_err(|e| perr(i + 2, format!("not a number ({e})")))?;
            if vals.len() != names.len() {
                return Err(perr(i + 2, format!("{} values for {} columns", vals.len(), names.len())));
            }
            rec.data.extend_from_slice(&vals);
        }
        Ok(rec)
    }
}

fn write_real(w: &mut impl Write, v: f64) -> io::Result<()> {
    // `{:?}` is the shortest decimal that parses back to the same f64 (exponent form for very
    // small or large magnitudes); NaN and infinities as numpy reads them.
    if v.is_nan() {
        w.write_all(b"nan")
    } else if v.is_infinite() {
        w.write_all(if v > 0.0 { b"inf" } else { b"-inf" })
    } else {
        write!(w, "{v:?}")
    }
}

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
        assert!(Recording::read_csv(&p).unwrap_err().to_string().contains("line 2"));
    }
}
