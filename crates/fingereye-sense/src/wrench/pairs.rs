//! Wrench–deformation pairs and their CSV format.
//!
//! One row per synchronised sample of a single-axis loading trial:
//! `axis,dx_mm,dy_mm,dz_mm,rx_rad,ry_rad,rz_rad,fx_n,fy_n,fz_n,tx_nm,ty_nm,tz_nm`, where `axis` is the
//! loaded axis (`fx` … `tz`), the next six are ΔL (mm, rad) and the last six the applied wrench (N, N·m).
//! Lines starting with `#` are comments. Values are converted to SI on reading.

use std::io::{Read, Write};

use super::{Axis, WrenchError};

/// The required header, in order.
pub const CSV_HEADER: [&str; 13] = [
    "axis", "dx_mm", "dy_mm", "dz_mm", "rx_rad", "ry_rad", "rz_rad", "fx_n", "fy_n", "fz_n",
    "tx_nm", "ty_nm", "tz_nm",
];

/// Most bad rows listed in one error; the count still covers all of them.
const MAX_LISTED_ERRORS: usize = 20;

/// One synchronised wrench–deformation sample. SI.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CalibrationPair {
    /// The axis this trial loaded.
    pub axis: Axis,
    /// ΔL = [δx, δy, δz, δθx, δθy, δθz], m and rad.
    pub deformation: [f64; 6],
    /// F = [fx, fy, fz, τx, τy, τz], N and N·m.
    pub wrench: [f64; 6],
    /// Line of the CSV the pair came from (1-based; 0 when it did not come from a file).
    pub line: usize,
}

/// A row that could not be read.
#[derive(Clone, Debug, PartialEq)]
pub struct RowError {
    /// 1-based line number in the file.
    pub line: usize,
    /// What is wrong.
    pub message: String,
}

impl RowError {
    /// The errors as an indented list, at most [`MAX_LISTED_ERRORS`] of them.
    pub(crate) fn list(errors: &[RowError]) -> String {
        let mut s: Vec<String> = errors
            .iter()
            .take(MAX_LISTED_ERRORS)
            .map(|e| format!("  line {}: {}", e.line, e.message))
            .collect();
        if errors.len() > MAX_LISTED_ERRORS {
            s.push(format!("  … and {} more", errors.len() - MAX_LISTED_ERRORS));
        }
        s.join("\n")
    }
}

/// Reads pairs from CSV text. Every bad row is reported with its line number; none is skipped.
pub fn read_pairs_csv<R: Read>(reader: R) -> Result<Vec<CalibrationPair>, WrenchError> {
    let mut csv = csv::ReaderBuilder::new()
        .has_headers(true)
        .flexible(true)
        .comment(Some(b'#'))
        .trim(csv::Trim::All)
        .from_reader(reader);
    let header = csv.headers().map_err(|e| WrenchError::BadRows {
        errors: vec![RowError {
            line: e.position().map_or(1, |p| p.line() as usize),
            message: format!("cannot read the header: {e}"),
        }],
    })?;
    let found: Vec<String> = header.iter().map(|h| h.to_ascii_lowercase()).collect();
    if found != CSV_HEADER {
        return Err(WrenchError::Header {
            found: header.iter().collect::<Vec<_>>().join(","),
            expected: CSV_HEADER.join(","),
        });
    }

    let mut pairs = Vec::new();
    let mut errors = Vec::new();
    let mut record = csv::StringRecord::new();
    loop {
        match csv.read_record(&mut record) {
            Ok(false) => break,
            Ok(true) => {
                let line = record.position().map_or(0, |p| p.line() as usize);
                match parse_row(&record) {
                    Ok((axis, deformation, wrench)) => pairs.push(CalibrationPair {
                        axis,
                        deformation,
                        wrench,
                        line,
                    }),
                    Err(message) => errors.push(RowError { line, message }),
                }
            }
            Err(e) => {
                let line = e.position().map_or(0, |p| p.line() as usize);
                // An I/O or UTF-8 error leaves the reader's position unreliable: report and stop.
                errors.push(RowError {
                    line,
                    message: e.to_string(),
                });
                if !matches!(e.kind(), csv::ErrorKind::Utf8 { .. }) {
                    break;
                }
            }
        }
    }
    if errors.is_empty() {
        Ok(pairs)
    } else {
        Err(WrenchError::BadRows { errors })
    }
}

/// Parses one record into (axis, ΔL in SI, F in SI), or says what is wrong.
fn parse_row(record: &csv::StringRecord) -> Result<(Axis, [f64; 6], [f64; 6]), String> {
    if record.len() != CSV_HEADER.len() {
        return Err(format!(
            "expected {} fields, found {}",
            CSV_HEADER.len(),
            record.len()
        ));
    }
    let axis_text = &record[0];
    let axis = Axis::parse(axis_text)
        .ok_or_else(|| format!("axis {axis_text:?} is not one of fx, fy, fz, tx, ty, tz"))?;
    let mut values = [0.0; 12];
    for (i, v) in values.iter_mut().enumerate() {
        let text = &record[i + 1];
        let x: f64 = text
            .parse()
            .map_err(|_| format!("{} = {text:?} is not a number", CSV_HEADER[i + 1]))?;
        if !x.is_finite() {
            return Err(format!("{} = {text:?} is not finite", CSV_HEADER[i + 1]));
        }
        *v = x;
    }
    let deformation = [
        values[0] * 1e-3,
        values[1] * 1e-3,
        values[2] * 1e-3,
        values[3],
        values[4],
        values[5],
    ];
    let mut wrench = [0.0; 6];
    wrench.copy_from_slice(&values[6..]);
    Ok((axis, deformation, wrench))
}

/// Writes pairs as CSV (header first), ΔL translations in mm.
pub fn write_pairs_csv<W: Write>(writer: W, pairs: &[CalibrationPair]) -> std::io::Result<()> {
    let mut w = std::io::BufWriter::new(writer);
    writeln!(w, "{}", CSV_HEADER.join(","))?;
    for p in pairs {
        let d = &p.deformation;
        let f = &p.wrench;
        // 17 significant digits would round-trip exactly; 10 keeps files readable and is far below
        // any sensor's resolution (1e-10 mm, 1e-10 N).
        writeln!(
            w,
            "{},{:.10e},{:.10e},{:.10e},{:.10e},{:.10e},{:.10e},{:.10e},{:.10e},{:.10e},{:.10e},{:.10e},{:.10e}",
            p.axis.name(),
            d[0] * 1e3,
            d[1] * 1e3,
            d[2] * 1e3,
            d[3],
            d[4],
            d[5],
            f[0],
            f[1],
            f[2],
            f[3],
            f[4],
            f[5]
        )?;
    }
    w.flush()
}

#[cfg(test)]
mod tests {
    use super::*;

    const HEADER: &str =
        "axis,dx_mm,dy_mm,dz_mm,rx_rad,ry_rad,rz_rad,fx_n,fy_n,fz_n,tx_nm,ty_nm,tz_nm\n";

    #[test]
    fn round_trip_preserves_pairs_in_si() {
        let pairs = vec![
            CalibrationPair {
                axis: Axis::Fz,
                deformation: [1e-6, -2e-6, -3.5e-4, 1e-3, -2e-3, 3e-4],
                wrench: [0.0, 0.001, -0.25, 0.0, 0.0, 1e-5],
                line: 0,
            },
            CalibrationPair {
                axis: Axis::Tx,
                deformation: [0.0, 2e-5, 0.0, 0.04, 0.0, 0.0],
                wrench: [0.0, 0.0, 0.0, 1.2e-3, 0.0, 0.0],
                line: 0,
            },
        ];
        let mut buf = Vec::new();
        write_pairs_csv(&mut buf, &pairs).unwrap();
        let back = read_pairs_csv(buf.as_slice()).unwrap();
        assert_eq!(back.len(), 2);
        for (a, b) in pairs.iter().zip(&back) {
            assert_eq!(a.axis, b.axis);
            for i in 0..6 {
                assert!(
                    (a.deformation[i] - b.deformation[i]).abs()
                        <= 1e-9 * a.deformation[i].abs().max(1e-12)
                );
                assert!((a.wrench[i] - b.wrench[i]).abs() <= 1e-9 * a.wrench[i].abs().max(1e-12));
            }
        }
        assert_eq!((back[0].line, back[1].line), (2, 3));
    }

    #[test]
    fn bad_rows_are_reported_by_line() {
        let text = format!(
            "{HEADER}# a comment\nfx,0,0,0,0,0,0,1,0,0,0,0,0\nfw,0,0,0,0,0,0,1,0,0,0,0,0\nfy,0,0,abc,0,0,0,0,1,0,0,0,0\nfz,0,0,0,0,0,0,0,0,1,0,0\nfz,0,0,0,0,0,0,0,0,NaN,0,0,0\n"
        );
        let err = read_pairs_csv(text.as_bytes()).unwrap_err();
        let WrenchError::BadRows { errors } = &err else {
            panic!("wrong error {err}");
        };
        let lines: Vec<usize> = errors.iter().map(|e| e.line).collect();
        assert_eq!(lines, vec![4, 5, 6, 7], "{err}");
        let msg = err.to_string();
        assert!(msg.contains("line 4: axis \"fw\""), "{msg}");
        assert!(msg.contains("dz_mm = \"abc\""), "{msg}");
        assert!(msg.contains("expected 13 fields, found 12"), "{msg}");
        assert!(msg.contains("not finite"), "{msg}");
    }

    #[test]
    fn wrong_header_is_named() {
        let err = read_pairs_csv("axis,dx,dy\nfx,1,2\n".as_bytes()).unwrap_err();
        assert!(matches!(err, WrenchError::Header { .. }), "{err}");
        assert!(err.to_string().contains("dx_mm"));
    }
}
