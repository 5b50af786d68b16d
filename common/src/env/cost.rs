//! What a query costs.

use std::{fmt, str::FromStr};

use serde::{Deserialize, Serialize};

use crate::grid::GridSpec;

/// How much of the budget a query spends.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CostModel {
    /// Every query costs 1.
    #[default]
    Uniform,
    /// A query costs the grid distance from the previous query (the first costs 1), as in
    /// E2EVAS: the searcher flies from cell to cell.
    Manhattan,
}

impl CostModel {
    /// Cost of querying `cell` when the previous query was `last`.
    pub fn cost(self, grid: GridSpec, last: Option<usize>, cell: usize) -> u32 {
        match (self, last) {
            (CostModel::Uniform, _) | (CostModel::Manhattan, None) => 1,
            // Distance ≥ 1 for any unqueried cell; `max` keeps the cost positive regardless.
            (CostModel::Manhattan, Some(prev)) => grid.manhattan(prev, cell).max(1),
        }
    }
}

impl fmt::Display for CostModel {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            CostModel::Uniform => "uniform",
            CostModel::Manhattan => "manhattan",
        })
    }
}

impl FromStr for CostModel {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "uniform" => Ok(CostModel::Uniform),
            "manhattan" => Ok(CostModel::Manhattan),
            _ => Err(format!("cost model {s:?} is not one of uniform, manhattan")),
        }
    }
}
