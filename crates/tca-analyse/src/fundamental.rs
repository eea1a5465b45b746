//! `fundamental.csv` and the fundamental diagrams, for sweeps (one row per
//! simulated point, written by `tca-study`) and batch analyses (one row per
//! recording, [`crate::batch`]).
//!
//! A layout of the file is a table of [`Column`]s: each column's name and
//! the function that fills its cell from a typed row, so the header and the
//! rows are made from one list and cannot drift apart, and nothing reads the
//! file back. [`write_csv`] is the one writer and [`draw_fundamental`] draws
//! the (k, q) and (k, v_s) diagrams of both.

use std::io;
use std::path::Path;

use crate::plot::{Curve, Lines, lines_png_svg};

/// One column of a CSV layout over rows of type `R`.
pub struct Column<R> {
    /// The header's name of the column.
    pub name: &'static str,
    /// The cell of a row, as written (already quoted if it needs it).
    pub cell: fn(&R) -> String,
}

/// The header line of a layout, without its newline.
pub fn header<R>(columns: &[Column<R>]) -> String {
    let names: Vec<&str> = columns.iter().map(|c| c.name).collect();
    names.join(",")
}

/// Appends one row (and its newline) to `out`.
pub fn push_row<R>(columns: &[Column<R>], row: &R, out: &mut String) {
    for (i, c) in columns.iter().enumerate() {
        if i > 0 {
            out.push(',');
        }
        out.push_str(&(c.cell)(row));
    }
    out.push('\n');
}

/// The whole file: the header, then one line per row in the given order.
pub fn write_csv<'a, R: 'a>(
    columns: &[Column<R>],
    rows: impl IntoIterator<Item = &'a R>,
) -> String {
    let mut out = header(columns);
    out.push('\n');
    for r in rows {
        push_row(columns, r, &mut out);
    }
    out
}

/// A number's cell, or an empty cell for none.
pub fn optional(x: Option<f64>) -> String {
    x.map(|x| x.to_string()).unwrap_or_default()
}

/// Quotes a CSV field if it needs it.
pub fn quoted(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.into()
    }
}

/// One point of a curve of both diagrams, with the half-widths of its
/// error bars (NaN: none).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DiagramPoint {
    /// Global density k.
    pub density: f64,
    /// Flow q in vehicles per hour.
    pub flow: f64,
    /// Half-width of the flow's error bar.
    pub flow_error: f64,
    /// Space-mean speed v_s in cells per second.
    pub speed: f64,
    /// Half-width of the speed's error bar.
    pub speed_error: f64,
}

/// One parameter set's curve in both diagrams, its points in drawing order.
#[derive(Debug, Clone, PartialEq)]
pub struct DiagramCurve {
    /// Legend entry.
    pub label: String,
    /// Points, drawn in this order.
    pub points: Vec<DiagramPoint>,
}

/// Draws `fundamental_kq` and `fundamental_kv` (PNG and SVG) into `out`.
/// An error names the stem of the diagram that failed.
pub fn draw_fundamental(
    out: &Path,
    curves: &[DiagramCurve],
) -> Result<(), (&'static str, io::Error)> {
    let lines = |title: &str, y_label: &str, y: fn(&DiagramPoint) -> (f64, f64)| Lines {
        title: title.into(),
        x_label: "Global density k [vehicles/cell]".into(),
        y_label: y_label.into(),
        curves: curves
            .iter()
            .map(|c| Curve {
                label: c.label.clone(),
                points: c.points.iter().map(|p| (p.density, y(p).0)).collect(),
                errors: c.points.iter().map(|p| y(p).1).collect(),
            })
            .collect(),
    };
    let kq = lines("Fundamental diagram (k, q)", "Flow q [vehicles/h]", |p| {
        (p.flow, p.flow_error)
    });
    lines_png_svg(out, "fundamental_kq", &kq).map_err(|e| ("fundamental_kq", e))?;
    let kv = lines(
        "Fundamental diagram (k, v_s)",
        "Space-mean speed v_s [cells/s]",
        |p| (p.speed, p.speed_error),
    );
    lines_png_svg(out, "fundamental_kv", &kv).map_err(|e| ("fundamental_kv", e))
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Row {
        name: &'static str,
        x: Option<f64>,
    }

    const LAYOUT: [Column<Row>; 2] = [
        Column {
            name: "name",
            cell: |r| quoted(r.name),
        },
        Column {
            name: "x",
            cell: |r| optional(r.x),
        },
    ];

    #[test]
    fn header_and_rows_come_from_one_table() {
        let rows = [
            Row {
                name: "a,b",
                x: Some(0.1 + 0.2),
            },
            Row { name: "c", x: None },
        ];
        assert_eq!(
            write_csv(&LAYOUT, &rows),
            "name,x\n\"a,b\",0.30000000000000004\nc,\n"
        );
    }
}
