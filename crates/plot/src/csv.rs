//! The data behind each plot, as CSV next to its PNG (same stem, `.csv`).
use std::io::Write;
use std::path::{Path, PathBuf};

use super::PlotError;

/// `figure.png` → `figure.csv`.
pub fn csv_path(png: &Path) -> PathBuf {
    png.with_extension("csv")
}

/// One CSV cell.
#[derive(Debug, Clone)]
pub enum Cell {
    Num(f64),
    Text(String),
}

impl From<f64> for Cell {
    fn from(v: f64) -> Self {
        Cell::Num(v)
    }
}

impl From<&str> for Cell {
    fn from(v: &str) -> Self {
        Cell::Text(v.to_string())
    }
}

impl From<String> for Cell {
    fn from(v: String) -> Self {
        Cell::Text(v)
    }
}

fn quote(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// Writes `header` and `rows` to `path`. Numbers are written in Rust's shortest
/// round-trip form, so a reader gets the plotted values exactly.
pub fn write_csv(path: &Path, header: &[&str], rows: &[Vec<Cell>]) -> Result<(), PlotError> {
    let io = |e: std::io::Error| PlotError::Io {
        path: path.display().to_string(),
        cause: e.to_string(),
    };
    let f = std::fs::File::create(path).map_err(io)?;
    let mut w = std::io::BufWriter::new(f);
    let head: Vec<String> = header.iter().map(|h| quote(h)).collect();
    writeln!(w, "{}", head.join(",")).map_err(io)?;
    for row in rows {
        let cells: Vec<String> = row
            .iter()
            .map(|c| match c {
                Cell::Num(v) if v.is_finite() => format!("{v}"),
                Cell::Num(_) => String::new(),
                Cell::Text(s) => quote(s),
            })
            .collect();
        writeln!(w, "{}", cells.join(",")).map_err(io)?;
    }
    w.flush().map_err(io)
}

/// Writes numeric columns (all the same length) as CSV.
pub fn write_columns(path: &Path, header: &[&str], cols: &[&[f64]]) -> Result<(), PlotError> {
    let n = cols.iter().map(|c| c.len()).min().unwrap_or(0);
    let rows: Vec<Vec<Cell>> = (0..n)
        .map(|i| cols.iter().map(|c| Cell::Num(c[i])).collect())
        .collect();
    write_csv(path, header, &rows)
}
