//! Tables of plain records (a benchmark's or a quality run's JSON): a row per record, a column
//! per field asked for (`HEADER=PATH[:FORMAT]`, several paths joined by `+` into one cell).

use anyhow::{Context, Result, bail};
use serde_json::Value;

/// One column: its header and the fields it shows.
#[derive(Clone, Debug, PartialEq)]
pub struct Column {
    header: String,
    fields: Vec<(String, Format)>,
}

/// How a number is written.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Format {
    /// As recorded (a float to 2 decimals).
    Plain,
    /// To this many decimals.
    Decimals(usize),
    /// As a percentage, to this many decimals.
    Percent(usize),
    /// As a ratio (`2.1×`), to this many decimals.
    Times(usize),
}

impl std::str::FromStr for Column {
    type Err = String;

    /// `HEADER=PATH[:FORMAT][+PATH[:FORMAT]…]`; FORMAT is a count of decimals, `%N` or `xN`.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let (header, fields) = s.split_once('=').ok_or_else(|| format!("{s:?}: expected HEADER=PATH[:FORMAT]"))?;
        let fields = fields.split('+').map(field).collect::<Result<_, String>>()?;
        Ok(Column { header: header.to_string(), fields })
    }
}

/// `PATH[:FORMAT]`.
fn field(f: &str) -> Result<(String, Format), String> {
    let Some((path, fmt)) = f.split_once(':') else { return Ok((f.to_string(), Format::Plain)) };
    let n = |t: &str| t.parse::<usize>().map_err(|_| format!("{f:?}: format {fmt:?} is not N, %N or xN"));
    let format = match fmt.as_bytes().first() {
        Some(b'%') => Format::Percent(n(&fmt[1..])?),
        Some(b'x') => Format::Times(n(&fmt[1..])?),
        _ => Format::Decimals(n(fmt)?),
    };
    Ok((path.to_string(), format))
}

/// The value at `path` (keys and array indices joined by `.`; `.` alone: the whole).
fn at<'a>(value: &'a Value, path: &str) -> Option<&'a Value> {
    if path == "." {
        return Some(value);
    }
    path.split('.').try_fold(value, |v, key| match v {
        Value::Object(m) => m.get(key),
        Value::Array(a) => a.get(key.parse::<usize>().ok()?),
        _ => None,
    })
}

fn cell(value: &Value, format: Format) -> String {
    match value {
        Value::Number(n) => {
            let x = n.as_f64().unwrap_or(f64::NAN);
            match format {
                Format::Plain if n.is_f64() => format!("{x:.2}"),
                Format::Plain => n.to_string(),
                Format::Decimals(d) => format!("{x:.d$}"),
                Format::Percent(d) => format!("{:.d$}%", 100.0 * x),
                Format::Times(d) => format!("{x:.d$}×"),
            }
        }
        Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

/// The records at `paths` in `doc`, in turn (an array's items, or an object as one record).
pub fn records<'a>(doc: &'a Value, paths: &[String], source: &str) -> Result<Vec<&'a Value>> {
    let mut out = Vec::new();
    for p in paths {
        match at(doc, p) {
            Some(Value::Array(items)) => out.extend(items),
            Some(v @ Value::Object(_)) => out.push(v),
            Some(_) => bail!("{source}: {p} is neither a list of records nor a record"),
            None => bail!("{source}: no {p}"),
        }
    }
    Ok(out)
}

/// A markdown table of `rows`, one line per record.
pub fn table(rows: &[&Value], columns: &[Column], source: &str) -> Result<String> {
    let headers: Vec<&str> = columns.iter().map(|c| c.header.as_str()).collect();
    let mut out = format!("| {} |\n|{}\n", headers.join(" | "), "---|".repeat(columns.len()));
    for r in rows {
        let mut cells = Vec::new();
        for c in columns {
            let parts = c
                .fields
                .iter()
                .map(|(path, format)| {
                    at(r, path).map(|v| cell(v, *format)).with_context(|| format!("{source}: a record has no {path}"))
                })
                .collect::<Result<Vec<_>>>()?;
            cells.push(parts.join(" / "));
        }
        out.push_str(&format!("| {} |\n", cells.join(" | ")));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn columns_pick_fields_by_path_and_format_them() {
        let doc: Value = serde_json::from_str(
            r#"{"samplers": [{"sampler": "ddim-10", "ms": 25.39, "share": 0.355, "per_batch": [[1, 39.4], [32, 58.4]]},
                             {"sampler": "distilled", "ms": 3.77, "share": 0.2568, "per_batch": [[1, 240.0], [32, 422.5]]}],
                "after": {"sampler": "default", "ms": 3.0, "share": 0.5, "per_batch": [[1, 1.0], [32, 2.0]]}}"#,
        )
        .unwrap();
        let columns: Vec<Column> =
            ["sampler=sampler", "batch 1: ms=ms:1", "at 1 / 32=per_batch.0.1:0+per_batch.1.1:0", "GEMM=share:%0"]
                .iter()
                .map(|c| c.parse().unwrap())
                .collect();
        let rows = records(&doc, &["samplers".into(), "after".into()], "x.json").unwrap();
        assert_eq!(
            table(&rows, &columns, "x.json").unwrap(),
            "| sampler | batch 1: ms | at 1 / 32 | GEMM |\n|---|---|---|---|\n\
             | ddim-10 | 25.4 | 39 / 58 | 36% |\n| distilled | 3.8 | 240 / 422 | 26% |\n| default | 3.0 | 1 / 2 | 50% |\n"
        );
        let missing: Column = "x=nope".parse().unwrap();
        assert!(table(&rows, &[missing], "x.json").unwrap_err().to_string().contains("x.json: a record has no nope"));
        assert!("x=ms:y2".parse::<Column>().is_err());
        assert!(records(&doc, &["samplers.0.sampler".into()], "x.json").is_err());
    }
}
