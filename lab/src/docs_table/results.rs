//! ANT tables picked from recorded results: an experiment's sections, or `diffvas eval
//! --json`'s reports, their rows filtered and merged into one table.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, ensure};
use diffvas_actor::eval::EvalReport;
use serde::Deserialize;

use super::TableArgs;
use crate::experiment::{Findings, Row, Section};

/// The tables recorded in `paths`, in turn.
pub fn read_all(paths: &[PathBuf]) -> Result<Findings> {
    let mut all = Findings { sections: Vec::new(), notes: Vec::new() };
    for p in paths {
        all.sections.extend(read_results(p)?.sections);
    }
    Ok(all)
}

/// The tables recorded in `path`.
fn read_results(path: &Path) -> Result<Findings> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    #[derive(Deserialize)]
    #[serde(untagged)]
    enum Recorded {
        Experiment(Findings),
        Eval(Vec<EvalReport>),
    }
    let recorded: Recorded = serde_json::from_str(&text)
        .with_context(|| format!("{}: neither an experiment's JSON nor `diffvas eval --json`", path.display()))?;
    Ok(match recorded {
        Recorded::Experiment(f) => f,
        Recorded::Eval(reports) => {
            let title =
                reports.first().map(|r| format!("{}, {} cost", r.targets.join(" + "), r.cost)).unwrap_or_default();
            Findings { sections: vec![Section::by_budget(title, &reports)], notes: Vec::new() }
        }
    })
}

/// One table of the rows and columns asked for.
pub fn pick(findings: &Findings, args: &TableArgs) -> Result<Section> {
    let filter = args.sections.as_deref().unwrap_or("");
    let sections: Vec<&Section> = findings.sections.iter().filter(|s| s.title.contains(filter)).collect();
    let source = || args.sources.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ");
    ensure!(!sections.is_empty(), "{}: no table's title contains {filter:?}", source());
    let name = |s: &Section| {
        if filter.is_empty() {
            return s.title.clone();
        }
        let parts: Vec<&str> =
            s.title.split(filter).map(|p| p.trim_matches(|c: char| c == ',' || c.is_whitespace())).collect();
        parts.into_iter().filter(|p| !p.is_empty()).collect::<Vec<_>>().join(", ")
    };
    let mut rows = Vec::new();
    for s in &sections {
        for r in s.rows.iter().filter(|r| args.row.as_ref().is_none_or(|l| &r.label == l)) {
            let label = match (sections.len(), &args.row) {
                (1, None) => r.label.clone(),
                (_, Some(_)) => name(s),
                (_, None) => format!("{}, {}", name(s), r.label),
            };
            let cells = if args.policies.is_empty() {
                r.cells.clone()
            } else {
                args.policies.iter().filter_map(|p| r.cells.iter().find(|c| &c.policy == p).cloned()).collect()
            };
            rows.push(Row { label, x: r.x, cells });
        }
    }
    ensure!(!rows.is_empty(), "{}: no row labelled {:?}", source(), args.row.as_deref().unwrap_or(""));
    let ratios = args
        .ratios
        .iter()
        .map(|r| {
            r.split_once('/')
                .map(|(a, b)| (a.to_string(), b.to_string()))
                .with_context(|| format!("--ratio {r}: expected a/b"))
        })
        .collect::<Result<_>>()?;
    let key = match (&args.key, sections.len(), &args.row) {
        (Some(k), ..) => k.clone(),
        (None, 1, None) => sections[0].x_label.clone(),
        _ => "table".into(),
    };
    Ok(Section {
        title: String::new(),
        x_label: key,
        rows,
        ratios,
        show_path: args.path && sections.iter().all(|s| s.show_path),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiment::markdown_table;

    fn args(source: &Path) -> TableArgs {
        TableArgs {
            sources: vec![source.to_path_buf()],
            sections: Some("5x5, uniform cost".into()),
            row: Some("B = 7".into()),
            policies: vec!["random".into(), "diffvas".into()],
            ratios: vec!["diffvas/random".into()],
            key: Some("category".into()),
            path: false,
            records: Vec::new(),
            columns: Vec::new(),
            into: None,
        }
    }

    /// The README's headline: the B = 7 row of each 5 × 5 uniform-cost table of `single`, two
    /// columns and their ratio, a row per category.
    #[test]
    fn a_row_per_table_from_the_shipped_single_experiment() {
        let json = Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/experiments/single.json");
        let a = args(&json);
        let table = markdown_table(&pick(&read_all(&a.sources).unwrap(), &a).unwrap());
        let lines: Vec<&str> = table.lines().collect();
        assert_eq!(lines[0], "| category | random | diffvas | diffvas / random |");
        assert!(lines[2].starts_with("| ship | 1.00 ± 0.08 | **1.72 ± 0.12** | 1.71× |"), "{}", lines[2]);
        assert_eq!(lines.len(), 2 + 5, "five categories");
        let missing = TableArgs { row: Some("B = 6".into()), ..args(&json) };
        assert!(
            pick(&read_all(&missing.sources).unwrap(), &missing).unwrap_err().to_string().contains("no row labelled")
        );
    }
}
