//! CPU time of processes and threads, from `/proc`, for the benches' CPU shares.

use std::path::Path;

/// User + system CPU seconds in a `/proc/.../stat` file (fields 14 and 15, in the kernel's
/// fixed 100 Hz user-visible ticks); `None` when it cannot be read.
pub fn cpu_seconds(stat: &Path) -> Option<f64> {
    let text = std::fs::read_to_string(stat).ok()?;
    // The command name (field 2) may hold spaces; the fields after it are plain.
    let rest = &text[text.rfind(')')? + 2..];
    let fields: Vec<&str> = rest.split(' ').collect();
    Some((fields.get(11)?.parse::<f64>().ok()? + fields.get(12)?.parse::<f64>().ok()?) / 100.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn this_process_parses_and_a_missing_one_is_none() {
        // The test binary's name could hold spaces or parentheses; the fields after it parse.
        assert!(cpu_seconds(Path::new("/proc/self/stat")).is_some_and(|s| s >= 0.0));
        assert_eq!(cpu_seconds(Path::new("/proc/no-such-process/stat")), None);
    }
}
