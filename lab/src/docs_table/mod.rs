//! `diffvas table`: a markdown table picked from recorded results (an experiment's JSON or
//! `diffvas eval --json`), printed or written into a named block of a document, so that every
//! table in `docs/` and the README is made by the command its block names and a rerun replaces
//! it.
//!
//! A block is the text between `<!-- table: NAME … -->` and `<!-- /table: NAME -->`; the
//! opening line records the command that wrote it.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Args;

use crate::experiment::markdown_table;

mod records;
mod results;

/// Flags of `diffvas table`.
#[derive(Args, Debug)]
pub struct TableArgs {
    /// Recorded results: an experiment's JSON (`docs/experiments/NAME.json`) or the output of
    /// `diffvas eval --json`; several are read as one, their tables in turn.
    #[arg(required = true)]
    sources: Vec<PathBuf>,
    /// Only the tables whose title contains this (e.g. `5x5, uniform cost`); it is dropped from
    /// the row names.
    #[arg(long)]
    sections: Option<String>,
    /// Only the rows labelled this (e.g. `B = 7`); then a row per table.
    #[arg(long)]
    row: Option<String>,
    /// Columns, in order, comma-separated (default: every policy; a name with a comma in it can
    /// only come this way).
    #[arg(long, value_delimiter = ',')]
    policies: Vec<String>,
    /// A ratio column `a/b` of two policies' ANT (repeatable).
    #[arg(long = "ratio")]
    ratios: Vec<String>,
    /// Header of the first column (default: what the rows vary, or `table`).
    #[arg(long)]
    key: Option<String>,
    /// Also the path flown, where the results record it.
    #[arg(long)]
    path: bool,
    /// Records instead of ANT tables: the comma-separated paths (keys and indices joined by `.`;
    /// `.` for the whole file) of each source's lists of records or single records, a row each.
    #[arg(long, value_delimiter = ',')]
    records: Vec<String>,
    /// With --records, a column `HEADER=PATH[:FORMAT]` (FORMAT: decimals N, percent %N, ratio xN;
    /// several `PATH[:FORMAT]` joined by `+` share a cell); repeatable, in order.
    #[arg(long = "column")]
    columns: Vec<records::Column>,
    /// Write it into the block NAME of FILE (`FILE#NAME`) instead of printing it.
    #[arg(long)]
    into: Option<String>,
}

pub fn run(args: TableArgs) -> Result<()> {
    let table = make_table(&args)?;
    match &args.into {
        None => print!("{table}"),
        Some(target) => {
            let (file, name) =
                target.split_once('#').with_context(|| format!("--into {target}: expected FILE#NAME"))?;
            let command = std::env::args().skip(1).map(|a| shell_word(&a)).collect::<Vec<_>>().join(" ");
            write_block(Path::new(file), name, &command, &table)?;
            println!("{file}: block {name} written");
        }
    }
    Ok(())
}

/// The table `args` ask for: of records, or of the ANT tables recorded.
fn make_table(args: &TableArgs) -> Result<String> {
    if args.records.is_empty() {
        return Ok(markdown_table(&results::pick(&results::read_all(&args.sources)?, args)?));
    }
    anyhow::ensure!(!args.columns.is_empty(), "--records needs at least one --column");
    let mut docs = Vec::new();
    for p in &args.sources {
        let text = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
        let doc: serde_json::Value =
            serde_json::from_str(&text).with_context(|| format!("{}: not JSON", p.display()))?;
        docs.push((p.display().to_string(), doc));
    }
    let mut rows = Vec::new();
    for (name, doc) in &docs {
        rows.extend(records::records(doc, &args.records, name)?);
    }
    records::table(&rows, &args.columns, &args.sources[0].display().to_string())
}

/// `a` as a shell reads it back: quoted where it holds anything but plain characters.
fn shell_word(a: &str) -> String {
    let plain = |c: char| c.is_ascii_alphanumeric() || "_-./,=#:+".contains(c);
    if !a.is_empty() && a.chars().all(plain) { a.to_string() } else { format!("'{}'", a.replace('\'', r"'\''")) }
}

/// Replaces block `name` of `file` with `table`, recording `command` in its opening line; the
/// file is left as it was when the block is not there.
fn write_block(file: &Path, name: &str, command: &str, table: &str) -> Result<()> {
    let text = std::fs::read_to_string(file).with_context(|| format!("reading {}", file.display()))?;
    let open = format!("<!-- table: {name}");
    let close = format!("<!-- /table: {name} -->");
    // The opening of this block, not of one whose name it begins (`real` in `real-ratios`).
    let named = |at: usize| matches!(text[at + open.len()..].chars().next(), Some(',' | ' '));
    let Some(start) = text.match_indices(&open).map(|(at, _)| at).find(|&at| named(at)) else {
        bail!("{}: no block {name} (a line `{open} -->` … `{close}`)", file.display())
    };
    let Some(end) = text[start..].find(&close).map(|e| start + e) else {
        bail!("{}: block {name} is not closed by `{close}`", file.display())
    };
    let block = format!("{open}, written by `diffvas {command}` -->\n{table}");
    let out = format!("{}{block}{}", &text[..start], &text[end..]);
    diffvas_common::record::write_atomic(file, out.as_bytes()).with_context(|| format!("writing {}", file.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The words of `command` as a shell splits them (the quoting of [`shell_word`]).
    fn shell_split(command: &str) -> Vec<String> {
        let (mut words, mut word, mut quoted, mut started) = (Vec::new(), String::new(), false, false);
        let mut chars = command.chars();
        while let Some(c) = chars.next() {
            match (c, quoted) {
                ('\'', _) => (quoted, started) = (!quoted, true),
                ('\\', false) => word.extend(chars.next()),
                (' ', false) => {
                    if started || !word.is_empty() {
                        words.push(std::mem::take(&mut word));
                    }
                    started = false;
                }
                (c, _) => word.push(c),
            }
        }
        if started || !word.is_empty() {
            words.push(word);
        }
        words
    }

    /// Every table block of the README and `docs/` is what its recorded command writes from
    /// today's results: a block edited by hand, or results rerun without rerunning the block's
    /// command, fail here (the message names the command to run).
    #[test]
    fn every_docs_table_is_what_its_command_writes() {
        #[derive(clap::Parser)]
        struct Table {
            #[command(flatten)]
            args: TableArgs,
        }
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let mut files = vec![root.join("README.md")];
        let mut dirs = vec![root.join("docs")];
        while let Some(d) = dirs.pop() {
            for e in std::fs::read_dir(&d).unwrap() {
                let p = e.unwrap().path();
                if p.is_dir() {
                    dirs.push(p);
                } else if p.extension().is_some_and(|x| x == "md") {
                    files.push(p);
                }
            }
        }
        let mut checked = 0;
        for file in &files {
            let text = std::fs::read_to_string(file).unwrap();
            for (at, _) in text.match_indices("<!-- table: ") {
                let line = &text[at..at + text[at..].find('\n').unwrap()];
                let command = line.split_once(", written by `diffvas ").and_then(|(_, c)| c.strip_suffix("` -->"));
                let command = command.unwrap_or_else(|| panic!("{}: {line}: no recorded command", file.display()));
                let name = line["<!-- table: ".len()..].split(',').next().unwrap();
                let body_at = at + line.len() + 1;
                let close = format!("<!-- /table: {name} -->");
                let body = &text[body_at..body_at + text[body_at..].find(&close).expect("closed")];
                let mut args = <Table as clap::Parser>::try_parse_from(shell_split(command)).unwrap().args;
                args.sources = args.sources.iter().map(|s| root.join(s)).collect();
                let table = make_table(&args).unwrap();
                assert_eq!(body, table, "{}#{name} is stale: run `diffvas {command}`", file.display());
                checked += 1;
            }
        }
        assert!(checked >= 20, "{checked} blocks found");
    }

    #[test]
    fn the_recorded_command_reads_back_in_a_shell() {
        assert_eq!(shell_word("--row"), "--row");
        assert_eq!(shell_word("B = 7"), "'B = 7'");
        assert_eq!(shell_word("it's"), r"'it'\''s'");
        let words = ["table", "x.json", "--row", "B = 7", "it's", "--key", "ship, B"];
        let line = words.iter().map(|w| shell_word(w)).collect::<Vec<_>>().join(" ");
        assert_eq!(shell_split(&line), words);
    }

    #[test]
    fn a_block_is_replaced_with_its_command_and_a_missing_one_changes_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let doc = dir.path().join("doc.md");
        let before = "# Doc\n\n<!-- table: t -->\n| old |\n<!-- /table: t -->\n\nAfter.\n";
        std::fs::write(&doc, before).unwrap();
        write_block(&doc, "t", "table x.json --into doc.md#t", "| new |\n").unwrap();
        let after = std::fs::read_to_string(&doc).unwrap();
        assert_eq!(
            after,
            "# Doc\n\n<!-- table: t, written by `diffvas table x.json --into doc.md#t` -->\n| new |\n<!-- /table: t -->\n\nAfter.\n"
        );
        // Again: the block is found by its name, whatever its opening line recorded.
        write_block(&doc, "t", "table y.json", "| newer |\n").unwrap();
        assert!(std::fs::read_to_string(&doc).unwrap().contains("`diffvas table y.json` -->\n| newer |\n<!-- /table"));
        let err = write_block(&doc, "other", "c", "| x |\n").unwrap_err().to_string();
        assert!(err.contains("doc.md: no block other"), "{err}");
        assert!(std::fs::read_to_string(&doc).unwrap().contains("| newer |"), "nothing lost");
    }

    #[test]
    fn a_block_whose_name_begins_another_ones_is_told_apart() {
        let dir = tempfile::tempdir().unwrap();
        let doc = dir.path().join("doc.md");
        let before = "<!-- table: t-ratios -->\n| a |\n<!-- /table: t-ratios -->\n\n<!-- table: t -->\n| b |\n<!-- /table: t -->\n";
        std::fs::write(&doc, before).unwrap();
        write_block(&doc, "t", "table x.json", "| new |\n").unwrap();
        let after = std::fs::read_to_string(&doc).unwrap();
        assert!(after.starts_with("<!-- table: t-ratios -->\n| a |\n<!-- /table: t-ratios -->\n\n"), "{after}");
        assert!(after.ends_with("<!-- table: t, written by `diffvas table x.json` -->\n| new |\n<!-- /table: t -->\n"));
    }
}
