//! An experiment's results: sections (one table and one chart each) of rows (a budget, a noise
//! rate) of cells (one policy's ANT), printed as markdown and drawn as one figure.

use std::path::Path;

use anyhow::Result;
use diffvas_actor::eval::EvalReport;
use serde::{Deserialize, Serialize};

use super::Findings;
use diffvas_viz::plot::{Panel, Point, Series, plot_panels};

/// One table.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Section {
    /// What it compares, e.g. `ship, 5x5, uniform cost`.
    pub title: String,
    /// What its rows vary (the chart's x axis), e.g. `budget B`.
    pub x_label: String,
    /// Its rows.
    pub rows: Vec<Row>,
    /// Ratio columns `a / b` of two policies' ANT.
    pub ratios: Vec<(String, String)>,
    /// Cells also show the path length flown.
    pub show_path: bool,
}

/// One row: every policy at one setting.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Row {
    /// e.g. `B = 5`.
    pub label: String,
    /// Where the row sits on the chart's x axis; `None` where its setting is not a quantity
    /// (a name searched for): the chart then has a bar group per row, named by its label.
    pub x: Option<f64>,
    /// One per policy.
    pub cells: Vec<Cell>,
}

/// One policy at one setting.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Cell {
    /// Policy name.
    pub policy: String,
    /// Targets found, mean.
    pub ant: f64,
    /// Half-width of its 95% confidence interval.
    pub ant_ci95: f64,
    /// Found over the best possible.
    pub success_ratio: f64,
    /// Grid distance flown.
    pub path: f64,
    /// Episodes.
    pub episodes: usize,
}

impl Section {
    /// One row per budget of `reports` (every report over the same budgets).
    pub fn by_budget(title: impl Into<String>, reports: &[EvalReport]) -> Self {
        let budgets: Vec<u32> = reports.first().map(|r| r.rows.iter().map(|b| b.budget).collect()).unwrap_or_default();
        let rows = budgets
            .iter()
            .enumerate()
            .map(|(i, &b)| Row {
                label: format!("B = {b}"),
                x: Some(f64::from(b)),
                cells: reports.iter().map(|r| Cell::of(r, i)).collect(),
            })
            .collect();
        Section { title: title.into(), x_label: "budget B".into(), rows, ratios: Vec::new(), show_path: false }
    }

    /// With ratio columns `a / b` for each pair.
    pub fn with_ratios(mut self, pairs: &[(&str, &str)]) -> Self {
        self.ratios = pairs.iter().map(|(a, b)| (a.to_string(), b.to_string())).collect();
        self
    }

    /// With the path length in every cell.
    pub fn with_path(mut self) -> Self {
        self.show_path = true;
        self
    }

    fn policies(&self) -> Vec<String> {
        let mut names: Vec<String> = Vec::new();
        for c in self.rows.iter().flat_map(|r| &r.cells) {
            if !names.contains(&c.policy) {
                names.push(c.policy.clone());
            }
        }
        names
    }
}

impl Cell {
    /// Row `i` of `report`.
    pub fn of(report: &EvalReport, i: usize) -> Self {
        let b = &report.rows[i];
        Cell {
            policy: report.policy.clone(),
            ant: b.ant,
            ant_ci95: b.ant_ci95,
            success_ratio: b.success_ratio,
            path: b.path,
            episodes: b.episodes,
        }
    }
}

impl Row {
    fn ant(&self, policy: &str) -> Option<f64> {
        self.cells.iter().find(|c| c.policy == policy).map(|c| c.ant)
    }
}

/// Every section as a markdown table under its title, then the notes.
pub fn markdown(findings: &Findings) -> String {
    let mut out = String::new();
    for s in &findings.sections {
        let unit = if s.show_path { "ANT ± 95% CI · path flown" } else { "ANT ± 95% CI" };
        out.push_str(&format!("### {} ({unit})\n\n{}\n", s.title, markdown_table(s)));
    }
    for n in &findings.notes {
        out.push_str(&format!("- {n}\n"));
    }
    out
}

/// One section's table (ANT ± 95% CI, the best policy of a row in bold, then the ratios).
pub fn markdown_table(s: &Section) -> String {
    let policies = s.policies();
    let ratios: Vec<&(String, String)> =
        s.ratios.iter().filter(|(a, b)| policies.contains(a) && policies.contains(b)).collect();
    let mut out = format!("| {} |", s.x_label);
    for p in &policies {
        out.push_str(&format!(" {p} |"));
    }
    for (a, b) in &ratios {
        out.push_str(&format!(" {a} / {b} |"));
    }
    out.push_str(&format!("\n|---|{}\n", "---|".repeat(policies.len() + ratios.len())));
    for row in &s.rows {
        let best = row.cells.iter().map(|c| c.ant).fold(f64::NEG_INFINITY, f64::max);
        out.push_str(&format!("| {} |", row.label));
        for p in &policies {
            let text = match row.cells.iter().find(|c| &c.policy == p) {
                Some(c) => {
                    let ant = format!("{:.2} ± {:.2}", c.ant, c.ant_ci95);
                    let ant = if c.ant == best { format!("**{ant}**") } else { ant };
                    if s.show_path { format!("{ant} · {:.1}", c.path) } else { ant }
                }
                None => "—".into(),
            };
            out.push_str(&format!(" {text} |"));
        }
        for (a, b) in &ratios {
            let ratio = match (row.ant(a), row.ant(b)) {
                (Some(x), Some(y)) if y > 0.0 => format!("{:.2}×", x / y),
                _ => "—".into(),
            };
            out.push_str(&format!(" {ratio} |"));
        }
        out.push('\n');
    }
    out
}

/// One chart per section (ANT against the rows' x, a line per policy, with its CI), three to a
/// row, as PNG and SVG.
pub fn figure(findings: &Findings, path: &Path) -> Result<()> {
    let panels: Vec<Panel> = findings
        .sections
        .iter()
        .map(|s| {
            let categorical = s.rows.iter().any(|r| r.x.is_none());
            let at = |i: usize, r: &Row| if categorical { i as f64 } else { r.x.unwrap_or(0.0) };
            let series = s
                .policies()
                .into_iter()
                .map(|name| {
                    let points = s
                        .rows
                        .iter()
                        .enumerate()
                        .filter_map(|(i, r)| {
                            let c = r.cells.iter().find(|c| c.policy == name)?;
                            Some(Point { x: at(i, r), y: c.ant, ci95: c.ant_ci95 })
                        })
                        .collect();
                    Series { name, points }
                })
                .collect();
            let categories = if categorical { s.rows.iter().map(|r| r.label.clone()).collect() } else { Vec::new() };
            Panel { title: s.title.clone(), x_label: s.x_label.clone(), y_label: "ANT".into(), series, categories }
        })
        .collect();
    plot_panels(&panels, 3, path)
}

#[cfg(test)]
mod tests {
    use diffvas_actor::eval::BudgetResult;

    use super::*;

    fn report(policy: &str, ants: &[f64]) -> EvalReport {
        EvalReport {
            policy: policy.into(),
            targets: vec!["ship".into()],
            cost: "uniform".into(),
            scenes: 10,
            skipped: 0,
            rows: ants
                .iter()
                .enumerate()
                .map(|(i, &ant)| BudgetResult {
                    budget: 5 + 2 * i as u32,
                    episodes: 40,
                    ant,
                    ant_ci95: 0.1,
                    success_ratio: ant / 3.0,
                    success_ci95: 0.05,
                    path: 7.5,
                })
                .collect(),
        }
    }

    #[test]
    fn a_section_prints_every_policy_its_best_in_bold_and_the_ratios() {
        let reports = [report("random", &[0.5, 0.8]), report("diffvas", &[1.0, 0.6])];
        let s = Section::by_budget("ship", &reports).with_ratios(&[("diffvas", "random"), ("diffvas", "absent")]);
        let md = markdown(&Findings { sections: vec![s], notes: vec!["a note".into()] });
        let lines: Vec<&str> = md.lines().collect();
        assert_eq!(lines[0], "### ship (ANT ± 95% CI)");
        assert_eq!(lines[2], "| budget B | random | diffvas | diffvas / random |");
        assert_eq!(lines[4], "| B = 5 | 0.50 ± 0.10 | **1.00 ± 0.10** | 2.00× |");
        assert_eq!(lines[5], "| B = 7 | **0.80 ± 0.10** | 0.60 ± 0.10 | 0.75× |");
        assert_eq!(lines.last(), Some(&"- a note"));
    }

    #[test]
    fn the_figure_has_a_panel_per_section() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("f.png");
        let reports = [report("random", &[0.5, 0.8])];
        let sections = vec![Section::by_budget("a", &reports), Section::by_budget("b", &reports).with_path()];
        figure(&Findings { sections, notes: vec![] }, &path).unwrap();
        let img = image::open(&path).unwrap();
        assert_eq!((img.width(), img.height()), (2 * diffvas_viz::plot::W, diffvas_viz::plot::H));
        assert!(path.with_extension("svg").exists());
    }
}
